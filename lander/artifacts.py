"""Atomic artifact files, provenance records and staleness.

Every stage writes to ``data/<preset>/<stage>/``: its files plus ``provenance.json``
(stage, preset, the stage's config hash, input artifact hashes, seeds, episode counts,
git commit, package versions, hardware, wall time). All writes go to a temporary file in
the same folder, are flushed to disk and then renamed over the target, so an interrupted
run leaves either the old file or the new one, never a torn one.

A stage's provenance also records the SHA-256 of every file the stage wrote
(:func:`output_checksums`), so that a file edited or damaged afterwards is found
(:func:`changed_outputs`), as DVC's ``dvc.lock`` does; and a run holds a lock on its
folder (:func:`run_lock`, ``flock``: released by the kernel when the holder dies, so a
dead run never blocks a new one), as Snakemake locks its working directory.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import hashlib
import io
import json
import os
import platform
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
DATA_ROOT = Path(os.environ.get("LANDER_DATA", REPO_ROOT / "data"))


class ArtifactError(RuntimeError):
    """A missing, corrupt or stale artifact."""


class StageBusy(ArtifactError):
    """Another live process holds the lock of the folder a run wants to write."""


def stage_dir(preset: str, stage: str, root: Path | None = None) -> Path:
    """``data/<preset>/<stage>/`` (not created)."""
    return (root or DATA_ROOT) / preset / stage


def _umask() -> int:
    # read where Linux shows it; setting and restoring it is a race with other threads
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Permissions of a new artifact: what ``open`` would give it (``mkstemp`` gives 0600).
_NEW_FILE_MODE = 0o666 & ~_umask()


#: Called with each path :func:`atomic_path` has just written (the stage framework's status
#: cache listens, so that a stage that writes is never read from it stale).
AFTER_WRITE: list[Any] = []


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success. The
    file keeps the permissions of the one it replaces (a new one gets the umask's)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode = _NEW_FILE_MODE
        os.chmod(tmp, mode)
        os.replace(tmp, path)
        for hook in AFTER_WRITE:
            hook(path)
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
    """SHA-256 (16 hex digits) of a file's bytes (the fingerprint of a provenance file)."""
    return sha256_file(path)[:16]


def sha256_file(path: Path) -> str:
    """Full SHA-256 (64 hex digits) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------
# Checksums of a stage's outputs
# ---------------------------------------------------------------------------------------

#: The stage's own record, not one of its outputs.
PROVENANCE_NAME = "provenance.json"
#: Files that are in-progress state, not outputs: a pretraining checkpoint is rewritten
#: every few episodes while a seed trains and deleted when the stage finishes.
IN_PROGRESS_NAMES = frozenset({"checkpoint.pt"})


def _is_output(rel: Path) -> bool:
    # hidden names are the lock files and the temporary files of atomic writes
    if any(part.startswith(".") for part in rel.parts):
        return False
    if rel.name in IN_PROGRESS_NAMES:
        return False
    return rel != Path(PROVENANCE_NAME)


def output_files(folder: Path) -> list[str]:
    """The stage's output files under ``folder``, as sorted POSIX paths relative to it:
    every regular file except ``provenance.json``, hidden files (locks, temporary files of
    atomic writes) and in-progress checkpoints (:data:`IN_PROGRESS_NAMES`)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    out = []
    for path in folder.rglob("*"):
        rel = path.relative_to(folder)
        if path.is_file() and not path.is_symlink() and _is_output(rel):
            out.append(rel.as_posix())
    return sorted(out)


def output_checksums(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every output file under ``folder``
    (:func:`output_files`); recorded in the stage's provenance when it finishes."""
    return {rel: sha256_file(Path(folder) / rel) for rel in output_files(folder)}


def changed_outputs(folder: Path, recorded: dict[str, str]) -> list[str]:
    """What differs between the files under ``folder`` and the checksums ``recorded`` in its
    provenance, one phrase per file (empty when nothing does): a file whose bytes changed,
    a recorded file that is gone, a file that is not among those recorded."""
    folder = Path(folder)
    changes = []
    for rel, digest in sorted(recorded.items()):
        path = folder / rel
        if not path.is_file():
            changes.append(f"{rel} is missing")
        elif sha256_file(path) != digest:
            changes.append(f"{rel} differs from its recorded checksum")
    extra = [rel for rel in output_files(folder) if rel not in recorded]
    changes.extend(f"{rel} is not among the files it wrote" for rel in extra)
    return changes


# ---------------------------------------------------------------------------------------
# One run per folder
# ---------------------------------------------------------------------------------------

#: The lock file in a folder a run writes (hidden, so never an output).
LOCK_NAME = ".lock"
#: How long an attempt to lock retries before giving up: only long enough to outlast the
#: instant `lander status` holds a lock to see whether anyone else does.
LOCK_PATIENCE_S = 0.5


def _kernel_holders(fd: int) -> list[int]:
    """Pids holding an ``flock`` on the file of ``fd``, from Linux's ``/proc/locks`` (empty
    elsewhere, or for a lock held on another host)."""
    st = os.fstat(fd)
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids = []
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return []
    for line in lines:
        parts = line.split()
        # "1: FLOCK  ADVISORY  WRITE 2081 fd:01:123456 0 EOF"; waiters are marked "->"
        if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == dev:
            pids.append(int(parts[4]))
    return sorted(set(pids) - {os.getpid()}) or sorted(set(pids))


def _holder_text(fd: int) -> str:
    """Who holds the lock of ``fd``: the kernel's answer where it has one, else the pid
    (and host) the holder wrote into the file."""
    pids = _kernel_holders(fd)
    if pids:
        return ("pid " if len(pids) == 1 else "pids ") + ", ".join(map(str, pids))
    try:
        text = os.pread(fd, 200, 0).decode(errors="replace").split()
    except OSError:
        return "another process"
    if not text:
        return "another process"
    host = text[1] if len(text) > 1 else ""
    where = f" on host {host}" if host and host != socket.gethostname() else ""
    return f"pid {text[0]}{where}"


@contextlib.contextmanager
def run_lock(
    folder: Path, what: str, *, shared: bool = False, create: bool = True
) -> Iterator[None]:
    """Hold ``folder/.lock`` for the block, or raise :class:`StageBusy` at once saying
    ``{what} is being run by pid N``.

    The lock is an ``flock`` on the file, which the kernel releases when the holding
    process ends however it ends (a ``kill -9`` included), so a dead run never blocks a
    new one and no stale lock needs removing. ``shared`` locks can be held by several
    runs at once (pretraining runs of different seeds) and exclude an exclusive one. The
    holder writes its pid (and host) into the file for the message. With ``create=False``
    a folder without a lock file is not locked: no run of this code has written it.
    """
    folder = Path(folder)
    path = folder / LOCK_NAME
    if create:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    else:
        try:
            fd = os.open(path, os.O_RDWR)
        except FileNotFoundError:
            fd = None
    if fd is None:
        yield
        return
    try:
        mode = (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB
        deadline = time.monotonic() + LOCK_PATIENCE_S
        while True:
            try:
                fcntl.flock(fd, mode)
                break
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise
                if time.monotonic() >= deadline:
                    raise StageBusy(
                        f"{what} is being run by {_holder_text(fd)} (it holds {path}); "
                        "wait for it to finish, or stop that process"
                    ) from None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # closing the only descriptor releases the lock


def lock_holder(folder: Path) -> str | None:
    """Who holds ``folder/.lock`` (``"pid N"``), or None when nobody does; reads only (it
    never creates the file). It takes the lock for an instant to find out, which
    :func:`run_lock`'s short patience absorbs."""
    try:
        fd = os.open(Path(folder) / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return _holder_text(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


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


#: The CPU flags that select the numerical kernels (torch's and the BLAS's dispatch): two
#: machines with the same ones run the same kernels and give the same numbers bit for bit.
KERNEL_FLAGS = (
    "fma",
    "avx",
    "avx2",
    "avx512f",
    "avx512_vnni",
    "avx512_bf16",
    "avx_vnni",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
)


def cpu_flags() -> list[str]:
    """The :data:`KERNEL_FLAGS` this CPU has (from ``/proc/cpuinfo``; empty elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                have = set(line.split(":", 1)[1].split())
                return [f for f in KERNEL_FLAGS if f in have]
    except OSError:
        pass
    return []


def numpy_dispatch() -> list[str] | None:
    """The SIMD targets numpy dispatches to in this process (its ``__cpu_dispatch__`` that
    this CPU has and ``NPY_DISABLE_CPU_FEATURES`` leaves on, e.g. ['X86_V3', 'X86_V4',
    'AVX512_ICL']); None where numpy does not say."""
    try:
        from numpy._core import _multiarray_umath as um
    except ImportError:
        return None
    features = getattr(um, "__cpu_features__", None)
    dispatch = getattr(um, "__cpu_dispatch__", None)
    if features is None or dispatch is None:
        return None
    return [t for t in dispatch if features.get(t)]


def numeric_libraries() -> dict[str, Any]:
    """What runs the arithmetic: torch's CPU capability (its kernel dispatch level), numpy's
    dispatch targets (:func:`numpy_dispatch`) and each
    BLAS/OpenMP library threadpoolctl finds loaded, with its version and core (OpenBLAS's
    ``architecture``: the kernels it picked for this CPU)."""
    out: dict[str, Any] = {}
    try:
        import torch

        out["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    except (ImportError, AttributeError):
        out["torch_cpu_capability"] = None
    out["numpy_dispatch"] = numpy_dispatch()
    try:
        import numpy  # noqa: F401 - loads its BLAS, so that threadpoolctl sees it
        import threadpoolctl

        out["libraries"] = [
            {
                k: lib.get(k)
                for k in ("internal_api", "prefix", "version", "architecture", "threading_layer")
                if lib.get(k) is not None
            }
            for lib in sorted(
                threadpoolctl.threadpool_info(),  # in load order, which varies: sorted
                key=lambda d: (
                    d.get("internal_api", ""),
                    d.get("prefix", ""),
                    d.get("version") or "",
                ),
            )
        ]
    except ImportError:
        out["libraries"] = []
    return out


def hardware() -> dict[str, Any]:
    """CPU model, core count and OS of this machine, the instruction sets that select the
    kernels (:func:`cpu_flags`) and the numerical libraries' kernels
    (:func:`numeric_libraries`): what decides whether another machine matches bit for bit."""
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
        "cpu_flags": cpu_flags(),
        **numeric_libraries(),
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
    outputs: dict[str, str] | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The provenance record of one stage's artifact; ``outputs`` are the checksums of the
    files it wrote (:func:`output_checksums`)."""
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
        "outputs": outputs or {},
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
