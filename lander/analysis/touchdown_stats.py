"""The last metres (chapter 9): is an agent's touchdown what its own objective asks for?

DQN maximises the *discounted* return of eq 1 (``dqn.gamma`` = 0.926, Table 2), while the
book's returns, like the paper's learning curves, are eq 18's rewards summed without
discount. The gap stage continues each flight of an agent from the first state below
fixed altitudes under other controllers, in the same episode and disturbances
(:func:`lander.pipeline.flights.branch_rows`). This module sums those continuations and
compares them with the agent's own, branch by branch.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lander.analysis.gap_stats import as_rows, wilson_interval
from lander.analysis.reductions import discounted_sum

#: The labels that name one agent in the gap stage's flights.
AGENT_KEYS = ("length", "seed", "trained")


def discounted_return(rewards: Any, gamma: float) -> float:
    """sum_i gamma^i r_i over ``rewards`` (dimensionless, eq 18) from the first: the
    quantity eq 1's Q-values estimate, with the first reward undiscounted; the same bits on
    every CPU (:func:`lander.analysis.reductions.discounted_sum`)."""
    r = np.asarray(rewards, dtype=np.float64)
    if r.ndim != 1:
        raise ValueError(f"rewards must be one-dimensional, got shape {r.shape}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
    return discounted_sum(r, gamma)


def branch_summary(branches: pd.DataFrame, dt: float, confidence: float = 0.95) -> list[dict]:
    """One record per agent, altitude and continuing controller (gap stage ``branches``):

    * ``n``: branches (the agent's flights that are not free falls and pass the altitude);
    * ``better``: how many of them the controller's continuation earns more *discounted*
      return than the agent's own (``k``, ``rate``, Wilson ``low``/``high``, fractions), and
      ``better_return``: the same by eq 18's undiscounted return;
    * ``mean_discounted_gain``, ``mean_return_gain``: the mean differences (controller minus
      agent) of the two;
    * ``landed_agent``, ``landed``: the share of the continuations that land by eq 18;
    * ``k_velocity_agent``, ``k_velocity``: median touchdown k-velocity (m/s);
    * ``time_to_go_agent``, ``time_to_go``: median time from the branch to the end (s);
    * ``q_max_mean``, ``discounted_agent_mean``: the mean of the agent's max_a Q at the
      branch states, and of what it then earned (the same sum): its estimate's bias.
    """
    out: list[dict] = []
    if not len(branches):
        return out
    keys = [*AGENT_KEYS, "altitude"]
    for key, grp in branches.groupby(keys, sort=False):
        own = grp[grp["controller"] == "agent"].set_index("episode")
        others = grp[grp["controller"] != "agent"]
        for (name, gain), c in others.groupby(["controller", "gain"], sort=False):
            c = c.set_index("episode").loc[own.index]
            d_disc = c["discounted_to_go"] - own["discounted_to_go"]
            d_ret = c["return_to_go"] - own["return_to_go"]
            n = len(own)
            rec = dict(zip(keys, key, strict=True))
            rec.update(controller=str(name), gain=float(gain), n=n)
            for label, d in (("better", d_disc), ("better_return", d_ret)):
                k = int((d > 0).sum())
                lo, hi = wilson_interval(k, n, confidence)
                rec[label] = {"k": k, "rate": k / n, "low": float(lo), "high": float(hi)}
            rec.update(
                mean_discounted_gain=float(d_disc.mean()),
                mean_return_gain=float(d_ret.mean()),
                landed_agent=float(own["landed"].mean()),
                landed=float(c["landed"].mean()),
                k_velocity_agent=float(own["k_velocity"].median()),
                k_velocity=float(c["k_velocity"].median()),
                time_to_go_agent=float(own["steps_to_go"].median() * dt),
                time_to_go=float(c["steps_to_go"].median() * dt),
                q_max_mean=float(own["q_max"].mean()),
                discounted_agent_mean=float(own["discounted_to_go"].mean()),
            )
            out.append(rec)
    return as_rows(pd.DataFrame(out)) if out else out
