"""The environment against closed forms, hand-computed values and its own batched core."""

import math
from collections import Counter
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import lander  # noqa: F401  (registers the environment)
from lander.config import EnvConfig
from lander.demos import tracking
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


# ---------------------------------------------------------------------------------------
# The batched core against the single environment, on every way an episode ends
# ---------------------------------------------------------------------------------------

#: The outcomes an episode can have: a touchdown within eq 18's limits (landed) or outside
#: them, and the three other end reasons.
OUTCOMES = ("landed", "touchdown_outside", "out_of_fuel", "climb_away", "time_limit")
#: How a flight is flown: the velocity tracker of lander.demos.tracking (its landings), the
#: tracker then random actions, bang-bang hovering (full mass: the time limit; little fuel:
#: out of fuel), full upward thrust with random lateral thrust (climb-away), random actions
#: from Table 1, and random actions dropped from a few metres near eq 18's limits.
MODES = ("tracker", "tracker_then_random", "hover", "starve", "climb", "random", "drop")
HOVER_LOW = thrust_to_action((0.0, 0.0, 6_500.0))  # below the hover thrust of ~7.4 kN
HOVER_HIGH = thrust_to_action((0.0, 0.0, 13_000.0))
COAST = thrust_to_action((0.0, 0.0, 0.0))
FULL_UP = tuple(a for a in range(N_ACTIONS) if THRUST_TABLE[a, 2] == CFG.thrust_max[2])


@dataclass(frozen=True)
class Flight:
    """One lander of a property-test example (units of the environment: m, m/s, kg, N)."""

    mode: str
    x0: tuple[float, ...]
    disturbance_std: float
    seed: int  # the single environment's reset seed: its disturbance draws
    switch: int  # tracker_then_random: tracker steps before the random actions
    actions: tuple[int, ...]  # the random actions, cycled

    def policy(self):
        """The flight's controller, (step, unscaled state) -> action."""
        if self.mode in ("tracker", "tracker_then_random"):
            run = tracking.velocity_tracker_rollout(
                self.x0, CFG, disturbance_std=self.disturbance_std, seed=self.seed
            )
            plan = run.transitions.action.tolist()
            switch = len(plan) if self.mode == "tracker" else self.switch
            return lambda t, s: plan[t] if t < switch else self.actions[t % len(self.actions)]
        if self.mode == "hover":
            return lambda t, s: HOVER_LOW if s[5] > 0.0 else HOVER_HIGH
        if self.mode == "starve":
            return lambda t, s: COAST if s[5] > 0.0 else HOVER_LOW
        return lambda t, s: self.actions[t % len(self.actions)]


class _RecordingEnv(MarsLanderEnv):
    """Draws its disturbance knots as usual and keeps them, to give the batched core."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.knots: list[tuple[float, float, float]] = []

    def _draw_knot(self):
        k = super()._draw_knot()
        self.knots.append(k)
        return k


def _fly_single(f: Flight):
    """The single environment's episode: first observation, per-step records, knots."""
    env = _RecordingEnv(disturbance_std=f.disturbance_std, config=CFG)
    obs0, info = env.reset(seed=f.seed, options={"state": list(f.x0)})
    policy, steps, done = f.policy(), [], False
    while not done:
        a = int(policy(len(steps), info["state"]))
        obs, r, te, tr, info = env.step(a)
        steps.append((a, obs, r, te, tr, info))
        done = te or tr
    return obs0, steps, env.knots


def _outcome(info) -> str:
    if info["end_reason"] == "touchdown":
        return "landed" if info["landed"] else "touchdown_outside"
    return info["end_reason"]


def _fly_batch_and_compare(flights: list[Flight]) -> list[str]:
    """Fly the flights one by one and all at once; assert equality step by step; return
    the outcomes."""
    singles = [_fly_single(f) for f in flights]
    n, period = len(flights), CFG.disturbance_period
    horizon = max(len(steps) for _, steps, _ in singles)
    knots = np.zeros((horizon // period + 2, n, 3))
    actions = np.zeros((horizon, n), dtype=int)  # a finished lander's actions must not matter
    for i, (_, steps, drawn) in enumerate(singles):
        knots[: len(drawn), i] = drawn
        actions[: len(steps), i] = [a for a, *_ in steps]
    batch = BatchedLanders(n, config=CFG)
    obs = batch.reset(np.array([f.x0 for f in flights]), knots=knots[:2])
    for i, (obs0, _, _) in enumerate(singles):
        np.testing.assert_array_equal(obs[i], obs0)
    for t in range(horizon):
        nk = knots[t // period + 1] if t % period == 0 and t > 0 else None
        before = batch.s.copy()
        obs, reward, terminated, done = batch.step(actions[t], next_knot=nk)
        ends = batch.end_metrics()
        for i, (_, steps, _) in enumerate(singles):
            if t >= len(steps):  # ended earlier: frozen, no reward
                assert done[i] and not terminated[i] and reward[i] == 0.0
                np.testing.assert_array_equal(batch.s[i], before[i])
                continue
            _, obs1, r, te, tr, info = steps[t]
            where = f"lander {i} ({flights[i].mode}) step {t + 1}"
            # the same IEEE operations in the same order: the states are bitwise equal
            np.testing.assert_array_equal(batch.s[i], info["state"], err_msg=where)
            np.testing.assert_array_equal(obs[i], obs1, err_msg=where)
            # the reward's exp (eq 19) is libm's for floats, numpy's for arrays
            assert reward[i] == pytest.approx(r, rel=1e-13, abs=1e-15), where
            assert (terminated[i], done[i]) == (te, te or tr), where
            if te or tr:
                assert ends["end_reason"][i] == info["end_reason"], where
                assert bool(ends["landed"][i]) == info["landed"], where
                assert ends["fuel_used"][i] == info["fuel_used"], where
                assert ends["k_velocity"][i] == info["k_velocity"], where
                for key in ("ij_position", "ij_velocity"):  # np.hypot vs math.hypot
                    assert ends[key][i] == pytest.approx(info[key], rel=1e-15), where
            else:
                assert ends["end_reason"][i] == "", where
    return [_outcome(steps[-1][-1]) for _, steps, _ in singles]


_floats = st.floats  # finite by construction: every range below is bounded


@st.composite
def flights(draw) -> Flight:
    mode = draw(st.sampled_from(MODES))
    if mode in ("hover", "starve"):
        # near rest above the site; the starving lander has 10-150 kg of fuel
        mass = (1800.0, 2000.0) if mode == "hover" else (1010.0, 1150.0)
        lo = (-300.0, -300.0, 300.0, -1.0, -1.0, -3.0, mass[0])
        hi = (300.0, 300.0, 2600.0, 1.0, 1.0, 3.0, mass[1])
    elif mode == "drop":
        # a few metres up, about x_lim from the site at about v_lim: the landing's edges
        lo = (-1.5 * CFG.x_lim, -1.5 * CFG.x_lim, 0.05, -1.5, -1.5, -2.0, 1200.0)
        hi = (1.5 * CFG.x_lim, 1.5 * CFG.x_lim, 3.0, 1.5, 1.5, -0.5, 2000.0)
    else:  # Table 1
        lo, hi = CFG.init_low, CFG.init_high
    x0 = tuple(draw(_floats(a, b)) for a, b in zip(lo, hi, strict=True))
    pool = st.sampled_from(FULL_UP) if mode == "climb" else st.integers(0, N_ACTIONS - 1)
    return Flight(
        mode=mode,
        x0=x0,
        disturbance_std=draw(st.sampled_from((0.0, 30.0, 100.0, 300.0))),
        seed=draw(st.integers(0, 2**32 - 1)),
        switch=draw(st.integers(0, 300)),
        actions=tuple(draw(st.lists(pool, min_size=1, max_size=40))),
    )


def _table1_centre() -> tuple[float, ...]:
    return tuple(0.5 * (a + b) for a, b in zip(CFG.init_low, CFG.init_high, strict=True))


#: One flight per outcome, so that every run compares each end reason.
EVERY_OUTCOME = [
    Flight("tracker", _table1_centre(), 100.0, 1, 0, (0,)),  # landed
    Flight("tracker_then_random", _table1_centre(), 100.0, 2, 250, (0, 20, 40)),  # outside
    Flight("starve", (50.0, -20.0, 1500.0, 0.5, 0.0, -1.0, 1100.0), 30.0, 3, 0, (0,)),
    Flight("climb", _table1_centre(), 100.0, 4, 0, FULL_UP[:5]),  # climb-away
    Flight("hover", (0.0, 0.0, 2500.0, 0.0, 0.0, 0.0, 2000.0), 30.0, 5, 0, (0,)),  # time limit
]
#: Coasting touchdowns (no disturbance) 1 cm inside and outside x_lim (at 1.33 m/s), and
#: 1 cm/s inside and outside v_lim (at the site): coasting 0.1 m from v_k0 reaches
#: v_k = -sqrt(v_k0^2 + 2 * 3.72 * 0.1), i.e. -1.99 m/s from -1.79335 and -2.01 from -1.81552.
AT_THE_LIMITS = [
    Flight("drop", (CFG.x_lim - 0.01, 0.0, 0.1, 0.0, 0.0, -1.0, 1800.0), 0.0, 0, 0, (COAST,)),
    Flight("drop", (0.0, CFG.x_lim + 0.01, 0.1, 0.0, 0.0, -1.0, 1800.0), 0.0, 0, 0, (COAST,)),
    Flight("drop", (0.0, 0.0, 0.1, 0.0, 0.0, -1.79335, 1800.0), 0.0, 0, 0, (COAST,)),
    Flight("drop", (0.0, 0.0, 0.1, 0.0, 0.0, -1.81552, 1800.0), 0.0, 0, 0, (COAST,)),
]


def test_batched_core_equals_single_environment_on_every_end_reason():
    """Property: for any initial states, disturbance draws and actions, the batched core
    steps N landers exactly as N single environments do (states, observations, rewards,
    end reasons, landing, fuel), including landers frozen after they end; the examples
    reach every outcome (asserted, so the test cannot silently stop covering one)."""
    reached: Counter[str] = Counter()

    @settings(max_examples=25, deadline=None)
    @given(st.lists(flights(), min_size=1, max_size=4))
    @example(EVERY_OUTCOME)
    @example(AT_THE_LIMITS)
    def batched_equals_single(batch_flights: list[Flight]) -> None:
        reached.update(_fly_batch_and_compare(batch_flights))

    batched_equals_single()
    assert set(reached) == set(OUTCOMES), reached


def test_explicit_examples_reach_their_outcomes():
    """The explicit examples above guarantee the coverage: each flight its own outcome."""
    outcomes = [_outcome(_fly_single(f)[1][-1][-1]) for f in EVERY_OUTCOME]
    assert outcomes == list(OUTCOMES)
    edges = [_fly_single(f)[1][-1][-1] for f in AT_THE_LIMITS]
    assert [_outcome(info) for info in edges] == ["landed", "touchdown_outside"] * 2
    assert [round(info["ij_position"], 6) for info in edges[:2]] == [4.99, 5.01]
    assert [round(info["k_velocity"], 3) for info in edges[2:]] == [-1.99, -2.01]
