"""Benchmark of the optimal-control demonstrations over Table 1 initial conditions.

For ``--n`` initial conditions (drawn with ``numpy.random.default_rng(--seed)``) it solves
the landing problem with the 'shaped' and 'min_fuel' objectives (and min_fuel with the
thrust margin (0.8, 0.8, 11/13)), flies each plan with discrete actions in the nominal
environment (closed loop: PD + sigma-delta carry; and open loop: nearest action), and flies
the eq 19 velocity tracker. It prints, per method: solve rate, mean solve time, landing
rate by the kappa criterion, and mean episode reward of eq 18, fuel and terminal errors.

    .venv/bin/python bench/bench_demos.py --n 20 [--workers 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from lander.config import DemoConfig, EnvConfig
from lander.demos import ocp
from lander.demos import tracking as demos

MARGIN = (0.8, 0.8, 11.0 / 13.0)


def _run_metrics(run: demos.Rollout) -> dict[str, Any]:
    return {
        "landed": run.landed,
        "reward": run.total_reward,
        "fuel": run.fuel_used,
        "ij_position": run.ij_position,
        "speed": float(np.hypot(run.ij_velocity, run.k_velocity)),
        "steps": run.steps,
    }


def _one(task: tuple[int, np.ndarray, int]) -> dict[str, Any]:
    """Every measurement for one initial condition (a process-pool task)."""
    index, x0, n_intervals = task
    env = EnvConfig()
    rng_seed = [index, 99]
    out: dict[str, Any] = {"index": index}
    variants = {
        "shaped": DemoConfig(n_intervals=n_intervals, objective="shaped"),
        "min_fuel": DemoConfig(n_intervals=n_intervals, objective="min_fuel"),
        "min_fuel_margin": DemoConfig(
            n_intervals=n_intervals, objective="min_fuel", thrust_margin=MARGIN
        ),
    }
    for name, cfg in variants.items():
        plan = ocp.solve_ocp(x0, env, cfg, rng=np.random.default_rng(rng_seed))
        rec: dict[str, Any] = {
            "solved": plan.success,
            "status": plan.status,
            "solve_time": plan.solve_time,
            "attempts": plan.attempts,
            "plan_fuel": plan.fuel if plan.success else float("nan"),
        }
        if plan.success:
            rec["closed"] = _run_metrics(demos.track_plan(plan, env))
            rec["open"] = _run_metrics(demos.open_loop_rollout(plan, env))
        out[name] = rec
    out["velocity_tracker"] = _run_metrics(demos.velocity_tracker_rollout(x0, env))
    return out


def _mean(xs: list[float]) -> float:
    return float(np.mean(xs)) if xs else float("nan")


def summarise(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table rows: one per (objective, rollout mode) and the velocity tracker."""
    n = len(results)
    rows = []
    for name in ("shaped", "min_fuel", "min_fuel_margin"):
        recs = [r[name] for r in results]
        solved = [r for r in recs if r["solved"]]
        for mode in ("closed", "open"):
            runs = [r[mode] for r in solved]
            rows.append(
                {
                    "method": f"{name} / {mode}-loop",
                    "solved": f"{len(solved)}/{n}",
                    "solve_s": _mean([r["solve_time"] for r in solved]),
                    "plan_fuel": _mean([r["plan_fuel"] for r in solved]),
                    "landed": f"{sum(r['landed'] for r in runs)}/{len(runs)}",
                    "reward": _mean([r["reward"] for r in runs]),
                    "fuel": _mean([r["fuel"] for r in runs]),
                    "ij_pos": _mean([r["ij_position"] for r in runs]),
                    "speed": _mean([r["speed"] for r in runs]),
                }
            )
    vt = [r["velocity_tracker"] for r in results]
    rows.append(
        {
            "method": f"velocity tracker K={DemoConfig().vt_gain:g}",
            "solved": "-",
            "solve_s": float("nan"),
            "plan_fuel": float("nan"),
            "landed": f"{sum(r['landed'] for r in vt)}/{n}",
            "reward": _mean([r["reward"] for r in vt]),
            "fuel": _mean([r["fuel"] for r in vt]),
            "ij_pos": _mean([r["ij_position"] for r in vt]),
            "speed": _mean([r["speed"] for r in vt]),
        }
    )
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    """Fixed-width table; NaN prints as '-'."""
    head = (
        f"{'method':<28} {'solved':>7} {'solve s':>8} {'plan kg':>8} {'landed':>7} "
        f"{'reward':>8} {'fuel kg':>8} {'ij m':>6} {'|v| m/s':>8}"
    )
    print(head)
    print("-" * len(head))

    def f(x: float, w: int, p: int) -> str:
        return f"{'-':>{w}}" if x != x else f"{x:>{w}.{p}f}"

    for r in rows:
        print(
            f"{r['method']:<28} {r['solved']:>7} {f(r['solve_s'], 8, 2)} "
            f"{f(r['plan_fuel'], 8, 1)} {r['landed']:>7} {f(r['reward'], 8, 2)} "
            f"{f(r['fuel'], 8, 1)} {f(r['ij_pos'], 6, 2)} {f(r['speed'], 8, 2)}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="initial conditions")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial conditions")
    parser.add_argument("--intervals", type=int, default=DemoConfig().n_intervals)
    parser.add_argument("--workers", type=int, default=1, help="processes (one thread each)")
    parser.add_argument("--json", default=None, help="write per-IC results and rows here")
    args = parser.parse_args()

    env = EnvConfig()
    x0s = demos.draw_initial_states(env, args.n, np.random.default_rng(args.seed))
    tasks = [(i, x0s[i], args.intervals) for i in range(args.n)]
    start = time.perf_counter()
    if args.workers > 1:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
            results = list(pool.map(_one, tasks))
    else:
        results = [_one(t) for t in tasks]
    wall = time.perf_counter() - start
    rows = summarise(results)
    print(
        f"{args.n} Table 1 initial conditions (seed {args.seed}), {args.intervals} intervals, "
        f"nominal environment; {args.workers} worker(s), {wall:.1f} s wall, "
        f"{platform.processor() or platform.machine()}"
    )
    print_table(rows)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"args": vars(args), "rows": rows, "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
