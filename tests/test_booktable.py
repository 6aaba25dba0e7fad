"""Book tables: cells formatted for reading, one header row, words kept whole, a caption and
a data file beside every table, the report grouped by paper item, every figure's plotted
data written out."""

import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from lander.book.kit import (
    datafiles,  # noqa: E402
    layout,  # noqa: E402
)
from lander.book.kit.layout import Code, Named, cell_text, paper_layout, table_html  # noqa: E402


def test_cells_read_as_a_person_writes_them():
    assert [cell_text(v) for v in (3, 12_345, 2.0, 1234.5, 0.12345, 3.14159, 4.2e-5)] == [
        "3",
        "12,345",
        "2",
        "1234.5",
        "0.123",
        "3.14",
        "4.20e-05",
    ]
    assert cell_text(np.nan) == "-" and cell_text(None) == "-" and cell_text(True) == "yes"
    assert cell_text(np.int64(7)) == "7" and cell_text("touchdown") == "touchdown"


def _header_rows(html_text: str) -> list[list[str]]:
    head = html_text[html_text.index("<thead>") : html_text.index("</thead>")]
    rows = re.findall(r"<tr>(.*?)</tr>", head, re.S)
    return [
        [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<th[^>]*>(.*?)</th>", r)] for r in rows
    ]


def test_every_table_carries_its_caption_and_its_data_link():
    out = table_html(
        pd.DataFrame({"a": [1.5, np.nan]}, index=["x", "y"]), "What & where", "../data/p/t.csv"
    )
    assert "<figcaption>What &amp; where</figcaption>" in out and 'class="lander-table"' in out
    assert out.index("<figcaption>") < out.index("<thead>")
    assert re.search(r"<td>-</td>", out)
    assert 'class="lander-data-link" href="../data/p/t.csv" download' in out
    assert 'class="lander-table-scroll"' in out


def test_the_index_name_heads_its_column_in_the_one_header_row():
    df = pd.DataFrame({"episodes": [4, 5], "landed": [1, 0]}, index=pd.Index([0, 1], name="seed"))
    assert _header_rows(table_html(df, "c")) == [["seed", "episodes", "landed"]]
    # an unnamed 0..n-1 index is not shown at all
    plain = table_html(pd.DataFrame({"v": [1, 2]}), "c")
    assert _header_rows(plain) == [["v"]] and '<th scope="row"' not in plain
    # a MultiIndex: both names in the header row, the outer label spanning its rows
    mi = pd.MultiIndex.from_tuples(
        [("A", "m1"), ("A", "m2"), ("B", "m1")], names=["agent", "metric"]
    )
    multi = table_html(pd.DataFrame({"v": [1, 2, 3]}, index=mi), "c")
    assert _header_rows(multi) == [["agent", "metric", "v"]]
    assert multi.count('rowspan="2"') == 1 and multi.count('class="lander-first"') == 3
    # named columns: the name in a row above them, spanning them (not an index-name row)
    grid = pd.DataFrame("", index=pd.Index([40, 80], name="minibatch k"), columns=[2, 4])
    grid.columns.name = "steps per update"
    assert _header_rows(table_html(grid, "c")) == [
        ["", "steps per update"],
        ["minibatch k", "2", "4"],
    ]


def test_words_that_a_browser_could_break_are_kept_whole():
    out = layout.text_html("ij-position (m) ours/paper hidden_units 0.5±0.1 plain")
    kept = re.findall(r'<span class="lander-nowrap">(.*?)</span>', out)
    assert kept == ["ij-position", "ours/paper", "hidden_units", "0.5±0.1"]
    assert "plain" in out and "(m)" in out and '<span class="lander-nowrap">(m)' not in out
    cell = layout.cell_html(Code("env.rk4_substeps"))
    assert cell.startswith("<code>") and "lander-nowrap" in cell
    named = layout.cell_html(Named("RK4 substeps per control step", "env.rk4_substeps"))
    assert named.startswith("RK4 substeps") and '<code class="lander-name">' in named
    assert layout.prose_html("see `lander.book.kit.layout` & `a_b`") == (
        'see <code>lander.book.kit.layout</code> &amp; <code><span class="lander-nowrap">a_b</span>'
        "</code>"
    )


def test_long_text_cells_keep_a_readable_width():
    long = "x " * (layout.PROSE_CHARS // 2 + 1)
    out = table_html(pd.DataFrame({"why": [long], "n": [1]}), "c")
    assert out.count('lander-text"') == 1  # the long cell, which is also the first


def test_paper_layout_puts_ours_and_the_papers_in_one_cell():
    idx = pd.MultiIndex.from_tuples(
        [("Pretrained", "ij_position"), ("Pretrained", "fuel_used")], names=["agent", "metric"]
    )
    cols = pd.MultiIndex.from_tuples(
        [("median", "ours"), ("median", "paper"), ("median", "verdict")]
        + [("sd", "ours"), ("sd", "paper")]
    )
    wide = pd.DataFrame(
        [[9.4, 2.9, "differs (reduced scale)", 5.0, 2.0], [440.0, 441.5, "consistent", 3, 4]],
        index=idx,
        columns=cols,
    )
    t = paper_layout(wide)
    assert list(t.columns) == ["Median: ours / paper", "SD: ours / paper", "Verdict (median)"]
    assert t.iloc[0, 0] == "9.40 / 2.90" and t.iloc[1, 0] == "440 / 441.5"
    assert t.iloc[1, 2].startswith("✓") and t.iloc[0, 2].startswith("✗")
    assert list(t.index.get_level_values("Metric")) == ["Norm ij-position (m)", "Fuel used (kg)"]
    flat = layout.flat_beside(wide)
    assert list(flat.columns)[:3] == ["Median: ours", "Median: paper", "Median: verdict"]
    assert list(flat.index.names) == ["Agent", "Metric"]


def test_metric_keys_become_reader_names():
    cols = pd.MultiIndex.from_product([["ij_position", "fuel_used"], ["median", "sd"]])
    t = layout.metric_labels(pd.DataFrame([[1, 2, 3, 4]], columns=cols, index=["(80, 4)"]))
    assert (
        list(t.columns.get_level_values(0)) == ["Norm ij-position (m)"] * 2 + ["Fuel used (kg)"] * 2
    )


# ---------------------------------------------------------------------------------------
# Data files
# ---------------------------------------------------------------------------------------


def test_data_files_are_named_by_page_and_name(tmp_path, monkeypatch):
    monkeypatch.setenv(datafiles.PAGE_ENV, "03_pretraining")
    df = pd.DataFrame(
        {"paper": [0.6], "ours": [0.6]},
        index=pd.Index(
            [Named("ε_0 (initial exploration rate)", "dqn.epsilon_start")], name="parameter"
        ),
    )
    href = datafiles.write_csv(df, "table-2", what="Table 2", root=tmp_path)
    assert href == "../data/03_pretraining/table-2.csv"
    back = pd.read_csv(tmp_path / "03_pretraining" / "table-2.csv")
    assert list(back.columns) == ["parameter", "parameter: code name", "paper", "ours"]
    assert back.iloc[0].tolist() == [
        "ε_0 (initial exploration rate)",
        "dqn.epsilon_start",
        0.6,
        0.6,
    ]
    assert datafiles.data_href("claims-per-item", "intro") == "data/intro/claims-per-item.csv"
    # the same table again is fine; another table under the same name, or a bad name, is not
    datafiles.write_csv(df, "table-2", what="Table 2", root=tmp_path)
    with pytest.raises(ValueError, match="already written"):
        datafiles.write_csv(df, "table-2", what="another table", root=tmp_path)
    with pytest.raises(ValueError, match="lower-case"):
        datafiles.write_csv(df, "Table 2", root=tmp_path)


def test_full_precision_numbers_go_to_the_csv(tmp_path):
    value = 0.00035762786865234375
    datafiles.write_csv(pd.DataFrame({"v": [value]}), "exact", page="p", root=tmp_path)
    back = pd.read_csv(tmp_path / "p" / "exact.csv", float_precision="round_trip")
    assert float(back["v"][0]) == value
    assert cell_text(value) == "3.58e-04"


def test_a_figure_writes_exactly_what_it_plots():
    fig, (ax, ax2, ax3) = plt.subplots(1, 3)
    x = np.array([1.0, 2.0, 3.0])
    ax.plot(x, x**2, label="square")
    ax.scatter([0.5, 1.5], [4.0, 5.0], c=[1.0, 2.0], label="points")
    ax.axhline(7.5, color="k")
    ax.set(title="left", xlabel="x (m)", ylabel="y (s)")
    ax2.bar([0, 1], [3.0, 4.0], width=0.5)
    ax2.set_xticks([0, 1], ["(80, 4)", "(160, 16)"])
    counts, edges, _ = ax3.hist([0.1, 0.2, 0.2, 0.9], bins=[0, 0.5, 1.0], label="episodes")
    frame = datafiles.figure_frame(fig)
    plt.close(fig)
    line = frame[frame["series"] == "square"]
    assert line["x"].tolist() == x.tolist() and line["y"].tolist() == (x**2).tolist()
    assert (line["panel"] == "left").all() and (line["x axis"] == "x (m)").all()
    pts = frame[frame["kind"] == "scatter"]
    assert pts["x"].tolist() == [0.5, 1.5] and pts["value"].tolist() == [1.0, 2.0]
    ref = frame[frame["kind"] == "reference line"]
    assert ref["y"].tolist() == [7.5] and ref["x"].isna().all()
    bars = frame[(frame["kind"] == "bar") & frame["x tick"].notna()]
    assert bars["x tick"].tolist() == ["(80, 4)", "(160, 16)"]
    assert (bars["y2"] - bars["y"]).tolist() == [3.0, 4.0]
    bins = frame[frame["series"] == "episodes"]
    assert bins["x"].tolist() == edges[:-1].tolist() and bins["y2"].tolist() == counts.tolist()


def test_a_figure_of_data_needs_a_name():
    from lander.book.chapters.ch03_pretraining import schematic_pretraining
    from lander.book.kit.figure_base import is_schematic, show, stamp

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    stamp(fig, "SMOKE RUN")
    assert not is_schematic(fig) and is_schematic(schematic_pretraining())
    with pytest.raises(ValueError, match="needs a name"):
        show(fig, "caption", name=None)
    plt.close("all")


# ---------------------------------------------------------------------------------------
# The report, grouped by paper item
# ---------------------------------------------------------------------------------------


def _report(n: int) -> pd.DataFrame:
    keys = [f"table3.row{i}" for i in range(n)] + ["fig7.share", "fig7.outliers"]
    verdicts = ["consistent (reduced scale)"] * (n - 1) + [
        "differs (reduced scale)",
        "supports",
        "not available",
    ]
    return pd.DataFrame(
        {
            "key": keys,
            "claim": [f"claim {k}" for k in keys],
            "ref": ["Table 3"] * n + ["Figure 7", "Figure 7, text"],
            "unit": ["m"] * n + ["", ""],
            "paper": np.arange(n + 2, dtype=float),
            "ours": np.arange(n + 2, dtype=float) + 0.5,
            "difference": np.full(n + 2, 0.5),
            "ci_low": np.nan,
            "ci_high": np.nan,
            "n": 10,
            "rule": "interval",
            "verdict": verdicts,
            "graded_at": "REDUCED",
            "note": "",
        }
    )


def test_the_report_shows_one_block_per_paper_item(tmp_path, monkeypatch):
    shown = []
    monkeypatch.setattr(layout, "_display_html", shown.append)
    monkeypatch.setattr(datafiles, "DATA_DIR", tmp_path)
    monkeypatch.setenv(datafiles.PAGE_ENV, "11_report")
    rep = _report(4)
    layout.show_report(rep, "Every claim.", name="report", group_of=lambda k: k.split(".")[0])
    (out,) = shown
    blocks = re.findall(r'<details class="lander-group"><summary>(.*?)</summary>', out)
    assert [re.sub(r"<[^>]+>", "", b) for b in blocks] == [
        "table3: 4 claims (3 reproduced, 1 not reproduced)",
        "fig7: 2 claims (1 reproduced, 1 not graded)",
    ]
    # the item of one source says so once; every claim and each item has its CSV
    assert "(all from Table 3)" in out and out.count("lander-data-link") == 5
    files = sorted(p.name for p in (tmp_path / "11_report").iterdir())
    assert files == ["report-fig7.csv", "report-table3.csv", "report.csv"]
    full = pd.read_csv(tmp_path / "11_report" / "report.csv")
    assert len(full) == 6 and "our 95 % interval, low" in full.columns
    assert "graded_at" not in out and "no." in out


def test_a_note_column_reads_across_the_table_under_its_row():
    df = pd.DataFrame(
        {"value": [1, 2], "why": ["one RK4 step is enough", "-"]},
        index=pd.Index(["substeps", "guard"], name="setting"),
    )
    out = table_html(df, "c", note="why")
    assert _header_rows(out) == [["setting", "value"]]
    assert out.count('<tr class="lander-note">') == 1  # "-": no note
    assert '<td colspan="2" class="lander-first">one RK4 step is enough</td>' in out


def test_a_long_first_cell_of_a_table_without_row_labels_stays_in_view():
    """Its prose class and the first-column class share one attribute: a second class
    attribute would be dropped by the browser, and the column would scroll away."""
    df = pd.DataFrame(
        {"claim": ["a claim that reads as a sentence of prose", "short"], "v": [1, 2]}
    )
    out = table_html(df, "c")  # a plain RangeIndex is not shown
    assert '<td class="lander-first lander-text">a claim that reads' in out
    assert '<td class="lander-first">short</td>' in out
    assert not re.search(r'class="[^"]*"\s+class=', out)


def test_a_table_with_no_rows_says_so_instead_of_stopping_the_book(tmp_path, monkeypatch):
    """Chapter 10's failure-profile table of a run with no free falls (no rows, no columns)
    and a table with columns but no rows: a box with the caption and a sentence, no table
    element and no data file (the browser check asks every linked CSV for a row)."""
    from lander.book.chapters.ch10_leaves_open import failure_profile_display

    shown = []
    monkeypatch.setattr(layout, "_display_html", shown.append)
    monkeypatch.setattr(datafiles, "DATA_DIR", tmp_path)
    monkeypatch.setenv(datafiles.PAGE_ENV, "10_leaves_open")
    empty = failure_profile_display([], -10.0)
    assert empty.empty
    for df in (empty, pd.DataFrame(columns=["Agent", "Free falls"])):
        shown.clear()
        layout.show(df, "Where the free falls sit.", name="failure-profile")
        (out,) = shown
        assert "Where the free falls sit." in out and layout.EMPTY_TABLE in out
        assert "<table" not in out and "lander-data-link" not in out
    assert not (tmp_path / "10_leaves_open").exists()
    assert layout.EMPTY_TABLE in table_html(empty, "Caption.")
    # a table with rows is unchanged by the rule
    assert "<table" in table_html(pd.DataFrame({"a": [1]}), "Caption.")


def test_a_figure_with_nothing_plotted_says_so(tmp_path, monkeypatch):
    from IPython import display as ipd

    from lander.book.kit import figure_base

    shown = []
    monkeypatch.setattr(ipd, "display", lambda obj: shown.append(obj))
    monkeypatch.setattr(datafiles, "DATA_DIR", tmp_path)
    monkeypatch.setenv(datafiles.PAGE_ENV, "10_leaves_open")
    fig, ax = plt.subplots()
    ax.plot([], [])
    figure_base.show(fig, "Nothing to plot.", name="empty-figure")
    line = shown[-1].data
    assert figure_base.EMPTY_FIGURE in line and "lander-no-data" in line
    assert not (tmp_path / "10_leaves_open").exists()
