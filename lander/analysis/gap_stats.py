"""Why our numbers differ from the paper's: the measures of the ``gap`` stage (chapter 9).

Pure functions of per-episode records, logs and states; nothing here runs an episode. The
stage (:mod:`lander.pipeline.gap_stage`) flies the episodes and experiments, the chapter draws
what this module computes. Every threshold is a field of
:class:`lander.config.GapConfig` and is passed in.

* The *free fall*: an episode that ends with its k-velocity below
  ``gap.freefall_k_velocity`` (m/s), whatever ended it (a touchdown, or a climb-away cut
  short while the lander was still falling) - :func:`free_fall`.
* Rates with Wilson score intervals (:func:`wilson_interval`), binned over an initial-state
  variable (:func:`rate_by_bins`) or over two (:func:`rate_grid`), and per window of
  pretraining episodes (:func:`window_rates`).
* Which initial variables matter: the area under the ROC curve of each variable as a
  predictor of the free fall, with a bootstrap interval (:func:`variable_importance`).
* The bulk (the episodes that do not free-fall): median touchdown k-velocity, fuel and
  flight duration with bootstrap intervals (:func:`bulk_summary`), and the most free falls
  a published median and SD allow (:func:`max_count_below`).
* What eqs 19-24 imply at touchdown for a lander that follows the target velocity exactly
  (:func:`target_following_speed`, :func:`target_following_touchdown`).
* Kinematics of the rescue: the vertical stopping margin (:func:`stopping_margin`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from lander.analysis.metrics import stratified_bootstrap_ci
from lander.config import EnvConfig
from lander.sim import dynamics as dyn
from lander.sim.env import END_REASONS, LEVELS_I, LEVELS_J, LEVELS_K

#: The Table 1 variables that vary (the mass is fixed at 2000 kg), in state order.
STATE_NAMES: tuple[str, ...] = ("x_i", "x_j", "x_k", "v_i", "v_j", "v_k")
#: Their units.
STATE_UNITS: dict[str, str] = {
    "x_i": "m",
    "x_j": "m",
    "x_k": "m",
    "v_i": "m/s",
    "v_j": "m/s",
    "v_k": "m/s",
}


# ---------------------------------------------------------------------------------------
# The free fall and its rates
# ---------------------------------------------------------------------------------------


def free_fall(k_velocity: Any, threshold: float) -> np.ndarray:
    """The free-fall rule: True where the final k-velocity (m/s, signed, negative down) is
    below ``threshold`` (m/s, negative). NaN (a diverged episode) is not a free fall."""
    v = np.asarray(k_velocity, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.asarray(v < threshold, dtype=bool)


def wilson_interval(k: Any, n: Any, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval (low, high) of a binomial proportion k / n (fractions).

    ``k`` successes of ``n`` trials (arrays broadcast); NaN where n = 0. The interval is
    (p + z^2 / 2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n), z the normal
    quantile of (1 + confidence) / 2; it stays inside [0, 1] and is not empty at k = 0.
    """
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    if np.any(k < 0) or np.any(k > n):
        raise ValueError("need 0 <= k <= n")
    z = stats.norm.ppf(0.5 + confidence / 2.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1.0 + z * z / n
        centre = (p + z * z / (2.0 * n)) / denom
        half = z * np.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    low = np.where(n > 0, np.clip(centre - half, 0.0, 1.0), np.nan)
    high = np.where(n > 0, np.clip(centre + half, 0.0, 1.0), np.nan)
    return low, high


def _rate_columns(n: np.ndarray, k: np.ndarray, confidence: float) -> dict[str, np.ndarray]:
    low, high = wilson_interval(k, n, confidence)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    return {"n": n.astype(int), "k": k.astype(int), "rate": rate, "low": low, "high": high}


def bin_edges(low: float, high: float, bins: int) -> np.ndarray:
    """``bins`` equal bins over [low, high] (the unit of the variable); one bin of zero
    width when low == high."""
    if bins < 1:
        raise ValueError("bins must be >= 1")
    return np.linspace(low, high, bins + 1)


def _bin_index(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Bin of each value: [e_i, e_i+1), the last bin closed; -1 outside the edges."""
    idx = np.searchsorted(edges, x, side="right") - 1
    idx = np.where(x == edges[-1], len(edges) - 2, idx)
    return np.where((x < edges[0]) | (x > edges[-1]), -1, idx)


def rate_by_bins(
    x: Any, failed: Any, edges: Sequence[float], confidence: float = 0.95
) -> pd.DataFrame:
    """The free-fall rate in each bin of one variable: columns lo, hi (the bin, in the
    variable's unit), n (episodes), k (free falls), rate, low, high (Wilson, fractions)."""
    x = np.asarray(x, dtype=float)
    failed = np.asarray(failed, dtype=bool)
    edges = np.asarray(edges, dtype=float)
    idx = _bin_index(x, edges)
    nb = len(edges) - 1
    n = np.array([(idx == b).sum() for b in range(nb)], dtype=float)
    k = np.array([(failed & (idx == b)).sum() for b in range(nb)], dtype=float)
    return pd.DataFrame({"lo": edges[:-1], "hi": edges[1:], **_rate_columns(n, k, confidence)})


def rate_grid(
    x: Any,
    y: Any,
    failed: Any,
    x_edges: Sequence[float],
    y_edges: Sequence[float],
    confidence: float = 0.95,
) -> pd.DataFrame:
    """The free-fall rate over a grid of two variables, one row per cell: x_lo, x_hi,
    y_lo, y_hi (the cell) and the columns of :func:`rate_by_bins`."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    failed = np.asarray(failed, dtype=bool)
    xe, ye = np.asarray(x_edges, dtype=float), np.asarray(y_edges, dtype=float)
    ix, iy = _bin_index(x, xe), _bin_index(y, ye)
    rows = []
    for a in range(len(xe) - 1):
        for b in range(len(ye) - 1):
            inside = (ix == a) & (iy == b)
            rows.append((xe[a], xe[a + 1], ye[b], ye[b + 1], inside.sum(), (failed & inside).sum()))
    arr = np.array(rows, dtype=float).reshape(-1, 6)
    cols = _rate_columns(arr[:, 4], arr[:, 5], confidence)
    return pd.DataFrame(
        {"x_lo": arr[:, 0], "x_hi": arr[:, 1], "y_lo": arr[:, 2], "y_hi": arr[:, 3], **cols}
    )


def window_rates(
    failed: Any,
    window: int,
    confidence: float = 0.95,
    means: Mapping[str, Any] | None = None,
) -> pd.DataFrame:
    """The free-fall rate per window of ``window`` consecutive episodes (the last one may be
    shorter): start (first episode, 0-based), stop (one past the last), the columns of
    :func:`rate_by_bins`, and the window mean of every array in ``means`` (e.g. epsilon)."""
    failed = np.asarray(failed, dtype=bool)
    if window < 1:
        raise ValueError("window must be >= 1")
    starts = np.arange(0, failed.size, window)
    stops = np.minimum(starts + window, failed.size)
    n = (stops - starts).astype(float)
    k = np.array([failed[a:b].sum() for a, b in zip(starts, stops, strict=True)], dtype=float)
    out = pd.DataFrame({"start": starts, "stop": stops, **_rate_columns(n, k, confidence)})
    for name, values in (means or {}).items():
        v = np.asarray(values, dtype=float)
        out[name] = [float(v[a:b].mean()) for a, b in zip(starts, stops, strict=True)]
    return out


def window_medians(values: Mapping[str, Any], keep: Any, window: int) -> pd.DataFrame:
    """The median of every array in ``values`` over the episodes ``keep`` marks, per window
    of ``window`` consecutive episodes (the windows of :func:`window_rates`); NaN in a
    window that keeps none."""
    keep = np.asarray(keep, dtype=bool)
    if window < 1:
        raise ValueError("window must be >= 1")
    starts = np.arange(0, keep.size, window)
    stops = np.minimum(starts + window, keep.size)
    out = {}
    for name, v in values.items():
        v = np.asarray(v, dtype=float)
        out[name] = [
            float(np.median(v[a:b][keep[a:b]])) if keep[a:b].any() else math.nan
            for a, b in zip(starts, stops, strict=True)
        ]
    return pd.DataFrame(out)


def seed_initial_states(env: Any, seed: int, episodes: int) -> np.ndarray:
    """Initial states (m, m/s, kg) of a pretraining seed's first ``episodes`` episodes
    (:func:`lander.learn.dqn.episode_seed`: each reproducible without the run's RNG)."""
    from lander.learn.dqn import episode_seed

    return np.array([env.reset(seed=episode_seed(seed, e))[1]["state"] for e in range(episodes)])


def pretrain_windows(
    env: Any,
    logs: Mapping[tuple[str, int], Mapping],
    threshold: float,
    region: Mapping,
    window: int,
) -> pd.DataFrame:
    """Per ``window`` pretraining episodes of every (length, seed) log: the free-fall rate
    overall and among the episodes that start in the failure ``region``, the mean epsilon,
    and the bulk's medians (the touchdowns that are not free falls, so that climb-aways
    and time-outs of the exploring agent stay out): touchdown k-velocity (m/s), fuel (kg)
    and flight duration (s, ``env.cfg.dt`` per logged step)."""
    frames = []
    for (length, seed), log in sorted(logs.items()):
        kv = np.asarray(log["k_velocity"], dtype=float)
        failed = free_fall(kv, threshold)
        inside = in_region(seed_initial_states(env, seed, kv.size), region)
        w = window_rates(failed, window, means={"epsilon": log["epsilon"]})
        wr = [
            rate_record(failed[a:b], inside[a:b])
            for a, b in zip(w["start"], w["stop"], strict=True)
        ]
        bulk = window_medians(
            {
                "k_velocity_bulk": kv,
                "fuel_bulk": log["fuel_used"],
                "duration_bulk": np.asarray(log["steps"], dtype=float) * env.cfg.dt,
            },
            ~failed & (np.asarray(log["end_reason"]) == END_REASONS.index("touchdown")),
            window,
        )
        frames.append(
            pd.concat([w, bulk], axis=1).assign(
                length=length,
                seed=seed,
                episodes_logged=kv.size,
                n_region=[r["n"] for r in wr],
                k_region=[r["k"] for r in wr],
                rate_region=[r["rate"] for r in wr],
                low_region=[r["low"] for r in wr],
                high_region=[r["high"] for r in wr],
            )
        )
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


# ---------------------------------------------------------------------------------------
# Which initial variables matter
# ---------------------------------------------------------------------------------------


def auc(x: Any, failed: Any) -> float:
    """Area under the ROC curve of ``x`` as a score for the free fall: the probability that
    a free-fall episode's value exceeds a non-failing episode's (ties count one half; the
    Mann-Whitney U over n_fail n_ok). 0.5: no information; near 0 or 1: the variable
    separates the two. NaN when either class is empty."""
    x = np.asarray(x, dtype=float)
    failed = np.asarray(failed, dtype=bool)
    n1, n0 = int(failed.sum()), int((~failed).sum())
    if n1 == 0 or n0 == 0:
        return math.nan
    ranks = stats.rankdata(x)
    u = ranks[failed].sum() - n1 * (n1 + 1) / 2.0
    return float(u / (n1 * n0))


def variable_importance(
    states: Any,
    failed: Any,
    rng: np.random.Generator,
    names: Sequence[str] = STATE_NAMES,
    n_resamples: int = 2000,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """How well each initial variable alone predicts the free fall: its :func:`auc` with a
    percentile bootstrap interval (episodes resampled with replacement from ``rng``) and
    the separation |2 AUC - 1| (0: none, 1: complete). One row per variable, the most
    separating first; ``direction`` says whether free falls start with higher or lower
    values. ``states`` (n, len(names)) in the variables' units."""
    states = np.asarray(states, dtype=float)
    failed = np.asarray(failed, dtype=bool)
    n = len(failed)
    idx = rng.integers(0, n, size=(n_resamples, n)) if n else np.zeros((0, 0), int)
    rows = []
    for c, name in enumerate(names):
        x = states[:, c]
        point = auc(x, failed)
        reps = np.array([auc(x[i], failed[i]) for i in idx])
        reps = reps[np.isfinite(reps)]
        alpha = 1.0 - confidence
        lo, hi = (
            np.quantile(reps, [alpha / 2, 1 - alpha / 2]) if reps.size else (math.nan, math.nan)
        )
        rows.append(
            {
                "variable": name,
                "auc": point,
                "low": float(lo),
                "high": float(hi),
                "separation": abs(2.0 * point - 1.0) if math.isfinite(point) else math.nan,
                "direction": ("higher" if point > 0.5 else "lower" if point < 0.5 else "-")
                if math.isfinite(point)
                else "-",
            }
        )
    out = pd.DataFrame(rows)
    return out.sort_values("separation", ascending=False, na_position="last").reset_index(drop=True)


# ---------------------------------------------------------------------------------------
# The bulk against the paper
# ---------------------------------------------------------------------------------------


def median_interval(
    x: Any, rng: np.random.Generator, n_resamples: int = 2000, confidence: float = 0.95
) -> dict[str, float]:
    """Median of ``x`` (its unit) with a percentile bootstrap interval: keys median, low,
    high, n; NaN for an empty sample."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": math.nan, "low": math.nan, "high": math.nan, "n": 0}
    ci = stratified_bootstrap_ci(x, np.median, n_resamples, confidence, rng)
    return {"median": ci.point, "low": ci.low, "high": ci.high, "n": int(x.size)}


def bulk_summary(
    records: pd.DataFrame,
    dt: float,
    rng: np.random.Generator,
    n_resamples: int = 2000,
    confidence: float = 0.95,
) -> dict[str, dict[str, float]]:
    """Medians with bootstrap intervals of the per-episode terminal metrics of ``records``
    (columns k_velocity m/s, fuel_used kg, ij_position m, ij_velocity m/s, steps) and the
    flight duration ``steps * dt`` (s); also of the lateral fuel (fuel_ij, kg) where the
    records have it."""
    out = {}
    for col in ("k_velocity", "fuel_used", "ij_position", "ij_velocity"):
        if col in records:
            out[col] = median_interval(records[col], rng, n_resamples, confidence)
    out["duration_s"] = median_interval(
        np.asarray(records["steps"], dtype=float) * dt, rng, n_resamples, confidence
    )
    if "fuel_ij" in records:
        out["fuel_ij"] = median_interval(records["fuel_ij"], rng, n_resamples, confidence)
    return out


def sd_lower_bound(k: int, threshold: float, median: float, n: int) -> float:
    """A lower bound on the sample SD (ddof = 1, the unit of the values) of ``n`` values
    with median ``median`` of which ``k`` (< n / 2) lie at or below ``threshold`` < median.

    Any such sample has at least n / 2 values >= the median. Over all samples with k values
    <= threshold and n / 2 values >= median (a relaxation of having that median), the sum
    of squares about the mean is smallest with the k at the threshold, the n / 2 at the
    median and the rest at the mean: k (n / 2) / (k + n / 2) (median - threshold)^2.
    """
    if not threshold < median:
        raise ValueError("threshold must lie below the median")
    if not 0 <= k < n / 2:
        raise ValueError("need 0 <= k < n / 2")
    half = n / 2.0
    ss = k * half / (k + half) * (median - threshold) ** 2
    return math.sqrt(ss / (n - 1))


def max_count_below(threshold: float, median: float, sd: float, n: int) -> int:
    """The most values at or below ``threshold`` that a sample of ``n`` with this median and
    sample SD (ddof = 1) can hold (:func:`sd_lower_bound`): an upper bound on the free falls
    in a published row of median and SD, if its SD is over every episode."""
    k = 0
    while k + 1 < n / 2 and sd_lower_bound(k + 1, threshold, median, n) <= sd:
        k += 1
    return k


# ---------------------------------------------------------------------------------------
# Eqs 19-24 at touchdown
# ---------------------------------------------------------------------------------------


def _vertical_offset_speed(altitude: float, env_cfg: EnvConfig) -> float:
    """c (m/s): minus the k offset of v-hat (eq 23) that applies at ``altitude`` (m)."""
    high = altitude > env_cfg.switch_altitude
    return -(env_cfg.v_hat_offset_high if high else env_cfg.v_hat_offset_low)


def target_following_speed(altitude: float, env_cfg: EnvConfig, tol: float = 1e-12) -> float:
    """Descent speed u (m/s) of a lander directly above the site at ``altitude`` (m, > 0)
    whose velocity (0, 0, -u) *is* the eq 19-24 target velocity at its own state.

    Directly above the site eq 22 gives r-hat = (0, 0, h) (h = x_k below the switch
    altitude, x_k - 15 m above it), so eqs 19-21 and 23 reduce to

        u = v0 (1 - exp(-h / (tau |u - c|))),   c = -(k offset of v-hat) (1 or 2 m/s),

    which has exactly one root with u > c (the right side falls as u grows; at u -> c it is
    v0 > c): the branch a lander coming down from above stays on, since at u = c the target
    is -v0 and any tracking pulls u back above c. Found by bisection on
    :func:`lander.sim.dynamics.target_velocity` itself (the environment's eqs 19-24).
    """
    if not altitude > 0:
        raise ValueError("altitude must be > 0 m")
    kw = dyn.target_velocity_args(env_cfg)
    c = _vertical_offset_speed(altitude, env_cfg)

    def excess(u: float) -> float:
        vt = dyn.target_velocity((0.0, 0.0, altitude), (0.0, 0.0, -u), dyn.SCALAR_OPS, **kw)
        return -vt[2] - u

    lo, hi = c, c + env_cfg.v0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if excess(mid) > 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo < tol:
            break
    return 0.5 * (lo + hi)


def target_following_touchdown(env_cfg: EnvConfig) -> float:
    """The touchdown k-velocity (m/s, signed) of a lander that follows the target velocity
    exactly: the limit of -:func:`target_following_speed` as the altitude goes to 0.

    With u = c + d, d -> 0: exp(-h / (tau d)) = 1 - (c + d) / v0 -> 1 - c / v0, so
    d = h / (tau ln(v0 / (v0 - c))) -> 0 and u -> c: the lander lands at the k offset of
    v-hat below the switch altitude (eq 23), v_k = ``v_hat_offset_low`` (-1 m/s).
    """
    return float(env_cfg.v_hat_offset_low)


def target_following_slope(env_cfg: EnvConfig) -> float:
    """d u / d h (1/s) of :func:`target_following_speed` at the ground: 1 / (tau ln(v0 /
    (v0 - c))) with the values below the switch altitude (eqs 20, 23, 24)."""
    c = -env_cfg.v_hat_offset_low
    return 1.0 / (env_cfg.tau_low * math.log(env_cfg.v0 / (env_cfg.v0 - c)))


def lateral_fuel(mass: Any, thrusts: Any) -> float:
    """Fuel (kg) the i and j thrusters burn along one episode: each step's mass drop (kg)
    times the share of |F_i| + |F_j| in |F_i| + |F_j| + |F_k|. Eq 17's mass flow is the sum
    of the three axes' and constant over a step (the thrust is held), so the split is exact,
    the shortened touchdown step included. ``mass`` (n + 1,) kg; ``thrusts`` (n, 3) N."""
    m = np.asarray(mass, dtype=float)
    f = np.abs(np.asarray(thrusts, dtype=float))
    if f.ndim != 2 or f.shape[1] != 3 or m.shape != (f.shape[0] + 1,):
        raise ValueError(f"need mass (n + 1,) and thrusts (n, 3), got {m.shape}, {f.shape}")
    total = f.sum(axis=1)
    share = np.divide(f[:, 0] + f[:, 1], total, out=np.zeros_like(total), where=total > 0)
    return float(np.sum((m[:-1] - m[1:]) * share))


def crossing_values(altitude: Any, values: Any, gates: Sequence[float]) -> np.ndarray:
    """The value of ``values`` where the ``altitude`` series (m) first falls to each gate
    (m), linearly interpolated between the two samples around the crossing; NaN for a gate
    never reached. A gate at or above the first altitude takes the first value."""
    h = np.asarray(altitude, dtype=float)
    v = np.asarray(values, dtype=float)
    out = np.full(len(gates), np.nan)
    for g, gate in enumerate(gates):
        below = np.flatnonzero(h <= gate)
        if below.size == 0:
            continue
        j = int(below[0])
        if j == 0:
            out[g] = v[0]
            continue
        h0, h1 = h[j - 1], h[j]
        w = (h0 - gate) / (h0 - h1) if h0 != h1 else 1.0
        out[g] = v[j - 1] + w * (v[j] - v[j - 1])
    return out


# ---------------------------------------------------------------------------------------
# Kinematics and the actions of the replay
# ---------------------------------------------------------------------------------------


def stopping_margin(states: Any, env_cfg: EnvConfig) -> np.ndarray:
    """Altitude (m) left when the descent is stopped with full k thrust from each state
    (n, 7), the mass falling as eq 17 burns it and no i, j thrust; +x_k while climbing.
    Negative: no thrust can stop the lander above the ground (disturbances aside).

    With F = F_k,max, c = I_sp g_0 and mdot = F / c, eqs 15-17 give the rocket equation
    v_k(t) = v_k + c ln(m / (m - mdot t)) + g_k t; the stop time T solves v_k(T) = 0
    (bisection), and the altitude lost is
    -(v_k T + (c / mdot) (u ln(u / m) + m - u) + g_k T^2 / 2), u = m - mdot T.
    """
    s = np.atleast_2d(np.asarray(states, dtype=float))
    f = env_cfg.thrust_max[2]
    c = env_cfg.isp * env_cfg.g0
    mdot = f / c
    g = env_cfg.gravity
    out = s[:, 2].copy()
    for i, (vk, m) in enumerate(zip(s[:, 5], s[:, 6], strict=True)):
        if vk >= 0:
            continue
        if f / m + g <= 0:  # full thrust cannot even hold the lander
            out[i] = -math.inf
            continue

        def speed(t: float, vk=vk, m=m) -> float:
            return vk + c * math.log(m / (m - mdot * t)) + g * t

        lo, hi = 0.0, (m - env_cfg.dry_mass) / mdot
        if speed(hi) < 0:  # out of propellant before it stops
            out[i] = -math.inf
            continue
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if speed(mid) < 0 else (lo, mid)
        t = 0.5 * (lo + hi)
        u = m - mdot * t
        drop = vk * t + (c / mdot) * (u * math.log(u / m) + m - u) + 0.5 * g * t * t
        out[i] = s[i, 2] + drop
    return out


def first_negative(x: Any) -> int:
    """Index of the first negative entry, -1 when none."""
    idx = np.flatnonzero(np.asarray(x, dtype=float) < 0)
    return int(idx[0]) if idx.size else -1


def braking_action(state: Any) -> int:
    """The action of full braking (lander.sim.env's action table): F_k at its top level and
    F_i, F_j at their extreme levels against v_i, v_j (zero thrust on an axis at rest)."""
    s = np.asarray(state, dtype=float)

    def level(v: float, levels: np.ndarray) -> int:
        if v < 0:
            return len(levels) - 1
        if v > 0:
            return 0
        return int(np.argmin(np.abs(levels)))

    i, j = level(s[3], LEVELS_I), level(s[4], LEVELS_J)
    return (LEVELS_J.size * i + j) * LEVELS_K.size + (LEVELS_K.size - 1)


def k_levels(actions: Any) -> np.ndarray:
    """The k thrust level (0, 1, 2: 0, 6.5, 13 kN) of each action index."""
    return np.asarray(actions, dtype=int) % LEVELS_K.size


#: The top k thrust level (13 kN), the level of k-braking.
K_TOP: int = LEVELS_K.size - 1


def with_k_level(actions: Any, level: int) -> np.ndarray:
    """Each action index with its k thrust set to ``level`` (0 .. :data:`K_TOP`) and its
    i, j levels kept: ``level=K_TOP`` gives an action's k-braking twin, ``0`` its
    coasting twin."""
    if not 0 <= int(level) <= K_TOP:
        raise ValueError(f"the k level must lie in 0..{K_TOP}, got {level}")
    a = np.asarray(actions, dtype=int)
    return a - k_levels(a) + int(level)


def takeover_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per experiment and number of steps (columns experiment, steps_before): episodes,
    free falls, landings by eq 18, and the median final k-velocity (m/s) of a records
    frame of the gap stage's experiments (columns failed, landed, k_velocity)."""
    if df.empty:
        return pd.DataFrame(
            columns=["experiment", "steps_before", "n", "free_falls", "landed", "median_k"]
        )
    g = df.groupby(["experiment", "steps_before"], sort=True)
    return g.agg(
        n=("failed", "size"),
        free_falls=("failed", "sum"),
        landed=("landed", "sum"),
        median_k=("k_velocity", "median"),
    ).reset_index()


# ---------------------------------------------------------------------------------------
# Summaries for the stage's summary.json
# ---------------------------------------------------------------------------------------


def as_rows(df: pd.DataFrame) -> list[dict[str, Any]]:
    """A frame as a list of JSON-ready dicts (numpy scalars as Python numbers)."""
    return [
        {k: (v.item() if hasattr(v, "item") else v) for k, v in r.items()}
        for r in df.to_dict("records")
    ]


def rate_record(failed: Any, mask: Any = None, confidence: float = 0.95) -> dict[str, Any]:
    """n (episodes), k (free falls), rate and its Wilson interval (fractions), over the
    episodes where ``mask`` holds (all without one)."""
    f = np.asarray(failed, dtype=bool)
    if mask is not None:
        f = f[np.asarray(mask, dtype=bool)]
    lo, hi = wilson_interval(int(f.sum()), int(f.size), confidence)
    rate = float(f.mean()) if f.size else math.nan
    return {"n": int(f.size), "k": int(f.sum()), "rate": rate, "low": float(lo), "high": float(hi)}


def nearest_index(states: Any, candidates: Any, target: int, span: Any) -> int:
    """Index of the candidate row of ``states`` (n, d) nearest to row ``target``, each
    column divided by its ``span`` (a zero span counts as 1); -1 without candidates."""
    s = np.asarray(states, dtype=float)
    span = np.asarray(span, dtype=float)
    span = np.where(span > 0, span, 1.0)
    cand = np.flatnonzero(np.asarray(candidates, dtype=bool))
    if cand.size == 0:
        return -1
    d = np.linalg.norm((s[cand] - s[target]) / span, axis=1)
    return int(cand[np.argmin(d)])


def initial_state_rates(
    states: Any,
    failed: Any,
    low: Sequence[float],
    high: Sequence[float],
    bins: int,
    rng: np.random.Generator,
) -> dict[str, Any]:
    """The free-fall rate over the initial state: :func:`variable_importance` (rows), the
    two most separating variables (``top``), the rate in ``bins`` bins of each Table 1
    range [low, high] (``bins``: variable -> rows of :func:`rate_by_bins`) and over the
    grid of the top two (``grid``: rows of :func:`rate_grid`)."""
    x = np.asarray(states, dtype=float)
    imp = variable_importance(x, failed, rng)
    ranked = [r["variable"] for _, r in imp.iterrows() if math.isfinite(r["auc"])]
    top = (ranked + [v for v in STATE_NAMES if v not in ranked])[:2]
    edges = [bin_edges(low[i], high[i], bins) for i in range(len(STATE_NAMES))]
    ix, iy = (STATE_NAMES.index(v) for v in top)
    grid = rate_grid(x[:, ix], x[:, iy], failed, edges[ix], edges[iy])
    return {
        "importance": as_rows(imp),
        "top_variables": top,
        "bins": {
            v: as_rows(rate_by_bins(x[:, i], failed, edges[i])) for i, v in enumerate(STATE_NAMES)
        },
        "grid": {"x": top[0], "y": top[1], "rows": as_rows(grid)},
    }


def free_fall_facts(records: pd.DataFrame) -> dict[str, Any]:
    """Ranges of the free-fall episodes of ``records`` (columns failed, episode,
    k_velocity m/s, steps, fuel_used kg, ij_position m, end_reason) and the lowest final
    k-velocity of the others (m/s)."""
    f = np.asarray(records["failed"], dtype=bool)
    fe, rest = records[f], records[~f]

    def span(col: str) -> list[float] | None:
        return [float(fe[col].min()), float(fe[col].max())] if len(fe) else None

    return {
        "episodes": [int(e) for e in fe["episode"]],
        "k_velocity": span("k_velocity"),
        "steps": span("steps"),
        "fuel_used": span("fuel_used"),
        "median_ij_position": float(fe["ij_position"].median()) if len(fe) else None,
        "end_reasons": {str(k): int(v) for k, v in fe["end_reason"].value_counts().items()},
        "lowest_other_k_velocity": float(rest["k_velocity"].min()) if len(rest) else None,
    }


def paper_free_fall_bounds(
    threshold: float, tables: Mapping[str, Mapping[str, Mapping[str, Any]]], n: int
) -> dict[str, int]:
    """For every row of the paper's tables (name -> row -> metric -> (median, sd)) whose
    k-velocity median lies above ``threshold``: :func:`max_count_below` of its k-velocity
    median and SD over ``n`` episodes (the most free falls the row can hold)."""
    out = {}
    for table, rows in tables.items():
        for row, cells in rows.items():
            med, sd = cells["k_velocity"]
            if threshold < med:
                out[f"{table}: {row}"] = max_count_below(threshold, med, sd, n)
    return out


def failure_region(rates: Mapping[str, Any]) -> dict[str, Any]:
    """The failure region from :func:`initial_state_rates`: the bin with the highest
    free-fall rate (the first of equals) of the most separating variable. Returns variable,
    low, high (its unit) and ``closed`` (the bin holds its upper edge: the last bin)."""
    var = rates["top_variables"][0]
    rows = list(rates["bins"][var])
    rate = np.array([r["rate"] for r in rows], dtype=float)
    best = int(np.nanargmax(rate)) if np.isfinite(rate).any() else 0
    return {
        "variable": var,
        "low": float(rows[best]["lo"]),
        "high": float(rows[best]["hi"]),
        "closed": best == len(rows) - 1,
    }


def in_region(states: Any, region: Mapping[str, Any]) -> np.ndarray:
    """Whether each initial state (n, >= 6; the columns of :data:`STATE_NAMES`) lies in the
    ``region`` of :func:`failure_region`, bin edges as in :func:`rate_by_bins`."""
    x = np.atleast_2d(np.asarray(states, dtype=float))[:, STATE_NAMES.index(region["variable"])]
    upper = x <= region["high"] if region["closed"] else x < region["high"]
    return (x >= region["low"]) & upper


# ---------------------------------------------------------------------------------------
# Facts of the stage's artifacts, for the chapter
# ---------------------------------------------------------------------------------------


def episode_facts(rep: Mapping[str, np.ndarray], dt: float) -> dict[str, float]:
    """Numbers the chapter states about one replayed episode: its steps, the share of steps
    with each k thrust level, the median gap (Q units) between the chosen action's Q and
    full braking's, the median spread of all 147 Q-values, and the time (s) its stopping
    margin first turns negative (NaN when never)."""
    q, a, brake = rep["q"].astype(float), rep["actions"], rep["brake_action"]
    idx = np.arange(len(a))
    levels = k_levels(a)
    neg = np.flatnonzero(rep["margin"] < 0)
    return {
        "steps": int(len(a)),
        "actions": int(q.shape[1]),
        "k_share": [float((levels == k).mean()) for k in range(3)],
        "median_gap_to_brake": float(np.median(q[idx, a] - q[idx, brake])),
        "median_spread": float(np.median(q.max(axis=1) - q.min(axis=1))),
        "no_return_s": float(neg[0] * dt) if neg.size else math.nan,
        "final_k_velocity": float(rep["states"][-1, 5]),
        "start_speed": float(np.linalg.norm(rep["states"][0, 3:6])),
    }


def takeover_threshold(
    summary: Mapping[str, Any], experiment: str = "takeover"
) -> tuple[int, float] | None:
    """(steps, share no longer free-falling) at the fewest steps flown first by the given
    experiment's controller after which the largest share of the episodes avoids the free
    fall; None without the experiment."""
    t = pd.DataFrame(summary["experiments"])
    g = t[t["experiment"] == experiment] if not t.empty else t
    if g.empty:
        return None
    share = 1 - g["free_falls"] / g["n"]
    best = share.max()
    first = g[share == best].sort_values("steps_before").iloc[0]
    return int(first["steps_before"]), float(best)


def shared_free_falls(episodes: pd.DataFrame) -> dict[str, int]:
    """For each EQLM-updated agent of ``episodes.npz`` (columns ``failed_<agent>``): how many
    of its free falls are free falls of the pretrained agent in the same episode."""
    base = episodes["failed"].to_numpy(dtype=bool)
    return {
        c[len("failed_") :]: int((episodes[c].to_numpy(dtype=bool) & base).sum())
        for c in episodes.columns
        if c.startswith("failed_")
    }


def intervals_overlap(a: Mapping[str, float], b: Mapping[str, float]) -> bool | None:
    """Whether two intervals (dicts with low, high, n) overlap; None when either is empty."""
    if not a.get("n") or not b.get("n"):
        return None
    return not (a["high"] < b["low"] or b["high"] < a["low"])


def count_within_range(
    rows: Sequence[Mapping[str, Any]], ref: Sequence[Mapping[str, Any]], key: str
) -> int:
    """How many ``key`` values of ``rows`` lie within the range (min to max) of ``ref``'s."""
    vals = [r[key] for r in ref]
    return sum(min(vals) <= r[key] <= max(vals) for r in rows)


def ranges_overlap(
    rows: Sequence[Mapping[str, Any]], ref: Sequence[Mapping[str, Any]], key: str
) -> bool:
    """Whether the range (min to max) of ``rows``' ``key`` overlaps that of ``ref``'s."""
    a, b = [r[key] for r in rows], [r[key] for r in ref]
    return not (max(a) < min(b) or max(b) < min(a))
