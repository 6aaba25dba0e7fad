"""Discrete closed-loop demonstrations and the two replay memories of EQLM (section 2.2).

An optimal plan (:mod:`lander.demos.ocp`) has continuous, piecewise-constant thrust; the agent
has 147 discrete actions (7 x 7 x 3 levels, 3.3 kN apart in i and j and 6.5 kN in k). Flying
the plan's thrust rounded to the nearest action open loop almost never lands (0 of 20 in
bench/bench_demos.py): the rounding error integrates into tens of metres of drift. A
demonstration is therefore the plan *tracked* in closed loop in the nominal environment
(F_env = 0):

    F_des(t) = F_plan(t) + m (K_p (x_plan(t) - x) + K_d (v_plan(t) - v)),
    D(t) = clip(F_des(t)),   a(t) = nearest action to D(t) + e(t - dt),
    e(t) = D(t) + e(t - dt) - F(a(t)),

a PD correction of the state error (acceleration gains times the current mass give N) and
first-order sigma-delta modulation (:class:`SigmaDelta`): the quantisation error e is
carried to the next step so that the applied thrust equals the demanded one on average.
Three rules guard the touchdown, where the plans brake hard at the end and one 6.5 kN
step too little costs 0.8 m/s: an axis demanding its bound gets it with the carry cleared;
while the plan brakes at full k thrust the feedback may not reduce it (a braking deficit
cannot be made up, a surplus can); and below 5 m the k thrust is at least the constant
deceleration that reaches the plan's touchdown speed at the ground. The transitions are
recorded as the environment produces them (eq 18 rewards, eq 25-26 observations) and only
landings by the kappa criterion of eq 18 (info["landed"]) are kept.

:func:`velocity_tracker` is the baseline "track the eq 19 target velocity directly",
F = m (K (v_targ - v) - g), with the same quantisation carry (chapter 2 flies it from a
few fixed states, chapter 9 on every evaluation episode).

:func:`build_random_memory` fills the random-action memory: uniformly random actions from
Table 1 initial conditions in the *disturbed* environment.

Every random draw comes from an explicit ``numpy.random.Generator`` derived from
``cfg.demos.seed``; results do not depend on the number of worker processes.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lander.config import Config, DemoConfig, EnvConfig
from lander.demos.ocp import OCPResult, solve_ocp
from lander.learn.replay import Transitions
from lander.sim import dynamics as dyn
from lander.sim.env import (
    N_ACTIONS,
    THRUST_TABLE,
    MarsLanderEnv,
    episode_end_info,
    thrust_to_action,
)

# The tracker gains, the braking floor and the velocity tracker's gain are documented
# choices in the ``demos`` config section (lander.config.DemoConfig), hashed with the stage.

#: Stream labels of the Generators derived from cfg.demos.seed: np.random.default_rng([seed,
#: label, ...]). 0 is the initial conditions' stream (default_rng(seed) itself).
_RANDOM_MEMORY_STREAM = 1
_RETRY_STREAM = 2
_REGION_STREAM = 3


# ---------------------------------------------------------------------------------------
# Rollouts
# ---------------------------------------------------------------------------------------


@dataclass
class Rollout:
    """One episode: its transitions, the unscaled trajectory and its end-of-episode metrics.

    ``states`` (steps + 1, 7) in m, m/s, kg; ``thrusts`` (steps, 3) in N (the applied,
    discrete thrust). ``end_reason`` is one of the environment's reasons or 'time_limit'.
    """

    transitions: Transitions
    states: np.ndarray
    thrusts: np.ndarray
    total_reward: float
    landed: bool
    end_reason: str
    fuel_used: float
    ij_position: float
    ij_velocity: float
    k_velocity: float
    reward_terms: dict[str, float] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of control steps (0.2 s each)."""
        return len(self.transitions)

    def metrics(self) -> dict[str, Any]:
        """JSON-ready scalars: reward, landing, fuel (kg) and terminal state norms (m, m/s)."""
        return {
            "total_reward": self.total_reward,
            "landed": self.landed,
            "end_reason": self.end_reason,
            "steps": self.steps,
            "fuel_used": self.fuel_used,
            "ij_position": self.ij_position,
            "ij_velocity": self.ij_velocity,
            "k_velocity": self.k_velocity,
            "reward_terms": dict(self.reward_terms),
        }


Controller = Callable[[float, np.ndarray], int]
"""A policy: (time t in s, unscaled state) -> action index."""


def rollout(
    x0: np.ndarray | tuple[float, ...],
    controller: Controller,
    env_cfg: EnvConfig,
    *,
    disturbance_std: float = 0.0,
    seed: int | None = None,
    max_steps: int | None = None,
) -> Rollout:
    """Run ``controller`` from ``x0`` until termination or ``max_steps`` (truncation).

    A directly constructed :class:`MarsLanderEnv` has no gymnasium time limit, so the limit
    (default ``env_cfg.max_steps``, 120 s) is applied here; a truncated final transition is
    stored with terminal = 0 so that its target still bootstraps.
    """
    env = MarsLanderEnv(disturbance_std=disturbance_std, config=env_cfg)
    limit = env_cfg.max_steps if max_steps is None else int(max_steps)
    obs, info = env.reset(seed=seed, options={"state": list(np.asarray(x0, dtype=float))})
    state = info["state"]
    obs_l, act_l, rew_l, next_l, term_l = [], [], [], [], []
    states, thrusts = [state], []
    terms = Counter()
    end_info: dict[str, Any] = {}
    end_reason = "time_limit"
    for k in range(limit):
        a = int(controller(k * env_cfg.dt, state))
        next_obs, reward, terminated, truncated, info = env.step(a)
        obs_l.append(obs)
        act_l.append(a)
        rew_l.append(reward)
        next_l.append(next_obs)
        term_l.append(float(terminated))
        terms.update(info["reward_terms"])
        state = info["state"]
        states.append(state)
        thrusts.append(info["thrust"])
        obs = next_obs
        if terminated or truncated:
            end_info = info
            end_reason = info.get("end_reason", "truncated")
            break
    if not end_info:
        # time limit: the environment gives its end metrics only on termination
        end_info = episode_end_info(tuple(state), float(x0[6]), False, "time_limit")
    return Rollout(
        transitions=Transitions.from_lists(obs_l, act_l, rew_l, next_l, term_l),
        states=np.asarray(states),
        thrusts=np.asarray(thrusts).reshape(-1, 3),
        total_reward=float(np.sum(rew_l)),
        landed=bool(end_info.get("landed", False)),
        end_reason=str(end_reason),
        fuel_used=float(end_info["fuel_used"]),
        ij_position=float(end_info["ij_position"]),
        ij_velocity=float(end_info["ij_velocity"]),
        k_velocity=float(end_info["k_velocity"]),
        reward_terms={k: float(v) for k, v in terms.items()},
    )


class SigmaDelta:
    """First-order sigma-delta quantiser: nearest action to (desired + carried error).

    The *demand* is clipped to the actuator range (F_i, F_j in [-F_max, F_max], F_k in
    [0, F_max]) before the carried error is added, so an unreachable demand cannot wind the
    error up; the sum itself is not clipped, so none of the carried error is lost (clipping
    the sum dropped part of it every time it exceeded a bound, a systematic thrust deficit:
    30 m of altitude over 40 s of an 11 kN braking arc). With the levels spanning the range
    the error stays within half a level spacing. An axis whose demand is at or beyond a
    bound gets the bound and its carry is cleared: a carried surplus must not turn a
    full-thrust demand into the next level down.
    """

    def __init__(self, env_cfg: EnvConfig, carry: bool = True):
        fm = np.asarray(env_cfg.thrust_max, dtype=float)
        self.lo = np.array([-fm[0], -fm[1], 0.0])
        self.hi = fm
        self.carry = carry
        self.error = np.zeros(3)

    def __call__(self, desired: np.ndarray) -> int:
        """Action index for ``desired`` thrust (N); updates the carried error."""
        demand = np.clip(np.asarray(desired, dtype=float), self.lo, self.hi)
        saturated = (demand >= self.hi) | (demand <= self.lo)
        total = demand + np.where(saturated, 0.0, self.error)
        a = thrust_to_action(total)
        if self.carry:
            self.error = np.where(saturated, 0.0, total - THRUST_TABLE[a])
        return a


def plan_tracker(
    plan: OCPResult,
    env_cfg: EnvConfig,
    demo_cfg: DemoConfig | None = None,
    *,
    kp: float | None = None,
    kd: float | None = None,
    feedback: bool = True,
    carry: bool = True,
    hold_full_brake: bool = True,
    brake_floor_altitude: float | None = None,
) -> Controller:
    """The closed-loop plan tracker (module docstring) as a controller.

    Feed-forward: the plan's thrust averaged over the coming step [t, t + dt] (a 0.2 s step
    straddles the plan's interval boundaries). Reference: the plan's state at t. Beyond t_f
    the reference continues at the touchdown velocity and the feed-forward is the thrust
    that holds it, -m g. ``feedback=False, carry=False`` is the open-loop nearest action.

    Args:
        demo_cfg: the gains and the braking floor (``track_kp``, ``track_kd``,
            ``brake_floor_altitude``); default :class:`DemoConfig`'s.
        kp, kd: PD gains (1/s^2, 1/s), times the current mass (kg), in N per m and m/s;
            None takes ``demo_cfg``'s.
        hold_full_brake: keep full k thrust wherever the plan uses it.
        brake_floor_altitude: below this altitude (m) the k thrust is at least
            m ((v_k^2 - v_td^2) / (2 x_k) - g_k) (N); a negative value switches it off;
            None takes ``demo_cfg``'s.
    """
    dc = DemoConfig() if demo_cfg is None else demo_cfg
    kp = dc.track_kp if kp is None else kp
    kd = dc.track_kd if kd is None else kd
    brake_floor_altitude = (
        dc.brake_floor_altitude if brake_floor_altitude is None else brake_floor_altitude
    )
    quantise = SigmaDelta(env_cfg, carry=carry)
    dt = env_cfg.dt
    g = np.array([0.0, 0.0, env_cfg.gravity])
    k_max = float(env_cfg.thrust_max[2])
    v_td = max(0.0, -float(plan.states[-1, 5]))  # the plan's touchdown speed (m/s)

    def control(t: float, state: np.ndarray) -> int:
        m = state[6]
        if t < plan.tf:
            f = plan.mean_thrust(t, t + dt)
        else:
            f = -m * g
        if feedback:
            ref = plan.state_at(t)
            full_brake = f[2] >= k_max - 1.0
            f = f + m * (kp * (ref[0:3] - state[0:3]) + kd * (ref[3:6] - state[3:6]))
            if full_brake and hold_full_brake:
                # braking at full k thrust: a deficit of braking cannot be made up later
                # (there is no more thrust), a surplus can (the lander just falls), so the
                # feedback may not take thrust off a saturated braking arc
                f[2] = k_max
            if 0.0 < state[2] < brake_floor_altitude and state[5] < -v_td:
                # braking floor: never brake less than the constant deceleration that
                # reaches the touchdown speed at the ground, (v_k^2 - v_td^2) / (2 x_k)
                a_req = (state[5] ** 2 - v_td**2) / (2.0 * state[2])
                f[2] = max(f[2], m * (a_req - env_cfg.gravity))
        return quantise(f)

    return control


def track_plan(
    plan: OCPResult,
    env_cfg: EnvConfig,
    demo_cfg: DemoConfig | None = None,
    *,
    kp: float | None = None,
    kd: float | None = None,
    feedback: bool = True,
    carry: bool = True,
    max_steps: int | None = None,
) -> Rollout:
    """Fly ``plan`` with discrete actions in the nominal environment (disturbance_std = 0).

    Args:
        plan: a successful :class:`lander.demos.ocp.OCPResult`; its first state is the start.
        env_cfg: the environment constants (its disturbance is overridden to 0).
        demo_cfg: the tracker's gains and braking floor; default :class:`DemoConfig`'s.
        kp, kd: PD gains on the plan's position (1/s^2) and velocity (1/s) error, times the
            current mass, in N; None takes ``demo_cfg``'s.
        feedback, carry: switch off the PD correction / the sigma-delta carry.
        max_steps: episode limit (default env_cfg.max_steps).
    """
    if not plan.success:
        raise ValueError(f"cannot track a failed plan (status {plan.status})")
    control = plan_tracker(plan, env_cfg, demo_cfg, kp=kp, kd=kd, feedback=feedback, carry=carry)
    return rollout(plan.states[0], control, env_cfg, disturbance_std=0.0, max_steps=max_steps)


def open_loop_rollout(plan: OCPResult, env_cfg: EnvConfig) -> Rollout:
    """The plan's thrust rounded to the nearest action, open loop, no carry (a baseline)."""
    return track_plan(plan, env_cfg, feedback=False, carry=False)


def velocity_tracker(env_cfg: EnvConfig, gain: float, *, carry: bool = True) -> Controller:
    """Track the target velocity of eqs 19-24 directly: F = m (K (v_targ - v) - g).

    The commanded acceleration K (v_targ - v) (``gain`` K in 1/s; K = 1 / dt asks for the
    target within one control step) is turned into thrust with the current mass and gravity
    compensation, clipped to the actuator range and quantised by :class:`SigmaDelta` (with
    its carry, or the nearest action with ``carry=False``). No plan and no model of the
    disturbance. The controller keeps its carry: make one per episode.
    """
    quantise = SigmaDelta(env_cfg, carry=carry)
    g = np.array([0.0, 0.0, env_cfg.gravity])
    tkw = dyn.target_velocity_args(env_cfg)

    def control(t: float, state: np.ndarray) -> int:
        s = tuple(float(c) for c in state)
        vt = np.asarray(dyn.target_velocity(s[0:3], s[3:6], dyn.SCALAR_OPS, **tkw))
        return quantise(s[6] * (gain * (vt - state[3:6]) - g))

    return control


def velocity_tracker_rollout(
    x0: np.ndarray | tuple[float, ...],
    env_cfg: EnvConfig,
    demo_cfg: DemoConfig | None = None,
    *,
    gain: float | None = None,
    carry: bool = True,
    disturbance_std: float = 0.0,
    seed: int | None = None,
) -> Rollout:
    """One episode of :func:`velocity_tracker` from ``x0``: the comparison for "the shaped
    optimum behaves much like a velocity tracker of eq 19". ``gain`` None takes
    ``demo_cfg.vt_gain`` (default :class:`DemoConfig`'s)."""
    gain = (DemoConfig() if demo_cfg is None else demo_cfg).vt_gain if gain is None else gain
    control = velocity_tracker(env_cfg, gain, carry=carry)
    return rollout(x0, control, env_cfg, disturbance_std=disturbance_std, seed=seed)


# ---------------------------------------------------------------------------------------
# The memories
# ---------------------------------------------------------------------------------------


def draw_initial_states(env_cfg: EnvConfig, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` initial states (n, 7) uniform over Table 1 (m, m/s, kg)."""
    return rng.uniform(env_cfg.init_low, env_cfg.init_high, size=(n, 7))


def demo_initial_states(env_cfg: EnvConfig, demo_cfg: DemoConfig) -> np.ndarray:
    """Every demonstration's initial state (m, m/s, kg): ``n_demos`` uniform over Table 1
    from ``default_rng(seed)``, then ``region_demos`` drawn as Table 1's with the
    i-velocity uniform in ``region_v_i`` from ``default_rng([seed, 3])`` (so the first
    ``n_demos`` are the same with or without them)."""
    table1 = draw_initial_states(env_cfg, demo_cfg.n_demos, np.random.default_rng(demo_cfg.seed))
    if demo_cfg.region_demos == 0:
        return table1
    low, high = list(env_cfg.init_low), list(env_cfg.init_high)
    low[3], high[3] = demo_cfg.region_v_i
    rng = np.random.default_rng([demo_cfg.seed, _REGION_STREAM])
    region = rng.uniform(low, high, size=(demo_cfg.region_demos, 7))
    return np.concatenate([table1, region])


def _demonstrate(
    task: tuple[int, np.ndarray, EnvConfig, DemoConfig, int],
) -> tuple[dict[str, Any], Transitions | None]:
    """Solve, track and judge one initial condition (a process-pool task; never raises)."""
    index, x0, env_cfg, demo_cfg, seed = task
    record: dict[str, Any] = {"index": index, "x0": [float(c) for c in x0]}
    rng = np.random.default_rng([seed, _RETRY_STREAM, index])
    try:
        plan = solve_ocp(x0, env_cfg, demo_cfg, rng=rng)
    except Exception as exc:  # noqa: BLE001 - a demo must be skipped, never crash the stage
        record.update(solved=False, status=f"exception: {type(exc).__name__}: {exc}"[:300])
        return record, None
    record.update(solved=plan.success, solve=plan.summary(), status=plan.status)
    if not plan.success:
        return record, None
    # open loop (demos.tracking): the plan's thrust with the quantisation carry, no feedback
    run = track_plan(plan, env_cfg, demo_cfg, feedback=demo_cfg.tracking == "closed_loop")
    record.update(run.metrics())
    return record, (run.transitions if run.landed else None)


def build_demonstration_memory(
    cfg: Config,
    *,
    workers: int | None = None,
) -> tuple[Transitions, dict[str, Any]]:
    """The demonstration memory: ``cfg.demos.n_demos`` (+ ``region_demos``) tracked
    optimal landings.

    Initial conditions are drawn uniformly over Table 1 with
    ``numpy.random.default_rng(cfg.demos.seed)`` (:func:`demo_initial_states`); each is
    solved (with up to ``cfg.demos.max_retries`` perturbed retries, drawn from its own Generator
    ``default_rng([seed, 2, index])``), tracked with discrete actions in the nominal
    environment and kept only if it lands by the kappa criterion. Failed solves are counted,
    recorded with their reason and skipped. With ``workers > 1`` (default
    ``cfg.run.workers``) the initial conditions are spread over a process pool; results are
    collected in input order, so the memory is the same for any number of workers.

    Returns:
        The concatenated transitions of the landed demonstrations (in initial-condition
        order), and statistics: attempted, solved, solve_failures (index, status), landed,
        success_rate (landed / attempted), landing_rate_of_solved, per_demo records
        (reward, fuel, terminal metrics, solve time), objective and gains.
    """
    demo_cfg, env_cfg = cfg.demos, cfg.env
    workers = cfg.run.workers if workers is None else int(workers)
    start = time.perf_counter()
    x0s = demo_initial_states(env_cfg, demo_cfg)
    tasks = [(i, x0s[i], env_cfg, demo_cfg, demo_cfg.seed) for i in range(len(x0s))]
    if workers > 1 and len(tasks) > 1:
        import multiprocessing as mp

        # spawn: a forked child would inherit the parent's threads (torch, casadi) mid-state
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            results = list(pool.map(_demonstrate, tasks))
    else:
        results = [_demonstrate(t) for t in tasks]
    records = [r for r, _ in results]
    parts = [t for _, t in results if t is not None]
    memory = Transitions.concat(parts) if parts else _empty_transitions()
    solved = [r for r in records if r["solved"]]
    landed = [r for r in records if r.get("landed")]
    stats: dict[str, Any] = {
        "objective": demo_cfg.objective,
        "attempted": len(records),
        "solved": len(solved),
        "solve_failures": [
            {"index": r["index"], "status": r["status"], "x0": r["x0"]}
            for r in records
            if not r["solved"]
        ],
        "landed": len(landed),
        "success_rate": len(landed) / max(1, len(records)),
        "landing_rate_of_solved": len(landed) / max(1, len(solved)),
        "transitions": len(memory),
        "mean_reward_landed": _mean([r["total_reward"] for r in landed]),
        "mean_fuel_landed": _mean([r["fuel_used"] for r in landed]),
        "mean_solve_time": _mean([r["solve"]["solve_time"] for r in solved]),
        "end_reasons": dict(Counter(r.get("end_reason", "unsolved") for r in records)),
        "gains": {"kp": demo_cfg.track_kp, "kd": demo_cfg.track_kd},
        "workers": workers,
        "wall_time_s": time.perf_counter() - start,
        "per_demo": records,
    }
    return memory, stats


def build_random_memory(cfg: Config) -> tuple[Transitions, dict[str, Any]]:
    """The random-action memory: uniformly random actions in the disturbed environment.

    Episodes start from Table 1 draws (the environment's own, seeded per episode) in the
    environment exactly as ``cfg.env`` configures it (disturbance included) and run until
    termination or the time limit, until ``cfg.demos.random_memory_size`` transitions have
    been collected (the last episode is cut there). One Generator,
    ``default_rng([cfg.demos.seed, 1])``, draws the actions and the reset seeds.
    """
    env_cfg = cfg.env
    size = cfg.demos.random_memory_size
    rng = np.random.default_rng([cfg.demos.seed, _RANDOM_MEMORY_STREAM])
    env = MarsLanderEnv(config=env_cfg)
    obs_l, act_l, rew_l, next_l, term_l = [], [], [], [], []
    reasons: Counter[str] = Counter()
    lengths = []
    while len(act_l) < size:
        obs, _ = env.reset(seed=int(rng.integers(0, 2**63 - 1)))
        steps = 0
        while steps < env_cfg.max_steps:
            steps += 1
            a = int(rng.integers(0, N_ACTIONS))
            next_obs, reward, terminated, _, info = env.step(a)
            obs_l.append(obs)
            act_l.append(a)
            rew_l.append(reward)
            next_l.append(next_obs)
            term_l.append(float(terminated))
            obs = next_obs
            if terminated or len(act_l) >= size:
                break
        lengths.append(steps)
        if terminated:
            reasons[info["end_reason"]] += 1
        elif len(act_l) >= size:
            reasons["cut"] += 1  # the memory is full mid-episode
        else:
            reasons["time_limit"] += 1
    memory = Transitions.from_lists(obs_l, act_l, rew_l, next_l, term_l)
    stats = {
        "transitions": len(memory),
        "episodes": len(lengths),
        "mean_episode_steps": _mean(lengths),
        "end_reasons": dict(reasons),
        "mean_reward": float(np.mean(memory.reward)) if len(memory) else math.nan,
        "disturbance_std": env_cfg.disturbance_std,
        "seed": [cfg.demos.seed, _RANDOM_MEMORY_STREAM],
    }
    return memory, stats


def _empty_transitions() -> Transitions:
    return Transitions.from_lists([], [], [], [], [])


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan
