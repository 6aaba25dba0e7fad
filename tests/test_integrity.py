"""Artifacts that cannot be silently wrong, and runs that cannot collide: checksums of every
stage's files, the migration that adds them to older artifacts, the re-derived decisions of
``lander verify``, one run per stage folder, and pool workers that die with their run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lander import artifacts
from lander.cli import main
from lander.config import load_config
from lander.pipeline import stages

CHAIN = ("demos", "pretrain", "select", "pareto")


def _records(seed: int, n: int = 6) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame(
        {
            "reward": rng.normal(size=n),
            "ij_position": rng.uniform(0, 10, n),
            "ij_velocity": rng.uniform(0, 3, n),
            "k_velocity": rng.uniform(-3, 0, n),
            "end_reason": ["touchdown"] * n,
        }
    )


def _select_records(cfg) -> pd.DataFrame:
    """Records of every (agent, A seed) run a select stage of ``cfg`` makes, best agent 1."""
    runs = [(a, i) for a in cfg.dqn.seeds for i in range(cfg.select.init_seeds)]
    runs += [(1, i) for i in range(cfg.select.init_seeds, cfg.select.best_agent_seeds)]
    frames = []
    for k, (a, i) in enumerate(runs):
        df = _records(k)
        df["ij_position"] *= 0.2 if a == 1 else 1.0
        frames.append(df.assign(agent_seed=a, init_seed=i))
    return pd.concat(frames, ignore_index=True)


def _pareto_records(cfg) -> pd.DataFrame:
    frames = [
        _records(100 + k).assign(minibatch=m, steps_per_update=n)
        for k, (m, n) in enumerate(stages.pareto_pairs(cfg))
    ]
    return pd.concat(frames, ignore_index=True)


def _finish(cfg, stage: str, root: Path, write, **kw) -> dict:
    """A finished stage: its files written by ``write(folder)``, then its provenance, as a
    stage function does (without the hours of computing)."""
    job = stages.StageRun(cfg, stage, root)
    write(job.out)
    return job.finish(**kw)


def _make_chain(cfg, root: Path) -> None:
    """demos -> pretrain -> select -> pareto with small files and real provenance."""

    def demos(out):
        artifacts.save_records(out / "demonstrations.npz", _records(0, 200))
        artifacts.save_json(out / "demo_stats.json", {"kept": 4})

    def pretrain(out):
        from lander.hashing import section_hash
        from lander.learn.dqn import PRETRAIN_SECTIONS

        h = section_hash(cfg, PRETRAIN_SECTIONS)
        for s in cfg.dqn.seeds:
            artifacts.save_npz(out / f"seed_{s:03d}" / "log.npz", {"reward": np.arange(4.0)})
            artifacts.write_bytes(out / f"seed_{s:03d}" / "qnet.pt", b"weights")
            artifacts.save_json(out / f"seed_{s:03d}" / "seed.json", {"seed": s, "config_hash": h})

    def select(out):
        df = _select_records(cfg)
        artifacts.save_records(out / "episodes.npz", df)
        artifacts.save_json(out / "selection.json", stages.selection_summary(cfg, df))

    sel = {}

    def pareto(out):
        df = _pareto_records(cfg)
        mask, summary = stages.pareto_summary(cfg, df)
        artifacts.save_records(out / "episodes.npz", df.assign(pareto_optimal=mask))
        artifacts.save_json(out / "pareto.json", summary)
        sel.update(artifacts.load_json(stages.stage_path(cfg, "select", root) / "selection.json"))

    _finish(cfg, "demos", root, demos)
    _finish(cfg, "pretrain", root, pretrain)
    _finish(cfg, "select", root, select)
    job = stages.StageRun(cfg, "pareto", root)
    pareto(job.out)
    job.finish(seeds=[sel["best_agent"], sel["best_init_seed"]])


@pytest.fixture
def chain(tmp_path, monkeypatch):
    """The smoke config over a fabricated demos..pareto chain in ``tmp_path``, which is
    also the default data root (for the CLI, ``verify`` and the notebooks' setup)."""
    monkeypatch.setattr(artifacts, "DATA_ROOT", tmp_path)
    cfg = load_config("smoke")
    _make_chain(cfg, tmp_path)
    return cfg, tmp_path


def _current(cfg, root, names=CHAIN) -> dict[str, bool]:
    return {s: stages.stage_status(cfg, s, root)["current"] for s in names}


# ---------------------------------------------------------------------------------------
# checksums
# ---------------------------------------------------------------------------------------


def test_provenance_records_the_sha256_of_every_file_the_stage_wrote(chain):
    cfg, root = chain
    assert all(_current(cfg, root).values())
    prov = artifacts.load_json(stages.stage_path(cfg, "pretrain", root) / "provenance.json")
    assert sorted(prov["outputs"]) == [
        f"seed_{s:03d}/{f}" for s in cfg.dqn.seeds for f in ("log.npz", "qnet.pt", "seed.json")
    ]
    path = stages.stage_path(cfg, "pretrain", root) / "seed_000" / "log.npz"
    assert prov["outputs"]["seed_000/log.npz"] == artifacts.sha256_file(path)
    # a checkpoint is in-progress state and a lock or temporary file no output at all
    for name in ("seed_000/checkpoint.pt", ".lock", "seed_000/.log.npz.x.tmp"):
        artifacts.write_bytes(stages.stage_path(cfg, "pretrain", root) / name, b"x")
    assert stages.stage_status(cfg, "pretrain", root)["current"]


def test_a_hand_edited_json_is_modified_downstream_stale_and_refused(chain, capsys):
    cfg, root = chain
    path = stages.stage_path(cfg, "select", root) / "selection.json"
    original = path.read_bytes()
    sel = json.loads(original)
    path.write_text(json.dumps({**sel, "best_init_seed": 7}, indent=2))
    st = stages.stage_status(cfg, "select", root)
    assert not st["current"] and st["modified"] == [
        "selection.json differs from its recorded checksum"
    ]
    assert st["reason"].startswith("modified: select/selection.json differs from")
    down = stages.stage_status(cfg, "pareto", root)
    assert not down["current"] and "input 'select' is stale" in down["reason"]
    assert "selection.json" in down["reason"]
    with pytest.raises(artifacts.ArtifactError, match="selection.json"):
        stages.load_selection(cfg, root)
    from lander.book.build import notebook_setup

    with pytest.raises(artifacts.ArtifactError, match="modified: select/selection.json"):
        notebook_setup("smoke", stages=("select",))
    assert main(["status", "--preset", "smoke"]) == 0
    out = capsys.readouterr().out
    assert "select      MODIFIED" in out and "pareto      STALE" in out
    path.write_bytes(original)  # the same bytes again: current again
    assert all(_current(cfg, root).values())


def test_a_flipped_byte_inside_an_npz_or_a_missing_or_extra_file_is_modified(chain):
    cfg, root = chain
    d = stages.stage_path(cfg, "demos", root)
    npz = d / "demonstrations.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0x01
    npz.write_bytes(bytes(data))
    st = stages.stage_status(cfg, "demos", root)
    assert st["modified"] == ["demonstrations.npz differs from its recorded checksum"]
    assert _current(cfg, root) == dict.fromkeys(CHAIN, False)  # everything downstream
    data[len(data) // 2] ^= 0x01
    npz.write_bytes(bytes(data))
    (d / "demo_stats.json").unlink()
    (d / "notes.txt").write_text("hello")
    assert stages.stage_status(cfg, "demos", root)["modified"] == [
        "demo_stats.json is missing",
        "notes.txt is not among the files it wrote",
    ]


def test_rerunning_a_finished_current_pretraining_rewrites_nothing(chain):
    cfg, root = chain
    before = _files(root)
    result = stages.run_pretrain(cfg, root=root, resume=True)
    assert result["ran"] == [] and result["finished_seeds"] == list(cfg.dqn.seeds)
    after = _files(root)
    assert {k: v for k, v in after.items() if not k.endswith(".lock")} == before
    assert all(_current(cfg, root).values())  # select was not made stale


def test_an_input_file_changed_and_rerun_makes_the_stage_stale(chain):
    cfg, root = chain
    before = stages.stage_status(cfg, "pareto", root)
    assert before["current"]
    # a new run of select (same config) writes a new provenance: pareto was run from the old
    _finish(cfg, "select", root, lambda out: None)
    st = stages.stage_status(cfg, "pareto", root)
    assert not st["current"] and "changed since this stage ran" in st["reason"]


def test_an_atomic_write_keeps_the_permissions_of_the_file_it_replaces(tmp_path):
    path = tmp_path / "provenance.json"
    artifacts.save_json(path, {"a": 1})
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # as open() makes it, not 0600
    path.chmod(0o640)
    artifacts.save_json(path, {"a": 2})
    assert path.stat().st_mode & 0o777 == 0o640


# ---------------------------------------------------------------------------------------
# adding checksums to artifacts written before them
# ---------------------------------------------------------------------------------------


def _make_legacy(cfg, root, names) -> None:
    """Rewrite the stages' provenance as code before checksums wrote it: no outputs, and
    input fingerprints of the inputs' provenance as it then was."""
    for name in names:
        path = stages.stage_path(cfg, name, root) / "provenance.json"
        prov = artifacts.load_json(path)
        del prov["outputs"]
        prov["inputs"] = stages.input_fingerprints(cfg, name, root)
        artifacts.save_json(path, prov)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_checksum_migrates_older_artifacts_without_changing_their_files(chain, capsys):
    cfg, root = chain
    _make_legacy(cfg, root, CHAIN)
    st = stages.stage_status(cfg, "select", root)
    assert not st["current"] and "lander checksum --preset smoke" in st["reason"]
    before = _files(root)
    assert main(["checksum", "--preset", "smoke"]) == 0
    out = capsys.readouterr().out
    assert "checksums of its 2 files added" in out and "input fingerprints" in out
    assert all(_current(cfg, root).values())
    after = _files(root)
    changed = sorted(k for k in before if before[k] != after[k])
    assert changed == sorted(f"smoke/{s}/provenance.json" for s in CHAIN)
    for name in changed:
        old, new = json.loads(before[name]), json.loads(after[name])
        assert set(new) - set(old) == {"outputs", "migrations"}
        assert {k: v for k, v in new.items() if k not in ("outputs", "migrations", "inputs")} == {
            k: v for k, v in old.items() if k != "inputs"
        }
    # run again: nothing to do, nothing rewritten
    assert main(["checksum", "--preset", "smoke"]) == 0
    assert "has checksums: current" in capsys.readouterr().out
    assert _files(root) == after


def test_checksum_relinks_a_stage_an_older_run_finished_after_the_migration(chain):
    cfg, root = chain
    _make_legacy(cfg, root, CHAIN)
    # an older process, started before the migration, fingerprinted pretrain as it was
    old_pretrain = stages.input_fingerprints(cfg, "eqlm-init", root)
    stages.add_checksums(cfg, root)
    out = stages.stage_path(cfg, "eqlm-init", root)
    artifacts.save_npz(out / "state.npz", {"beta": np.ones(3)})
    prov = artifacts.provenance(
        stage="eqlm-init",
        preset="smoke",
        config_hash=stages.stage_hash(cfg, "eqlm-init"),
        config={},
        inputs=old_pretrain,
        started=artifacts.now_iso(),
        wall_time_s=1.0,
    )
    del prov["outputs"]
    artifacts.save_json(out / "provenance.json", prov)
    assert not stages.stage_status(cfg, "eqlm-init", root)["current"]
    done = dict(stages.add_checksums(cfg, root))
    assert "brought up to date" in done["eqlm-init"] and "its 1 file added" in done["eqlm-init"]
    assert stages.stage_status(cfg, "eqlm-init", root)["current"]


def test_checksum_leaves_modified_stale_and_unfinished_stages_alone(chain):
    cfg, root = chain
    sel = stages.stage_path(cfg, "select", root) / "selection.json"
    sel.write_text(sel.read_text().replace('"best_agent": 1', '"best_agent": 0'))
    # offline has no provenance (a run in progress): its finished task stays untouched
    task = stages.stage_path(cfg, "offline", root) / "tasks" / "a.npz"
    artifacts.write_bytes(task, b"in progress")
    before = _files(root)
    done = dict(stages.add_checksums(cfg, root))
    assert done["select"].startswith("has checksums: modified: select/selection.json")
    assert done["pareto"].startswith("stale (input 'select' is not current)")
    assert done["offline"].startswith("no provenance.json")
    assert _files(root) == before
    other = load_config("smoke", {"select.episodes": 9})
    assert dict(stages.add_checksums(other, root))["select"].startswith("stale (config hash")
    assert _files(root) == before


# ---------------------------------------------------------------------------------------
# the decisions, re-derived by verify
# ---------------------------------------------------------------------------------------


def test_verify_rederives_the_best_agent_and_a_seed_and_the_pareto_pair(chain):
    from lander.pipeline import verify

    cfg, root = chain
    ok, msg = verify.verify_selection_decision(cfg)
    assert ok, msg
    assert "best agent 1" in msg
    ok, msg = verify.verify_pareto_decision(cfg)
    assert ok, msg
    assert verify.verify_choice_used(cfg)[0]

    path = stages.stage_path(cfg, "select", root) / "selection.json"
    sel = artifacts.load_json(path)
    artifacts.save_json(path, {**sel, "best_init_seed": 7})
    ok, msg = verify.verify_selection_decision(cfg)
    assert not ok
    n = len(_select_records(cfg))
    assert f"says best A seed 7, its {n} records give {sel['best_init_seed']}" in msg
    artifacts.save_json(path, {**sel, "agent_scores": {**sel["agent_scores"], "0": 0.0}})
    ok, msg = verify.verify_selection_decision(cfg)
    assert not ok and "['agent_scores']" in msg
    artifacts.save_json(path, {**sel, "best_agent": 0})
    assert "pareto ran from agent and A seed" in verify.verify_choice_used(cfg)[1]

    path = stages.stage_path(cfg, "pareto", root) / "pareto.json"
    par = artifacts.load_json(path)
    pairs = [{"minibatch": k, "steps_per_update": n} for k, n in stages.pareto_pairs(cfg)]
    other = next(p for p in pairs if p != par["selected"])
    artifacts.save_json(path, {**par, "selected": other})
    ok, msg = verify.verify_pareto_decision(cfg)
    assert not ok and f"pareto.json says pair {other}" in msg


def test_verify_reports_a_modified_stage_as_a_failure_not_a_crash(chain, capsys, monkeypatch):
    from lander.pipeline import verify

    cfg, root = chain
    # the fabricated pretraining has no real log to re-run
    monkeypatch.setattr(verify, "verify_pretrain", lambda cfg, seed: (True, "not re-run"))
    path = stages.stage_path(cfg, "select", root) / "selection.json"
    path.write_text(path.read_text().replace('"best_init_seed": ', '"best_init_seed": 1'))
    assert verify.verify(cfg) is False
    out = capsys.readouterr().out
    assert "[FAIL] select prefixes: stage 'select' of preset 'smoke' is not current" in out
    assert "(modified: select/selection.json differs from its recorded checksum)" in out
    assert "[FAIL] select decision: selection.json says best A seed" in out


# ---------------------------------------------------------------------------------------
# task files
# ---------------------------------------------------------------------------------------


def test_task_files_carry_checksums_and_a_changed_one_is_run_again(tmp_path, monkeypatch, capsys):
    from lander.pipeline import eqlm_runs

    cfg = load_config("smoke", {"run.workers": 1})
    calls = []

    def fake_run(**run):
        calls.append(run["key"])
        return [{"episode": 0, "x": float(len(calls))}]

    monkeypatch.setattr(eqlm_runs, "eqlm_run", fake_run)
    tasks = {k: {"stage": "pareto", "key": k} for k in ("a", "b")}
    eqlm_runs.run_resumable_tasks(cfg, "pareto", tmp_path, tasks, {}, resume=False)
    d = stages.stage_path(cfg, "pareto", tmp_path) / "tasks"
    assert (d / "a.sha256").read_text().strip() == artifacts.sha256_file(d / "a.npz")
    data = bytearray((d / "a.npz").read_bytes())
    data[-30] ^= 0x01
    (d / "a.npz").write_bytes(bytes(data))
    df = eqlm_runs.run_resumable_tasks(cfg, "pareto", tmp_path, tasks, {}, resume=True)
    assert calls == ["a", "b", "a"] and list(df["x"]) == [3.0, 2.0]
    assert "a.npz has no matching checksum: running it again" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------
# one run per stage folder
# ---------------------------------------------------------------------------------------

_HOLD = """
import sys, time
from pathlib import Path
from lander import artifacts
with artifacts.run_lock(Path(sys.argv[1]), "stage select", shared=sys.argv[2] == "shared"):
    print("locked", flush=True)
    time.sleep(60)
"""


def _holder(folder: Path, shared: bool = False) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(folder), "shared" if shared else "exclusive"],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_run_of_a_stage_is_refused_at_once_and_a_dead_holder_never_blocks(tmp_path):
    cfg = load_config("smoke")
    folder = stages.stage_path(cfg, "select", tmp_path)
    proc = _holder(folder)
    try:
        t0 = time.perf_counter()
        with pytest.raises(
            artifacts.StageBusy, match=f"stage select is being run by pid {proc.pid}"
        ):
            stages.run_select(cfg, root=tmp_path)
        assert time.perf_counter() - t0 < 2.0
        assert stages.running(cfg, "select", tmp_path) == f"pid {proc.pid}"
    finally:
        proc.kill()
        proc.wait()
    assert stages.running(cfg, "select", tmp_path) is None
    # the holder died by SIGKILL without a word: the lock is free (the stage's own error now)
    with pytest.raises(artifacts.ArtifactError, match="lander run pretrain"):
        stages.run_select(cfg, root=tmp_path)
    assert not list(folder.glob("*.json"))  # the refused run wrote nothing


def test_shared_locks_overlap_and_exclude_an_exclusive_one(tmp_path):
    proc = _holder(tmp_path, shared=True)
    try:
        with artifacts.run_lock(tmp_path, "stage pretrain", shared=True):
            pass
        with pytest.raises(artifacts.StageBusy, match="is being run by pid"):
            with artifacts.run_lock(tmp_path, "stage pretrain"):
                pass
    finally:
        proc.kill()
        proc.wait()
    with artifacts.run_lock(tmp_path, "stage pretrain"):
        assert artifacts.lock_holder(tmp_path) == f"pid {os.getpid()}"
    # a reader never creates a lock file
    assert artifacts.lock_holder(tmp_path / "nothing") is None
    assert not (tmp_path / "nothing").exists()


# ---------------------------------------------------------------------------------------
# workers die with their run
# ---------------------------------------------------------------------------------------


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie waiting for its reaper has ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _gone_within(pids, seconds: float) -> list[int]:
    deadline = time.time() + seconds
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


_POOL = """
import sys
from lander.pipeline.parallel import run_tasks
from lander.testing import report_pid_and_sleep
run_tasks(report_pid_and_sleep, [dict(folder=sys.argv[1], delay=120)] * 2, workers=2)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_pool_workers_die_within_seconds_when_their_parent_is_killed(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", _POOL, str(tmp_path)])
    children = []
    try:
        deadline = time.time() + 60
        while time.time() < deadline and len(list(tmp_path.iterdir())) < 2:
            assert proc.poll() is None, "the pool ended early"
            time.sleep(0.05)
        workers = [int(p.name) for p in tmp_path.iterdir()]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        children = _children(proc.pid)  # the workers and multiprocessing's resource tracker
        assert set(workers) <= set(children)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert _gone_within(children, 5.0) == []


_RUN = [
    sys.executable,
    "-m",
    "lander",
    "run",
    "pretrain",
    "--preset",
    "smoke",
    "--resume",
    "--quiet",
    "--set",
    "dqn.hidden=8,8,8",
    "--set",
    "dqn.episodes=400",
    "--set",
    "dqn.checkpoint_every=1",
]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_two_concurrent_pretrain_runs_and_a_kill_9(tmp_path):
    """The three cases of the issue on a real ``lander run pretrain``: a second run of the
    same stage is refused at once naming the first's pid; ``kill -9`` of the first leaves
    no worker behind, no lock held and whole checkpoints to resume from."""
    from lander.testing import random_transitions

    cfg = load_config("smoke")

    def demos(out):
        random_transitions(400, 0).save(out / "demonstrations.npz")

    _finish(cfg, "demos", tmp_path, demos)
    env = {**os.environ, "LANDER_DATA": str(tmp_path), "OMP_NUM_THREADS": "1"}
    first = subprocess.Popen(_RUN, env=env, stderr=subprocess.PIPE, text=True)
    workers = []
    out = stages.stage_path(cfg, "pretrain", tmp_path)
    checkpoints = [out / f"seed_{s:03d}" / "checkpoint.pt" for s in cfg.dqn.seeds]
    try:
        deadline = time.time() + 90
        while time.time() < deadline and not all(c.exists() for c in checkpoints):
            assert first.poll() is None, first.stderr.read()
            time.sleep(0.1)
        assert all(c.exists() for c in checkpoints), "the first run wrote no checkpoints"
        second = subprocess.run(_RUN, env=env, capture_output=True, text=True, timeout=60)
        assert second.returncode == 3
        assert f"stage pretrain is being run by pid {first.pid}" in second.stderr
        workers = _children(first.pid)
        assert len([p for p in workers if _alive(p)]) >= 2
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    assert _gone_within(workers, 5.0) == []
    # the dead run holds nothing, and the checkpoints it left are whole (atomic writes)
    for c in checkpoints:
        assert artifacts.lock_holder(c.parent) is None
        assert artifacts.load_torch(c)["seed"] in cfg.dqn.seeds


def test_the_cli_names_the_holder_and_exits_3(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(artifacts, "DATA_ROOT", tmp_path)
    cfg = load_config("smoke")
    proc = _holder(stages.stage_path(cfg, "select", tmp_path))
    try:
        assert main(["run", "select", "--preset", "smoke", "--quiet"]) == 3
        assert f"stage select is being run by pid {proc.pid}" in capsys.readouterr().err
        assert main(["status", "--preset", "smoke"]) == 0
        assert f"missing  hash=-                 missing; being run by pid {proc.pid}" in (
            capsys.readouterr().out
        )
    finally:
        proc.kill()
        proc.wait()


def test_a_build_asks_each_stage_once_and_a_write_inside_forgets(chain, monkeypatch):
    """Inside status_once each stage's files are hashed once however often it is asked;
    a write through lander.artifacts forgets what is known; outside, every call looks."""
    from lander.pipeline import framework

    cfg, root = chain
    hashed = []
    real = artifacts.sha256_file
    monkeypatch.setattr(artifacts, "sha256_file", lambda p: hashed.append(p) or real(p))
    with framework.status_once():
        for _ in range(5):
            assert all(_current(cfg, root).values())
        first = len(hashed)
        assert first == len({str(p) for p in hashed})  # no file hashed twice
        # a stage writes (an output changed through lander.artifacts): known no more
        path = stages.stage_path(cfg, "select", root) / "selection.json"
        original = path.read_bytes()
        artifacts.write_bytes(path, original + b" ")
        assert not stages.stage_status(cfg, "select", root)["current"]
        artifacts.write_bytes(path, original)
        assert stages.stage_status(cfg, "select", root)["current"]
        assert len(hashed) > first
        with framework.status_once():  # nested: the same cache
            n = len(hashed)
            assert stages.stage_status(cfg, "select", root)["current"] and len(hashed) == n
    # outside: a change by any means is seen at once
    path.write_bytes(original + b" ")
    assert not stages.stage_status(cfg, "select", root)["current"]
    path.write_bytes(original)
    assert stages.stage_status(cfg, "select", root)["current"]
    assert framework._STATUS_CACHE is None
