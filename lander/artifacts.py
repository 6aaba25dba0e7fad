"""Atomic artifact files, provenance records and staleness.

Every stage writes to ``data/<preset>/<stage>/``: its files plus ``provenance.json``
(stage, preset, the stage's config hash, input artifact hashes, seeds, episode counts,
git commit, package versions, hardware, wall time). All writes go to a temporary file in
the same folder, are flushed to disk and then renamed over the target, so an interrupted
run leaves either the old file or the new one, never a torn one.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import io
import json
import os
import platform
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
DATA_ROOT = Path(os.environ.get("LANDER_DATA", REPO_ROOT / "data"))


class ArtifactError(RuntimeError):
    """A missing, corrupt or stale artifact."""


def stage_dir(preset: str, stage: str, root: Path | None = None) -> Path:
    """``data/<preset>/<stage>/`` (not created)."""
    return (root or DATA_ROOT) / preset / stage


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_bytes(path: Path, data: bytes) -> None:
    """Atomically write ``data`` to ``path``."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def save_json(path: Path, obj: Any) -> None:
    """Atomically write ``obj`` as indented, key-sorted JSON."""
    write_bytes(
        path, (json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n").encode()
    )


def load_json(path: Path) -> Any:
    """Read JSON, raising :class:`ArtifactError` when missing or corrupt."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError as exc:
        raise ArtifactError(f"missing artifact {path}") from exc
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"corrupt JSON artifact {path}: {exc}") from exc


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Atomically write a compressed npz (no pickled objects)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes(path, buf.getvalue())


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """Read an npz fully into memory; :class:`ArtifactError` when missing or corrupt."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError as exc:
        raise ArtifactError(f"missing artifact {path}") from exc
    except Exception as exc:  # zipfile/pickle errors: the file is damaged
        raise ArtifactError(f"corrupt npz artifact {path}: {exc}") from exc


def save_torch(path: Path, obj: Any) -> None:
    """Atomically ``torch.save`` a state dict (tensors, numbers, strings, containers)."""
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes(path, buf.getvalue())


def load_torch(path: Path) -> Any:
    """``torch.load(weights_only=True)``; :class:`ArtifactError` when missing or corrupt."""
    import torch

    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except FileNotFoundError as exc:
        raise ArtifactError(f"missing checkpoint {path}") from exc
    except Exception as exc:
        raise ArtifactError(f"corrupt or unsafe checkpoint {path}: {exc}") from exc


def file_hash(path: Path) -> str:
    """SHA-256 (16 hex digits) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


# ---------------------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------------------


def git_state() -> dict[str, Any]:
    """Current commit and whether the tree has uncommitted changes (None outside git)."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no", "--", "lander"],
                cwd=REPO_ROOT,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
        return {"commit": commit, "dirty": dirty}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape the numbers."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("lander", "numpy", "scipy", "torch", "gymnasium", "casadi", "pandas"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def hardware() -> dict[str, Any]:
    """CPU model, core count and OS of this machine."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "system": f"{platform.system()} {platform.release()}",
    }


def now_iso() -> str:
    """UTC time, ISO 8601."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def provenance(
    *,
    stage: str,
    preset: str,
    config_hash: str,
    config: dict[str, Any],
    inputs: dict[str, str] | None = None,
    seeds: list[int] | None = None,
    episodes: dict[str, Any] | None = None,
    started: str,
    wall_time_s: float,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The provenance record of one stage's artifact."""
    return {
        "stage": stage,
        "preset": preset,
        "config_hash": config_hash,
        "config": config,
        "inputs": inputs or {},
        "seeds": seeds or [],
        "episodes": episodes or {},
        "git": git_state(),
        "versions": package_versions(),
        "hardware": hardware(),
        "started": started,
        "finished": now_iso(),
        "wall_time_s": round(float(wall_time_s), 3),
        **(extra or {}),
    }


# ---------------------------------------------------------------------------------------
# Per-episode records
# ---------------------------------------------------------------------------------------


def save_records(path: Path, df) -> None:
    """Write a per-episode table (pandas DataFrame) as an npz of columns, exactly.

    String columns (such as ``end_reason``) are stored as fixed-width unicode arrays, so
    no pickle is needed to read them back.
    """
    arrays = {}
    for col in df.columns:
        values = df[col].to_numpy()
        if values.dtype == object:
            values = values.astype(str)
        arrays[col] = values
    arrays["__columns__"] = np.array(list(df.columns), dtype=str)
    save_npz(path, arrays)


def load_records(path: Path):
    """Read a table written by :func:`save_records` (column order preserved)."""
    import pandas as pd

    arrays = load_npz(path)
    cols = [str(c) for c in arrays.pop("__columns__")]
    return pd.DataFrame({c: arrays[c] for c in cols})
