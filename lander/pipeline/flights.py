"""Flying one evaluation episode with a sequence of controllers (chapter 9's gap stage).

:func:`fly` runs the evaluate stage's environment on one of its episodes (initial state and
disturbances from ``env.reset(seed=...)``) under one controller after another;
:class:`GreedyAgent` is a pretrained network acting greedily exactly as the evaluate stage's
fixed-weight agent does; :func:`agent_rows` flies one agent on every evaluation episode and
:func:`follower_rows` does the same for the eq 19-24 velocity tracker of
:func:`lander.demos.tracking.velocity_tracker`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lander.analysis import gap_stats, touchdown_stats
from lander.analysis.reductions import exact_sum
from lander.config import Config
from lander.pipeline.stages import eval_episode_seed

Policy = Callable[[np.ndarray, np.ndarray, int], int]
"""A controller inside :func:`fly`: (scaled observation, state, step since it took over)
-> action."""

Watch = Callable[[int, np.ndarray, np.ndarray, Any], None]
"""Called by :func:`fly` after every step that does not end the episode: (steps flown,
scaled observation, state, the environment)."""


# ---------------------------------------------------------------------------------------
# The agents and the flights
# ---------------------------------------------------------------------------------------


class GreedyAgent:
    """A pretrained network with fixed weights acting greedily, computed exactly as the
    evaluate stage's fixed-weight agent does (features of eq 3 in float32 through the same
    operations as ``net.body``, then Q = h beta in float64), so its episodes are the
    evaluate stage's bit for bit."""

    def __init__(self, net):
        import torch

        from lander.learn.qnet import body_activations

        self._torch, self._body = torch, body_activations
        self.net = net
        self.beta = net.beta()

    def q(self, obs: np.ndarray) -> np.ndarray:
        """The 147 Q-values of one scaled observation."""
        x = self._torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)[None])
        h = self._body(self.net, x)[-1].double().numpy()[0]
        return h @ self.beta

    def __call__(self, obs: np.ndarray, state: np.ndarray, step: int) -> int:
        return int(np.argmax(self.q(obs)))


def net_from_state(cfg: Config, state: dict) -> Any:
    from lander.learn.qnet import QNetwork

    net = QNetwork(cfg.dqn.hidden)
    net.load_state_dict(state)
    net.eval()
    return net


def fly(
    env,
    seed: int,
    phases: list[tuple[int | None, Callable[[np.ndarray], Policy | None]]],
    *,
    trace: bool = False,
    watch: Watch | None = None,
) -> dict[str, Any]:
    """One episode of the evaluate stage's environment (``env.reset(seed=seed)``: its
    initial state and disturbances) flown by a sequence of controllers: each phase is
    (steps, make) where ``make(state)`` builds the controller at the state where it takes
    over (None: it cannot, e.g. no plan; the episode is then recorded as not flown) and
    ``steps`` is how long it flies (None: to the end). Returns the end-of-episode metrics
    (fuel kg, norms m and m/s, k-velocity m/s), reward, steps, end reason, landed, and with
    ``trace`` the states (n + 1, 7), actions (n,), observations (n, 7) and rewards (n,)."""
    obs, info = env.reset(seed=seed)
    state = info["state"]
    states, actions, observations, rewards = [state], [], [], []
    t, done, total = 0, False, 0.0
    for steps, make in phases:
        if done:
            break
        if steps == 0:
            continue
        policy = make(state)
        if policy is None:
            return {"flown": False, "steps": t}
        start = t
        while not done and (steps is None or t - start < steps):
            a = int(policy(obs, state, t - start))
            if trace:
                observations.append(obs)
                actions.append(a)
            obs, reward, terminated, truncated, info = env.step(a)
            state = info["state"]
            total += reward
            t += 1
            done = terminated or truncated
            if trace:
                states.append(state)
                rewards.append(reward)
            if watch is not None and not done:
                watch(t, obs, state, env)
    if not done:
        raise ValueError("the last phase must fly to the end of the episode (steps None)")
    rec = {
        "flown": True,
        "reward": total,
        "steps": t,
        "k_velocity": info["k_velocity"],
        "fuel_used": info["fuel_used"],
        "ij_position": info["ij_position"],
        "ij_velocity": info["ij_velocity"],
        "landed": bool(info["landed"]),
        "end_reason": info["end_reason"],
    }
    if trace:
        rec.update(
            states=np.array(states),
            actions=np.array(actions, dtype=np.int64),
            observations=np.array(observations, dtype=np.float32),
            rewards=np.array(rewards, dtype=np.float64),
        )
    return rec


def fly_episode(
    env, cfg: Config, ep: int, make: Callable[[np.ndarray], Policy | None], watch=None
) -> tuple[dict, np.ndarray]:
    """One evaluate episode under ``make``'s controller: its row (the end-of-episode
    metrics, the fuel of the i and j thrusters, kg, :func:`lander.analysis.gap_stats.lateral_fuel`,
    and the k-velocity, m/s, where it crosses the switch altitude of eq 22 and the
    braking-floor altitude of the demonstrations) and its rewards, step by step."""
    from lander.sim.env import THRUST_TABLE

    gates = (cfg.env.switch_altitude, cfg.demos.brake_floor_altitude)
    rec = fly(env, eval_episode_seed(cfg, "evaluate", ep), [(None, make)], trace=True, watch=watch)
    s, a, rewards = rec.pop("states"), rec.pop("actions"), rec.pop("rewards")
    rec.pop("observations"), rec.pop("flown")
    vk = gap_stats.crossing_values(s[:, 2], s[:, 5], gates)
    fuel_ij = gap_stats.lateral_fuel(s[:, 6], THRUST_TABLE[a])
    row = {"episode": ep, **rec, "fuel_ij": fuel_ij, "vk_switch": vk[0], "vk_floor": vk[1]}
    return row, rewards


def flight_row(env, cfg: Config, ep: int, make: Callable[[np.ndarray], Policy | None]) -> dict:
    """The row of :func:`fly_episode`."""
    return fly_episode(env, cfg, ep, make)[0]


def agent_rows(env, cfg: Config, agent: GreedyAgent, labels: dict[str, Any]) -> list[dict]:
    """The agent on every evaluate episode (:func:`flight_row`), each row with ``labels``."""
    return [
        {**labels, **flight_row(env, cfg, ep, lambda s: agent)}
        for ep in range(cfg.evaluate.eval_episodes)
    ]


# ---------------------------------------------------------------------------------------
# The last metres: each flight continued from fixed altitudes under the tracker
# ---------------------------------------------------------------------------------------


class BranchPoints:
    """A :data:`Watch` that keeps, for each altitude (m), the flight where it first descends
    below it: (steps flown, observation, state, a copy of the environment). The copy
    carries the episode's generator, so a flight continued from it meets the same
    disturbances as the original does."""

    def __init__(self, altitudes) -> None:
        self.altitudes = tuple(float(h) for h in altitudes)
        self.at: dict[float, tuple[int, np.ndarray, np.ndarray, Any]] = {}

    def __call__(self, t: int, obs: np.ndarray, state: np.ndarray, env) -> None:
        for h in self.altitudes:
            if h not in self.at and state[2] < h:
                self.at[h] = (t, np.array(obs), np.array(state), copy.deepcopy(env))


def continue_flight(point: tuple[int, np.ndarray, np.ndarray, Any], policy: Policy) -> dict:
    """Fly a copy of a :class:`BranchPoints` environment to the end under ``policy``: the
    rewards from there (step by step) and the end-of-episode metrics."""
    _, obs, state, env0 = point
    env = copy.deepcopy(env0)  # every continuation from its own copy
    rewards, done, step = [], False, 0
    while not done:
        obs, reward, terminated, truncated, info = env.step(int(policy(obs, state, step)))
        state = info["state"]
        rewards.append(reward)
        step += 1
        done = terminated or truncated
    return {"rewards": np.array(rewards, dtype=np.float64), "info": info}


def branch_controllers(cfg: Config, agent: GreedyAgent) -> dict[tuple[str, float], Policy]:
    """The controllers each branch is continued by, (name, gain K in 1/s) -> policy: at each
    ``gap.follower_gains``, ``tracker`` (the eq 19-24 velocity tracker, nearest action) and
    ``k_tracker`` (the agent's own i and j thrust, the tracker's k thrust), so that the
    second changes only the vertical profile, the one that sets the touchdown speed."""
    from lander.demos.tracking import velocity_tracker

    out: dict[tuple[str, float], Policy] = {}
    for gain in cfg.gap.follower_gains:
        control = velocity_tracker(cfg.env, float(gain), carry=False)  # no state: nearest

        def tracker(obs, state, step, control=control) -> int:
            return control(0.0, state)

        def k_tracker(obs, state, step, control=control) -> int:
            a, b = agent(obs, state, step), control(0.0, state)
            return int(gap_stats.with_k_level(a, gap_stats.k_levels(b)))

        out[("tracker", float(gain))] = tracker
        out[("k_tracker", float(gain))] = k_tracker
    return out


def to_go(rewards: np.ndarray, info: dict, gamma: float) -> dict[str, Any]:
    return {
        "return_to_go": exact_sum(rewards),
        "discounted_to_go": touchdown_stats.discounted_return(rewards, gamma),
        "steps_to_go": int(rewards.size),
        "k_velocity": info["k_velocity"],
        "ij_position": info["ij_position"],
        "landed": bool(info["landed"]),
        "end_reason": info["end_reason"],
    }


def branch_rows(
    cfg: Config, agent: GreedyAgent, row: dict, rewards: np.ndarray, points: BranchPoints
) -> list[dict]:
    """One flight of ``agent`` (its row and rewards from :func:`fly_episode`) continued from each
    of ``points`` by itself (what it did) and by each :func:`branch_controllers`: per
    continuation the eq 18 return from there, its discounted sum with the agent's own
    ``dqn.gamma`` (eq 1, what DQN maximises), the steps left and the touchdown; each row
    also holds the agent's max_a Q at the branch state, its own estimate of that sum."""
    gamma = cfg.dqn.gamma
    controllers = branch_controllers(cfg, agent)
    out = []
    for h, point in points.at.items():
        t, obs = point[0], point[1]
        base = {"episode": row["episode"], "altitude": h, "branch_step": t}
        base["q_max"] = float(np.max(agent.q(obs)))
        own = {"rewards": rewards[t:], "info": row}
        out.append({**base, "controller": "agent", "gain": np.nan, **to_go(**own, gamma=gamma)})
        for (name, gain), policy in controllers.items():
            cont = continue_flight(point, policy)
            out.append({**base, "controller": name, "gain": gain, **to_go(**cont, gamma=gamma)})
    return out


def agent_flights(
    env, cfg: Config, agent: GreedyAgent, labels: dict[str, Any]
) -> tuple[list[dict], list[dict]]:
    """:func:`agent_rows` and, for every flight that is not a free fall, its
    :func:`branch_rows` from each ``gap.branch_altitudes`` it descends through (each row with
    ``labels``)."""
    rows, branches = [], []
    thr = cfg.gap.freefall_k_velocity
    for ep in range(cfg.evaluate.eval_episodes):
        points = BranchPoints(cfg.gap.branch_altitudes)
        row, rewards = fly_episode(env, cfg, ep, lambda s: agent, watch=points)
        rows.append({**labels, **row})
        if not gap_stats.free_fall(row["k_velocity"], thr):
            branches += [{**labels, **b} for b in branch_rows(cfg, agent, row, rewards, points)]
    return rows, branches


def agent_task(
    cfg: Config,
    labels: dict[str, Any],
    branches: bool,
    path: str | None = None,
    state: dict | None = None,
) -> tuple[list[dict], list[dict]]:
    """One agent's flights as a pool task (:func:`lander.pipeline.parallel.run_tasks`): its
    network from ``path`` (a ``qnet.pt``) or from its ``state`` dict, flown in this
    process's own environment. Every episode starts from ``env.reset(seed=...)``, so the
    rows are the same whichever process flies them. With ``branches``
    :func:`agent_flights`, else :func:`agent_rows` and no branches."""
    from lander.learn.dqn import load_qnet
    from lander.sim.env import MarsLanderEnv

    if (path is None) == (state is None):
        raise ValueError("agent_task needs exactly one of path and state")
    net = load_qnet(Path(path), cfg.dqn.hidden) if path is not None else net_from_state(cfg, state)
    env, agent = MarsLanderEnv(config=cfg.env), GreedyAgent(net)
    if branches:
        return agent_flights(env, cfg, agent, labels)
    return agent_rows(env, cfg, agent, labels), []


def follower_rows(env, cfg: Config) -> list[dict]:
    """The eq 19-24 velocity tracker (:func:`lander.demos.tracking.velocity_tracker`) at
    each gain of ``gap.follower_gains`` (1/s), with the sigma-delta carry and with the
    nearest action, on every evaluate episode: what following the reward's target costs
    with the agent's 147 actions, in the same disturbances."""
    from lander.demos.tracking import velocity_tracker

    def make_for(gain: float, carry: bool) -> Callable[[np.ndarray], Policy]:
        def make(state: np.ndarray) -> Policy:
            control = velocity_tracker(cfg.env, gain, carry=carry)  # a fresh carry
            return lambda obs, st, step: control(step * cfg.env.dt, st)

        return make

    rows = []
    for gain in cfg.gap.follower_gains:
        for carry in (True, False):
            label = {"gain": float(gain), "quantiser": "carry" if carry else "nearest"}
            rows += [
                {**label, **flight_row(env, cfg, ep, make_for(gain, carry))}
                for ep in range(cfg.evaluate.eval_episodes)
            ]
    return rows
