"""The provenance chapter's tables: every stage's artifacts, the notebooks of the last
build, this machine beside the recording one, and the commands that recompute each stage."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from lander import artifacts
from lander.book.kit.datafiles import BOOK_DIR
from lander.config import Config
from lander.pipeline import stages

# ---------------------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------------------

#: Where the notebooks' sources are, and where the book build writes the executed ones.
NOTEBOOK_DIR = artifacts.REPO_ROOT / "notebooks"
EXECUTED_DIR = BOOK_DIR / "notebooks"


def execution_record() -> dict[str, Any]:
    """Durations and parameters of the notebooks of the last build (provenance chapter),
    from ``book/notebooks/execution.json`` (written by :mod:`lander.book.build`)."""
    p = EXECUTED_DIR / "execution.json"
    return json.loads(p.read_text()) if p.exists() else {"notebooks": []}


_KEY_PACKAGES = ("python", "numpy", "scipy", "torch", "gymnasium", "casadi", "pandas")


def _join(d: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in d.items())


def provenance_table(
    cfg: Config, *, root: Path | None = None, allow_missing: bool = False
) -> pd.DataFrame:
    """One row per stage artifact, from its ``provenance.json``.

    Columns: stage, status ('current' or 'stale: why'), preset, config_hash, inputs, seeds,
    episodes, git_commit (12 digits), git_dirty, versions (key packages), hardware, started,
    finished, wall_time_s.

    Raises:
        ArtifactError: if a stage has no artifact (unless ``allow_missing``, which gives it a
            row with status 'missing').
    """
    rows, missing = [], []
    for stage in stages.STAGES:
        st = stages.stage_status(cfg, stage, root)
        if not st["exists"]:
            missing.append(stage)
            rows.append({"stage": stage, "status": "missing"})
            continue
        prov = artifacts.load_json(stages.stage_path(cfg, stage, root) / "provenance.json")
        git = prov.get("git", {})
        versions = prov.get("versions", {})
        hw = prov.get("hardware", {})
        rows.append(
            {
                "stage": stage,
                "status": "current" if st["current"] else f"stale: {st['reason']}",
                "preset": prov.get("preset"),
                "config_hash": prov.get("config_hash"),
                "inputs": _join(prov.get("inputs", {})),
                "seeds": ", ".join(str(s) for s in prov.get("seeds", [])),
                "episodes": _join(prov.get("episodes", {})),
                "git_commit": (git.get("commit") or "")[:12] or None,
                "git_dirty": git.get("dirty"),
                "versions": _join({k: versions[k] for k in _KEY_PACKAGES if k in versions}),
                "hardware": f"{hw.get('cpu', '?')}, {hw.get('cores', '?')} cores, "
                f"{hw.get('system', '?')}" + kernels_text(hw),
                "started": prov.get("started"),
                "finished": prov.get("finished"),
                "wall_time_s": prov.get("wall_time_s"),
            }
        )
    if missing and not allow_missing:
        raise artifacts.ArtifactError(
            f"preset {cfg.preset!r} has no artifacts for stages {missing}; run "
            + "; ".join(f"`lander run {s} --preset {cfg.preset}`" for s in missing)
        )
    columns = [
        "stage", "status", "preset", "config_hash", "inputs", "seeds", "episodes", "git_commit",
        "git_dirty", "versions", "hardware", "started", "finished", "wall_time_s",
    ]  # fmt: skip
    return pd.DataFrame(rows).reindex(columns=columns)


def notebook_table(record: dict[str, Any] | None = None) -> pd.DataFrame:
    """Notebooks of the last book build: notebook, preset, papermill parameters (JSON) and
    duration (s), from :func:`execution_record` (or ``record``)."""
    if record is None:
        record = execution_record()
    rows = [
        {
            "notebook": nb.get("notebook"),
            "preset": record.get("preset"),
            "parameters": json.dumps(nb.get("parameters", {}), sort_keys=True),
            "duration_s": nb.get("duration_s"),
        }
        for nb in record.get("notebooks", [])
    ]
    return pd.DataFrame(rows, columns=["notebook", "preset", "parameters", "duration_s"])


def libraries_text(libraries: list[dict[str, Any]]) -> str:
    """threadpoolctl's libraries (:func:`lander.artifacts.numeric_libraries`) in a line:
    ``openblas 0.3.31 (core Haswell, pthreads); openmp libgomp``."""
    parts = []
    for lib in libraries:
        detail = ", ".join(
            x
            for x in (
                f"core {lib['architecture']}" if lib.get("architecture") else "",
                lib.get("threading_layer", ""),
            )
            if x
        )
        name = f"{lib.get('internal_api', '?')} {lib.get('version') or lib.get('prefix', '')}"
        parts.append(f"{name} ({detail})" if detail else name)
    return "; ".join(parts)


def _value_text(value: Any) -> Any:
    if isinstance(value, list) and all(isinstance(v, dict) for v in value):
        return libraries_text(value)
    if isinstance(value, list):
        return " ".join(str(v) for v in value)
    return value


def kernels_text(hw: dict[str, Any]) -> str:
    """The kernel-selecting part of a recorded machine (``cpu_flags``, torch's CPU
    capability, the BLAS core), as an addition to its description; empty for a record
    written before they were recorded (#31)."""
    if "cpu_flags" not in hw:
        return ""
    parts = [f"flags {' '.join(hw['cpu_flags']) or 'none'}"]
    if hw.get("torch_cpu_capability"):
        parts.append(f"torch {hw['torch_cpu_capability']}")
    if hw.get("libraries"):
        parts.append(libraries_text(hw["libraries"]))
    return "; " + "; ".join(parts)


def environment_table(cfg: Config, *, root: Path | None = None) -> pd.DataFrame:
    """Package versions and hardware of this machine beside those recorded by the stages.

    Columns: item, this_machine, recorded (distinct values over the stages' provenance;
    "not recorded" where none has it), same (whether every stage that recorded the item
    recorded this machine's value).
    """
    now: dict[str, Any] = artifacts.package_versions()
    hw = artifacts.hardware()
    now |= {f"hardware.{k}": _value_text(v) for k, v in hw.items()}
    recorded: dict[str, set[str]] = {k: set() for k in now}
    for stage in stages.STAGES:
        p = stages.stage_path(cfg, stage, root) / "provenance.json"
        if not p.exists():
            continue
        prov = artifacts.load_json(p)
        seen = dict(prov.get("versions", {}))
        seen |= {f"hardware.{k}": _value_text(v) for k, v in prov.get("hardware", {}).items()}
        for k in now:
            if k in seen:
                recorded[k].add(str(seen[k]))
    rows = [
        {
            "item": k,
            "this_machine": str(v),
            # kernel details are recorded since #31; older records do not have them
            "recorded": ", ".join(sorted(recorded[k])) or "not recorded",
            "same": recorded[k] <= {str(v)},
        }
        for k, v in now.items()
    ]
    return pd.DataFrame(rows, columns=["item", "this_machine", "recorded", "same"])


def rerun_table(cfg: Config, *, root: Path | None = None) -> pd.DataFrame:
    """How to re-run each stage: the command, what it needs, what it does and how long it
    took last time (s)."""
    rows = []
    for name, stage in stages.STAGES.items():
        st = stages.stage_status(cfg, name, root)
        rows.append(
            {
                "stage": name,
                "command": f"lander run {name} --preset {cfg.preset}",
                "needs": ", ".join(stage.inputs) or "-",
                "what": stage.description,
                "last_wall_time_s": st.get("wall_time_s"),
            }
        )
    return pd.DataFrame(rows)


def pretrain_segments_table(cfg: Config, *, root: Path | None = None) -> pd.DataFrame:
    """Where each piece of each pretraining seed's run ran (``seed.json`` "segments",
    :func:`lander.learn.dqn.run_segment`): episodes, start, CPU, torch and commit; a seed
    trained before the pieces were recorded says so. Empty before any seed finished."""
    from lander.learn.dqn import seed_dir

    out = stages.stage_path(cfg, "pretrain", root)
    rows = []
    for s in cfg.dqn.seeds:
        meta_path = seed_dir(out, s) / "seed.json"
        if not meta_path.exists():
            continue
        segments = artifacts.load_json(meta_path).get("segments") or [
            {"from_episode": 0, "to_episode": cfg.dqn.episodes, "recorded": False}
        ]
        for g in segments:
            recorded = g.get("recorded", True)
            git = g.get("git") or {}
            commit = (git.get("commit") or "-")[:10] + (" (dirty)" if git.get("dirty") else "")
            rows.append(
                {
                    "seed": s,
                    "episodes": f"{g['from_episode']:,} to {g['to_episode']:,}",
                    "started": g.get("started", "-") if recorded else "not recorded",
                    "CPU": g["hardware"]["cpu"] if recorded else "not recorded",
                    "torch": g["versions"]["torch"] if recorded else "-",
                    "commit": commit if recorded else "-",
                }
            )
    return pd.DataFrame(rows).set_index(["seed", "episodes"]) if rows else pd.DataFrame()
