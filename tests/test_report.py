"""Tests for lander.book.report.report: the verdict logic on synthetic inputs, and the report, the
across-seeds table and the provenance tables on the smoke artifacts when they are current.

CI runs the smoke stages before the notebooks, so the smoke-artifact tests skip only in a
local unit run on a fresh checkout.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lander import artifacts, paper
from lander.book.kit import verdict_words
from lander.book.report import claims, provenance, report, verdicts
from lander.config import load_config
from lander.paper import PaperValue
from lander.pipeline import stages

SMOKE = load_config("smoke")
BOOK = load_config("book")
PAPER = load_config("paper")


def _smoke_current() -> bool:
    return all(stages.stage_status(SMOKE, s)["current"] for s in verdicts.REPORT_STAGES)


needs_smoke = pytest.mark.usefixtures("smoke_data")


def _claim(value: float) -> PaperValue:
    return PaperValue("test.claim", value, "m", "Table 0", "a synthetic claim")


# ------------------------------------------------------------------------------------------
# Scale and grading
# ------------------------------------------------------------------------------------------


def test_scale_of_presets() -> None:
    assert verdicts.scale_of(PAPER) == "paper"
    assert verdicts.scale_of(BOOK) == "reduced"
    assert verdicts.scale_of(SMOKE) == "smoke"


def test_paper_preset_with_overrides_is_not_paper_scale() -> None:
    cfg = load_config("paper", {"dqn.episodes": 100})
    assert cfg.preset == "paper" and not cfg.is_paper_scale  # overrides change the scale
    assert verdicts.scale_of(cfg) == "reduced"
    assert "NOT paper scale" in verdicts.graded_at(cfg)
    # how it runs (workers) is not part of the scale
    assert verdicts.scale_of(load_config("paper", {"run.workers": 1})) == "paper"


@pytest.mark.parametrize("outcome", [*verdict_words.AGREE, *verdict_words.DIFFER])
def test_grade_marks_reduced_scale_and_smoke(outcome: str) -> None:
    assert verdicts.grade(outcome, "paper") == outcome
    assert verdicts.grade(outcome, "reduced") == outcome + " (reduced scale)"
    assert verdicts.grade(outcome, "smoke") == "not graded (smoke)"


def test_grade_leaves_non_grades_alone() -> None:
    for outcome in ("not available", "not graded (hardware-specific)"):
        assert verdicts.grade(outcome, "paper") == outcome
        assert verdicts.grade(outcome, "reduced") == outcome
        assert verdicts.grade(outcome, "smoke") == "not graded (smoke)"
    with pytest.raises(ValueError):
        verdicts.grade("consistent", "huge")


# ------------------------------------------------------------------------------------------
# Outcome rules
# ------------------------------------------------------------------------------------------


def test_interval_outcome() -> None:
    assert verdicts.interval_outcome(1.0, 0.5, 1.5) == "consistent"
    assert verdicts.interval_outcome(0.5, 0.5, 1.5) == "consistent"  # closed interval
    assert verdicts.interval_outcome(2.0, 0.5, 1.5) == "differs"
    assert verdicts.interval_outcome(1.0, math.nan, math.nan) == "not available"


def test_exact_outcome() -> None:
    assert verdicts.exact_outcome(23, 23) == "matches"
    assert verdicts.exact_outcome(23, 22) == "differs"
    assert verdicts.exact_outcome({(80, 4), (160, 16)}, {(160, 16), (80, 4)}) == "matches"
    assert verdicts.exact_outcome({(80, 4), (160, 16)}, {(80, 4), (40, 4)}) == "differs"
    assert verdicts.exact_outcome((80, 4), None) == "not available"


def test_timing_outcome() -> None:
    assert verdicts.timing_outcome(0.15) == "supports"
    assert verdicts.timing_outcome(0.276) == "does not support"
    assert verdicts.timing_outcome(0.2) == "does not support"  # strictly below
    assert verdicts.timing_outcome(0.3, sampling_time_s=0.8) == "supports"


def test_tolerance_outcome() -> None:
    assert verdicts.tolerance_outcome(-9.011, -5.0, 5.0) == "consistent"
    assert verdicts.tolerance_outcome(-9.011, 0.0, 5.0) == "differs"
    assert verdicts.tolerance_outcome(455.5, math.nan, 45.55) == "not available"


# ------------------------------------------------------------------------------------------
# compare_claim on synthetic episodes
# ------------------------------------------------------------------------------------------


@pytest.fixture
def episodes() -> np.ndarray:
    return np.random.default_rng(1).normal(10.0, 2.0, size=500)


def test_compare_claim_consistent_and_differs(episodes: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    row = verdicts.compare_claim(_claim(10.0), episodes, "median", rng, PAPER, n_resamples=500)
    assert row["verdict"] == "consistent"
    assert row["ci_low"] <= 10.0 <= row["ci_high"]
    assert row["n"] == 500
    assert row["difference"] == pytest.approx(row["ours"] - 10.0)
    far = verdicts.compare_claim(_claim(12.0), episodes, "median", rng, PAPER, n_resamples=500)
    assert far["verdict"] == "differs"


def test_compare_claim_sd_uses_the_sd_interval(episodes: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    sd = float(np.std(episodes, ddof=1))
    row = verdicts.compare_claim(_claim(sd), episodes, "sd", rng, PAPER, n_resamples=500)
    assert row["verdict"] == "consistent"
    assert row["ours"] == pytest.approx(sd)
    assert (
        verdicts.compare_claim(_claim(2 * sd), episodes, "sd", rng, PAPER)["verdict"] == "differs"
    )
    # the median (10) is far outside the SD's interval
    assert verdicts.compare_claim(_claim(10.0), episodes, "sd", rng, PAPER)["verdict"] == "differs"


def test_compare_claim_scale_marking(episodes: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    book = verdicts.compare_claim(_claim(10.0), episodes, "median", rng, BOOK, n_resamples=200)
    assert book["verdict"] == "consistent (reduced scale)"
    assert book["graded_at"] == BOOK.scale_note
    smoke = verdicts.compare_claim(_claim(10.0), episodes, "median", rng, SMOKE, n_resamples=200)
    assert smoke["verdict"] == "not graded (smoke)"


def test_compare_claim_without_episodes_is_not_available() -> None:
    row = verdicts.compare_claim(_claim(1.0), [], "median", np.random.default_rng(0), PAPER)
    assert row["verdict"] == "not available"
    assert math.isnan(row["ours"])


def test_compare_claim_is_deterministic(episodes: np.ndarray) -> None:
    a = verdicts.compare_claim(_claim(10.0), episodes, "median", np.random.default_rng(3), PAPER)
    b = verdicts.compare_claim(_claim(10.0), episodes, "median", np.random.default_rng(3), PAPER)
    assert a == b


# ------------------------------------------------------------------------------------------
# Summaries
# ------------------------------------------------------------------------------------------


def _synthetic_report(verdicts: list[str]) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "key": [f"table5.x{i}" for i in range(len(verdicts))],
            "ref": "Table 5",
            "paper": 1.0,
            "ours": 2.0,
            "ci_low": 0.0,
            "ci_high": 3.0,
            "verdict": verdicts,
        }
    )


def test_verdict_counts_and_sentence() -> None:
    rep = _synthetic_report(
        [
            "consistent (reduced scale)",
            "matches (reduced scale)",
            "supports (reduced scale)",
            "differs (reduced scale)",
            "does not support (reduced scale)",
            "not available",
            "not graded (hardware-specific)",
        ]
    )
    assert report.verdict_counts(rep) == {"consistent": 3, "differ": 2, "not graded": 2}
    text = report.summary_sentence(rep, BOOK)
    assert "3 consistent" in text and "2 differ" in text and "2 not graded" in text
    assert "reduced scale" in text
    md = report.supports_markdown(rep, BOOK)
    assert md.startswith("*All statements below are at reduced scale")
    assert "Table 5" in md
    assert "reduced scale" not in report.summary_sentence(_synthetic_report(["consistent"]), PAPER)
    assert "nothing" in report.supports_markdown(_synthetic_report(["not graded (smoke)"]), SMOKE)


def test_claim_groups_cover_report_prefixes() -> None:
    assert report.claim_group("table3.best_a_seed.fuel_used.sd").startswith("Table 3")
    assert report.claim_group("sec4_3.fuel_difference_pretrained_vs_online").startswith("Table 5")
    assert report.claim_group("sec4_3.updates_within_sampling_time").startswith("Update times")
    assert report.claim_group("sec4_3.sample.fuel_used").startswith("Sample trajectory")


def test_verdict_rule_states_every_rule() -> None:
    rule = verdicts.VERDICT_RULE
    for phrase in ("median", "SD", "95 %", "matches", "supports", "0.2 s", "reduced scale",
                   "not graded (smoke)", "5 m", "1 m/s", "10 %"):  # fmt: skip
        assert phrase in rule


def test_display_frame_formats_numbers() -> None:
    df = pd.DataFrame({"a": [1.23456789, math.nan], "b": ["x", None], "n": [3, 4]})
    out = report.display_frame(df)
    assert out.loc[0, "a"] == "1.235" and out.loc[1, "a"] == ""
    assert out.loc[0, "b"] == "x" and out.loc[1, "b"] == ""


def test_notebook_table_from_record() -> None:
    record = {
        "preset": "smoke",
        "notebooks": [
            {
                "notebook": "01_x.py",
                "parameters": {"preset": "smoke", "recompute": False},
                "duration_s": 1.5,
            },
        ],  # fmt: skip
    }
    nbs = provenance.notebook_table(record)
    assert list(nbs.columns) == ["notebook", "preset", "parameters", "duration_s"]
    assert nbs.loc[0, "duration_s"] == 1.5
    assert '"preset": "smoke"' in nbs.loc[0, "parameters"]
    assert provenance.notebook_table({"notebooks": []}).empty


# ------------------------------------------------------------------------------------------
# Missing artifacts
# ------------------------------------------------------------------------------------------


def test_missing_stages_raise_artifact_error(tmp_path) -> None:
    with pytest.raises(artifacts.ArtifactError, match="lander run demos --preset smoke"):
        claims.build_report(SMOKE, root=tmp_path)
    with pytest.raises(artifacts.ArtifactError, match="select"):
        report.across_seeds(SMOKE, root=tmp_path)
    with pytest.raises(artifacts.ArtifactError, match="no artifacts"):
        provenance.provenance_table(SMOKE, root=tmp_path)
    table = provenance.provenance_table(SMOKE, root=tmp_path, allow_missing=True)
    assert (table["status"] == "missing").all()


# ------------------------------------------------------------------------------------------
# The smoke artifacts
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def smoke_report() -> pd.DataFrame:
    return claims.build_report(SMOKE, rng_seed=0, n_resamples=200)


@needs_smoke
def test_the_report_grades_records_loaded_once_without_the_data(
    smoke_report: pd.DataFrame, tmp_path
) -> None:
    """The graders are pure: records read from a copy of the smoke data grade to the same
    report after the copy is gone."""
    import shutil

    from lander.book.report.claims import grade_report, load_report_records

    for preset in ("smoke", "smoke-long"):
        shutil.copytree(artifacts.DATA_ROOT / preset, tmp_path / preset)
    records = load_report_records(SMOKE, root=tmp_path)
    shutil.rmtree(tmp_path)
    graded = grade_report(records, SMOKE, rng_seed=0, n_resamples=200)
    pd.testing.assert_frame_equal(graded, smoke_report)


@needs_smoke
def test_build_report_on_smoke(smoke_report: pd.DataFrame) -> None:
    rep = smoke_report
    assert tuple(rep.columns) == verdicts.REPORT_COLUMNS
    assert rep["key"].is_unique
    assert (rep["verdict"] == "not graded (smoke)").all()
    assert (rep["graded_at"] == SMOKE.scale_note).all()
    keys = set(rep["key"])
    # every cell of Tables 3, 4 and 5 is there
    for table, frame in (("table3", paper.table3()), ("table4", paper.table4()),
                         ("table5", paper.table5())):  # fmt: skip
        n_cells = frame.size
        assert sum(k.startswith(f"{table}.") for k in keys) == n_cells
    for key in (
        "sec4_1.best_pretrained_last100_mean_reward",
        "sec4_2.n_pareto_points",
        "sec4_2.n_pareto_candidate_episodes",
        "sec4_2.top_two_pairs",
        "sec4_2.selected_pair",
        "fig11.max_update_time",
        "fig11.n_updates_over_sampling_time",
        "sec4_3.updates_within_sampling_time",
        "sec4_3.sample.x_final_j",
        "sec4_3.sample.fuel_used",
    ):
        assert key in keys
    # the paper's numbers are the registered ones
    claims = {c.key: c.value for c in paper.all_claims()}
    for _, r in rep[rep["key"].isin(list(claims))].iterrows():
        if isinstance(r["paper"], float | int):
            assert r["paper"] == pytest.approx(claims[r["key"]])


@needs_smoke
def test_build_report_values_match_artifacts(smoke_report: pd.DataFrame) -> None:
    rep = smoke_report.set_index("key")
    ev = stages.load_records(SMOKE, "evaluate")
    online = ev[ev["agent"] == "online_updated"]
    assert rep.loc["table5.online_updated.fuel_used.median", "ours"] == pytest.approx(
        online["fuel_used"].median()
    )
    timing = artifacts.load_npz(stages.stage_path(SMOKE, "timing") / "timing.npz")
    assert rep.loc["fig11.max_update_time", "ours"] == pytest.approx(timing["total_s"].max())
    par = stages.load_pareto(SMOKE)
    assert rep.loc["sec4_2.n_pareto_points", "ours"] == par["n_pareto_optimal"]


@needs_smoke
def test_build_report_is_deterministic(smoke_report: pd.DataFrame) -> None:
    again = claims.build_report(SMOKE, rng_seed=0, n_resamples=200)
    pd.testing.assert_frame_equal(smoke_report, again)


@needs_smoke
def test_build_report_reduced_scale_marks_every_grade(monkeypatch) -> None:
    from lander.book.report import verdicts

    monkeypatch.setattr(verdicts, "scale_of", lambda cfg: "reduced")
    rep = claims.build_report(SMOKE, n_resamples=100)
    graded = rep["verdict"].str.startswith(verdict_words.AGREE + verdict_words.DIFFER)
    assert graded.any()
    assert rep.loc[graded, "verdict"].str.endswith("(reduced scale)").all()
    assert set(rep.loc[~graded, "verdict"]) <= {"not available", "not graded (hardware-specific)"}
    monkeypatch.setattr(verdicts, "scale_of", lambda cfg: "paper")
    paper_rep = claims.build_report(SMOKE, n_resamples=100)
    assert not paper_rep["verdict"].str.contains("reduced scale").any()


@needs_smoke
def test_across_seeds_on_smoke() -> None:
    seeds = report.across_seeds(SMOKE, n_resamples=200)
    assert set(seeds["quantity"]) == {*paper.METRICS, "pretrain_last100_reward"}
    for scope in ("all", "best_seed"):
        ok = seeds[f"{scope}_ci_low"] <= seeds[scope] + 1e-9
        ok &= seeds[scope] <= seeds[f"{scope}_ci_high"] + 1e-9
        assert ok.all()
    assert (seeds["run_min"] <= seeds["run_max"]).all()
    assert seeds["selection_gap"].to_numpy() == pytest.approx(
        (seeds["best_seed"] - seeds["all"]).to_numpy()
    )
    med = seeds[(seeds["quantity"] == "fuel_used") & (seeds["statistic"] == "median")].iloc[0]
    sel = stages.load_records(SMOKE, "select")
    grid = sel[sel["init_seed"] < SMOKE.select.init_seeds]
    assert med["all"] == pytest.approx(grid["fuel_used"].median())
    assert med["paper_best_seed"] == paper.TABLE3["Best A seed"]["fuel_used"].median


@needs_smoke
def test_provenance_tables_on_smoke() -> None:
    prov = provenance.provenance_table(SMOKE)
    assert list(prov["stage"]) == list(stages.STAGES)
    assert (prov["status"] == "current").all()
    assert (prov["preset"] == "smoke").all()
    env = provenance.environment_table(SMOKE)
    assert {"numpy", "torch", "hardware.cpu"} <= set(env["item"])
    rerun = provenance.rerun_table(SMOKE)
    assert rerun.loc[0, "command"] == "lander run demos --preset smoke"


@needs_smoke
def test_the_papers_qualitative_readings_are_graded_by_stated_rules(smoke_report) -> None:
    qual = smoke_report[smoke_report["key"].str.startswith("qual.")]
    assert len(qual) == 6
    assert qual["rule"].str.startswith("supports if").all()
    groups = {report.claim_group(k) for k in qual["key"]}
    assert groups == {
        "Table 3: the best pretrained agent's A-dagger seeds",
        "Table 5: pretrained, offline and online updated agents",
        "Pretraining (Section 4.1)",
        "Terminal positions (Figures 5-6)",
    }
    # the rules hold on the paper's own numbers where it gives them
    by_key = qual.set_index("key")["paper"]
    assert by_key["qual.figs5_6.online_back_offline_off_centre"].endswith("(holds)")
    assert by_key["qual.table5.offline_largest_velocity_spread_and_fuel"].endswith("(both largest)")
    assert "11.4" in by_key["qual.table3.a_seed_matters"]  # 6.96 / 0.61


def test_qualitative_rules_are_stated_in_the_verdict_rule() -> None:
    for text in verdicts.QUALITATIVE_RULES_TEXT.values():
        assert text in verdicts.VERDICT_RULE


@needs_smoke
def test_summary_grid_counts_every_claim_once(smoke_report: pd.DataFrame) -> None:
    grid = report.summary_grid(smoke_report)
    assert int(grid.to_numpy().sum()) == len(smoke_report)
    assert list(grid.columns) == ["reproduced", "not reproduced", "not graded"]
    assert (grid["not graded"] == grid.sum(axis=1)).all()  # smoke grades nothing
    md = report.summary_markdown(smoke_report, SMOKE)
    assert md.count("<figcaption>") == 2 and "not graded" in md
    # each of the intro's two tables links its CSV, written beside the intro
    assert md.count('class="lander-data-link"') == 2
    assert 'href="data/intro/claims-per-item.csv"' in md
    from lander.book.kit import datafiles

    back = pd.read_csv(datafiles.DATA_DIR / "intro" / "claims-per-item.csv")
    assert back["reproduced"].sum() + back["not graded"].sum() + back["not reproduced"].sum() == (
        len(smoke_report)
    )


@needs_smoke
def test_the_report_chapters_tables_under_reader_names(smoke_report: pd.DataFrame) -> None:
    grid = report.verdict_grid(smoke_report)
    assert grid.index.name == "paper item" and grid.columns.name is None
    assert int(grid.to_numpy().sum()) == len(smoke_report)
    seeds = report.across_seeds(SMOKE, n_resamples=200)
    shown = report.across_seeds_for_reading(seeds)
    assert set(report.ACROSS_SEEDS_SHOWN) <= set(shown.columns)
    assert not any("_" in str(c) for c in shown.columns)
    assert shown.loc[("ij-position (m)", "median"), "all runs"] == seeds.iloc[0]["all"]
    lines = report.selection_gap_markdown(seeds).splitlines()
    assert len(lines) == seeds["selection_gap"].notna().sum()
    prov = report.for_reading(provenance.provenance_table(SMOKE), "stage")
    assert prov.index.name == "stage" and "config hash" in prov.columns
    assert all(isinstance(s, report.Code) for s in prov.index)


def test_verdicts_at_both_lengths_line_up_every_claim():
    """Two reports side by side (here the smoke report beside itself): one row per claim, both
    verdicts, no outcome change, and a claim only one side holds is kept."""
    from dataclasses import replace

    from lander.book.report import lengths

    cfg = load_config("smoke")
    rep = claims.build_report(cfg, n_resamples=50)
    other = replace(cfg, preset="smoke-copy", dqn=replace(cfg.dqn, episodes=8))
    both = lengths.verdicts_at_both_lengths(cfg, rep, rep.iloc[:-1], other)
    assert len(both) == len(rep) and list(both["key"]) == list(rep["key"])
    assert (both["outcome changes"] == "").all()
    assert both.iloc[-1]["verdict, 8 episodes (smoke-copy)"] == ""
    assert "4 pretraining episodes per seed (smoke)" in lengths.lengths_sentence(
        cfg, rep, rep, other
    )


def test_a_comparison_run_still_training_is_reported_where_it_stands():
    from dataclasses import replace

    from lander.book.report import lengths

    text = lengths.progress_sentence(load_config("book"))
    assert text.startswith("Preset `long`") or "is complete" in text
    alone = replace(load_config("smoke"), compare_with="")
    table, text = lengths.both_lengths(alone, None)
    assert table is None and "compared with no other preset" in text


@pytest.mark.usefixtures("smoke_data")
def test_the_smoke_book_sets_every_claim_beside_its_longer_twins():
    """The path the book and long runs take once both are complete, on the smoke pair."""
    from lander.book.report import lengths

    cfg = load_config("smoke")
    rep = claims.build_report(cfg, n_resamples=50)
    table, text = lengths.both_lengths(cfg, rep)
    assert table is not None and list(table["key"])[: len(rep)] == list(rep["key"])
    assert "verdict, 6 episodes (smoke-long)" in table.columns
    assert "4 pretraining episodes per seed (smoke)" in text and "at 6 (smoke-long)" in text
