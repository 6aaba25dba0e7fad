"""``lander verify --full STAGE``: re-run a whole stage on this machine from the shipped
inputs, compare it with the shipped records episode by episode, and keep the result as a
small record named by this machine's CPU (chapter 13).

The stage runs into a scratch data folder holding copies of every other stage of the
preset (its inputs, and the stages the report reads), so nothing shipped is touched. The
comparison is of the per-episode records (``episodes.npz`` and every other record file of
the stage): identical episodes, and for each other one the columns that differ and by how
much; then how the stage's summary (per-agent medians) moves and, through a function of
the book layer, every claim verdict of the report. Per-episode records say which episodes
part, not at which step: re-flying one with its trace shows that. Whether two machines
agree bit for bit is decided by the kernels they run (``cpu_flags``, torch's CPU
capability and the BLAS core in :func:`lander.artifacts.hardware`), so the record carries
them.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.config import Config
from lander.pipeline import stages

#: The columns that name one episode in a stage's records.
KEY_COLUMNS = ("agent", "agent_seed", "init_seed", "variant", "pair", "run", "episode")
#: Where the records of re-runs go, under the preset's data folder.
RERUNS = "reruns"


def cpu_slug(hw: dict[str, Any] | None = None) -> str:
    """A file name for this machine's kernels: the CPU model and its widest vector set,
    e.g. ``amd-epyc-avx512``."""
    hw = artifacts.hardware() if hw is None else hw
    flags = hw.get("cpu_flags", [])
    widest = next(
        (f for f in ("amx_tile", "avx512f", "avx2", "avx") if f in flags),
        "generic",
    )
    name = re.sub(r"[^a-z0-9]+", "-", f"{hw.get('cpu', 'cpu')} {widest}".lower()).strip("-")
    return name.replace("avx512f", "avx512").replace("amx-tile", "amx")


def _records(folder: Path) -> dict[str, pd.DataFrame]:
    out = {}
    for path in sorted(folder.glob("*.npz")):
        try:
            out[path.name] = artifacts.load_records(path)
        except (artifacts.ArtifactError, ValueError, KeyError):
            continue  # not a record table (arrays): compared by checksum below
    return out


def compare_records(shipped: pd.DataFrame, rerun: pd.DataFrame) -> dict[str, Any]:
    """Row by row (the same order: every stage writes its records in task order): the
    identical rows, and for each other one its key columns, the columns that differ and
    the largest absolute difference of each numeric one."""
    if len(shipped) != len(rerun) or list(shipped.columns) != list(rerun.columns):
        return {
            "rows": int(len(shipped)),
            "identical": 0,
            "error": f"shapes differ: {shipped.shape} against {rerun.shape}",
        }
    keys = [c for c in KEY_COLUMNS if c in shipped.columns]
    differing = []
    same = np.ones(len(shipped), dtype=bool)
    per_col = {}
    for col in shipped.columns:
        a, b = shipped[col].to_numpy(), rerun[col].to_numpy()
        if a.dtype.kind == "f" and b.dtype.kind == "f":
            eq = (a == b) | (np.isnan(a) & np.isnan(b))
        else:
            eq = a.astype(str) == b.astype(str)
        per_col[col] = eq
        same &= eq
    for i in np.flatnonzero(~same):
        cols = [c for c in shipped.columns if not per_col[c][i]]
        diffs = {}
        for c in cols:
            a, b = shipped[c].iloc[i], rerun[c].iloc[i]
            if isinstance(a, (int, float, np.number)) and isinstance(b, (int, float, np.number)):
                diffs[c] = float(abs(float(a) - float(b)))
        differing.append(
            {
                **{k: _plain(shipped[k].iloc[i]) for k in keys},
                "columns": cols,
                "abs_difference": diffs,
            }
        )
    return {"rows": int(len(shipped)), "identical": int(same.sum()), "differing": differing}


def records_digest(df: pd.DataFrame) -> str:
    """SHA-256 of a record table's values, column by column in order (names, dtypes and
    bytes), so that two re-runs on different machines can be told identical or not without
    either being the shipped one."""
    h = hashlib.sha256()
    for col in df.columns:
        values = df[col].to_numpy()
        h.update(f"{col}:{values.dtype.str}:".encode())
        h.update(values.tobytes() if values.dtype.kind in "biuf" else values.astype(str).tobytes())
    return h.hexdigest()


def _plain(x: Any) -> Any:
    return x.item() if isinstance(x, np.generic) else x


def _medians(df: pd.DataFrame) -> dict[str, float]:
    group = "agent" if "agent" in df.columns else None
    cols = [c for c in ("fuel_used", "k_velocity", "ij_position", "ij_velocity") if c in df]
    if group is None or not cols:
        return {}
    med = df.groupby(group)[cols].median()
    return {f"{a}.{c}": float(med.loc[a, c]) for a in med.index for c in cols}


def full_rerun(
    cfg: Config,
    stage: str,
    *,
    scratch: Path | None = None,
    report: Callable[[Config, Path], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Re-run ``stage`` of ``cfg``'s preset into a scratch data folder and compare it with
    the shipped one (module docstring); ``report(cfg, scratch)``, when given, says how the
    report's claims move with the re-run in place (the book layer's
    :func:`lander.book.chapters.ch13_reproducing.verdict_moves`). Returns the record (written to
    ``data/<preset>/reruns/<stage>-<cpu>.json`` by :func:`write_record`)."""
    if stage not in stages.ALL_STAGES:
        raise artifacts.ArtifactError(f"unknown stage {stage!r}; valid: {list(stages.ALL_STAGES)}")
    shipped_dir = stages.require_current(cfg, stage)
    presets = [cfg.preset] + ([cfg.compare_with] if cfg.compare_with else [])
    with _scratch(scratch) as tmp:
        # every other stage of the preset (and of the one its report compares with), so
        # that the stage's inputs and the report's other stages are the shipped ones
        for preset in presets:
            src = artifacts.stage_dir(preset, stage).parent
            for folder in sorted(src.iterdir()) if src.is_dir() else []:
                skip = folder.name in (RERUNS, "sensitivity") or (
                    preset == cfg.preset and folder.name == stage
                )
                if folder.is_dir() and not skip:
                    shutil.copytree(folder, tmp / preset / folder.name, ignore=_ignore_locks)
        t0 = time.perf_counter()
        stages.ALL_STAGES[stage].run(cfg, tmp, resume=False, progress=False)
        wall = time.perf_counter() - t0
        new_dir = tmp / cfg.preset / stage
        shipped, rerun = _records(shipped_dir), _records(new_dir)
        files = {}
        for name in sorted(set(shipped) | set(rerun)):
            if name in shipped and name in rerun:
                files[name] = compare_records(shipped[name], rerun[name])
                files[name]["rerun_digest"] = records_digest(rerun[name])
            else:
                files[name] = {
                    "error": "only in the " + ("shipped" if name in shipped else "re-run")
                }
        summary = {}
        if "episodes.npz" in shipped and "episodes.npz" in rerun:
            a, b = _medians(shipped["episodes.npz"]), _medians(rerun["episodes.npz"])
            summary = {k: {"shipped": a[k], "rerun": b.get(k)} for k in a}
        verdicts = report(cfg, tmp) if report is not None else None
    rows = sum(f.get("rows", 0) for f in files.values())
    identical = sum(f.get("identical", 0) for f in files.values())
    return {
        "stage": stage,
        "preset": cfg.preset,
        "when": artifacts.now_iso(),
        "git": artifacts.git_state(),
        "hardware": artifacts.hardware(),
        "shipped_hardware": artifacts.load_json(shipped_dir / artifacts.PROVENANCE_NAME).get(
            "hardware", {}
        ),
        "wall_time_s": wall,
        "rows": rows,
        "identical": identical,
        "files": files,
        "medians": summary,
        "verdicts": verdicts,
    }


def _ignore_locks(_dir: str, names: list[str]) -> list[str]:
    return [n for n in names if n == artifacts.LOCK_NAME or n.endswith(".tmp")]


@contextmanager
def _scratch(path: Path | None) -> Iterator[Path]:
    """A scratch data folder: ``path`` itself (kept) or a temporary one (removed)."""
    if path is not None:
        Path(path).mkdir(parents=True, exist_ok=True)
        yield Path(path)
        return
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(tmp)


def record_path(cfg: Config, stage: str, hw: dict[str, Any] | None = None) -> Path:
    """``data/<preset>/reruns/<stage>-<cpu>.json``."""
    return artifacts.stage_dir(cfg.preset, RERUNS) / f"{stage}-{cpu_slug(hw)}.json"


def write_record(cfg: Config, record: dict[str, Any]) -> Path:
    path = record_path(cfg, record["stage"], record["hardware"])
    artifacts.save_json(path, record)
    return path


def load_records(cfg: Config, root: Path | None = None) -> list[dict[str, Any]]:
    """Every recorded re-run of ``cfg``'s preset."""
    folder = artifacts.stage_dir(cfg.preset, RERUNS, root)
    return (
        [artifacts.load_json(p) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []
    )


def record_sentence(rec: dict[str, Any]) -> str:
    """One re-run in words."""
    hw = rec["hardware"]
    diff = [d for f in rec["files"].values() for d in f.get("differing", [])]
    moved = (rec.get("verdicts") or {}).get("moved", [])
    return (
        f"`{rec['stage']}` of `{rec['preset']}` re-run on {hw.get('cpu')} "
        f"({' '.join(hw.get('cpu_flags', []))}; torch {hw.get('torch_cpu_capability')}) in "
        f"{rec['wall_time_s'] / 60:.0f} min: {rec['identical']} of {rec['rows']} records "
        f"identical, {len(diff)} differ; {len(moved)} claim(s) move."
    )
