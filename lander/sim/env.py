"""The 3-DOF Mars powered-descent environment of paper section 3.1 (equations 15-26).

Two implementations share :mod:`lander.sim.dynamics` (each equation written once):

* :class:`MarsLanderEnv`, a ``gymnasium.Env`` whose hot path works on Python floats
  (a 7-element numpy array costs more per operation than the arithmetic it holds);
* :class:`BatchedLanders`, a numpy core that steps N landers at once, for evaluation
  sweeps and benchmarks, equal to the single environment to 1e-9.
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
_THRUST_ROWS = [tuple(float(c) for c in row) for row in THRUST_TABLE]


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


def scale_state(state: np.ndarray, cfg: EnvConfig = _DEFAULT) -> np.ndarray:
    """Observation of equations 25-26: the state times s_scale, as float32."""
    return (np.asarray(state, dtype=np.float64) * np.asarray(cfg.state_scale)).astype(np.float32)


def _reward_kwargs(cfg: EnvConfig) -> dict[str, Any]:
    return dict(
        alpha=cfg.alpha, beta=cfg.beta, eta=cfg.eta, kappa=cfg.kappa, thrust_max=cfg.thrust_max
    )


END_REASONS = ("touchdown", "out_of_fuel", "climb_away", "time_limit")

_TOUCHDOWN_NEWTON_ITERATIONS = 4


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
    behaves the same). ``info["end_reason"]`` names the reason. At the end of an episode,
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
        self._scale = tuple(float(s) for s in cfg.state_scale)
        self._tkw = dyn.target_velocity_args(cfg)
        self._rkw = _reward_kwargs(cfg)
        self._state: tuple[float, ...] | None = None
        self._done = True

    # -- helpers ------------------------------------------------------------------------
    def _draw_knot(self) -> tuple[float, float, float]:
        if self.cfg.disturbance_std == 0.0:
            return (0.0, 0.0, 0.0)
        d = self.np_random.normal(0.0, self.cfg.disturbance_std, size=3)
        return (float(d[0]), float(d[1]), float(d[2]))

    def _obs(self, s: tuple[float, ...]) -> np.ndarray:
        sc = self._scale
        return np.array([s[i] * sc[i] for i in range(7)], dtype=np.float32)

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
        self._min_range = math.sqrt(state[0] ** 2 + state[1] ** 2 + state[2] ** 2)
        self._done = False
        return self._obs(state), {"state": np.array(state)}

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
        thrust = _THRUST_ROWS[a]
        period = cfg.disturbance_period
        phase = self._t % period
        if phase == 0 and self._t > 0:
            self._knot0, self._knot1 = self._knot1, self._draw_knot()
        k0, k1 = self._knot0, self._knot1
        u0, u1 = phase / period, (phase + 1) / period
        f0 = tuple(p + (q - p) * u0 for p, q in zip(k0, k1, strict=True))
        f1 = tuple(p + (q - p) * u1 for p, q in zip(k0, k1, strict=True))
        s0 = self._state
        s1 = _integrate(s0, thrust, f0, f1, cfg.dt, cfg.rk4_substeps, cfg.gravity, self._isp_g0)
        self._t += 1

        end_reason = None
        landed = False
        if s1[2] <= 0.0:
            s1 = _touchdown(s0, s1, thrust, f0, f1, cfg, self._isp_g0)
            end_reason = "touchdown"
            landed = (
                math.sqrt(s1[0] ** 2 + s1[1] ** 2 + s1[2] ** 2) < cfg.x_lim
                and math.sqrt(s1[3] ** 2 + s1[4] ** 2 + s1[5] ** 2) < cfg.v_lim
            )
        elif s1[6] <= cfg.dry_mass:
            end_reason = "out_of_fuel"
        else:
            rng_ = math.sqrt(s1[0] ** 2 + s1[1] ** 2 + s1[2] ** 2)
            if rng_ < self._min_range:
                self._min_range = rng_
            elif rng_ > self._min_range + cfg.climb_margin:
                end_reason = "climb_away"
        self._state = s1

        vt = dyn.target_velocity(s1[0:3], s1[3:6], dyn.SCALAR_OPS, **self._tkw)
        tr, ef, co, bo = dyn.reward_terms(
            s1[3:6], vt, thrust, 1.0 if landed else 0.0, dyn.SCALAR_OPS, **self._rkw
        )
        reward = tr + ef + co + bo
        terminated = end_reason is not None
        info = {
            "state": np.array(s1),
            "thrust": np.array(thrust),
            "reward_terms": {"tracking": tr, "effort": ef, "constant": co, "landing_bonus": bo},
        }
        # The registered TimeLimit truncates at the same step; the environment knows the
        # limit too so that the end-of-episode info is complete when it is reached.
        truncated = not terminated and self._t >= cfg.max_steps
        if truncated:
            end_reason = "time_limit"
        if end_reason is not None:
            self._done = True
            info.update(episode_end_info(s1, self._m0, landed, end_reason))
        return self._obs(s1), reward, terminated, truncated, info

    @property
    def state(self) -> np.ndarray:
        """The current unscaled state (m, m/s, kg)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return np.array(self._state)


def episode_end_info(s, m0: float, landed: bool, end_reason: str) -> dict[str, Any]:
    """The end-of-episode entries of ``info`` (fuel in kg, norms in m and m/s)."""
    return {
        "end_reason": end_reason,
        "landed": bool(landed),
        "fuel_used": float(m0 - s[6]),
        "ij_position": float(math.hypot(s[0], s[1])),
        "ij_velocity": float(math.hypot(s[3], s[4])),
        "k_velocity": float(s[5]),
    }


def _integrate(s, thrust, f0, f1, dt, substeps, gravity_k, isp_g0):
    if substeps == 1:
        return dyn.rk4_step(s, thrust, f0, f1, dt, gravity_k, isp_g0)
    h = dt / substeps
    for n in range(substeps):
        a = tuple(p + (q - p) * (n / substeps) for p, q in zip(f0, f1, strict=True))
        b = tuple(p + (q - p) * ((n + 1) / substeps) for p, q in zip(f0, f1, strict=True))
        s = dyn.rk4_step(s, thrust, a, b, h, gravity_k, isp_g0)
    return s


def _touchdown(s0, s1, thrust, f0, f1, cfg: EnvConfig, isp_g0: float):
    """Integrate from s0 to the ground crossing inside the step (Newton on the step length).

    The crossing fraction theta solves x_k(theta dt) = 0 where x_k(.) is the same RK4
    integration over a shortened step; d x_k / d theta = v_k dt. A fixed number of Newton
    iterations from the linear interpolation keeps single and batched cores identical.
    """
    theta = s0[2] / (s0[2] - s1[2])
    s = s1
    for _ in range(_TOUCHDOWN_NEWTON_ITERATIONS):
        fe = tuple(p + (q - p) * theta for p, q in zip(f0, f1, strict=True))
        s = _integrate(s0, thrust, f0, fe, theta * cfg.dt, cfg.rk4_substeps, cfg.gravity, isp_g0)
        slope = s[5] * cfg.dt
        if slope >= 0.0:
            break
        theta = min(max(theta - s[2] / slope, 0.0), 1.0)
    fe = tuple(p + (q - p) * theta for p, q in zip(f0, f1, strict=True))
    s = _integrate(s0, thrust, f0, fe, theta * cfg.dt, cfg.rk4_substeps, cfg.gravity, isp_g0)
    # the residual altitude is ~1e-12 m; the lander is on the ground
    return (s[0], s[1], 0.0, s[3], s[4], s[5], s[6])


# ---------------------------------------------------------------------------------------
# The batched core
# ---------------------------------------------------------------------------------------


class BatchedLanders:
    """N landers stepped at once with numpy; the same numbers as :class:`MarsLanderEnv`.

    The disturbance knots come from one ``numpy.random.Generator`` of shape (N, 3) draws,
    so a batch is reproducible but is not lander-for-lander the same random stream as N
    single environments; to compare with the single environment, pass the knots
    explicitly with :meth:`step` (``knots=``).
    Landers that have ended stay frozen (``done``) until :meth:`reset`.
    """

    def __init__(self, n: int, config: EnvConfig | None = None, seed: int | None = None):
        self.cfg = config if config is not None else EnvConfig()
        self.n = int(n)
        self.rng = np.random.default_rng(seed)
        self._isp_g0 = self.cfg.isp * self.cfg.g0
        self._scale = np.asarray(self.cfg.state_scale)
        self._tkw = dyn.target_velocity_args(self.cfg)
        self._rkw = _reward_kwargs(self.cfg)

    def _draw_knots(self) -> np.ndarray:
        if self.cfg.disturbance_std == 0.0:
            return np.zeros((self.n, 3))
        return self.rng.normal(0.0, self.cfg.disturbance_std, size=(self.n, 3))

    def reset(self, states: np.ndarray | None = None, knots: np.ndarray | None = None):
        """Start all landers from ``states`` (N, 7) or Table 1 draws; returns observations."""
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
        self.min_range = np.linalg.norm(states[:, :3], axis=1)
        self.done = np.zeros(self.n, dtype=bool)
        self.landed = np.zeros(self.n, dtype=bool)
        self.end_reason = np.full(self.n, "", dtype=object)
        return (self.s * self._scale).astype(np.float32)

    def step(self, actions: np.ndarray, next_knot: np.ndarray | None = None):
        """Step every running lander; returns (obs, reward, terminated, done).

        ``next_knot`` (N, 3) replaces the random draw made every ``disturbance_period``
        steps, for tests against the single environment. Rewards of finished landers are 0.
        """
        cfg = self.cfg
        actions = np.asarray(actions)
        if actions.shape != (self.n,):
            raise ValueError(f"actions must have shape ({self.n},), got {actions.shape}")
        thrust = action_to_thrust(actions)
        period = cfg.disturbance_period
        phase = self.t % period
        if phase == 0 and self.t > 0:
            self.knot0 = self.knot1
            self.knot1 = self._draw_knots() if next_knot is None else np.asarray(next_knot, float)
        u0, u1 = phase / period, (phase + 1) / period
        f0 = self.knot0 + (self.knot1 - self.knot0) * u0
        f1 = self.knot0 + (self.knot1 - self.knot0) * u1
        s0 = self.s
        T = tuple(thrust.T)
        F0, F1 = tuple(f0.T), tuple(f1.T)
        s1 = np.array(
            _integrate(tuple(s0.T), T, F0, F1, cfg.dt, cfg.rk4_substeps, cfg.gravity, self._isp_g0)
        ).T
        self.t += 1
        running = ~self.done
        down = running & (s1[:, 2] <= 0.0)
        if np.any(down):
            idx = np.flatnonzero(down)
            sd = self._touchdown(s0[idx], s1[idx], thrust[idx], f0[idx], f1[idx])
            s1[idx] = sd
        landed = down & (np.linalg.norm(s1[:, :3], axis=1) < cfg.x_lim)
        landed &= np.linalg.norm(s1[:, 3:6], axis=1) < cfg.v_lim
        fuel_out = running & ~down & (s1[:, 6] <= cfg.dry_mass)
        rng_ = np.linalg.norm(s1[:, :3], axis=1)
        climb = running & ~down & ~fuel_out & (rng_ > self.min_range + cfg.climb_margin)
        self.min_range = np.where(running & ~down, np.minimum(self.min_range, rng_), self.min_range)
        s1 = np.where(running[:, None], s1, s0)
        vt = dyn.target_velocity(
            tuple(s1[:, :3].T), tuple(s1[:, 3:6].T), dyn.NUMPY_OPS, **self._tkw
        )
        terms = dyn.reward_terms(
            tuple(s1[:, 3:6].T), vt, T, landed.astype(float), dyn.NUMPY_OPS, **self._rkw
        )
        reward = np.where(running, sum(terms), 0.0)
        terminated = down | fuel_out | climb
        self.end_reason[down] = "touchdown"
        self.end_reason[fuel_out] = "out_of_fuel"
        self.end_reason[climb] = "climb_away"
        timeout = running & ~terminated & (self.t >= cfg.max_steps)
        self.end_reason[timeout] = "time_limit"
        self.landed |= landed
        self.done |= terminated | timeout
        self.s = s1
        return (s1 * self._scale).astype(np.float32), reward, terminated, self.done.copy()

    def _touchdown(self, s0, s1, thrust, f0, f1):
        cfg = self.cfg
        theta = s0[:, 2] / (s0[:, 2] - s1[:, 2])
        S0, T, F0 = tuple(s0.T), tuple(thrust.T), tuple(f0.T)
        active = np.ones(len(theta), dtype=bool)
        for _ in range(_TOUCHDOWN_NEWTON_ITERATIONS):
            fe = tuple((f0 + (f1 - f0) * theta[:, None]).T)
            s = np.array(
                _integrate(
                    S0, T, F0, fe, theta * cfg.dt, cfg.rk4_substeps, cfg.gravity, self._isp_g0
                )
            ).T
            slope = s[:, 5] * cfg.dt
            active &= slope < 0.0
            step = np.where(active, s[:, 2] / np.where(active, slope, -1.0), 0.0)
            theta = np.clip(theta - step, 0.0, 1.0)
        fe = tuple((f0 + (f1 - f0) * theta[:, None]).T)
        s = np.array(
            _integrate(S0, T, F0, fe, theta * cfg.dt, cfg.rk4_substeps, cfg.gravity, self._isp_g0)
        ).T
        s[:, 2] = 0.0
        return s

    def end_metrics(self) -> dict[str, np.ndarray]:
        """Terminal metrics per lander (same keys as the single environment's end ``info``)."""
        return {
            "fuel_used": self.m0 - self.s[:, 6],
            "ij_position": np.hypot(self.s[:, 0], self.s[:, 1]),
            "ij_velocity": np.hypot(self.s[:, 3], self.s[:, 4]),
            "k_velocity": self.s[:, 5].copy(),
            "landed": self.landed.copy(),
            "end_reason": self.end_reason.copy(),
        }


def register() -> None:
    """Register ``lander/MarsLander-v0`` with its 600-step time limit (idempotent)."""
    if "lander/MarsLander-v0" not in gym.registry:
        gym.register(
            id="lander/MarsLander-v0",
            entry_point="lander.sim.env:MarsLanderEnv",
            max_episode_steps=_DEFAULT.max_steps,
        )
