"""Where a greedy agent's over-estimate of a flight's return sits (chapter 10): eq 1's
one-step residual along the flight.

For a flight of the greedy agent, with q_t = max_a Q(s_t, a) (the value of the action it
takes) and rewards r_t (eq 18), t = 0 .. T - 1, the residual of step t is

    delta_t = q_t - (r_t + gamma q_(t+1)),    q_T = 0,

eq 1's target with the network's own next value: a Q-function that fits its target along
this flight has delta = 0. The residuals telescope,

    q_0 - G_0 = sum_t gamma^t delta_t,        G_0 = sum_t gamma^t r_t,

so the over-estimate at the first state (``q_max`` minus what the agent then earns, the
objective test's bias) is the discounted sum of the residuals along the flight, and its
parts say where the Q-function misjudges the flight. A steady residual delta over many
steps gives q_0 - G_0 = delta (1 - gamma^T) / (1 - gamma): a small error, repeated at every
step, is multiplied by the horizon 1 / (1 - gamma) (13.5 steps at gamma = 0.926).

The last step is not bootstrapped, whether the flight ends on the ground or at the time
limit: G_0 is what *this* flight earns, as in the objective test
(:func:`lander.analysis.touchdown.discounted_return`).

Pure functions of the ``bellman`` stage's records (:mod:`lander.pipeline.bellman`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

#: The steps from the first state over which the residual's share of the over-estimate is
#: summed in :func:`flight_summary` (14 steps, 2.8 s: eq 1's horizon at gamma = 0.926).
HORIZON_STEPS = 14
#: Group labels of the flights.
FREE_FALL, BULK = "free falls", "other flights"


def residuals(q: np.ndarray, rewards: np.ndarray, gamma: float) -> np.ndarray:
    """delta_t = q_t - r_t - gamma q_(t+1) with q_T = 0 (module docstring), for the greedy
    values ``q`` (max_a Q at each state flown, shape (T,)) and the rewards (T,)."""
    q = np.asarray(q, dtype=np.float64)
    r = np.asarray(rewards, dtype=np.float64)
    if q.ndim != 1 or q.shape != r.shape or q.size == 0:
        raise ValueError(f"q and rewards must be equal, non-empty 1-d arrays: {q.shape}, {r.shape}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(r))):
        raise ValueError("q and rewards must be finite")
    return q - r - gamma * np.append(q[1:], 0.0)


def flight_summary(q: np.ndarray, rewards: np.ndarray, gamma: float, window: int) -> dict:
    """One flight's decomposition: the over-estimate at its first state (``over``, q_0 -
    G_0), the part of it from the first :data:`HORIZON_STEPS` steps (``over_horizon``), the
    mean residual and mean |residual| over the first ``window`` steps (``delta_mean``,
    ``delta_abs``), what a steady residual of ``delta_mean`` would give (``steady``,
    delta (1 - gamma^T) / (1 - gamma)), the last residual (``delta_end``) and the weight
    gamma^(T-1) with which the last step enters the first state's value (``end_weight``)."""
    delta = residuals(q, rewards, gamma)
    weights = gamma ** np.arange(delta.size)
    head = delta[:window]
    mean = float(np.mean(head))
    steady = mean * (1.0 - gamma**delta.size) / (1.0 - gamma) if gamma < 1 else mean * delta.size
    return {
        "q0": float(q[0]),
        "earned": float(np.sum(weights * np.asarray(rewards, dtype=np.float64))),
        "over": float(np.sum(weights * delta)),
        "over_horizon": float(np.sum((weights * delta)[:HORIZON_STEPS])),
        "delta_mean": mean,
        "delta_abs": float(np.mean(np.abs(head))),
        "steady": float(steady),
        "delta_end": float(delta[-1]),
        "end_weight": float(weights[-1]),
    }


def agent_table(flights: pd.DataFrame, by: tuple[str, ...] = ("length", "seed")) -> pd.DataFrame:
    """One row per agent (the columns ``by``) and group (free falls, other flights) of the
    stage's flight records: flights, and the means of each :func:`flight_summary` column,
    of the first and last k-velocity of the window (m/s) and of the flight's length."""
    cols = ["over", "over_horizon", "delta_mean", "delta_abs", "steady", "end_weight"]
    cols += ["q0", "earned", "vk_start", "vk_window", "steps"]
    out = flights.assign(group=np.where(flights["failed"], FREE_FALL, BULK))
    grouped = out.groupby([*by, "group"], sort=True)
    table = grouped[cols].mean()
    table.insert(0, "n", grouped.size())
    return table.reset_index()


def step_profile(profile: pd.DataFrame) -> pd.DataFrame:
    """The stage's per-step records pooled over the agents of each length and group: per
    step, the flights still flying and their mean residual, reward and k-velocity."""
    keys = ["length", "failed", "step"]
    w = profile["n"].to_numpy(dtype=float)
    cols = ["delta", "reward", "vk"]
    weighted = profile[keys].copy()
    for c in cols:
        weighted[c] = profile[c].to_numpy() * w
    weighted["n"] = w
    sums = weighted.groupby(keys, sort=True).sum()
    for c in cols:
        sums[c] = sums[c] / sums["n"]
    sums["n"] = sums["n"].astype(int)
    return sums.reset_index()
