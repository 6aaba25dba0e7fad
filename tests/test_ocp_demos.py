"""The optimal-control problem (lander.demos.ocp) and the demonstration memories
(lander.demos.tracking).

Kept small (20 shooting intervals, a handful of initial conditions) so the file runs in
well under a minute on two cores.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lander.config import ConfigError, DemoConfig, EnvConfig, load_config
from lander.demos import ocp
from lander.demos import tracking as demos
from lander.sim.env import N_ACTIONS

ENV = EnvConfig()
SMALL = DemoConfig(n_intervals=20, max_retries=1)
# fixed Table 1 initial conditions (m, m/s, kg): the section 4.3 trajectory start and two
# corners of the box
X0_PAPER = np.array([530.0, -890.0, 2450.0, -15.6, -30.7, -76.2, 2000.0])
X0_FIXED = [
    X0_PAPER,
    np.array([1100.0, 1100.0, 2600.0, -5.0, 35.0, -95.0, 2000.0]),
    np.array([400.0, -1100.0, 2400.0, -75.0, -35.0, -65.0, 2000.0]),
]


@pytest.fixture(scope="module")
def shaped_plan() -> ocp.OCPResult:
    return ocp.solve_ocp(X0_PAPER, ENV, SMALL)


def _assert_valid_plan(plan: ocp.OCPResult, demo_cfg: DemoConfig) -> None:
    assert plan.success, plan.status
    assert plan.states.shape == (demo_cfg.n_intervals + 1, 7)
    assert plan.thrusts.shape == (demo_cfg.n_intervals, 3)
    lo, hi = demo_cfg.tf_bounds
    assert lo - 1e-6 <= plan.tf <= hi + 1e-6
    np.testing.assert_allclose(plan.states[0], X0_PAPER, atol=1e-6)
    # touchdown at the site: x = 0, v_ij = 0, v_k = -touchdown_speed
    np.testing.assert_allclose(plan.states[-1, 0:3], 0.0, atol=1e-4)
    np.testing.assert_allclose(plan.states[-1, 3:5], 0.0, atol=1e-5)
    assert plan.states[-1, 5] == pytest.approx(-demo_cfg.touchdown_speed, abs=1e-5)
    # thrust bounds per axis, altitude and mass path constraints
    f_hi = np.asarray(demo_cfg.thrust_margin) * np.asarray(ENV.thrust_max)
    tol = 1e-3  # N; IPOPT's interior iterates respect bounds up to its tolerance
    assert np.all(np.abs(plan.thrusts[:, 0:2]) <= f_hi[0:2] + tol)
    assert np.all(plan.thrusts[:, 2] >= -tol) and np.all(plan.thrusts[:, 2] <= f_hi[2] + tol)
    assert np.all(plan.states[:, 2] >= -1e-4)
    assert np.all(plan.states[:, 6] > ENV.dry_mass)
    assert 100.0 < plan.fuel < 1000.0


def test_shaped_solve_lands_at_site(shaped_plan: ocp.OCPResult) -> None:
    _assert_valid_plan(shaped_plan, SMALL)
    assert shaped_plan.objective == "shaped"
    assert shaped_plan.iterations > 0 and shaped_plan.solve_time > 0


def test_plan_state_at_is_consistent_with_nodes(shaped_plan: ocp.OCPResult) -> None:
    # integrating one interval from a node reproduces the next node (the shooting defect)
    h = shaped_plan.tf / shaped_plan.n_intervals
    for k in (0, 7, shaped_plan.n_intervals - 1):
        np.testing.assert_allclose(
            shaped_plan.state_at((k + 1) * h - 1e-9), shaped_plan.states[k + 1], atol=1e-3
        )
    # the mean thrust over a step within one interval is that interval's thrust
    np.testing.assert_allclose(shaped_plan.mean_thrust(0.0, 0.2), shaped_plan.thrusts[0])


def test_min_fuel_solve_succeeds_and_uses_less_fuel(shaped_plan: ocp.OCPResult) -> None:
    cfg = DemoConfig(n_intervals=20, objective="min_fuel")
    plan = ocp.solve_ocp(X0_PAPER, ENV, cfg)
    _assert_valid_plan(plan, cfg)
    assert plan.fuel < shaped_plan.fuel


def test_thrust_margin_is_respected() -> None:
    cfg = DemoConfig(n_intervals=20, objective="min_fuel", thrust_margin=(0.8, 0.8, 11 / 13))
    plan = ocp.solve_ocp(X0_PAPER, ENV, cfg)
    _assert_valid_plan(plan, cfg)
    assert plan.thrusts[:, 2].max() <= 11_000.0 + 1e-3


def test_infeasible_problem_is_a_failure_not_an_exception() -> None:
    # 5-6 s cannot bring a lander 2.4 km up, falling at 76 m/s, to rest at the site
    cfg = DemoConfig(n_intervals=20, tf_bounds=(5.0, 6.0), max_retries=1)
    plan = ocp.solve_ocp(X0_PAPER, ENV, cfg)
    assert not plan.success
    assert plan.status != "Solve_Succeeded"
    assert plan.attempts == 2


def test_unknown_objective_is_rejected() -> None:
    with pytest.raises(ValueError, match="objective"):
        ocp.solve_ocp(X0_PAPER, ENV, SMALL, objective="fastest")


def test_sigma_delta_delivers_the_demanded_mean_thrust() -> None:
    from lander.sim.env import THRUST_TABLE

    quantise = demos.SigmaDelta(ENV)
    demand = np.array([1234.0, -4321.0, 11_000.0])  # N, between the discrete levels
    applied = np.array([THRUST_TABLE[quantise(demand)] for _ in range(200)])
    # the carried error is bounded by half a level spacing, so the mean converges as 1/n
    np.testing.assert_allclose(applied.mean(axis=0), demand, atol=6500.0 / 200)
    # a demand beyond a bound is applied at the bound with no wind-up of the carry
    assert tuple(THRUST_TABLE[quantise(np.array([0.0, 0.0, 20_000.0]))]) == (0.0, 0.0, 13_000.0)
    assert np.all(np.abs(quantise.error) <= 3250.0)


@pytest.mark.parametrize("index", range(len(X0_FIXED)))
def test_closed_loop_tracking_lands(index: int) -> None:
    plan = ocp.solve_ocp(X0_FIXED[index], ENV, SMALL)
    assert plan.success, plan.status
    run = demos.track_plan(plan, ENV)
    assert run.end_reason == "touchdown"
    assert run.landed  # the kappa criterion of eq 18
    assert run.ij_position < ENV.x_lim
    assert np.hypot(run.ij_velocity, run.k_velocity) < ENV.v_lim
    t = run.transitions
    assert len(t) == run.steps and t.terminal[-1] == 1.0 and t.terminal[:-1].sum() == 0
    assert np.all((t.action >= 0) & (t.action < N_ACTIONS))
    # the last reward carries the landing bonus kappa
    assert t.reward[-1] > ENV.kappa - 1.0
    assert run.total_reward == pytest.approx(float(t.reward.sum()), rel=1e-5)


def test_velocity_tracker_lands_from_paper_state() -> None:
    run = demos.velocity_tracker_rollout(X0_PAPER, ENV, gain=2.0)
    assert run.end_reason == "touchdown"
    assert run.ij_position < 10.0


def test_random_memory_size_and_determinism() -> None:
    cfg = load_config("smoke", {"demos.random_memory_size": 400, "demos.seed": 3})
    mem_a, stats_a = demos.build_random_memory(cfg)
    mem_b, _ = demos.build_random_memory(cfg)
    assert len(mem_a) == 400 and stats_a["transitions"] == 400
    for name in ("obs", "action", "reward", "next_obs", "terminal"):
        np.testing.assert_array_equal(getattr(mem_a, name), getattr(mem_b, name))
    assert np.all((mem_a.action >= 0) & (mem_a.action < N_ACTIONS))
    assert mem_a.terminal.sum() == sum(
        n for r, n in stats_a["end_reasons"].items() if r not in ("cut", "time_limit")
    )
    other = load_config("smoke", {"demos.random_memory_size": 400, "demos.seed": 4})
    mem_c, _ = demos.build_random_memory(other)
    assert not np.array_equal(mem_a.action, mem_c.action)


def test_demonstration_memory_keeps_landers() -> None:
    cfg = load_config("smoke", {"demos.n_demos": 2, "demos.n_intervals": 20})
    memory, stats = demos.build_demonstration_memory(cfg, workers=1)
    assert stats["attempted"] == 2 and stats["solved"] == 2 and stats["landed"] == 2
    assert stats["success_rate"] == 1.0
    assert len(memory) == stats["transitions"] == sum(r["steps"] for r in stats["per_demo"])
    assert memory.terminal.sum() == 2  # one touchdown per demonstration
    assert all(r["landed"] and r["solve"]["solve_time"] > 0 for r in stats["per_demo"])


def test_demonstration_memory_counts_solve_failures() -> None:
    cfg = load_config(
        "smoke",
        {
            "demos.n_demos": 2,
            "demos.n_intervals": 20,
            "demos.tf_bounds": (5.0, 6.0),
            "demos.max_retries": 0,
        },
    )
    memory, stats = demos.build_demonstration_memory(cfg, workers=1)
    assert stats["attempted"] == 2 and stats["solved"] == 0 and stats["landed"] == 0
    assert len(stats["solve_failures"]) == 2
    assert all(f["status"] for f in stats["solve_failures"])
    assert len(memory) == 0


def test_demonstration_memory_is_independent_of_workers() -> None:
    cfg = load_config("smoke", {"demos.n_demos": 2, "demos.n_intervals": 20, "demos.seed": 5})
    serial, s1 = demos.build_demonstration_memory(cfg, workers=1)
    pooled, s2 = demos.build_demonstration_memory(cfg, workers=2)
    assert s1["landed"] == s2["landed"]
    for name in ("obs", "action", "reward", "next_obs", "terminal"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(pooled, name))


def test_region_demos_follow_table_1_and_leave_its_draws_unchanged():
    """demos.region_demos adds draws with v_i in region_v_i after Table 1's own, which stay
    exactly those of a run without them."""
    from lander.demos.tracking import demo_initial_states, draw_initial_states

    cfg = load_config("book", {"demos.n_demos": 20, "demos.region_demos": 30})
    x0 = demo_initial_states(cfg.env, cfg.demos)
    assert x0.shape == (50, 7)
    np.testing.assert_array_equal(
        x0[:20], draw_initial_states(cfg.env, 20, np.random.default_rng(cfg.demos.seed))
    )
    np.testing.assert_array_equal(
        demo_initial_states(cfg.env, replace(cfg.demos, region_demos=0)), x0[:20]
    )
    region = x0[20:]
    assert np.all((region[:, 3] >= -75.0) & (region[:, 3] < -60.0))
    others = [i for i in range(7) if i != 3]
    lo, hi = np.array(cfg.env.init_low)[others], np.array(cfg.env.init_high)[others]
    assert np.all((region[:, others] >= lo) & (region[:, others] <= hi))
    with pytest.raises(ConfigError, match="region_v_i"):
        load_config("book", {"demos.region_v_i": (-90.0, -60.0)})
