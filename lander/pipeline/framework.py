"""The stage framework: a registry of stages, each a function of a config with the config
sections it depends on and its input stages; staleness; provenance.

A stage writes its artifacts into ``data/<preset>/<stage>/`` with a ``provenance.json``
and is *current* only while its config hash (over the sections it depends on) and the
provenance of its inputs match, recursively.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lander import artifacts
from lander.config import Config, section_hash


@dataclass(frozen=True)
class Stage:
    """A stage: its function, the config sections it depends on and its input stages."""

    name: str
    sections: tuple[str, ...]
    inputs: tuple[str, ...]
    run: Callable[..., dict[str, Any]]
    description: str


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
):
    def deco(fn):
        stage = Stage(name, sections, inputs, fn, description)
        ALL_STAGES[name] = stage
        if pipeline:
            STAGES[name] = stage
        return fn

    return deco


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


def stage_status(cfg: Config, stage: str, root: Path | None = None) -> dict[str, Any]:
    """Whether a stage's artifacts exist and are current, and why not."""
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
