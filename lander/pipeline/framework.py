"""The stage framework: a registry of stages, each a function of a config with the config
sections it depends on and its input stages; staleness; provenance.

A stage writes its artifacts into ``data/<preset>/<stage>/`` with a ``provenance.json``
and is *current* only while its config hash (over the sections it depends on) and the
provenance of its inputs match, recursively, and its files still have the checksums its
provenance records (otherwise it is *modified*). An input's fingerprint is the hash of its
``provenance.json``, which holds those checksums, so a stage run from other input files
is stale.

A stage runs under the lock of its folder (:func:`lander.artifacts.run_lock`): a second
run of the same stage on the same data is refused at once, naming the holder's pid.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lander import artifacts
from lander.config import Config
from lander.hashing import config_hash, section_hash


@dataclass(frozen=True)
class Stage:
    """A stage: its function, the config sections it depends on and its input stages."""

    name: str
    sections: tuple[str, ...]
    inputs: tuple[str, ...]
    run: Callable[..., dict[str, Any]]
    description: str
    #: ``stale(cfg, root)``: why the stage's artifacts are out of date although its
    #: provenance matches (e.g. a cache format its tasks were written in), else None
    stale: Callable[[Config, Path | None], str | None] | None = None


#: The pipeline's stages, in order.
STAGES: dict[str, Stage] = {}
#: Every runnable stage: the pipeline plus stand-alone ones (``eqlm-init``, ``online``).
ALL_STAGES: dict[str, Stage] = {}


def register_stage(
    name: str,
    sections: tuple[str, ...],
    inputs: tuple[str, ...],
    description: str,
    pipeline: bool = True,
    shared_lock: bool = False,
    stale: Callable[[Config, Path | None], str | None] | None = None,
):
    """Register a stage function ``fn(cfg, root=None, **kw)``; what is registered (and
    returned) runs it holding the lock of the stage's folder. ``shared_lock``: runs of the
    stage may overlap (pretraining, whose runs lock each seed they train instead).
    ``stale``: the stage's own check of what its provenance cannot show (see
    :class:`Stage`)."""

    def deco(fn):
        @functools.wraps(fn)
        def run(cfg: Config, root: Path | None = None, **kw: Any) -> dict[str, Any]:
            with stage_lock(cfg, name, root, shared=shared_lock):
                return fn(cfg, root, **kw)

        stage = Stage(name, sections, inputs, run, description, stale)
        ALL_STAGES[name] = stage
        if pipeline:
            STAGES[name] = stage
        return run

    return deco


def stage_lock(cfg: Config, stage: str, root: Path | None = None, *, shared: bool = False):
    """The lock of a stage's folder (a context manager; :func:`lander.artifacts.run_lock`):
    refused at once with ``stage X is being run by pid N`` while another run holds it."""
    return artifacts.run_lock(stage_path(cfg, stage, root), f"stage {stage}", shared=shared)


def running(cfg: Config, stage: str, root: Path | None = None) -> str | None:
    """``"pid N"`` of a run of the stage in progress, else None (reads only)."""
    return artifacts.lock_holder(stage_path(cfg, stage, root))


def pool_options(cfg: Config) -> dict[str, Any]:
    """How a stage's independent pieces run (``run`` section: never part of a result)."""
    return {
        "workers": cfg.run.workers,
        "backend": cfg.run.backend,
        "address": cfg.run.address or None,
    }


def stage_path(cfg: Config, stage: str, root: Path | None = None) -> Path:
    """Folder of a stage's artifacts for this config's preset."""
    return artifacts.stage_dir(cfg.preset, stage, root)


def stage_hash(cfg: Config, stage: str) -> str:
    """Hash of the config sections the stage depends on."""
    return section_hash(cfg, ALL_STAGES[stage].sections)


def input_fingerprints(cfg: Config, stage: str, root: Path | None) -> dict[str, str]:
    out = {}
    for name in ALL_STAGES[stage].inputs:
        prov = stage_path(cfg, name, root) / "provenance.json"
        if not prov.exists():
            raise artifacts.ArtifactError(
                f"stage {stage!r} needs stage {name!r}, which has no artifacts at {prov.parent}; "
                f"run `lander run {name} --preset {cfg.preset}` first"
            )
        out[name] = artifacts.file_hash(prov)
    return out


#: Each stage's status, once per build (:func:`status_once`); None outside one.
_STATUS_CACHE: dict[tuple, Any] | None = None


def _forget_statuses(_path: Path) -> None:
    if _STATUS_CACHE is not None:
        _STATUS_CACHE.clear()


artifacts.AFTER_WRITE.append(_forget_statuses)


@contextlib.contextmanager
def status_once() -> Iterator[None]:
    """Within it, each stage's status (:func:`stage_status`) and each value of
    :func:`once` is computed once, not again at every reader: a build asks about the same
    stages dozens of times, each time hashing their files. Any write through
    :mod:`lander.artifacts` forgets everything known, so a stage that runs inside is never
    read stale. Nested uses share the outermost cache."""
    global _STATUS_CACHE
    outer = _STATUS_CACHE
    if outer is None:
        _STATUS_CACHE = {}
    try:
        yield
    finally:
        if outer is None:
            _STATUS_CACHE = None


def remember_statuses() -> None:
    """:func:`status_once` for the rest of this process (a notebook's kernel, which reads
    the stages for all its cells; writes still forget what is known)."""
    global _STATUS_CACHE
    if _STATUS_CACHE is None:
        _STATUS_CACHE = {}


def once(key: tuple, compute: Callable[[], Any]) -> Any:
    """``compute()``, remembered under ``key`` inside :func:`status_once` (computed every
    time outside it)."""
    if _STATUS_CACHE is None:
        return compute()
    if key not in _STATUS_CACHE:
        _STATUS_CACHE[key] = compute()
    return _STATUS_CACHE[key]


def stage_status(cfg: Config, stage: str, root: Path | None = None) -> dict[str, Any]:
    """Whether a stage's artifacts exist and are current, and why not (once per
    :func:`status_once`)."""
    key = ("stage_status", cfg.preset, stage, str(root), config_hash(cfg))
    return copy.deepcopy(once(key, lambda: _stage_status(cfg, stage, root)))


def _stage_status(cfg: Config, stage: str, root: Path | None = None) -> dict[str, Any]:
    prov_path = stage_path(cfg, stage, root) / "provenance.json"
    if not prov_path.exists():
        return {"stage": stage, "exists": False, "current": False, "reason": "missing"}
    prov = artifacts.load_json(prov_path)
    want = stage_hash(cfg, stage)
    if prov.get("config_hash") != want:
        return {
            "stage": stage,
            "exists": True,
            "current": False,
            "config_hash": prov.get("config_hash"),
            "reason": f"config hash {prov.get('config_hash')} != current {want}",
        }
    if "outputs" not in prov:
        return {
            "stage": stage,
            "exists": True,
            "current": False,
            "config_hash": want,
            "reason": (
                "its provenance.json has no checksums of its files (written before they "
                f"were recorded); add them with `lander checksum --preset {cfg.preset}`"
            ),
        }
    changed = artifacts.changed_outputs(prov_path.parent, prov["outputs"])
    if changed:
        shown = "; ".join(f"{stage}/{c}" for c in changed[:3])
        if len(changed) > 3:
            shown += f"; and {len(changed) - 3} more"
        return {
            "stage": stage,
            "exists": True,
            "current": False,
            "modified": changed,
            "config_hash": want,
            "reason": f"modified: {shown}",
        }
    own = ALL_STAGES[stage].stale
    why = own(cfg, root) if own is not None else None
    if why is not None:
        return {
            "stage": stage,
            "exists": True,
            "current": False,
            "config_hash": want,
            "reason": why,
        }
    for name in ALL_STAGES[stage].inputs:
        ip = stage_path(cfg, name, root) / "provenance.json"
        if not ip.exists():
            return {
                "stage": stage,
                "exists": True,
                "current": False,
                "config_hash": want,
                "reason": f"input {name!r} is missing",
            }
        if prov.get("inputs", {}).get(name) != artifacts.file_hash(ip):
            return {
                "stage": stage,
                "exists": True,
                "current": False,
                "config_hash": want,
                "reason": f"input {name!r} changed since this stage ran",
            }
        upstream = stage_status(cfg, name, root)
        if not upstream["current"]:
            return {
                "stage": stage,
                "exists": True,
                "current": False,
                "config_hash": want,
                "reason": f"input {name!r} is stale ({upstream['reason']})",
            }
    return {
        "stage": stage,
        "exists": True,
        "current": True,
        "config_hash": want,
        "reason": "current",
        "wall_time_s": prov.get("wall_time_s"),
    }


def require_current(cfg: Config, stage: str, root: Path | None = None) -> Path:
    """The stage's folder, or :class:`ArtifactError` saying what is missing or stale."""
    st = stage_status(cfg, stage, root)
    if not st["current"]:
        raise artifacts.ArtifactError(
            f"stage {stage!r} of preset {cfg.preset!r} is not current ({st['reason']}); "
            f"recompute it with `lander run {stage} --preset {cfg.preset}`"
        )
    return stage_path(cfg, stage, root)


def write_provenance(
    cfg: Config,
    stage: str,
    root: Path | None,
    started: str,
    t0: float,
    inputs: dict[str, str],
    extra: dict[str, Any] | None = None,
    **kw: Any,
) -> dict[str, Any]:
    prov = artifacts.provenance(
        stage=stage,
        preset=cfg.preset,
        config_hash=stage_hash(cfg, stage),
        config={s: cfg.to_dict()[s] for s in ALL_STAGES[stage].sections},
        inputs=inputs,
        started=started,
        wall_time_s=time.perf_counter() - t0,
        # last of all, so that they are of the files as the stage leaves them
        outputs=artifacts.output_checksums(stage_path(cfg, stage, root)),
        extra={"scale_note": cfg.scale_note, **(extra or {})},
        **kw,
    )
    artifacts.save_json(stage_path(cfg, stage, root) / "provenance.json", prov)
    return prov


@dataclass
class StageRun:
    """One run of a stage, the boilerplate every stage shares: created at the start (its
    clock, and the fingerprints of its inputs, which must exist), finished by
    :meth:`finish`, which writes the stage's provenance."""

    cfg: Config
    stage: str
    root: Path | None = None
    started: str = field(default_factory=artifacts.now_iso)
    t0: float = field(default_factory=time.perf_counter)
    inputs: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        self.inputs = input_fingerprints(self.cfg, self.stage, self.root)

    @property
    def out(self) -> Path:
        """The stage's folder."""
        return stage_path(self.cfg, self.stage, self.root)

    def finish(self, *, extra: dict[str, Any] | None = None, **kw: Any) -> dict[str, Any]:
        """Write ``provenance.json`` (seeds, episodes, ... in ``kw``) and return it."""
        return write_provenance(
            self.cfg, self.stage, self.root, self.started, self.t0, self.inputs, extra, **kw
        )


# ---------------------------------------------------------------------------------------
# Adding checksums to artifacts written before they were recorded
# ---------------------------------------------------------------------------------------


def stage_order() -> list[str]:
    """Every registered stage, each after its inputs."""
    order: list[str] = []

    def visit(name: str) -> None:
        if name in order:
            return
        for dep in ALL_STAGES[name].inputs:
            visit(dep)
        order.append(name)

    for name in ALL_STAGES:
        visit(name)
    return order


def _previous_fingerprints(prov: dict[str, Any]) -> list[str]:
    return [m["previous_fingerprint"] for m in prov.get("migrations", [])]


def add_checksums(cfg: Config, root: Path | None = None) -> list[tuple[str, str]]:
    """Record the checksums of the files of every finished stage whose provenance has none
    (artifacts written before checksums were recorded), without recomputing anything;
    returns ``(stage, what was done)`` for every stage, in pipeline order.

    A stage gets its checksums only while it is current in every other respect: its
    config hash matches and each input's provenance is the one it was run from. Adding
    checksums to an input changes its ``provenance.json`` and so its fingerprint; the
    stage records the fingerprint it replaces (``migrations``), and a stage run from that
    input before the change has its input fingerprint brought up to date here (the
    input's files are unchanged). A stage that is stale for any other reason, that has
    checksums already, or that has no ``provenance.json`` (never run, or still running) is
    left exactly as it is. The files are taken as they are: run ``lander verify``
    afterwards to re-derive what they hold.
    """
    done: list[tuple[str, str]] = []
    for name in stage_order():
        folder = stage_path(cfg, name, root)
        prov_path = folder / artifacts.PROVENANCE_NAME
        if not prov_path.exists():
            done.append((name, "no provenance.json (not run, or not finished): nothing to do"))
            continue
        # a run of this code holds the lock (and created its file): never sum a folder mid-run
        with artifacts.run_lock(folder, f"stage {name}", create=False):
            done.append((name, _add_stage_checksums(cfg, name, root, prov_path)))
    return done


def _add_stage_checksums(cfg: Config, name: str, root: Path | None, prov_path: Path) -> str:
    prov = artifacts.load_json(prov_path)
    if prov.get("config_hash") != stage_hash(cfg, name):
        return f"stale (config hash {prov.get('config_hash')}): left as it is; recompute it"
    relinked = {}
    for dep in ALL_STAGES[name].inputs:
        dep_path = stage_path(cfg, dep, root) / artifacts.PROVENANCE_NAME
        if not dep_path.exists():
            return f"stale (input {dep!r} is missing): left as it is"
        if not stage_status(cfg, dep, root)["current"]:
            return f"stale (input {dep!r} is not current): left as it is"
        recorded, now = prov.get("inputs", {}).get(dep), artifacts.file_hash(dep_path)
        if recorded == now:
            continue
        if recorded not in _previous_fingerprints(artifacts.load_json(dep_path)):
            return f"stale (input {dep!r} changed since it ran): left as it is; recompute it"
        relinked[dep] = now
    if "outputs" in prov and not relinked:
        st = stage_status(cfg, name, root)
        return "has checksums: " + ("current" if st["current"] else st["reason"])
    what = []
    if relinked:
        prov["inputs"] = {**prov.get("inputs", {}), **relinked}
        what.append(f"input fingerprints of {sorted(relinked)} brought up to date")
    if "outputs" not in prov:
        prov["outputs"] = artifacts.output_checksums(prov_path.parent)
        n = len(prov["outputs"])
        what.append(f"checksums of its {n} file{'' if n == 1 else 's'} added")
    prov["migrations"] = [
        *prov.get("migrations", []),
        {
            "at": artifacts.now_iso(),
            "did": "; ".join(what),
            "previous_fingerprint": artifacts.file_hash(prov_path),
        },
    ]
    artifacts.save_json(prov_path, prov)
    return "; ".join(what)
