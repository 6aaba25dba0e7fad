"""The ``sensitivity`` stage (beyond the paper; chapter 10): what the paper leaves open,
measured.

Each variant of :data:`lander.choices.VARIANTS` named in ``sensitivity.variants`` is
pretrained for ``dqn.episodes`` episodes with each of ``sensitivity.seeds`` (the preset's
own seed numbers, so each variant seed is paired with an existing baseline seed), then
flown greedily with fixed weights on the evaluate stage's episodes 0 ..
``sensitivity.eval_episodes`` - 1, exactly as chapter 9's gap stage flies the preset's
own agents. The preset's own seeds (``dqn.seeds``, variant ``baseline``) fly the same
episodes from their shipped weights.

One task per (variant, seed), resumable at that granularity: a variant seed trains into
``sensitivity/<variant>/seed_XXX`` with the pretraining's own checkpoints (its config hash
is the variant's, so a checkpoint of other settings is refused), and its flights are
cached beside it (``flights.npz``, keyed by the seed's hash and the episodes flown). It
writes:

* ``<variant>/demos-run/<preset>/demos/``: a variant's own demonstrations, when it changes
  a ``demos`` setting (:func:`variant_demos`);
* ``<variant>/seed_XXX/``: ``qnet.pt``, ``log.npz``, ``seed.json`` (as the pretrain stage),
  ``flights.npz`` and ``flights.json``, ``objective.npz`` and ``objective.json``,
  ``first_map.npz`` and ``first_map.json``;
* ``agents.npz``: one row per (variant, seed)
  (:func:`lander.analysis.sensitivity_stats.agent_summary`);
* ``curves.npz``: every seed's pretraining curve per 100 episodes (the seeds still training
  from their checkpoints);
* ``first_map_summary.npz``: the first-decision map of every agent's first free falls and
  other flights (:func:`mapped_episodes`), one row per flight
  (:func:`lander.analysis.bellman_stats.first_map_summary`; every action's Q-value and
  return are each seed's ``first_map.npz``);
* ``summary.json``: the region, the counts and what is still missing.

Every flight (with the episode's initial state) and the objective test on every agent's
free falls (:mod:`lander.pipeline.objective_flights`) stay in the seeds' own files, read
together by :func:`load_flights` and :func:`load_objective`: no stage-wide copy of them is
kept (it doubled ``data/`` at every commit of a finished seed).

Every run ends by summarising what has finished; the provenance is written only once
every task has.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.config import Config
from lander.hashing import config_hash
from lander.pipeline.framework import (
    StageRun,
    once,
    pool_options,
    register_stage,
    require_current,
    stage_path,
    stage_status,
)

#: The label of the preset's own pretrained seeds among the variants.
BASELINE = "baseline"
#: Version of the cached flights' format (a change invalidates every cache).
FLIGHTS_FORMAT = 1
#: Version of the cached objective test's format. 2: the returns summed exactly
#: (:mod:`lander.analysis.reductions`), the same bits on every CPU; the tests cached before
#: (format 1) summed with numpy, whose last bits follow the SIMD width.
OBJECTIVE_FORMAT = 2


def variant_dir(cfg: Config, variant: str, root: Path | None = None) -> Path:
    """Folder of one variant's seeds (the baseline's flights sit in ``baseline/``)."""
    return stage_path(cfg, "sensitivity", root) / variant


def _variant_cfg(cfg: Config, variant: str) -> Config:
    from lander.choices import variant_config

    return cfg if variant == BASELINE else variant_config(cfg, variant)


def _flights_key(cfg: Config, vcfg: Config, seed: int) -> dict[str, Any]:
    """What a seed's cached flights depend on: its weights' settings and the episodes."""
    import json

    from lander.learn.dqn import seed_config_hash

    key = {
        "format": FLIGHTS_FORMAT,
        "seed": int(seed),
        "seed_config_hash": seed_config_hash(vcfg),
        "eval_episodes": cfg.sensitivity.eval_episodes,
        "evaluate_seed": cfg.evaluate.seed,
        "env": cfg.to_dict()["env"],
    }
    return json.loads(json.dumps(key))  # as it reads back from flights.json (lists, not tuples)


def fly_agent(cfg: Config, qnet_path: Path, episodes: int) -> pd.DataFrame:
    """A pretrained network, greedy with fixed weights, on the evaluate stage's episodes
    0 .. ``episodes`` - 1 (:func:`lander.pipeline.flights.flight_row`: the rows chapter 9
    flies), each row with the episode's initial state (m, m/s, kg)."""
    from lander.learn.dqn import load_qnet
    from lander.pipeline.flights import GreedyAgent, flight_row
    from lander.pipeline.stages import eval_episode_seed
    from lander.sim.env import MarsLanderEnv

    env = MarsLanderEnv(config=cfg.env)
    agent = GreedyAgent(load_qnet(qnet_path, cfg.dqn.hidden))
    rows = []
    for ep in range(episodes):
        _, info = env.reset(seed=eval_episode_seed(cfg, "evaluate", ep))
        x0 = {f"x0_{i}": float(v) for i, v in enumerate(info["state"])}
        rows.append({**flight_row(env, cfg, ep, lambda s: agent), **x0})
    return pd.DataFrame(rows)


def variant_task(
    cfg: Config,
    variant: str,
    seed: int,
    root: str | None,
    stop_after: int | None = None,
    log_lines: bool = True,
) -> dict[str, Any]:
    """One (variant, seed), holding its folder's lock (a task another run holds is left
    to it: ``busy``): pretrain it (resuming its checkpoint) unless it is the baseline, fly
    it unless its cached flights are current, then the objective test on its free falls
    (:mod:`lander.pipeline.objective_flights`) and its first-decision map (:func:`mapped_episodes`),
    each unless current. Returns what it did."""
    from lander.learn.dqn import seed_dir

    base = None if root is None else Path(root)
    sdir = seed_dir(variant_dir(cfg, variant, base), seed)
    try:
        with artifacts.run_lock(sdir, f"sensitivity {variant} seed {seed}"):
            return _variant_task(cfg, variant, seed, base, sdir, stop_after, log_lines)
    except artifacts.StageBusy as exc:
        return {"variant": variant, "seed": seed, "finished": False, "busy": str(exc)}


def _variant_task(cfg, variant, seed, base, sdir, stop_after, log_lines) -> dict[str, Any]:
    from lander.learn.dqn import TrainingDiverged, seed_dir, train_seed
    from lander.learn.replay import Transitions
    from lander.pipeline.parallel import limit_threads

    limit_threads()
    vcfg = _variant_cfg(cfg, variant)
    t0 = time.perf_counter()
    if variant == BASELINE:
        qnet = seed_dir(stage_path(cfg, "pretrain", base), seed) / "qnet.pt"
    else:
        qnet = sdir / "qnet.pt"
        if _diverged(vcfg, sdir) is not None:
            return {"variant": variant, "seed": seed, "finished": False, "diverged": True}
        if not (qnet.exists() and _seed_current(vcfg, sdir)):
            demos = Transitions.load(variant_demos(cfg, variant, base) / "demonstrations.npz")
            try:
                log = train_seed(
                    vcfg,
                    seed,
                    demos,
                    sdir.parent,
                    resume=True,
                    stop_after=stop_after,
                    progress=False,
                    log_lines=log_lines,
                )
            except TrainingDiverged as exc:  # a result of the variant, not a crash
                artifacts.save_json(sdir / DIVERGED, _diverged_record(vcfg, exc))
                return {"variant": variant, "seed": seed, "finished": False, "diverged": True}
            if len(log["reward"]) < vcfg.dqn.episodes:
                return {"variant": variant, "seed": seed, "finished": False}
    key = _flights_key(cfg, vcfg, seed)
    meta = sdir / "flights.json"
    if not (meta.exists() and artifacts.load_json(meta) == key):
        df = fly_agent(cfg, qnet, cfg.sensitivity.eval_episodes)
        artifacts.save_records(sdir / "flights.npz", df)
        artifacts.save_json(meta, key)
    okey = _objective_key(cfg, key)
    ometa = sdir / "objective.json"
    if not (ometa.exists() and artifacts.load_json(ometa) == okey):
        _fly_objective(cfg, qnet, sdir)
        artifacts.save_json(ometa, okey)
    mkey = _map_key(cfg, key)
    mmeta = sdir / "first_map.json"
    if not (mmeta.exists() and artifacts.load_json(mmeta) == mkey):
        _fly_first_map(cfg, qnet, sdir)
        artifacts.save_json(mmeta, mkey)
    return {
        "variant": variant,
        "seed": seed,
        "finished": True,
        "wall_time_s": time.perf_counter() - t0,
    }


def variant_demos(cfg: Config, variant: str, root: Path | None = None) -> Path:
    """The demonstrations a variant trains with: the preset's own demos stage, or, for a
    variant that changes a ``demos`` setting, its own demos stage run into
    ``sensitivity/<variant>/demos-run/`` (the same code, the variant's config, one
    process), made the first time it is needed."""
    from lander.pipeline.pretraining import run_demos

    vcfg = _variant_cfg(cfg, variant)
    if vcfg.to_dict()["demos"] == cfg.to_dict()["demos"]:
        return stage_path(cfg, "demos", root)
    vroot = variant_dir(cfg, variant, root) / "demos-run"
    if not stage_status(vcfg, "demos", vroot)["current"]:
        run_demos(replace(vcfg, run=replace(vcfg.run, workers=1)), vroot)
    return stage_path(vcfg, "demos", vroot)


def _objective_key(cfg: Config, flights_key: dict[str, Any]) -> dict[str, Any]:
    """What a seed's objective test depends on: its flights, the branch steps, the
    controllers' settings and gamma."""
    import json

    key = {
        "format": OBJECTIVE_FORMAT,
        "flights": flights_key,
        "objective_steps": cfg.sensitivity.objective_steps,
        "objective_brake_steps": cfg.sensitivity.objective_brake_steps,
        "follower_gains": cfg.gap.follower_gains,
        "freefall_k_velocity": cfg.gap.freefall_k_velocity,
        "gamma": cfg.dqn.gamma,
    }
    return json.loads(json.dumps(key))


def _fly_objective(cfg: Config, qnet: Path, sdir: Path) -> None:
    from lander.learn.dqn import load_qnet
    from lander.pipeline.flights import GreedyAgent
    from lander.pipeline.objective_flights import objective_rows
    from lander.sim.env import MarsLanderEnv

    flights = artifacts.load_records(sdir / "flights.npz")
    agent = GreedyAgent(load_qnet(qnet, cfg.dqn.hidden))
    rows = objective_rows(MarsLanderEnv(config=cfg.env), cfg, agent, flights)
    artifacts.save_records(sdir / "objective.npz", rows)


#: Version of the cached first-decision map's format.
MAP_FORMAT = 1


def _map_key(cfg: Config, flights_key: dict[str, Any]) -> dict[str, Any]:
    """What a seed's first-decision map depends on: its flights, which of them are mapped
    and gamma."""
    import json

    key = {
        "format": MAP_FORMAT,
        "flights": flights_key,
        "map_free_falls": cfg.sensitivity.map_free_falls,
        "map_others": cfg.sensitivity.map_others,
        "freefall_k_velocity": cfg.gap.freefall_k_velocity,
        "gamma": cfg.dqn.gamma,
    }
    return json.loads(json.dumps(key))


def mapped_episodes(cfg: Config, flights: pd.DataFrame) -> list[tuple[int, bool]]:
    """The flights of an agent whose first decision is mapped, (episode, free fall) in
    episode order: its first ``sensitivity.map_free_falls`` free falls and first
    ``sensitivity.map_others`` other flights."""
    from lander.analysis.gap_stats import free_fall

    f = flights.sort_values("episode")
    failed = free_fall(f["k_velocity"].to_numpy(), cfg.gap.freefall_k_velocity)
    falls = f.loc[failed, "episode"].head(cfg.sensitivity.map_free_falls)
    others = f.loc[~failed, "episode"].head(cfg.sensitivity.map_others)
    picked = [(int(e), True) for e in falls] + [(int(e), False) for e in others]
    return sorted(picked)


def _fly_first_map(cfg: Config, qnet: Path, sdir: Path) -> None:
    from lander.learn.dqn import load_qnet
    from lander.pipeline.bellman_stage import MAP_COLUMNS, first_decision_map, map_rows
    from lander.pipeline.flights import GreedyAgent
    from lander.sim.env import MarsLanderEnv

    env = MarsLanderEnv(config=cfg.env)
    agent = GreedyAgent(load_qnet(qnet, cfg.dqn.hidden))
    rows: list[dict[str, Any]] = []
    for ep, failed in mapped_episodes(cfg, artifacts.load_records(sdir / "flights.npz")):
        rows += map_rows({}, ep, failed, *first_decision_map(env, cfg, agent, ep))
    columns = [c for c in MAP_COLUMNS if c not in ("length", "seed")]
    artifacts.save_records(sdir / "first_map.npz", pd.DataFrame(rows, columns=columns))


#: The record a variant seed whose pretraining diverged leaves (it is not re-run).
DIVERGED = "diverged.json"


def _diverged_record(vcfg: Config, exc) -> dict[str, Any]:
    from lander.learn.dqn import seed_config_hash

    return {
        "seed_config_hash": seed_config_hash(vcfg),
        "episode": int(exc.episode),
        "update": int(exc.update),
        "loss": str(exc.loss),
        "message": str(exc),
    }


def _diverged(vcfg: Config, sdir: Path) -> dict[str, Any] | None:
    """The divergence record of a variant seed under these settings, if it diverged."""
    from lander.learn.dqn import seed_config_hash

    f = sdir / DIVERGED
    if not f.exists():
        return None
    rec = artifacts.load_json(f)
    return rec if rec.get("seed_config_hash") == seed_config_hash(vcfg) else None


def diverged_tasks(cfg: Config, root: Path | None = None) -> dict[str, dict[str, Any]]:
    """'variant seed N' -> its divergence record, for every planned variant seed that
    diverged (a finished outcome: it has no flights)."""
    from lander.learn.dqn import seed_dir

    out = {}
    for variant, seed in planned_tasks(cfg):
        if variant == BASELINE:
            continue
        rec = _diverged(_variant_cfg(cfg, variant), seed_dir(variant_dir(cfg, variant, root), seed))
        if rec is not None:
            out[f"{variant} seed {seed}"] = rec
    return out


def _seed_current(vcfg: Config, sdir: Path) -> bool:
    from lander.learn.dqn import seed_config_hash

    f = sdir / "seed.json"
    return f.exists() and artifacts.load_json(f)["config_hash"] == seed_config_hash(vcfg)


def planned_tasks(cfg: Config) -> list[tuple[str, int]]:
    """Every (variant, seed) of the stage: the baseline's seeds first (minutes), then each
    variant's seeds in the order ``sensitivity.variants`` lists them."""
    from lander.choices import check_variants

    check_variants(cfg)
    return [(BASELINE, s) for s in cfg.dqn.seeds] + [
        (v, s) for v in cfg.sensitivity.variants for s in cfg.sensitivity.seeds
    ]


def finished_tasks(cfg: Config, root: Path | None = None) -> list[tuple[str, int]]:
    """The (variant, seed) whose cached flights are current (read only; once per
    :func:`lander.pipeline.framework.status_once`)."""
    key = ("finished_tasks", cfg.preset, str(root), config_hash(cfg))
    return list(once(key, lambda: _finished_tasks(cfg, root)))


def _finished_tasks(cfg: Config, root: Path | None = None) -> list[tuple[str, int]]:
    from lander.learn.dqn import seed_dir

    done = []
    for variant, seed in planned_tasks(cfg):
        sdir = seed_dir(variant_dir(cfg, variant, root), seed)
        meta = sdir / "flights.json"
        vcfg = _variant_cfg(cfg, variant)
        ometa, mmeta = sdir / "objective.json", sdir / "first_map.json"
        if (
            all(f.exists() for f in (meta, ometa, mmeta))
            and all((sdir / n).exists() for n in ("flights.npz", "objective.npz", "first_map.npz"))
            and artifacts.load_json(meta) == (key := _flights_key(cfg, vcfg, seed))
            and artifacts.load_json(ometa) == _objective_key(cfg, key)
            and artifacts.load_json(mmeta) == _map_key(cfg, key)
        ):
            done.append((variant, seed))
    return done


def _stale_tasks(cfg: Config, root: Path | None = None) -> str | None:
    """Why a finished stage is stale although its provenance matches: a task whose cached
    flights, objective test or first-decision map no longer match their keys (a format
    bump such as ``OBJECTIVE_FORMAT`` changes no config hash), else None."""
    done = set(finished_tasks(cfg, root))
    stale = [f"{v} seed {s}" for v, s in planned_tasks(cfg) if (v, s) not in done]
    if not stale:
        return None
    shown = ", ".join(stale[:3]) + (f" and {len(stale) - 3} more" if len(stale) > 3 else "")
    return (
        f"{len(stale)} of {len(planned_tasks(cfg))} tasks' caches are not current "
        f"(their format or keys changed): {shown}"
    )


@register_stage(
    "sensitivity",
    ("env", "demos", "dqn", "evaluate", "gap", "sensitivity"),
    ("demos", "pretrain", "gap"),
    "pretraining variants of the paper's silent choices, flown on the same episodes",
    # not in the pipeline: `make book` and `lander reproduce` never start hours of
    # variants; chapter 10 reads what has finished, `lander status` lists it apart
    pipeline=False,
    shared_lock=True,  # runs may overlap; each (variant, seed) is locked on its own
    stale=_stale_tasks,
)
def run_sensitivity(
    cfg: Config,
    root: Path | None = None,
    *,
    stop_after: int | None = None,
    progress: bool = False,
    **_: Any,
) -> dict[str, Any]:
    """Every (variant, seed) of :func:`planned_tasks` not yet finished, as parallel tasks
    (one another run holds is left to it); the summary of what has finished before and
    after them; the provenance once all have. ``stop_after=0`` (``lander run sensitivity
    --stop-after 0``) only brings the summary up to date, beside a run in progress."""
    from lander.pipeline.parallel import run_tasks

    job = StageRun(cfg, "sensitivity", root)
    require_current(cfg, "demos", root)
    require_current(cfg, "pretrain", root)
    done = set(finished_tasks(cfg, root))
    todo = [t for t in planned_tasks(cfg) if t not in done]
    _drop_finished_checkpoints(cfg, root)
    write_summary(cfg, root)  # what has finished so far, for the chapter, before hours of work
    if stop_after == 0:  # `--stop-after 0`: the summary only, no task started
        todo = []
    # a variant's own demonstrations are made here, before its seeds start: made inside
    # the first seed's task, they held their stage's lock, and the variant's other seed,
    # finding it busy, was left out of the run
    for variant in dict.fromkeys(v for v, _ in todo if v != BASELINE):
        variant_demos(cfg, variant, root)
    # each task takes its own (variant, seed) lock when it starts, so that two runs of
    # the stage share the work: what one holds, the other leaves to it
    tasks = [
        dict(
            cfg=cfg,
            variant=v,
            seed=s,
            root=None if root is None else str(root),
            stop_after=stop_after,
            log_lines=True,
        )
        for v, s in todo
    ]
    results = run_tasks(variant_task, tasks, **pool_options(cfg)) if tasks else []
    summary = write_summary(cfg, root)
    out: dict[str, Any] = {"ran": results, "summary": summary}
    if not summary["missing"]:
        out["provenance"] = job.finish(
            seeds=sorted({s for _, s in planned_tasks(cfg)}),
            episodes={
                "per_seed": cfg.dqn.episodes,
                "eval_episodes": cfg.sensitivity.eval_episodes,
            },
            extra={"variants": list(cfg.sensitivity.variants)},
        )
    return out


def _drop_finished_checkpoints(cfg: Config, root: Path | None = None) -> None:
    """A finished variant seed's checkpoint only served to resume it: removed (its weights,
    log and seed.json stay), as the pretrain stage does for its finished seeds."""
    from lander.learn.dqn import seed_dir

    for variant, seed in finished_tasks(cfg, root):
        if variant != BASELINE:
            (seed_dir(variant_dir(cfg, variant, root), seed) / "checkpoint.pt").unlink(
                missing_ok=True
            )


def _load_finished(
    cfg: Config, root: Path | None, name: str, tasks: list[tuple[str, int]] | None = None
) -> pd.DataFrame:
    """Record file ``name`` of every finished (variant, seed) (or of ``tasks``), one table
    with ``variant`` and ``seed`` in front."""
    from lander.learn.dqn import seed_dir

    frames = []
    for variant, seed in finished_tasks(cfg, root) if tasks is None else tasks:
        df = artifacts.load_records(seed_dir(variant_dir(cfg, variant, root), seed) / name)
        df.insert(0, "seed", seed)
        df.insert(0, "variant", variant)
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load_flights(
    cfg: Config, root: Path | None = None, tasks: list[tuple[str, int]] | None = None
) -> pd.DataFrame:
    """Every finished (variant, seed)'s flights (or ``tasks``'s, e.g. :func:`summary_tasks`),
    one table with ``variant`` and ``seed``."""
    return _load_finished(cfg, root, "flights.npz", tasks)


def load_objective(
    cfg: Config, root: Path | None = None, tasks: list[tuple[str, int]] | None = None
) -> pd.DataFrame:
    """Every finished (variant, seed)'s objective test rows (or ``tasks``'s), with
    ``variant`` and ``seed``."""
    return _load_finished(cfg, root, "objective.npz", tasks)


def task_of(label: str) -> tuple[str, int]:
    """The (variant, seed) of a task label of ``summary.json``, '<variant> seed <n>'."""
    parts = label.rsplit(" ", 2)
    if len(parts) != 3 or parts[1] != "seed" or not parts[2].isdigit():
        raise ValueError(f"summary.json: task {label!r} is not '<variant> seed <n>'")
    return parts[0], int(parts[2])


def summary_tasks(summary: dict[str, Any]) -> list[tuple[str, int]]:
    """The (variant, seed) that ``summary.json`` lists as finished, in its order: the
    seeds its ``agents.npz`` rows were made from."""
    return [task_of(label) for label in summary["finished"]]


def load_first_map(cfg: Config, root: Path | None = None) -> pd.DataFrame:
    """Every finished (variant, seed)'s first-decision map rows, with ``variant`` and
    ``seed``."""
    return _load_finished(cfg, root, "first_map.npz")


def load_logs(cfg: Config, root: Path | None = None) -> dict[tuple[str, int], dict]:
    """The pretraining log of every finished (variant, seed) (the baseline's from the
    pretrain stage)."""
    from lander.learn.dqn import seed_dir

    logs = {}
    for variant, seed in finished_tasks(cfg, root):
        parent = (
            stage_path(cfg, "pretrain", root)
            if variant == BASELINE
            else variant_dir(cfg, variant, root)
        )
        logs[(variant, seed)] = artifacts.load_npz(seed_dir(parent, seed) / "log.npz")
    return logs


#: Episodes per window of the pretraining curves (``curves.npz``).
CURVE_WINDOW = 100


def partial_logs(cfg: Config, root: Path | None = None) -> dict[tuple[str, int], dict]:
    """The checkpointed logs of the variant seeds still training (read only; a checkpoint
    of other settings is left out)."""
    from lander.learn.dqn import legacy_seed_hash, seed_config_hash, seed_dir

    done = set(finished_tasks(cfg, root))
    out = {}
    for variant, seed in planned_tasks(cfg):
        if variant == BASELINE or (variant, seed) in done:
            continue
        vcfg = _variant_cfg(cfg, variant)
        ck = seed_dir(variant_dir(cfg, variant, root), seed) / "checkpoint.pt"
        if not ck.exists():
            continue
        obj = artifacts.load_torch(ck)
        if obj.get("config_hash") not in (seed_config_hash(vcfg), legacy_seed_hash(vcfg)):
            continue
        out[(variant, seed)] = {k: np.asarray(v, dtype=float) for k, v in obj["log"].items()}
    return out


def write_summary(cfg: Config, root: Path | None = None) -> dict[str, Any]:
    """``agents.npz``, ``curves.npz``, ``first_map_summary.npz`` and ``summary.json`` of
    what has finished (a stage-wide ``flights.npz`` or ``objective.npz`` that an older
    version wrote is removed: the seeds' own files hold them)."""
    from lander.analysis import sensitivity_stats

    out = stage_path(cfg, "sensitivity", root)
    region = sensitivity_stats.failure_region_of(stage_path(cfg, "gap", root))
    flights = load_flights(cfg, root)
    logs = load_logs(cfg, root)
    agents = sensitivity_stats.agent_summary(flights, logs, region, cfg.gap.freefall_k_velocity)
    diverged = diverged_tasks(cfg, root)
    missing = [
        f"{v} seed {s}"
        for v, s in planned_tasks(cfg)
        if (v, s) not in logs and f"{v} seed {s}" not in diverged
    ]
    running = partial_logs(cfg, root)
    curves = sensitivity_stats.training_curves(
        {**logs, **running}, CURVE_WINDOW, cfg.gap.freefall_k_velocity, frozenset(running)
    )
    if len(curves):
        artifacts.save_records(out / "curves.npz", curves)
    if len(flights):
        artifacts.save_records(out / "agents.npz", agents)
    for name in ("flights.npz", "objective.npz"):
        (out / name).unlink(missing_ok=True)
    first_map = load_first_map(cfg, root)
    if len(first_map):
        from lander.analysis.bellman_stats import first_map_summary

        artifacts.save_records(out / "first_map_summary.npz", first_map_summary(first_map))
    summary = {
        "region": region,
        "eval_episodes": cfg.sensitivity.eval_episodes,
        "episodes_per_seed": cfg.dqn.episodes,
        "finished": [f"{v} seed {s}" for v, s in logs],
        "missing": missing,
        "diverged": diverged,
        "training": {f"{v} seed {s}": int(len(log["reward"])) for (v, s), log in running.items()},
        "freefall_k_velocity": cfg.gap.freefall_k_velocity,
    }
    artifacts.save_json(out / "summary.json", summary)
    return summary


def summary_rows(cfg: Config, root: Path | None = None) -> pd.DataFrame:
    """``agents.npz`` (empty when nothing has finished)."""
    path = stage_path(cfg, "sensitivity", root) / "agents.npz"
    return artifacts.load_records(path) if path.exists() else pd.DataFrame()
