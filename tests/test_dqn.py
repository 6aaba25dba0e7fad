"""DQN pretraining: targets, schedule, target sync, minibatches, checkpoints, determinism."""

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace as replace_cfg

import numpy as np
import pytest
import torch

from lander import artifacts
from lander.config import load_config
from lander.learn.dqn import (
    dqn_update,
    epsilon_at,
    load_checkpoint,
    make_learner,
    save_checkpoint,
    seed_dir,
    snapshot_path,
    snapshot_paths,
    td_targets,
    train_seed,
)
from lander.learn.replay import ReplayBuffer, Transitions
from lander.testing import filled_learner, random_transitions, reference_dqn_update

TINY = {
    "dqn.hidden": (16, 16, 16),
    "dqn.episodes": 3,
    "dqn.checkpoint_every": 1,
    "dqn.buffer_size": 2000,
}


def _demos(n=500, seed=0):
    return random_transitions(n, seed)


def test_td_targets_terminal_and_non_terminal():
    y = td_targets(
        torch.tensor([1.0, -2.0]), torch.tensor([10.0, 10.0]), torch.tensor([0.0, 1.0]), 0.926
    )
    np.testing.assert_allclose(y.numpy(), [1.0 + 9.26, -2.0], rtol=1e-6)


def test_epsilon_schedule_linear_and_scaled():
    paper = load_config("paper").dqn
    assert epsilon_at(0, paper) == 0.6
    assert epsilon_at(2000, paper) == pytest.approx(0.3)
    assert epsilon_at(4000, paper) == 0.0 and epsilon_at(9999, paper) == 0.0
    book = load_config("book").dqn
    assert epsilon_at(500, book) == pytest.approx(0.3)  # 1000 of 2500: ratio 0.4 kept
    assert epsilon_at(1000, book) == 0.0


def test_target_network_synced_every_65_updates():
    cfg = load_config("smoke", {"dqn.hidden": (16, 16, 16), "dqn.learning_rate": 1e-2}).dqn
    learner = filled_learner(cfg)
    demos = _demos()
    w0 = learner.target.head.weight.clone()
    for i in range(1, 131):
        dqn_update(learner, demos, cfg)
        same = torch.equal(learner.target.head.weight, learner.online.head.weight)
        if i % 65 == 0:
            assert same, f"target not synced at update {i}"
            w0 = learner.target.head.weight.clone()
        else:
            assert not same and torch.equal(learner.target.head.weight, w0)


def test_minibatch_is_k_agent_plus_k_demo(monkeypatch):
    cfg = load_config("smoke", {"dqn.hidden": (16, 16, 16)}).dqn
    learner = filled_learner(cfg)
    seen = {}
    orig_agent = ReplayBuffer.sample
    orig_demo = Transitions.sample

    def spy_agent(self, n, replace=True):
        seen["agent"] = (n, replace)
        return orig_agent(self, n, replace)

    def spy_demo(self, n, rng, replace=True):
        seen["demo"] = (n, replace)
        return orig_demo(self, n, rng, replace)

    monkeypatch.setattr(ReplayBuffer, "sample", spy_agent)
    monkeypatch.setattr(Transitions, "sample", spy_demo)
    dqn_update(learner, _demos(), cfg)
    assert seen == {"agent": (100, True), "demo": (100, True)}
    dqn_update(learner, _demos(), replace_cfg(cfg, sample_replacement=False))
    assert seen == {"agent": (100, False), "demo": (100, False)}


def test_same_seed_same_run_and_resume_equals_uninterrupted(tmp_path):
    cfg = load_config("smoke", TINY)
    demos = _demos()
    full = train_seed(cfg, 0, demos, tmp_path / "a", progress=False)
    again = train_seed(cfg, 0, demos, tmp_path / "b", progress=False)
    for k in full:
        np.testing.assert_array_equal(full[k], again[k])
    train_seed(cfg, 0, demos, tmp_path / "c", stop_after=1, progress=False)
    resumed = train_seed(cfg, 0, demos, tmp_path / "c", resume=True, progress=False)
    for k in full:
        np.testing.assert_array_equal(full[k], resumed[k])
    wa = artifacts.load_torch(seed_dir(tmp_path / "a", 0) / "qnet.pt")
    wc = artifacts.load_torch(seed_dir(tmp_path / "c", 0) / "qnet.pt")
    for k in wa:
        assert torch.equal(wa[k], wc[k])
    other = train_seed(cfg, 1, demos, tmp_path / "d", progress=False)
    assert not np.array_equal(full["reward"], other["reward"])


def test_verify_reads_the_log_and_kernels_of_a_run_still_in_progress(tmp_path):
    """A checkpoint (a long run shipped mid-way) stores its run segments as JSON text:
    verify reads its log and the kernels of its first episodes from it, as from a finished
    seed's seed.json."""
    from lander.pipeline import kernels as kn
    from lander.pipeline.verify import _shipped_seed_log

    cfg = load_config("smoke", TINY)
    log = train_seed(cfg, 0, _demos(), tmp_path, stop_after=1, progress=False)
    d = seed_dir(tmp_path, 0)
    assert (d / "checkpoint.pt").exists() and not (d / "log.npz").exists()
    shipped, made_on = _shipped_seed_log(d)
    assert made_on == kn.this_machine()
    for k in log:
        np.testing.assert_array_equal(shipped[k], log[k])


def test_checkpoint_refuses_changed_config_and_corruption(tmp_path):
    cfg = load_config("smoke", TINY)
    demos = _demos()
    train_seed(cfg, 0, demos, tmp_path, stop_after=1, progress=False)
    changed = load_config("smoke", {**TINY, "dqn.gamma": 0.5})
    with pytest.raises(artifacts.ArtifactError, match="config hash"):
        train_seed(changed, 0, demos, tmp_path, resume=True, progress=False)
    with pytest.raises(artifacts.ArtifactError, match="exists"):
        train_seed(cfg, 0, demos, tmp_path, progress=False)
    ck = seed_dir(tmp_path, 0) / "checkpoint.pt"
    ck.write_bytes(ck.read_bytes()[:1000])
    with pytest.raises(artifacts.ArtifactError, match="corrupt"):
        load_checkpoint(ck, make_learner(cfg.dqn, 0), "x", 0)


_KILL_SCRIPT = """
import sys, numpy as np
from pathlib import Path
from lander.config import load_config
from lander.learn.dqn import train_seed
from lander.testing import random_transitions
cfg = load_config("smoke", {tiny!r})
demos = random_transitions(500, 0)
train_seed(cfg, 0, demos, Path(sys.argv[1]), resume=True, progress=False)
"""


def test_sigkill_then_resume_is_bitwise_identical(tmp_path):
    tiny = {**TINY, "dqn.episodes": 6}
    cfg = load_config("smoke", tiny)
    ref = train_seed(cfg, 0, _demos(), tmp_path / "ref", progress=False)
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT.format(tiny=tiny))
    out = tmp_path / "killed"
    ck = seed_dir(out, 0) / "checkpoint.pt"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, str(script), str(out)], env=env)
    deadline = time.time() + 120
    while not ck.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert ck.exists()
    subprocess.run([sys.executable, str(script), str(out)], env=env, check=True)
    log = artifacts.load_npz(seed_dir(out, 0) / "log.npz")
    for k in ref:
        np.testing.assert_array_equal(ref[k], log[k])
    wa = artifacts.load_torch(seed_dir(tmp_path / "ref", 0) / "qnet.pt")
    wb = artifacts.load_torch(seed_dir(out, 0) / "qnet.pt")
    for k in wa:
        assert torch.equal(wa[k], wb[k])


def test_hand_written_backward_equals_autograd():
    from lander.learn.qnet import QNetwork, squared_td_loss_backward

    net = QNetwork(generator=torch.Generator().manual_seed(3))
    g = torch.Generator().manual_seed(4)
    obs = torch.randn(64, 7, generator=g)
    action = torch.randint(0, 147, (64,), generator=g)
    action[:8] = 5  # repeated actions accumulate into the same head row
    y = torch.randn(64, generator=g)
    q = net(obs).gather(1, action[:, None]).squeeze(1)
    loss = torch.mean((y - q) ** 2)
    net.zero_grad()
    loss.backward()
    expected = [p.grad.clone() for p in net.parameters()]
    manual = squared_td_loss_backward(net, obs, action, y)
    assert float(manual) == pytest.approx(float(loss.detach()), rel=1e-6)
    for e, p in zip(expected, net.parameters(), strict=True):
        torch.testing.assert_close(p.grad, e, rtol=1e-5, atol=1e-7)


def test_margin_loss_option_runs_through_autograd():
    cfg = load_config("smoke", {"dqn.hidden": (16, 16, 16), "dqn.margin_loss": 1.0}).dqn
    learner = filled_learner(cfg)
    before = learner.online.head.weight.clone()
    loss = dqn_update(learner, _demos(), cfg)
    assert np.isfinite(loss) and not torch.equal(before, learner.online.head.weight)


@pytest.mark.parametrize("n_added", [0, 1, 37, 130])
def test_packed_replay_memory_restores_bit_for_bit(n_added):

    rng = np.random.default_rng(5)
    buf = ReplayBuffer(100, np.random.default_rng(0))  # 130 added: the ring wraps
    obs = rng.normal(size=7).astype(np.float32)
    for t in range(n_added):
        nxt = rng.normal(size=7).astype(np.float32)
        terminal = t % 9 == 8
        buf.add(obs, int(rng.integers(0, 147)), float(rng.normal()), nxt, terminal)
        obs = rng.normal(size=7).astype(np.float32) if terminal else nxt
    packed = buf.packed_state()
    back = ReplayBuffer(100, np.random.default_rng(0))
    back.load_packed_state(packed)
    a, b = buf.state_dict(), back.state_dict()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_packed_replay_memory_is_about_half_the_raw_size():
    from lander.learn.replay import ReplayBuffer

    rng = np.random.default_rng(6)
    buf = ReplayBuffer(5000, np.random.default_rng(0))
    obs = rng.normal(size=7).astype(np.float32)
    for t in range(6000):  # episodes of 300 steps, the ring wraps once
        nxt = rng.normal(size=7).astype(np.float32)
        buf.add(obs, int(rng.integers(0, 147)), float(rng.normal()), nxt, t % 300 == 299)
        obs = rng.normal(size=7).astype(np.float32) if t % 300 == 299 else nxt
    raw = sum(v.nbytes for v in buf.state_dict().values() if isinstance(v, np.ndarray))
    assert len(buf.packed_state()) < 0.55 * raw


def test_a_corrupt_packed_memory_is_refused(tmp_path):
    cfg = load_config("smoke", TINY)
    learner = filled_learner(cfg.dqn)
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, learner, {"reward": [1.0]}, 1, "h", 0)
    ck = artifacts.load_torch(path)
    ck["memory_packed"] = ck["memory_packed"][:50].clone()
    torch.save(ck, path)
    with pytest.raises(artifacts.ArtifactError, match="corrupt replay memory"):
        load_checkpoint(path, filled_learner(cfg.dqn), "h", 0)


# ---------------------------------------------------------------------------------------
# The fast update (#19) against the plain formulation it replaced, bit for bit
# ---------------------------------------------------------------------------------------


def _state_bytes(learner) -> list[bytes]:
    out = [t.numpy().tobytes() for t in learner.online.state_dict().values()]
    out += [t.numpy().tobytes() for t in learner.target.state_dict().values()]
    for st in learner.optimizer.state_dict()["state"].values():
        out += [st["square_avg"].numpy().tobytes(), st["step"].numpy().tobytes()]
    return out


@pytest.mark.parametrize("hidden", [(16, 16, 16), (300, 200, 300)])
def test_fast_update_equals_the_plain_formulation_bit_for_bit(hidden):
    cfg = load_config("smoke", {"dqn.hidden": hidden, "dqn.target_sync": 7}).dqn
    fast, plain = filled_learner(cfg), filled_learner(cfg)
    demos = _demos()
    for _ in range(16):  # two target copies; the optimizer's lazy state on the first
        assert dqn_update(fast, demos, cfg) == reference_dqn_update(plain, demos, cfg)
    assert _state_bytes(fast) == _state_bytes(plain)


def test_fast_forward_passes_equal_the_modules():
    from lander.learn.qnet import QNetwork, body_activations, greedy_actions, max_q

    net = QNetwork(generator=torch.Generator().manual_seed(8))
    obs = torch.randn(50, 7, generator=torch.Generator().manual_seed(9))
    with torch.no_grad():
        assert torch.equal(body_activations(net, obs)[-1], net.body(obs))
        assert torch.equal(max_q(net, obs), net(obs).max(dim=1).values)
        assert torch.equal(greedy_actions(net, obs), net(obs).argmax(dim=1))


def test_rmsprop_step_refuses_what_it_does_not_implement():
    from lander.learn.dqn import rmsprop_step

    p = torch.nn.Parameter(torch.ones(3))
    p.grad = torch.ones(3)
    with pytest.raises(ValueError, match="plain RMSprop"):
        rmsprop_step(torch.optim.RMSprop([p], lr=1e-3, momentum=0.9))


def test_checkpoint_of_the_code_before_19_resumes_to_the_same_end(tmp_path):
    """A checkpoint written by the pre-#19 code (tests/fixtures/make_resume_fixture.py),
    resumed by today's, ends bitwise where the old code's uninterrupted run ended."""
    import json
    import shutil
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
    try:
        import make_resume_fixture as fx
    finally:
        sys.path.pop(0)
    expected = json.loads((fx.HERE / "expected.json").read_text())
    cfg = load_config("smoke", fx.OVERRIDES)
    sd = seed_dir(tmp_path, fx.SEED)
    sd.mkdir(parents=True)
    shutil.copy(fx.HERE / "checkpoint.pt", sd / "checkpoint.pt")
    log = train_seed(cfg, fx.SEED, fx.demonstrations(), tmp_path, resume=True, progress=False)
    weights = artifacts.load_torch(sd / "qnet.pt")
    assert int(log["steps"].sum()) == expected["steps"]
    assert fx.result_digest(log, weights) == expected["digest"]


# ---------------------------------------------------------------------------------------
# A seed's files depend on what shapes it, not on the seeds beside it (#18)
# ---------------------------------------------------------------------------------------


def test_seed_hash_ignores_the_list_of_seeds_only():
    from lander.learn.dqn import seed_config_hash

    long = load_config("long")
    assert seed_config_hash(long) == seed_config_hash(load_config("long", {"dqn.seeds": (4, 5)}))
    assert seed_config_hash(long) != seed_config_hash(load_config("long", {"dqn.episodes": 9_000}))
    assert seed_config_hash(long) != seed_config_hash(load_config("long", {"env.dt": 0.1}))


def test_the_shipped_long_checkpoints_resume_under_the_long_preset():
    """Seeds 4-5 began as the book preset's extra seeds; their checkpoints (or finished
    seeds) carry the long preset's per-seed hash, so resuming them is training them."""
    from lander.learn.dqn import legacy_seed_hash, seed_config_hash
    from lander.pipeline import stages

    cfg = load_config("long")
    out = stages.stage_path(cfg, "pretrain")
    shipped = [seed_dir(out, s) for s in cfg.dqn.seeds if seed_dir(out, s).exists()]
    assert shipped, "data/long/pretrain holds none of the long preset's seeds"
    hashes = (seed_config_hash(cfg), legacy_seed_hash(cfg))
    for d in shipped:
        if (d / "seed.json").exists():
            assert artifacts.load_json(d / "seed.json")["config_hash"] in hashes
        elif (d / "checkpoint.pt").exists():
            assert artifacts.load_torch(d / "checkpoint.pt")["config_hash"] in hashes


def test_an_adopted_checkpoint_resumes_to_the_uninterrupted_run(tmp_path):
    from lander.learn.dqn import adopt_checkpoint, legacy_seed_hash, seed_config_hash

    src_cfg = load_config("smoke", {**TINY, "dqn.seeds": (0, 1)})
    cfg = load_config("smoke", {**TINY, "dqn.seeds": (0, 1, 2)})
    demos = _demos()
    train_seed(src_cfg, 1, demos, tmp_path / "a", stop_after=2, progress=False)
    src = seed_dir(tmp_path / "a", 1) / "checkpoint.pt"
    # written as before #18: the whole-list hash
    ck = artifacts.load_torch(src)
    ck["config_hash"] = legacy_seed_hash(src_cfg)
    artifacts.save_torch(src, ck)
    dst = seed_dir(tmp_path / "b", 1) / "checkpoint.pt"
    adopt_checkpoint(src, src_cfg, dst, cfg, 1)
    assert not src.exists()
    assert artifacts.load_torch(dst)["config_hash"] == seed_config_hash(cfg)
    resumed = train_seed(cfg, 1, demos, tmp_path / "b", resume=True, progress=False)
    whole = train_seed(cfg, 1, demos, tmp_path / "c", progress=False)
    for k in whole:
        np.testing.assert_array_equal(resumed[k], whole[k])


def test_adoption_refuses_other_settings_a_wrong_seed_and_overwriting(tmp_path):
    from lander.learn.dqn import adopt_checkpoint

    src_cfg = load_config("smoke", TINY)
    train_seed(src_cfg, 0, _demos(), tmp_path / "a", stop_after=1, progress=False)
    src = seed_dir(tmp_path / "a", 0) / "checkpoint.pt"
    dst = tmp_path / "b" / "checkpoint.pt"
    other = load_config("smoke", {**TINY, "dqn.learning_rate": 1e-4})
    with pytest.raises(artifacts.ArtifactError, match="train a seed differently"):
        adopt_checkpoint(src, src_cfg, dst, other, 0)
    with pytest.raises(artifacts.ArtifactError, match="is not seed 1's checkpoint"):
        adopt_checkpoint(src, src_cfg, dst, src_cfg, 1)
    dst.parent.mkdir()
    dst.write_bytes(b"x")
    with pytest.raises(artifacts.ArtifactError, match="refusing to overwrite"):
        adopt_checkpoint(src, src_cfg, dst, src_cfg, 0)
    assert src.exists()


def test_snapshots_copy_the_online_network_and_change_nothing_else(tmp_path):
    """A snapshot ``k`` episodes before the end holds the online weights the checkpoint of
    that episode holds; a run that keeps snapshots ends bitwise equal to one that does not,
    and a resumed run writes the same snapshot again."""
    demos = _demos()
    plain = load_config("smoke", {**TINY, "run.snapshots_before_end": ()})
    kept = load_config("smoke", {**TINY, "run.snapshots_before_end": (1,)})
    a = train_seed(plain, 0, demos, tmp_path / "a", progress=False)
    b = train_seed(kept, 0, demos, tmp_path / "b", progress=False)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    qa = artifacts.load_torch(seed_dir(tmp_path / "a", 0) / "qnet.pt")
    qb = artifacts.load_torch(seed_dir(tmp_path / "b", 0) / "qnet.pt")
    assert all(torch.equal(qa[k], qb[k]) for k in qa)
    assert not snapshot_paths(seed_dir(tmp_path / "a", 0))
    shots = snapshot_paths(seed_dir(tmp_path / "b", 0))
    assert list(shots) == [2]
    snap = artifacts.load_torch(shots[2])
    # the same run stopped after 2 episodes: its checkpoint's online network is the snapshot
    train_seed(kept, 0, demos, tmp_path / "c", stop_after=2, progress=False)
    ck = artifacts.load_torch(seed_dir(tmp_path / "c", 0) / "checkpoint.pt")
    assert all(torch.equal(snap[k], ck["online"][k]) for k in snap)
    before = shots[2].read_bytes()
    train_seed(kept, 0, demos, tmp_path / "c", resume=True, progress=False)
    assert snapshot_path(seed_dir(tmp_path / "c", 0), 2).read_bytes() == before


def test_each_piece_of_a_resumed_run_records_where_it_ran(tmp_path):
    demos = _demos()
    cfg = load_config("smoke", TINY)
    train_seed(cfg, 0, demos, tmp_path, stop_after=2, progress=False)
    train_seed(cfg, 0, demos, tmp_path, resume=True, progress=False)
    segments = artifacts.load_json(seed_dir(tmp_path, 0) / "seed.json")["segments"]
    assert [(g["from_episode"], g["to_episode"]) for g in segments] == [(0, 2), (2, 3)]
    assert all(g["hardware"]["cpu"] is not None and "torch" in g["versions"] for g in segments)
    # a checkpoint written before segments were recorded says so for its episodes
    ck_path = seed_dir(tmp_path / "old", 0) / "checkpoint.pt"
    train_seed(cfg, 0, demos, tmp_path / "old", stop_after=1, progress=False)
    ck = artifacts.load_torch(ck_path)
    del ck["segments"]
    artifacts.save_torch(ck_path, ck)
    train_seed(cfg, 0, demos, tmp_path / "old", resume=True, progress=False)
    old = artifacts.load_json(seed_dir(tmp_path / "old", 0) / "seed.json")["segments"]
    assert old[0] == {"from_episode": 0, "to_episode": 1, "recorded": False}
    assert (old[1]["from_episode"], old[1]["to_episode"]) == (1, 3)


def test_the_provenance_chapter_lists_the_pieces_of_each_seed(tmp_path, monkeypatch):
    from lander.book.report.provenance import pretrain_segments_table
    from lander.pipeline import stages

    monkeypatch.setattr(artifacts, "DATA_ROOT", tmp_path)
    cfg = load_config("smoke", {**TINY, "dqn.seeds": (0,)})
    out = stages.stage_path(cfg, "pretrain")
    demos = _demos()
    train_seed(cfg, 0, demos, out, stop_after=2, progress=False)
    train_seed(cfg, 0, demos, out, resume=True, progress=False)
    table = pretrain_segments_table(cfg)
    assert list(table.index) == [(0, "0 to 2"), (0, "2 to 3")]
    assert (table["CPU"] != "not recorded").all()
    # a seed from before the pieces were recorded (the book preset's): one row that says so
    meta = artifacts.load_json(seed_dir(out, 0) / "seed.json")
    del meta["segments"]
    artifacts.save_json(seed_dir(out, 0) / "seed.json", meta)
    assert pretrain_segments_table(cfg)["CPU"].tolist() == ["not recorded"]


def test_summed_loss_is_n_times_the_mean_through_autograd():
    """QLearn's tf.reduce_sum (dqn.loss_reduction='sum') against autograd on the plain sum."""
    from lander.learn.qnet import QNetwork, squared_td_loss_backward

    gen = torch.Generator().manual_seed(3)
    net = QNetwork((16, 16, 16), generator=gen)
    obs = torch.randn(40, 7, generator=gen)
    action = torch.randint(0, 147, (40,), generator=gen)
    y = torch.randn(40, generator=gen)
    loss = squared_td_loss_backward(net, obs, action, y, "sum")
    fast = [p.grad.clone() for p in net.parameters()]
    net.zero_grad(set_to_none=True)
    ref = torch.sum((net(obs).gather(1, action[:, None]).squeeze(1) - y) ** 2)
    ref.backward()
    torch.testing.assert_close(loss, ref.detach(), rtol=1e-5, atol=0)
    for f, p in zip(fast, net.parameters(), strict=True):
        torch.testing.assert_close(f, p.grad, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="reduction"):
        squared_td_loss_backward(net, obs, action, y, "median")


def test_clip_gradients_is_tf_clip_by_norm_per_variable():
    """Each tensor's gradient scaled to norm c when above it (c / max(||g||, c)), each
    on its own (not the global norm); below c untouched, bit for bit."""
    from lander.learn.dqn import clip_gradients
    from lander.learn.qnet import QNetwork

    gen = torch.Generator().manual_seed(5)
    net = QNetwork((16, 16, 16), generator=gen)
    grads = []
    for i, p in enumerate(net.parameters()):
        p.grad = torch.randn(p.shape, generator=gen) * (10.0 if i % 2 == 0 else 1e-3)
        grads.append(p.grad.clone())
    clip_gradients(net, 1.0)
    for g0, p in zip(grads, net.parameters(), strict=True):
        norm = float(torch.linalg.vector_norm(g0.double()))
        if norm > 1.0:
            expect = g0.double() * (1.0 / max(norm, 1.0))
            torch.testing.assert_close(p.grad.double(), expect, rtol=1e-6, atol=1e-9)
            assert abs(float(torch.linalg.vector_norm(p.grad.double())) - 1.0) < 1e-5
        else:
            assert torch.equal(p.grad, g0)


def test_clipped_summed_update_matches_autograd_and_clip_grad_norm():
    """dqn_update with QLearn's summed loss and clip against an independent step: autograd on
    the summed loss, torch's clip_grad_norm_ applied to each tensor alone, then RMSprop."""
    cfg = replace_cfg(
        load_config("smoke", {"dqn.hidden": (16, 16, 16)}).dqn,
        loss_reduction="sum",
        clip_norm=1.0,
    )
    fast, ref = filled_learner(cfg), filled_learner(cfg)
    demos = _demos()
    dqn_update(fast, demos, cfg)
    agent = ref.memory.sample(cfg.batch_agent)
    demo = demos.sample(cfg.batch_demo, ref.demo_rng)
    cat = lambda a, b: torch.from_numpy(np.concatenate([a, b]))  # noqa: E731
    obs, action = cat(agent.obs, demo.obs), cat(agent.action, demo.action)
    with torch.no_grad():
        nxt = ref.target(cat(agent.next_obs, demo.next_obs)).max(dim=1).values
        y = td_targets(
            cat(agent.reward, demo.reward), nxt, cat(agent.terminal, demo.terminal), cfg.gamma
        )
    ref.optimizer.zero_grad(set_to_none=True)
    torch.sum((ref.online(obs).gather(1, action[:, None]).squeeze(1) - y) ** 2).backward()
    norms = [float(torch.linalg.vector_norm(p.grad)) for p in ref.online.parameters()]
    assert max(norms) > 1.0  # the clip acts on this minibatch
    for p in ref.online.parameters():
        torch.nn.utils.clip_grad_norm_([p], 1.0)
    ref.optimizer.step()
    for a, b in zip(fast.online.parameters(), ref.online.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


def test_sampling_without_replacement_draws_distinct_and_with_replacement_is_unchanged():
    from lander.learn.replay import draw_indices

    idx = draw_indices(300, 200, np.random.default_rng(0), replace=False)
    assert len(set(idx.tolist())) == 200 and idx.min() >= 0 and idx.max() < 300
    # with replacement: exactly the draw every shipped run made
    np.testing.assert_array_equal(
        draw_indices(300, 200, np.random.default_rng(1), replace=True),
        np.random.default_rng(1).integers(0, 300, size=200),
    )
    with pytest.raises(ValueError, match="distinct"):
        draw_indices(10, 11, np.random.default_rng(0), replace=False)
