"""The numbers behind the book's tables and figures, as CSV files beside them.

Every table that :mod:`lander.book.kit.layout` shows and every figure that
:func:`lander.book.kit.figure_base.show` shows writes its numbers, while the notebook runs, to
``book/generated/html/data/<page>/<name>.csv``. The book's ``html_extra_path`` copies
``book/generated/html/`` into the built site, so the file lands at
``book/_build/html/data/<page>/<name>.csv`` and the page links it with a relative URL that
works offline (``../data/03_pretraining/table-2.csv``).

The page is the notebook's name: :func:`lander.book.build.execute_notebooks` hands it to the
kernel in the environment variable :data:`PAGE_ENV`. The name of each file is given by the
notebook (``show(..., name="table-2")``), so it does not change from one build to the next.

Tables are written as the frame the notebook passes (raw numbers, full precision, the
index as leading columns). Figures are written in long format by :func:`figure_frame`, one
row per plotted point, bar or segment point, read from the figure's own artists, so the
file holds exactly what is drawn.
"""

from __future__ import annotations

import html
import io
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lander import artifacts

#: The book's folder (sources, the executed notebooks, the build).
BOOK_DIR = artifacts.REPO_ROOT / "book"
#: The folder html_extra_path copies into the site (book/_config.yml).
EXTRA_DIR = BOOK_DIR / "generated" / "html"
#: Where the data files go (``data/`` at the root of the built site).
DATA_DIR = EXTRA_DIR / "data"
#: The environment variable that names the page (notebook) being executed.
PAGE_ENV = "LANDER_BOOK_PAGE"
#: Pages at the root of the site (the others are under ``notebooks/``).
ROOT_PAGES = ("intro",)
#: The page name outside a book build (a notebook run by hand).
SCRATCH_PAGE = "scratch"

_NAME = re.compile(r"^[a-z0-9]+(?:[-_][a-z0-9]+)*$")
#: (page, name) -> what was written under it in this process, to refuse two tables or
#: figures under one name.
_WRITTEN: dict[tuple[str, str], str] = {}

README = """The numbers behind the tables and figures of this book, one CSV file each.

data/<page>/<name>.csv: <page> is the chapter (its notebook's name, or intro); each table
and figure links its file under its caption.

Tables: the table's rows with their full-precision values; the row labels are the leading
columns.

Figures (long format, one row per plotted point): panel (the subplot's title), x axis and
y axis (its axis labels), series (the legend label, or the kind and number of an
unlabelled artist), kind (line, points, scatter, bar, steps, outline, circle, reference
line, span, segment), point (the point's number within its series), x, y (data coordinates; one
of them is empty for a horizontal or vertical reference line), x2, y2 (the right edge and
top of a bar, the right edge of a step; the radius of a circle in x2), value (the colour
value of a coloured point or segment), x tick (the category a bar stands for).
"""


def current_page() -> str:
    """The page being executed (:data:`PAGE_ENV`), :data:`SCRATCH_PAGE` outside a build."""
    return os.environ.get(PAGE_ENV) or SCRATCH_PAGE


def reset(root: Path | None = None) -> None:
    """Empty the data folder (default :data:`DATA_DIR`; a book build starts from none, so
    no file outlives the table it belonged to) and write its README."""
    root = root or DATA_DIR
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    artifacts.write_bytes(root / "README.txt", README.encode())
    _WRITTEN.clear()


def data_href(name: str, page: str | None = None) -> str:
    """The relative URL of data file ``name`` from ``page``."""
    page = page or current_page()
    prefix = "" if page in ROOT_PAGES else "../"
    return f"{prefix}data/{page}/{name}.csv"


def _check_name(name: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(
            f"data file name {name!r}: lower-case letters and digits joined by - or _ "
            "(it names the file, so it must stay the same from build to build)"
        )


def csv_frame(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` as it goes into its CSV: columns flattened to text, the index as leading
    columns unless it is an unnamed 0..n-1 range, and the identifier of every
    :class:`lander.book.kit.layout.Named` label in a column of its own after it."""
    out = _flat_frame(frame)
    for pos, col in reversed(list(enumerate(out.columns))):
        codes = [getattr(v, "code", None) for v in out[col]]
        if any(c is not None for c in codes):
            out.insert(pos + 1, f"{col}: code name", codes)
            out[col] = [str.__str__(v) if isinstance(v, str) else v for v in out[col]]
    return out


def _flat_frame(frame: pd.DataFrame) -> pd.DataFrame:
    out = frame.copy()
    if isinstance(out.columns, pd.MultiIndex):
        out.columns = [" ".join(str(p) for p in c if str(p)) for c in out.columns]
    else:
        out.columns = [str(c) for c in out.columns]
    idx = out.index
    default = (
        isinstance(idx, pd.RangeIndex) and idx.start == 0 and idx.step == 1 and idx.name is None
    )
    if default:
        return out.reset_index(drop=True)
    names = [
        n if n is not None else ("row" if idx.nlevels == 1 else f"row {i + 1}")
        for i, n in enumerate(idx.names)
    ]
    out.index = idx.set_names(names)
    return out.reset_index()


def write_csv(
    frame: pd.DataFrame,
    name: str,
    *,
    what: str = "",
    page: str | None = None,
    root: Path | None = None,
) -> str:
    """Write ``frame`` (:func:`csv_frame`) to ``<root>/<page>/<name>.csv`` (``root``
    default :data:`DATA_DIR`, ``page`` default :func:`current_page`); returns its
    relative URL from the page. ``what`` (the caption) tells two uses of one name apart:
    writing another table or figure under a name already written in this process is an
    error, writing the same one again (a cell run twice) is not."""
    _check_name(name)
    page = page or current_page()
    key = (page, name)
    if key in _WRITTEN and _WRITTEN[key] != what:
        raise ValueError(f"data file {page}/{name}.csv is already written for another table")
    _WRITTEN[key] = what
    buf = io.StringIO()
    csv_frame(frame).to_csv(buf, index=False)
    artifacts.write_bytes((root or DATA_DIR) / page / f"{name}.csv", buf.getvalue().encode())
    return data_href(name, page)


def link_html(href: str, *, figure: bool = False) -> str:
    """The data line under a caption: a download link to the CSV at ``href``."""
    cls = "lander-data lander-figure-data" if figure else "lander-data"
    what = "Plotted data" if figure else "Numbers"
    file = html.escape(href.rsplit("/", 1)[-1])
    return (
        f'<p class="{cls}">{what} as CSV: <a class="lander-data-link" '
        f'href="{html.escape(href)}" download>{file}</a></p>'
    )


def no_data_html(reason: str) -> str:
    """The data line of a figure that plots no data (a method schematic)."""
    return (
        '<p class="lander-data lander-figure-data lander-no-data">No data file: '
        f"{html.escape(reason)}</p>"
    )


# ---------------------------------------------------------------------------------------
# A figure's plotted data, read from its artists
# ---------------------------------------------------------------------------------------

_NO_LINE = ("None", "none", "", " ")


def _label(artist, fallback: str) -> str:
    label = str(artist.get_label() or "")
    return fallback if not label or label.startswith("_") else label


def _data_axes(artist, ax) -> tuple[bool, bool]:
    """Whether the artist's x and y are in data coordinates (not the axes' fractions, as
    for axhline / axvline / axvspan)."""
    try:
        return tuple(artist.get_transform().contains_branch_seperately(ax.transData))
    except (AttributeError, ValueError):
        return True, True


def _is_number(text: str) -> bool:
    try:
        float(text.replace("\u2212", "-").replace(",", ""))
    except ValueError:
        return False
    return True


def _tick_of(ax):
    """A function from an x position to the x tick label nearest it (within half the
    spacing of the ticks), for bars that stand for categories; None where there is none."""
    pairs = [
        (float(loc), text.get_text())
        for loc, text in zip(ax.get_xticks(), ax.get_xticklabels(), strict=False)
        if text.get_text()
    ]
    categorical = not all(_is_number(t) for _, t in pairs)
    if not pairs or not categorical or ax.get_xscale() != "linear":
        return lambda x: None
    locs = np.array([p for p, _ in pairs])
    half = 0.5 * (float(np.min(np.diff(np.sort(locs)))) if len(locs) > 1 else 1.0)

    def tick(x: float) -> str | None:
        k = int(np.argmin(np.abs(locs - x)))
        return pairs[k][1] if abs(locs[k] - x) <= half else None

    return tick


def figure_frame(fig: Figure) -> pd.DataFrame:
    """What ``fig`` plots, in long format (the columns are described in :data:`README`):
    lines and markers, scatter points (with their colour values), bars and histogram bins,
    steps (``stairs``), outlines (step histograms, spans), circles, and the segments of
    line collections (streamlines), panel by panel. Colour bars, legends, texts and
    arrows are decoration and left out."""
    if fig.canvas is not None:
        fig.canvas.draw()  # tick labels are set at draw time
    rows: list[dict] = []
    axes = [ax for ax in fig.axes if getattr(ax, "_colorbar", None) is None]
    for p, ax in enumerate(axes, 1):
        base = {
            "panel": ax.get_title() or f"panel {p}",
            "x axis": ax.get_xlabel(),
            "y axis": ax.get_ylabel(),
        }
        tick_of = _tick_of(ax)
        # bars and histogram bins are named by their container (one label for all bins)
        owner = {}
        for c, container in enumerate(getattr(ax, "containers", []), 1):
            patches = list(getattr(container, "patches", []) or [])
            named = [_label(p, "") for p in patches if _label(p, "")]
            name = _label(container, "") or (named[0] if named else f"bars {c}")
            for patch in patches:
                owner[id(patch)] = name

        def add(series: str, kind: str, xs, ys, extra=None, _base=base) -> None:
            xs = np.atleast_1d(np.asarray(xs, dtype=float)) if xs is not None else None
            ys = np.atleast_1d(np.asarray(ys, dtype=float)) if ys is not None else None
            n = len(xs) if xs is not None else len(ys)
            for i in range(n):
                row = {
                    **_base,
                    "series": series,
                    "kind": kind,
                    "point": i + 1,
                    "x": xs[i] if xs is not None else np.nan,
                    "y": ys[i] if ys is not None else np.nan,
                }
                for k, v in (extra or {}).items():
                    row[k] = v[i] if np.ndim(v) else v
                rows.append(row)

        for i, line in enumerate(ax.get_lines(), 1):
            xy = np.asarray(line.get_xydata(), dtype=float)
            if xy.size == 0:
                continue
            in_x, in_y = _data_axes(line, ax)
            if in_x and in_y:
                kind = "points" if line.get_linestyle() in _NO_LINE else "line"
                add(_label(line, f"{kind} {i}"), kind, xy[:, 0], xy[:, 1])
            else:  # a reference line across the axes: only its data coordinate means anything
                xs = xy[:1, 0] if in_x else None
                ys = xy[:1, 1] if in_y else None
                add(_label(line, f"reference line {i}"), "reference line", xs, ys)
        for i, coll in enumerate(ax.collections, 1):
            values = coll.get_array()
            values = None if values is None else np.ma.filled(np.asarray(values, float), np.nan)
            if hasattr(coll, "get_segments"):  # line collections (streamlines)
                for j, seg in enumerate(coll.get_segments()):
                    seg = np.asarray(seg, dtype=float)
                    if seg.size == 0:
                        continue
                    v = values[j] if values is not None and j < len(values) else np.nan
                    add(
                        _label(coll, f"segments {i}"),
                        "segment",
                        seg[:, 0],
                        seg[:, 1],
                        {"value": v, "segment": j + 1},
                    )
                continue
            offsets = np.asarray(coll.get_offsets(), dtype=float)
            if offsets.size == 0:
                continue
            extra = {}
            if values is not None and len(values) == len(offsets):
                extra["value"] = values
            add(_label(coll, f"scatter {i}"), "scatter", offsets[:, 0], offsets[:, 1], extra)
        for i, patch in enumerate(ax.patches, 1):
            _add_patch(add, patch, ax, owner.get(id(patch)) or _label(patch, ""), i, tick_of)
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    first = ["panel", "x axis", "y axis", "series", "kind", "point", "x", "y"]
    return frame[first + [c for c in frame.columns if c not in first]]


def _add_patch(add, patch, ax, label: str, i: int, tick_of) -> None:
    from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Rectangle, StepPatch

    if isinstance(patch, FancyArrowPatch):
        return  # streamline arrows: decoration
    in_x, in_y = _data_axes(patch, ax)
    if not (in_x or in_y):
        return
    if isinstance(patch, StepPatch):
        data = patch.get_data()
        values = np.asarray(data.values, dtype=float)
        edges = np.asarray(data.edges, dtype=float)
        add(label or f"steps {i}", "steps", edges[:-1], values, {"x2": edges[1:]})
    elif isinstance(patch, Rectangle):
        x, y = patch.get_x(), patch.get_y()
        w, h = patch.get_width(), patch.get_height()
        extra = {"x2": x + w if in_x else np.nan, "y2": y + h if in_y else np.nan}
        tick = tick_of(x + w / 2) if in_x else None
        if tick:
            extra["x tick"] = tick
        kind = "bar" if in_x and in_y else "span"
        add(label or f"{kind} {i}", kind, x if in_x else None, y if in_y else None, extra)
    elif isinstance(patch, Circle):
        cx, cy = patch.center
        add(label or f"circle {i}", "circle", cx, cy, {"x2": patch.radius})
    elif isinstance(patch, Polygon):
        xy = np.asarray(patch.get_xy(), dtype=float)
        add(
            label or f"outline {i}",
            "outline",
            xy[:, 0] if in_x else None,
            xy[:, 1] if in_y else None,
        )
