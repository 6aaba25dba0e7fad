"""Chapter 5 (the Pareto front): the Pareto scatter of the (minibatch, steps per update)
pairs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    stamp,
)

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


def pareto_scatter(
    df: pd.DataFrame,
    mask: np.ndarray,
    frequencies: Mapping[tuple[int, int], int] | None = None,
    *,
    scale_note: str,
    selected: tuple[int, int] | None = None,
    paper_pairs: Sequence[tuple[int, int]] = ((80, 4), (160, 16)),
) -> Figure:
    """The non-dominated episodes among all pair episodes, and how often each pair is on it.

    Args:
        df: one row per episode with ``minibatch``, ``steps_per_update``, ``ij_position``
            (m), ``ij_velocity`` (m/s) and ``k_velocity`` (m/s; its absolute value is the
            third objective), as in ``pareto/episodes.npz``.
        mask: True for the non-dominated episodes (:func:`lander.analysis.pareto.non_dominated`).
        frequencies: (minibatch, steps per update) to the number of non-dominated episodes;
            by default counted from ``mask``.
        selected: the pair chosen (highlighted); paper_pairs: the paper's two most frequent
            pairs, marked with an asterisk.

    Top: the three pairwise projections of the objectives (grey: all episodes; coloured:
    non-dominated, by pair). Bottom: non-dominated episodes per pair over the whole grid.
    """
    mask = np.asarray(mask, dtype=bool)
    obj = np.column_stack(
        [
            df["ij_position"].to_numpy(dtype=float),
            df["ij_velocity"].to_numpy(dtype=float),
            np.abs(df["k_velocity"].to_numpy(dtype=float)),
        ]
    )
    names = ("ij-position (m)", "ij-velocity (m/s)", "|k-velocity| (m/s)")
    pairs = list(zip(df["minibatch"].astype(int), df["steps_per_update"].astype(int), strict=True))
    grid = sorted(set(pairs))
    if frequencies is None:
        counts = dict.fromkeys(grid, 0)
        for p, m in zip(pairs, mask, strict=True):
            counts[p] += int(m)
    else:
        counts = {tuple(int(v) for v in k): int(c) for k, c in dict(frequencies).items()}
    is_sel = np.array([p == selected for p in pairs], dtype=bool)
    fig = plt.figure(figsize=(12.5, 7.2))
    gs = fig.add_gridspec(2, 3, height_ratios=(1.15, 1.0))
    for n, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
        ax = fig.add_subplot(gs[0, n])
        ax.scatter(obj[~mask, a], obj[~mask, b], s=5, color="0.72", lw=0, label="all episodes")
        front = mask & ~is_sel
        ax.scatter(
            obj[front, a], obj[front, b], s=26, color="C0", ec="0.1", lw=0.5, label="non-dominated"
        )
        if selected is not None:
            ax.scatter(
                obj[mask & is_sel, a],
                obj[mask & is_sel, b],
                s=70,
                marker="*",
                color="C3",
                ec="0.1",
                lw=0.5,
                label=f"non-dominated, selected {selected}",
            )
        for axis, col in (("x", a), ("y", b)):
            v = obj[:, col]
            if v.size and np.all(v > 0) and v.max() / v.min() > 50:
                getattr(ax, f"set_{axis}scale")("log")
        ax.set_xlabel(names[a])
        ax.set_ylabel(names[b])
    fig.axes[0].set_title(f"{int(mask.sum())} non-dominated of {len(df)} episodes", fontsize=9.5)
    fig.axes[0].legend(fontsize=7, loc="best")
    axb = fig.add_subplot(gs[1, :])
    all_pairs = sorted(set(grid) | set(counts))
    heights = [counts.get(p, 0) for p in all_pairs]
    colors = ["C3" if p == selected else "C0" for p in all_pairs]
    axb.bar(np.arange(len(all_pairs)), heights, color=colors, edgecolor="0.2")
    ticks = [f"{p[0]},{p[1]}" + ("*" if tuple(p) in set(paper_pairs) else "") for p in all_pairs]
    axb.set_xticks(np.arange(len(all_pairs)), ticks, rotation=60, fontsize=7.5)
    axb.set_xlabel("(minibatch k, steps per update $n_{step}$); * = the paper's two most frequent")
    axb.set_ylabel("non-dominated episodes")
    axb.yaxis.set_major_locator(MaxNLocator(integer=True))
    title = "Pareto-optimal episodes per hyperparameter pair"
    if selected is not None:
        title += f" (red: selected {selected[0]}, {selected[1]})"
    axb.set_title(title, fontsize=9.5)
    return stamp(fig, scale_note)
