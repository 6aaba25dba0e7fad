"""Tests for lander.analysis.metrics and the published-number tables of lander.paper."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lander import paper
from lander.analysis.metrics import (
    BootstrapCI,
    compare_summary,
    compare_to_paper,
    iqm,
    median_in_ci_verdict,
    moving_average,
    sample_sd,
    stratified_bootstrap_ci,
    terminal_record,
    terminal_summary,
)
from lander.analysis.pareto import grid_pairs

# ------------------------------------------------------------------------------------------
# iqm
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ([1, 2, 3, 4, 5, 6, 7, 8], 4.5),  # mean of 3, 4, 5, 6
        ([1, 2, 3, 100], 2.5),  # outlier trimmed
        ([1, 2, 3, 4, 100], 3.0),  # int(0.25 * 5) = 1 trimmed each side
        ([7.0], 7.0),
        ([-10, 0, 0, 0, 0, 0, 0, 1000], 0.0),
    ],
)
def test_iqm_hand_values(values: list[float], expected: float) -> None:
    assert iqm(values) == pytest.approx(expected)


def test_iqm_flattens_and_supports_axis() -> None:
    x = np.arange(8.0).reshape(2, 4)
    assert iqm(x) == pytest.approx(3.5)
    np.testing.assert_allclose(iqm(np.array([[1, 2, 3, 100], [4, 5, 6, 7]]), axis=1), [2.5, 5.5])
    with pytest.raises(ValueError):
        iqm([])
    with pytest.raises(ValueError):
        iqm([1.0, np.nan])


# ------------------------------------------------------------------------------------------
# moving_average
# ------------------------------------------------------------------------------------------


def test_moving_average_hand_values() -> None:
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5], 2), [1, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5], 3), [1, 1.5, 2, 3, 4])
    np.testing.assert_allclose(moving_average([3, 1, 2], 1), [3, 1, 2])
    # Window longer than the series: running mean of everything so far.
    np.testing.assert_allclose(moving_average([2, 4, 6], 10), [2, 3, 4])
    assert moving_average([], 5).shape == (0,)


def test_moving_average_matches_loop() -> None:
    rng = np.random.default_rng(10)
    x = rng.normal(-50.0, 20.0, size=1000)
    window = 200  # Figure 4's averaging window
    expected = [x[max(0, i - window + 1) : i + 1].mean() for i in range(x.size)]
    np.testing.assert_allclose(moving_average(x, window), expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("window", [0, -1, 2.5, True])
def test_moving_average_bad_window(window: object) -> None:
    with pytest.raises(ValueError):
        moving_average([1.0, 2.0], window)  # type: ignore[arg-type]


def test_moving_average_rejects_2d() -> None:
    with pytest.raises(ValueError):
        moving_average(np.ones((2, 2)), 2)


# ------------------------------------------------------------------------------------------
# terminal_summary / terminal_record
# ------------------------------------------------------------------------------------------


def _records(rng: np.random.Generator, n: int) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "ij_position": rng.gamma(2.0, 4.0, n),
            "ij_velocity": rng.gamma(2.0, 0.5, n),
            "k_velocity": -rng.gamma(4.0, 0.25, n),
            "fuel_used": rng.normal(437.0, 22.0, n),
            "landed": rng.random(n) < 0.4,
            "reward": rng.normal(-30.0, 5.0, n),
        }
    )


def test_terminal_summary_values_and_layout() -> None:
    data = {
        "ij_position": [1.0, 2.0, 3.0, 10.0],
        "ij_velocity": [0.5, 0.5, 0.5, 0.5],
        "k_velocity": [-1.0, -2.0, -3.0, -4.0],
        "fuel_used": [400.0, 410.0, 420.0, 430.0],
    }
    summary = terminal_summary(data)
    assert summary.shape == (1, 8)
    assert list(summary.columns) == list(paper.table5().columns)
    row = summary.loc["ours"]
    assert row[("ij_position", "median")] == pytest.approx(2.5)
    assert row[("ij_position", "sd")] == pytest.approx(np.std([1, 2, 3, 10], ddof=1))
    assert row[("ij_velocity", "sd")] == 0.0
    assert row[("k_velocity", "median")] == pytest.approx(-2.5)  # signed, as in Tables 3/5
    assert row[("fuel_used", "sd")] == pytest.approx(12.909944487)


def test_terminal_summary_groupby_and_concat_with_paper() -> None:
    rng = np.random.default_rng(11)
    records = _records(rng, 60).assign(seed=np.repeat([1, 2, 3], 20))
    summary = terminal_summary(records, by="seed")
    assert list(summary.index) == [1, 2, 3]
    expected = records[records.seed == 2]["fuel_used"].median()
    assert summary.loc[2, ("fuel_used", "median")] == pytest.approx(expected)
    both = pd.concat({"paper": paper.table5(), "ours": terminal_summary(records)})
    assert both.shape == (4, 8)


def test_terminal_summary_skips_missing_and_validates() -> None:
    summary = terminal_summary(pd.DataFrame({"ij_position": [1.0, 3.0], "k_velocity": [0, -1]}))
    assert summary.columns.get_level_values("metric").unique().tolist() == [
        "ij_position",
        "k_velocity",
    ]
    assert np.isnan(terminal_summary({"fuel_used": [1.0]}).iloc[0][("fuel_used", "sd")])
    with pytest.raises(ValueError):
        terminal_summary({"reward": [1.0]})
    with pytest.raises(ValueError):
        terminal_summary({"ij_position": [1.0, np.nan]})
    with pytest.raises(ValueError):
        terminal_summary(pd.DataFrame({"ij_position": []}))


def test_terminal_record_paper_sample_trajectory() -> None:
    s = paper.SCALARS
    x = [s[f"sec4_3.sample.x_final_{a}"].value for a in "ijk"]
    v = [s[f"sec4_3.sample.v_final_{a}"].value for a in "ijk"]
    rec = terminal_record(np.array(x), np.array(v), s["sec4_3.sample.fuel_used"].value)
    assert rec["ij_position"] == pytest.approx(np.hypot(-0.089, -9.011))
    assert rec["ij_velocity"] == pytest.approx(np.hypot(-0.71, -1.12))
    assert rec["k_velocity"] == pytest.approx(-0.15)
    batch = terminal_record(np.ones((5, 3)), np.zeros((5, 3)), np.full(5, 400.0))
    np.testing.assert_allclose(batch["ij_position"], np.sqrt(2.0))
    with pytest.raises(ValueError):
        terminal_record(np.ones(2), np.ones(3), 0.0)


def test_sample_sd() -> None:
    assert sample_sd(np.array([1.0, 2.0, 3.0])) == pytest.approx(1.0)
    assert np.isnan(sample_sd(np.array([1.0])))
    np.testing.assert_allclose(sample_sd(np.array([[1, 2, 3], [2, 4, 6]]), axis=-1), [1, 2])


# ------------------------------------------------------------------------------------------
# stratified_bootstrap_ci
# ------------------------------------------------------------------------------------------


def test_bootstrap_deterministic_for_same_seed() -> None:
    x = np.random.default_rng(20).normal(size=(4, 100))
    strata = list(x)
    a = stratified_bootstrap_ci(strata, np.median, 500, 0.95, np.random.default_rng(7))
    b = stratified_bootstrap_ci(strata, np.median, 500, 0.95, np.random.default_rng(7))
    c = stratified_bootstrap_ci(strata, np.median, 500, 0.95, np.random.default_rng(8))
    assert a == b
    assert isinstance(a, BootstrapCI)
    assert a != c
    low, high, point = a
    assert low <= point <= high
    assert point == pytest.approx(np.median(x))


def test_bootstrap_vectorised_and_loop_paths_agree() -> None:
    strata = list(np.random.default_rng(21).normal(size=(3, 50)))
    vec = stratified_bootstrap_ci(strata, np.median, 300, 0.9, np.random.default_rng(5))
    loop = stratified_bootstrap_ci(
        strata, lambda v: float(np.median(v)), 300, 0.9, np.random.default_rng(5)
    )
    assert vec == pytest.approx(loop)


@pytest.mark.parametrize("statistic", [np.mean, np.median, iqm, sample_sd])
def test_bootstrap_ci_contains_point(statistic: object) -> None:
    rng = np.random.default_rng(22)
    strata = [rng.normal(0.0, 1.0, 200), rng.normal(0.5, 2.0, 150)]
    low, high, point = stratified_bootstrap_ci(strata, statistic, 1000, 0.95, rng)
    assert low < point < high


def test_bootstrap_is_stratified() -> None:
    # Constant strata of different values: every stratified resample has the same mean,
    # so the CI collapses; resampling seeds as well changes the pooled mix.
    strata = [np.zeros(10), np.ones(30)]
    ci = stratified_bootstrap_ci(strata, np.mean, 200, 0.95, np.random.default_rng(0))
    assert ci == pytest.approx((0.75, 0.75, 0.75))
    wide = stratified_bootstrap_ci(
        strata, np.mean, 200, 0.95, np.random.default_rng(0), resample_seeds=True
    )
    # Two seeds drawn with replacement: pools of (0, 0), (1, 1) or mixed, so the CI spans 0..1.
    assert wide.low == 0.0 and wide.high == 1.0


def test_bootstrap_coverage_on_normal_sample() -> None:
    # The 95 % CI of the mean should cover the true mean in roughly 95 % of experiments.
    rng = np.random.default_rng(23)
    trials, hits = 150, 0
    for _ in range(trials):
        sample = rng.normal(3.0, 2.0, 80)
        low, high, _ = stratified_bootstrap_ci([sample], np.mean, 400, 0.95, rng)
        hits += low <= 3.0 <= high
    assert 0.85 <= hits / trials <= 1.0


def test_bootstrap_single_array_and_validation() -> None:
    x = np.random.default_rng(24).normal(size=100)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    assert stratified_bootstrap_ci(x, np.mean, 100, 0.95, rng_a) == stratified_bootstrap_ci(
        [x], np.mean, 100, 0.95, rng_b
    )
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([x], np.mean, 100, 0.95, None)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([x], np.mean, 100, 1.5, rng)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([x], np.mean, 0, 0.95, rng)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([], np.mean, 100, 0.95, rng)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([x, np.array([])], np.mean, 100, 0.95, rng)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([np.array([1.0, np.nan])], np.mean, 100, 0.95, rng)


# ------------------------------------------------------------------------------------------
# verdicts
# ------------------------------------------------------------------------------------------


def test_verdict_consistent_and_differs() -> None:
    rng = np.random.default_rng(30)
    ours = rng.normal(435.7, 22.8, 500)
    claim = paper.get_claim("table5.online_updated.fuel_used.median")
    v = median_in_ci_verdict(ours, claim, np.random.default_rng(1), n_resamples=500)
    assert v.verdict == "consistent"
    assert v.key == claim.key and v.ref == "Table 5"
    assert v.paper == 435.7
    assert v.difference == pytest.approx(v.ours - 435.7)
    assert v.ci_low <= v.paper <= v.ci_high
    assert v.n == 500
    far = median_in_ci_verdict(ours, 500.0, np.random.default_rng(1), n_resamples=500)
    assert far.verdict == "differs"
    assert far.key == ""


def test_compare_to_paper_sd_strata_and_errors() -> None:
    rng = np.random.default_rng(31)
    seeds = [rng.normal(0.0, 1.0, 100) for _ in range(5)]
    v = compare_to_paper(seeds, 1.0, np.random.default_rng(2), statistic="sd", n_resamples=400)
    assert v.statistic == "sd" and v.n == 500 and v.verdict == "consistent"
    assert compare_to_paper(seeds, 5.0, rng, statistic="sd", n_resamples=200).verdict == "differs"
    assert compare_to_paper([1.0, 2.0, 3.0], 2.0, rng, n_resamples=50).n == 3
    custom = compare_to_paper(seeds[0], 0.0, rng, statistic=iqm, n_resamples=100)
    assert custom.statistic == "iqm"
    assert set(custom.as_dict()) >= {"ours", "paper", "difference", "ci_low", "ci_high"}
    with pytest.raises(ValueError):
        compare_to_paper(seeds, 1.0, rng, statistic="mode")


def test_compare_summary_against_paper_rows() -> None:
    rng = np.random.default_rng(32)
    records = _records(rng, 200)
    table = compare_summary(records, paper.table5().loc["Online updated"], rng, n_resamples=200)
    assert table.shape[0] == 8
    assert set(table["verdict"]) <= {"consistent", "differs"}
    t4 = compare_summary(
        records,
        paper.table4().loc[(80, 4)],
        rng,
        absolute_k_velocity=True,
        n_resamples=200,
    )
    assert t4.shape[0] == 6
    assert t4.loc[("k_velocity", "median"), "ours"] > 0


# ------------------------------------------------------------------------------------------
# lander.paper tables and claims
# ------------------------------------------------------------------------------------------


def test_paper_table_shapes() -> None:
    assert paper.table3().shape == (6, 8)
    assert paper.table4().shape == (2, 6)
    assert paper.table5().shape == (3, 8)
    assert paper.table1().shape == (7, 3)
    assert paper.table2().shape == (8, 2)
    for frame in (paper.table3(), paper.table4(), paper.table5()):
        assert frame.columns.names == ["metric", "stat"]
    assert list(paper.table4().index) == [(80, 4), (160, 16)]


def test_paper_spot_values() -> None:
    t3, t4, t5 = paper.table3(), paper.table4(), paper.table5()
    assert t5.loc["Online updated", ("fuel_used", "median")] == 435.7
    assert t5.loc["Offline updated", ("ij_position", "median")] == 14.85
    assert t5.loc["Pretrained", ("fuel_used", "sd")] == 21.5
    assert t3.loc["Pretrained - seed 3", ("k_velocity", "median")] == -1.79
    assert t3.loc["Pretrained - seed 3", ("k_velocity", "sd")] == 6.96
    assert t3.loc["Pretrained - seed 4", ("k_velocity", "median")] == -0.93
    assert t3.loc["Best A seed", ("k_velocity", "median")] == -0.88
    assert t3.loc["Best A seed", ("ij_position", "median")] == 7.35
    assert t4.loc[(80, 4), ("ij_position", "median")] == 7.77
    assert t4.loc[(160, 16), ("ij_velocity", "sd")] == 1.80
    # Table 4 prints k-velocity as an absolute value; Tables 3 and 5 are signed.
    assert paper.TABLE4_K_VELOCITY_IS_ABSOLUTE
    assert (t4.xs("k_velocity", axis=1, level="metric")["median"] > 0).all()
    assert (t5.xs("k_velocity", axis=1, level="metric")["median"] < 0).all()
    assert paper.table1().loc["i_position", "min"] == 400.0
    assert paper.TABLE2["hidden_units"] == (300, 200, 300)


def test_paper_claims() -> None:
    claims = paper.all_claims()
    keys = [c.key for c in claims]
    assert len(keys) == len(set(keys))
    n_table_cells = 6 * 8 + 2 * 6 + 3 * 8
    assert sum(k.startswith(("table3.", "table4.", "table5.")) for k in keys) == n_table_cells
    assert paper.get_claim("sec4_1.best_pretrained_last100_mean_reward").value == -28.5
    assert paper.get_claim("sec4_2.n_pareto_points").value == 23
    assert paper.get_claim("fig11.max_update_time").value == 0.276
    assert paper.get_claim("table5.online_updated.fuel_used.median").value == 435.7
    assert paper.get_claim("table3.best_a_seed.k_velocity.sd").value == 0.54
    assert paper.get_claim("table4.80_4.k_velocity.median").value == 0.86
    assert all(c.ref for c in claims)
    with pytest.raises(KeyError):
        paper.get_claim("no.such.claim")
    frame = paper.claims_frame()
    assert frame.shape == (len(claims), 4)


def test_paper_internal_arithmetic() -> None:
    s = paper.SCALARS
    pairs = grid_pairs(paper.MINIBATCH_SIZES, paper.STEPS_PER_UPDATE)
    assert len(pairs) == s["sec4_2.n_hyperparameter_pairs"].value == 31
    assert (80, 4) in pairs and (160, 16) in pairs
    assert all(steps <= k for k, steps in pairs)
    assert len(pairs) * s["sec3_2.episodes_per_pair"].value == 6200
    k, n_step = s["sec4_2.selected_minibatch"].value, s["sec4_2.selected_steps_per_update"].value
    assert (k - n_step) / 2 == s["sec4_2.demo_samples_per_update"].value == 38
    assert s["sec3_2.k0_demo"].value + s["sec3_2.k0_random"].value == s["sec3_2.k0"].value
    assert 7 * 7 * 3 == s["sec3_1.n_actions"].value
    assert paper.TABLE2["k"] + paper.TABLE2["k_demo"] == s["sec3_2.pretraining_minibatch"].value


def test_paper_sample_landing_fails_own_criterion() -> None:
    distance = paper.sample_trajectory_terminal_distance()
    assert distance == pytest.approx(9.0115, abs=1e-3)
    assert distance > paper.SCALARS["eq18.x_lim"].value
    assert len(paper.KNOWN_ISSUES) >= 1


def test_same_flights_needs_every_column_equal_to_the_bit_and_the_same_episodes():
    from lander.analysis.metrics import FLIGHT_COLUMNS, same_flights

    rng = np.random.default_rng(0)
    a = pd.DataFrame({c: rng.normal(size=4) for c in FLIGHT_COLUMNS} | {"episode": range(4)})
    b = a.copy().iloc[::-1]  # order does not matter: rows are matched by episode
    assert same_flights(a, b).tolist() == [True] * 4
    b.loc[b["episode"] == 2, "fuel_used"] += 1e-12  # one bit off is another flight
    assert same_flights(a, b).tolist() == [True, True, False, True]
    with pytest.raises(ValueError, match="same episodes"):
        same_flights(a, b.assign(episode=b["episode"] + 1))


def test_online_effect_counts_the_smoke_runs_flights_and_states_them(smoke_data):
    from lander.analysis.metrics import same_flights
    from lander.book.chapters.ch06_offline_online import online_effect_text
    from lander.book.report.online_effect import identical_note, online_effect
    from lander.pipeline.stages import load_records

    effect = online_effect(smoke_data)
    ev = load_records(smoke_data, "evaluate")
    off, on = (ev[ev["agent"] == a] for a in ("offline_updated", "online_updated"))
    assert effect["n"] == smoke_data.evaluate.eval_episodes
    assert effect["identical"] == int(same_flights(off, on).sum())
    assert effect["A_init"] > 0 and effect["A_after"] > 0
    text = online_effect_text(effect)
    assert f"It flies {effect['identical']} of the {effect['n']} episodes" in text
    assert effect["A_init_label"] in text
    assert identical_note(effect).startswith(
        f"the online-updated agent flies {effect['identical']}"
    )


def test_online_effect_text_links_the_small_matrix_to_the_flights_only_when_most_are_unchanged():
    from lander.book.chapters.ch06_offline_online import online_effect_text

    moved = {"ij_position": 0.14, "k_velocity": 0.10, "fuel_used": 0.2}
    base = {"n": 500, "moved": moved, "A_after": 2e-6, "A_init": 3.6e-3, "offline_episodes": 500}
    base["A_init_label"] = "eq 9"
    most = online_effect_text({**base, "identical": 460})
    assert "It flies 460 of the 500 episodes" in most and "In the other 40" in most
    assert "1,800 times smaller" in most and "agrees with how few flights" in most
    few = online_effect_text({**base, "identical": 100})
    assert "times smaller" in few and "agrees with how few flights" not in few
    grew = online_effect_text({**base, "identical": 460, "A_after": 5e-3})
    assert "times smaller" not in grew and "to 0.005" in grew
    assert "went from" not in online_effect_text({**base, "identical": 460, "A_init": None})
