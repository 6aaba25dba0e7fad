"""EQLM update timing as onboard (k = 80, n_step = 4, hidden 300, 147 actions, 1 thread).

Reports, in float32 and float64: median / p99 / max of the full per-update time as the
paper defines it (add the latest experience, sample all memories, targets, new weights,
assignment) against the bare matrix products of the update alone, timed in the same run;
the cost of recomputing features instead of caching them; the drift of float32 from
float64 over 500 chained updates; and the onboard memory against the Jetson Nano's 2 GB.
Targets: full / bare <= 1.3; median <= 1.5 ms (float32) and <= 3 ms (float64).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # onboard comparison: one core
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from lander.artifacts import DATA_ROOT  # noqa: E402
from lander.config import EQLMConfig  # noqa: E402
from lander.learn.eqlm.agent import EQLMAgent  # noqa: E402
from lander.learn.qnet import QNetwork  # noqa: E402
from lander.learn.replay import Transitions  # noqa: E402

N_UPDATES = 500


def _memories() -> tuple[Transitions, Transitions, str]:
    d = DATA_ROOT / "book" / "demos"
    if (d / "demonstrations.npz").exists():
        return (
            Transitions.load(d / "demonstrations.npz"),
            Transitions.load(d / "random_memory.npz"),
            "data/book/demos",
        )
    rng = np.random.default_rng(0)

    def fake(n):
        return Transitions.from_lists(
            rng.normal(size=(n, 7)),
            rng.integers(0, 147, n),
            rng.normal(size=n),
            rng.normal(size=(n, 7)),
            np.zeros(n),
        )

    return fake(30_000), fake(20_000), "synthetic"


def _agent(dtype: str, cache: bool, demo, rand, init: str = "eq9") -> EQLMAgent:
    net = QNetwork(generator=torch.Generator().manual_seed(0))
    cfg = replace(EQLMConfig(), dtype=dtype, init=init)
    agent = EQLMAgent(net, demo, rand, cfg, np.random.default_rng(1), cache_features=cache)
    agent.initialise()
    return agent


def _drive(agent: EQLMAgent, obs: np.ndarray) -> None:
    """Feed experiences so that N_UPDATES updates run (acting cost excluded)."""
    feats = agent.features(obs)
    for i in range(N_UPDATES * agent.cfg.steps_per_update):
        agent.observe(feats[i], int(i % 147), -0.05, feats[i + 1], False)


def _bare(agent: EQLMAgent, reps: int = 300) -> float:
    """Median time of the update's matrix products alone (same shapes and dtype)."""
    k, n, m = agent.cfg.minibatch, agent.beta.shape[0], agent.beta.shape[1]
    rng = np.random.default_rng(2)
    dt = agent.dtype
    A = agent.A.copy()
    beta = agent.beta.copy()
    H = rng.normal(size=(k, n)).astype(dt)
    Hn = rng.normal(size=(k, n)).astype(dt)
    T = rng.normal(size=(k, m)).astype(dt)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        H @ beta  # current Q
        Hn @ beta  # next-state Q
        HA = H @ A
        S = HA @ H.T
        S[np.diag_indices(k)] += 1
        AHt = A @ H.T
        G = np.linalg.solve(S.T, AHt.T).T
        G @ (T - H @ beta)
        G @ HA
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main() -> None:
    torch.set_num_threads(1)
    demo, rand, source = _memories()
    obs = np.random.default_rng(3).normal(size=(N_UPDATES * 4 + 1, 7)).astype(np.float32) * 5
    print(f"EQLM update, k=80, n_step=4, 300 features, 147 actions, 1 thread; memories: {source}")
    print(
        f"{'dtype':<8}{'features':<11}{'median ms':>10}{'p99 ms':>9}{'max ms':>9}"
        f"{'bare ms':>9}{'full/bare':>10}"
    )
    for dtype in ("float32", "float64"):
        for cache in (True, False):
            agent = _agent(dtype, cache, demo, rand)
            _drive(agent, obs)
            tot = np.array(agent.timing.total) * 1e3
            bare = _bare(agent) * 1e3
            label = "cached" if cache else "recomputed"
            print(
                f"{dtype:<8}{label:<11}{np.median(tot):>10.3f}{np.quantile(tot, 0.99):>9.3f}"
                f"{tot.max():>9.3f}{bare:>9.3f}{np.median(tot) / bare:>10.2f}"
            )
            if cache:
                mem = agent.memory_bytes()
    for init in ("eq9", "ridge_prior"):
        b = {}
        for dtype in ("float32", "float64"):
            agent = _agent(dtype, True, demo, rand, init=init)
            _drive(agent, obs)
            b[dtype] = agent.beta.astype(np.float64)
        diff = np.abs(b["float32"] - b["float64"]).max()
        scale = np.abs(b["float64"]).max()
        print(
            f"float32 vs float64 beta after {N_UPDATES} chained updates, init {init}: "
            f"max |diff| {diff:.3e}, relative {diff / scale:.3e}, max |beta| {scale:.3e}"
        )
    total = sum(mem.values())
    print(
        "onboard memory (float64 agent, cached features): "
        + ", ".join(f"{k} {v / 2**20:.1f} MiB" for k, v in mem.items())
        + f"; total {total / 2**20:.1f} MiB = {100 * total / 2**31:.1f}% of the Jetson's 2 GiB"
    )
    print(
        "targets: full/bare <= 1.3; median <= 1.5 ms (float32), <= 3 ms (float64); "
        "paper's Jetson Nano median ~50-100 ms"
    )


if __name__ == "__main__":
    main()
