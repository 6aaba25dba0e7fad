"""Stage plumbing: staleness, refusal of stale inputs, and diverged EQLM episodes."""

import dataclasses

import numpy as np
import pytest

from lander import artifacts
from lander.config import load_config
from lander.pipeline import stages


def test_run_score_treats_diverged_episodes_as_worst():
    import pandas as pd

    ok = pd.DataFrame(
        {"ij_position": [5.0, 10.0], "ij_velocity": [2.0, 0.0], "k_velocity": [-2.0, 0.0]}
    )
    assert stages.run_score(ok) == pytest.approx(2.5)
    bad = pd.DataFrame(
        {
            "ij_position": [np.nan, np.nan, 0.0],
            "ij_velocity": [0, 0, 0.0],
            "k_velocity": [0, 0, 0.0],
        }
    )
    assert stages.run_score(bad) == np.inf


def test_missing_input_stage_is_refused_with_the_command(tmp_path):
    cfg = load_config("smoke")
    with pytest.raises(artifacts.ArtifactError, match="lander run demos"):
        stages.run_pretrain(cfg, root=tmp_path)
    st = stages.stage_status(cfg, "select", root=tmp_path)
    assert st == {"stage": "select", "exists": False, "current": False, "reason": "missing"}


def test_changed_config_makes_a_stage_and_its_dependants_stale(tmp_path):
    cfg = load_config("smoke", {"demos.n_demos": 2, "demos.random_memory_size": 500})
    stages.run_demos(cfg, root=tmp_path)
    assert stages.stage_status(cfg, "demos", root=tmp_path)["current"]
    changed = load_config("smoke", {"demos.n_demos": 3, "demos.random_memory_size": 500})
    st = stages.stage_status(changed, "demos", root=tmp_path)
    assert st["exists"] and not st["current"] and "config hash" in st["reason"]
    with pytest.raises(artifacts.ArtifactError, match="not current"):
        stages.require_current(changed, "demos", root=tmp_path)
    # a stage whose config is unchanged is current only while its inputs are
    other = load_config(
        "smoke",
        {
            "demos.n_demos": 2,
            "demos.random_memory_size": 500,
            "dqn.episodes": 1,
            "run.snapshots_before_end": (),  # none can lie before the end of one episode
        },
    )
    assert stages.stage_status(other, "demos", root=tmp_path)["current"]


def test_diverged_record_has_nan_metrics():
    rec = stages.diverged_record("non-finite values in H")
    assert rec["end_reason"] == "diverged" and np.isnan(rec["ij_position"])


def _smoke_ready():
    cfg = load_config("smoke")
    return cfg if stages.stage_status(cfg, "offline")["current"] else None


@pytest.mark.usefixtures("smoke_data")
def test_eqlm_runs_are_deterministic_and_record_divergence(monkeypatch):
    cfg = _smoke_ready()
    s = stages.selected_run(cfg, None)
    args = (
        cfg,
        "evaluate",
        stages.pretrained_qnet_path(cfg, s["agent_seed"], None),
        str(stages.stage_path(cfg, "demos")),
    )
    kw = dict(
        agent_seed=s["agent_seed"],
        init_seed=s["init_seed"],
        episodes=2,
        mode="online",
        minibatch=s["minibatch"],
        steps_per_update=s["steps_per_update"],
    )
    first = stages.eqlm_run(*args, **kw)
    second = stages.eqlm_run(*args, **kw)
    assert first == second

    from lander.learn.eqlm import agent as eqlm
    from lander.learn.eqlm.algebra import EQLMNumericalError

    calls = {"n": 0}
    real = eqlm.run_episode

    def flaky(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 1:
            raise EQLMNumericalError("update produced non-finite beta (3 entries)")
        return real(*a, **kw)

    monkeypatch.setattr(eqlm, "run_episode", flaky)
    rows = stages.eqlm_run(*args, **kw)
    assert rows[0]["end_reason"] == "diverged" and np.isnan(rows[0]["ij_position"])
    assert rows[1]["end_reason"] != "diverged"


def test_load_records_leaves_out_diverged_episodes_and_counts_them(monkeypatch, tmp_path):
    import pandas as pd

    df = pd.DataFrame(
        {"ij_position": [1.0, np.nan, 2.0], "end_reason": ["touchdown", "diverged", "touchdown"]}
    )
    from lander.pipeline import eqlm_runs

    monkeypatch.setattr(eqlm_runs, "require_current", lambda cfg, stage, root=None: tmp_path)
    monkeypatch.setattr(artifacts, "load_records", lambda path: df.copy())
    cfg = load_config("smoke")
    kept = stages.load_records(cfg, "select")
    assert list(kept["ij_position"]) == [1.0, 2.0] and kept.attrs["n_diverged"] == 1
    assert "1 episode" in stages.diverged_note(kept)
    every = stages.load_records(cfg, "select", include_diverged=True)
    assert len(every) == 3
    assert stages.diverged_note(pd.DataFrame()) == ""


def _pareto_frame(rows):
    import pandas as pd

    return pd.DataFrame(
        rows, columns=["minibatch", "steps_per_update", "ij_position", "ij_velocity", "k_velocity"]
    )


def test_the_strictly_most_frequent_pair_wins_whatever_its_medians():
    import pandas as pd

    df = _pareto_frame([(80, 16, 50.0, 5.0, 5.0), (80, 4, 1.0, 0.1, 0.1)])
    freq = pd.Series([3, 2], index=pd.Index([(80, 16), (80, 4)], dtype=object), name="count")
    tied, chosen = stages.choose_pair(df, freq, default=(40, 2))
    assert tied == [(80, 16)] and chosen == (80, 16)


def test_a_tie_is_broken_among_all_tied_pairs_by_their_medians():
    import pandas as pd

    df = _pareto_frame(
        [(80, 4, 10.0, 1.0, 1.0), (160, 16, 8.0, 1.0, 1.0), (40, 2, 2.0, 0.5, 0.5)]
        + [(200, 8, 0.0, 0.0, 0.0)]
    )
    labels = [(80, 4), (160, 16), (40, 2), (200, 8)]
    freq = pd.Series([4, 4, 4, 1], index=pd.Index(labels, dtype=object), name="count")
    tied, chosen = stages.choose_pair(df, freq, default=(40, 2))
    # the third tied pair has the lowest medians; the less frequent (200, 8) is not considered
    assert tied == [(80, 4), (160, 16), (40, 2)] and chosen == (40, 2)


def test_no_front_falls_back_to_the_first_pair():
    import pandas as pd

    freq = pd.Series([], dtype=int, name="count")
    tied, chosen = stages.choose_pair(_pareto_frame([]), freq, default=(40, 2))
    assert tied == [(40, 2)] and chosen == (40, 2)


_SELECT_SCRIPT = """
import sys
from pathlib import Path
from lander.pipeline import stages
from lander.config import load_config
cfg = load_config("smoke", {overrides!r})
stages.run_select(cfg, root=Path(sys.argv[1]), resume=True)
"""


def _smoke_inputs_copy(dest):
    import shutil

    for stage in ("demos", "pretrain"):
        shutil.copytree(stages.stage_path(load_config("smoke"), stage), dest / "smoke" / stage)


@pytest.mark.usefixtures("smoke_data")
def test_select_killed_mid_stage_resumes_to_identical_records(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    overrides = {"select.episodes": 3, "run.workers": 1}
    cfg = load_config("smoke", overrides)
    ref_root, root = tmp_path / "ref", tmp_path / "killed"
    _smoke_inputs_copy(ref_root)
    _smoke_inputs_copy(root)
    stages.run_select(cfg, root=ref_root)
    script = tmp_path / "run.py"
    script.write_text(_SELECT_SCRIPT.format(overrides=overrides))
    tasks = stages.stage_path(cfg, "select", root) / "tasks"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, str(script), str(root)], env=env)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if tasks.exists() and len(list(tasks.glob("agent*.npz"))) >= 2:
            break
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in tasks.glob("agent*.npz"))
    total = len(cfg.dqn.seeds) * cfg.select.init_seeds + cfg.select.best_agent_seeds
    total -= cfg.select.init_seeds
    assert 2 <= len(done) < total, f"the kill did not land mid-stage: {done}"
    subprocess.run([sys.executable, str(script), str(root)], env=env, check=True)
    a = artifacts.load_records(stages.stage_path(cfg, "select", ref_root) / "episodes.npz")
    b = artifacts.load_records(stages.stage_path(cfg, "select", root) / "episodes.npz")
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    for c in a.columns:
        np.testing.assert_array_equal(a[c].to_numpy(), b[c].to_numpy())
    sel = lambda r: artifacts.load_json(stages.stage_path(cfg, "select", r) / "selection.json")  # noqa: E731
    assert sel(ref_root) == sel(root)
    assert not tasks.exists()  # the finished stage keeps only its records


def test_a_changed_config_discards_the_finished_tasks(tmp_path, monkeypatch):
    cfg = load_config("smoke")
    calls = []
    monkeypatch.setattr(
        "lander.pipeline.parallel.run_tasks", lambda fn, todo, **kw: calls.append(len(todo)) or []
    )
    d = stages.stage_path(cfg, "pareto", tmp_path) / "tasks"
    d.mkdir(parents=True)
    artifacts.save_json(d / "manifest.json", {"config_hash": "old", "inputs": {}})
    import pandas as pd

    artifacts.save_records(d / "k080_n004.npz", pd.DataFrame({"x": [1.0]}))
    with pytest.raises(artifacts.ArtifactError):  # the task was not re-run by the fake pool
        stages.run_resumable_tasks(cfg, "pareto", tmp_path, {"k080_n004": {}}, {}, True)
    assert calls == [1] and not (d / "k080_n004.npz").exists()


@pytest.mark.usefixtures("smoke_data")
def test_verify_catches_a_changed_shipped_record(monkeypatch):
    from lander.pipeline import verify

    cfg = _smoke_ready()
    ok, msg = verify.verify_pareto(cfg)
    assert ok, msg
    real = stages.load_records

    def tampered(cfg_, stage, root=None, include_diverged=False):
        df = real(cfg_, stage, root, include_diverged)
        if stage == "pareto":
            df.loc[df.index[0], "fuel_used"] += 1e-9
        return df

    monkeypatch.setattr(stages, "load_records", tampered)
    ok, msg = verify.verify_pareto(cfg)
    assert not ok and "fuel_used" in msg


@pytest.mark.usefixtures("smoke_data")
def test_the_two_lengths_are_read_from_the_compared_preset_either_way_round():
    smoke, twin = load_config("smoke"), load_config("smoke-long")
    short, long = stages.logs_at_two_lengths(smoke), stages.logs_at_two_lengths(twin)
    for two in (short, long):
        assert (two["short_preset"], two["long_preset"]) == ("smoke", "smoke-long")
        assert sorted(two["short"]) == list(smoke.dqn.seeds)
        assert sorted(two["long"]) == list(twin.dqn.seeds)
        assert two["long_dir"] == stages.stage_path(twin, "pretrain")
        assert all(len(log["reward"]) == twin.dqn.episodes for log in two["long"].values())
        assert not any(log["partial"] for log in two["long"].values())
    alone = stages.logs_at_two_lengths(dataclasses.replace(smoke, compare_with=""))
    assert alone["long"] == {} and alone["long_preset"] is None


def test_seeds_of_the_eqlm_runs_are_keyword_only():
    import inspect

    for fn in (stages.make_agent, stages.eqlm_run):
        params = inspect.signature(fn).parameters
        assert params["agent_seed"].kind is inspect.Parameter.KEYWORD_ONLY
        assert params["init_seed"].kind is inspect.Parameter.KEYWORD_ONLY
