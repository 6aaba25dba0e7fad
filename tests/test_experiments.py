"""Stage plumbing: staleness, refusal of stale inputs, and diverged EQLM episodes."""

import numpy as np
import pytest

from lander import artifacts, experiments
from lander.config import load_config


def test_run_score_treats_diverged_episodes_as_worst():
    import pandas as pd

    ok = pd.DataFrame(
        {"ij_position": [5.0, 10.0], "ij_velocity": [2.0, 0.0], "k_velocity": [-2.0, 0.0]}
    )
    assert experiments.run_score(ok) == pytest.approx(2.5)
    bad = pd.DataFrame(
        {
            "ij_position": [np.nan, np.nan, 0.0],
            "ij_velocity": [0, 0, 0.0],
            "k_velocity": [0, 0, 0.0],
        }
    )
    assert experiments.run_score(bad) == np.inf


def test_missing_input_stage_is_refused_with_the_command(tmp_path):
    cfg = load_config("smoke")
    with pytest.raises(artifacts.ArtifactError, match="lander run demos"):
        experiments.run_pretrain(cfg, root=tmp_path)
    st = experiments.stage_status(cfg, "select", root=tmp_path)
    assert st == {"stage": "select", "exists": False, "current": False, "reason": "missing"}


def test_changed_config_makes_a_stage_and_its_dependants_stale(tmp_path):
    cfg = load_config("smoke", {"demos.n_demos": 2, "demos.random_memory_size": 500})
    experiments.run_demos(cfg, root=tmp_path)
    assert experiments.stage_status(cfg, "demos", root=tmp_path)["current"]
    changed = load_config("smoke", {"demos.n_demos": 3, "demos.random_memory_size": 500})
    st = experiments.stage_status(changed, "demos", root=tmp_path)
    assert st["exists"] and not st["current"] and "config hash" in st["reason"]
    with pytest.raises(artifacts.ArtifactError, match="not current"):
        experiments.require_current(changed, "demos", root=tmp_path)
    # a stage whose config is unchanged is current only while its inputs are
    other = load_config(
        "smoke", {"demos.n_demos": 2, "demos.random_memory_size": 500, "dqn.episodes": 1}
    )
    assert experiments.stage_status(other, "demos", root=tmp_path)["current"]


def test_diverged_record_has_nan_metrics():
    rec = experiments.diverged_record("non-finite values in H")
    assert rec["end_reason"] == "diverged" and np.isnan(rec["ij_position"])


def _smoke_ready():
    cfg = load_config("smoke")
    return cfg if experiments.stage_status(cfg, "offline")["current"] else None


@pytest.mark.skipif(_smoke_ready() is None, reason="needs the smoke stages (make smoke-data)")
def test_eqlm_runs_are_deterministic_and_record_divergence(monkeypatch):
    cfg = _smoke_ready()
    s = experiments._selected(cfg, None)
    args = (
        cfg,
        "evaluate",
        experiments._qnet_path(cfg, s["agent_seed"], None),
        str(experiments.stage_path(cfg, "demos")),
        s["agent_seed"],
        s["init_seed"],
        2,
        "online",
        s["minibatch"],
        s["steps_per_update"],
    )
    first = experiments._eqlm_run(*args)
    second = experiments._eqlm_run(*args)
    assert first == second

    from lander import eqlm
    from lander.eqlm_algebra import EQLMNumericalError

    calls = {"n": 0}
    real = eqlm.run_episode

    def flaky(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 1:
            raise EQLMNumericalError("update produced non-finite beta (3 entries)")
        return real(*a, **kw)

    monkeypatch.setattr(eqlm, "run_episode", flaky)
    rows = experiments._eqlm_run(*args)
    assert rows[0]["end_reason"] == "diverged" and np.isnan(rows[0]["ij_position"])
    assert rows[1]["end_reason"] != "diverged"


def test_load_records_leaves_out_diverged_episodes_and_counts_them(monkeypatch, tmp_path):
    import pandas as pd

    df = pd.DataFrame(
        {"ij_position": [1.0, np.nan, 2.0], "end_reason": ["touchdown", "diverged", "touchdown"]}
    )
    monkeypatch.setattr(experiments, "require_current", lambda cfg, stage, root=None: tmp_path)
    monkeypatch.setattr(artifacts, "load_records", lambda path: df.copy())
    cfg = load_config("smoke")
    kept = experiments.load_records(cfg, "select")
    assert list(kept["ij_position"]) == [1.0, 2.0] and kept.attrs["n_diverged"] == 1
    assert "1 episode" in experiments.diverged_note(kept)
    every = experiments.load_records(cfg, "select", include_diverged=True)
    assert len(every) == 3
    assert experiments.diverged_note(pd.DataFrame()) == ""
