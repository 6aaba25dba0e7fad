"""Book tables: cells formatted for reading, a caption on every table, the paper layout."""

import numpy as np
import pandas as pd

from lander.book.layout import cell_text, paper_layout, table_html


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


def test_every_table_carries_its_caption():
    out = table_html(pd.DataFrame({"a": [1.5, np.nan]}, index=["x", "y"]), "What & where")
    assert "<caption>What &amp; where</caption>" in out and "lander-table" in out
    assert out.index("<caption>") < out.index("<thead>")
    assert "<td>-</td>" in out


def test_paper_layout_puts_ours_and_the_papers_in_one_cell():
    idx = pd.MultiIndex.from_tuples(
        [("Pretrained", "ij_position"), ("Pretrained", "fuel_used")], names=["agent", "metric"]
    )
    cols = pd.MultiIndex.from_tuples(
        [("median", "ours"), ("median", "paper"), ("median", "verdict")]
        + [("sd", "ours"), ("sd", "paper")]
    )
    wide = pd.DataFrame(
        [[9.4, 2.9, "differs (reduced scale)", 5.0, 2.0], [440.0, 441.5, "reproduced", 3, 4]],
        index=idx,
        columns=cols,
    )
    t = paper_layout(wide)
    assert list(t.columns) == ["Median: ours / paper", "SD: ours / paper", "Verdict (median)"]
    assert t.iloc[0, 0] == "9.40 / 2.90" and t.iloc[1, 0] == "440 / 441.5"
    assert t.iloc[1, 2].startswith("✓") and t.iloc[0, 2].startswith("✗")
    assert list(t.index.get_level_values("metric")) == ["Norm ij-position (m)", "Fuel used (kg)"]
