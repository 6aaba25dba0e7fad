"""The protocol stage (chapter 10): the paper's protocol under a variant, on the smoke
artifacts (smoke-long lists double_dqn to run it); its config rule, its resumption, its
text in the book, and the shipped long preset held to the book run's qualifiers."""

import shutil

import numpy as np
import pandas as pd
import pytest

from lander import artifacts
from lander.book.report import sensitivity_findings as R
from lander.book.report import variant_records as V
from lander.config import ConfigError, load_config
from lander.learn.dqn import seed_dir
from lander.pipeline import protocol as P
from lander.pipeline import sensitivity_stage as S
from lander.pipeline import stages


@pytest.fixture(scope="module")
def long_smoke(smoke_data):
    cfg = load_config("smoke-long")
    assert cfg.sensitivity.protocol_variants, "smoke-long must list a protocol variant"
    st = stages.stage_status(cfg, "protocol")
    assert st["current"], st["reason"]
    return cfg


def test_a_protocol_variant_must_be_a_trained_variant():
    with pytest.raises(ConfigError, match="protocol_variants"):
        load_config("smoke", {"sensitivity.protocol_variants": ["tf1_rmsprop"]})
    with pytest.raises(ConfigError, match="distinct"):
        load_config("smoke", {"sensitivity.protocol_variants": ["double_dqn", "double_dqn"]})


def test_the_protocol_flies_the_sensitivity_seeds_it_did_not_train_again(long_smoke):
    cfg = long_smoke
    for v in cfg.sensitivity.protocol_variants:
        pcfg, vroot = P.protocol_config(cfg, v), P.protocol_root(cfg, v)
        assert pcfg.dqn.seeds == cfg.sensitivity.seeds
        for name in ("demos", *P.PROTOCOL_STAGES):
            st = stages.stage_status(pcfg, name, vroot)
            assert st["current"], f"{v} {name}: {st['reason']}"
        for seed in pcfg.dqn.seeds:
            mine = seed_dir(stages.stage_path(pcfg, "pretrain", vroot), seed)
            trained = seed_dir(S.variant_dir(cfg, v), seed)
            for name in P.SEED_FILES:
                assert (mine / name).read_bytes() == (trained / name).read_bytes()
        chosen = stages.load_selection(pcfg, vroot)["best_agent"]
        assert chosen in cfg.sensitivity.seeds


def test_its_records_are_each_variants_evaluate_stage(long_smoke):
    cfg = long_smoke
    df = P.load_protocol(cfg)
    assert df is not None and list(df["variant"].unique()) == list(
        cfg.sensitivity.protocol_variants
    )
    for v, g in df.groupby("variant"):
        own = artifacts.load_records(
            stages.stage_path(P.protocol_config(cfg, v), "evaluate", P.protocol_root(cfg, v))
            / "episodes.npz"
        )
        pd.testing.assert_frame_equal(g.drop(columns="variant").reset_index(drop=True), own)
        assert set(g["agent"]) == {"pretrained", "offline_updated", "online_updated"}
        assert (g.groupby("agent").size() == cfg.evaluate.eval_episodes).all()


def test_an_interrupted_protocol_resumes_at_its_stage_with_the_same_numbers(long_smoke, tmp_path):
    """The evaluate stage of a copy removed: the rerun runs it alone and finds the same
    episodes (deterministic), and leaves the stages before it untouched."""
    cfg = long_smoke
    shutil.copytree(stages.stage_path(cfg, "protocol").parent, tmp_path / cfg.preset)
    v = cfg.sensitivity.protocol_variants[0]
    pcfg, vroot = P.protocol_config(cfg, v), P.protocol_root(cfg, v, tmp_path)
    before = artifacts.load_records(stages.stage_path(pcfg, "evaluate", vroot) / "episodes.npz")
    select_prov = (stages.stage_path(pcfg, "select", vroot) / "provenance.json").read_bytes()
    shutil.rmtree(stages.stage_path(pcfg, "evaluate", vroot))
    out = P.run_variant_protocol(cfg, v, tmp_path)
    assert out["ran"] == ["evaluate"]
    after = artifacts.load_records(stages.stage_path(pcfg, "evaluate", vroot) / "episodes.npz")
    pd.testing.assert_frame_equal(before, after)
    assert (stages.stage_path(pcfg, "select", vroot) / "provenance.json").read_bytes() == (
        select_prov
    )


def _length(preset, episodes, rates, protocol_variants=(), protocol=None, variants=(), missing=()):
    rows = [{"variant": "baseline", "seed": i, "ff_all_rate": r} for i, r in enumerate(rates[0])]
    for name, rs in rates[1].items():
        rows += [{"variant": name, "seed": i, "ff_all_rate": r} for i, r in enumerate(rs)]
    agents = pd.DataFrame(rows)
    for col in ("ff_all_low", "ff_all_high"):
        agents[col] = agents["ff_all_rate"]
    agents["ff_all_n"] = 1000  # the agent summary's counts, as the stage writes them
    agents["ff_all_k"] = (agents["ff_all_rate"] * 1000).round().astype(int)
    for col in ("bulk_fuel_used", "bulk_k_velocity", "bulk_ij_position"):
        agents[col] = np.nan
    return V.LengthRecords(
        preset=preset,
        episodes=episodes,
        summary={"missing": list(missing)},
        agents=agents,
        flights=pd.DataFrame(),
        objective=pd.DataFrame(),
        curves=pd.DataFrame(),
        complete=not missing,
        variants=variants,
        protocol_variants=protocol_variants,
        protocol=protocol,
    )


def test_the_text_names_a_qualified_variant_that_the_long_preset_does_not_list():
    short = _length("book", 2500, ([0.05, 0.03], {"a": [0.01, 0.02], "b": [0.04, 0.02]}))
    text = R.protocol_text([short, _length("long", 10000, ([0.03], {}))])
    assert "**a** bring" in text and "Not yet rerun" in text and "b" not in text.split("**a**")[0]
    listed = R.protocol_text([short, _length("long", 10000, ([0.03], {"a": [0.01]}), ("a",))])
    assert "Not yet rerun" not in listed and "**not yet run**" in listed
    assert "it qualified" in listed


def test_the_text_says_when_nothing_qualified_and_when_a_listed_variant_did_not():
    short = _length("book", 2500, ([0.05, 0.03], {"b": [0.04, 0.02]}))
    assert "none has flown" in R.protocol_text([short, _length("long", 10000, ([0.03], {}))])
    flown = pd.DataFrame({"variant": ["b"], "agent": ["pretrained"]})
    listed = _length("long", 10000, ([0.03], {"b": [0.02]}), ("b",), flown)
    text = R.protocol_text([short, listed])
    assert "did not qualify" in text and "Table 5 row is below" in text


def test_the_text_names_a_variant_the_longer_length_pretrains_without_qualifying():
    """A variant run at the paper's length whatever its shorter result (the long preset's
    qlearn_defaults) is named with where it stands; a qualified one is not named so."""
    short = _length("book", 2500, ([0.05, 0.03], {"a": [0.01, 0.02], "q": [0.04, 0.3]}))
    running = _length(
        "long", 10000, ([0.03], {}), variants=("a", "q"), missing=("q seed 4", "q seed 5")
    )
    text = R.protocol_text([short, running])
    assert "pretrains q at 10,000 episodes although it did not qualify" in text
    assert "**still to finish** (seeds 4, 5)" in text and "pretrains a at" not in text
    done = _length("long", 10000, ([0.03], {"q": [0.02, 0.02]}), variants=("q",))
    assert "finished, judged in this chapter's tables" in R.protocol_text([short, done])
    assert "although" not in R.protocol_text([short])


def test_the_long_preset_lists_exactly_the_book_runs_qualifiers():
    """Chapter 10's rule on the shipped book run: every variant whose free-fall rate lies
    below every baseline seed's is rerun at the paper's length and flies the protocol; none
    is listed that did not qualify."""
    book, long = load_config("book"), load_config("long")
    found = R.qualifying([V.load_length(book)])
    qualified = found[1] if found else []
    assert sorted(long.sensitivity.protocol_variants) == sorted(qualified)
    assert set(qualified) <= set(long.sensitivity.variants)
