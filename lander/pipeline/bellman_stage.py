"""The ``bellman`` stage (chapter 10): eq 1's one-step residual along every free fall of
every agent the gap stage flies, and along some of its other flights, to say where the
learnt Q-function's over-estimate of the free fall sits (:mod:`lander.analysis.bellman_stats`).

Each agent is the gap stage's: this preset's pretrained seeds (``pretrain`` stage) and the
other length's (``gap.long_source``, the very files the gap stage flew, by their SHA-256).
Its free falls (the gap stage's ``failed`` flights) and its first ``bellman.bulk_episodes``
other flights are flown again, greedily with fixed weights, and must end as the gap stage
recorded them (reward, steps and touchdown k-velocity, bit for bit), with every action the
argmax of the 147 Q-values recomputed at its state. Writes ``flights.npz`` (one row per
flight: :func:`lander.analysis.bellman_stats.flight_summary`, its action gaps,
:func:`lander.analysis.bellman_stats.gap_summary`, and its first decision flown each way,
:func:`first_step_branches`), ``profile.npz`` (per agent, group and
step: the mean residual, reward, k-velocity and action gap to k-braking over the flights
still flying) and ``first_map.npz`` (every free fall and the first ``bellman.map_others``
other flights per agent, flown from the first state with each of the 147 first actions:
Q(s_0, a) beside what a earns).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.analysis import bellman_stats
from lander.analysis.reductions import exact_mean
from lander.analysis.touchdown_stats import discounted_return
from lander.config import Config
from lander.pipeline.flights import GreedyAgent, continue_flight, fly, net_from_state
from lander.pipeline.gap_stage import BOOK, LONG, long_seed_weights  # registers after gap
from lander.pipeline.stages import (
    StageRun,
    eval_episode_seed,
    register_stage,
    require_current,
)

#: What each re-flown flight must reproduce of the gap stage's record.
REPRODUCED = ("reward", "steps", "k_velocity")
#: The columns of ``first_map.npz``: per mapped flight and first action, Q(s_0, a) and
#: what a earns (:func:`first_step_earned`).
MAP_COLUMNS = ("length", "seed", "episode", "failed", "action", "q", "earned")


def residual_flight(env, cfg: Config, agent: GreedyAgent, episode: int) -> dict[str, Any]:
    """One evaluate episode flown by ``agent`` with its greedy values: the flight's record
    (:func:`lander.pipeline.flights.fly`), ``q`` (max_a Q at every state flown) and ``vk``
    (the k-velocity at every state, m/s, the last included), ``brake_gap`` and ``k_gap``
    (:func:`lander.analysis.bellman_stats.action_gaps` at every state flown) and ``q_first``
    (the 147 Q-values at the first state). Raises
    ``RuntimeError`` if an action is not the argmax of the Q-values recomputed at its
    state."""
    rec = fly(
        env, eval_episode_seed(cfg, "evaluate", episode), [(None, lambda s: agent)], trace=True
    )
    values = np.array([agent.q(o) for o in rec.pop("observations")])
    if not np.array_equal(np.argmax(values, axis=1), rec["actions"]):
        raise RuntimeError(f"episode {episode}: an action is not the argmax of its Q-values")
    rec["q"] = values.max(axis=1)
    states = rec.pop("states")
    rec["brake_gap"], rec["k_gap"] = bellman_stats.action_gaps(values, states)
    rec["vk"] = states[:, 5]
    rec["q_first"], rec["state0"] = values[0], states[0]
    return rec


def first_step_earned(
    env, cfg: Config, agent: GreedyAgent, episode: int, actions
) -> dict[int, float]:
    """What each first action in ``actions`` earns in an evaluate episode: the discounted
    return with ``dqn.gamma`` from the first state (what Q(s_0, a) estimates) when a
    replaces the agent's first action and the agent flies on, with the same disturbances
    (each flight from a copy of the environment at the first state)."""
    obs, info = env.reset(seed=eval_episode_seed(cfg, "evaluate", episode))
    point = (0, np.array(obs), np.array(info["state"]), copy.deepcopy(env))
    earned: dict[int, float] = {}
    for first in sorted({int(a) for a in actions}):

        def policy(o, s, step, first=first) -> int:
            return first if step == 0 else agent(o, s, step)

        earned[first] = discounted_return(continue_flight(point, policy)["rewards"], cfg.dqn.gamma)
    return earned


def first_decision_map(env, cfg: Config, agent: GreedyAgent, episode: int) -> tuple:
    """The first decision of an evaluate episode flown with each of the 147 first actions
    (the first-decision map of one flight): Q(s_0, .), the agent's 147 values at the first
    state, and what each first action earns (:func:`first_step_earned`, action -> return)."""
    obs, _ = env.reset(seed=eval_episode_seed(cfg, "evaluate", episode))
    q = np.asarray(agent.q(obs), dtype=np.float64)
    return q, first_step_earned(env, cfg, agent, episode, range(q.size))


def map_rows(labels: dict[str, Any], episode: int, failed: bool, q: np.ndarray, earned) -> list:
    """One mapped flight's rows of a ``first_map.npz`` (:data:`MAP_COLUMNS`): per first
    action, Q(s_0, a) and what it earns, each row with ``labels``."""
    return [
        {**labels, "episode": int(episode), "failed": bool(failed), "action": a}
        | {"q": float(q[a]), "earned": earned[a]}
        for a in range(len(q))
    ]


def first_step_branches(
    state: np.ndarray, values: np.ndarray, earned: dict[int, float]
) -> dict[str, float]:
    """The first decision flown each way of :data:`lander.analysis.bellman_stats.FIRST_ACTIONS`
    at the first ``state`` (physical units), from its 147 Q-values ``values`` and what
    each first action earns (``earned``, :func:`first_step_earned`; it must hold every
    alternative): per alternative b, ``b_earned`` and ``b_gap``, max_a Q - Q(s_0, b)."""
    q = np.asarray(values, dtype=np.float64)
    out: dict[str, float] = {}
    for name, first in bellman_stats.first_actions(q, state).items():
        out[f"{name}_earned"] = earned[first]
        out[f"{name}_gap"] = float(q.max() - q[first])
    return out


def bellman_task(
    cfg: Config,
    labels: dict[str, Any],
    expected: list[dict[str, Any]],
    path: str | None = None,
    state: dict | None = None,
) -> tuple[list[dict], list[dict], list[dict]]:
    """One agent's flights as a pool task (:func:`lander.pipeline.parallel.run_tasks`):
    its network from ``path`` (a ``qnet.pt``) or its ``state`` dict; ``expected`` the gap
    stage's rows of the episodes to fly (``episode``, ``failed`` and :data:`REPRODUCED`).
    Returns the flight rows, the per-step profile rows and the first-decision map's rows
    (per mapped flight, every first action: its Q-value at the first state and what it
    earns, :func:`first_step_earned`), each with ``labels``. Mapped are the free falls and
    the first ``bellman.map_others`` other flights."""
    from lander.learn.dqn import load_qnet
    from lander.sim.env import MarsLanderEnv

    if (path is None) == (state is None):
        raise ValueError("bellman_task needs exactly one of path and state")
    net = load_qnet(Path(path), cfg.dqn.hidden) if path is not None else net_from_state(cfg, state)
    env, agent = MarsLanderEnv(config=cfg.env), GreedyAgent(net)
    gamma, window = cfg.dqn.gamma, cfg.bellman.profile_steps
    rows: list[dict] = []
    profile: list[dict] = []
    first_map: list[dict] = []
    others = 0  # other flights seen so far: the first bellman.map_others are mapped
    by_group: dict[bool, list[tuple[np.ndarray, ...]]] = {True: [], False: []}
    for want in expected:
        ep = int(want["episode"])
        rec = residual_flight(env, cfg, agent, ep)
        differ = [k for k in REPRODUCED if rec[k] != want[k]]
        if differ:
            raise artifacts.ArtifactError(
                f"{labels}: episode {ep} flew to another end than the gap stage recorded "
                f"({', '.join(differ)}); rerun `lander run gap --preset {cfg.preset}`"
            )
        q, r, vk = rec["q"], rec["rewards"], rec["vk"]
        failed = bool(want["failed"])
        mapped = failed or others < cfg.bellman.map_others
        others += not failed
        every = range(rec["q_first"].size)
        alternatives = bellman_stats.first_actions(rec["q_first"], rec["state0"]).values()
        earned = first_step_earned(env, cfg, agent, ep, every if mapped else alternatives)
        if mapped:  # the whole first-decision map; the alternatives are among it
            first_map += map_rows(labels, ep, failed, rec["q_first"], earned)
        rows.append(
            {
                **labels,
                "episode": ep,
                "failed": failed,
                "steps": int(rec["steps"]),
                "end_reason": str(rec["end_reason"]),
                "k_velocity": float(rec["k_velocity"]),
                "vk_start": float(vk[0]),
                "vk_window": float(vk[min(window, len(vk) - 1)]),
                **bellman_stats.flight_summary(q, r, gamma, window),
                **bellman_stats.gap_summary(rec["k_gap"]),
                **first_step_branches(rec["state0"], rec["q_first"], earned),
            }
        )
        delta = bellman_stats.residuals(q, r, gamma)
        by_group[failed].append((delta[:window], r[:window], vk[:window], rec["k_gap"][:window]))
    for failed, flights in by_group.items():
        for t in range(window):
            alive = [f for f in flights if len(f[0]) > t]
            if not alive:
                break
            profile.append(
                {
                    **labels,
                    "failed": failed,
                    "step": t,
                    "n": len(alive),
                    **{
                        name: exact_mean([f[i][t] for f in alive])
                        for i, name in enumerate(("delta", "reward", "vk", "k_gap"))
                    },
                }
            )
    return rows, profile, first_map


@register_stage(
    "bellman",
    ("env", "dqn", "evaluate", "gap", "bellman"),
    ("pretrain", "gap"),
    "eq 1's residual along every free fall: where the over-estimate sits",
)
def run_bellman(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """Every agent of the gap stage on its free falls and first other flights, with eq 1's
    residual at every step (module docstring)."""
    from lander.learn.dqn import seed_dir
    from lander.pipeline.framework import pool_options
    from lander.pipeline.parallel import limit_threads, run_tasks

    job = StageRun(cfg, "bellman", root)
    pre_dir = require_current(cfg, "pretrain", root)
    gap_dir = require_current(cfg, "gap", root)
    limit_threads()
    flown = artifacts.load_records(gap_dir / "agents.npz")
    shipped = artifacts.load_json(gap_dir / "provenance.json")["long_seeds"]
    long_seeds, _ = long_seed_weights(cfg, root)
    tasks = []
    for (length, seed), grp in flown.groupby(["length", "seed"], sort=True):
        grp = grp.sort_values("episode")
        picked = pd.concat(
            [grp[grp["failed"]], grp[~grp["failed"]].head(cfg.bellman.bulk_episodes)]
        )
        expected = picked[["episode", "failed", *REPRODUCED]].to_dict("records")
        labels = {"length": str(length), "seed": int(seed)}
        if length == BOOK:
            src: dict[str, Any] = {"path": str(seed_dir(pre_dir, int(seed)) / "qnet.pt")}
        elif length == LONG:
            info = long_seeds.get(int(seed))
            if info is None or info["sha256"] != shipped.get(str(seed), {}).get("sha256"):
                raise artifacts.ArtifactError(
                    f"the other length's seed {seed} is not the file the gap stage flew; "
                    f"rerun `lander run gap --preset {cfg.preset}`"
                )
            src = {"state": info["net"].state_dict()}
        else:
            raise artifacts.ArtifactError(f"unknown length label {length!r} in {gap_dir}")
        tasks.append({"cfg": cfg, "labels": labels, "expected": expected, **src})
    results = run_tasks(bellman_task, tasks, **pool_options(cfg))
    flights, profile = (pd.DataFrame([r for res in results for r in res[i]]) for i in (0, 1))
    first_map = pd.DataFrame([r for res in results for r in res[2]], columns=list(MAP_COLUMNS))
    out = job.out
    artifacts.save_records(out / "flights.npz", flights)
    artifacts.save_records(out / "profile.npz", profile)
    artifacts.save_records(out / "first_map.npz", first_map)
    return job.finish(
        seeds=sorted({int(s) for s in flown["seed"]}),
        episodes={
            "agents": len(tasks),
            "free_falls": int(flights["failed"].sum()),
            "other_flights": int((~flights["failed"]).sum()),
            "mapped": int(first_map.groupby(["length", "seed", "episode"]).ngroups),
        },
        extra={"long_source": cfg.gap.long_source},
    )
