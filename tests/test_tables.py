"""The book's ours-beside-paper tables, on the smoke artifacts."""

import pytest

from lander import artifacts
from lander.book import tables
from lander.config import load_config
from lander.pipeline import stages
from lander.pipeline.study import STUDY_VARIANTS

CFG = load_config("smoke")


@pytest.mark.usefixtures("smoke_data")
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
    end = artifacts.load_npz(stages.stage_path(CFG, "trajectory") / "trajectory.npz")
    assert tr.loc["x_k (m)", "ours"] == pytest.approx(float(end["states"][-1, 2]))
    assert (tr["difference"] == tr["ours"] - tr["paper"]).all()


@pytest.mark.usefixtures("smoke_data")
def test_eq9_matrix_has_rank_at_most_the_number_of_actions():
    t = tables.eq9_matrix_table(CFG)
    assert t.loc["shape", "value"] == "300 x 300"
    assert t.loc["numerical rank", "value"] <= 147


@pytest.mark.usefixtures("smoke_data")
def test_init_study_sets_every_variant_side_by_side():
    t = tables.init_study_table(CFG)
    assert set(t.index.get_level_values("variant")) == set(STUDY_VARIANTS)
    assert set(t.index.get_level_values("protocol")) == {"offline", "online"}
    assert (t.xs("online", level="protocol")["episodes"] == CFG.study.online_episodes).all()
    # the default cut-off keeps fewer singular values than numpy's, which keeps them all
    ranks = t.xs("offline", level="protocol")["rank of A"]
    assert ranks["eq9_tf32"] <= ranks["eq9_tf64"] <= ranks["eq9_numpy"] <= 147
    assert ranks["ridge_prior"] == 300
    seeds = tables.a_seed_table(CFG)
    assert set(seeds.index) == set(STUDY_VARIANTS) - {"fixed"}
    assert (seeds["A seeds"] == CFG.study.a_seeds).all()
    rec = tables.study_recommendation(CFG)
    assert rec["pick"] is None or rec["scores"][rec["pick"]]["diverged"] == 0


@pytest.mark.usefixtures("smoke_data")
def test_the_study_reads_the_select_stage_for_the_variant_it_ran():
    study = artifacts.load_json(stages.stage_path(CFG, "init-study") / "study.json")
    sel = stages.load_records(CFG, "select", include_diverged=True)
    best = study["selected"]["agent_seed"]
    g = sel[(sel["agent_seed"] == best) & (sel["init_seed"] == 0)]
    assert study["a_seed_scores"]["eq9_tf32"][0] == stages.run_score(
        g.iloc[: CFG.study.seed_episodes]
    )


@pytest.mark.usefixtures("smoke_data")
def test_closed_form_matches_the_recursion_on_the_smoke_agent():
    t = tables.closed_form_check(CFG, "eq9_numpy", n_updates=20)["eq9_numpy"]
    assert t["max |A_recursion - A_closed| / max |A|"] < 1e-5
    assert t["numerical rank of A after the updates"] == t["rank of L (singular values kept)"]
