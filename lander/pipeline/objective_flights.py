"""The objective test on the free fall (chapter 10): does the agent's own objective ask for
the free fall, or does its learnt Q-function fail it?

DQN maximises the discounted return of eq 1 with ``dqn.gamma`` = 0.926 (Table 2). From the
first steps of every free-fall flight of an agent (``sensitivity.objective_steps``: the
initial state, and a few steps later), the same episode (initial state and disturbances)
is continued by the agent itself and by controllers that do not free-fall: the eq 19-24
velocity tracker (:func:`lander.pipeline.flights.branch_controllers`, whole, or for the k
thrust only), and full braking (all axes, or the k thrust alone) for the first
``sensitivity.objective_brake_steps`` steps, then the agent. Each continuation is scored by
the discounted return with the agent's own gamma from the branch state, beside the agent's
max_a Q there, its own estimate of that sum. If a controller earns more discounted return
than the agent's continuation, the free fall is a failure of the learnt Q-function (its
greedy action does not maximise what it is trained to maximise); if the agent's own
continuation earns the most, the objective itself asks for the free fall.

:func:`objective_rows` flies one agent's free-fall episodes; the sensitivity stage runs it
for every agent it flies (:mod:`lander.pipeline.sensitivity_stage`), and
:mod:`lander.analysis.objective_stats` sums the rows.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pandas as pd

from lander.analysis import gap_stats
from lander.config import Config
from lander.pipeline.flights import (
    GreedyAgent,
    Policy,
    branch_controllers,
    continue_flight,
    fly_episode,
    to_go,
)
from lander.pipeline.stages import eval_episode_seed


class StepPoints:
    """A :data:`lander.pipeline.flights.Watch` that keeps the flight after each of ``steps``
    control steps (step 0, the initial state, is taken by :func:`objective_rows` from the
    reset): (steps flown, observation, state, a copy of the environment with its
    generator, so a continuation meets the same disturbances)."""

    def __init__(self, steps) -> None:
        self.steps = tuple(int(s) for s in steps)
        self.at: dict[int, tuple[int, np.ndarray, np.ndarray, Any]] = {}

    def __call__(self, t: int, obs: np.ndarray, state: np.ndarray, env) -> None:
        if t in self.steps and t not in self.at:
            self.at[t] = (t, np.array(obs), np.array(state), copy.deepcopy(env))


def brake_then_agent(agent: GreedyAgent, steps: int, k_only: bool) -> Policy:
    """Full braking (:func:`lander.analysis.gap_stats.braking_action`) for ``steps`` control
    steps, then the agent; with ``k_only`` only the k thrust is forced to its top level and
    the agent keeps its own i and j levels."""

    def policy(obs, state, step) -> int:
        a = agent(obs, state, step)
        if step >= steps:
            return a
        if k_only:
            return int(gap_stats.with_k_level(a, gap_stats.K_TOP))
        return int(gap_stats.braking_action(state))

    return policy


def objective_controllers(cfg: Config, agent: GreedyAgent) -> dict[tuple[str, float], Policy]:
    """(name, parameter) -> policy continued from each branch: ``tracker`` and ``k_tracker``
    at each ``gap.follower_gains`` (gain, 1/s), ``brake`` and ``k_brake`` for each
    ``sensitivity.objective_brake_steps`` (steps) and then the agent."""
    out = dict(branch_controllers(cfg, agent))
    for n in cfg.sensitivity.objective_brake_steps:
        out[("brake", float(n))] = brake_then_agent(agent, int(n), k_only=False)
        out[("k_brake", float(n))] = brake_then_agent(agent, int(n), k_only=True)
    return out


def objective_rows(env, cfg: Config, agent: GreedyAgent, flights: pd.DataFrame) -> pd.DataFrame:
    """Every free-fall flight of ``agent`` among ``flights`` (its rows on the evaluate
    stage's episodes, :func:`lander.pipeline.sensitivity_stage.fly_agent`), flown again and
    continued from each of ``sensitivity.objective_steps`` by itself and by each
    :func:`objective_controllers`: per continuation the eq 18 return and the discounted
    return with ``dqn.gamma`` from the branch state, the touchdown, and the agent's max_a Q
    at the branch state (one row per episode, branch step and controller)."""
    gamma = cfg.dqn.gamma
    steps = cfg.sensitivity.objective_steps
    controllers = objective_controllers(cfg, agent)
    rows: list[dict[str, Any]] = []
    falls = flights[
        gap_stats.free_fall(flights["k_velocity"].to_numpy(), cfg.gap.freefall_k_velocity)
    ]
    for ep in falls["episode"].astype(int):
        points = StepPoints(s for s in steps if s > 0)
        row, rewards = fly_episode(env, cfg, ep, lambda s: agent, watch=points)
        if 0 in steps:
            obs, info = env.reset(seed=eval_episode_seed(cfg, "evaluate", ep))
            points.at[0] = (0, np.array(obs), np.array(info["state"]), copy.deepcopy(env))
        for t in sorted(points.at):
            point = points.at[t]
            base = {"episode": ep, "branch_step": t, "q_max": float(np.max(agent.q(point[1])))}
            base.update({f"s{i}": float(v) for i, v in enumerate(point[2])})
            own = to_go(rewards[t:], row, gamma)
            rows.append({**base, "controller": "agent", "param": np.nan, **own})
            for (name, param), policy in controllers.items():
                cont = continue_flight(point, policy)
                rows.append(
                    {**base, "controller": name, "param": param, **to_go(**cont, gamma=gamma)}
                )
    return pd.DataFrame(rows)
