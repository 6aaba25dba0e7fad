"""Pareto (non-dominated) filtering for the EQLM hyperparameter selection of Sec. 4.2.

The paper runs 200 episodes for each of 31 (minibatch, steps per update) pairs
(:func:`grid_pairs`), takes the non-dominated episodes among all 6200 in terms of norm
ij-position, norm ij-velocity and absolute k-velocity (all minimised), and selects the pair
that appears most often on that front.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence

import numpy as np
import pandas as pd

__all__ = [
    "PAPER_OBJECTIVES",
    "grid_pairs",
    "most_frequent",
    "non_dominated",
    "pair_frequencies",
    "paper_objectives",
]

#: Objective columns of Sec. 4.2, all minimised; k_velocity enters as its absolute value.
PAPER_OBJECTIVES: tuple[str, ...] = ("ij_position", "ij_velocity", "k_velocity")


def grid_pairs(minibatch: Sequence[int], steps_per_update: Sequence[int]) -> list[tuple[int, int]]:
    """The (minibatch k, steps per update n_step) pairs searched (Sec. 3.2): every pair of
    the two grids with n_step <= k (an update cannot take more steps than its minibatch
    has samples), k the outer loop, each grid in its given order. The paper's grids give
    31 pairs. The one statement of the rule, for the pipeline and the tests alike.

    Args:
        minibatch: the grid of k (samples per update).
        steps_per_update: the grid of n_step.
    """
    return [(k, n) for k in minibatch for n in steps_per_update if n <= k]


# Number of sorted candidates checked per vectorised block. Memory per block is about
# _BLOCK * (front size + _BLOCK) * d booleans, so a few MB at most for the paper's problem.
_BLOCK = 256


def _dominates(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Boolean matrix D[i, j] = a[i] dominates b[j] (minimisation), via broadcasting."""
    # Objective by objective, so no (len(a), len(b), d) temporary is ever built.
    le = np.ones((a.shape[0], b.shape[0]), dtype=bool)
    lt = np.zeros_like(le)
    for j in range(a.shape[1]):
        col_a, col_b = a[:, j, None], b[None, :, j]
        le &= col_a <= col_b
        lt |= col_a < col_b
    return le & lt


def non_dominated(points: np.ndarray) -> np.ndarray:
    """Mask of the points not dominated by any other point (all objectives minimised).

    Point a dominates point b when a <= b in every objective and a < b in at least one.
    Exact duplicates therefore do not dominate each other: if a duplicated point is
    otherwise non-dominated, every copy is kept (the paper counts episodes, and two episodes
    with identical outcomes are both Pareto-optimal).

    Algorithm: sort the points lexicographically. A dominator of b is never after b in that
    order, and dominance is transitive, so b is dominated iff some *non-dominated* point
    earlier in the order dominates it. Points are swept in blocks, each block being compared
    with the front found so far and with itself, which is O(n * (front + block) * d) and takes
    milliseconds for 6200 x 3 points.

    Args:
        points: Array of shape (n, d) with d >= 1 finite objective values (any units).

    Returns:
        Boolean array of shape (n,), True where the point is non-dominated.

    Raises:
        ValueError: if ``points`` is not 2-D, has no objective columns, or is not finite.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2:
        raise ValueError(f"points must be 2-D (n, d), got shape {pts.shape}")
    n, d = pts.shape
    if d == 0:
        raise ValueError("points must have at least one objective column")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    mask = np.zeros(n, dtype=bool)
    if n == 0:
        return mask

    # np.lexsort uses its last key as the primary key, hence the reversed columns.
    order = np.lexsort(pts.T[::-1])
    sorted_pts = pts[order]
    front = np.empty((0, d))
    for start in range(0, n, _BLOCK):
        block = sorted_pts[start : start + _BLOCK]
        # Dominated by the front so far or by any point in the block itself; a point of the
        # block dominated only by a dominated block point is also dominated by that point's
        # dominator (transitivity), so checking against all block points is exact.
        dominated = _dominates(front, block).any(axis=0) | _dominates(block, block).any(axis=0)
        keep = ~dominated
        mask[order[start : start + _BLOCK]] = keep
        front = np.concatenate([front, block[keep]])
    return mask


def paper_objectives(records: pd.DataFrame) -> np.ndarray:
    """The (n, 3) objective matrix of Sec. 4.2 from per-episode records.

    Args:
        records: DataFrame with columns ``ij_position`` (m), ``ij_velocity`` (m/s) and
            ``k_velocity`` (m/s, signed).

    Returns:
        Float array with columns ij_position, ij_velocity, |k_velocity|.
    """
    missing = [c for c in PAPER_OBJECTIVES if c not in records.columns]
    if missing:
        raise ValueError(f"records lack objective columns {missing}")
    obj = records.loc[:, list(PAPER_OBJECTIVES)].to_numpy(dtype=float, copy=True)
    # The paper minimises the landing speed, so the sign of k-velocity is dropped.
    obj[:, 2] = np.abs(obj[:, 2])
    return obj


def _as_labels(pair_labels: Sequence[Hashable] | np.ndarray) -> list[Hashable]:
    """Normalise labels: rows of a 2-D array become tuples so that they are hashable."""
    if isinstance(pair_labels, np.ndarray) and pair_labels.ndim == 2:
        return [tuple(row.tolist()) for row in pair_labels]
    if isinstance(pair_labels, pd.MultiIndex):
        return list(pair_labels)
    return [tuple(x) if isinstance(x, list | np.ndarray) else x for x in pair_labels]


def pair_frequencies(
    mask: np.ndarray,
    pair_labels: Sequence[Hashable] | np.ndarray,
    *,
    include_zero: bool = False,
) -> pd.Series:
    """Count how often each hyperparameter pair appears among the non-dominated points.

    Args:
        mask: Boolean array (n,), e.g. from :func:`non_dominated`.
        pair_labels: One hashable label per point, e.g. ``(minibatch, steps_per_update)``
            tuples, or an (n, k) array whose rows are the labels.
        include_zero: Also list labels that never appear on the front (count 0).

    Returns:
        Integer Series indexed by label (object index, tuples kept intact), named ``count``,
        sorted by count descending; ties keep the order of first appearance in
        ``pair_labels`` so the result is deterministic.
    """
    m = np.asarray(mask)
    if m.ndim != 1 or m.dtype != bool:
        raise ValueError("mask must be a 1-D boolean array")
    labels = _as_labels(pair_labels)
    if len(labels) != m.size:
        raise ValueError(f"{len(labels)} labels for {m.size} points")
    first_seen = {lab: i for i, lab in reversed(list(enumerate(labels)))}
    counts = Counter(lab for lab, on_front in zip(labels, m, strict=True) if on_front)
    if include_zero:
        for lab in first_seen:
            counts.setdefault(lab, 0)
    ordered = sorted(counts, key=lambda lab: (-counts[lab], first_seen[lab]))
    index = pd.Index(ordered, dtype=object, tupleize_cols=False, name="pair")
    return pd.Series([counts[lab] for lab in ordered], index=index, name="count", dtype=int)


def most_frequent(frequencies: pd.Series) -> list[Hashable]:
    """All labels tied for the highest non-zero count (the paper found a tie of two pairs)."""
    if frequencies.empty or frequencies.max() == 0:
        return []
    top = frequencies.max()
    return [lab for lab, c in frequencies.items() if c == top]
