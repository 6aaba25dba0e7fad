"""DQN pretraining cost: one update against its bare matrix products, and training
throughput against Stable-Baselines3's DQN configured the same way, side by side.

Targets: update / bare products <= 1.3; our env-steps/s >= 1.1 x SB3's. Reported only.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import lander  # noqa: F401
from lander.config import load_config
from lander.learn.dqn import dqn_update, make_learner, train_seed
from lander.learn.replay import Transitions


def _fake_demos(n: int = 5000) -> Transitions:
    rng = np.random.default_rng(0)
    return Transitions.from_lists(
        rng.normal(size=(n, 7)),
        rng.integers(0, 147, n),
        rng.normal(size=n),
        rng.normal(size=(n, 7)),
        np.zeros(n),
    )


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def update_vs_bare(repeats: int = 200) -> tuple[float, float]:
    cfg = load_config("paper").dqn
    learner = make_learner(cfg, 0)
    rng = np.random.default_rng(1)
    for _ in range(1000):
        learner.memory.add(
            rng.normal(size=7), int(rng.integers(147)), 0.0, rng.normal(size=7), False
        )
    demos = _fake_demos()
    for _ in range(20):
        dqn_update(learner, demos, cfg)

    b = cfg.batch_agent + cfg.batch_demo
    widths = [7, *cfg.hidden, 147]
    xs = [torch.randn(b, w) for w in widths]
    ws = [torch.randn(widths[i + 1], widths[i]) for i in range(len(widths) - 1)]
    bs = [torch.randn(widths[i + 1]) for i in range(len(widths) - 1)]
    n_hidden = len(cfg.hidden)

    def bare():
        # the products the update contains (lander.learn.qnet.squared_td_loss_backward): the target
        # network's full forward pass, the online body's forward pass (the head is a gather),
        # and the body's weight and input gradients
        for i in range(len(ws)):
            torch.addmm(bs[i], xs[i], ws[i].T)
        for i in range(n_hidden):
            torch.addmm(bs[i], xs[i], ws[i].T)
        for i in range(n_hidden - 1, -1, -1):
            xs[i + 1].T @ xs[i]
            if i > 0:
                xs[i + 1] @ ws[i]

    for _ in range(20):
        bare()
    # interleaved, so that both see the same load on a shared machine
    t_up, t_b = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        dqn_update(learner, demos, cfg)
        t_up.append(time.perf_counter() - t)
        t = time.perf_counter()
        bare()
        t_b.append(time.perf_counter() - t)
    return statistics.median(t_up), statistics.median(t_b)


def ours_steps_per_s(episodes: int) -> tuple[float, int]:
    cfg = load_config(
        "paper", {"dqn.episodes": episodes, "dqn.checkpoint_every": 10_000, "dqn.seeds": (0,)}
    )
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        log = train_seed(cfg, 0, _fake_demos(), Path(d), progress=False)
        dt = time.perf_counter() - t
    steps = int(log["steps"].sum())
    return steps / dt, steps


def sb3_steps_per_s(steps: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import DQN

    env = gym.make("lander/MarsLander-v0")
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=1e-5,
        buffer_size=100_000,
        learning_starts=200,
        batch_size=200,
        gamma=0.926,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=65,
        exploration_initial_eps=0.6,
        exploration_final_eps=0.0,
        policy_kwargs=dict(
            net_arch=[300, 200, 300],
            activation_fn=torch.nn.Tanh,
            optimizer_class=torch.optim.RMSprop,
            optimizer_kwargs=dict(alpha=0.9, eps=1e-7),
        ),
        device="cpu",
        seed=0,
        verbose=0,
    )
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=4)
    args = p.parse_args()
    torch.set_num_threads(1)
    t_update, t_bare = update_vs_bare()
    print("DQN update (batch 200 = 100 agent + 100 demo, network 7-300-200-300-147, 1 thread)")
    print(f"  full update            {t_update * 1e3:8.3f} ms")
    print(f"  bare matrix products   {t_bare * 1e3:8.3f} ms")
    print(f"  ratio                  {t_update / t_bare:8.2f}   target <= 1.3")
    ours, steps = ours_steps_per_s(args.episodes)
    try:
        sb3 = sb3_steps_per_s(steps)
    except ImportError:
        print("  stable-baselines3 not installed: pip install -e '.[bench]'")
        return
    print(f"training throughput over {steps} env steps, one update per step")
    print(f"  lander.learn.dqn             {ours:8.1f} steps/s")
    print(f"  Stable-Baselines3 DQN  {sb3:8.1f} steps/s")
    print(f"  ratio ours / SB3       {ours / sb3:8.2f}   target >= 1.1")


if __name__ == "__main__":
    main()
