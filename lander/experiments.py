"""The experiment stages of paper sections 3.2 and 4, each a function of a config.

Every stage reads the artifacts of earlier stages, writes its own into
``data/<preset>/<stage>/`` with a ``provenance.json``, and is *current* only while its
config hash (over the config sections it depends on) and the provenance of its inputs
match. The flow (nothing flows backwards)::

    demos -> pretrain -> select -> pareto -> offline -> evaluate -> trajectory
                                                     \\-> timing
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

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


STAGES: dict[str, Stage] = {}


def _stage(name: str, sections: tuple[str, ...], inputs: tuple[str, ...], description: str):
    def deco(fn):
        STAGES[name] = Stage(name, sections, inputs, fn, description)
        return fn

    return deco


def stage_path(cfg: Config, stage: str, root: Path | None = None) -> Path:
    """Folder of a stage's artifacts for this config's preset."""
    return artifacts.stage_dir(cfg.preset, stage, root)


def stage_hash(cfg: Config, stage: str) -> str:
    """Hash of the config sections the stage depends on."""
    return section_hash(cfg, STAGES[stage].sections)


def _input_fingerprints(cfg: Config, stage: str, root: Path | None) -> dict[str, str]:
    out = {}
    for name in STAGES[stage].inputs:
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
        return {"stage": stage, "exists": True, "current": False, "config_hash": prov.get(
            "config_hash"), "reason": f"config hash {prov.get('config_hash')} != current {want}"}
    for name in STAGES[stage].inputs:
        ip = stage_path(cfg, name, root) / "provenance.json"
        if not ip.exists():
            return {"stage": stage, "exists": True, "current": False, "config_hash": want,
                    "reason": f"input {name!r} is missing"}
        if prov.get("inputs", {}).get(name) != artifacts.file_hash(ip):
            return {"stage": stage, "exists": True, "current": False, "config_hash": want,
                    "reason": f"input {name!r} changed since this stage ran"}
        upstream = stage_status(cfg, name, root)
        if not upstream["current"]:
            return {"stage": stage, "exists": True, "current": False, "config_hash": want,
                    "reason": f"input {name!r} is stale ({upstream['reason']})"}
    return {"stage": stage, "exists": True, "current": True, "config_hash": want,
            "reason": "current", "wall_time_s": prov.get("wall_time_s")}


def require_current(cfg: Config, stage: str, root: Path | None = None) -> Path:
    """The stage's folder, or :class:`ArtifactError` saying what is missing or stale."""
    st = stage_status(cfg, stage, root)
    if not st["current"]:
        raise artifacts.ArtifactError(
            f"stage {stage!r} of preset {cfg.preset!r} is not current ({st['reason']}); "
            f"recompute it with `lander run {stage} --preset {cfg.preset}`"
        )
    return stage_path(cfg, stage, root)


def _write_provenance(cfg: Config, stage: str, root: Path | None, started: str, t0: float,
                      inputs: dict[str, str], **kw: Any) -> dict[str, Any]:
    prov = artifacts.provenance(
        stage=stage,
        preset=cfg.preset,
        config_hash=stage_hash(cfg, stage),
        config={s: cfg.to_dict()[s] for s in STAGES[stage].sections},
        inputs=inputs,
        started=started,
        wall_time_s=time.perf_counter() - t0,
        extra={"scale_note": cfg.scale_note},
        **kw,
    )
    artifacts.save_json(stage_path(cfg, stage, root) / "provenance.json", prov)
    return prov


# ---------------------------------------------------------------------------------------
# demos
# ---------------------------------------------------------------------------------------


@_stage("demos", ("env", "demos"), (), "optimal-control demonstrations and random-action memory")
def run_demos(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """Solve the optimal-control problems, track them with discrete actions, keep landers;
    build the random-action memory. Writes demonstrations.npz, random_memory.npz,
    demo_stats.json."""
    from lander import demos

    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "demos", root)
    out = stage_path(cfg, "demos", root)
    memory, stats = demos.build_demonstration_memory(cfg)
    random_memory, rstats = demos.build_random_memory(cfg)
    memory.save(out / "demonstrations.npz")
    random_memory.save(out / "random_memory.npz")
    artifacts.save_json(out / "demo_stats.json", {"demonstrations": stats, "random": rstats})
    return _write_provenance(
        cfg, "demos", root, started, t0, inputs, seeds=[cfg.demos.seed],
        episodes={"initial_conditions": cfg.demos.n_demos, "demo_transitions": len(memory),
                  "random_transitions": len(random_memory)},
    )


def load_memories(cfg: Config, root: Path | None = None):
    """(demonstration memory, random-action memory) of a current demos stage."""
    from lander.replay import Transitions

    d = require_current(cfg, "demos", root)
    return Transitions.load(d / "demonstrations.npz"), Transitions.load(d / "random_memory.npz")


# ---------------------------------------------------------------------------------------
# pretrain
# ---------------------------------------------------------------------------------------


def _pretrain_one(cfg: Config, seed: int, out_dir: str, demos_path: str, resume: bool,
                  stop_after: int | None, progress: bool) -> dict[str, Any]:
    from lander.dqn import train_seed
    from lander.replay import Transitions

    t0 = time.perf_counter()
    log = train_seed(cfg, seed, Transitions.load(Path(demos_path)), Path(out_dir),
                     resume=resume, stop_after=stop_after, progress=progress)
    return {"seed": seed, "episodes_done": len(log["reward"]),
            "wall_time_s": time.perf_counter() - t0}


@_stage("pretrain", ("env", "demos", "dqn"), ("demos",), "DQN pretraining with demonstrations")
def run_pretrain(cfg: Config, root: Path | None = None, *, seeds: list[int] | None = None,
                 resume: bool = False, stop_after: int | None = None, progress: bool = False,
                 **_: Any) -> dict[str, Any]:
    """Pretrain every seed (parallel processes, one thread each). The stage is complete,
    and gets its provenance, when every seed of ``cfg.dqn.seeds`` has finished."""
    from lander.dqn import PRETRAIN_SECTIONS, seed_dir

    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "pretrain", root)
    require_current(cfg, "demos", root)
    out = stage_path(cfg, "pretrain", root)
    seeds = list(cfg.dqn.seeds if seeds is None else seeds)
    unknown = sorted(set(seeds) - set(cfg.dqn.seeds))
    if unknown:
        raise ValueError(f"seeds {unknown} are not in dqn.seeds {list(cfg.dqn.seeds)}")
    from lander.parallel import run_tasks

    demos_path = str(stage_path(cfg, "demos", root) / "demonstrations.npz")
    tasks = []
    for s in seeds:
        if (seed_dir(out, s) / "qnet.pt").exists() and (seed_dir(out, s) / "log.npz").exists():
            meta = artifacts.load_json(seed_dir(out, s) / "seed.json")
            if meta["config_hash"] == section_hash(cfg, PRETRAIN_SECTIONS):
                continue  # this seed is finished
        tasks.append(dict(cfg=cfg, seed=s, out_dir=str(out), demos_path=demos_path,
                          resume=resume, stop_after=stop_after, progress=progress))
    results = run_tasks(_pretrain_one, tasks, cfg.run.workers)
    finished = [s for s in cfg.dqn.seeds if (seed_dir(out, s) / "qnet.pt").exists()]
    summary = {"ran": results, "finished_seeds": finished}
    if len(finished) == len(cfg.dqn.seeds):
        walls = {}
        for s in finished:
            walls[s] = artifacts.load_json(seed_dir(out, s) / "seed.json").get(
                "wall_time_s_last_piece")
        summary["provenance"] = _write_provenance(
            cfg, "pretrain", root, started, t0, inputs, seeds=list(cfg.dqn.seeds),
            episodes={"per_seed": cfg.dqn.episodes, "epsilon_episodes": cfg.dqn.epsilon_episodes,
                      "epsilon_ratio": cfg.dqn.epsilon_ratio},
        )
    return summary


def load_pretrain_logs(cfg: Config, root: Path | None = None) -> dict[int, dict[str, np.ndarray]]:
    """Per-seed pretraining logs of a current pretrain stage."""
    from lander.dqn import seed_dir

    d = require_current(cfg, "pretrain", root)
    return {s: artifacts.load_npz(seed_dir(d, s) / "log.npz") for s in cfg.dqn.seeds}
