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
(:func:`lander.analysis.touchdown_stats.discounted_return`).

The same flights say how close the greedy choice is: the *action gap* at a state, max_a Q
minus the value of braking there (:func:`action_gaps`). Flying the first decision each way
(the agent's action, or an alternative and then the agent: :data:`FIRST_ACTIONS`) says
which one earns more, and so whether the Q-function ranks that decision rightly, and each
action's own over-estimate (:func:`first_decision`).

Pure functions of the ``bellman`` stage's records (:mod:`lander.pipeline.bellman_stage`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lander.analysis import gap_stats
from lander.analysis.reductions import discount_weights, exact_mean, exact_sum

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
    weights = discount_weights(gamma, delta.size)  # reductions: the same bits on every CPU
    head = delta[:window]
    mean = exact_mean(head)
    steady = mean * (1.0 - gamma**delta.size) / (1.0 - gamma) if gamma < 1 else mean * delta.size
    return {
        "q0": float(q[0]),
        "earned": exact_sum(weights * np.asarray(rewards, dtype=np.float64)),
        "over": exact_sum(weights * delta),
        "over_horizon": exact_sum((weights * delta)[:HORIZON_STEPS]),
        "delta_mean": mean,
        "delta_abs": exact_mean(np.abs(head)),
        "steady": float(steady),
        "delta_end": float(delta[-1]),
        "end_weight": float(weights[-1]),
    }


def action_gaps(values: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """At every state flown, how far the greedy action's value lies above two braking
    actions: ``brake``, max_a Q - Q(s, b(s)) with b full braking
    (:func:`lander.analysis.gap_stats.braking_action`), and ``k_brake``, max_a Q - Q(s, a*_k),
    a*_k the greedy action with its k thrust at the top level (its i, j levels kept). Both
    are >= 0 and 0 where the agent takes that action. ``values`` are the 147 Q-values at
    each state (T, 147); ``states`` the states flown (at least T rows, physical units)."""
    v = np.asarray(values, dtype=np.float64)
    s = np.asarray(states, dtype=np.float64)
    actions = gap_stats.LEVELS_I.size * gap_stats.LEVELS_J.size * gap_stats.LEVELS_K.size
    if v.ndim != 2 or v.shape[0] == 0 or v.shape[1] != actions:
        raise ValueError(f"values must have shape (T >= 1, {actions}), got {v.shape}")
    if s.ndim != 2 or s.shape[0] < v.shape[0]:
        raise ValueError(f"{v.shape[0]} Q-value rows need as many states, got {s.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("the Q-values must be finite")
    rows = np.arange(v.shape[0])
    greedy = np.argmax(v, axis=1)
    full = np.array([gap_stats.braking_action(x) for x in s[: v.shape[0]]])
    k_twin = gap_stats.with_k_level(greedy, gap_stats.K_TOP)
    best = v[rows, greedy]
    return best - v[rows, full], best - v[rows, k_twin]


def gap_summary(k_brake: np.ndarray) -> dict:
    """One flight's action gap to k-braking (:func:`action_gaps`) over the first
    :data:`HORIZON_STEPS` steps: its mean (``k_gap_horizon``) and the share of those steps in
    which the agent k-brakes itself (``k_top_horizon``); the first state's gaps to every
    alternative are :func:`first_actions`'."""
    k = np.asarray(k_brake, dtype=np.float64)
    if k.ndim != 1 or k.size == 0:
        raise ValueError(f"the gaps must be a non-empty 1-d array, got shape {k.shape}")
    head = k[:HORIZON_STEPS]
    return {
        "k_gap_horizon": exact_mean(head),
        "k_top_horizon": exact_mean(head == 0.0),
    }


#: The first decision's alternatives, flown from the first state (:func:`first_actions`):
#: name -> what replaces the agent's first action before it flies on.
FIRST_ACTIONS = {
    "brake1": "full braking",
    "k_brake1": "the agent's action with its k thrust at the top",
    "coast1": "the agent's action with its k thrust at zero (less braking)",
    "second1": "the second-best action by Q",
}


def first_actions(values: np.ndarray, state: np.ndarray) -> dict[str, int]:
    """The actions of :data:`FIRST_ACTIONS` at one state, from its 147 Q-values and the
    state (physical units); an alternative may equal the greedy action itself (the agent
    already brakes, or coasts)."""
    v = np.asarray(values, dtype=np.float64)
    greedy = int(np.argmax(v))
    return {
        "brake1": int(gap_stats.braking_action(state)),
        "k_brake1": int(gap_stats.with_k_level(greedy, gap_stats.K_TOP)),
        "coast1": int(gap_stats.with_k_level(greedy, 0)),
        "second1": int(np.argsort(v, kind="stable")[-2]),
    }


def first_decision(flights: pd.DataFrame) -> pd.DataFrame:
    """Per flight, the first decision flown each way of :data:`FIRST_ACTIONS` (the stage's
    columns ``q0``, ``earned`` and, per alternative b, ``b_earned``, the discounted return
    from the first state when b replaces the agent's first action, and ``b_gap``, q0 -
    Q(s_0, b)): ``b_gain``, what b earns more than the agent's own action; ``b_over``,
    Q(s_0, b) minus what b earns, b's over-estimate beside the agent's ``over``;
    ``b_differs``, b is another action than the agent's (gap > 0); and ``b_wins``: b earns
    more although the Q-function values it lower, the first decision ranked wrongly
    against b."""
    out = flights.copy()
    for b in FIRST_ACTIONS:
        out[f"{b}_gain"] = out[f"{b}_earned"] - out["earned"]
        out[f"{b}_over"] = out["q0"] - out[f"{b}_gap"] - out[f"{b}_earned"]
        out[f"{b}_differs"] = out[f"{b}_gap"] > 0
        out[f"{b}_wins"] = (out[f"{b}_gain"] > 0) & out[f"{b}_differs"]
    return out


def agent_table(flights: pd.DataFrame, by: tuple[str, ...] = ("length", "seed")) -> pd.DataFrame:
    """One row per agent (the columns ``by``) and group (free falls, other flights) of the
    stage's flight records: flights, and the means of each :func:`flight_summary` column,
    of the first and last k-velocity of the window (m/s), of the flight's length, of its
    action gaps (:func:`gap_summary`) and of its first decision flown each way
    (:func:`first_decision`; the ``*_wins`` columns become shares of all the flights)."""
    cols = ["over", "over_horizon", "delta_mean", "delta_abs", "steady", "end_weight"]
    cols += ["q0", "earned", "vk_start", "vk_window", "steps"]
    cols += ["k_gap_horizon", "k_top_horizon"]
    cols += [f"{b}_{c}" for b in FIRST_ACTIONS for c in ("gap", "gain", "over", "wins")]
    out = first_decision(flights).assign(group=np.where(flights["failed"], FREE_FALL, BULK))
    grouped = out.groupby([*by, "group"], sort=True)
    table = grouped[cols].mean()
    table.insert(0, "n", grouped.size())
    return table.reset_index()


def step_profile(profile: pd.DataFrame) -> pd.DataFrame:
    """The stage's per-step records pooled over the agents of each length and group: per
    step, the flights still flying and their mean residual, reward, k-velocity and action
    gap to k-braking."""
    keys = ["length", "failed", "step"]
    w = profile["n"].to_numpy(dtype=float)
    cols = ["delta", "reward", "vk", "k_gap"]
    weighted = profile[keys].copy()
    for c in cols:
        weighted[c] = profile[c].to_numpy() * w
    weighted["n"] = w
    sums = weighted.groupby(keys, sort=True).sum()
    for c in cols:
        sums[c] = sums[c] / sums["n"]
    sums["n"] = sums["n"].astype(int)
    return sums.reset_index()


def first_map_summary(first_map: pd.DataFrame) -> pd.DataFrame:
    """Per flight of the stage's first-decision map (``first_map.npz``: for every first
    action a, Q(s_0, a) in ``q`` and what a earns in ``earned``, the discounted return from
    s_0 with the agent flying on; the other columns name the flight): ``map_rank``, the
    place of the agent's own action (the argmax of Q) among the 147 by what they earn (1:
    none earns more); ``map_better``, the share of the other actions that earn more;
    ``map_gain``, what the best first action earns more than the agent's (>= 0);
    ``map_best_k``, the best one's k thrust level (:data:`lander.analysis.gap_stats.K_TOP`:
    k-braking); ``map_better_k0`` .. ``map_better_k2``, the share of the actions at each k
    level (0, 6.5, 13 kN; the agent's own excluded) that earn more; ``map_rho``, Spearman's
    rank correlation of Q(s_0, .) with what the actions earn (average ranks for ties): how
    well the Q-function orders the whole first decision, 1 for a perfect order."""
    actions = gap_stats.LEVELS_I.size * gap_stats.LEVELS_J.size * gap_stats.LEVELS_K.size
    keys = [c for c in first_map.columns if c not in ("action", "q", "earned")]
    rows = []
    for key, grp in first_map.groupby(keys, sort=True):
        grp = grp.sort_values("action")
        if not np.array_equal(grp["action"].to_numpy(), np.arange(actions)):
            raise ValueError(f"flight {key}: the map must hold each of the {actions} actions once")
        q, earned = grp["q"].to_numpy(dtype=float), grp["earned"].to_numpy(dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(earned))):
            raise ValueError(f"flight {key}: Q-values and returns must be finite")
        own, best = int(np.argmax(q)), int(np.argmax(earned))
        ranks_q, ranks_e = pd.Series(q).rank(), pd.Series(earned).rank()
        more, level = earned > earned[own], gap_stats.k_levels(np.arange(actions))
        others = np.arange(actions) != own
        rows.append(
            dict(zip(keys, key, strict=True))
            | {
                "map_rank": int(np.sum(earned > earned[own])) + 1,
                "map_better": float(np.sum(earned > earned[own]) / (actions - 1)),
                "map_gain": float(earned[best] - earned[own]),
                "map_best_k": int(gap_stats.k_levels(best)),
                "map_rho": float(np.corrcoef(ranks_q, ranks_e)[0, 1]),
            }
            | {
                f"map_better_k{k}": float(np.mean(more[others & (level == k)]))
                for k in range(gap_stats.K_TOP + 1)
            }
        )
    return pd.DataFrame(rows, columns=[*keys, *MAP_SUMMARY])


#: The columns :func:`first_map_summary` adds per flight.
MAP_SUMMARY = (
    *("map_rank", "map_better", "map_gain", "map_best_k", "map_rho"),
    *(f"map_better_k{k}" for k in range(gap_stats.K_TOP + 1)),
)


def map_agent_table(
    summary: pd.DataFrame, by: tuple[str, ...] = ("length", "seed")
) -> pd.DataFrame:
    """One row per agent (the columns ``by``) and group of :func:`first_map_summary`'s
    flights: flights mapped (``n``), the median rank of the agent's own first action
    (``rank``), the share of flights on which it is the best (``own_best``), the median
    best gain (``gain``) and Spearman's rho (``rho``), the share on which the best action
    k-brakes (``best_brakes``) and the mean ``map_better_k*`` shares."""
    out = summary.assign(
        group=np.where(summary["failed"], FREE_FALL, BULK),
        own_best=summary["map_rank"] == 1,
        best_brakes=summary["map_best_k"] == gap_stats.K_TOP,
    )
    grouped = out.groupby([*by, "group"], sort=True)
    better = [f"map_better_k{k}" for k in range(gap_stats.K_TOP + 1)]
    table = pd.concat(
        [
            grouped.size().rename("n"),
            grouped[["map_rank", "map_gain", "map_rho"]].median(),
            grouped[["own_best", "best_brakes", *better]].mean(),
        ],
        axis=1,
    ).rename(columns={"map_rank": "rank", "map_gain": "gain", "map_rho": "rho"})
    return table.reset_index()
