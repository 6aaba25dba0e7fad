"""Flying one evaluation episode with a sequence of controllers (chapter 9's gap stage).

:func:`fly` runs the evaluate stage's environment on one of its episodes (initial state and
disturbances from ``env.reset(seed=...)``) under one controller after another;
:class:`GreedyAgent` is a pretrained network acting greedily exactly as the evaluate stage's
fixed-weight agent does; :func:`agent_rows` flies one agent on every evaluation episode and
:func:`follower_rows` does the same for the eq 19-24 velocity tracker of
:func:`lander.demos.tracking.velocity_tracker`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from lander.analysis import gap as ga
from lander.config import Config
from lander.pipeline.stages import eval_episode_seed

Policy = Callable[[np.ndarray, np.ndarray, int], int]
"""A controller inside :func:`fly`: (scaled observation, state, step since it took over)
-> action."""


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
) -> dict[str, Any]:
    """One episode of the evaluate stage's environment (``env.reset(seed=seed)``: its
    initial state and disturbances) flown by a sequence of controllers: each phase is
    (steps, make) where ``make(state)`` builds the controller at the state where it takes
    over (None: it cannot, e.g. no plan; the episode is then recorded as not flown) and
    ``steps`` is how long it flies (None: to the end). Returns the end-of-episode metrics
    (fuel kg, norms m and m/s, k-velocity m/s), reward, steps, end reason, landed, and with
    ``trace`` the states (n + 1, 7), actions (n,) and observations (n, 7)."""
    obs, info = env.reset(seed=seed)
    state = info["state"]
    states, actions, observations = [state], [], []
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
        )
    return rec


def _flight_row(env, cfg: Config, ep: int, make: Callable[[np.ndarray], Policy | None]) -> dict:
    """One evaluate episode under ``make``'s controller: the end-of-episode metrics, the
    fuel of the i and j thrusters (kg, :func:`lander.analysis.gap.lateral_fuel`) and the
    k-velocity (m/s) where it crosses the switch altitude of eq 22 and the braking-floor
    altitude of the demonstrations."""
    from lander.sim.env import THRUST_TABLE

    gates = (cfg.env.switch_altitude, cfg.demos.brake_floor_altitude)
    rec = fly(env, eval_episode_seed(cfg, "evaluate", ep), [(None, make)], trace=True)
    s, a = rec.pop("states"), rec.pop("actions")
    rec.pop("observations"), rec.pop("flown")
    vk = ga.crossing_values(s[:, 2], s[:, 5], gates)
    fuel_ij = ga.lateral_fuel(s[:, 6], THRUST_TABLE[a])
    return {"episode": ep, **rec, "fuel_ij": fuel_ij, "vk_switch": vk[0], "vk_floor": vk[1]}


def agent_rows(env, cfg: Config, agent: GreedyAgent, labels: dict[str, Any]) -> list[dict]:
    """The agent on every evaluate episode (:func:`_flight_row`), each row with ``labels``."""
    return [
        {**labels, **_flight_row(env, cfg, ep, lambda s: agent)}
        for ep in range(cfg.evaluate.eval_episodes)
    ]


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
                {**label, **_flight_row(env, cfg, ep, make_for(gain, carry))}
                for ep in range(cfg.evaluate.eval_episodes)
            ]
    return rows
