"""Chapter 13, "Reproducing on another machine": the kernels each stage ran on, and the
recorded whole-stage re-runs (:mod:`lander.pipeline.rerun`) with what they found."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from lander import artifacts
from lander.book.report.provenance import libraries_text
from lander.config import Config, load_config
from lander.pipeline import rerun, stages


def _blas(hw: dict[str, Any]) -> str:
    libs = [lib for lib in hw.get("libraries", []) if lib.get("internal_api") != "openmp"]
    return libraries_text(libs) if libs else "-"


def kernels_table(cfg: Config, root: Path | None = None) -> pd.DataFrame:
    """Per stage of ``cfg``'s preset, the machine its provenance records: CPU, the
    instruction sets that select kernels, torch's CPU capability and the BLAS core ("not
    recorded" for a stage written before they were, #31)."""
    rows = []
    for stage in [*stages.STAGES, "sensitivity", "protocol"]:
        p = stages.stage_path(cfg, stage, root) / artifacts.PROVENANCE_NAME
        if not p.exists():
            continue
        hw = artifacts.load_json(p).get("hardware", {})
        recorded = "cpu_flags" in hw
        rows.append(
            {
                "stage": stage,
                "CPU": hw.get("cpu", "?"),
                "kernel flags": " ".join(hw["cpu_flags"]) if recorded else "not recorded",
                "torch CPU capability": hw.get("torch_cpu_capability") or "not recorded",
                "BLAS": _blas(hw) if recorded else "not recorded",
            }
        )
    return pd.DataFrame(rows)


def reruns_table(cfgs: list[Config], root: Path | None = None) -> pd.DataFrame:
    """Every recorded re-run of the given presets, one row each."""
    rows = []
    for cfg in cfgs:
        for rec in rerun.load_records(cfg, root):
            hw, shipped = rec["hardware"], rec.get("shipped_hardware", {})
            diff = [d for f in rec["files"].values() for d in f.get("differing", [])]
            verdicts = rec.get("verdicts") or {}
            moved = verdicts.get("moved")
            rows.append(
                {
                    "preset": rec["preset"],
                    "stage": rec["stage"],
                    "re-run on": f"{hw.get('cpu')} ({' '.join(hw.get('cpu_flags', []))}; "
                    f"torch {hw.get('torch_cpu_capability')}; {_blas(hw)})",
                    "shipped from": shipped.get("cpu", "?")
                    + (
                        f" ({' '.join(shipped['cpu_flags'])})"
                        if "cpu_flags" in shipped
                        else " (kernels not recorded)"
                    ),
                    "identical records": f"{rec['identical']} of {rec['rows']}",
                    "differing": ", ".join(_which(d) for d in diff) or "none",
                    "claims moved (values / verdicts)": _moved_text(moved, verdicts),
                    "wall time (min)": round(rec["wall_time_s"] / 60, 1),
                    "when": rec["when"],
                }
            )
    return pd.DataFrame(rows)


def _moved_text(moved: list[dict] | None, verdicts: dict[str, Any]) -> str:
    """How many of the report's claims moved in value and how many changed verdict."""
    if moved is None:
        return "not graded" + (
            " (recorded before the report could be graded)" if "error" in verdicts else ""
        )
    changed = sum(1 for m in moved if m["verdict"][0] != m["verdict"][1])
    return f"{len(moved)} of {verdicts.get('claims', '?')} / {changed}"


def _which(d: dict[str, Any]) -> str:
    who = d.get("agent", "")
    return f"{who} {d.get('episode', '?')}".strip()


def median_moves(cfgs: list[Config], root: Path | None = None) -> pd.DataFrame:
    """For each recorded re-run, how far each per-agent median moved (shipped - re-run)."""
    rows = []
    for cfg in cfgs:
        for rec in rerun.load_records(cfg, root):
            for key, v in rec.get("medians", {}).items():
                if v.get("rerun") is None:
                    continue
                rows.append(
                    {
                        "preset": rec["preset"],
                        "stage": rec["stage"],
                        "re-run on": rerun.cpu_slug(rec["hardware"]),
                        "median": key,
                        "shipped": v["shipped"],
                        "re-run": v["rerun"],
                        "moved by": v["rerun"] - v["shipped"],
                    }
                )
    return pd.DataFrame(rows)


def _signature(rec: dict[str, Any]) -> tuple[str, str]:
    """What two re-runs of one stage can be compared by: the digests of their records when
    both recorded them, else which records differ from the shipped ones and by how much."""
    files = rec["files"]
    if files and all("rerun_digest" in f for f in files.values()):
        return "digest", " ".join(f"{n}:{f['rerun_digest']}" for n, f in sorted(files.items()))
    return "differing", repr(sorted((n, repr(f.get("differing"))) for n, f in files.items()))


def kernel_agreement(cfgs: list[Config], root: Path | None = None) -> list[str]:
    """One sentence per (preset, stage) re-run on at least two CPU kinds: whether those
    re-runs agree with each other, and so whether what differs from the shipped stage comes
    from the re-runs' kernels or from the machine that made the shipped one."""
    sentences = []
    for cfg in cfgs:
        by_stage: dict[str, dict[str, dict[str, Any]]] = {}
        for rec in rerun.load_records(cfg, root):
            by_stage.setdefault(rec["stage"], {})[rerun.cpu_slug(rec["hardware"])] = rec
        for stage, kinds in by_stage.items():
            if len(kinds) < 2:
                continue
            recs = list(kinds.values())
            signatures = {_signature(r) for r in recs}
            caps = sorted({str(r["hardware"].get("torch_cpu_capability")) for r in recs})
            cores = sorted(
                {
                    lib.get("architecture", "?")
                    for r in recs
                    for lib in r["hardware"].get("libraries", [])
                    if lib.get("internal_api") != "openmp"
                }
            )
            where = (
                f"The re-runs of `{stage}` of `{cfg.preset}` on {len(kinds)} CPU kinds "
                f"({', '.join(sorted(kinds))}; torch CPU capability {' and '.join(caps)}; "
                f"BLAS core {' and '.join(cores)})"
            )
            n_diff = {r["rows"] - r["identical"] for r in recs}
            if len(signatures) > 1:
                sentences.append(f"{where}: the re-runs disagree with each other.")
                continue
            kind = next(iter(signatures))[0]
            shipped = recs[0].get("shipped_hardware", {}).get("cpu", "?")
            (n,) = n_diff
            same = (
                "give records with the same digest"
                if kind == "digest"
                else f"differ from the shipped stage in the same {n} records by the same "
                "amounts in every column"
                if n
                else "are identical to the shipped stage, record for record"
            )
            tail = (
                f"; so those {n} come from the machine that made the shipped stage "
                f"({shipped}), not from the re-runs' kernels"
                if n
                else ""
            )
            moved_caps = len(caps) > 1
            sentences.append(
                f"{where} {same}{tail}."
                + (" The torch CPU capability moved none of its records." if moved_caps else "")
            )
    return sentences


def presets_shown(cfg: Config) -> list[Config]:
    """This preset and the one it is compared with."""
    return [cfg] + ([load_config(cfg.compare_with)] if cfg.compare_with else [])


def verdict_moves(cfg: Config, root: Path) -> dict[str, Any] | None:
    """Every claim of the report whose verdict or value moves when the re-run stage
    replaces the shipped one; ``error`` instead when the report refuses the scratch folder
    (a stage that reads the re-run one is then stale there)."""
    from lander.book.report.claims import build_report

    # the stages after the re-run one are stale in the scratch copy only because their
    # input was re-run: they are read as shipped, so the claims that read the re-run stage
    # move and no other can
    after = tuple(s for s in stages.STAGES if not stages.stage_status(cfg, s, root)["current"])
    try:
        a = build_report(cfg, rng_seed=0)
        b = build_report(cfg, rng_seed=0, root=root, stale_ok=after)
    except artifacts.ArtifactError as exc:
        # e.g. the gap stage reads evaluate: with the re-run in its place it is stale, and
        # the report refuses stale stages rather than grade them
        return {"error": str(exc).splitlines()[0] + " " + " ".join(str(exc).split()[-40:])}
    a, b = a.set_index("key"), b.set_index("key")
    moved = []
    for key in a.index:
        va, vb = a.loc[key, "verdict"], b.loc[key, "verdict"] if key in b.index else None
        oa, ob = a.loc[key].get("ours"), b.loc[key].get("ours") if key in b.index else None
        if va != vb or str(oa) != str(ob):
            moved.append({"key": key, "verdict": [va, vb], "ours": [str(oa), str(ob)]})
    return {"claims": int(len(a)), "moved": moved, "read_as_shipped": list(after)}
