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
from lander.config import (
    NUMPY_PINV_RCOND,
    TF_FLOAT32_PINV_RCOND,
    TF_FLOAT64_PINV_RCOND,
    Config,
    section_hash,
)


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


def _stage(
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


def _pool(cfg: Config) -> dict[str, Any]:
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


def _input_fingerprints(cfg: Config, stage: str, root: Path | None) -> dict[str, str]:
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


def _write_provenance(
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
        cfg,
        "demos",
        root,
        started,
        t0,
        inputs,
        seeds=[cfg.demos.seed],
        episodes={
            "initial_conditions": cfg.demos.n_demos,
            "demo_transitions": len(memory),
            "random_transitions": len(random_memory),
        },
    )


def load_memories(cfg: Config, root: Path | None = None):
    """(demonstration memory, random-action memory) of a current demos stage."""
    from lander.replay import Transitions

    d = require_current(cfg, "demos", root)
    return Transitions.load(d / "demonstrations.npz"), Transitions.load(d / "random_memory.npz")


# ---------------------------------------------------------------------------------------
# pretrain
# ---------------------------------------------------------------------------------------


def _pretrain_one(
    cfg: Config,
    seed: int,
    out_dir: str,
    demos_path: str,
    resume: bool,
    stop_after: int | None,
    progress: bool,
) -> dict[str, Any]:
    from lander.dqn import train_seed
    from lander.replay import Transitions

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


@_stage("pretrain", ("env", "demos", "dqn"), ("demos",), "DQN pretraining with demonstrations")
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
    return _run_pretraining(cfg, "pretrain", cfg, root, seeds, resume, stop_after, progress)


def long_pretrain_config(cfg: Config) -> Config:
    """``cfg`` with the ``long_pretrain`` seeds and episodes in its ``dqn`` section (the
    epsilon schedule keeps its ratio, so 10,000 episodes give Table 2's 4,000)."""
    from dataclasses import replace

    lp = cfg.long_pretrain
    return replace(cfg, dqn=replace(cfg.dqn, episodes=lp.episodes, seeds=lp.seeds))


@_stage(
    "pretrain-long",
    ("env", "demos", "dqn", "long_pretrain", "eqlm", "evaluate"),
    ("demos",),
    "extra pretraining seeds at the paper's length (nothing downstream uses them)",
    pipeline=False,
)
def run_pretrain_long(
    cfg: Config,
    root: Path | None = None,
    *,
    seeds: list[int] | None = None,
    resume: bool = False,
    stop_after: int | None = None,
    progress: bool = False,
    **_: Any,
) -> dict[str, Any]:
    """Pretrain the ``long_pretrain`` seeds for ``long_pretrain.episodes`` episodes each,
    with the same demonstrations and every other setting of ``dqn``; resumable like
    ``pretrain``. Not part of the pipeline: chapter 3 shows it beside the book's seeds."""
    if not cfg.long_pretrain.seeds:
        raise ValueError(f"preset {cfg.preset!r} has no long_pretrain.seeds")
    lcfg = long_pretrain_config(cfg)
    out = stage_path(cfg, "pretrain-long", root)
    evaluation = out / "evaluation.npz"
    if resume and evaluation.exists() and stage_status(cfg, "pretrain-long", root)["current"]:
        return {"finished_seeds": list(cfg.long_pretrain.seeds), "evaluation": str(evaluation)}
    summary = _run_pretraining(
        cfg, "pretrain-long", lcfg, root, seeds, resume, stop_after, progress
    )
    if "provenance" in summary:
        # every agent with fixed weights on the evaluate stage's episodes (Table 5's
        # pretrained row flies the same ones)
        from lander.dqn import seed_dir
        from lander.parallel import run_tasks

        demos_dir = str(stage_path(cfg, "demos", root))
        tasks = [
            dict(
                cfg=cfg,
                stage="evaluate",
                qnet_path=str(seed_dir(out, s) / "qnet.pt"),
                demos_dir=demos_dir,
                agent_seed=s,
                init_seed=0,
                episodes=cfg.evaluate.eval_episodes,
                mode="fixed",
                labels={"agent_seed": s},
            )
            for s in cfg.long_pretrain.seeds
        ]
        rows = [r for run in run_tasks(_eqlm_run, tasks, **_pool(cfg)) for r in run]
        artifacts.save_records(evaluation, _records_frame(rows))
        summary["evaluation"] = str(evaluation)
    return summary


def _run_pretraining(
    cfg: Config,
    stage: str,
    train_cfg: Config,
    root: Path | None,
    seeds: list[int] | None,
    resume: bool,
    stop_after: int | None,
    progress: bool,
) -> dict[str, Any]:
    """The seeds of ``train_cfg.dqn`` into ``<stage>/seed_XXX``; provenance (under ``cfg``'s
    hash of the stage's sections) once every seed has finished, and checkpoints removed."""
    from lander.dqn import PRETRAIN_SECTIONS, seed_dir
    from lander.parallel import run_tasks

    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, stage, root)
    require_current(cfg, "demos", root)
    out = stage_path(cfg, stage, root)
    d = train_cfg.dqn
    seeds = list(d.seeds if seeds is None else seeds)
    unknown = sorted(set(seeds) - set(d.seeds))
    if unknown:
        raise ValueError(f"seeds {unknown} are not in the stage's seeds {list(d.seeds)}")
    demos_path = str(stage_path(cfg, "demos", root) / "demonstrations.npz")
    h = section_hash(train_cfg, PRETRAIN_SECTIONS)

    def finished(s: int) -> bool:
        sd = seed_dir(out, s)
        return (
            (sd / "qnet.pt").exists()
            and (sd / "log.npz").exists()
            and artifacts.load_json(sd / "seed.json")["config_hash"] == h
        )

    tasks = [
        dict(
            cfg=train_cfg,
            seed=s,
            out_dir=str(out),
            demos_path=demos_path,
            # a Ray retry of a killed worker finds its checkpoint and must continue it
            resume=resume or cfg.run.backend == "ray",
            stop_after=stop_after,
            progress=progress,
        )
        for s in seeds
        if not finished(s)
    ]
    results = run_tasks(_pretrain_one, tasks, **_pool(cfg))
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
        summary["provenance"] = _write_provenance(
            cfg,
            stage,
            root,
            started,
            t0,
            inputs,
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


def load_long_pretrain_logs(
    cfg: Config, root: Path | None = None
) -> dict[int, dict[str, np.ndarray]]:
    """Per-seed logs of the ``pretrain-long`` stage: finished seeds from their log, seeds
    still running from their checkpoint (``log["partial"]`` says which), with
    ``planned_episodes``; empty when none."""
    from lander.dqn import seed_dir

    out = stage_path(cfg, "pretrain-long", root)
    logs = {}
    for s in cfg.long_pretrain.seeds:
        sd = seed_dir(out, s)
        if (sd / "log.npz").exists():
            logs[s] = {**artifacts.load_npz(sd / "log.npz"), "partial": False}
        elif (sd / "checkpoint.pt").exists():
            ck = artifacts.load_torch(sd / "checkpoint.pt")
            logs[s] = {**{k: v.numpy() for k, v in ck["log"].items()}, "partial": True}
        if s in logs:
            logs[s]["planned_episodes"] = cfg.long_pretrain.episodes
    return logs


def load_pretrain_logs(cfg: Config, root: Path | None = None) -> dict[int, dict[str, np.ndarray]]:
    """Per-seed pretraining logs of a current pretrain stage."""
    from lander.dqn import seed_dir

    d = require_current(cfg, "pretrain", root)
    return {s: artifacts.load_npz(seed_dir(d, s) / "log.npz") for s in cfg.dqn.seeds}


# ---------------------------------------------------------------------------------------
# EQLM runs (shared by select, pareto, offline, evaluate, trajectory, timing)
# ---------------------------------------------------------------------------------------

#: Stage tags mixed into episode seeds, so each stage sees its own initial conditions.
_SEED_TAGS = {
    "select": 1,
    "pareto": 2,
    "offline": 3,
    "evaluate": 4,
    "trajectory": 5,
    "timing": 6,
    "eqlm-smoke": 7,
}

#: How a selection run is scored (lower is better); stated in the book.
SELECTION_RULE = (
    "run score = median over the run's episodes of ||x_ij||/5 m + ||v_ij||/2 m/s + "
    "|v_k|/2 m/s (the terminal errors scaled by the landing limits of eq 18); an agent's "
    "score is the median of its init-seed runs' scores; the best agent has the lowest agent "
    "score, and the best A seed is the lowest-scoring of the best agent's init seeds"
)


def eval_episode_seed(cfg: Config, stage: str, episode: int) -> int:
    """Environment seed of one evaluation episode: the same for every agent and A seed of a
    stage (common random numbers make the comparison between runs fairer)."""
    ss = np.random.SeedSequence([cfg.evaluate.seed, _SEED_TAGS[stage], episode])
    return int(ss.generate_state(1)[0])


def run_score(records) -> float:
    """Score of one run (see :data:`SELECTION_RULE`); a diverged episode scores +inf."""
    e = (
        records["ij_position"] / 5.0
        + records["ij_velocity"] / 2.0
        + np.abs(records["k_velocity"]) / 2.0
    )
    return float(np.median(np.nan_to_num(np.asarray(e, dtype=float), nan=np.inf)))


def _make_agent(
    cfg: Config,
    qnet_path: str,
    demos_dir: str,
    init_seed: int,
    agent_seed: int,
    minibatch: int | None = None,
    steps_per_update: int | None = None,
    state_path: str | None = None,
):
    from dataclasses import replace

    from lander.dqn import load_qnet
    from lander.eqlm import EQLMAgent
    from lander.replay import Transitions

    ecfg = cfg.eqlm
    if minibatch is not None:
        ecfg = replace(ecfg, minibatch=minibatch, steps_per_update=steps_per_update)
    net = load_qnet(Path(qnet_path), cfg.dqn.hidden).to(cfg.run.device)
    demo = Transitions.load(Path(demos_dir) / "demonstrations.npz")
    rand = Transitions.load(Path(demos_dir) / "random_memory.npz")
    agent = EQLMAgent(net, demo, rand, ecfg, np.random.default_rng([agent_seed, init_seed]))
    if state_path is not None:
        st = artifacts.load_npz(Path(state_path))
        agent.restore((st["beta"].astype(agent.dtype), st["A"].astype(agent.dtype)))
    else:
        agent.initialise()
    return agent


def _eqlm_run(
    cfg: Config,
    stage: str,
    qnet_path: str,
    demos_dir: str,
    agent_seed: int,
    init_seed: int,
    episodes: int,
    mode: str,
    minibatch: int | None = None,
    steps_per_update: int | None = None,
    state_path: str | None = None,
    labels: dict | None = None,
    save_state: str | None = None,
    track_norms: bool = False,
) -> list[dict]:
    """Episodes of one (agent, A seed, hyperparameter) run; mode is 'online', 'offline'
    (updates carried across episodes) or 'fixed' (no updates). With ``track_norms`` each
    record also has ||beta||_F and ||A||_F at the episode's end and their largest values
    over its updates (``beta_norm``, ``A_norm``, ``beta_norm_max``, ``A_norm_max``)."""
    import gymnasium as gym

    from lander.eqlm import run_episode
    from lander.parallel import limit_threads

    limit_threads()
    env = gym.make("lander/MarsLander-v0", config=cfg.env)
    agent = _make_agent(
        cfg, qnet_path, demos_dir, init_seed, agent_seed, minibatch, steps_per_update, state_path
    )
    from lander.eqlm_algebra import EQLMNumericalError

    start = agent.snapshot()
    agent.track_norms = track_norms
    out = []
    for ep in range(episodes):
        if mode == "online":
            agent.restore(start)
        last_good = agent.snapshot()
        agent.reset_norm_max()
        try:
            rec = run_episode(
                env, agent, eval_episode_seed(cfg, stage, ep), update=mode in ("online", "offline")
            )
        except EQLMNumericalError as exc:
            # A diverged update is a result of the method, recorded rather than raised: the
            # episode is cut there (its terminal metrics are NaN) and the carried weights
            # fall back to those at the episode's start.
            rec = diverged_record(str(exc))
            agent.restore(last_good)
        if track_norms:
            diverged = rec["end_reason"] == "diverged"
            nan = float("nan")
            rec["beta_norm"] = nan if diverged else float(np.linalg.norm(agent.beta))
            rec["A_norm"] = nan if diverged else float(np.linalg.norm(agent.A))
            rec["beta_norm_max"] = nan if diverged else agent.norm_max[0]
            rec["A_norm_max"] = nan if diverged else agent.norm_max[1]
        out.append({**(labels or {}), "episode": ep, **rec})
    if save_state is not None:
        artifacts.save_npz(Path(save_state), {"beta": agent.beta, "A": agent.A})
    return out


def diverged_record(reason: str) -> dict[str, Any]:
    """The record of an episode cut short by a non-finite EQLM update."""
    nan = float("nan")
    return {
        "reward": nan,
        "steps": 0,
        "updates": 0,
        "fuel_used": nan,
        "ij_position": nan,
        "ij_velocity": nan,
        "k_velocity": nan,
        "x_i": nan,
        "x_j": nan,
        "v_i": nan,
        "v_j": nan,
        "landed": False,
        "end_reason": "diverged",
        "note": reason[:200],
    }


def _records_frame(rows: list[dict]):
    import pandas as pd

    return pd.DataFrame(rows)


def _qnet_path(cfg: Config, agent_seed: int, root: Path | None) -> str:
    from lander.dqn import seed_dir

    return str(seed_dir(stage_path(cfg, "pretrain", root), agent_seed) / "qnet.pt")


def eqlm_task(records_path: str, **run: Any) -> str:
    """One EQLM run (see :func:`_eqlm_run`) whose records are written atomically to
    ``records_path`` as soon as it finishes, so an interrupted stage keeps every finished
    task. Returns ``records_path``."""
    t0 = time.perf_counter()
    rows = _eqlm_run(**run)
    artifacts.save_records(Path(records_path), _records_frame(rows))
    print(
        f"[{run['stage']}] {Path(records_path).stem}: {len(rows)} episodes in "
        f"{time.perf_counter() - t0:.0f} s",
        flush=True,
    )
    return records_path


def run_resumable_tasks(
    cfg: Config,
    stage: str,
    root: Path | None,
    tasks: dict[str, dict[str, Any]],
    inputs: dict[str, str],
    resume: bool,
):
    """Run the EQLM tasks (key -> :func:`_eqlm_run` arguments) of a stage, each saving its
    records under ``<stage>/tasks/<key>.npz`` when it finishes; return their records as one
    DataFrame, in the order of ``tasks``.

    With ``resume`` the finished tasks of an earlier, interrupted run are kept when that
    run had the same stage hash and inputs (``tasks/manifest.json``); otherwise the folder
    starts empty. Either way the records are read back from the task files, so a resumed
    stage writes exactly what an uninterrupted one does.
    """
    import shutil

    import pandas as pd

    from lander.parallel import run_tasks

    d = stage_path(cfg, stage, root) / "tasks"
    manifest = {"config_hash": stage_hash(cfg, stage), "inputs": inputs}
    mpath = d / "manifest.json"
    keep = resume and mpath.exists() and artifacts.load_json(mpath) == manifest
    if d.exists() and not keep:
        shutil.rmtree(d)
    d.mkdir(parents=True, exist_ok=True)
    artifacts.save_json(mpath, manifest)
    paths = {key: d / f"{key}.npz" for key in tasks}
    todo = [
        {**task, "records_path": str(paths[key])}
        for key, task in tasks.items()
        if not paths[key].exists()
    ]
    if len(todo) < len(tasks):
        print(f"[{stage}] {len(tasks) - len(todo)} of {len(tasks)} tasks already done", flush=True)
    run_tasks(eqlm_task, todo, **_pool(cfg))
    frames = [artifacts.load_records(paths[key]) for key in tasks]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def clear_tasks(cfg: Config, stage: str, root: Path | None) -> None:
    """Remove a finished stage's task files (its records are in ``episodes.npz``)."""
    import shutil

    shutil.rmtree(stage_path(cfg, stage, root) / "tasks", ignore_errors=True)


# ---------------------------------------------------------------------------------------
# select (Table 3)
# ---------------------------------------------------------------------------------------


@_stage(
    "select",
    ("env", "demos", "dqn", "eqlm", "select", "evaluate"),
    ("pretrain",),
    "every pretrained agent x A seeds of EQLM episodes; the best agent and A seed",
)
def run_select(
    cfg: Config, root: Path | None = None, *, resume: bool = False, **_: Any
) -> dict[str, Any]:
    """Every pretrained agent x ``select.init_seeds`` A seeds, ``select.episodes`` online
    EQLM episodes each; then ``select.best_agent_seeds`` A seeds for the best agent. Each
    (agent, A seed) run is a resumable task."""
    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "select", root)
    require_current(cfg, "pretrain", root)
    demos_dir = str(require_current(cfg, "demos", root))

    sc = cfg.select

    def task(agent_seed, init_seed):
        return dict(
            cfg=cfg,
            stage="select",
            qnet_path=_qnet_path(cfg, agent_seed, root),
            demos_dir=demos_dir,
            agent_seed=agent_seed,
            init_seed=init_seed,
            episodes=sc.episodes,
            mode="online",
            labels={"agent_seed": agent_seed, "init_seed": init_seed},
        )

    first = {
        f"agent{a:03d}_init{i:03d}": task(a, i) for a in cfg.dqn.seeds for i in range(sc.init_seeds)
    }
    df = run_resumable_tasks(cfg, "select", root, first, inputs, resume)
    scores = {(a, i): run_score(g) for (a, i), g in df.groupby(["agent_seed", "init_seed"])}
    agent_scores = {
        a: float(np.median([scores[(a, i)] for i in range(sc.init_seeds)])) for a in cfg.dqn.seeds
    }
    best_agent = min(agent_scores, key=lambda a: (agent_scores[a], a))
    every = {
        **first,
        **{
            f"agent{best_agent:03d}_init{i:03d}": task(best_agent, i)
            for i in range(sc.init_seeds, sc.best_agent_seeds)
        },
    }
    # the first phase's tasks are found done, so this runs the best agent's extra A seeds
    df = run_resumable_tasks(cfg, "select", root, every, inputs, resume=True)
    for (a, i), g in df.groupby(["agent_seed", "init_seed"]):
        scores[(a, i)] = run_score(g)
    best_scores = {i: scores[(best_agent, i)] for i in range(sc.best_agent_seeds)}
    best_init = min(best_scores, key=lambda i: (best_scores[i], i))
    out = stage_path(cfg, "select", root)
    artifacts.save_records(out / "episodes.npz", df)
    clear_tasks(cfg, "select", root)
    summary = {
        "rule": SELECTION_RULE,
        "best_agent": int(best_agent),
        "best_init_seed": int(best_init),
        "agent_scores": {str(k): v for k, v in agent_scores.items()},
        "run_scores": [
            {"agent_seed": int(a), "init_seed": int(i), "score": s}
            for (a, i), s in sorted(scores.items())
        ],
    }
    artifacts.save_json(out / "selection.json", summary)
    return _write_provenance(
        cfg,
        "select",
        root,
        started,
        t0,
        inputs,
        seeds=[int(s) for s in cfg.dqn.seeds],
        episodes={
            "per_run": sc.episodes,
            "init_seeds": sc.init_seeds,
            "best_agent_seeds": sc.best_agent_seeds,
            "total": len(df),
        },
    )


def load_selection(cfg: Config, root: Path | None = None) -> dict[str, Any]:
    """The selection summary of a current select stage."""
    return artifacts.load_json(require_current(cfg, "select", root) / "selection.json")


# ---------------------------------------------------------------------------------------
# pareto (Table 4)
# ---------------------------------------------------------------------------------------


#: How the pareto stage picks its pair; stated in chapter 5.
PARETO_RULE = (
    "the pair whose episodes are non-dominated most often; a tie for the highest count is "
    "broken, among all tied pairs, by the lower sum of the pairs' scaled terminal medians "
    "(median ||x_ij||/5 m + median ||v_ij||/2 m/s + median |v_k|/2 m/s), as Table 4 "
    "compares the paper's two tied pairs; with no non-dominated episode, the first pair"
)


def choose_pair(df, freq, default: tuple[int, int]):
    """(tied pairs, chosen pair) by :data:`PARETO_RULE` from a pareto stage's records
    ``df`` (columns minibatch, steps_per_update and the terminal metrics) and its
    :func:`lander.pareto.pair_frequencies` ``freq``."""
    from lander.pareto import most_frequent

    tied = [tuple(int(x) for x in p) for p in most_frequent(freq)] or [tuple(default)]

    def median_sum(pair):
        g = df[(df["minibatch"] == pair[0]) & (df["steps_per_update"] == pair[1])]
        return float(
            g["ij_position"].median() / 5
            + g["ij_velocity"].median() / 2
            + g["k_velocity"].abs().median() / 2
        )

    return tied, min(tied, key=lambda p: (median_sum(p), p))


def pareto_pairs(cfg: Config) -> list[tuple[int, int]]:
    """(minibatch, steps per update) pairs of the grid with steps <= minibatch; the
    difference must be even to split equally between the two memories (all grid pairs are)."""
    pairs = [(k, n) for k in cfg.pareto.minibatch for n in cfg.pareto.steps_per_update if n <= k]
    return pairs[: cfg.pareto.max_pairs] if cfg.pareto.max_pairs else pairs


@_stage(
    "pareto",
    ("env", "demos", "dqn", "eqlm", "select", "pareto", "evaluate"),
    ("select",),
    "hyperparameter pairs x episodes; the Pareto front and the chosen pair",
)
def run_pareto(
    cfg: Config, root: Path | None = None, *, resume: bool = False, **_: Any
) -> dict[str, Any]:
    """``pareto.episodes`` online episodes per (minibatch, n_step) pair from the best agent
    and A seed (each pair a resumable task); the non-dominated episodes over (||x_ij||,
    ||v_ij||, |v_k|) and the pair chosen by :data:`PARETO_RULE`."""
    from lander.pareto import non_dominated, pair_frequencies, paper_objectives

    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "pareto", root)
    sel = load_selection(cfg, root)
    demos_dir = str(require_current(cfg, "demos", root))
    tasks = {
        f"k{k:03d}_n{n:03d}": dict(
            cfg=cfg,
            stage="pareto",
            qnet_path=_qnet_path(cfg, sel["best_agent"], root),
            demos_dir=demos_dir,
            agent_seed=sel["best_agent"],
            init_seed=sel["best_init_seed"],
            episodes=cfg.pareto.episodes,
            mode="online",
            minibatch=k,
            steps_per_update=n,
            labels={"minibatch": k, "steps_per_update": n},
        )
        for k, n in pareto_pairs(cfg)
    }
    df = run_resumable_tasks(cfg, "pareto", root, tasks, inputs, resume)
    # diverged episodes (NaN terminal state) cannot be on the front; they are kept and counted
    finite = np.isfinite(paper_objectives(df)).all(axis=1)
    mask = np.zeros(len(df), dtype=bool)
    mask[finite] = non_dominated(paper_objectives(df[finite]))
    df["pareto_optimal"] = mask
    labels = list(zip(df["minibatch"], df["steps_per_update"], strict=True))
    freq = pair_frequencies(mask, labels)
    top, chosen = choose_pair(df, freq, default=pareto_pairs(cfg)[0])
    out = stage_path(cfg, "pareto", root)
    artifacts.save_records(out / "episodes.npz", df)
    clear_tasks(cfg, "pareto", root)
    artifacts.save_json(
        out / "pareto.json",
        {
            "n_episodes": len(df),
            "n_pareto_optimal": int(mask.sum()),
            "n_diverged": int((~finite).sum()),
            "frequencies": [
                {"minibatch": int(k), "steps_per_update": int(n), "count": int(c)}
                for (k, n), c in freq.items()
            ],
            "top_two": [[int(k), int(n)] for k, n in freq.index[:2]],
            "tied": [[int(k), int(n)] for k, n in top],
            "selected": {"minibatch": int(chosen[0]), "steps_per_update": int(chosen[1])},
            "rule": PARETO_RULE,
        },
    )
    return _write_provenance(
        cfg,
        "pareto",
        root,
        started,
        t0,
        inputs,
        seeds=[sel["best_agent"], sel["best_init_seed"]],
        episodes={"per_pair": cfg.pareto.episodes, "pairs": len(tasks), "total": len(df)},
    )


def load_pareto(cfg: Config, root: Path | None = None) -> dict[str, Any]:
    """The Pareto summary of a current pareto stage."""
    return artifacts.load_json(require_current(cfg, "pareto", root) / "pareto.json")


# ---------------------------------------------------------------------------------------
# offline, evaluate (Table 5, Figures 5-7), trajectory (Figures 8-10), timing (Figure 11)
# ---------------------------------------------------------------------------------------

_EQLM_SECTIONS = ("env", "demos", "dqn", "eqlm", "select", "pareto", "evaluate")


def _selected(cfg: Config, root: Path | None) -> dict[str, int]:
    sel = load_selection(cfg, root)
    par = load_pareto(cfg, root)["selected"]
    return {"agent_seed": sel["best_agent"], "init_seed": sel["best_init_seed"], **par}


@_stage("offline", _EQLM_SECTIONS, ("pareto",), "EQLM updates carried across episodes")
def run_offline(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """``evaluate.offline_episodes`` episodes of EQLM updates carried from episode to
    episode, from the best agent and A seed with the selected pair; saves beta and A."""
    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "offline", root)
    s = _selected(cfg, root)
    out = stage_path(cfg, "offline", root)
    rows = _eqlm_run(
        cfg,
        "offline",
        _qnet_path(cfg, s["agent_seed"], root),
        str(require_current(cfg, "demos", root)),
        s["agent_seed"],
        s["init_seed"],
        cfg.evaluate.offline_episodes,
        "offline",
        s["minibatch"],
        s["steps_per_update"],
        save_state=str(out / "offline_state.npz"),
    )
    artifacts.save_records(out / "episodes.npz", _records_frame(rows))
    return _write_provenance(
        cfg,
        "offline",
        root,
        started,
        t0,
        inputs,
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"offline": cfg.evaluate.offline_episodes},
        extra={"selected": s},
    )


@_stage("evaluate", _EQLM_SECTIONS, ("offline",), "pretrained, offline- and online-updated agents")
def run_evaluate(
    cfg: Config, root: Path | None = None, *, resume: bool = False, **_: Any
) -> dict[str, Any]:
    """Three agents on the same ``evaluate.eval_episodes`` episodes (each a resumable
    task): pretrained (no updates), offline updated (no online updates), online updated
    (each episode restarts from the offline-updated beta and A)."""
    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "evaluate", root)
    s = _selected(cfg, root)
    demos_dir = str(require_current(cfg, "demos", root))
    state = str(require_current(cfg, "offline", root) / "offline_state.npz")
    common = dict(
        cfg=cfg,
        stage="evaluate",
        qnet_path=_qnet_path(cfg, s["agent_seed"], root),
        demos_dir=demos_dir,
        agent_seed=s["agent_seed"],
        init_seed=s["init_seed"],
        episodes=cfg.evaluate.eval_episodes,
        minibatch=s["minibatch"],
        steps_per_update=s["steps_per_update"],
    )
    tasks = {
        "pretrained": {**common, "mode": "fixed", "labels": {"agent": "pretrained"}},
        "offline_updated": {
            **common,
            "mode": "fixed",
            "state_path": state,
            "labels": {"agent": "offline_updated"},
        },
        "online_updated": {
            **common,
            "mode": "online",
            "state_path": state,
            "labels": {"agent": "online_updated"},
        },
    }
    df = run_resumable_tasks(cfg, "evaluate", root, tasks, inputs, resume)
    out = stage_path(cfg, "evaluate", root)
    artifacts.save_records(out / "episodes.npz", df)
    clear_tasks(cfg, "evaluate", root)
    return _write_provenance(
        cfg,
        "evaluate",
        root,
        started,
        t0,
        inputs,
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"per_agent": cfg.evaluate.eval_episodes},
    )


#: The A variants of the initialisation study: name -> (init, pinv_rcond), None = fixed.
STUDY_VARIANTS: dict[str, tuple[str, float] | None] = {
    "eq9_tf32": ("eq9", TF_FLOAT32_PINV_RCOND),
    "eq9_tf64": ("eq9", TF_FLOAT64_PINV_RCOND),
    "eq9_numpy": ("eq9", NUMPY_PINV_RCOND),
    "ridge_prior": ("ridge_prior", TF_FLOAT32_PINV_RCOND),
    "fixed": None,
}
#: What each variant is, for the book.
STUDY_LABELS = {
    "eq9_tf32": "eq 9, TensorFlow float32 cut-off (10 x 300 x 2^-23)",
    "eq9_tf64": "eq 9, TensorFlow float64 cut-off (10 x 300 x 2^-52)",
    "eq9_numpy": "eq 9, numpy cut-off (300 x 2^-52, every singular value)",
    "ridge_prior": "eq 7's A with beta0 kept (gamma~ = eqlm.gamma_reg)",
    "fixed": "fixed weights (no updates)",
}


def study_config(cfg: Config, variant: str) -> Config:
    """``cfg`` with the EQLM initialisation of one study variant (fixed: unchanged)."""
    from dataclasses import replace

    spec = STUDY_VARIANTS[variant]
    if spec is None:
        return cfg
    init, rcond = spec
    return replace(cfg, eqlm=replace(cfg.eqlm, init=init, pinv_rcond=rcond))


def _is_config_variant(cfg: Config, variant: str) -> bool:
    """True when the variant is what ``cfg`` itself runs (so the select stage ran it)."""
    spec = STUDY_VARIANTS[variant]
    if spec is None:
        return False
    init, rcond = spec
    return cfg.eqlm.init == init and (init == "ridge_prior" or cfg.eqlm.pinv_rcond == rcond)


@_stage(
    "init-study",
    (*_EQLM_SECTIONS, "study"),
    ("pareto",),
    "every A initialisation variant, offline and online, on the same episodes (beyond the paper)",
)
def run_init_study(
    cfg: Config, root: Path | None = None, *, resume: bool = False, **_: Any
) -> dict[str, Any]:
    """The initialisation study (beyond the paper): for every variant of
    :data:`STUDY_VARIANTS`, the best agent and A seed with the selected pair flies
    ``study.offline_episodes`` offline-updated episodes (carried; the offline stage's
    episodes) and ``study.online_episodes`` online episodes (each from the variant's initial
    beta and A; the evaluate stage's episodes), recording ||beta|| and ||A||; and, for the
    A-seed sensitivity, ``study.a_seeds`` A seeds x ``study.seed_episodes`` online episodes
    of the select stage's protocol (read from the select stage's records for the variant it
    ran). Every run is a resumable task."""
    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "init-study", root)
    s = _selected(cfg, root)
    st = cfg.study
    demos_dir = str(require_current(cfg, "demos", root))
    qnet = _qnet_path(cfg, s["agent_seed"], root)
    pair = {"minibatch": s["minibatch"], "steps_per_update": s["steps_per_update"]}
    tasks: dict[str, dict[str, Any]] = {}
    for v in STUDY_VARIANTS:
        updating = STUDY_VARIANTS[v] is not None
        common = dict(
            cfg=study_config(cfg, v),
            qnet_path=qnet,
            demos_dir=demos_dir,
            agent_seed=s["agent_seed"],
            init_seed=s["init_seed"],
            track_norms=updating,
            **pair,
        )
        for protocol, stage, n in (
            ("offline", "offline", st.offline_episodes),
            ("online", "evaluate", st.online_episodes),
        ):
            mode = protocol if updating else "fixed"
            tasks[f"{v}_{protocol}"] = {
                **common,
                "stage": stage,
                "episodes": n,
                "mode": mode,
                "labels": {"variant": v, "protocol": protocol, "init_seed": s["init_seed"]},
            }
        if updating and not _is_config_variant(cfg, v):
            for i in range(st.a_seeds):
                tasks[f"{v}_seed{i:03d}"] = dict(
                    cfg=study_config(cfg, v),
                    stage="select",
                    qnet_path=qnet,
                    demos_dir=demos_dir,
                    agent_seed=s["agent_seed"],
                    init_seed=i,
                    episodes=st.seed_episodes,
                    mode="online",
                    labels={"variant": v, "protocol": "a_seeds", "init_seed": i},
                )
    df = run_resumable_tasks(cfg, "init-study", root, tasks, inputs, resume)
    seeds = study_seed_scores(cfg, df, root)

    # what each variant's A is at the start (same draws for every variant: same A seed)
    variants = {}
    sv = None
    for v, spec in STUDY_VARIANTS.items():
        if spec is None:
            variants[v] = {"label": STUDY_LABELS[v], "init": "none", "pinv_rcond": None}
            continue
        agent = _make_agent(
            study_config(cfg, v), qnet, demos_dir, s["init_seed"], s["agent_seed"], **pair
        )
        A = np.asarray(agent.A, dtype=np.float64)
        sv = agent.init_info["singular_values"]
        variants[v] = {
            "label": STUDY_LABELS[v],
            "init": spec[0],
            "pinv_rcond": spec[1] if spec[0] == "eq9" else None,
            "rank": int(agent.init_info["rank"]),
            "A_norm_fro": float(np.linalg.norm(A)),
            "A_norm_2": float(np.linalg.norm(A, 2)),
            "A_asymmetry": float(np.linalg.norm(A - A.T) / np.linalg.norm(A)),
            "beta0_norm_fro": float(np.linalg.norm(agent.beta)),
            "is_config": _is_config_variant(cfg, v),
        }
    out = stage_path(cfg, "init-study", root)
    artifacts.save_records(out / "episodes.npz", df)
    artifacts.save_npz(out / "singular_values.npz", {"H_T_T": np.asarray(sv)})
    artifacts.save_json(
        out / "study.json",
        {
            "variants": variants,
            "a_seed_scores": seeds,
            "selected": s,
            "score_rule": SELECTION_RULE,
        },
    )
    clear_tasks(cfg, "init-study", root)
    return _write_provenance(
        cfg,
        "init-study",
        root,
        started,
        t0,
        inputs,
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={
            "offline_per_variant": st.offline_episodes,
            "online_per_variant": st.online_episodes,
            "a_seeds": st.a_seeds,
            "per_a_seed": st.seed_episodes,
            "total": len(df),
        },
        extra={"variants": list(STUDY_VARIANTS)},
    )


def study_seed_scores(cfg: Config, df, root: Path | None) -> dict[str, list[float]]:
    """Selection scores (:func:`run_score`) of the best agent's A seeds 0..a_seeds-1 over
    their first ``study.seed_episodes`` episodes, per updating variant; the variant the
    select stage ran is scored from the select stage's records (the same episodes)."""
    s = _selected(cfg, root)
    st = cfg.study
    out = {}
    for v, spec in STUDY_VARIANTS.items():
        if spec is None:
            continue
        if _is_config_variant(cfg, v):
            sel = load_records(cfg, "select", root, include_diverged=True)
            g = sel[sel["agent_seed"] == s["agent_seed"]]
            runs = [g[g["init_seed"] == i].iloc[: st.seed_episodes] for i in range(st.a_seeds)]
        else:
            g = df[(df["variant"] == v) & (df["protocol"] == "a_seeds")]
            runs = [g[g["init_seed"] == i] for i in range(st.a_seeds)]
        out[v] = [run_score(r) for r in runs]
    return out


def _offline_updated_agent(cfg: Config, root: Path | None):
    """(selection, the offline-updated agent with the selected pair, an environment), in a
    single-thread process state, for the trajectory and timing stages."""
    import gymnasium as gym

    from lander.parallel import limit_threads

    s = _selected(cfg, root)
    agent = _make_agent(
        cfg,
        _qnet_path(cfg, s["agent_seed"], root),
        str(require_current(cfg, "demos", root)),
        s["init_seed"],
        s["agent_seed"],
        s["minibatch"],
        s["steps_per_update"],
        str(require_current(cfg, "offline", root) / "offline_state.npz"),
    )
    limit_threads()
    return s, agent, gym.make("lander/MarsLander-v0", config=cfg.env)


@_stage("trajectory", _EQLM_SECTIONS, ("offline",), "the online agent from the paper's state")
def run_trajectory(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """One online-updating episode from the paper's initial condition (Figures 8-10)."""

    from lander.eqlm import run_episode

    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "trajectory", root)
    s, agent, env = _offline_updated_agent(cfg, root)
    rec = run_episode(
        env,
        agent,
        eval_episode_seed(cfg, "trajectory", 0),
        update=True,
        state=np.array(cfg.evaluate.trajectory_state),
        record_trajectory=True,
    )
    out = stage_path(cfg, "trajectory", root)
    t = np.arange(len(rec["states"])) * cfg.env.dt
    artifacts.save_npz(
        out / "trajectory.npz", {"t": t, "states": rec.pop("states"), "thrusts": rec.pop("thrusts")}
    )
    artifacts.save_json(out / "summary.json", rec)
    return _write_provenance(
        cfg,
        "trajectory",
        root,
        started,
        t0,
        inputs,
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"episodes": 1},
    )


@_stage("timing", _EQLM_SECTIONS, ("offline",), "online update times as measured onboard")
def run_timing(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """``evaluate.timing_updates`` online updates, each timed from adding the latest
    experience to assigning the new weights (the paper's definition, Figure 11)."""

    from lander.eqlm import run_episode

    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "timing", root)
    s, agent, env = _offline_updated_agent(cfg, root)
    start = agent.snapshot()
    ep = 0
    while len(agent.timing.total) < cfg.evaluate.timing_updates:
        agent.restore(start)
        run_episode(env, agent, eval_episode_seed(cfg, "timing", ep), update=True)
        ep += 1
    n = cfg.evaluate.timing_updates
    total = np.array(agent.timing.total[:n])
    algebra = np.array(agent.timing.algebra[:n])
    out = stage_path(cfg, "timing", root)
    artifacts.save_npz(out / "timing.npz", {"total_s": total, "algebra_s": algebra})
    artifacts.save_json(
        out / "summary.json",
        {
            "updates": n,
            "episodes": ep,
            "dtype": cfg.eqlm.dtype,
            "median_s": float(np.median(total)),
            "p99_s": float(np.quantile(total, 0.99)),
            "max_s": float(total.max()),
            "over_sampling_time": int((total > cfg.env.dt).sum()),
            "memory_bytes": agent.memory_bytes(),
            "hardware": artifacts.hardware(),
            "threads": 1,
        },
    )
    return _write_provenance(
        cfg,
        "timing",
        root,
        started,
        t0,
        inputs,
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"updates": n, "episodes": ep},
    )


def load_records(cfg: Config, stage: str, root: Path | None = None, include_diverged: bool = False):
    """Per-episode records of a current stage as a DataFrame.

    Episodes cut short by a non-finite EQLM update (``end_reason == "diverged"``, NaN
    terminal state) are left out unless ``include_diverged``; their number is in
    ``df.attrs["n_diverged"]`` so that a table can say how many it excludes.
    """
    df = artifacts.load_records(require_current(cfg, stage, root) / "episodes.npz")
    diverged = (df["end_reason"] == "diverged") if "end_reason" in df else None
    n = int(diverged.sum()) if diverged is not None else 0
    if n and not include_diverged:
        df = df[~diverged].reset_index(drop=True)
    df.attrs["n_diverged"] = n
    return df


def diverged_note(df) -> str:
    """A sentence for the book when records exclude diverged episodes (else empty)."""
    n = df.attrs.get("n_diverged", 0)
    if not n:
        return ""
    return (
        f"*{n} episode(s) of this stage were cut short by a non-finite EQLM update "
        "(recorded as 'diverged') and are excluded from these statistics.*"
    )


# ---------------------------------------------------------------------------------------
# Stand-alone EQLM stages for trying the agent on any pretrained network
# ---------------------------------------------------------------------------------------


@_stage(
    "eqlm-init",
    ("env", "demos", "dqn", "eqlm"),
    ("pretrain",),
    "equation 9 initialisation of A for one pretrained agent",
    pipeline=False,
)
def run_eqlm_init(
    cfg: Config, root: Path | None = None, *, seeds: list[int] | None = None, **_: Any
) -> dict[str, Any]:
    """Initialise A (eq 9, k0 = 2000) for pretrained agent ``seeds[0]`` (default the first
    pretraining seed) with A seed 0; saves beta0 and A to ``eqlm-init/state.npz``."""
    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "eqlm-init", root)
    agent_seed = int((seeds or [cfg.dqn.seeds[0]])[0])
    agent = _make_agent(
        cfg,
        _qnet_path(cfg, agent_seed, root),
        str(require_current(cfg, "demos", root)),
        0,
        agent_seed,
    )
    out = stage_path(cfg, "eqlm-init", root)
    artifacts.save_npz(out / "state.npz", {"beta": agent.beta, "A": agent.A})
    return _write_provenance(
        cfg,
        "eqlm-init",
        root,
        started,
        t0,
        inputs,
        seeds=[agent_seed, 0],
        episodes={"k0": cfg.eqlm.k0_demo + cfg.eqlm.k0_random},
        extra={"agent_seed": agent_seed},
    )


@_stage(
    "online",
    ("env", "demos", "dqn", "eqlm", "evaluate"),
    ("eqlm-init",),
    "online EQLM episodes from the eqlm-init state",
    pipeline=False,
)
def run_online(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """``evaluate.eval_episodes`` online episodes (each restarting from the eqlm-init beta
    and A), then as many offline episodes (carried); records in ``online/episodes.npz``."""
    started, t0 = artifacts.now_iso(), time.perf_counter()
    inputs = _input_fingerprints(cfg, "online", root)
    prov = artifacts.load_json(require_current(cfg, "eqlm-init", root) / "provenance.json")
    agent_seed = prov["agent_seed"]
    common = dict(
        cfg=cfg,
        stage="eqlm-smoke",
        qnet_path=_qnet_path(cfg, agent_seed, root),
        demos_dir=str(require_current(cfg, "demos", root)),
        agent_seed=agent_seed,
        init_seed=0,
        episodes=cfg.evaluate.eval_episodes,
        state_path=str(stage_path(cfg, "eqlm-init", root) / "state.npz"),
    )
    rows = _eqlm_run(**common, mode="online", labels={"mode": "online"}) + _eqlm_run(
        **common, mode="offline", labels={"mode": "offline"}
    )
    artifacts.save_records(stage_path(cfg, "online", root) / "episodes.npz", _records_frame(rows))
    return _write_provenance(
        cfg,
        "online",
        root,
        started,
        t0,
        inputs,
        seeds=[agent_seed, 0],
        episodes={"online": cfg.evaluate.eval_episodes, "offline": cfg.evaluate.eval_episodes},
    )
