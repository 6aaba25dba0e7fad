"""The EQLM agent: minibatch composition, modes, initialisation and the feature cache."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import lander  # noqa: F401
from lander.config import NUMPY_PINV_RCOND, TF_FLOAT32_PINV_RCOND, EnvConfig, EQLMConfig
from lander.learn.eqlm import algebra as alg
from lander.learn.eqlm.agent import EQLMAgent, run_episode
from lander.learn.qnet import QNetwork
from lander.testing import random_transitions


def _agent(cache=True, seed=0, **kw):
    net = QNetwork(generator=torch.Generator().manual_seed(0))
    cfg = EQLMConfig(k0_demo=300, k0_random=300, **kw)
    return EQLMAgent(
        net,
        random_transitions(400, 1),
        random_transitions(500, 2),
        cfg,
        np.random.default_rng(seed),
        cache_features=cache,
    )


def test_initialisation_satisfies_equation_9():
    agent = _agent(pinv_rcond=NUMPY_PINV_RCOND)  # every singular value kept
    agent.initialise()
    assert agent.A.shape == (300, 300)
    # recompute H, T with the same draws and check A (H^T T) = beta0 (full column rank)
    rng = np.random.default_rng(0)
    di = rng.integers(0, 400, size=300)
    ri = rng.integers(0, 500, size=300)
    h = np.concatenate([agent._demo_h[di], agent._rand_h[ri]])
    hn = np.concatenate([agent._demo_hn[di], agent._rand_hn[ri]])
    a = np.concatenate([agent.demo.action[di], agent.random.action[ri]])
    r = np.concatenate([agent.demo.reward[di], agent.random.reward[ri]]).astype(float)
    t = np.concatenate([agent.demo.terminal[di], agent.random.terminal[ri]])
    T = alg.q_targets(h @ agent.beta, a, r, (hn @ agent.beta).max(1), t, 0.9)
    np.testing.assert_allclose(agent.A @ (h.T @ T), agent.beta, atol=1e-8)


def test_update_every_n_step_with_k_minus_n_step_split_equally(monkeypatch):
    agent = _agent(minibatch=80, steps_per_update=4)
    agent.initialise()
    seen = []
    orig = agent.sample_memories

    def spy(n_demo, n_random):
        seen.append((n_demo, n_random))
        return orig(n_demo, n_random)

    monkeypatch.setattr(agent, "sample_memories", spy)
    captured = {}
    orig_update = alg.update

    def spy_update(A, beta, H, T, **kw):
        captured["H"] = H
        return orig_update(A, beta, H, T, **kw)

    monkeypatch.setattr(alg, "update", spy_update)
    h = agent.features(np.zeros((1, 7)))[0]
    ran = [agent.observe(h + i, 3, -0.1, h, False) for i in range(8)]
    assert ran == [False, False, False, True] * 2
    assert seen == [(38, 38), (38, 38)]
    assert captured["H"].shape == (80, 300)
    np.testing.assert_array_equal(captured["H"][:4], np.stack([h + i for i in range(4, 8)]))


def test_cached_and_recomputed_features_give_the_same_updates():
    a1, a2 = _agent(cache=True), _agent(cache=False)
    a1.initialise()
    a2.initialise()
    np.testing.assert_allclose(a1.A, a2.A, atol=1e-10)
    h = a1.features(np.ones((1, 7)) * 0.1)[0]
    for i in range(8):
        a1.observe(h, i, 0.0, h, False)
        a2.observe(h, i, 0.0, h, False)
    np.testing.assert_allclose(a1.beta, a2.beta, atol=1e-10)
    assert a1.memory_bytes()["cached_features"] > 0 == a2.memory_bytes()["cached_features"]


def test_online_mode_restores_and_offline_mode_carries():
    env = gym.make("lander/MarsLander-v0", config=EnvConfig())
    agent = _agent()
    agent.initialise()
    snap = agent.snapshot()
    run_episode(env, agent, seed=1, update=True)
    assert agent.n_updates > 0
    assert not np.array_equal(agent.beta, snap[0])  # offline: carried forward
    carried = agent.beta.copy()
    agent.restore(snap)  # online: every episode restarts from the same beta and A
    np.testing.assert_array_equal(agent.beta, snap[0])
    np.testing.assert_array_equal(agent.A, snap[1])
    assert not np.array_equal(carried, agent.beta)


def test_update_before_initialise_and_nan_raise():
    agent = _agent()
    h = agent.features(np.zeros((1, 7)))[0]
    with pytest.raises(RuntimeError, match="initialise"):
        for _ in range(4):
            agent.observe(h, 0, 0.0, h, False)
    agent = _agent()
    agent.initialise()
    with pytest.raises(alg.EQLMNumericalError):
        for _ in range(4):
            agent.observe(h * np.nan, 0, 0.0, h, False)


def test_float32_agent_keeps_float32_state():
    agent = _agent(dtype="float32")
    agent.initialise()
    h = agent.features(np.zeros((1, 7)))[0]
    for _ in range(4):
        agent.observe(h, 1, 0.0, h, False)
    assert agent.A.dtype == np.float32 and agent.beta.dtype == np.float32


def test_ridge_prior_init_keeps_beta0_and_gives_spd_a():
    agent = _agent(init="ridge_prior")
    beta0 = agent.beta.copy()
    agent.initialise()
    np.testing.assert_array_equal(agent.beta, beta0)
    np.testing.assert_allclose(agent.A, agent.A.T, atol=1e-12)
    assert np.linalg.eigvalsh(agent.A).min() > 0


def _init_batch(agent, seed=0):
    """H and T of the initialisation draws of an agent whose rng seed is ``seed``."""
    rng = np.random.default_rng(seed)
    di = rng.integers(0, len(agent.demo), size=agent.cfg.k0_demo)
    ri = rng.integers(0, len(agent.random), size=agent.cfg.k0_random)
    h = np.concatenate([agent._demo_h[di], agent._rand_h[ri]])
    hn = np.concatenate([agent._demo_hn[di], agent._rand_hn[ri]])
    a = np.concatenate([agent.demo.action[di], agent.random.action[ri]])
    r = np.concatenate([agent.demo.reward[di], agent.random.reward[ri]]).astype(float)
    t = np.concatenate([agent.demo.terminal[di], agent.random.terminal[ri]])
    return h, alg.q_targets(h @ agent.beta, a, r, (hn @ agent.beta).max(1), t, 0.9)


@pytest.mark.parametrize("rcond", [NUMPY_PINV_RCOND, TF_FLOAT32_PINV_RCOND, 1e-2])
def test_pinv_cut_off_keeps_the_singular_values_above_it(rcond):
    agent = _agent(pinv_rcond=rcond)
    agent.initialise()
    h, T = _init_batch(agent)
    u, s, vt = np.linalg.svd(h.T @ T, full_matrices=False)
    keep = s > rcond * s[0]
    # an independent formulation: beta0 V_r S_r^-1 U_r^T
    expected = agent.beta @ vt[keep].T @ np.diag(1 / s[keep]) @ u[:, keep].T
    np.testing.assert_allclose(agent.A, expected, rtol=1e-9, atol=1e-12)
    assert np.linalg.matrix_rank(agent.A, tol=1e-10 * np.abs(agent.A).max()) == keep.sum()


def _replay_updates(agent, n_updates, target_every):
    """Run ``n_updates`` updates on fixed batches; recompute each with an independent
    bookkeeping of the target weights and check beta after every update."""
    rng = np.random.default_rng(7)
    beta, A = agent.beta.copy(), agent.A.copy()
    target, since = beta.copy(), 0
    k = agent.cfg.minibatch
    for _ in range(n_updates):
        idx = rng.integers(0, len(agent.demo), size=k)
        h, hn = agent._demo_h[idx], agent._demo_hn[idx]
        a, r, term = agent.demo.action[idx], agent.demo.reward[idx], agent.demo.terminal[idx]
        b_next = target if target_every else beta
        T = alg.q_targets(h @ beta, a, r.astype(float), (hn @ b_next).max(1), term, 0.9)
        A, beta = alg.update_reference(A, beta, h, T)
        since += 1
        if target_every and since == target_every:
            target, since = beta.copy(), 0
        T_agent = agent.targets(h, hn, a, r.astype(float), term)
        np.testing.assert_allclose(T_agent, T, rtol=1e-9, atol=1e-9)
        agent.A, agent.beta = alg.update(agent.A, agent.beta, h, T_agent)
        agent._since_target += 1
        if agent.cfg.target_every and agent._since_target >= agent.cfg.target_every:
            agent._reset_target()
        np.testing.assert_allclose(agent.beta, beta, rtol=1e-7, atol=1e-9)
    return beta


def test_target_weights_follow_beta_every_target_every_updates():
    agent = _agent(target_every=3, minibatch=40, steps_per_update=4)
    agent.initialise()
    _replay_updates(agent, 7, 3)
    # after 7 updates the target is the beta of update 6, not the current one
    assert not np.array_equal(agent.beta_target, agent.beta)


def test_target_every_zero_uses_the_current_beta():
    a0 = _agent(target_every=0, minibatch=40, steps_per_update=4)
    a0.initialise()
    _replay_updates(a0, 4, 0)
    a3 = _agent(target_every=3, minibatch=40, steps_per_update=4)
    a3.initialise()
    b3 = _replay_updates(a3, 4, 3)
    assert not np.allclose(a0.beta, b3)  # the two bookkeeping rules give different agents


def test_observe_refreshes_the_target_and_restore_restarts_it():
    agent = _agent(target_every=2, minibatch=40, steps_per_update=4)
    agent.initialise()
    start = agent.snapshot()
    h = agent._demo_h
    for i in range(4 * 3):  # three updates
        agent.observe(h[i], int(agent.demo.action[i]), 0.1, h[i + 1], False)
    assert agent.n_updates == 3 and agent._since_target == 1
    assert not np.array_equal(agent.beta_target, agent.beta)
    agent.restore(start)
    np.testing.assert_array_equal(agent.beta_target, start[0])
    assert agent._since_target == 0
