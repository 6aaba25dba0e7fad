"""The stages before EQLM: the optimal-control demonstrations (paper section 2.2) and DQN
pretraining (section 2.2, Table 2), and the pretraining logs of the run at another length
that the book sets beside a preset's own (``Config.compare_with``)."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Any

import numpy as np

from lander import artifacts
from lander.config import Config
from lander.pipeline.framework import (
    StageRun,
    pool_options,
    register_stage,
    require_current,
    stage_path,
    stage_status,
)

# ---------------------------------------------------------------------------------------
# demos
# ---------------------------------------------------------------------------------------


@register_stage(
    "demos", ("env", "demos"), (), "optimal-control demonstrations and random-action memory"
)
def run_demos(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """Solve the optimal-control problems, track them with discrete actions, keep landers;
    build the random-action memory. Writes demonstrations.npz, random_memory.npz,
    demo_stats.json."""
    from lander.demos import tracking as demos

    job = StageRun(cfg, "demos", root)
    out = stage_path(cfg, "demos", root)
    memory, stats = demos.build_demonstration_memory(cfg)
    random_memory, rstats = demos.build_random_memory(cfg)
    memory.save(out / "demonstrations.npz")
    random_memory.save(out / "random_memory.npz")
    artifacts.save_json(out / "demo_stats.json", {"demonstrations": stats, "random": rstats})
    return job.finish(
        seeds=[cfg.demos.seed],
        episodes={
            "initial_conditions": cfg.demos.n_demos + cfg.demos.region_demos,
            "demo_transitions": len(memory),
            "random_transitions": len(random_memory),
        },
    )


def load_memories(cfg: Config, root: Path | None = None):
    """(demonstration memory, random-action memory) of a current demos stage."""
    from lander.learn.replay import Transitions

    d = require_current(cfg, "demos", root)
    return Transitions.load(d / "demonstrations.npz"), Transitions.load(d / "random_memory.npz")


# ---------------------------------------------------------------------------------------
# pretrain
# ---------------------------------------------------------------------------------------


def pretrain_one(
    cfg: Config,
    seed: int,
    out_dir: str,
    demos_path: str,
    resume: bool,
    stop_after: int | None,
    progress: bool,
) -> dict[str, Any]:
    from lander.learn.dqn import train_seed
    from lander.learn.replay import Transitions

    t0 = time.perf_counter()
    log = train_seed(
        cfg,
        seed,
        Transitions.load(Path(demos_path)),
        Path(out_dir),
        resume=resume,
        stop_after=stop_after,
        progress=progress,
        log_lines=not progress,
    )
    return {
        "seed": seed,
        "episodes_done": len(log["reward"]),
        "wall_time_s": time.perf_counter() - t0,
    }


@register_stage(
    "pretrain",
    ("env", "demos", "dqn"),
    ("demos",),
    "DQN pretraining with demonstrations",
    shared_lock=True,  # runs of different seeds may overlap; each seed is locked on its own
)
def run_pretrain(
    cfg: Config,
    root: Path | None = None,
    *,
    seeds: list[int] | None = None,
    resume: bool = False,
    stop_after: int | None = None,
    progress: bool = False,
    **_: Any,
) -> dict[str, Any]:
    """Pretrain every seed (parallel processes, one thread each). The stage is complete,
    and gets its provenance, when every seed of ``cfg.dqn.seeds`` has finished."""
    return _run_pretraining(cfg, root, seeds, resume, stop_after, progress)


def _run_pretraining(
    cfg: Config,
    root: Path | None,
    seeds: list[int] | None,
    resume: bool,
    stop_after: int | None,
    progress: bool,
) -> dict[str, Any]:
    """The seeds of ``cfg.dqn`` into ``pretrain/seed_XXX``; provenance once every seed has
    finished and its checkpoint is removed. Each seed it trains is locked
    (``seed_XXX/.lock``) for the run, so a second run of the same seeds is refused at once."""
    from lander.learn.dqn import legacy_seed_hash, seed_config_hash, seed_dir
    from lander.pipeline.parallel import run_tasks

    stage = "pretrain"
    job = StageRun(cfg, stage, root)
    require_current(cfg, "demos", root)
    out = stage_path(cfg, stage, root)
    d = cfg.dqn
    seeds = list(d.seeds if seeds is None else seeds)
    unknown = sorted(set(seeds) - set(d.seeds))
    if unknown:
        raise ValueError(f"seeds {unknown} are not in the stage's seeds {list(d.seeds)}")
    demos_path = str(stage_path(cfg, "demos", root) / "demonstrations.npz")
    # a seed's files depend on what shapes it, not on the list of seeds beside it
    hashes = (seed_config_hash(cfg), legacy_seed_hash(cfg))

    def finished(s: int) -> bool:
        sd = seed_dir(out, s)
        return (
            (sd / "qnet.pt").exists()
            and (sd / "log.npz").exists()
            and artifacts.load_json(sd / "seed.json")["config_hash"] in hashes
        )

    todo = [s for s in seeds if not finished(s)]
    if not todo and stage_status(cfg, stage, root)["current"]:
        # finished and current: writing its provenance again would change its fingerprint
        # and make every stage below it stale (hours of recomputing for a no-op)
        prov = artifacts.load_json(out / "provenance.json")
        return {"ran": [], "finished_seeds": list(d.seeds), "provenance": prov}
    with contextlib.ExitStack() as locks:
        for s in todo:
            locks.enter_context(artifacts.run_lock(seed_dir(out, s), f"stage {stage}"))
        tasks = [
            dict(
                cfg=cfg,
                seed=s,
                out_dir=str(out),
                demos_path=demos_path,
                # a Ray retry of a killed worker finds its checkpoint and must continue it
                resume=resume or cfg.run.backend == "ray",
                stop_after=stop_after,
                progress=progress,
            )
            for s in todo
            # checked again under the lock: the run that held it may have finished it
            if not finished(s)
        ]
        results = run_tasks(pretrain_one, tasks, **pool_options(cfg))
    done = [s for s in d.seeds if finished(s)]
    summary = {"ran": results, "finished_seeds": done}
    if len(done) == len(d.seeds):
        # checkpoints only serve to resume; the finished stage ships weights and logs
        for s in done:
            (seed_dir(out, s) / "checkpoint.pt").unlink(missing_ok=True)
        walls = {
            int(s): artifacts.load_json(seed_dir(out, s) / "seed.json").get("wall_time_s")
            for s in done
        }
        summary["provenance"] = job.finish(
            seeds=list(d.seeds),
            extra={
                "seed_wall_time_s": walls,
                "core_seconds": float(sum(w or 0.0 for w in walls.values())),
            },
            episodes={
                "per_seed": d.episodes,
                "epsilon_episodes": d.epsilon_episodes,
                "epsilon_ratio": d.epsilon_ratio,
            },
        )
    return summary


def load_comparison_pretrain_logs(
    cfg: Config, root: Path | None = None
) -> tuple[Config | None, dict[int, dict[str, np.ndarray]]]:
    """(config, per-seed logs) of the preset ``cfg.compare_with`` names: finished seeds from
    their log, seeds still running from their checkpoint (``log["partial"]`` says which),
    with ``planned_episodes``; (None, {}) when ``cfg`` compares with nothing. Read only: the
    comparison is never an input of ``cfg``'s stages, so its progress makes nothing stale."""
    from lander.config import load_config
    from lander.learn.dqn import legacy_seed_hash, seed_config_hash, seed_dir

    if not cfg.compare_with:
        return None, {}
    other = load_config(cfg.compare_with)
    out = stage_path(other, "pretrain", root)
    hashes = (seed_config_hash(other), legacy_seed_hash(other))
    logs: dict[int, dict[str, np.ndarray]] = {}
    for s in other.dqn.seeds:
        sd = seed_dir(out, s)
        if (sd / "log.npz").exists() and (sd / "seed.json").exists():
            if artifacts.load_json(sd / "seed.json")["config_hash"] not in hashes:
                raise artifacts.ArtifactError(f"{sd} was trained under other settings")
            logs[s] = {**artifacts.load_npz(sd / "log.npz"), "partial": False}
        elif (sd / "checkpoint.pt").exists():
            ck = artifacts.load_torch(sd / "checkpoint.pt")
            if ck.get("config_hash") not in hashes:
                raise artifacts.ArtifactError(f"{sd / 'checkpoint.pt'} is of other settings")
            logs[s] = {**{k: v.numpy() for k, v in ck["log"].items()}, "partial": True}
        if s in logs:
            logs[s]["planned_episodes"] = other.dqn.episodes
    return other, logs


def logs_at_two_lengths(cfg: Config, root: Path | None = None) -> dict[str, Any]:
    """The seeds of two training lengths for chapter 3's comparison: ``short`` and ``long``
    (per-seed logs with ``partial`` and ``planned_episodes``, as
    :func:`load_comparison_pretrain_logs` gives them), ``short_episodes``, ``short_preset``,
    ``long_preset`` and ``long_dir`` (the folder of the long seeds). ``cfg``'s own (current)
    pretraining is the short side when the other run trains longer and the long side when
    it trains shorter (only the other run's finished seeds are drawn then); ``long`` is
    empty, and ``long_preset`` and ``long_dir`` None, when ``cfg`` compares with nothing."""
    other, other_logs = load_comparison_pretrain_logs(cfg, root)
    own = {
        s: {**log, "partial": False, "planned_episodes": cfg.dqn.episodes}
        for s, log in load_pretrain_logs(cfg, root).items()
    }
    if other is not None and other.dqn.episodes < cfg.dqn.episodes:
        return {
            "short": {s: log for s, log in other_logs.items() if not log["partial"]},
            "short_episodes": other.dqn.episodes,
            "short_preset": other.preset,
            "long": own,
            "long_preset": cfg.preset,
            "long_dir": stage_path(cfg, "pretrain", root),
        }
    return {
        "short": own,
        "short_episodes": cfg.dqn.episodes,
        "short_preset": cfg.preset,
        "long": other_logs if other is not None else {},
        "long_preset": None if other is None else other.preset,
        "long_dir": None if other is None else stage_path(other, "pretrain", root),
    }


def load_pretrain_logs(cfg: Config, root: Path | None = None) -> dict[int, dict[str, np.ndarray]]:
    """Per-seed pretraining logs of a current pretrain stage."""
    from lander.learn.dqn import seed_dir

    d = require_current(cfg, "pretrain", root)
    return {s: artifacts.load_npz(seed_dir(d, s) / "log.npz") for s in cfg.dqn.seeds}
