"""Presets, overrides, validation and hashes; and that pyproject and environment.yml agree."""

import re
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from lander.book.kit.config_docs import documented_choices
from lander.config import (
    ConfigError,
    load_config,
    preset_names,
    valid_keys,
    validate,
)
from lander.hashing import config_hash, section_hash

ROOT = Path(__file__).resolve().parent.parent


def test_presets_and_paper_constants():
    assert preset_names() == ["book", "long", "paper", "smoke", "smoke-long"]
    p = load_config("paper")
    assert p.dqn.episodes == 10_000 and len(p.dqn.seeds) == 32
    assert p.dqn.epsilon_episodes == 4000  # n_epsilon of Table 2
    assert (
        p.dqn.learning_rate,
        p.dqn.gamma,
        p.dqn.batch_agent,
        p.dqn.batch_demo,
        p.dqn.target_sync,
        p.dqn.hidden,
    ) == (1e-5, 0.926, 100, 100, 65, (300, 200, 300))
    assert p.eqlm.k0_demo + p.eqlm.k0_random == 2000 and p.eqlm.gamma == 0.9
    assert (p.eqlm.minibatch, p.eqlm.steps_per_update) == (80, 4)
    assert p.env.thrust_max == (10_000.0, 10_000.0, 13_000.0) and p.env.dt == 0.2
    b = load_config("book")
    assert b.dqn.episodes == 2_500 and b.dqn.epsilon_episodes == 1_000  # ratio 0.4 kept
    long = load_config("long")  # Table 2's length exactly, 4 of the paper's 32 seeds
    assert (long.dqn.episodes, long.dqn.epsilon_episodes, long.dqn.seeds) == (
        10_000,
        4_000,
        (4, 5, 6, 7),
    )
    assert (long.compare_with, b.compare_with) == ("book", "long")
    same = replace(
        long,
        preset="paper",
        dqn=p.dqn,
        scale_note=p.scale_note,
        compare_with="",
        gap=p.gap,
        sensitivity=p.sensitivity,  # beyond the paper: which variants, paired with which seeds
        run=p.run,  # the late-training snapshots change no number
    )
    assert same == p  # every other setting is the paper's
    assert config_hash(replace(long, run=p.run)) == config_hash(long)
    assert "REDUCED" in b.scale_note and "SMOKE" in load_config("smoke").scale_note


def test_eqlm_numerics_of_the_authors_implementation():
    for preset in ("book", "paper"):
        e = load_config(preset).eqlm
        # tf.linalg.pinv's default for a 300 x 147 float32 matrix, and target_steps = 50
        assert e.pinv_rcond == 10 * 300 * 2.0**-23 and e.target_every == 50
    literal = load_config("book", ["eqlm.pinv_rcond=6.661338147750939e-14"]).eqlm
    assert literal.pinv_rcond == 300 * 2.0**-52
    assert load_config("book", ["eqlm.target_every=0"]).eqlm.target_every == 0
    keys = {c["key"] for c in documented_choices()}
    assert {"eqlm.pinv_rcond", "eqlm.target_every"} <= keys


def test_unknown_preset_and_key_name_the_choices():
    with pytest.raises(ConfigError, match="valid presets"):
        load_config("nope")
    with pytest.raises(ConfigError, match="dqn.episodes"):
        load_config("smoke", {"dqn.episode": 3})
    with pytest.raises(ConfigError, match="not of the form"):
        load_config("smoke", ["dqn.episodes"])


@pytest.mark.parametrize(
    "override",
    [
        {"dqn.episodes": "ten"},
        {"dqn.episodes": 2.5},
        {"dqn.episodes": 0},
        {"dqn.gamma": 1.5},
        {"env.disturbance_std": -1},
        {"demos.objective": "fastest"},
        {"eqlm.dtype": "float16"},
        {"eqlm.steps_per_update": 128, "eqlm.minibatch": 80},
        {"env.thrust_max": "1,2"},
        {"eqlm.target_every": -1},
        {"eqlm.pinv_rcond": 0.0},
        {"eqlm.pinv_rcond": 1.0},
    ],
)
def test_bad_values_raise(override):
    with pytest.raises(ConfigError):
        load_config("smoke", override)


def test_overrides_from_strings_are_typed():
    cfg = load_config(
        "smoke", ["dqn.episodes=7", "dqn.seeds=3,4", "env.disturbance_std=0", "eqlm.dtype=float32"]
    )
    assert cfg.dqn.episodes == 7 and cfg.dqn.seeds == (3, 4)
    assert cfg.env.disturbance_std == 0.0 and cfg.eqlm.dtype == "float32"
    assert "dqn.episodes" in valid_keys()


def test_hash_is_stable_and_sensitive():
    a, b = load_config("smoke"), load_config("smoke")
    assert config_hash(a) == config_hash(b) and len(config_hash(a)) == 16
    c = load_config("smoke", {"dqn.episodes": 5})
    assert config_hash(c) != config_hash(a)
    assert section_hash(c, ("env", "demos")) == section_hash(a, ("env", "demos"))
    assert section_hash(c, ("dqn",)) != section_hash(a, ("dqn",))
    # how a stage runs (workers) is not part of what it computes
    assert config_hash(load_config("smoke", {"run.workers": 1})) == config_hash(a)


def _names(reqs):
    out = set()
    for r in reqs:
        name = re.split(r"[<>=!~\[ ;]", r.strip(), maxsplit=1)[0].lower().replace("_", "-")
        if name and name not in ("python", "pip"):
            out.add(name)
    return out


def test_pyproject_and_environment_yml_agree():
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = _names(py["dependencies"]) | _names(py["optional-dependencies"]["dev"])
    deps = yaml.safe_load((ROOT / "environment.yml").read_text())["dependencies"]
    conda = [d for d in deps if isinstance(d, str)]
    pip = [p for d in deps if isinstance(d, dict) for p in d.get("pip", [])]
    listed = _names([c for c in conda + pip if not c.startswith("-e")])
    missing = wanted - listed
    assert not missing, f"environment.yml lacks {sorted(missing)}"
    extra = listed - wanted
    assert not extra, f"environment.yml has packages pyproject.toml does not: {sorted(extra)}"


def test_the_smoke_presets_pair_as_the_book_and_long_presets_do():
    smoke, twin = load_config("smoke"), load_config("smoke-long")
    assert (smoke.compare_with, twin.compare_with) == ("smoke-long", "smoke")
    assert twin.dqn.episodes > smoke.dqn.episodes
    assert not set(twin.dqn.seeds) & set(smoke.dqn.seeds)  # as seeds 4-7 beside 0-3
    assert smoke.is_smoke and twin.is_smoke and not load_config("long").is_smoke
    assert smoke.gap.long_source == "smoke-long/pretrain"
    assert twin.gap.long_source == "smoke/pretrain"
    # everything else is smoke's, so the twin's book differs in its pretraining alone
    same = ("env", "demos", "eqlm", "select", "pareto", "evaluate", "study", "run")
    assert all(getattr(smoke, f) == getattr(twin, f) for f in same)


def test_fields_added_at_the_value_the_code_used_leave_the_hash_alone():
    import hashlib
    import json

    from lander.hashing import HASH_LEGACY_VALUES
    from lander.pipeline.stages import stage_hash

    book = load_config("book")
    # an independent computation of the demos hash: the section without its legacy fields
    demos = {
        k: v for k, v in book.to_dict()["demos"].items() if f"demos.{k}" not in HASH_LEGACY_VALUES
    }
    canon = json.dumps({"demos": demos}, sort_keys=True, separators=(",", ":"), default=str)
    assert section_hash(book, ("demos",)) == hashlib.sha256(canon.encode()).hexdigest()[:16]
    # every legacy value is the field's default, so the shipped stages stay current
    for key, value in HASH_LEGACY_VALUES.items():
        section, leaf = key.split(".")
        default = getattr(getattr(book, section), leaf)
        assert json.loads(json.dumps(default)) == value, key
    # a changed tracker gain or IPOPT option changes the demos stage and all after it
    for override in ({"demos.track_kp": 0.06}, {"demos.ipopt_mu_init": 1e-3}):
        changed = load_config("book", override)
        for stage in ("demos", "pretrain", "select"):
            assert stage_hash(changed, stage) != stage_hash(book, stage), (override, stage)


def test_the_shipped_demonstrations_are_current_under_the_hash_rule():
    from lander.pipeline.stages import stage_status

    st = stage_status(load_config("book"), "demos")
    assert st["current"], st["reason"]


def test_each_length_compares_with_the_other():
    """The book and long presets name each other, in the report and in the gap chapter."""
    book, long = load_config("book"), load_config("long")
    assert (book.compare_with, long.compare_with) == ("long", "book")
    assert (book.gap.long_source, long.gap.long_source) == ("long/pretrain", "book/pretrain")
    with pytest.raises(ConfigError, match="compare_with"):
        validate(replace(book, compare_with="book"))


def test_snapshots_must_lie_inside_the_run_and_change_no_hash():
    with pytest.raises(ConfigError, match="snapshots_before_end"):
        load_config("smoke", {"run.snapshots_before_end": (4,)})  # smoke runs 4 episodes
    with pytest.raises(ConfigError, match="> 0"):
        load_config("smoke", {"run.snapshots_before_end": (0,)})
    from lander.learn.dqn import seed_config_hash

    long = load_config("long")
    assert seed_config_hash(long) == seed_config_hash(
        load_config("long", {"run.snapshots_before_end": ()})
    )
