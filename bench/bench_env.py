"""Environment throughput: gymnasium API, the environment without its wrappers, the raw
single-lander RK4 core, the batched core at N=1024.

Targets on the 2-core machine: >= 30,000 steps/s through the API and >= 1,000,000
lander-steps/s batched. Reported, never asserted.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import lander  # noqa: F401
from lander.config import EnvConfig
from lander.sim import dynamics as dyn
from lander.sim.env import THRUST_ROWS, BatchedLanders, MarsLanderEnv


def api_steps_per_s(n_steps: int = 60_000, *, unwrapped: bool = False) -> float:
    """Random-action steps per second through ``gym.make`` (its TimeLimit and checkers) or,
    ``unwrapped``, through MarsLanderEnv.step itself (the per-step cost of the rules)."""
    env = MarsLanderEnv() if unwrapped else gym.make("lander/MarsLander-v0")
    actions = np.random.default_rng(0).integers(0, 147, size=n_steps).tolist()
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    return n_steps / (time.perf_counter() - t)


def core_steps_per_s(n_steps: int = 60_000) -> float:
    cfg = EnvConfig()
    s0 = s = (800.0, 0.0, 2500.0, -20.0, 0.0, -70.0, 2000.0)
    f = (0.0, 0.0, 0.0)
    isp_g0 = cfg.isp * cfg.g0
    t = time.perf_counter()
    for i in range(n_steps):
        s = dyn.rk4_step(s, THRUST_ROWS[i % 147], f, f, cfg.dt, cfg.gravity, isp_g0)
        if i % 100 == 0:  # restart before the lander reaches the ground
            s = s0
    return n_steps / (time.perf_counter() - t)


def batched_lander_steps_per_s(n: int = 1024, n_steps: int = 300) -> float:
    batch = BatchedLanders(n, seed=0)
    batch.reset()
    acts = np.random.default_rng(1).integers(0, 147, size=(n_steps, n))
    t = time.perf_counter()
    for k in range(n_steps):
        batch.step(acts[k])
    return n * n_steps / (time.perf_counter() - t)


def main() -> None:
    api = api_steps_per_s()
    raw = api_steps_per_s(unwrapped=True)
    core = core_steps_per_s()
    batched = batched_lander_steps_per_s()
    print("environment throughput")
    print(f"  gymnasium API (single env)   {api:>12,.0f} steps/s      target >= 30,000")
    print(f"  MarsLanderEnv.step, unwrapped {raw:>11,.0f} steps/s      ({1e6 / raw:.1f} us/step)")
    print(f"  raw single-lander RK4 core   {core:>12,.0f} steps/s")
    print(f"  batched core, N = 1024       {batched:>12,.0f} lander-steps/s  target >= 1,000,000")


if __name__ == "__main__":
    main()
