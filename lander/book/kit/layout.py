"""Tables for the book's pages: formatted for reading, captioned, their numbers beside them.

Every table a notebook shows goes through :func:`show` (or :func:`show_beside`,
:func:`show_report`), which formats each cell for a reader (integers as integers,
thousands separated, about three significant digits, NaN as "-"), writes the frame's own
numbers to a CSV file (:mod:`lander.book.kit.datafiles`) and renders the table in a box: the
caption above it (what the table is, where its data came from, the preset's scale), the
table, and the link to its CSV below.

The table is written for reading at the column width (``book/_static/lander.css``): one
header row (the row labels' name heads their column, never a row of its own), row labels
as header cells, and cells that wrap at spaces only. A word that holds a character a
browser may break a line at (``-``, ``/``, ``_``, ``±``) is kept on one line, so no word is
ever split; a table that cannot fit the column then scrolls inside its own box with its
first column kept in view.
"""

from __future__ import annotations

import html
import math
import numbers
import re
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from lander.book.kit import datafiles
from lander.config import Config

#: The CSS class of every book table (styled in book/_static/lander.css).
TABLE_CLASS = "lander-table"
#: The CSS class of the box around a table: caption, scrolling table, data link.
BOX_CLASS = "lander-table-box"


class Code(str):
    """A cell, row label or header shown in code font: an identifier the reader needs (a
    config key to override, a claim key to look up), not a label to read."""


class Named(str):
    """A label in the reader's words with the identifier behind it (a setting and its
    config key): shown as the words with the identifier in code font below them; its CSV
    file gets the identifier in a column of its own."""

    code: str

    def __new__(cls, text: str, code: str) -> Named:
        obj = super().__new__(cls, text)
        obj.code = code
        return obj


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


#: Characters inside a word that never let a browser break the line there.
_SAFE = frozenset(".,;:()[]'\"%")
_SPACE = re.compile(r"(\s+)")
_CODE = re.compile(r"`([^`]+)`")


def _breakable(word: str) -> bool:
    return any(not (c.isalnum() or c in _SAFE) for c in word)


def text_html(text: str) -> str:
    """``text`` escaped, with every word that holds a line-break opportunity other than a
    space (``ij-position``, ``ours/paper``, ``hidden_units``, ``0.5±0.1``) kept on one
    line, so that a line breaks at spaces only."""
    out = []
    for part in _SPACE.split(text):
        if len(part) < 2 or part.isspace() or not _breakable(part):
            out.append(html.escape(part))
        else:
            out.append(f'<span class="lander-nowrap">{html.escape(part)}</span>')
    return "".join(out)


def cell_html(value: object) -> str:
    """One cell's HTML: :func:`cell_text`, words kept whole (:func:`text_html`), a
    :class:`Code` value in code font."""
    inner = text_html(cell_text(value))
    if isinstance(value, Named):
        return f'{inner}<br>\n<code class="lander-name">{text_html(value.code)}</code>'
    return f"<code>{inner}</code>" if isinstance(value, Code) else inner


def prose_html(text: str) -> str:
    """A caption or summary: escaped, with `backticked` names in code font."""
    parts = _CODE.split(text)
    return "".join(
        f"<code>{text_html(p)}</code>" if i % 2 else html.escape(p) for i, p in enumerate(parts)
    )


def _shows_index(index: pd.Index) -> bool:
    """False for an unnamed 0..n-1 range: row numbers nobody asked for."""
    return not (
        isinstance(index, pd.RangeIndex)
        and index.start == 0
        and index.step == 1
        and index.name is None
    )


#: A cell with more characters than this is prose: it gets a minimum width (the CSS class
#: ``lander-text``) so that it never shrinks to a word or two per line.
PROSE_CHARS = 40


def _td(value: object) -> str:
    long = len(cell_text(value)) > PROSE_CHARS
    return (
        f'<td class="lander-text">{cell_html(value)}</td>'
        if long
        else f"<td>{cell_html(value)}</td>"
    )


def _first(cell: str) -> str:
    """Mark a cell of the first column (kept in view while a wide table scrolls), joining
    a class the cell already has (a second class attribute would be dropped by the
    browser)."""
    tag_end = cell.index(">")
    if ' class="' in cell[:tag_end]:
        return cell.replace(' class="', ' class="lander-first ', 1)
    return cell[:tag_end] + ' class="lander-first"' + cell[tag_end:]


def _header_rows(columns: pd.Index, row_names: list[str]) -> list[str]:
    """The header rows: one per column level (a level's repeated labels spanned), the row
    labels' names heading their columns in the last row (never a row of their own). A
    named single level of columns gets its name in a row above, spanning them all."""
    levels = columns.nlevels
    labels = [list(columns.get_level_values(k)) for k in range(levels)]
    rows = []
    if levels == 1 and columns.name is not None and len(columns):
        lead = "".join('<th scope="col"></th>' for _ in row_names)
        span = f' colspan="{len(columns)}"' if len(columns) > 1 else ""
        top = f"{lead}<th{span}>{cell_html(columns.name)}</th>"
        rows.append("<tr>" + _first(top) + "</tr>")
    for k in range(levels):
        last = k == levels - 1
        cells = [
            f'<th scope="col">{cell_html(n) if last else ""}</th>'
            for n in (row_names if last else [""] * len(row_names))
        ]
        j = 0
        while j < len(columns):
            span = 1
            if not last:
                while (
                    j + span < len(columns)
                    and labels[k][j + span] == labels[k][j]
                    and all(labels[u][j + span] == labels[u][j] for u in range(k))
                ):
                    span += 1
            attr = f' colspan="{span}"' if span > 1 else ""
            cells.append(f'<th scope="col"{attr}>{cell_html(labels[k][j])}</th>')
            j += span
        cells[0] = _first(cells[0])
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return rows


def _body_rows(df: pd.DataFrame, show_index: bool) -> list[str]:
    """One row per row of ``df``: its labels as row headers (an outer label repeated on
    consecutive rows spans them), then its cells."""
    index = df.index
    n_levels = index.nlevels if show_index else 0
    keys = [k if isinstance(k, tuple) else (k,) for k in index] if show_index else []
    spans: list[list[int]] = [[1] * len(df) for _ in range(n_levels)]
    for level in range(n_levels - 1):  # the last level is never spanned
        i = 0
        while i < len(df):
            j = i + 1
            while j < len(df) and keys[j][: level + 1] == keys[i][: level + 1]:
                j += 1
            spans[level][i] = j - i
            for m in range(i + 1, j):
                spans[level][m] = 0
            i = j
    rows = []
    values = df.to_numpy(dtype=object)
    for r in range(len(df)):
        cells = []
        for level in range(n_levels):
            span = spans[level][r]
            if span == 0:
                continue
            attr = f' rowspan="{span}"' if span > 1 else ""
            classes = ["lander-first"] if level == 0 else []
            if len(cell_text(keys[r][level])) > PROSE_CHARS:
                classes.append("lander-text")
            if classes:
                attr += f' class="{" ".join(classes)}"'
            cells.append(f'<th scope="row"{attr}>{cell_html(keys[r][level])}</th>')
        tds = [_td(v) for v in values[r]]
        if not n_levels and tds:
            tds[0] = _first(tds[0])
        rows.append("<tr>" + "".join(cells + tds) + "</tr>")
    return rows


def _with_notes(body: list[str], notes: pd.Series, width: int) -> list[str]:
    """Each row followed by its note, a cell spanning the whole row (prose that reads
    better at the table's full width than in a column of its own)."""
    out = []
    for row, note in zip(body, notes, strict=True):
        if cell_text(note) == "-":  # no note: the row alone
            out.append(row)
            continue
        out.append(row.replace("<tr>", '<tr class="lander-noted">', 1))
        cell = f'<td colspan="{width}">{text_html(cell_text(note))}</td>'
        out.append(f'<tr class="lander-note">{_first(cell)}</tr>')
    return out


def table_html(
    df: pd.DataFrame, caption: str, data_href: str | None = None, *, note: str | None = None
) -> str:
    """The HTML of ``df``: a box with the caption, the table (every cell through
    :func:`cell_html`) in its scrolling container, and the data link to ``data_href``.
    With ``note`` (a column of prose) that column is shown under each row, across it."""
    if is_empty(df):
        return empty_table_html(caption)
    notes = df[note] if note else None
    if note:
        df = df.drop(columns=note)
    show_index = _shows_index(df.index)
    row_names = [n if n is not None else "" for n in df.index.names] if show_index else []
    head = _header_rows(df.columns, row_names)
    body = _body_rows(df, show_index)
    css = TABLE_CLASS
    if notes is not None:
        body = _with_notes(body, notes, len(row_names) + len(df.columns))
        css += " lander-table-notes"
    label = html.escape(caption.split(":", 1)[0][:80], quote=True)
    link = datafiles.link_html(data_href) if data_href else ""
    return (
        f'<figure class="{BOX_CLASS}">\n'
        f"<figcaption>{prose_html(caption)}</figcaption>\n"
        f'<div class="lander-table-scroll" role="region" tabindex="0" aria-label="{label}">\n'
        f'<table class="{css}">\n<thead>\n'
        + "\n".join(head)
        + "\n</thead>\n<tbody>\n"
        + "\n".join(body)
        + "\n</tbody>\n</table>\n</div>\n"
        + link
        + "\n</figure>"
    )


#: What a table with no rows says in its box instead.
EMPTY_TABLE = "This run has no rows for this table: nothing to show here."


def is_empty(df: pd.DataFrame) -> bool:
    """Whether ``df`` has nothing to show (no rows, or no columns)."""
    return len(df) == 0 or len(df.columns) == 0


def empty_table_html(caption: str) -> str:
    """The box of a table with no rows: its caption and a sentence saying so (no table and
    no data file, so that no empty CSV is linked)."""
    return (
        f'<figure class="{BOX_CLASS} lander-empty">\n'
        f"<figcaption>{prose_html(caption)}</figcaption>\n"
        f'<p class="lander-empty-note">{html.escape(EMPTY_TABLE)}</p>\n'
        "</figure>"
    )


def _with_scale(caption: str, cfg: Config | None) -> str:
    if cfg is None:
        return caption
    return f"{caption.rstrip()} Preset {cfg.preset}: {cfg.scale_note}."


def _details(summary: str, body: str, *, css: str = "") -> str:
    cls = f' class="{css}"' if css else ""
    return f"<details{cls}><summary>{summary}</summary>\n{body}\n</details>"


def _display_html(text: str) -> None:
    from IPython.display import HTML, display

    display(HTML(text))


def show(
    df: pd.DataFrame,
    caption: str,
    cfg: Config | None = None,
    *,
    name: str,
    columns: list[str] | None = None,
    data: pd.DataFrame | None = None,
    note: str | None = None,
    details: tuple[pd.DataFrame, str, str] | None = None,
) -> None:
    """Display ``df`` in a notebook as a captioned book table, its numbers (``data``,
    default ``df``) written to the page's CSV file ``name`` and linked below it; with
    ``cfg`` the caption ends with the preset and its scale note. With ``columns`` only
    those are shown and the whole table goes into a collapsed block below (for tables too
    wide to read at the column width); with ``note`` that column (prose) is shown under
    each row, across the table. With ``details`` = (frame, summary line, CSV name) the
    frame (the rows ``df`` sums up: per seed, per region) follows in a collapsed block
    with its own CSV."""
    caption = _with_scale(caption, cfg)
    if is_empty(df):  # a run with nothing for this table says so; no empty CSV is written
        _display_html(empty_table_html(caption))
        return
    href = datafiles.write_csv(df if data is None else data, name, what=caption)
    if details is not None:
        frame, line, detail_name = details
        body = (
            empty_table_html(line)
            if is_empty(frame)
            else table_html(frame, line, datafiles.write_csv(frame, detail_name, what=line))
        )
        _display_html(table_html(df, caption, href, note=note) + _details(f"Details: {line}", body))
        return
    if columns is None:
        _display_html(table_html(df, caption, href, note=note))
        return
    details = _details(
        "Details: every column",
        table_html(df, "The same rows with every column.", href),
    )
    _display_html(table_html(df[columns], caption, href) + details)


#: Reader names, with units, of the per-episode metrics (as the paper's tables name them).
METRIC_NAMES = {
    "ij_position": "Norm ij-position (m)",
    "ij_velocity": "Norm ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "abs_k_velocity": "|k-velocity| (m/s)",
    "fuel_used": "Fuel used (kg)",
    "reward": "Episode reward",
}


def metric_labels(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with every per-episode metric key in its index or columns (any level)
    replaced by its reader name with the unit (:data:`METRIC_NAMES`)."""

    def rename(index: pd.Index) -> pd.Index:
        if isinstance(index, pd.MultiIndex):
            return index.set_levels(
                [[METRIC_NAMES.get(str(v), v) for v in lv] for lv in index.levels]
            )
        return pd.Index([METRIC_NAMES.get(str(v), v) for v in index], name=index.name)

    out = frame.copy()
    out.index, out.columns = rename(out.index), rename(out.columns)
    return out


def verdict_kind(verdict: str) -> str:
    """'reproduced', 'not reproduced' or 'not graded', whatever the scale suffix."""
    from lander.book.kit.verdict_words import AGREE, DIFFER, REDUCED_SUFFIX

    base = str(verdict).removesuffix(REDUCED_SUFFIX)
    if base in AGREE:
        return "reproduced"
    if base in DIFFER:
        return "not reproduced"
    return "not graded"


_MARKS = {"reproduced": "✓", "not reproduced": "✗", "not graded": ""}


def _mark(verdict: str) -> str:
    mark = _MARKS[verdict_kind(verdict)]
    return f"{mark} {verdict}" if mark else str(verdict)


def paper_layout(wide: pd.DataFrame) -> pd.DataFrame:
    """A :func:`lander.book.report.report.beside_paper` table in the paper's layout: one row
    per paper row and metric (named with its unit), one cell "ours / paper" per statistic,
    and the verdict of the median marked."""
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
        out.index = out.index.set_names([_ROW_NAMES.get(str(n), n) for n in out.index.names])
    return out


#: Reader names of the row-label levels of the paper tables.
_ROW_NAMES = {"agent": "Agent", "metric": "Metric", "row": "Row", "pair": "Pair"}
#: Reader names of the statistics of :func:`lander.book.report.report.beside_paper`.
_STAT_NAMES = {
    "ours": "ours",
    "paper": "paper",
    "difference": "difference (ours - paper)",
    "our 95% CI": "our 95 % interval",
    "verdict": "verdict",
}


def flat_beside(wide: pd.DataFrame) -> pd.DataFrame:
    """A :func:`lander.book.report.report.beside_paper` table with one header row ("median: ours",
    "sd: difference (ours - paper)", ...) and metrics named with their units."""
    flat = wide.copy()
    flat.columns = [
        f"{'SD' if a == 'sd' else a.capitalize()}: {_STAT_NAMES.get(b, b)}" for a, b in flat.columns
    ]
    if isinstance(flat.index, pd.MultiIndex):
        flat.index = flat.index.set_levels(
            [METRIC_NAMES.get(str(v), str(v)) for v in flat.index.levels[-1]], level=-1
        )
    flat.index = flat.index.set_names([_ROW_NAMES.get(str(n), n) for n in flat.index.names])
    return flat


def show_beside(wide: pd.DataFrame, caption: str, cfg: Config | None = None, *, name: str) -> None:
    """A paper table beside ours (:func:`paper_layout`), with the full numbers (difference,
    our 95 % interval of the median) in a collapsed block below it; the full numbers go to
    the CSV file ``name``."""
    caption = _with_scale(caption, cfg)
    flat = flat_beside(wide)
    href = datafiles.write_csv(flat, name, what=caption)
    details = _details(
        "Details: differences and our 95 % bootstrap intervals",
        table_html(flat, "The same rows with every statistic.", href),
    )
    _display_html(table_html(paper_layout(wide), caption, href) + details)


#: Reader names of the report's fields (:data:`lander.book.report.verdicts.REPORT_COLUMNS`).
REPORT_FIELD_NAMES = {
    "key": "key",
    "claim": "claim",
    "ref": "where in the paper",
    "unit": "unit",
    "paper": "paper",
    "ours": "ours",
    "difference": "difference (ours - paper)",
    "ci_low": "our 95 % interval, low",
    "ci_high": "our 95 % interval, high",
    "n": "episodes or updates behind ours",
    "rule": "rule",
    "verdict": "verdict",
    "graded_at": "graded at",
    "note": "note",
}


#: The report's fields in each item's details block (the rest are in its table, and the
#: scale is stated once for the chapter).
REPORT_DETAIL_FIELDS = ("key", "difference", "ci_low", "ci_high", "n", "rule", "note")


def report_fields(rep: pd.DataFrame) -> pd.DataFrame:
    """Every field of report rows under its reader name, the claim key in code font."""
    full = rep.copy()
    if "key" in full:
        full["key"] = [Code(k) for k in full["key"]]
    return full.rename(columns=REPORT_FIELD_NAMES)


def report_compact(rep: pd.DataFrame, numbers: Sequence[int]) -> pd.DataFrame:
    """Report rows in four columns (where, claim, ours / paper with the unit, verdict),
    numbered ``numbers``."""
    return pd.DataFrame(
        {
            "where in the paper": rep["ref"].to_numpy(),
            "claim": rep["claim"].to_numpy(),
            "ours / paper": [
                f"{cell_text(o)} / {cell_text(p)}" + (f" {u}" if u and str(u) != "nan" else "")
                for o, p, u in zip(rep["ours"], rep["paper"], rep["unit"], strict=True)
            ],
            "verdict": [_mark(v) for v in rep["verdict"]],
        },
        index=pd.Index(list(numbers), name="no."),
    )


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:60].strip("-")


def show_report(
    rep: pd.DataFrame,
    caption: str,
    cfg: Config | None = None,
    *,
    name: str,
    group_of: Callable[[str], str],
) -> None:
    """The reproduction report's claims grouped by paper item (``group_of`` maps a claim
    key to its item), one collapsible block per item that names its counts of verdicts;
    inside, the item's claims in a column-wide table (:func:`report_compact`) with every
    field of every claim in a collapsed block below. Every claim with every field goes to
    the CSV file ``name``, each item's claims to ``name``-<item>."""
    caption = _with_scale(caption, cfg)
    rep = rep.reset_index(drop=True)
    numbers = np.arange(1, len(rep) + 1)
    href = datafiles.write_csv(report_fields(rep).set_index(pd.Index(numbers, name="no.")), name)
    groups = rep["key"].map(group_of)
    parts = [
        f'<p class="lander-data">{prose_html(caption)} All {len(rep)} claims with every '
        f'field as CSV: <a class="lander-data-link" href="{html.escape(href)}" download>'
        f"{html.escape(href.rsplit('/', 1)[-1])}</a>. Open an item to read its claims.</p>"
    ]
    for group in dict.fromkeys(groups):
        rows = rep[groups == group]
        nums = numbers[(groups == group).to_numpy()]
        kinds = pd.Series([verdict_kind(v) for v in rows["verdict"]]).value_counts()
        counts = ", ".join(
            f"{int(kinds[k])} {k}"
            for k in ("reproduced", "not reproduced", "not graded")
            if k in kinds
        )
        fields = report_fields(rows).set_index(pd.Index(nums, name="no."))
        group_href = datafiles.write_csv(fields, f"{name}-{_slug(group.split(':')[0])}", what=group)
        compact = report_compact(rows, nums)
        where = ""
        if compact["where in the paper"].nunique() == 1:  # said once, in the caption
            where = f" (all from {compact['where in the paper'].iloc[0]})"
            compact = compact.drop(columns="where in the paper")
        details = fields[[REPORT_FIELD_NAMES[k] for k in REPORT_DETAIL_FIELDS if k in rows]]
        inner = table_html(
            compact, f"{group}: its claims{where}, ours beside the paper's.", group_href
        ) + _details(
            "Details: key, difference, 95 % interval, episodes, rule and note of each claim",
            table_html(
                details,
                f"{group}: the key, difference, interval, episodes, rule and note of each "
                "claim (every field is in the CSV file).",
                group_href,
            ),
        )
        summary = (
            f"<strong>{html.escape(group)}</strong>: {len(rows)} claim"
            f"{'s' if len(rows) != 1 else ''} ({counts})"
        )
        parts.append(_details(summary, inner, css="lander-group"))
    _display_html("\n".join(parts))
