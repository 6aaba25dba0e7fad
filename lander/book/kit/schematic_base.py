"""The drawing kit of the method schematics (the paper's Figures 1-3, redrawn from the text of
its section 2): boxes, arrows and the canvas each chapter's schematic is drawn on."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

_BOX_COLORS = {
    "env": "#dbe9f6",
    "agent": "#fde7c8",
    "memory": "#e3f1dc",
    "compute": "#efe3f5",
    "matrix": "#fbe0e0",
    "output": "#f2f2f2",
}


class FlowBox:
    """A rounded box of a schematic, with anchor points on its sides."""

    def __init__(self, ax: Axes, x: float, y: float, w: float, h: float, text: str, kind: str):
        self.x, self.y, self.w, self.h = x, y, w, h
        ax.add_patch(
            FancyBboxPatch(
                (x, y),
                w,
                h,
                boxstyle="round,pad=0.02,rounding_size=0.15",
                fc=_BOX_COLORS[kind],
                ec="0.3",
                lw=1.1,
            )
        )
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=8.3)

    def left(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x, self.y + f * self.h)

    def right(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x + self.w, self.y + f * self.h)

    def top(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x + f * self.w, self.y + self.h)

    def bottom(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x + f * self.w, self.y)


def arrow(
    ax: Axes,
    start: tuple[float, float],
    end: tuple[float, float],
    label: str | None = None,
    *,
    rad: float = 0.0,
    offset: tuple[float, float] = (0.0, 0.0),
    color: str = "0.2",
    style: str = "-|>",
    ls: str = "-",
) -> None:
    ax.add_patch(
        FancyArrowPatch(
            start,
            end,
            arrowstyle=style,
            mutation_scale=13,
            lw=1.2,
            color=color,
            ls=ls,
            connectionstyle=f"arc3,rad={rad}",
            shrinkA=3,
            shrinkB=3,
        )
    )
    if label:
        mx = (start[0] + end[0]) / 2 + offset[0]
        my = (start[1] + end[1]) / 2 + offset[1]
        ax.text(
            mx,
            my,
            label,
            ha="center",
            va="center",
            fontsize=7.3,
            color="0.15",
            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85),
        )


def schematic_canvas(width: float, height: float, title: str) -> tuple[Figure, Axes]:
    fig, ax = plt.subplots(figsize=(width, height))
    ax.set_xlim(0, 14)
    ax.set_ylim(-0.6, 7.0)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10.5)
    return fig, ax
