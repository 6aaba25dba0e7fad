"""Equations 15-17 (motion), 19-24 (target velocity) and the terms of 18 (reward), written
once for every backend.

Each function works component by component on whatever numbers it is given: Python floats
(the single environment's hot path), numpy arrays of shape (N,) (the batched core) or CasADi
symbols (the optimal-control problem). Only arithmetic, ``abs`` and the functions of an
``ops`` namespace are used, so the demonstrations and the environment cannot drift apart.

A state is the 7-tuple (x_i, x_j, x_k, v_i, v_j, v_k, m) in m, m/s, kg.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np


class Ops(NamedTuple):
    """The few non-arithmetic operations a backend must supply."""

    sqrt: Any
    exp: Any
    where: Any  # where(condition, a, b)


SCALAR_OPS = Ops(math.sqrt, math.exp, lambda c, a, b: a if c else b)
NUMPY_OPS = Ops(np.sqrt, np.exp, np.where)


def casadi_ops() -> Ops:
    """Operations on CasADi symbols (imported lazily: casadi is only needed for demos)."""
    import casadi as ca

    return Ops(ca.sqrt, ca.exp, ca.if_else)


def derivatives(state, thrust, f_env, gravity_k: float, isp_g0: float):
    """Right-hand side of equations 15-17.

    dx/dt = v (15); dv/dt = (F_thrust + F_env) / m + g (16) with g = (0, 0, gravity_k);
    dm/dt = -(|F_i| + |F_j| + |F_k|) / (I_sp g_0) (17).

    Args:
        state: (x_i, x_j, x_k, v_i, v_j, v_k, m) in m, m/s, kg.
        thrust: (F_i, F_j, F_k) in N.
        f_env: (D_i, D_j, D_k) disturbance force in N.
        gravity_k: k-component of gravity (N/kg), -3.72 on Mars.
        isp_g0: I_sp * g_0 (N s / kg), the exhaust velocity.
    Returns:
        The 7-tuple of time derivatives.
    """
    _, _, _, vi, vj, vk, m = state
    fi, fj, fk = thrust
    di, dj, dk = f_env
    inv_m = 1.0 / m
    return (
        vi,
        vj,
        vk,
        (fi + di) * inv_m,
        (fj + dj) * inv_m,
        (fk + dk) * inv_m + gravity_k,
        -(abs(fi) + abs(fj) + abs(fk)) / isp_g0,
    )


def rk4_step(state, thrust, f_env0, f_env1, h: float, gravity_k: float, isp_g0: float):
    """One classical Runge-Kutta step of length ``h`` (s) of equations 15-17.

    The thrust is held constant over the step (zero-order hold of the discrete action) and
    the disturbance varies linearly from ``f_env0`` at the start to ``f_env1`` at the end,
    so the mid-point stages see the exact continuous-time disturbance (its mean).
    """
    f_mid = tuple(0.5 * (a + b) for a, b in zip(f_env0, f_env1, strict=True))

    def add(s, k, c):
        return tuple(si + c * ki for si, ki in zip(s, k, strict=True))

    k1 = derivatives(state, thrust, f_env0, gravity_k, isp_g0)
    k2 = derivatives(add(state, k1, 0.5 * h), thrust, f_mid, gravity_k, isp_g0)
    k3 = derivatives(add(state, k2, 0.5 * h), thrust, f_mid, gravity_k, isp_g0)
    k4 = derivatives(add(state, k3, h), thrust, f_env1, gravity_k, isp_g0)
    c = h / 6.0
    return tuple(
        s + c * (a + 2.0 * b + 2.0 * d + e)
        for s, a, b, d, e in zip(state, k1, k2, k3, k4, strict=True)
    )


def target_velocity_args(env_cfg: Any) -> dict[str, float]:
    """The constants of eqs 19-24 from an :class:`lander.config.EnvConfig`, as the keyword
    arguments of :func:`target_velocity` (the one place that maps one onto the other)."""
    return dict(
        v0=env_cfg.v0,
        switch_altitude=env_cfg.switch_altitude,
        v_hat_offset_high=env_cfg.v_hat_offset_high,
        v_hat_offset_low=env_cfg.v_hat_offset_low,
        tau_high=env_cfg.tau_high,
        tau_low=env_cfg.tau_low,
        tgo_eps=env_cfg.tgo_eps,
    )


def target_velocity(
    x,
    v,
    ops: Ops,
    *,
    v0: float = 70.0,
    switch_altitude: float = 15.0,
    v_hat_offset_high: float = -2.0,
    v_hat_offset_low: float = -1.0,
    tau_high: float = 20.0,
    tau_low: float = 100.0,
    tgo_eps: float = 1e-6,
    norm_eps: float = 0.0,
):
    """Target velocity of equations 19-24 (m/s).

    v_targ = -v0 (r_hat / ||r_hat||) (1 - exp(-t_go / tau))                       (19)
    t_go = ||r_hat|| / ||v_hat||, guarded as ||r_hat|| / max(||v_hat||, tgo_eps)  (21)
    r_hat = x - (0, 0, 15) above 15 m, else (0, 0, x_k)                          (22)
    v_hat = v - (0, 0, -2) above 15 m, else v - (0, 0, -1)                       (23)
    tau = 20 s above 15 m, else 100 s                                             (24)

    Where ||r_hat|| = 0 the direction is undefined but the magnitude factor is zero
    (t_go = 0), so the target is zero; the division is guarded accordingly. ``norm_eps``
    smooths the norms (sqrt(.. + eps^2)) for the optimal-control problem; it is 0 in the
    environment.

    Args:
        x: (x_i, x_j, x_k) position (m). v: (v_i, v_j, v_k) velocity (m/s).
    Returns:
        (vt_i, vt_j, vt_k) in m/s.
    """
    xi, xj, xk = x
    vi, vj, vk = v
    high = xk > switch_altitude
    ri = ops.where(high, xi, 0.0 * xi)
    rj = ops.where(high, xj, 0.0 * xj)
    rk = ops.where(high, xk - switch_altitude, xk)
    off = ops.where(high, v_hat_offset_high, v_hat_offset_low)
    tau = ops.where(high, tau_high, tau_low)
    e2 = norm_eps * norm_eps
    r_norm = ops.sqrt(ri * ri + rj * rj + rk * rk + e2)
    wk = vk - off
    v_norm = ops.sqrt(vi * vi + vj * vj + wk * wk + e2)
    if ops is SCALAR_OPS:
        t_go = r_norm / max(v_norm, tgo_eps)
        if r_norm == 0.0:
            return (0.0, 0.0, 0.0)
        scale = -v0 * (1.0 - math.exp(-t_go / tau)) / r_norm
    else:
        v_guard = ops.where(v_norm > tgo_eps, v_norm, tgo_eps + 0.0 * v_norm)
        t_go = r_norm / v_guard
        r_guard = ops.where(r_norm > 0.0, r_norm, 1.0 + 0.0 * r_norm)
        scale = -v0 * (1.0 - ops.exp(-t_go / tau)) / r_guard
    return (scale * ri, scale * rj, scale * rk)


def reward_args(env_cfg: Any) -> dict[str, Any]:
    """The constants of eq 18 from an :class:`lander.config.EnvConfig`, as the keyword
    arguments of :func:`reward_terms` (the one place that maps one onto the other)."""
    return dict(
        alpha=env_cfg.alpha,
        beta=env_cfg.beta,
        eta=env_cfg.eta,
        kappa=env_cfg.kappa,
        thrust_max=env_cfg.thrust_max,
    )


def reward_terms(
    v,
    v_targ,
    thrust,
    landed,
    ops: Ops,
    *,
    alpha: float = -0.01,
    beta: float = -0.05,
    eta: float = 0.01,
    kappa: float = 10.0,
    thrust_max: tuple[float, float, float] = (10_000.0, 10_000.0, 13_000.0),
    eps_track: float = 0.0,
    eps_effort: float = 0.0,
):
    """The four terms of the reward of equation 18 (dimensionless).

    r = alpha ||v - v_targ|| + beta ||F / F_max|| + eta + kappa [landed]

    ``F / F_max`` is taken per component with F_max = (10, 10, 13) kN. ``landed`` is the
    indicator of eq 18 (on the ground, ||x|| < x_lim, ||v|| < v_lim), decided by the caller
    (a bool, or a 0/1 array). ``eps_track`` and ``eps_effort`` smooth the two norms as
    sqrt(. + eps^2) for the optimal-control problem; they are 0 in the environment.

    Returns:
        (tracking, effort, constant, bonus); their sum is the reward.
    """
    di = v[0] - v_targ[0]
    dj = v[1] - v_targ[1]
    dk = v[2] - v_targ[2]
    ui = thrust[0] / thrust_max[0]
    uj = thrust[1] / thrust_max[1]
    uk = thrust[2] / thrust_max[2]
    tracking = alpha * ops.sqrt(di * di + dj * dj + dk * dk + eps_track * eps_track)
    effort = beta * ops.sqrt(ui * ui + uj * uj + uk * uk + eps_effort * eps_effort)
    bonus = kappa * landed
    return tracking, effort, eta + 0.0 * tracking, bonus
