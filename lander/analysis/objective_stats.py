"""The objective test's numbers (chapter 10): on each agent's free falls, does another
controller earn more of the agent's own discounted return (eq 1, ``dqn.gamma``) than the
agent's continuation, and how far is the agent's max_a Q from what it then earns?

Pure functions of the sensitivity stage's ``objective.npz`` rows
(:func:`lander.pipeline.objective_flights.objective_rows`) and its flights.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from lander.analysis import gap_stats
from lander.analysis.reductions import exact_mean

#: The share of free falls beaten by a landing controller above which (lower 95 % bound)
#: the free fall is a failure of the learnt Q-function, and below which (upper bound) the
#: objective asks for it; the verdict rule the chapter states.
VERDICT_SHARE = 0.5
AGENT = "agent"


def _region_of_episodes(flights: pd.DataFrame, region: Mapping[str, Any]) -> pd.DataFrame:
    """(variant, seed, episode) -> whether the episode starts in ``region``."""
    cols = [f"x0_{i}" for i in range(6)]
    out = flights[["variant", "seed", "episode"]].copy()
    out["in_region"] = gap_stats.in_region(flights[cols].to_numpy(), region)
    return out


def episode_table(rows: pd.DataFrame, flights: pd.DataFrame, region: Mapping[str, Any]):
    """One row per (variant, seed, episode, branch step): the agent's own discounted return
    from the branch (``agent``), its max_a Q there (``q_max``), the best discounted return of
    a continuation that lands (``best_landing``, NaN when none lands) and which controller
    earned it, the best of all continuations (``best_other``), and ``in_region``."""
    keys = ["variant", "seed", "episode", "branch_step"]
    own = rows[rows["controller"] == AGENT].set_index(keys)
    others = rows[rows["controller"] != AGENT].copy()
    others["label"] = others["controller"] + "@" + others["param"].map("{:g}".format)
    best_other = others.groupby(keys)["discounted_to_go"].max()
    landing = others[others["landed"].astype(bool)]
    idx = landing.groupby(keys)["discounted_to_go"].idxmax()
    best_landing = landing.loc[idx.to_numpy()].set_index(keys)
    out = pd.DataFrame(
        {
            "agent": own["discounted_to_go"],
            "agent_return": own["return_to_go"],
            "q_max": own["q_max"],
            "best_other": best_other.reindex(own.index),
            "best_landing": best_landing["discounted_to_go"].reindex(own.index),
            "best_landing_return": best_landing["return_to_go"].reindex(own.index),
            "best_landing_by": best_landing["label"].reindex(own.index),
        }
    ).reset_index()
    reg = _region_of_episodes(flights, region)
    return out.merge(reg, on=["variant", "seed", "episode"], how="left")


def agent_verdicts(table: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """Per (variant, seed, branch step) and part (all / in the region / outside): ``n``
    free falls, ``beaten`` (k, rate and Wilson interval: a landing continuation earns more
    discounted return than the agent's own), the mean discounted gain of the best landing
    continuation over the agent's, the mean max_a Q and the mean earned discounted return
    (their difference is the estimate's bias on these states)."""
    out = []
    parts = (("all", None), ("region", True), ("outside", False))
    for (variant, seed, step), grp in table.groupby(["variant", "seed", "branch_step"]):
        for name, flag in parts:
            g = grp if flag is None else grp[grp["in_region"] == flag]
            beaten = (g["best_landing"] > g["agent"]).to_numpy()
            k, n = int(beaten.sum()), int(len(g))
            lo, hi = gap_stats.wilson_interval(k, n, confidence) if n else (np.nan, np.nan)
            gain = g["best_landing"] - g["agent"]
            out.append(
                {
                    "variant": variant,
                    "seed": int(seed),
                    "branch_step": int(step),
                    "part": name,
                    "n": n,
                    "beaten_k": k,
                    "beaten_rate": k / n if n else np.nan,
                    "beaten_low": float(np.asarray(lo)),
                    "beaten_high": float(np.asarray(hi)),
                    "landing_found": int(g["best_landing"].notna().sum()),
                    # pandas' mean skipped the flights with no landing found: so here
                    "mean_gain": exact_mean(gain.dropna()) if gain.notna().any() else np.nan,
                    "mean_q_max": exact_mean(g["q_max"]) if n else np.nan,
                    "mean_agent": exact_mean(g["agent"]) if n else np.nan,
                    "q_bias": exact_mean(g["q_max"] - g["agent"]) if n else np.nan,
                    "verdict": verdict(k, n, confidence),
                }
            )
    return pd.DataFrame(out)


def verdict(k: int, n: int, confidence: float = 0.95) -> str:
    """The chapter's rule on ``k`` of ``n`` free falls beaten by a landing continuation:
    'Q-function fails' when the Wilson interval lies above :data:`VERDICT_SHARE`, 'objective
    asks for it' when it lies below, 'undecided' otherwise (and with no free fall)."""
    if n == 0:
        return "undecided"
    lo, hi = (float(np.asarray(x)) for x in gap_stats.wilson_interval(k, n, confidence))
    if lo > VERDICT_SHARE:
        return "Q-function fails"
    if hi < VERDICT_SHARE:
        return "objective asks for it"
    return "undecided"


def controller_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (variant, branch step, controller, parameter), pooled over seeds and free falls:
    the mean discounted and undiscounted return from the branch, the share that land, and
    the share of episodes in which it earns more discounted return than the agent."""
    keys = ["variant", "seed", "episode", "branch_step"]
    own = rows[rows["controller"] == AGENT].set_index(keys)["discounted_to_go"]
    r = rows.copy()
    r["agent_discounted"] = own.reindex(pd.MultiIndex.from_frame(r[keys])).to_numpy()
    r["beats_agent"] = r["discounted_to_go"] > r["agent_discounted"]
    g = r.groupby(["variant", "branch_step", "controller", "param"], dropna=False, sort=False)
    return g.agg(
        n=("episode", "size"),
        discounted=("discounted_to_go", "mean"),
        undiscounted=("return_to_go", "mean"),
        landed=("landed", "mean"),
        beats_agent=("beats_agent", "mean"),
    ).reset_index()
