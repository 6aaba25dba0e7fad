"""The book's ours-beside-paper tables, on the smoke artifacts."""

import pytest

from lander import experiments, tables
from lander.config import load_config

CFG = load_config("smoke")
READY = all(experiments.stage_status(CFG, s)["current"] for s in ("timing", "trajectory"))


@pytest.mark.skipif(not READY, reason="needs the smoke stages (make smoke-data)")
def test_tables_put_ours_beside_the_paper():
    t = tables.timing_table(CFG)
    assert list(t.columns) == ["ours", "paper (Jetson Nano)"]
    assert t.loc["updates timed", "ours"] == CFG.evaluate.timing_updates
    assert t.loc["updates timed", "paper (Jetson Nano)"] == 500
    assert "0.276" in str(t.loc["maximum (s)", "paper (Jetson Nano)"])
    h = tables.hardware_table(CFG)
    assert h.loc["cores", "paper (Jetson Nano 2 GB)"] == 4
    m = tables.memory_table(CFG)
    assert m.loc["total", "bytes"] == pytest.approx(
        m["bytes"].drop(["total", "total without the cache"], errors="ignore").sum()
    )
    tr = tables.trajectory_table(CFG)
    assert tr.loc["fuel (kg)", "paper"] == 455.5
    assert tr.loc["x_k (m)", "ours"] == 0.0 or tr.loc["x_k (m)", "ours"] > 0
    assert (tr["difference"] == tr["ours"] - tr["paper"]).all()


@pytest.mark.skipif(
    not experiments.stage_status(CFG, "select")["current"],
    reason="needs the smoke stages (make smoke-data)",
)
def test_eq9_matrix_has_rank_at_most_the_number_of_actions():
    t = tables.eq9_matrix_table(CFG)
    assert t.loc["shape", "value"] == "300 x 300"
    assert t.loc["numerical rank", "value"] <= 147


@pytest.mark.skipif(
    not experiments.stage_status(CFG, "variant")["current"],
    reason="needs the smoke stages (make smoke-data)",
)
def test_variant_table_sets_both_initialisations_side_by_side():
    t = tables.variant_table(CFG)
    inits = set(t.index.get_level_values("init"))
    assert inits == {"eq9", "ridge_prior"}
    assert set(t.index.get_level_values("agent")) == {
        "offline_updating",
        "offline_updated",
        "online_updated",
    }
    assert (
        t.xs("ridge_prior", level="init")["episodes"] == t.xs("eq9", level="init")["episodes"]
    ).all()
