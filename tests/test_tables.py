"""The book's ours-beside-paper tables, on the smoke artifacts."""

import numpy as np
import pytest

from lander import artifacts, paper
from lander.book.chapters import ch01_environment as ch01
from lander.book.chapters import ch02_demonstrations as ch02
from lander.book.chapters import ch03_pretraining as ch03
from lander.book.chapters import ch04_eqlm_selection as ch04
from lander.book.chapters import ch06_offline_online as ch06
from lander.book.chapters import ch07_init_study as ch07
from lander.book.chapters import ch08_timing as ch08
from lander.config import load_config
from lander.pipeline import stages
from lander.pipeline.study import STUDY_VARIANTS

CFG = load_config("smoke")


@pytest.mark.usefixtures("smoke_data")
def test_tables_put_ours_beside_the_paper():
    t = ch08.timing_table(CFG)
    assert list(t.columns) == ["ours", "paper (Jetson Nano)"]
    assert t.loc["updates timed", "ours"] == CFG.evaluate.timing_updates
    assert t.loc["updates timed", "paper (Jetson Nano)"] == 500
    assert "0.276" in str(t.loc["maximum (s)", "paper (Jetson Nano)"])
    h = ch08.hardware_table(CFG)
    assert h.loc["cores", "paper (Jetson Nano 2 GB)"] == 4
    m = ch08.memory_table(CFG)
    assert m.loc["total", "bytes"] == pytest.approx(
        m["bytes"].drop(["total", "total without the cache"], errors="ignore").sum()
    )
    tr = ch06.trajectory_table(CFG)
    assert tr.loc["fuel (kg)", "paper"] == 455.5
    end = artifacts.load_npz(stages.stage_path(CFG, "trajectory") / "trajectory.npz")
    assert tr.loc["x_k (m)", "ours"] == pytest.approx(float(end["states"][-1, 2]))
    assert (tr["difference"] == tr["ours"] - tr["paper"]).all()


@pytest.mark.usefixtures("smoke_data")
def test_eq9_matrix_has_rank_at_most_the_number_of_actions():
    t = ch04.eq9_matrix_table(CFG)
    assert t.loc["shape", "value"] == "300 x 300"
    assert t.loc["numerical rank", "value"] <= 147


@pytest.mark.usefixtures("smoke_data")
def test_init_study_sets_every_variant_side_by_side():
    t = ch07.init_study_table(CFG)
    assert set(t.index.get_level_values("variant")) == set(STUDY_VARIANTS)
    assert set(t.index.get_level_values("protocol")) == {"offline", "online"}
    assert (t.xs("online", level="protocol")["episodes"] == CFG.study.online_episodes).all()
    # the default cut-off keeps fewer singular values than numpy's, which keeps them all
    ranks = t.xs("offline", level="protocol")["rank of A"]
    assert ranks["eq9_tf32"] <= ranks["eq9_tf64"] <= ranks["eq9_numpy"] <= 147
    assert ranks["ridge_prior"] == 300
    seeds = ch07.a_seed_table(CFG)
    assert set(seeds.index) == set(STUDY_VARIANTS) - {"fixed"}
    assert (seeds["A seeds"] == CFG.study.a_seeds).all()
    rec = ch07.study_recommendation(CFG)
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
    from lander.pipeline.study import CLOSED_FORM_VARIANTS, closed_form_check

    t = closed_form_check(CFG, "eq9_numpy", n_updates=20)
    assert t["max_rel_diff"] < 1e-5 and t["updates"] == 20
    assert t["rank_A"] == t["rank_L"]
    # the stage's table, as chapter 7 shows it: one column per variant, the labels as rows
    shown = ch07.closed_form_table(CFG)
    assert [str(c) for c in shown.columns] == list(CLOSED_FORM_VARIANTS)
    assert shown.loc["updates"].tolist() == [100, 100]
    assert all(v < 1e-5 for v in shown.loc["max |A_recursion - A_closed| / max |A|"])


# ---------------------------------------------------------------------------------------
# The tables of chapters 1, 2, 3 and 6 (built in lander.book.chapters, not in the notebooks)
# ---------------------------------------------------------------------------------------


def test_environment_tables_set_ours_beside_the_paper():
    levels = ch01.thrust_levels_table(CFG)
    assert levels["levels (ours)"].tolist() == levels["levels (paper)"].tolist() == [7, 7, 3]
    assert levels.index.name == "axis"
    actions = ch01.action_excerpt_table((0, 146))
    from lander.sim.env import THRUST_TABLE

    assert actions.loc[146].tolist() == pytest.approx((THRUST_TABLE[146] / 1000).tolist())
    t1 = ch01.table1_table(CFG)
    assert list(t1["ours min"]) == list(CFG.env.init_low)
    assert all("_" not in label for label in t1.index)  # words, not the paper's keys
    assert (t1["|ours - paper|, both ends"] == 0).all()
    consts = ch01.constants_table(CFG)
    assert (consts["difference"] == consts["ours"] - consts["paper"]).all()
    assert consts.loc["I_sp (s)", "ours"] == CFG.env.isp


def test_every_documented_choice_names_its_config_key_and_value():
    from lander.book.kit.config_docs import documented_choices

    choices = ch01.choices_table(CFG)
    docs = documented_choices(CFG)
    assert [label.code for label in choices.index] == [c["key"] for c in docs]
    for label, value in zip(choices.index, choices["value"], strict=True):
        section, leaf = label.code.split(".")
        ours = getattr(getattr(CFG, section), leaf)
        assert value == (ours if isinstance(ours, int | float | str) else str(ours))
        assert str(label) and "(choice)" not in str(label)


def test_table2_names_each_parameter_and_the_field_that_sets_it():
    t2 = ch03.table2_table(CFG)
    for key, (label, field) in ch03.TABLE2_ROWS.items():
        assert t2.loc[label, "ours"] == getattr(CFG.dqn, field)
        assert t2.loc[label, "config key"] == f"dqn.{field}"  # shown in code font
        assert t2.loc[label, "paper"] == paper.table2().loc[key, "value"]
    assert t2.loc["episodes per pretraining run", "ours"] == CFG.dqn.episodes
    assert t2.loc["learning rate (RMSProp)", "difference"] == (
        "same" if CFG.dqn.learning_rate == 1e-5 else CFG.dqn.learning_rate - 1e-5
    )


@pytest.mark.usefixtures("smoke_data")
def test_pretraining_tables_read_every_seed():
    logs = stages.load_pretrain_logs(CFG)
    seeds = ch03.pretrain_seeds_table(logs)
    assert list(seeds.index) == list(logs) and seeds.index.name == "seed"
    assert (seeds["episodes"] == CFG.dqn.episodes).all()
    endings = ch03.endings_table(logs)
    outcome = [c for c in endings.columns if c != "landed (eq 18)"]
    assert (endings[outcome].sum(axis=1) == min(100, CFG.dqn.episodes)).all()
    assert all("_" not in c for c in endings.columns)
    best, rule = ch03.best_pretrained_seed(CFG, logs)
    assert best == stages.load_selection(CFG)["best_agent"] and "chapter 4" in rule
    reward = ch03.best_reward_table(CFG, logs, best)
    assert reward["ours"].iloc[0] == pytest.approx(np.mean(logs[best]["reward"][-100:]))
    assert reward["paper"].iloc[0] == -28.5


@pytest.mark.usefixtures("smoke_data")
def test_evaluation_tables_of_chapter_6():
    ev = stages.load_records(CFG, "evaluate")
    groups = {"Pretrained": ev[ev["agent"] == "pretrained"]}
    groups["Online updated"] = ev[ev["agent"] == "online_updated"]
    landing = ch06.landing_table(groups)
    assert landing["episodes"].tolist() == [len(g) for g in groups.values()]
    assert landing["landed (eq 18), %"].between(0, 100).all()
    fuel = ch06.fuel_claim_table(groups)
    ours = (
        groups["Pretrained"]["fuel_used"].median() - groups["Online updated"]["fuel_used"].median()
    )
    assert fuel["ours"].iloc[0] == pytest.approx(ours)
    protocol = ch06.protocol_table(CFG)
    assert protocol.loc["evaluation episodes per agent", "ours"] == CFG.evaluate.eval_episodes
    assert protocol.loc["offline episodes", "ours"] == len(stages.load_records(CFG, "offline"))


@pytest.mark.usefixtures("smoke_data")
def test_demonstration_tables_of_chapter_2():
    memory = ch02.demo_memory_table(CFG)
    stats = artifacts.load_json(stages.stage_path(CFG, "demos") / "demo_stats.json")
    assert memory.loc["plans solved", "ours"] == stats["demonstrations"]["solved"]
    assert "{" not in memory.loc["how the tracked plans ended", "ours"]
    per_demo = ch02.demo_terminal_table(CFG)
    if len(per_demo):
        assert list(per_demo.columns) == ["count", "mean", "median", "minimum", "maximum"]


@pytest.mark.usefixtures("smoke_data")
def test_median_sd_tables_give_their_numbers_for_the_csv():
    shown = ch07.init_study_table(CFG)
    numbers = ch07.init_study_table(CFG, numbers=True)
    row = numbers.iloc[0]
    median, sd = row["reward: median"], row["reward: SD"]
    assert shown["reward"].iloc[0] == f"{median:.2f}\u00a0±\u00a0{sd:.2f}"
