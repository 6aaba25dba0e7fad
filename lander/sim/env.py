"""The 3-DOF Mars powered-descent environment of paper section 3.1 (equations 15-26).

Two implementations share :mod:`lander.sim.dynamics` (each equation written once) and the
episode's rules below (disturbance schedule, termination, touchdown, the landing of eq 18,
the observation of eq 26, the terminal metrics), each a function written once over floats
and numpy arrays:

* :class:`MarsLanderEnv`, a ``gymnasium.Env`` whose hot path works on Python floats
  (a 7-element numpy array costs more per operation than the arithmetic it holds);
* :class:`BatchedLanders`, a numpy core that steps N landers at once, for evaluation
  sweeps and benchmarks, whose states equal the single environment's bit for bit
  (tests/test_env.py checks it step by step on every way an episode can end).
"""

from __future__ import annotations

import math
import operator
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lander.config import EnvConfig
from lander.sim import dynamics as dyn

# ---------------------------------------------------------------------------------------
# The action table
# ---------------------------------------------------------------------------------------

_DEFAULT = EnvConfig()
LEVELS_I = np.linspace(-_DEFAULT.thrust_max[0], _DEFAULT.thrust_max[0], _DEFAULT.thrust_levels[0])
LEVELS_J = np.linspace(-_DEFAULT.thrust_max[1], _DEFAULT.thrust_max[1], _DEFAULT.thrust_levels[1])
LEVELS_K = np.linspace(0.0, _DEFAULT.thrust_max[2], _DEFAULT.thrust_levels[2])
N_ACTIONS = LEVELS_I.size * LEVELS_J.size * LEVELS_K.size  # 147

#: THRUST_TABLE[a] is the thrust (N) of action a; a = (7 * i_index + j_index) * 3 + k_index.
THRUST_TABLE = np.array(
    [(fi, fj, fk) for fi in LEVELS_I for fj in LEVELS_J for fk in LEVELS_K], dtype=np.float64
)
THRUST_TABLE.setflags(write=False)
THRUST_ROWS = [tuple(float(c) for c in row) for row in THRUST_TABLE]


def action_to_thrust(a: int | np.ndarray) -> np.ndarray:
    """Thrust (N) of discrete action(s) ``a``: shape (3,) for a scalar, (..., 3) for arrays.

    Index layout: a = (7 i + j) * 3 + k with i, j in 0..6 over [-10, 10] kN and k in 0..2
    over [0, 13] kN, so a = 0 is (-10, -10, 0) kN, a = 73 is (0, 0, 6.5) kN and
    a = 146 is (10, 10, 13) kN.
    """
    arr = np.asarray(a)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"actions must be integers, got dtype {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() >= N_ACTIONS):
        raise ValueError(f"actions must lie in [0, {N_ACTIONS}), got {arr.min()}..{arr.max()}")
    return THRUST_TABLE[arr].copy()


def thrust_to_action(thrust: np.ndarray | tuple[float, float, float]) -> int:
    """The action whose thrust is nearest to ``thrust`` (N) on each axis independently."""
    f = np.asarray(thrust, dtype=np.float64)
    if f.shape != (3,) or not np.all(np.isfinite(f)):
        raise ValueError(f"thrust must be a finite 3-vector, got {thrust!r}")
    i = int(np.argmin(np.abs(LEVELS_I - f[0])))
    j = int(np.argmin(np.abs(LEVELS_J - f[1])))
    k = int(np.argmin(np.abs(LEVELS_K - f[2])))
    return (LEVELS_I.size * i + j) * LEVELS_K.size + k


def scale_state(state: Any, scale: np.ndarray) -> np.ndarray:
    """Observation of equations 25-26: the state (m, m/s, kg) times s_scale, as float32.

    The one home of the scaling, for one state (7,) or a batch (N, 7). ``scale`` is
    ``np.asarray(cfg.state_scale)`` (the callers keep it, so the hot path builds no array
    for it). Each product is a float64 multiply rounded once to float32, the same bits as
    multiplying Python floats and converting.
    """
    return np.multiply(state, scale, dtype=np.float64).astype(np.float32)


# ---------------------------------------------------------------------------------------
# The episode's rules, written once for both paths
# ---------------------------------------------------------------------------------------
# Each function below works component by component on tuples of Python floats (the single
# environment) or of (N,) numpy arrays (the batched core), like lander.sim.dynamics, and is
# the only statement of its rule. The floating-point operations are those the single
# environment always performed, in the same order (``x ** 2``, not ``x * x``, in the norms),
# so its episodes are bitwise unchanged.

END_REASONS = ("touchdown", "out_of_fuel", "climb_away", "time_limit")

#: The codes of :func:`end_of_step`: RUNNING (0) while the episode goes on, else one plus
#: the reason's index in END_REASONS.
RUNNING, TOUCHDOWN, OUT_OF_FUEL, CLIMB_AWAY, TIME_LIMIT = range(1 + len(END_REASONS))

_TOUCHDOWN_NEWTON_ITERATIONS = 4


def _norm3(a: Any, b: Any, c: Any, sqrt: Any) -> Any:
    """Euclidean norm of the vector (a, b, c), in its units."""
    return sqrt(a**2 + b**2 + c**2)


def _lerp(p: tuple, q: tuple, u: Any) -> tuple:
    """p + (q - p) u per component: the disturbance (N) at fraction u between two knots."""
    # unrolled: twice as fast as a generator over zip, and this runs twice per step
    (p0, p1, p2), (q0, q1, q2) = p, q
    return (p0 + (q0 - p0) * u, p1 + (q1 - p1) * u, p2 + (q2 - p2) * u)


def knot_schedule(t: int, period: int) -> tuple[bool, float, float]:
    """Where step ``t`` (0-based) lies between the disturbance knots.

    A knot is drawn every ``period`` steps and the force is linear between knots, so over
    step t it runs from the fraction u0 = (t mod period) / period of the way between the
    current two knots to u1 = u0 + 1 / period. Returns (advance, u0, u1); ``advance`` says
    that the step starts a new segment (the later knot becomes the earlier one and a new
    later knot is drawn) before it is taken.
    """
    phase = t % period
    return phase == 0 and t > 0, phase / period, (phase + 1) / period


def landing_indicator(s: tuple, cfg: EnvConfig, ops: dyn.Ops) -> Any:
    """The landed indicator of equation 18 (the kappa bonus): ||x|| < x_lim (m) and
    ||v|| < v_lim (m/s), evaluated on the state at the ground crossing (m, m/s, kg).

    A bool for floats, a boolean array for arrays.
    """
    return (_norm3(s[0], s[1], s[2], ops.sqrt) < cfg.x_lim) & (
        _norm3(s[3], s[4], s[5], ops.sqrt) < cfg.v_lim
    )


def end_of_step(s: tuple, min_range: Any, t: int, cfg: EnvConfig, ops: dyn.Ops) -> tuple[Any, Any]:
    """The termination rule of the environment (see "Episode End" of MarsLanderEnv).

    Checked in this order on the state ``s`` after step number ``t`` (1-based), before any
    touchdown interpolation: *touchdown* when the altitude x_k <= 0 m; *out_of_fuel* when
    the mass <= the dry mass (kg); *climb_away* when the range ||x|| exceeds its smallest
    value before this step, ``min_range`` (m), by more than ``climb_margin`` (m; > 0, so a
    range that sets a new minimum never climbs away); else *time_limit* (a truncation)
    when t >= max_steps.

    Returns:
        (code, min_range): the code (RUNNING, TOUCHDOWN, OUT_OF_FUEL, CLIMB_AWAY or
        TIME_LIMIT) and the smallest range so far including this step (m).
    """
    rng = _norm3(s[0], s[1], s[2], ops.sqrt)
    w = ops.where
    code = w(
        s[2] <= 0.0,
        TOUCHDOWN,
        w(
            s[6] <= cfg.dry_mass,
            OUT_OF_FUEL,
            w(
                rng > min_range + cfg.climb_margin,
                CLIMB_AWAY,
                w(t >= cfg.max_steps, TIME_LIMIT, RUNNING),
            ),
        ),
    )
    return code, w(rng < min_range, rng, min_range)


def _integrate(
    s: tuple,
    thrust: tuple,
    f0: tuple,
    f1: tuple,
    dt: float,
    substeps: int,
    gravity_k: float,
    isp_g0: float,
) -> tuple:
    """``substeps`` RK4 steps of eqs 15-17 over ``dt`` (s), the disturbance linear f0 -> f1."""
    if substeps == 1:
        return dyn.rk4_step(s, thrust, f0, f1, dt, gravity_k, isp_g0)
    h = dt / substeps
    for n in range(substeps):
        a = _lerp(f0, f1, n / substeps)
        b = _lerp(f0, f1, (n + 1) / substeps)
        s = dyn.rk4_step(s, thrust, a, b, h, gravity_k, isp_g0)
    return s


def touchdown(
    s0: tuple, s1: tuple, thrust: tuple, f0: tuple, f1: tuple, cfg: EnvConfig, ops: dyn.Ops
) -> tuple:
    """The state at the ground crossing inside a step from s0 (above) to s1 (x_k <= 0),
    under ``thrust`` (N) and the disturbance running from f0 to f1 (N) over the whole step.

    The crossing fraction theta solves x_k(theta dt) = 0, where x_k(.) is the same RK4
    integration over a shortened step and d x_k / d theta = v_k dt: Newton from the linear
    interpolation, clipped to [0, 1], a fixed number of iterations (a lander whose v_k
    stops being negative keeps its theta from then on), so the single environment and the
    batched core do the same arithmetic. The altitude of the result is set to +0.0 (the
    residual is ~1e-12 m; the lander is on the ground).
    """
    isp_g0 = cfg.isp * cfg.g0
    w = ops.where

    def state_at(theta: Any) -> tuple:
        fe = _lerp(f0, f1, theta)
        return _integrate(s0, thrust, f0, fe, theta * cfg.dt, cfg.rk4_substeps, cfg.gravity, isp_g0)

    theta = s0[2] / (s0[2] - s1[2])
    active = None
    for _ in range(_TOUCHDOWN_NEWTON_ITERATIONS):
        s = state_at(theta)
        slope = s[5] * cfg.dt
        falling = slope < 0.0
        active = falling if active is None else active & falling
        new = theta - s[2] / w(active, slope, -1.0)
        theta = w(active, w(new < 0.0, 0.0, w(new > 1.0, 1.0, new)), theta)
    s = state_at(theta)
    # 0 * |x_k| is +0.0 (for floats and arrays); 0 * x_k would be -0.0 below the ground
    return (s[0], s[1], 0.0 * abs(s[2]), s[3], s[4], s[5], s[6])


def terminal_metrics(s: tuple, m0: Any, hypot: Any) -> dict[str, Any]:
    """The end-of-episode metrics of the paper's tables from the final state ``s``.

    fuel_used = m0 - m (kg), ij_position = ||(x_i, x_j)|| (m), ij_velocity =
    ||(v_i, v_j)|| (m/s), k_velocity = v_k (m/s, signed). ``hypot`` is ``math.hypot`` for
    floats, ``np.hypot`` for arrays.
    """
    return {
        "fuel_used": m0 - s[6],
        "ij_position": hypot(s[0], s[1]),
        "ij_velocity": hypot(s[3], s[4]),
        "k_velocity": s[5],
    }


def episode_end_info(s, m0: float, landed: bool, end_reason: str) -> dict[str, Any]:
    """The end-of-episode entries of ``info``: the reason, the eq 18 landing and the
    :func:`terminal_metrics` (fuel in kg, norms in m and m/s) of one lander."""
    metrics = terminal_metrics(s, m0, math.hypot)
    return {
        "end_reason": end_reason,
        "landed": bool(landed),
        **{key: float(value) for key, value in metrics.items()},
    }


class MarsLanderEnv(gym.Env):
    """Three-degree-of-freedom Mars powered descent (Wilson & Riccardi, section 3.1).

    ## Description
    A point-mass lander with body-axis thrusters descends to a site at the origin under
    Mars gravity g = (0, 0, -3.72) N/kg and random disturbance forces. Equations 15-17 are
    integrated with classical RK4 over each 0.2 s control period, the thrust held and the
    disturbance varying linearly within the step.

    ## Action Space
    ``Discrete(147)``: 7 x 7 x 3 thrust levels, evenly spaced over [-10, 10] kN (i),
    [-10, 10] kN (j) and [0, 13] kN (k). Action a maps to levels
    (i, j, k) = (a // 21, (a // 3) % 7, a % 3); see :func:`action_to_thrust`, e.g.
    ``action_to_thrust(73)`` is (0, 0, 6500) N and ``action_to_thrust(146)`` is
    (10000, 10000, 13000) N.

    ## Observation Space
    ``Box(-1e6, 1e6, (7,), float32)``: (x_i, x_j, x_k, v_i, v_j, v_k, m) times
    s_scale = (0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.005) (eqs 25-26), with position (m)
    relative to the landing site, velocity (m/s), mass (kg). The unscaled float64 state is
    ``info["state"]``.

    ## Rewards
    Equation 18, from the state after the step and the thrust applied during it:
    r = -0.01 ||v - v_targ|| - 0.05 ||F / F_max|| + 0.01 + 10 [landed], with the target
    velocity of equations 19-24 and F / F_max per component, F_max = (10, 10, 13) kN.
    The terms are in ``info["reward_terms"]``.

    ## Starting State
    Uniform over Table 1: x_i in [0.4, 1.1] km, x_j in [-1.1, 1.1] km, x_k in
    [2.4, 2.6] km, v_i in [-75, -5] m/s, v_j in [-35, 35] m/s, v_k in [-95, -65] m/s,
    m = 2000 kg; or ``reset(options={"state": [x_i, x_j, x_k, v_i, v_j, v_k, m]})``.

    ## Episode End
    Termination: *touchdown*, when the altitude crosses zero inside a step; the state is
    interpolated to the crossing (Newton on the RK4 step length) so the terminal position
    and velocity are those at the ground. *out_of_fuel*, when the mass reaches the dry mass
    (1000 kg, a documented choice). *climb_away*, when the range ||x|| exceeds its minimum
    so far by 500 m (a choice). Truncation: the 600-step (120 s) time limit set at
    registration (the environment truncates at ``config.max_steps`` too, so the raw class
    behaves the same). The rules are :func:`end_of_step`, :func:`touchdown` and
    :func:`landing_indicator`, shared with :class:`BatchedLanders`.
    ``info["end_reason"]`` names the reason. At the end of an episode,
    ``info`` also has ``fuel_used`` (kg), ``ij_position`` and ``ij_velocity`` (norms, m and
    m/s), ``k_velocity`` (signed, m/s) and ``landed`` (||x|| < 5 m and ||v|| < 2 m/s at
    touchdown, the kappa criterion of eq 18). The paper's own sample landing ends 9 m from
    the site and would fail this criterion, so ``landed`` is reported separately from the
    terminal metrics, which the paper's tables use.

    ## Arguments
    ``disturbance_std`` (N): standard deviation of each F_env component, drawn every
    5 steps and linearly interpolated; 0 gives nominal conditions. ``config``: an
    :class:`lander.config.EnvConfig` for every other constant.
    """

    metadata = {"render_modes": []}

    def __init__(self, disturbance_std: float | None = None, config: EnvConfig | None = None):
        cfg = config if config is not None else EnvConfig()
        if disturbance_std is not None:
            if not (math.isfinite(disturbance_std) and disturbance_std >= 0):
                raise ValueError(f"disturbance_std must be finite and >= 0, got {disturbance_std}")
            cfg = EnvConfig(**{**cfg.__dict__, "disturbance_std": float(disturbance_std)})
        self.cfg = cfg
        self.action_space = spaces.Discrete(N_ACTIONS)
        # finite bounds far beyond any reachable scaled state (1e6 = 100,000 km at 0.01/m)
        self.observation_space = spaces.Box(-1e6, 1e6, shape=(7,), dtype=np.float32)
        self._isp_g0 = cfg.isp * cfg.g0
        self._scale = np.asarray(cfg.state_scale, dtype=np.float64)
        self._tkw = dyn.target_velocity_args(cfg)
        self._rkw = dyn.reward_args(cfg)
        self._state: tuple[float, ...] | None = None
        self._done = True

    # -- helpers ------------------------------------------------------------------------
    def _draw_knot(self) -> tuple[float, float, float]:
        if self.cfg.disturbance_std == 0.0:
            return (0.0, 0.0, 0.0)
        d = self.np_random.normal(0.0, self.cfg.disturbance_std, size=3)
        return (float(d[0]), float(d[1]), float(d[2]))

    @staticmethod
    def _validate_state(state: Any, dry_mass: float) -> tuple[float, ...]:
        try:
            arr = np.asarray(state, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"reset state must be 7 numbers, got {state!r}") from exc
        if arr.shape != (7,):
            raise ValueError(
                f"reset state must have shape (7,) [x_i, x_j, x_k, v_i, v_j, v_k, m], "
                f"got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"reset state must be finite, got {arr}")
        if arr[2] <= 0:
            raise ValueError(f"reset altitude x_k must be > 0 m, got {arr[2]}")
        if arr[6] <= dry_mass:
            raise ValueError(f"reset mass must exceed the dry mass {dry_mass} kg, got {arr[6]}")
        return tuple(float(v) for v in arr)

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"state"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: ['state']")
        if "state" in options:
            state = self._validate_state(options["state"], self.cfg.dry_mass)
        else:
            draw = self.np_random.uniform(self.cfg.init_low, self.cfg.init_high)
            state = tuple(float(v) for v in draw)
        self._state = state
        self._m0 = state[6]
        self._t = 0
        self._knot0 = self._draw_knot()
        self._knot1 = self._draw_knot()
        self._min_range = _norm3(state[0], state[1], state[2], math.sqrt)
        self._done = False
        arr = np.array(state)
        return scale_state(arr, self._scale), {"state": arr}

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        try:
            a = operator.index(action)
        except TypeError:
            a = None
        if a is None or not 0 <= a < N_ACTIONS:
            raise ValueError(f"invalid action {action!r}: expected an integer in [0, {N_ACTIONS})")
        cfg = self.cfg
        thrust = THRUST_ROWS[a]
        advance, u0, u1 = knot_schedule(self._t, cfg.disturbance_period)
        if advance:
            self._knot0, self._knot1 = self._knot1, self._draw_knot()
        f0 = _lerp(self._knot0, self._knot1, u0)
        f1 = _lerp(self._knot0, self._knot1, u1)
        s0 = self._state
        s1 = _integrate(s0, thrust, f0, f1, cfg.dt, cfg.rk4_substeps, cfg.gravity, self._isp_g0)
        self._t += 1
        code, self._min_range = end_of_step(s1, self._min_range, self._t, cfg, dyn.SCALAR_OPS)
        landed = False
        if code == TOUCHDOWN:
            s1 = touchdown(s0, s1, thrust, f0, f1, cfg, dyn.SCALAR_OPS)
            landed = landing_indicator(s1, cfg, dyn.SCALAR_OPS)
        self._state = s1

        vt = dyn.target_velocity(s1[0:3], s1[3:6], dyn.SCALAR_OPS, **self._tkw)
        tr, ef, co, bo = dyn.reward_terms(
            s1[3:6], vt, thrust, 1.0 if landed else 0.0, dyn.SCALAR_OPS, **self._rkw
        )
        reward = tr + ef + co + bo
        # The registered TimeLimit truncates at the same step; the environment knows the
        # limit too (TIME_LIMIT) so that the end-of-episode info is complete when reached.
        terminated = code != RUNNING and code != TIME_LIMIT
        truncated = code == TIME_LIMIT
        arr = np.array(s1)
        info = {
            "state": arr,
            "thrust": np.array(thrust),
            "reward_terms": {"tracking": tr, "effort": ef, "constant": co, "landing_bonus": bo},
        }
        if code != RUNNING:
            self._done = True
            info.update(episode_end_info(s1, self._m0, landed, END_REASONS[code - 1]))
        return scale_state(arr, self._scale), reward, terminated, truncated, info

    @property
    def state(self) -> np.ndarray:
        """The current unscaled state (m, m/s, kg)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return np.array(self._state)


# ---------------------------------------------------------------------------------------
# The batched core
# ---------------------------------------------------------------------------------------


class BatchedLanders:
    """N landers stepped at once with numpy; the same numbers as :class:`MarsLanderEnv`.

    Every rule (disturbance schedule, integration, termination, touchdown, landing,
    reward, observation, terminal metrics) is the function the single environment calls,
    applied to (N,) arrays. Numpy's +, *, / and sqrt are the same IEEE operations as
    Python's, so states and observations are bitwise those of the single environment; the
    reward's exp is numpy's rather than libm's (within an ulp), and the norms behind the
    end decisions square with a multiply rather than ``pow`` (within an ulp). The
    disturbance knots come from one ``numpy.random.Generator`` of shape (N, 3) draws, so a
    batch is reproducible but is not lander-for-lander the same random stream as N single
    environments; to compare with the single environment, pass the knots explicitly
    (``reset(knots=)``, ``step(next_knot=)``).
    Landers that have ended stay frozen (``done``) until :meth:`reset`.
    """

    def __init__(self, n: int, config: EnvConfig | None = None, seed: int | None = None):
        self.cfg = config if config is not None else EnvConfig()
        self.n = int(n)
        self.rng = np.random.default_rng(seed)
        self._isp_g0 = self.cfg.isp * self.cfg.g0
        self._scale = np.asarray(self.cfg.state_scale, dtype=np.float64)
        self._tkw = dyn.target_velocity_args(self.cfg)
        self._rkw = dyn.reward_args(self.cfg)

    def _draw_knots(self) -> np.ndarray:
        if self.cfg.disturbance_std == 0.0:
            return np.zeros((self.n, 3))
        return self.rng.normal(0.0, self.cfg.disturbance_std, size=(self.n, 3))

    def reset(self, states: np.ndarray | None = None, knots: np.ndarray | None = None):
        """Start all landers from ``states`` (N, 7) or Table 1 draws; returns observations.

        ``knots`` (2, N, 3) replaces the first two disturbance draws (N)."""
        if states is None:
            states = self.rng.uniform(self.cfg.init_low, self.cfg.init_high, size=(self.n, 7))
        states = np.array(states, dtype=np.float64)
        if states.shape != (self.n, 7) or not np.all(np.isfinite(states)):
            raise ValueError(f"states must be finite with shape ({self.n}, 7)")
        self.s = states
        self.m0 = states[:, 6].copy()
        self.t = 0
        self.knot0 = self._draw_knots() if knots is None else np.array(knots[0], dtype=float)
        self.knot1 = self._draw_knots() if knots is None else np.array(knots[1], dtype=float)
        self.min_range = _norm3(states[:, 0], states[:, 1], states[:, 2], np.sqrt)
        self.done = np.zeros(self.n, dtype=bool)
        self.landed = np.zeros(self.n, dtype=bool)
        self.end_reason = np.full(self.n, "", dtype=object)
        return scale_state(self.s, self._scale)

    def step(self, actions: np.ndarray, next_knot: np.ndarray | None = None):
        """Step every running lander; returns (obs, reward, terminated, done).

        ``next_knot`` (N, 3) replaces the random draw made every ``disturbance_period``
        steps, for tests against the single environment. Rewards of finished landers are 0;
        ``terminated`` is True only for the landers that terminated at this step.
        """
        cfg = self.cfg
        actions = np.asarray(actions)
        if actions.shape != (self.n,):
            raise ValueError(f"actions must have shape ({self.n},), got {actions.shape}")
        thrust = action_to_thrust(actions)
        advance, u0, u1 = knot_schedule(self.t, cfg.disturbance_period)
        if advance:
            self.knot0 = self.knot1
            self.knot1 = self._draw_knots() if next_knot is None else np.asarray(next_knot, float)
        k0, k1 = tuple(self.knot0.T), tuple(self.knot1.T)
        f0, f1 = _lerp(k0, k1, u0), _lerp(k0, k1, u1)
        s0 = self.s
        T = tuple(thrust.T)
        s1 = np.array(
            _integrate(tuple(s0.T), T, f0, f1, cfg.dt, cfg.rk4_substeps, cfg.gravity, self._isp_g0)
        ).T
        self.t += 1
        running = ~self.done
        code, min_range = end_of_step(tuple(s1.T), self.min_range, self.t, cfg, dyn.NUMPY_OPS)
        code = np.where(running, code, RUNNING)
        down = code == TOUCHDOWN
        if np.any(down):
            idx = np.flatnonzero(down)

            def rows(cols):
                return tuple(c[idx] for c in cols)

            sd = touchdown(
                tuple(s0[idx].T), tuple(s1[idx].T), rows(T), rows(f0), rows(f1), cfg, dyn.NUMPY_OPS
            )
            s1[idx] = np.array(sd).T
        landed = down & landing_indicator(tuple(s1.T), cfg, dyn.NUMPY_OPS)
        self.min_range = np.where(running, min_range, self.min_range)
        s1 = np.where(running[:, None], s1, s0)
        vt = dyn.target_velocity(
            tuple(s1[:, :3].T), tuple(s1[:, 3:6].T), dyn.NUMPY_OPS, **self._tkw
        )
        terms = dyn.reward_terms(
            tuple(s1[:, 3:6].T), vt, T, landed.astype(float), dyn.NUMPY_OPS, **self._rkw
        )
        reward = np.where(running, sum(terms), 0.0)
        ended = code != RUNNING
        terminated = ended & (code != TIME_LIMIT)
        self.end_reason[ended] = _REASON_OF_CODE[code[ended]]
        self.landed |= landed
        self.done |= ended
        self.s = s1
        return scale_state(s1, self._scale), reward, terminated, self.done.copy()

    def end_metrics(self) -> dict[str, np.ndarray]:
        """Terminal metrics per lander (same keys as the single environment's end ``info``)."""
        metrics = terminal_metrics(tuple(self.s.T), self.m0, np.hypot)
        metrics["k_velocity"] = metrics["k_velocity"].copy()  # a column view of self.s
        return {
            **metrics,
            "landed": self.landed.copy(),
            "end_reason": self.end_reason.copy(),
        }


#: END_REASONS by code, "" for RUNNING (the batched core's per-lander record).
_REASON_OF_CODE = np.array(("", *END_REASONS), dtype=object)


def register() -> None:
    """Register ``lander/MarsLander-v0`` with its 600-step time limit (idempotent)."""
    if "lander/MarsLander-v0" not in gym.registry:
        gym.register(
            id="lander/MarsLander-v0",
            entry_point="lander.sim.env:MarsLanderEnv",
            max_episode_steps=_DEFAULT.max_steps,
        )
