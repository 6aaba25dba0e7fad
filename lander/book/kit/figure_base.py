"""What every book figure shares: the agents' names and colours, the scale note stamped
on each figure, text legible at the column width, captions and display."""

from __future__ import annotations

import textwrap
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lander import paper
from lander.config import EnvConfig
from lander.sim import dynamics as dyn

AGENTS: tuple[str, ...] = ("pretrained", "offline_updated", "online_updated")
#: Their names as the paper prints them (Table 5's rows).
AGENT_LABELS: dict[str, str] = paper.TABLE5_AGENTS
#: ``gid`` of the text artist that carries the scale note (tests look for it).
SCALE_NOTE_GID = "scale_note"
#: Scale note of the method schematics, which show no data.
SCHEMATIC_NOTE = "METHOD SCHEMATIC: redrawn from the paper's section 2; no data"

AGENT_COLORS = {"pretrained": "C0", "offline_updated": "C1", "online_updated": "C2"}
AXIS_COLORS = ("C0", "C1", "C2")
GREY = "0.45"


# ---------------------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------------------


#: The book's article column (px) and the notebook's figure resolution (dots per inch): a
#: figure wider than the column is shown scaled down to it.
COLUMN_PX = 740
DISPLAY_DPI = 100
#: The smallest text size (px) a reader should see on a figure at the column width.
MIN_TEXT_PX = 9.0


def min_font_pt(fig: Figure) -> float:
    """The font size (pt) that shows as :data:`MIN_TEXT_PX` once ``fig`` is scaled to the
    book's column."""
    shrink = min(1.0, COLUMN_PX / (fig.get_figwidth() * DISPLAY_DPI))
    return MIN_TEXT_PX / shrink * 72.0 / DISPLAY_DPI


def _legible(fig: Figure) -> float:
    """Raise every text of ``fig`` (labels, ticks, legends, annotations) to
    :func:`min_font_pt`; returns that size."""
    from matplotlib.text import Text

    need = min_font_pt(fig)
    for ax in fig.axes:
        # tick labels created later (at draw time) take the axis' tick_params size
        for axis in ("x", "y"):
            ticks = getattr(ax, f"{axis}axis").get_major_ticks()
            size = ticks[0].label1.get_fontsize() if ticks else need
            if size < need:
                ax.tick_params(axis=axis, which="both", labelsize=need)
    for text in fig.findobj(Text):
        if text.get_text() and text.get_fontsize() < need:
            text.set_fontsize(need)
    return need


def stamp(fig: Figure, scale_note: str, *, layout: bool = True) -> Figure:
    """Make every text legible at the column width (:func:`_legible`), write ``scale_note``
    in the bottom-left corner, below the axes, and lay out the rest.

    The note is wrapped to the figure width; ``tight_layout`` keeps a strip free for it.
    """
    note_pt = max(7.0, _legible(fig))
    width_chars = max(40, int(fig.get_figwidth() * 15 * 7.0 / note_pt))
    lines = textwrap.wrap(str(scale_note), width_chars) or [""]
    strip = (len(lines) * note_pt * 1.25 + 6.0) / 72.0 / fig.get_figheight()
    if layout:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            fig.tight_layout(rect=(0.0, strip, 1.0, 1.0))
    fig.text(
        0.005,
        0.004,
        "\n".join(lines),
        ha="left",
        va="bottom",
        fontsize=note_pt,
        color=GREY,
        gid=SCALE_NOTE_GID,
    )
    return fig


def field_of(obj: Any, name: str, default: Any = None) -> Any:
    """Attribute ``name`` of a rollout-like object, or key ``name`` of a mapping."""
    if isinstance(obj, Mapping):
        return obj.get(name, default)
    return getattr(obj, name, default)


def target_along(states: np.ndarray, env_cfg: EnvConfig) -> np.ndarray:
    """Eq 19-24 target velocity (n, 3) in m/s at each state (n, 7) of a trajectory."""
    s = np.asarray(states, dtype=float)
    vt = dyn.target_velocity(
        tuple(s[:, 0:3].T), tuple(s[:, 3:6].T), dyn.NUMPY_OPS, **dyn.target_velocity_args(env_cfg)
    )
    return np.stack(vt, axis=1)


def agents_in(df: pd.DataFrame, agents: Sequence[str] | None) -> list[str]:
    if agents is not None:
        return list(agents)
    present = list(dict.fromkeys(df["agent"].astype(str))) if "agent" in df else []
    ordered = [a for a in AGENTS if a in present]
    return ordered + [a for a in present if a not in ordered]


def rows_of_agent(df: pd.DataFrame, agent: str) -> pd.DataFrame:
    return df[df["agent"].astype(str) == agent]


def symmetric_limit(values: Sequence[np.ndarray], floor: float) -> float:
    finite = [np.abs(v[np.isfinite(v)]) for v in values if np.size(v)]
    top = max((float(v.max()) for v in finite if v.size), default=0.0)
    return max(floor, 1.08 * top)


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as a PNG (``dpi`` dots per inch); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    return path


def artifact_label(path: str | Path) -> str:
    """A stage artifact's path as a caption shows it: relative to the repository."""
    from lander.artifacts import REPO_ROOT

    p = Path(path)
    try:
        return p.resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return p.as_posix()


def caption(
    paper_figure: str,
    text: str,
    *,
    preset: str,
    scale_note: str,
    artifact: str,
    function: str,
    module: str,
) -> str:
    """Markdown caption naming what a figure reproduces, its scale, data and drawing code.

    Args:
        paper_figure: e.g. "Figure 4" (the paper's figure it reproduces) or "Our figure".
        text: what the reader sees.
        preset, scale_note: the configuration's preset name and :attr:`Config.scale_note`.
        artifact: the stage artifact(s) the data come from, e.g. ``data/book/evaluate/...``.
        function: the function that drew it, in ``module`` (a chapter module's ``__name__``:
            each chapter module's ``caption`` passes its own).
    """
    return (
        f"**{paper_figure}.** {text} *Preset `{preset}`: {scale_note}.* "
        f"Data: `{artifact}`. Drawn by `{module}.{function}`."
    )


def is_schematic(fig: Figure) -> bool:
    """True for a method schematic: its scale note is :data:`SCHEMATIC_NOTE`."""
    wanted = " ".join(SCHEMATIC_NOTE.split())
    return any(
        t.get_gid() == SCALE_NOTE_GID and " ".join(t.get_text().split()) == wanted
        for t in fig.texts
    )


#: The data line of a figure of data whose run has no rows for it.
EMPTY_FIGURE = "this run has no rows for this figure; nothing is plotted."


def show(fig: Figure, caption_markdown: str, *, name: str | None) -> None:
    """In a notebook: display ``fig``, close it, and display its caption under it and the
    data line under that: the figure's plotted data (:func:`lander.book.kit.datafiles.
    figure_frame`) written to the page's CSV file ``name`` and linked. ``name=None`` is for
    a method schematic only (:func:`is_schematic`), whose line says it plots no data; a
    figure of data with nothing plotted says that its run has no rows for it."""
    from IPython.display import HTML, Markdown, display

    from lander.book.kit import datafiles

    if name is None:
        if not is_schematic(fig):
            raise ValueError("a figure of data needs a name for the CSV file of its data")
        line = datafiles.no_data_html("a method schematic, drawn from the text; it plots no data.")
    else:
        frame = datafiles.figure_frame(fig)
        if frame.empty:  # a run with nothing for this figure says so; no empty CSV
            line = datafiles.no_data_html(EMPTY_FIGURE)
        else:
            href = datafiles.write_csv(frame, name, what=caption_markdown)
            line = datafiles.link_html(href, figure=True)
    display(fig)
    plt.close(fig)
    display(Markdown(caption_markdown))
    display(HTML(line))
