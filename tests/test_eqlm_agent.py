"""The EQLM agent: minibatch composition, modes, initialisation and the feature cache."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import lander  # noqa: F401
from lander import eqlm_algebra as alg
from lander.config import EnvConfig, EQLMConfig
from lander.eqlm import EQLMAgent, run_episode
from lander.qnet import QNetwork
from lander.replay import Transitions


def _memory(n, seed):
    rng = np.random.default_rng(seed)
    return Transitions.from_lists(
        rng.normal(size=(n, 7)),
        rng.integers(0, 147, n),
        rng.normal(size=n),
        rng.normal(size=(n, 7)),
        (rng.random(n) < 0.05).astype(float),
    )


def _agent(cache=True, seed=0, **kw):
    net = QNetwork(generator=torch.Generator().manual_seed(0))
    cfg = EQLMConfig(k0_demo=300, k0_random=300, **kw)
    return EQLMAgent(
        net,
        _memory(400, 1),
        _memory(500, 2),
        cfg,
        np.random.default_rng(seed),
        cache_features=cache,
    )


def test_initialisation_satisfies_equation_9():
    agent = _agent()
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
    orig = agent._sample

    def spy(n_demo, n_random):
        seen.append((n_demo, n_random))
        return orig(n_demo, n_random)

    monkeypatch.setattr(agent, "_sample", spy)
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
