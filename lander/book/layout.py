"""Tables for the book's pages: formatted for reading, captioned, within the column.

Every table a notebook shows goes through :func:`show`, which formats each cell for a
reader (integers as integers, thousands separated, about three significant digits, NaN as
"-"), and renders an HTML table whose ``<caption>`` says what the table is, where its data
came from and the preset's scale. The book's stylesheet (``book/_static/lander.css``) sets
these tables in a smaller font with wrapping cells, so they fit the article column.
"""

from __future__ import annotations

import html
import math
import numbers

import numpy as np
import pandas as pd

from lander.config import Config

#: The CSS class of every book table (styled in book/_static/lander.css).
TABLE_CLASS = "lander-table"


def cell_text(value: object) -> str:
    """One cell as a reader should see it."""
    if value is None:
        return "-"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return f"{int(value):,}"
    if isinstance(value, numbers.Real):
        v = float(value)
        if math.isnan(v):
            return "-"
        if math.isinf(v):
            return "∞" if v > 0 else "-∞"
        a = abs(v)
        if v == round(v) and a < 1e7:
            return f"{int(round(v)):,}"
        if a >= 100:
            return f"{v:,.0f}" if a >= 1e4 else f"{v:.1f}"
        if a >= 1:
            return f"{v:.2f}"
        if a >= 1e-3:
            return f"{v:.3g}"
        return f"{v:.2e}"
    text = str(value)
    return "-" if text in ("nan", "None", "") else text


def table_html(df: pd.DataFrame, caption: str) -> str:
    """The HTML of ``df`` with every cell through :func:`cell_text` and ``caption``."""
    body = df.copy()
    body = body.map(cell_text) if len(body.columns) else body
    if not isinstance(body.index, pd.MultiIndex):
        body.index = pd.Index([cell_text(i) for i in body.index], name=body.index.name)
    out = body.to_html(classes=TABLE_CLASS, border=0, escape=True, na_rep="-")
    start = out.index(">", out.index("<table")) + 1
    return out[:start] + f"\n  <caption>{html.escape(caption)}</caption>" + out[start:]


def show(
    df: pd.DataFrame,
    caption: str,
    cfg: Config | None = None,
    *,
    columns: list[str] | None = None,
) -> None:
    """Display ``df`` in a notebook as a captioned book table; with ``cfg`` the caption
    ends with the preset and its scale note. With ``columns`` only those are shown and the
    whole table goes into a collapsed block below (for tables too wide for the column)."""
    from IPython.display import HTML, display

    if cfg is not None:
        caption = f"{caption.rstrip()} Preset {cfg.preset}: {cfg.scale_note}."
    if columns is None:
        display(HTML(table_html(df, caption)))
        return
    details = (
        "<details><summary>Details: every column</summary>"
        + table_html(df, "The same rows with every column.")
        + "</details>"
    )
    display(HTML(table_html(df[columns], caption) + details))


#: Reader names, with units, of the per-episode metrics (as the paper's tables name them).
METRIC_NAMES = {
    "ij_position": "Norm ij-position (m)",
    "ij_velocity": "Norm ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "abs_k_velocity": "|k-velocity| (m/s)",
    "fuel_used": "Fuel used (kg)",
    "reward": "Episode reward",
}

_VERDICT_MARKS = {"reproduced": "✓", "differs": "✗"}


def _mark(verdict: str) -> str:
    for word, mark in _VERDICT_MARKS.items():
        if str(verdict).startswith(word):
            return f"{mark} {verdict}"
    return str(verdict)


def paper_layout(wide: pd.DataFrame) -> pd.DataFrame:
    """A :func:`lander.book.report.beside_paper` table in the paper's layout: one row per paper
    row and metric (named with its unit), one cell "ours / paper" per statistic, and the
    verdict of the median marked."""
    out = pd.DataFrame(index=wide.index)
    for stat, label in (("median", "Median"), ("sd", "SD")):
        ours, theirs = wide[(stat, "ours")], wide[(stat, "paper")]
        out[f"{label}: ours / paper"] = [
            f"{cell_text(o)} / {cell_text(p)}" for o, p in zip(ours, theirs, strict=True)
        ]
    out["Verdict (median)"] = [_mark(v) for v in wide[("median", "verdict")]]
    if isinstance(out.index, pd.MultiIndex):
        out.index = out.index.set_levels(
            [METRIC_NAMES.get(str(v), str(v)) for v in out.index.levels[-1]], level=-1
        )
    return out


def show_beside(wide: pd.DataFrame, caption: str, cfg: Config | None = None) -> None:
    """A paper table beside ours (:func:`paper_layout`), with the full numbers (difference,
    our 95 % interval of the median) in a collapsed block below it."""
    from IPython.display import HTML, display

    if cfg is not None:
        caption = f"{caption.rstrip()} Preset {cfg.preset}: {cfg.scale_note}."
    flat = wide.copy()
    flat.columns = [f"{a} {b}" for a, b in flat.columns]
    details = (
        "<details><summary>Details: differences and our 95 % bootstrap intervals</summary>"
        + table_html(flat, "The same rows with every statistic.")
        + "</details>"
    )
    display(HTML(table_html(paper_layout(wide), caption) + details))


def show_report(rep: pd.DataFrame, caption: str, cfg: Config | None = None) -> None:
    """The reproduction report's claims in a column-wide table (where, claim, ours / paper
    with the unit, verdict), with every field of every row in a collapsed block below."""
    from IPython.display import HTML, display

    if cfg is not None:
        caption = f"{caption.rstrip()} Preset {cfg.preset}: {cfg.scale_note}."
    compact = pd.DataFrame(
        {
            "where": rep["ref"].to_numpy(),
            "claim": rep["claim"].to_numpy(),
            "ours / paper": [
                f"{cell_text(o)} / {cell_text(p)}" + (f" {u}" if u and str(u) != "nan" else "")
                for o, p, u in zip(rep["ours"], rep["paper"], rep["unit"], strict=True)
            ],
            "verdict": [_mark(v) for v in rep["verdict"]],
        },
        index=pd.RangeIndex(1, len(rep) + 1, name="#"),
    )
    full = rep.copy()
    full.index = compact.index
    details = (
        "<details><summary>Details: key, difference, 95 % interval, n, rule and note of "
        "every claim</summary>"
        + table_html(full, "Every field of the report rows (lander.book.report.build_report).")
        + "</details>"
    )
    display(HTML(table_html(compact, caption) + details))
