"""The experiment stages of paper sections 3.2 and 4, each a function of a config
(registered with :func:`lander.pipeline.framework.register_stage`).

The flow (nothing flows backwards)::

    demos -> pretrain -> select -> pareto -> offline -> evaluate -> trajectory
                                                     \\-> timing
                                            pareto -> init-study (lander.pipeline.study)

This module also re-exports the framework and the EQLM-run helpers, so
``lander.pipeline.stages`` is the one import a notebook or script needs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lander import artifacts
from lander.config import Config
from lander.pipeline.eqlm_runs import (  # noqa: F401 - re-exported
    SELECTION_RULE,
    clear_tasks,
    diverged_note,
    diverged_record,
    eqlm_run,
    eqlm_task,
    eval_episode_seed,
    load_records,
    make_agent,
    pretrained_qnet_path,
    records_frame,
    run_resumable_tasks,
    run_score,
    scaled_median_sum,
)
from lander.pipeline.framework import (  # noqa: F401 - re-exported
    ALL_STAGES,
    STAGES,
    Stage,
    StageRun,
    add_checksums,
    input_fingerprints,
    pool_options,
    register_stage,
    require_current,
    running,
    stage_hash,
    stage_lock,
    stage_order,
    stage_path,
    stage_status,
    write_provenance,
)
from lander.pipeline.pretraining import (  # noqa: F401 - re-exported
    load_comparison_pretrain_logs,
    load_memories,
    load_pretrain_logs,
    logs_at_two_lengths,
    run_demos,
    run_pretrain,
)


def run_args(
    cfg: Config,
    stage: str,
    root: Path | None,
    agent_seed: int,
    init_seed: int,
    *,
    run_cfg: Config | None = None,
    **kw: Any,
) -> dict[str, Any]:
    """The arguments of one :func:`eqlm_run` of ``stage``: pretrained agent ``agent_seed``'s
    network and the preset's demonstrations, A seed ``init_seed``, and ``kw`` (episodes,
    mode, the pair, labels, ...); ``run_cfg`` runs other EQLM settings on the same files."""
    return {
        "cfg": cfg if run_cfg is None else run_cfg,
        "stage": stage,
        "qnet_path": pretrained_qnet_path(cfg, agent_seed, root),
        "demos_dir": str(require_current(cfg, "demos", root)),
        "agent_seed": agent_seed,
        "init_seed": init_seed,
        **kw,
    }


def pretrained_agent(cfg: Config, agent_seed: int, init_seed: int, root: Path | None = None, **kw):
    """The EQLM agent on pretrained agent ``agent_seed``'s network and the preset's
    demonstrations, its A from A seed ``init_seed`` (:func:`make_agent`; ``kw``: the pair,
    a saved state)."""
    return make_agent(
        cfg,
        pretrained_qnet_path(cfg, agent_seed, root),
        str(require_current(cfg, "demos", root)),
        agent_seed=agent_seed,
        init_seed=init_seed,
        **kw,
    )


# ---------------------------------------------------------------------------------------
# select (Table 3)
# ---------------------------------------------------------------------------------------


@register_stage(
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
    job = StageRun(cfg, "select", root)
    require_current(cfg, "pretrain", root)
    sc = cfg.select

    def task(agent_seed, init_seed):
        return run_args(
            cfg,
            "select",
            root,
            agent_seed,
            init_seed,
            episodes=sc.episodes,
            mode="online",
            labels={"agent_seed": agent_seed, "init_seed": init_seed},
        )

    first = {
        f"agent{a:03d}_init{i:03d}": task(a, i) for a in cfg.dqn.seeds for i in range(sc.init_seeds)
    }
    df = run_resumable_tasks(cfg, "select", root, first, job.inputs, resume)
    best_agent, _ = choose_agent(selection_scores(df), cfg.dqn.seeds, sc.init_seeds)
    every = {
        **first,
        **{
            f"agent{best_agent:03d}_init{i:03d}": task(best_agent, i)
            for i in range(sc.init_seeds, sc.best_agent_seeds)
        },
    }
    # the first phase's tasks are found done, so this runs the best agent's extra A seeds
    df = run_resumable_tasks(cfg, "select", root, every, job.inputs, resume=True)
    summary = selection_summary(cfg, df)
    out = stage_path(cfg, "select", root)
    artifacts.save_records(out / "episodes.npz", df)
    clear_tasks(cfg, "select", root)
    artifacts.save_json(out / "selection.json", summary)
    return job.finish(
        seeds=[int(s) for s in cfg.dqn.seeds],
        episodes={
            "per_run": sc.episodes,
            "init_seeds": sc.init_seeds,
            "best_agent_seeds": sc.best_agent_seeds,
            "total": len(df),
        },
    )


def selection_scores(df) -> dict[tuple[int, int], float]:
    """The :func:`run_score` of every (agent, A seed) run in select records ``df``."""
    return {(int(a), int(i)): run_score(g) for (a, i), g in df.groupby(["agent_seed", "init_seed"])}


def choose_agent(
    scores: dict[tuple[int, int], float], agents, init_seeds: int
) -> tuple[int, dict[int, float]]:
    """(best agent, every agent's score) by :data:`SELECTION_RULE`: an agent's score is the
    median of its first ``init_seeds`` runs' scores, the lowest wins (ties: lower seed)."""
    agent_scores = {
        int(a): float(np.median([scores[(a, i)] for i in range(init_seeds)])) for a in agents
    }
    return min(agent_scores, key=lambda a: (agent_scores[a], a)), agent_scores


def selection_summary(cfg: Config, df) -> dict[str, Any]:
    """``selection.json`` from the select stage's records ``df`` (every run, diverged
    episodes included): the best agent and its best A seed by :data:`SELECTION_RULE`, with
    every score. The select stage writes it and ``lander verify`` re-derives it."""
    sc = cfg.select
    scores = selection_scores(df)
    best_agent, agent_scores = choose_agent(scores, cfg.dqn.seeds, sc.init_seeds)
    best_scores = {i: scores[(best_agent, i)] for i in range(sc.best_agent_seeds)}
    best_init = min(best_scores, key=lambda i: (best_scores[i], i))
    return {
        "rule": SELECTION_RULE,
        "best_agent": int(best_agent),
        "best_init_seed": int(best_init),
        "agent_scores": {str(k): v for k, v in agent_scores.items()},
        "run_scores": [
            {"agent_seed": int(a), "init_seed": int(i), "score": s}
            for (a, i), s in sorted(scores.items())
        ],
    }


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
    :func:`lander.analysis.pareto.pair_frequencies` ``freq``."""
    from lander.analysis.pareto import most_frequent

    tied = [tuple(int(x) for x in p) for p in most_frequent(freq)] or [tuple(default)]

    def median_sum(pair):
        g = df[(df["minibatch"] == pair[0]) & (df["steps_per_update"] == pair[1])]
        return scaled_median_sum(g)

    return tied, min(tied, key=lambda p: (median_sum(p), p))


def pareto_pairs(cfg: Config) -> list[tuple[int, int]]:
    """(minibatch, steps per update) pairs of the grid with steps <= minibatch; the
    difference must be even to split equally between the two memories (all grid pairs are)."""
    from lander.analysis.pareto import grid_pairs

    pairs = grid_pairs(cfg.pareto.minibatch, cfg.pareto.steps_per_update)
    return pairs[: cfg.pareto.max_pairs] if cfg.pareto.max_pairs else pairs


@register_stage(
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
    job = StageRun(cfg, "pareto", root)
    sel = load_selection(cfg, root)
    tasks = {
        f"k{k:03d}_n{n:03d}": run_args(
            cfg,
            "pareto",
            root,
            sel["best_agent"],
            sel["best_init_seed"],
            episodes=cfg.pareto.episodes,
            mode="online",
            minibatch=k,
            steps_per_update=n,
            labels={"minibatch": k, "steps_per_update": n},
        )
        for k, n in pareto_pairs(cfg)
    }
    df = run_resumable_tasks(cfg, "pareto", root, tasks, job.inputs, resume)
    mask, summary = pareto_summary(cfg, df)
    df["pareto_optimal"] = mask
    out = stage_path(cfg, "pareto", root)
    artifacts.save_records(out / "episodes.npz", df)
    clear_tasks(cfg, "pareto", root)
    artifacts.save_json(out / "pareto.json", summary)
    return job.finish(
        seeds=[sel["best_agent"], sel["best_init_seed"]],
        episodes={"per_pair": cfg.pareto.episodes, "pairs": len(tasks), "total": len(df)},
    )


def pareto_summary(cfg: Config, df) -> tuple[np.ndarray, dict[str, Any]]:
    """(which episodes are Pareto-optimal, ``pareto.json``) from the pareto stage's records
    ``df`` (every pair's episodes, diverged ones included): the front over (||x_ij||,
    ||v_ij||, |v_k|), each pair's count on it and the pair chosen by :data:`PARETO_RULE`.
    The pareto stage writes them and ``lander verify`` re-derives them."""
    from lander.analysis.pareto import non_dominated, pair_frequencies, paper_objectives

    # diverged episodes (NaN terminal state) cannot be on the front; they are kept and counted
    finite = np.isfinite(paper_objectives(df)).all(axis=1)
    mask = np.zeros(len(df), dtype=bool)
    mask[finite] = non_dominated(paper_objectives(df[finite]))
    labels = list(zip(df["minibatch"], df["steps_per_update"], strict=True))
    freq = pair_frequencies(mask, labels)
    top, chosen = choose_pair(df, freq, default=pareto_pairs(cfg)[0])
    return mask, {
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
    }


def load_pareto(cfg: Config, root: Path | None = None) -> dict[str, Any]:
    """The Pareto summary of a current pareto stage."""
    return artifacts.load_json(require_current(cfg, "pareto", root) / "pareto.json")


# ---------------------------------------------------------------------------------------
# offline, evaluate (Table 5, Figures 5-7), trajectory (Figures 8-10), timing (Figure 11)
# ---------------------------------------------------------------------------------------

EQLM_SECTIONS = ("env", "demos", "dqn", "eqlm", "select", "pareto", "evaluate")


def selected_run(cfg: Config, root: Path | None) -> dict[str, int]:
    sel = load_selection(cfg, root)
    par = load_pareto(cfg, root)["selected"]
    return {"agent_seed": sel["best_agent"], "init_seed": sel["best_init_seed"], **par}


@register_stage("offline", EQLM_SECTIONS, ("pareto",), "EQLM updates carried across episodes")
def run_offline(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """``evaluate.offline_episodes`` episodes of EQLM updates carried from episode to
    episode, from the best agent and A seed with the selected pair; saves beta and A."""
    job = StageRun(cfg, "offline", root)
    s = selected_run(cfg, root)
    out = stage_path(cfg, "offline", root)
    rows = eqlm_run(
        **run_args(
            cfg,
            "offline",
            root,
            s["agent_seed"],
            s["init_seed"],
            episodes=cfg.evaluate.offline_episodes,
            mode="offline",
            minibatch=s["minibatch"],
            steps_per_update=s["steps_per_update"],
            save_state=str(out / "offline_state.npz"),
        )
    )
    artifacts.save_records(out / "episodes.npz", records_frame(rows))
    return job.finish(
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"offline": cfg.evaluate.offline_episodes},
        extra={"selected": s},
    )


@register_stage(
    "evaluate", EQLM_SECTIONS, ("offline",), "pretrained, offline- and online-updated agents"
)
def run_evaluate(
    cfg: Config, root: Path | None = None, *, resume: bool = False, **_: Any
) -> dict[str, Any]:
    """Three agents on the same ``evaluate.eval_episodes`` episodes (each a resumable
    task): pretrained (no updates), offline updated (no online updates), online updated
    (each episode restarts from the offline-updated beta and A)."""
    job = StageRun(cfg, "evaluate", root)
    s = selected_run(cfg, root)
    state = str(require_current(cfg, "offline", root) / "offline_state.npz")
    common = run_args(
        cfg,
        "evaluate",
        root,
        s["agent_seed"],
        s["init_seed"],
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
    df = run_resumable_tasks(cfg, "evaluate", root, tasks, job.inputs, resume)
    out = stage_path(cfg, "evaluate", root)
    artifacts.save_records(out / "episodes.npz", df)
    clear_tasks(cfg, "evaluate", root)
    return job.finish(
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"per_agent": cfg.evaluate.eval_episodes},
    )


#: The A variants of the initialisation study: name -> (init, pinv_rcond), None = fixed.
def _offline_updated_agent(cfg: Config, root: Path | None):
    """(selection, the offline-updated agent with the selected pair, an environment), in a
    single-thread process state, for the trajectory and timing stages."""
    import gymnasium as gym

    from lander.pipeline.parallel import limit_threads

    s = selected_run(cfg, root)
    agent = pretrained_agent(
        cfg,
        s["agent_seed"],
        s["init_seed"],
        root,
        minibatch=s["minibatch"],
        steps_per_update=s["steps_per_update"],
        state_path=str(require_current(cfg, "offline", root) / "offline_state.npz"),
    )
    limit_threads()
    return s, agent, gym.make("lander/MarsLander-v0", config=cfg.env)


@register_stage(
    "trajectory", EQLM_SECTIONS, ("offline",), "the online agent from the paper's state"
)
def run_trajectory(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """One online-updating episode from the paper's initial condition (Figures 8-10)."""

    from lander.learn.eqlm.agent import run_episode

    job = StageRun(cfg, "trajectory", root)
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
    return job.finish(
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"episodes": 1},
    )


@register_stage("timing", EQLM_SECTIONS, ("offline",), "online update times as measured onboard")
def run_timing(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """``evaluate.timing_updates`` online updates, each timed from adding the latest
    experience to assigning the new weights (the paper's definition, Figure 11)."""

    from lander.learn.eqlm.agent import run_episode

    job = StageRun(cfg, "timing", root)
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
    return job.finish(
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"updates": n, "episodes": ep},
    )


# ---------------------------------------------------------------------------------------
# Stand-alone EQLM stages for trying the agent on any pretrained network
# ---------------------------------------------------------------------------------------


@register_stage(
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
    job = StageRun(cfg, "eqlm-init", root)
    agent_seed = int((seeds or [cfg.dqn.seeds[0]])[0])
    agent = pretrained_agent(cfg, agent_seed, 0, root)
    out = stage_path(cfg, "eqlm-init", root)
    artifacts.save_npz(out / "state.npz", {"beta": agent.beta, "A": agent.A})
    return job.finish(
        seeds=[agent_seed, 0],
        episodes={"k0": cfg.eqlm.k0_demo + cfg.eqlm.k0_random},
        extra={"agent_seed": agent_seed},
    )


@register_stage(
    "online",
    ("env", "demos", "dqn", "eqlm", "evaluate"),
    ("eqlm-init",),
    "online EQLM episodes from the eqlm-init state",
    pipeline=False,
)
def run_online(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """``evaluate.eval_episodes`` online episodes (each restarting from the eqlm-init beta
    and A), then as many offline episodes (carried); records in ``online/episodes.npz``."""
    job = StageRun(cfg, "online", root)
    prov = artifacts.load_json(require_current(cfg, "eqlm-init", root) / "provenance.json")
    agent_seed = prov["agent_seed"]
    common = run_args(
        cfg,
        "eqlm-smoke",
        root,
        agent_seed,
        0,
        episodes=cfg.evaluate.eval_episodes,
        state_path=str(stage_path(cfg, "eqlm-init", root) / "state.npz"),
    )
    rows = eqlm_run(**common, mode="online", labels={"mode": "online"}) + eqlm_run(
        **common, mode="offline", labels={"mode": "offline"}
    )
    artifacts.save_records(stage_path(cfg, "online", root) / "episodes.npz", records_frame(rows))
    return job.finish(
        seeds=[agent_seed, 0],
        episodes={"online": cfg.evaluate.eval_episodes, "offline": cfg.evaluate.eval_episodes},
    )
