"""The sensitivity stage's numbers (chapter 10): per (variant, seed) the free-fall rate
overall and in chapter 9's failure region with Wilson intervals, and the bulk's touchdown.

Pure functions of the stage's records: no file is read here except the gap stage's
``summary.json`` by :func:`failure_region_of`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.analysis import gap_stats, metrics
from lander.analysis.reductions import exact_mean

#: Initial-state columns of the flights, in :data:`lander.analysis.gap_stats.STATE_NAMES` order.
STATE_COLUMNS = tuple(f"x0_{i}" for i in range(6))
#: Episodes at the end of pretraining whose mean reward the table gives (as the paper).
LAST_EPISODES = 100


def failure_region_of(gap_dir: Path) -> dict[str, Any]:
    """Chapter 9's failure region (variable, low, high, closed) from the gap stage's
    ``summary.json``."""
    path = Path(gap_dir) / "summary.json"
    if not path.exists():
        raise artifacts.ArtifactError(f"{path} is missing: run the gap stage first")
    return dict(artifacts.load_json(path)["rule"]["region"])


def agent_summary(
    flights: pd.DataFrame,
    logs: Mapping[tuple[str, int], Mapping[str, np.ndarray]],
    region: Mapping[str, Any],
    threshold: float,
) -> pd.DataFrame:
    """One row per (variant, seed) of ``flights``: the last-100 mean pretraining reward and
    share landed (eq 18), the free fall (k, n, rate and 95 % Wilson interval) over all
    episodes and in ``region``, and the bulk's (not free falls) median touchdown k-velocity
    (m/s), fuel (kg), ij-position (m) and ij-velocity (m/s)."""
    rows = []
    if not len(flights):
        return pd.DataFrame(rows)
    for (variant, seed), df in flights.groupby(["variant", "seed"], sort=False):
        fell = gap_stats.free_fall(df["k_velocity"].to_numpy(), threshold)
        inside = gap_stats.in_region(df[list(STATE_COLUMNS)].to_numpy(), region)
        bulk = df[~fell]
        log = logs[(variant, int(seed))]
        row: dict[str, Any] = {
            "variant": variant,
            "seed": int(seed),
            "episodes_trained": len(log["reward"]),
            "reward_last100": exact_mean(log["reward"][-LAST_EPISODES:]),
            "landed_last100": float(np.mean(log["landed"][-LAST_EPISODES:])),
        }
        for name, mask in (("all", None), ("region", inside), ("outside", ~inside)):
            rec = gap_stats.rate_record(fell, mask)
            row.update({f"ff_{name}_{k}": v for k, v in rec.items()})
        for col in ("k_velocity", "fuel_used", "ij_position", "ij_velocity"):
            row[f"bulk_{col}"] = float(np.median(bulk[col])) if len(bulk) else np.nan
        row["landed_share"] = float(np.mean(df["landed"]))
        rows.append(row)
    return pd.DataFrame(rows)


def table5_columns(flights: pd.DataFrame, threshold: float) -> pd.DataFrame:
    """Table 5's statistics of each (variant, seed)'s evaluation flights: the median and
    sample SD (:func:`lander.analysis.metrics.terminal_summary`) of the ij-position (m),
    ij-velocity (m/s), signed k-velocity (m/s) and fuel (kg) over every episode, as Table 5
    takes them for its pretrained agent, and over the episodes that do not free-fall
    (k-velocity below ``threshold``), so that the free fall's share of each SD shows. One
    row per (variant, seed, episodes) with columns ``<metric>_<median|sd>`` and
    ``<metric>_sd_without``, and the counts ``n`` and ``free_falls``."""
    rows = []
    for (variant, seed), df in flights.groupby(["variant", "seed"], sort=False):
        fell = gap_stats.free_fall(df["k_velocity"].to_numpy(), threshold)
        every = metrics.terminal_summary(df).iloc[0]
        rest = metrics.terminal_summary(df[~fell]).iloc[0] if (~fell).sum() > 1 else None
        row: dict[str, Any] = {
            "variant": variant,
            "seed": int(seed),
            "n": len(df),
            "free_falls": int(fell.sum()),
        }
        for m in metrics.METRIC_COLUMNS:
            row[f"{m}_median"] = float(every[(m, "median")])
            row[f"{m}_sd"] = float(every[(m, "sd")])
            row[f"{m}_sd_without"] = float(rest[(m, "sd")]) if rest is not None else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def failure_profile(flights: pd.DataFrame, threshold: float) -> pd.DataFrame:
    """What each (variant, seed)'s counted free falls (episodes ending with v_k below
    ``threshold``, m/s) are: the 10 %, 50 % and 90 % points of their touchdown k-velocity
    (m/s), and the medians of their length (control steps) and fuel (kg). A median of tens
    of m/s down after a short flight on little fuel is chapter 9's free fall; a median
    just below the threshold after a full-length descent is a hard landing. One row per
    (variant, seed) with any (NaN statistics for none)."""
    rows = []
    for (variant, seed), df in flights.groupby(["variant", "seed"], sort=False):
        fell = df[gap_stats.free_fall(df["k_velocity"].to_numpy(), threshold)]
        q10, q50, q90 = (
            np.quantile(fell["k_velocity"], [0.1, 0.5, 0.9]) if len(fell) else (np.nan,) * 3
        )
        rows.append(
            {
                "variant": variant,
                "seed": int(seed),
                "n": len(df),
                "free_falls": len(fell),
                "k_velocity_q10": float(q10),
                "k_velocity_median": float(q50),
                "k_velocity_q90": float(q90),
                "steps_median": float(np.median(fell["steps"])) if len(fell) else np.nan,
                "fuel_median": float(np.median(fell["fuel_used"])) if len(fell) else np.nan,
            }
        )
    return pd.DataFrame(rows)


def best_of_n(
    counts: Any,
    episodes: int,
    n_pick: int,
    bound: float,
    rng: np.random.Generator,
    draws: int = 20_000,
) -> dict[str, Any]:
    """What keeping the best of ``n_pick`` pretrained seeds would give, from the free-fall
    counts ``counts`` of our seeds (each of ``episodes`` evaluation episodes), if the
    paper's selection had picked by the free-fall rate itself (the most its selection by
    the learning curve could do):

    * ``resampled``: ``n_pick`` seeds drawn with replacement from ours, the best measured
      rate of each draw (it can never beat our best seed);
    * ``logit_normal``: per-seed true rates drawn from a logit-normal fitted to ours (mean
      and SD of the logits of (k + 0.5) / (n + 1)), each measured on ``episodes`` episodes
      (binomial), the best measured rate of each draw;

    each with its median, 5 % and 95 % points and the share of draws whose best is at or
    below ``bound`` (the paper's, 1 of 500 from Table 5's SD). Draws from ``rng``."""
    k = np.asarray(counts, dtype=float)
    if k.ndim != 1 or k.size < 2:
        raise ValueError(f"best_of_n needs the counts of at least two seeds, got {k!r}")
    rates = k / episodes
    picks = rng.integers(0, k.size, size=(draws, n_pick))
    resampled = rates[picks].min(axis=1)
    logits = np.log((k + 0.5) / (episodes - k + 0.5))
    mu, sd = float(np.mean(logits)), float(np.std(logits, ddof=1))
    true = 1.0 / (1.0 + np.exp(-(mu + sd * rng.standard_normal((draws, n_pick)))))
    measured = rng.binomial(episodes, true) / episodes
    fitted = measured.min(axis=1)

    def describe(best: np.ndarray) -> dict[str, float]:
        q05, q50, q95 = np.quantile(best, [0.05, 0.5, 0.95])
        return {
            "median": float(q50),
            "q05": float(q05),
            "q95": float(q95),
            "p_at_or_below_bound": float(np.mean(best <= bound)),
        }

    return {
        "seeds": int(k.size),
        "episodes": int(episodes),
        "n_pick": int(n_pick),
        "bound": float(bound),
        "our_best": float(rates.min()),
        "our_median": float(np.median(rates)),
        "logit_mean": mu,
        "logit_sd": sd,
        "resampled": describe(resampled),
        "logit_normal": describe(fitted),
    }


def training_curves(
    logs: Mapping[tuple[str, int], Mapping[str, np.ndarray]],
    window: int,
    threshold: float,
    partial: frozenset[tuple[str, int]] = frozenset(),
) -> pd.DataFrame:
    """Per (variant, seed) and window of ``window`` consecutive pretraining episodes: the
    mean eq 18 reward, the share landed and the share ending below ``threshold`` m/s (a
    free fall, exploration included); ``partial`` names the seeds still training (their
    logs so far)."""
    rows = []
    for (variant, seed), log in logs.items():
        reward = np.asarray(log["reward"], dtype=float)
        for a in range(0, reward.size, window):
            b = min(a + window, reward.size)
            rows.append(
                {
                    "variant": variant,
                    "seed": int(seed),
                    "partial": (variant, seed) in partial,
                    "start": a,
                    "stop": b,
                    "reward": exact_mean(reward[a:b]),
                    "landed": float(np.mean(np.asarray(log["landed"][a:b], dtype=float))),
                    "free_fall": float(
                        np.mean(gap_stats.free_fall(np.asarray(log["k_velocity"][a:b]), threshold))
                    ),
                }
            )
    return pd.DataFrame(rows)


def smallest_shown_change(
    base_rates: Any, n: int, confidence: float = 0.95
) -> tuple[float, float | None]:
    """What two (or any number of) variant seeds could show against the baseline seeds'
    spread, by chapter 10's rule (a seed counts only when its whole Wilson interval lies
    outside the baseline seeds' range): the smallest rise and fall, in free falls per 1,000
    evaluation flights from the baseline seeds' mean rate, at which a seed's interval on
    ``n`` flights clears the range. ``base_rates``: the baseline seeds' free-fall rates
    (fractions). The fall is None where no count clears the lowest baseline seed (the
    range reaches down to where an interval on ``n`` flights cannot lie below it).

    A lower bound on what the rule detects: a variant's seeds scatter too, and each must
    clear the range."""
    rates = np.asarray(base_rates, dtype=float)
    if rates.size == 0 or n <= 0:
        raise ValueError("need baseline rates and n > 0")
    lo, hi = float(rates.min()), float(rates.max())
    mean = float(rates.mean())
    k = np.arange(n + 1)
    low, high = gap_stats.wilson_interval(k, np.full(k.shape, n), confidence)
    above = k[low > hi]
    below = k[high < lo]
    up = 1000.0 * (above[0] / n - mean) if above.size else np.inf
    down = 1000.0 * (mean - below[-1] / n) if below.size else None
    return float(up), down
