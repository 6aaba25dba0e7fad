"""The optimal-control problem that yields one demonstration (paper section 2.2).

For one initial state the lander is flown to the site under the *nominal* dynamics of
equations 15-17 (no disturbance, F_env = 0). The problem is transcribed by multiple
shooting: the free final time t_f is split into ``n_intervals`` equal intervals, the thrust
is constant on each (a zero-order hold, like the environment's discrete actions) and each
interval is integrated with ``substeps`` steps of :func:`lander.sim.dynamics.rk4_step`, called
on CasADi symbols, so the plan and the environment share one statement of the equations.

Two objectives are available:

* ``'shaped'`` (default): the continuous-time analogue of the tracking and effort terms of
  eq 18, integrated over time and expressed per 0.2 s control step,

      J = sum_n dt_n / dt_env * ( |alpha| sqrt(||v - v_targ||^2 + eps_t^2)
                                + |beta| sqrt(||F / F_max||^2 + eps_e^2) ),

  with v_targ of eqs 19-24 (:func:`lander.sim.dynamics.target_velocity`) and the terms of
  :func:`lander.sim.dynamics.reward_terms`, sampled at the end of each RK4 substep and averaged
  over the interval (the environment rewards the state *after* a step with the thrust held
  during it). The constant eta and the bonus kappa are not part of the cost: t_f is bounded
  and the touchdown is a constraint. The smoothing eps_t (m/s, also the norm smoothing of
  eqs 19-21) and eps_e make the norms differentiable at zero; with 1e-3 only about half of
  the Table 1 problems converged, with 0.05 / 0.01 all did.
* ``'min_fuel'``: J = (1 / 100 kg) * sum_n dt_n * sum_axes sqrt(F^2 + (eps_e F_max)^2) /
  (I_sp g_0), the fuel of eq 17 with a smoothed absolute value. Its plans are bang-bang.

Boundary conditions: the state at t = 0 is the given one; at t_f the lander is at the site,
x = (0, 0, 0) m, with v_ij = 0 and v_k = -touchdown_speed (m/s). Path constraints: altitude
x_k >= 0 and mass >= the dry mass at every node, and per axis |F_i| <= c_i F_i^max,
|F_j| <= c_j F_j^max, 0 <= F_k <= c_k F_k^max with c = ``thrust_margin``.

Decision variables are scaled to order one: positions in km, velocities in 100 m/s, mass
in 1000 kg, thrust in 10 kN and t_f in 10 s, which IPOPT's Newton steps need to be well
conditioned across the four orders of magnitude of the raw units.

IPOPT's return status is always checked; a failed solve is returned as an
:class:`OCPResult` with ``success=False``, never raised.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lander.config import DemoConfig, EnvConfig
from lander.sim import dynamics as dyn

#: Scale of each state component in the decision variables: km, 100 m/s, 1000 kg.
STATE_SCALE = np.array([1000.0, 1000.0, 1000.0, 100.0, 100.0, 100.0, 1000.0])
#: Scale of each thrust component (N): 10 kN.
THRUST_SCALE = 10_000.0
#: Scale of the final time (s).
TIME_SCALE = 10.0
#: Scale of the min-fuel objective (kg), so that J is of order a few.
FUEL_SCALE = 100.0

OBJECTIVES = ("shaped", "min_fuel")


def ipopt_options(demo_cfg: DemoConfig) -> dict[str, Any]:
    """IPOPT's options from the ``demos`` config (the solver settings are documented choices
    there), plus the silent-output settings, which change nothing but the log."""
    return {
        "linear_solver": demo_cfg.ipopt_linear_solver,
        "max_iter": demo_cfg.ipopt_max_iter,
        "tol": demo_cfg.ipopt_tol,
        "acceptable_tol": demo_cfg.ipopt_acceptable_tol,
        "acceptable_iter": demo_cfg.ipopt_acceptable_iter,
        "mu_strategy": demo_cfg.ipopt_mu_strategy,
        "mu_init": demo_cfg.ipopt_mu_init,
        "print_level": 0,
        "sb": "yes",
    }


@dataclass
class OCPResult:
    """The outcome of one solve; arrays are in SI units (m, m/s, kg, N, s).

    ``states`` (n + 1, 7) are the shooting nodes at ``times`` (n + 1,); ``thrusts`` (n, 3)
    is the thrust held on each interval. When ``success`` is False the arrays hold IPOPT's
    last iterate (useful for diagnosis only) and ``status`` names the reason.
    """

    success: bool
    status: str
    objective: str
    tf: float
    times: np.ndarray
    states: np.ndarray
    thrusts: np.ndarray
    cost: float
    solve_time: float
    iterations: int
    substeps: int
    env_config: EnvConfig = field(repr=False)
    attempts: int = 1

    @property
    def n_intervals(self) -> int:
        """Number of shooting intervals."""
        return len(self.thrusts)

    @property
    def fuel(self) -> float:
        """Propellant used by the plan (kg): m(0) - m(t_f)."""
        return float(self.states[0, 6] - self.states[-1, 6])

    def thrust_at(self, t: float) -> np.ndarray:
        """The plan's thrust (N) held at time ``t`` (s); zero-order hold, clamped to [0, t_f)."""
        n = self.n_intervals
        k = min(max(int(math.floor(t / (self.tf / n))), 0), n - 1)
        return self.thrusts[k].copy()

    def mean_thrust(self, t0: float, t1: float) -> np.ndarray:
        """The plan's thrust (N) averaged over [t0, t1] (s), t1 > t0, clamped to [0, t_f].

        A control step of the environment (0.2 s) generally straddles an interval boundary
        of the plan (t_f / n is not a multiple of 0.2 s); the average gives the impulse the
        plan delivers over the step exactly.
        """
        h = self.tf / self.n_intervals
        a, b = min(max(t0, 0.0), self.tf), min(max(t1, 0.0), self.tf)
        if b <= a:
            return self.thrust_at(t0)
        total = np.zeros(3)
        k = min(int(a // h), self.n_intervals - 1)
        while a < b - 1e-12 and k < self.n_intervals:
            end = min(b, (k + 1) * h)
            total += self.thrusts[k] * (end - a)
            a = end
            k += 1
        return total / (min(max(t1, 0.0), self.tf) - min(max(t0, 0.0), self.tf))

    def state_at(self, t: float) -> np.ndarray:
        """The plan's state at time ``t`` (s), integrated from the preceding node.

        Integrates the same RK4 transcription the solver used (``substeps`` steps per
        interval, scaled to the partial interval), so it is exact for the plan rather than a
        linear interpolation of the nodes. Beyond t_f the plan is continued at constant
        velocity (0, 0, v_k(t_f)) from the site.
        """
        cfg = self.env_config
        if t >= self.tf:
            s = self.states[-1].copy()
            s[0:3] += s[3:6] * (t - self.tf)
            return s
        h = self.tf / self.n_intervals
        k = min(max(int(math.floor(t / h)), 0), self.n_intervals - 1)
        tau = t - k * h
        s = tuple(float(c) for c in self.states[k])
        if tau <= 0.0:
            return np.array(s)
        u = tuple(float(c) for c in self.thrusts[k])
        zero = (0.0, 0.0, 0.0)
        n_sub = max(1, math.ceil(self.substeps * tau / h))
        for _ in range(n_sub):
            s = dyn.rk4_step(s, u, zero, zero, tau / n_sub, cfg.gravity, cfg.isp * cfg.g0)
        return np.array(s)

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars of the solve."""
        return {
            "success": self.success,
            "status": self.status,
            "objective": self.objective,
            "tf": self.tf,
            "cost": self.cost,
            "fuel": self.fuel,
            "solve_time": self.solve_time,
            "iterations": self.iterations,
            "attempts": self.attempts,
        }


class LandingOCP:
    """The transcribed problem for one configuration, built once and solved per state.

    The initial state is a parameter of the CasADi ``Opti`` problem, so the NLP (its
    expression graph, derivatives and IPOPT instance) is built once and reused for every
    initial condition. Results do not depend on what was solved before: every solve sets
    the full primal initial guess and IPOPT computes its own initial multipliers.

    Args:
        env_cfg: constants of the dynamics, target velocity and reward (eqs 15-24).
        demo_cfg: ``n_intervals``, ``tf_bounds`` (s), ``eps_track`` (m/s), ``eps_effort``,
            ``touchdown_speed`` (m/s) and ``thrust_margin`` (fractions of F_max).
        objective: 'shaped' or 'min_fuel'; None takes ``demo_cfg.objective``.
        substeps: RK4 steps per shooting interval.
        ipopt: IPOPT options overriding :func:`ipopt_options` of ``demo_cfg``.
    """

    def __init__(
        self,
        env_cfg: EnvConfig,
        demo_cfg: DemoConfig,
        objective: str | None = None,
        substeps: int = 1,
        ipopt: dict[str, Any] | None = None,
    ):
        import casadi as ca

        objective = demo_cfg.objective if objective is None else objective
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        lo, hi = demo_cfg.tf_bounds
        if not 0.0 < lo <= hi:
            raise ValueError(f"tf_bounds must satisfy 0 < low <= high, got {demo_cfg.tf_bounds}")
        self.env_cfg = env_cfg
        self.demo_cfg = demo_cfg
        self.objective = objective
        self.substeps = int(substeps)
        self.n = n = int(demo_cfg.n_intervals)
        self.f_max = np.asarray(env_cfg.thrust_max, dtype=float)
        margin = np.asarray(demo_cfg.thrust_margin, dtype=float)
        self.u_hi = margin * self.f_max
        self.u_lo = np.array([-self.u_hi[0], -self.u_hi[1], 0.0])

        # map over all intervals at once: one call node in the graph instead of n
        interval_all = self._interval_functions(ca).map(n)

        opti = ca.Opti()
        X = opti.variable(7, n + 1)  # scaled states
        U = opti.variable(3, n)  # scaled thrust
        T = opti.variable()  # t_f / TIME_SCALE
        P = opti.parameter(7)  # scaled initial state
        dt = T * TIME_SCALE / n
        dt_row = ca.repmat(dt, 1, n)

        x_next, costs = interval_all(X[:, :-1], U, dt_row)
        opti.subject_to(X[:, 1:] == x_next)
        opti.subject_to(X[:, 0] == P)
        # touchdown at the site: x = 0, v_ij = 0, v_k = -touchdown_speed (m/s)
        td = -demo_cfg.touchdown_speed / STATE_SCALE[5]
        opti.subject_to(X[0:5, n] == 0.0)
        opti.subject_to(X[5, n] == td)
        # no node below ground, and propellant left (mass above the dry mass)
        opti.subject_to(X[2, 1:n] >= 0.0)
        opti.subject_to(X[6, :] >= env_cfg.dry_mass / STATE_SCALE[6])
        for a in range(3):
            opti.subject_to(
                opti.bounded(self.u_lo[a] / THRUST_SCALE, U[a, :], self.u_hi[a] / THRUST_SCALE)
            )
        opti.subject_to(opti.bounded(lo / TIME_SCALE, T, hi / TIME_SCALE))
        opti.minimize(ca.sum2(costs))

        options = {**ipopt_options(demo_cfg), **(ipopt or {})}
        # expand: evaluate the NLP as SX (scalar graph), several times faster than MX
        opti.solver("ipopt", {"expand": True, "print_time": False}, options)
        self._opti, self._X, self._U, self._T, self._P = opti, X, U, T, P

    # -- construction -------------------------------------------------------------------
    def _interval_functions(self, ca):
        """CasADi Function of one interval: (scaled state, scaled thrust, dt) -> (next, cost).

        The running cost is sampled at the end of every RK4 substep (the environment
        rewards the state *after* a step, with the thrust held during it) and averaged, so
        the quadrature resolves the interval as finely as the integration does.
        """
        env = self.env_cfg
        isp_g0 = env.isp * env.g0
        xs = ca.SX.sym("xs", 7)
        us = ca.SX.sym("us", 3)
        h = ca.SX.sym("dt")
        s = tuple(xs[i] * STATE_SCALE[i] for i in range(7))
        u = tuple(us[i] * THRUST_SCALE for i in range(3))
        zero = (0.0, 0.0, 0.0)
        rate = 0.0
        for _ in range(self.substeps):
            # nominal conditions: F_env = 0 (eq 16) in both knots of the linear disturbance
            s = dyn.rk4_step(s, u, zero, zero, h / self.substeps, env.gravity, isp_g0)
            rate = rate + self._cost_rate(ca, s, u)
        x_next = ca.vertcat(*[s[i] / STATE_SCALE[i] for i in range(7)])
        cost = h * rate / self.substeps
        return ca.Function("interval", [xs, us, h], [x_next, cost])

    def _cost_rate(self, ca, s, u):
        """Running cost per second at state ``s`` (SI) with thrust ``u`` (N)."""
        env, demo = self.env_cfg, self.demo_cfg
        if self.objective == "min_fuel":
            e = [demo.eps_effort * fm for fm in env.thrust_max]
            fuel_rate = sum(ca.sqrt(u[a] * u[a] + e[a] * e[a]) for a in range(3))
            return fuel_rate / (env.isp * env.g0) / FUEL_SCALE  # eq 17, smoothed abs
        vt = dyn.target_velocity(
            s[0:3],
            s[3:6],
            dyn.casadi_ops(),
            **dyn.target_velocity_args(env),
            norm_eps=demo.eps_track,
        )
        tracking, effort, _, _ = dyn.reward_terms(
            s[3:6],
            vt,
            u,
            0.0,
            dyn.casadi_ops(),
            **dyn.reward_args(env),
            eps_track=demo.eps_track,
            eps_effort=demo.eps_effort,
        )
        # reward per 0.2 s step -> per second; alpha and beta are negative (penalties) and
        # the cost is their magnitude
        return -(tracking + effort) / env.dt

    # -- solving ------------------------------------------------------------------------
    def initial_guess(
        self, x0: np.ndarray, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Straight-line guess: states (n + 1, 7), thrusts (n, 3) in SI units, t_f (s).

        Position moves linearly from x0 to the site and velocity linearly from v0 to the
        touchdown velocity; the thrust is the constant one that produces that velocity
        change against gravity, m0 (dv / t_f - g), and mass falls linearly by the fuel
        that thrust would burn. t_f ~ 2 x_k / (|v_k| + v_touchdown), the time of a uniform
        deceleration. With ``rng`` the guess is perturbed (t_f by x U(0.7, 1.3), thrust by
        +-15% of F_max) for a retry.
        """
        env, demo = self.env_cfg, self.demo_cfg
        n = self.n
        lo, hi = demo.tf_bounds
        td = demo.touchdown_speed
        tf = 2.0 * x0[2] / (abs(x0[5]) + td) if x0[5] < 0 else 0.5 * (lo + hi)
        if rng is not None:
            tf *= rng.uniform(0.7, 1.3)
        tf = float(np.clip(tf, lo, hi))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        vf = np.array([0.0, 0.0, -td])
        g = np.array([0.0, 0.0, env.gravity])
        u = x0[6] * ((vf - x0[3:6]) / tf - g)
        u = np.broadcast_to(u, (n, 3)).copy()
        if rng is not None:
            u += rng.uniform(-0.15, 0.15, size=(n, 3)) * self.f_max
        u = np.clip(u, self.u_lo, self.u_hi)
        fuel = np.abs(u[0]).sum() * tf / (env.isp * env.g0)
        states = np.empty((n + 1, 7))
        states[:, 0:3] = x0[0:3] * (1.0 - s)
        states[:, 3:6] = x0[3:6] * (1.0 - s) + vf * s
        states[:, 6] = x0[6] - min(fuel, 0.9 * (x0[6] - env.dry_mass)) * s[:, 0]
        return states, u, tf

    def solve(
        self,
        x0: np.ndarray | tuple[float, ...],
        rng: np.random.Generator | None = None,
        guess: tuple[np.ndarray, np.ndarray, float] | None = None,
    ) -> OCPResult:
        """Solve from initial state ``x0`` (m, m/s, kg); never raises on solver failure.

        Args:
            x0: (x_i, x_j, x_k, v_i, v_j, v_k, m).
            rng: perturbs the straight-line initial guess (for retries); None = unperturbed.
            guess: explicit (states, thrusts, t_f) initial guess in SI units.
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (7,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be a finite 7-vector, got {x0!r}")
        states, thrusts, tf = guess if guess is not None else self.initial_guess(x0, rng)
        opti = self._opti
        opti.set_value(self._P, x0 / STATE_SCALE)
        opti.set_initial(self._X, (np.asarray(states) / STATE_SCALE).T)
        opti.set_initial(self._U, (np.asarray(thrusts) / THRUST_SCALE).T)
        opti.set_initial(self._T, tf / TIME_SCALE)
        start = time.perf_counter()
        try:
            # solve_limited returns the last iterate instead of raising on failure
            sol = opti.solve_limited()
            stats = sol.stats()
            X, U, T = sol.value(self._X), sol.value(self._U), float(sol.value(self._T))
            cost = float(sol.value(opti.f))
            status = str(stats.get("return_status", "unknown"))
            success = bool(stats.get("success", False))
            iters = int(stats.get("iter_count", -1))
        except RuntimeError as exc:
            # Opti raises even in solve_limited for some statuses (Restoration_Failed,
            # Invalid_Number_Detected); the last iterate is still in opti.debug
            elapsed = time.perf_counter() - start
            try:
                stats = opti.stats()
                dbg = opti.debug
                X, U, T = dbg.value(self._X), dbg.value(self._U), float(dbg.value(self._T))
                cost = float(dbg.value(opti.f))
            except RuntimeError:
                return self._failure(f"exception: {str(exc).splitlines()[-1][:200]}", elapsed)
            status = str(stats.get("return_status", "exception"))
            success = False
            iters = int(stats.get("iter_count", -1))
        else:
            elapsed = time.perf_counter() - start
        X = np.asarray(X).reshape(7, self.n + 1).T * STATE_SCALE
        U = np.asarray(U).reshape(3, self.n).T * THRUST_SCALE
        tf = T * TIME_SCALE
        finite = bool(np.all(np.isfinite(X)) and np.all(np.isfinite(U)) and math.isfinite(tf))
        if success and not finite:
            success, status = False, "non_finite_solution"
        return OCPResult(
            success=success,
            status=status,
            objective=self.objective,
            tf=tf,
            times=np.linspace(0.0, tf, self.n + 1),
            states=X,
            thrusts=U,
            cost=cost,
            solve_time=elapsed,
            iterations=iters,
            substeps=self.substeps,
            env_config=self.env_cfg,
        )

    def _failure(self, status: str, elapsed: float) -> OCPResult:
        n = self.n
        return OCPResult(
            success=False,
            status=status,
            objective=self.objective,
            tf=float("nan"),
            times=np.full(n + 1, np.nan),
            states=np.full((n + 1, 7), np.nan),
            thrusts=np.full((n, 3), np.nan),
            cost=float("nan"),
            solve_time=elapsed,
            iterations=-1,
            substeps=self.substeps,
            env_config=self.env_cfg,
        )


_CACHE: dict[tuple, LandingOCP] = {}


def get_problem(
    env_cfg: EnvConfig,
    demo_cfg: DemoConfig,
    objective: str | None = None,
    substeps: int = 1,
    ipopt: dict[str, Any] | None = None,
) -> LandingOCP:
    """A cached :class:`LandingOCP` for this configuration (built on first use per process)."""
    objective = demo_cfg.objective if objective is None else objective
    key = (env_cfg, demo_cfg, objective, substeps, tuple(sorted((ipopt or {}).items())))
    if key not in _CACHE:
        if len(_CACHE) > 16:  # bound the memory of long benchmark sessions
            _CACHE.clear()
        _CACHE[key] = LandingOCP(env_cfg, demo_cfg, objective, substeps, ipopt)
    return _CACHE[key]


def solve_ocp(
    x0: np.ndarray | tuple[float, ...],
    env_cfg: EnvConfig | None = None,
    demo_cfg: DemoConfig | None = None,
    *,
    objective: str | None = None,
    substeps: int = 1,
    max_retries: int | None = None,
    rng: np.random.Generator | None = None,
    ipopt: dict[str, Any] | None = None,
) -> OCPResult:
    """Solve the landing problem from ``x0``, retrying with perturbed guesses on failure.

    The first attempt uses the straight-line guess; each of up to ``max_retries`` retries
    (default ``demo_cfg.max_retries``) perturbs it with draws from ``rng`` (default
    ``numpy.random.default_rng(0)``, so a call is deterministic) and changes the barrier
    start (``demo_cfg.ipopt_retry_mu_init``, cycled; options given in ``ipopt`` take
    precedence). Returns the first
    successful result, or the last failure; ``attempts`` counts the solves.
    """
    env_cfg = EnvConfig() if env_cfg is None else env_cfg
    demo_cfg = DemoConfig() if demo_cfg is None else demo_cfg
    retries = demo_cfg.max_retries if max_retries is None else max_retries
    rng = np.random.default_rng(0) if rng is None else rng
    total = 0.0
    result = get_problem(env_cfg, demo_cfg, objective, substeps, ipopt).solve(x0)
    for attempt in range(1, retries + 2):
        total += result.solve_time
        if result.success or attempt == retries + 1:
            break
        mus = demo_cfg.ipopt_retry_mu_init
        retry_opts = {"mu_init": mus[(attempt - 1) % len(mus)], **(ipopt or {})}
        problem = get_problem(env_cfg, demo_cfg, objective, substeps, retry_opts)
        result = problem.solve(x0, rng=rng)
    result.solve_time = total
    result.attempts = attempt
    return result
