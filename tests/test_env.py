"""The environment against closed forms, hand-computed values and its own batched core."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import lander  # noqa: F401  (registers the environment)
from lander.config import EnvConfig
from lander.sim import dynamics as dyn
from lander.sim.env import (
    LEVELS_I,
    LEVELS_K,
    N_ACTIONS,
    THRUST_TABLE,
    BatchedLanders,
    MarsLanderEnv,
    action_to_thrust,
    thrust_to_action,
)

CFG = EnvConfig()
ISP_G0 = CFG.isp * CFG.g0


def _env(**kw):
    return MarsLanderEnv(config=EnvConfig(**{**CFG.__dict__, **kw}))


def _run_fixed(env, state, action, n):
    env.reset(seed=0, options={"state": state})
    for _ in range(n):
        _, _, term, _, info = env.step(action)
        assert not term
    return info["state"]


def test_action_table_layout_and_inverse():
    assert N_ACTIONS == 147 and THRUST_TABLE.shape == (147, 3)
    np.testing.assert_allclose(action_to_thrust(0), [-10_000, -10_000, 0])
    np.testing.assert_allclose(action_to_thrust(73), [0, 0, 6_500])
    np.testing.assert_allclose(action_to_thrust(146), [10_000, 10_000, 13_000])
    assert action_to_thrust(np.array([[0, 146]])).shape == (1, 2, 3)
    for a in range(N_ACTIONS):
        assert thrust_to_action(action_to_thrust(a)) == a
    # nearest level per axis: 1.7 kN is nearer 3.33 than 0; 9.7 kN (k) is nearer 13 than 6.5
    a = thrust_to_action((1_700.0, -9_000.0, 9_800.0))
    np.testing.assert_allclose(action_to_thrust(a), [LEVELS_I[4], LEVELS_I[0], LEVELS_K[2]])
    with pytest.raises(ValueError):
        action_to_thrust(147)
    with pytest.raises(ValueError):
        action_to_thrust(np.array([1.5]))
    with pytest.raises(ValueError):
        thrust_to_action((np.nan, 0, 0))


def test_free_fall_matches_closed_form():
    env = _env(disturbance_std=0.0)
    x0 = [500.0, -300.0, 2500.0, -10.0, 5.0, -70.0, 2000.0]
    t = 20 * CFG.dt
    s = _run_fixed(env, x0, thrust_to_action((0, 0, 0)), 20)
    expected = [
        x0[0] + x0[3] * t,
        x0[1] + x0[4] * t,
        x0[2] + x0[5] * t + 0.5 * CFG.gravity * t * t,
        x0[3],
        x0[4],
        x0[5] + CFG.gravity * t,
        2000.0,
    ]
    np.testing.assert_allclose(s, expected, rtol=0, atol=1e-9)


def test_constant_thrust_with_linear_mass_matches_closed_form():
    env = _env(disturbance_std=0.0)
    x0 = np.array([500.0, -300.0, 2500.0, -10.0, 5.0, -70.0, 2000.0])
    a = 146
    f = THRUST_TABLE[a]
    q = np.abs(f).sum() / ISP_G0  # eq 17: kg/s
    n = 100
    t = n * CFG.dt
    s = _run_fixed(env, x0.tolist(), a, n)
    m = x0[6] - q * t
    g = np.array([0.0, 0.0, CFG.gravity])
    log = math.log(x0[6] / m)
    v = x0[3:6] + f / q * log + g * t
    x = x0[:3] + x0[3:6] * t + 0.5 * g * t * t + f / q * (t - m / q * log)
    np.testing.assert_allclose(s[6], m, atol=1e-9)  # mass exactly linear
    np.testing.assert_allclose(s[3:6], v, atol=1e-7)
    np.testing.assert_allclose(s[:3], x, atol=1e-6)


def test_mass_flow_equation_17():
    d = dyn.derivatives(
        (0, 0, 100, 0, 0, 0, 1500.0), (-3000.0, 2000.0, 6500.0), (0, 0, 0), CFG.gravity, ISP_G0
    )
    assert d[6] == pytest.approx(-(3000 + 2000 + 6500) / (210 * 9.81))
    assert d[5] == pytest.approx(6500 / 1500 - 3.72)


class _KnotEnv(MarsLanderEnv):
    """Disturbance knots from a fixed list, so a reference integration can use them too."""

    def __init__(self, knots, **kw):
        super().__init__(**kw)
        self._knots = list(map(tuple, knots))

    def _draw_knot(self):
        return self._knots.pop(0)


def test_rk4_matches_high_accuracy_reference_within_a_centimetre():
    rng = np.random.default_rng(1)
    n_steps = 250  # 50 s
    knots = rng.normal(0, 100.0, size=(n_steps // 5 + 2, 3))
    cfg = EnvConfig(**{**CFG.__dict__, "climb_margin": 1e9})
    env = _KnotEnv(knots, config=cfg)
    x0 = [800.0, 200.0, 2500.0, -20.0, 10.0, -5.0, 2000.0]
    env.reset(seed=0, options={"state": x0})
    actions = rng.choice([a for a in range(147) if a % 3 == 1], size=n_steps)
    for a in actions:
        _, _, term, _, info = env.step(int(a))
        assert not term
    dt = CFG.dt

    def rhs(t, y):
        k = int(t // dt)
        k = min(k, n_steps - 1)
        seg = k // 5
        u = (t - seg * 5 * dt) / (5 * dt)
        fe = knots[seg] + (knots[seg + 1] - knots[seg]) * u
        return dyn.derivatives(y, THRUST_TABLE[actions[k]], fe, CFG.gravity, ISP_G0)

    y = np.array(x0)
    for k in range(n_steps):  # integrate step by step so the thrust switch is exact
        sol = solve_ivp(rhs, (k * dt, (k + 1) * dt), y, method="DOP853", rtol=1e-12, atol=1e-10)
        y = sol.y[:, -1]
    err = np.linalg.norm(info["state"][:3] - y[:3])
    assert err < 0.01
    # single-step Euler is off by far more than that; the test would catch it
    assert np.linalg.norm(info["state"][3:6] - y[3:6]) < 1e-3


def test_target_velocity_above_and_below_15m():
    # above 15 m: r_hat = x - (0,0,15), v_hat = v - (0,0,-2), tau = 20
    x, v = (300.0, 400.0, 15.0 + 1200.0), (-10.0, 0.0, -52.0)
    r = math.sqrt(300**2 + 400**2 + 1200**2)  # 1300
    vh = math.sqrt(10**2 + 50**2)
    scale = -70.0 * (1 - math.exp(-(r / vh) / 20.0)) / r
    got = dyn.target_velocity(x, v, dyn.SCALAR_OPS)
    np.testing.assert_allclose(got, [scale * 300, scale * 400, scale * 1200], rtol=1e-12)
    # below 15 m: r_hat = (0,0,x_k), v_hat = v - (0,0,-1), tau = 100
    x, v = (3.0, -2.0, 10.0), (0.5, 0.0, -3.0)
    vh = math.sqrt(0.25 + 4.0)
    expected_k = -70.0 * (1 - math.exp(-(10.0 / vh) / 100.0))
    np.testing.assert_allclose(
        dyn.target_velocity(x, v, dyn.SCALAR_OPS), [0, 0, expected_k], atol=1e-12
    )
    # guards: on the ground the target is zero; zero v_hat does not divide by zero
    assert dyn.target_velocity((1.0, 1.0, 0.0), (0, 0, -1.0), dyn.SCALAR_OPS) == (0, 0, 0)
    vt = dyn.target_velocity((0, 0, 100.0), (0, 0, -2.0), dyn.SCALAR_OPS)
    assert all(math.isfinite(c) for c in vt)


def test_numpy_target_velocity_equals_scalar():
    rng = np.random.default_rng(3)
    x = rng.uniform([-500, -500, 0], [500, 500, 40], size=(50, 3))
    v = rng.uniform(-30, 30, size=(50, 3))
    got = np.array(dyn.target_velocity(tuple(x.T), tuple(v.T), dyn.NUMPY_OPS)).T
    for i in range(50):
        np.testing.assert_allclose(
            got[i], dyn.target_velocity(x[i], v[i], dyn.SCALAR_OPS), atol=1e-12
        )


def test_reward_terms_at_hand_computed_state():
    env = _env(disturbance_std=0.0)
    x0 = [0.0, 0.0, 1015.0, 0.0, 0.0, -2.0, 2000.0]
    env.reset(seed=0, options={"state": x0})
    a = thrust_to_action((10_000.0, 0.0, 6_500.0))
    _, r, _, _, info = env.step(a)
    s = info["state"]
    vt = dyn.target_velocity(s[:3], s[3:6], dyn.SCALAR_OPS)
    track = -0.01 * math.dist(s[3:6], vt)
    effort = -0.05 * math.sqrt(1.0 + 0.0 + 0.25)
    terms = info["reward_terms"]
    assert terms["tracking"] == pytest.approx(track, rel=1e-12)
    assert terms["effort"] == pytest.approx(effort, rel=1e-12)
    assert terms["constant"] == 0.01 and terms["landing_bonus"] == 0.0
    assert r == pytest.approx(track + effort + 0.01, rel=1e-12)
    # a hand-evaluable case: straight down at the start point of the target field
    vt = dyn.target_velocity((0.0, 0.0, 1015.0), (0.0, 0.0, -2.0), dyn.SCALAR_OPS)
    assert vt[2] == pytest.approx(-70.0 * (1 - math.exp(-(1000.0 / 1e-6) / 20.0)))


def test_disturbance_statistics_and_interpolation():
    env = _env(disturbance_std=100.0, climb_margin=1e9)
    env.reset(seed=5, options={"state": [0, 0, 2500.0, 0, 0, 0, 2000.0]})
    # capture knots the env draws
    drawn = []
    orig = env._draw_knot

    def spy():
        k = orig()
        drawn.append(k)
        return k

    env._draw_knot = spy
    env.reset(seed=5, options={"state": [0, 0, 2500.0, 0, 0, 0, 2000.0]})
    assert len(drawn) == 2
    for _ in range(10):
        env.step(73)
    assert len(drawn) == 3  # new knots at steps 5 and 10 (the one at 10 is drawn lazily)
    big = np.array([env._draw_knot() for _ in range(4000)])
    assert abs(big.mean()) < 5.0
    assert big.std() == pytest.approx(100.0, rel=0.05)
    # nominal conditions draw nothing
    nom = _env(disturbance_std=0.0)
    nom.reset(seed=1)
    assert nom._draw_knot() == (0.0, 0.0, 0.0)


def test_disturbance_is_linear_between_draws():
    knots = [(0.0, 0.0, 0.0), (500.0, -250.0, 100.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
    env = _KnotEnv(knots, config=EnvConfig(**{**CFG.__dict__, "climb_margin": 1e9}))
    s0 = [0.0, 0.0, 2500.0, 0.0, 0.0, 0.0, 2000.0]
    env.reset(seed=0, options={"state": s0})
    _, _, _, _, info = env.step(thrust_to_action((0, 0, 0)))
    # over the first step the force rises linearly from 0 to 1/5 of the knot: mean 1/10
    dv = info["state"][3] - 0.0
    assert dv == pytest.approx(500.0 / 10.0 * CFG.dt / 2000.0, rel=1e-9)


def test_touchdown_is_interpolated_to_the_ground():
    env = _env(disturbance_std=0.0)
    s0 = [2.0, -1.0, 0.2, 0.3, 0.0, -1.0, 1800.0]
    env.reset(seed=0, options={"state": s0})
    _, r, term, trunc, info = env.step(thrust_to_action((0, 0, 0)))
    assert term and not trunc and info["end_reason"] == "touchdown"
    # closed form of the crossing: 0.2 - 1.0 t - 1.86 t^2 = 0
    t = (-1.0 + math.sqrt(1.0 + 4 * 1.86 * 0.2)) / (2 * 1.86)
    assert 0 < t < CFG.dt
    s = info["state"]
    assert s[2] == 0.0
    assert s[0] == pytest.approx(2.0 + 0.3 * t, abs=1e-9)
    assert s[5] == pytest.approx(-1.0 + CFG.gravity * t, abs=1e-9)
    speed = math.sqrt(0.09 + s[5] ** 2)
    assert info["landed"] == (math.hypot(s[0], s[1]) < 5.0 and speed < 2.0)
    assert info["landed"]
    assert math.hypot(s[0], s[1]) == pytest.approx(info["ij_position"])
    assert info["k_velocity"] == pytest.approx(s[5])
    assert info["reward_terms"]["landing_bonus"] == (10.0 if info["landed"] else 0.0)
    with pytest.raises(RuntimeError):
        env.step(0)


def test_landing_bonus_follows_kappa_criterion():
    env = _env(disturbance_std=0.0)
    env.reset(seed=0, options={"state": [1.0, 1.0, 0.1, 0.0, 0.0, -1.0, 1800.0]})
    _, r, term, _, info = env.step(thrust_to_action((0, 0, 0)))
    assert term and info["landed"] and info["reward_terms"]["landing_bonus"] == 10.0
    env.reset(seed=0, options={"state": [9.0, 0.0, 0.1, 0.0, 0.0, -1.0, 1800.0]})
    _, r, term, _, info = env.step(thrust_to_action((0, 0, 0)))
    assert term and not info["landed"] and info["reward_terms"]["landing_bonus"] == 0.0


def test_out_of_fuel_and_climb_away_terminate():
    env = _env(disturbance_std=0.0)
    env.reset(seed=0, options={"state": [0, 0, 2500.0, 0, 0, 0, 1001.0]})
    _, _, term, _, info = env.step(146)
    assert term and info["end_reason"] == "out_of_fuel"
    env.reset(seed=0, options={"state": [0, 0, 2500.0, 0, 0, 60.0, 2000.0]})
    reason = None
    for _ in range(600):
        _, _, term, _, info = env.step(thrust_to_action((0, 0, 13_000.0)))
        if term:
            reason = info["end_reason"]
            break
    assert reason == "climb_away"


def test_time_limit_truncates_at_600_steps_via_registration():
    env = gym.make("lander/MarsLander-v0", disturbance_std=0.0)
    env.reset(seed=0, options={"state": [0, 0, 2500.0, 0, 0, 0, 2000.0]})
    hover = thrust_to_action((0, 0, 6_500.0))  # below the hover thrust of ~7.4 kN
    n, trunc, term = 0, False, False
    while not (trunc or term):
        # bang-bang on the vertical speed keeps the lander hovering near its start
        a = hover if env.unwrapped.state[5] > 0 else thrust_to_action((0, 0, 13_000.0))
        _, _, term, trunc, info = env.step(a)
        n += 1
    assert trunc and not term and n == 600
    assert info["end_reason"] == "time_limit" and "fuel_used" in info


def test_invalid_inputs_raise():
    env = gym.make("lander/MarsLander-v0")
    env.reset(seed=0)
    for bad in (-1, 147, 2.5, "a", None):
        with pytest.raises(ValueError):
            env.unwrapped.step(bad)
    for bad_state in (
        [0, 0, 100],
        [0, 0, -5, 0, 0, 0, 2000],
        [0, 0, 5, 0, 0, 0, 10.0],
        [0, 0, np.nan, 0, 0, 0, 2000],
    ):
        with pytest.raises(ValueError):
            env.reset(options={"state": bad_state})
    with pytest.raises(ValueError):
        env.reset(options={"bogus": 1})
    with pytest.raises(ValueError):
        MarsLanderEnv(disturbance_std=-1.0)


def test_gymnasium_env_checker_passes():
    check_env(MarsLanderEnv(), skip_render_check=True)


def test_observation_is_scaled_state_float32():
    env = MarsLanderEnv()
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs, info["state"] * np.array(CFG.state_scale), rtol=1e-6)
    lo, hi = np.array(CFG.init_low), np.array(CFG.init_high)
    assert np.all(info["state"] >= lo) and np.all(info["state"] <= hi)


def test_same_seed_same_episode():
    def episode(seed):
        env = gym.make("lander/MarsLander-v0")
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out, done = [], False
        while not done:
            _, r, te, tr, info = env.step(int(rng.integers(147)))
            out.append(r)
            done = te or tr
        return np.array(out), info["state"]

    r1, s1 = episode(11)
    r2, s2 = episode(11)
    r3, _ = episode(12)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(s1, s2)
    assert len(r1) != len(r3) or not np.array_equal(r1, r3)


def test_batched_core_equals_single_environment():
    n = 16
    rng = np.random.default_rng(7)
    knots = rng.normal(0, 100.0, size=(200, n, 3))
    states = rng.uniform(CFG.init_low, CFG.init_high, size=(n, 7))
    actions = rng.integers(0, 147, size=(600, n))
    batch = BatchedLanders(n)
    batch.reset(states, knots=knots[:2])
    rewards = np.zeros((600, n))
    for t in range(600):
        nk = knots[t // 5 + 1] if (t % 5 == 0 and t > 0) else None
        _, r, _, done = batch.step(actions[t], next_knot=nk)
        rewards[t] = r
        if done.all():
            break
    ends = batch.end_metrics()
    for i in range(n):
        env = _KnotEnv(knots[:, i], config=CFG)
        env.reset(options={"state": states[i]})
        total, t, done = 0.0, 0, False
        while not done:
            _, r, te, _, info = env.step(int(actions[t, i]))
            assert r == pytest.approx(rewards[t, i], abs=1e-9)
            total += r
            t += 1
            done = te or t >= 600
        np.testing.assert_allclose(info["state"], batch.s[i], atol=1e-9, rtol=0)
        if te:
            assert ends["end_reason"][i] == info["end_reason"]
            assert bool(ends["landed"][i]) == info["landed"]
            assert ends["fuel_used"][i] == pytest.approx(info["fuel_used"], abs=1e-9)
