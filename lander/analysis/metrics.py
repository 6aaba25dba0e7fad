"""Terminal-state summaries and statistics for comparing our runs with the paper.

Per-episode records use these columns (one row per episode):

* ``ij_position``: norm of the terminal i/j position, m
* ``ij_velocity``: norm of the terminal i/j velocity, m/s
* ``k_velocity``: terminal k velocity, m/s, signed (negative is downwards)
* ``fuel_used``: propellant consumed over the episode, kg
* ``landed``: whether the eq. 18 landing condition held at the end (bool)
* ``reward``: cumulative episode reward (dimensionless)

The paper reports medians and standard deviations (Tables 3-5) without saying which SD
estimator it used; we use the sample SD (``ddof=1``). For 500 episodes the difference from
``ddof=0`` is 0.1 %, far below the paper's printed precision.

Uncertainty is quantified with a percentile bootstrap, stratified by seed, implemented here
(rather than with ``scipy.stats.bootstrap``) so that strata of unequal size are pooled before
the statistic is computed, and so that the draws depend only on the supplied Generator.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import stats

from lander.paper import METRICS, STATS, PaperValue

__all__ = [
    "EPISODE_COLUMNS",
    "METRIC_COLUMNS",
    "BootstrapCI",
    "Verdict",
    "compare_summary",
    "compare_to_paper",
    "iqm",
    "median_in_ci_verdict",
    "moving_average",
    "sample_sd",
    "stratified_bootstrap_ci",
    "same_flights",
    "terminal_record",
    "terminal_summary",
]

#: Metrics summarised as in Tables 3 and 5.
METRIC_COLUMNS: tuple[str, ...] = METRICS
#: All per-episode record columns.
EPISODE_COLUMNS: tuple[str, ...] = (*METRICS, "landed", "reward")

Statistic = Callable[..., float | np.ndarray]


def _finite_1d(x: np.ndarray | Sequence[float], name: str = "x") -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def sample_sd(x: np.ndarray, axis: int | None = None) -> float | np.ndarray:
    """Sample standard deviation (ddof=1), in the unit of ``x``; NaN for a single value."""
    arr = np.asarray(x, dtype=float)
    n = arr.size if axis is None else arr.shape[axis]
    if n < 2:
        # np.std would warn about zero degrees of freedom; NaN is the honest answer.
        if axis is None:
            return float("nan")
        return np.full(np.delete(np.array(arr.shape), axis), np.nan)
    out = np.std(arr, axis=axis, ddof=1)
    return float(out) if np.ndim(out) == 0 else out


def terminal_record(
    position: np.ndarray, velocity: np.ndarray, fuel_used: float | np.ndarray
) -> dict[str, float | np.ndarray]:
    """Terminal metrics from terminal state(s).

    Args:
        position: Terminal position (..., 3) relative to the landing site, m.
        velocity: Terminal velocity (..., 3), m/s.
        fuel_used: Fuel consumed, kg (scalar or shape (...)).

    Returns:
        Dict with ``ij_position`` (m), ``ij_velocity`` (m/s), ``k_velocity`` (m/s, signed)
        and ``fuel_used`` (kg).
    """
    x = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    if x.shape[-1] != 3 or v.shape[-1] != 3:
        raise ValueError("position and velocity must have a trailing axis of length 3")
    return {
        "ij_position": np.linalg.norm(x[..., :2], axis=-1),
        "ij_velocity": np.linalg.norm(v[..., :2], axis=-1),
        "k_velocity": v[..., 2],
        "fuel_used": np.asarray(fuel_used, dtype=float),
    }


#: The per-episode record columns two flights must share to be the same flight.
FLIGHT_COLUMNS: tuple[str, ...] = ("reward", "steps", *METRICS)


def same_flights(a: pd.DataFrame, b: pd.DataFrame) -> np.ndarray:
    """Per episode (in ``episode`` order), whether two agents' records of the same episodes
    are equal in every :data:`FLIGHT_COLUMNS` entry, to the bit: the two flew the same
    flight (same initial state and disturbances, so the same actions to the end). Raises
    ValueError when the two do not hold the same episodes."""
    a, b = a.sort_values("episode"), b.sort_values("episode")
    if not np.array_equal(a["episode"].to_numpy(), b["episode"].to_numpy()):
        raise ValueError("the two records do not hold the same episodes")
    same = np.ones(len(a), dtype=bool)
    for col in FLIGHT_COLUMNS:
        same &= a[col].to_numpy() == b[col].to_numpy()
    return same


def terminal_summary(
    data: pd.DataFrame | Mapping[str, np.ndarray],
    *,
    by: str | None = None,
    label: str = "ours",
) -> pd.DataFrame:
    """Median and sample SD (ddof=1) of the terminal metrics, laid out like Tables 3/5.

    Args:
        data: Per-episode records (DataFrame or mapping of column name to array) with the
            columns of :data:`METRIC_COLUMNS`. A missing metric (e.g. no fuel) is skipped.
        by: Optional column to group by (e.g. ``"seed"`` or ``"agent"``): one row per group.
        label: Row label when ``by`` is None.

    Returns:
        DataFrame with (metric, stat) MultiIndex columns, stat in ("median", "sd");
        units m, m/s, m/s (signed k-velocity), kg. A group of one episode has SD NaN.

    Raises:
        ValueError: if no metric column is present, the data are empty, or values are not
            finite.
    """
    frame = data if isinstance(data, pd.DataFrame) else pd.DataFrame(dict(data))
    metrics = [m for m in METRIC_COLUMNS if m in frame.columns]
    if not metrics:
        raise ValueError(f"data has none of the metric columns {METRIC_COLUMNS}")
    if len(frame) == 0:
        raise ValueError("data must contain at least one episode")
    values = frame[metrics].to_numpy(dtype=float)
    if not np.all(np.isfinite(values)):
        raise ValueError("metric values must be finite")

    columns = pd.MultiIndex.from_product([metrics, STATS], names=["metric", "stat"])
    if by is None:
        groups = [(label, frame)]
    else:
        groups = list(frame.groupby(by, sort=True))
    rows = []
    for _, group in groups:
        row = []
        for m in metrics:
            col = group[m].to_numpy(dtype=float)
            row += [float(np.median(col)), float(sample_sd(col))]
        rows.append(row)
    index = pd.Index([g for g, _ in groups], name=by if by is not None else "row")
    return pd.DataFrame(rows, index=index, columns=columns)


def iqm(x: np.ndarray | Sequence[float], axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50 % of values.

    As in Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice"
    (rliable), computed with ``scipy.stats.trim_mean(x, 0.25)``, which removes
    ``int(0.25 * n)`` values from each end. Unit: that of ``x``.

    Args:
        x: Values; flattened when ``axis`` is None.
        axis: Axis along which to compute (used by the vectorised bootstrap).
    """
    arr = np.asarray(x, dtype=float)
    if arr.size == 0:
        raise ValueError("x must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError("x must be finite (no NaN or inf)")
    out = stats.trim_mean(arr, 0.25, axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def moving_average(x: np.ndarray | Sequence[float], window: int) -> np.ndarray:
    """Trailing moving average, as used for learning curves (Fig. 4 uses 200 episodes).

    ``out[i] = mean(x[max(0, i - window + 1) : i + 1])``: the first ``window - 1`` values are
    the mean of all values available so far, so the curve starts at the first episode
    instead of being shortened or padded.

    Args:
        x: 1-D series (e.g. cumulative episode rewards).
        window: Window length in samples, >= 1.

    Returns:
        Float array of the same length as ``x``.
    """
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"x must be 1-D, got shape {arr.shape}")
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    if arr.size == 0:
        return arr.copy()
    csum = np.concatenate([[0.0], np.cumsum(arr)])
    idx = np.arange(1, arr.size + 1)
    lo = np.maximum(idx - window, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


class BootstrapCI(NamedTuple):
    """Bootstrap confidence interval; unpacks as ``low, high, point`` (unit of the data)."""

    low: float
    high: float
    point: float


def _accepts_axis(statistic: Statistic) -> bool:
    """Whether ``statistic`` takes an ``axis`` keyword (then it is applied to a batch)."""
    try:
        return "axis" in inspect.signature(statistic).parameters
    except (TypeError, ValueError):
        # Some C-implemented callables have no introspectable signature.
        return False


def _apply(statistic: Statistic, batch: np.ndarray, vectorised: bool) -> np.ndarray:
    if vectorised:
        return np.asarray(statistic(batch, axis=-1), dtype=float)
    return np.array([statistic(row) for row in batch], dtype=float)


def stratified_bootstrap_ci(
    scores_by_seed: Sequence[np.ndarray] | np.ndarray,
    statistic: Statistic = np.median,
    n_resamples: int = 2000,
    confidence_level: float = 0.95,
    rng: np.random.Generator | None = None,
    *,
    resample_seeds: bool = False,
) -> BootstrapCI:
    """Percentile bootstrap CI of a statistic of pooled per-episode scores, stratified by seed.

    Each resample draws, for every seed (stratum) independently, as many episodes as that
    seed has, with replacement, pools them, and evaluates ``statistic`` on the pool. This
    keeps each seed's share of the pool fixed, as in the stratified bootstrap of Agarwal et
    al. (2021). With ``resample_seeds=True`` the seeds themselves are first drawn with
    replacement (a two-level bootstrap that also reflects seed-to-seed variation; pool sizes
    then vary when seeds have unequal episode counts).

    Implemented here rather than with ``scipy.stats.bootstrap``; all randomness comes from
    ``rng``, so the same Generator state gives the same interval.

    Args:
        scores_by_seed: One 1-D array of per-episode values per seed; a single 1-D array is
            treated as one stratum.
        statistic: Callable on a 1-D array returning a scalar. If it accepts ``axis`` (like
            ``np.median`` or :func:`iqm`) it is applied to whole batches of resamples.
        n_resamples: Number of bootstrap resamples (>= 1).
        confidence_level: Two-sided level in (0, 1).
        rng: Generator supplying all randomness (required).

    Returns:
        ``BootstrapCI(low, high, point)``, where ``point`` is the statistic of the pooled
        original data; units those of the scores.
    """
    if rng is None:
        raise ValueError("rng must be an explicit np.random.Generator")
    if not 0.0 < confidence_level < 1.0:
        raise ValueError("confidence_level must be in (0, 1)")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int | np.integer):
        raise ValueError("n_resamples must be an integer")
    if n_resamples < 1:
        raise ValueError("n_resamples must be >= 1")
    if isinstance(scores_by_seed, np.ndarray) and scores_by_seed.ndim == 1:
        strata = [_finite_1d(scores_by_seed, "scores")]
    else:
        strata = [_finite_1d(s, f"scores_by_seed[{i}]") for i, s in enumerate(scores_by_seed)]
    if not strata:
        raise ValueError("scores_by_seed must contain at least one seed")

    pooled = np.concatenate(strata)
    point = float(statistic(pooled))
    vectorised = _accepts_axis(statistic)

    sizes = np.array([s.size for s in strata])
    replicates = np.empty(n_resamples)
    if resample_seeds:
        # Pools differ in size between resamples, so evaluate them one at a time.
        for b in range(n_resamples):
            chosen = rng.integers(0, len(strata), size=len(strata))
            pool = np.concatenate([strata[c][rng.integers(0, sizes[c], sizes[c])] for c in chosen])
            replicates[b] = float(statistic(pool))
    else:
        # Bound the (batch, pooled size) index array to ~4M entries (32 MB) per batch.
        batch = int(max(1, min(n_resamples, 4_000_000 // pooled.size)))
        for start in range(0, n_resamples, batch):
            nb = min(batch, n_resamples - start)
            parts = [s[rng.integers(0, s.size, size=(nb, s.size))] for s in strata]
            replicates[start : start + nb] = _apply(statistic, np.hstack(parts), vectorised)

    alpha = 1.0 - confidence_level
    low, high = np.quantile(replicates, [alpha / 2.0, 1.0 - alpha / 2.0])
    return BootstrapCI(float(low), float(high), point)


_NAMED_STATISTICS: dict[str, Statistic] = {
    "median": np.median,
    "sd": sample_sd,
    "mean": np.mean,
    "iqm": iqm,
}


@dataclass(frozen=True)
class Verdict:
    """Outcome of comparing one of our statistics with the paper's published value.

    Attributes:
        statistic: Name of the statistic ("median", "sd", ...).
        ours: Our point estimate (unit of the data).
        paper: The paper's value (same unit).
        difference: ``ours - paper``.
        ci_low, ci_high: Our bootstrap CI of the statistic.
        confidence_level: Level of that CI.
        n: Number of episodes behind ``ours``.
        verdict: "consistent" if ``ci_low <= paper <= ci_high``, else "differs".
        key, ref: The paper claim's key and reference, when a PaperValue was given.
    """

    statistic: str
    ours: float
    paper: float
    difference: float
    ci_low: float
    ci_high: float
    confidence_level: float
    n: int
    verdict: str
    key: str = ""
    ref: str = ""

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain dict, e.g. for building a report DataFrame."""
        return asdict(self)


def _as_strata(ours: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    """One stratum for a flat sequence of numbers, else one stratum per element."""
    if isinstance(ours, np.ndarray) and ours.ndim == 1:
        return [ours]
    items = list(ours)
    if not items:
        raise ValueError("ours must not be empty")
    if all(np.ndim(item) == 0 for item in items):
        return [np.asarray(items, dtype=float)]
    return [np.asarray(item, dtype=float) for item in items]


def compare_to_paper(
    ours: np.ndarray | Sequence[np.ndarray],
    paper: float | PaperValue,
    rng: np.random.Generator,
    *,
    statistic: str | Statistic = "median",
    n_resamples: int = 2000,
    confidence_level: float = 0.95,
) -> Verdict:
    """Is the paper's value inside our bootstrap CI of the same statistic?

    Args:
        ours: Our per-episode values (1-D array), or a list of per-seed arrays, which are
            then bootstrapped stratified by seed.
        paper: The published value, or a :class:`~lander.paper.PaperValue` (its key and
            ref are copied into the verdict).
        rng: Generator for the bootstrap.
        statistic: "median", "sd" (ddof=1), "mean", "iqm" or a callable.
        n_resamples: Bootstrap resamples.
        confidence_level: CI level (the paper comparison uses 0.95).

    Returns:
        A :class:`Verdict`. "consistent" means the data cannot distinguish our statistic
        from the paper's at that level; it does not prove equality.
    """
    if isinstance(statistic, str):
        if statistic not in _NAMED_STATISTICS:
            raise ValueError(f"unknown statistic {statistic!r}; use {sorted(_NAMED_STATISTICS)}")
        name, func = statistic, _NAMED_STATISTICS[statistic]
    else:
        name, func = getattr(statistic, "__name__", "statistic"), statistic
    strata = _as_strata(ours)
    ci = stratified_bootstrap_ci(
        strata, func, n_resamples=n_resamples, confidence_level=confidence_level, rng=rng
    )
    key, ref = (paper.key, paper.ref) if isinstance(paper, PaperValue) else ("", "")
    value = float(paper.value) if isinstance(paper, PaperValue) else float(paper)
    inside = ci.low <= value <= ci.high
    return Verdict(
        statistic=name,
        ours=ci.point,
        paper=value,
        difference=ci.point - value,
        ci_low=ci.low,
        ci_high=ci.high,
        confidence_level=confidence_level,
        n=int(sum(np.size(s) for s in strata)),
        verdict="consistent" if inside else "differs",
        key=key,
        ref=ref,
    )


def median_in_ci_verdict(
    ours: np.ndarray | Sequence[np.ndarray],
    paper: float | PaperValue,
    rng: np.random.Generator,
    *,
    n_resamples: int = 2000,
    confidence_level: float = 0.95,
) -> Verdict:
    """:func:`compare_to_paper` for the median: is the paper's median in our 95 % CI?"""
    return compare_to_paper(
        ours,
        paper,
        rng,
        statistic="median",
        n_resamples=n_resamples,
        confidence_level=confidence_level,
    )


def compare_summary(
    records: pd.DataFrame,
    paper_row: pd.Series,
    rng: np.random.Generator,
    *,
    absolute_k_velocity: bool = False,
    n_resamples: int = 2000,
    confidence_level: float = 0.95,
) -> pd.DataFrame:
    """Verdicts for every (metric, stat) cell of one paper table row.

    Args:
        records: Our per-episode records (columns of :data:`METRIC_COLUMNS`).
        paper_row: One row of :func:`lander.paper.table3`/``table4``/``table5``, i.e. a
            Series indexed by (metric, stat).
        rng: Generator for the bootstraps (consumed cell by cell in a fixed order).
        absolute_k_velocity: Use ``abs(k_velocity)``; needed for Table 4, which reports the
            absolute value.
        n_resamples: Bootstrap resamples per cell.
        confidence_level: CI level.

    Returns:
        DataFrame with one row per (metric, stat) and the :class:`Verdict` fields as columns.
    """
    rows = []
    for (metric, stat), value in paper_row.items():
        if metric not in records.columns:
            continue
        values = records[metric].to_numpy(dtype=float)
        if absolute_k_velocity and metric == "k_velocity":
            values = np.abs(values)
        v = compare_to_paper(
            values,
            float(value),
            rng,
            statistic=stat,
            n_resamples=n_resamples,
            confidence_level=confidence_level,
        )
        rows.append({"metric": metric, **v.as_dict()})
    return pd.DataFrame(rows).set_index(["metric", "statistic"])
