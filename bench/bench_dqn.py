"""DQN pretraining cost: one update against its bare matrix products, the whole
pretraining step (act, step the environment, store, update) that decides a run's length,
and training throughput against Stable-Baselines3's DQN configured the same way.

Everything is timed interleaved in one process on one thread, so that the ratios hold on a
loaded machine. Beside the update: its bare matrix products, the six ``tanh`` passes it
cannot avoid (products + tanh is the floor of any bitwise-equal update), and the update as
it was written before issue #19 (``nn.Module`` calls, ``optimizer.step()``,
``load_state_dict`` target copies), recomputed here as a peer on the same batches.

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
from lander.artifacts import DATA_ROOT
from lander.config import load_config
from lander.learn.dqn import dqn_update, make_learner, train_seed
from lander.learn.replay import Transitions
from lander.testing import reference_dqn_update


def _demos() -> tuple[Transitions, str]:
    """The shipped demonstrations when present (the real sampling cost), else random ones."""
    path = DATA_ROOT / "book" / "demos" / "demonstrations.npz"
    if path.exists():
        return Transitions.load(path), "data/book/demos"
    return _fake_demos(), "random stand-ins"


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


def update_vs_bare(repeats: int = 300) -> dict[str, float]:
    """Median seconds of: the update, the pre-#19 update, the bare products, six tanh."""
    cfg = load_config("paper").dqn
    learner = make_learner(cfg, 0)
    peer = make_learner(cfg, 0)
    rng = np.random.default_rng(1)
    for _ in range(1000):
        args = (rng.normal(size=7), int(rng.integers(147)), 0.0, rng.normal(size=7), False)
        learner.memory.add(*args)
        peer.memory.add(*args)
    demos, _ = _demos()
    for _ in range(20):
        dqn_update(learner, demos, cfg)
        reference_dqn_update(peer, demos, cfg)

    b = cfg.batch_agent + cfg.batch_demo
    widths = [7, *cfg.hidden, 147]
    xs = [torch.randn(b, w) for w in widths]
    ws = [torch.randn(widths[i + 1], widths[i]) for i in range(len(widths) - 1)]
    bs = [torch.randn(widths[i + 1]) for i in range(len(widths) - 1)]
    n_hidden = len(cfg.hidden)
    # pre-activations in tanh's working range, in the shapes of the six tanh passes
    zs = [torch.rand(b, w) * 4 - 2 for w in cfg.hidden] * 2

    def bare():
        # the products the update contains (lander.learn.qnet.squared_td_loss_backward): the
        # target network's full forward pass, the online body's forward pass (the head is a
        # gather), and the body's weight and input gradients
        for i in range(len(ws)):
            torch.addmm(bs[i], xs[i], ws[i].T)
        for i in range(n_hidden):
            torch.addmm(bs[i], xs[i], ws[i].T)
        for i in range(n_hidden - 1, -1, -1):
            xs[i + 1].T @ xs[i]
            if i > 0:
                xs[i + 1] @ ws[i]

    def tanh_passes():
        for z in zs:
            torch.tanh(z)

    fns = {
        "update": lambda: dqn_update(learner, demos, cfg),
        "reference": lambda: reference_dqn_update(peer, demos, cfg),
        "bare": bare,
        "tanh": tanh_passes,
    }
    for f in fns.values():
        for _ in range(10):
            f()
    # interleaved, so that all see the same load on a shared machine
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def variant_update_costs(repeats: int = 100) -> dict[str, float]:
    """Median seconds of one update of each sensitivity variant's settings that changes
    the update (:data:`lander.choices.VARIANTS`), interleaved with the paper's update on
    the same memories: what sets each variant's cost per environment step."""
    from dataclasses import replace

    base = load_config("paper").dqn
    settings = {
        "paper": base,
        "double_q": replace(base, double_q=True),
        "vector target": replace(base, td_target="vector"),
        "tf1_rmsprop": replace(base, optimizer="tf1_rmsprop", rmsprop_eps=1e-10),
        "margin loss": replace(base, margin_loss=1.0),
        "per-sample, 1 chunk": replace(base, per_sample=True, per_sample_chunks=1),
        f"per-sample, {base.per_sample_chunks} chunks": replace(base, per_sample=True),
        "authors_code update": replace(
            base, per_sample=True, td_target="vector", optimizer="tf1_rmsprop", rmsprop_eps=1e-10
        ),
    }
    demos, _ = _demos()
    rng = np.random.default_rng(2)
    memory = [
        (rng.normal(size=7), int(rng.integers(147)), 0.0, rng.normal(size=7), False)
        for _ in range(1000)
    ]
    learners = {}
    for name, c in settings.items():
        learners[name] = make_learner(c, 0)
        for row in memory:
            learners[name].memory.add(*row)
        for _ in range(10):
            dqn_update(learners[name], demos, c)
    times: dict[str, list[float]] = {k: [] for k in settings}
    for _ in range(repeats):
        for name, c in settings.items():
            t = time.perf_counter()
            dqn_update(learners[name], demos, c)
            times[name].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def bfloat16_vs_float32(batch: int) -> tuple[float, float]:
    """GFLOP/s of one (batch x 300) @ (300 x 300) product in float32 and in bfloat16 on one
    thread: whether the CPU has the bfloat16 hardware (AMX, AVX512-BF16) that would make
    #19's optional bfloat16 products worth building."""
    a = torch.randn(batch, 300)
    w = torch.randn(300, 300)
    a16, w16 = a.bfloat16(), w.bfloat16()
    flops = 2.0 * batch * 300 * 300
    t32 = _median_time(lambda: a @ w.T, 100)
    t16 = _median_time(lambda: a16 @ w16.T, 100)
    return flops / t32 / 1e9, flops / t16 / 1e9


def _steps_per_episode() -> tuple[float, str]:
    """Mean episode length of the shipped pretraining logs (what sets a seed's step count)."""
    logs = sorted((DATA_ROOT / "book" / "pretrain").glob("seed_*/log.npz"))
    if not logs:
        return 312.0, "the book run's mean, no shipped log here"
    steps = np.concatenate([np.load(p)["steps"] for p in logs])
    return float(steps.mean()), f"mean of {len(logs)} shipped book seeds"


def pretraining_step_cost(episodes: int) -> dict[str, float]:
    """Wall seconds per environment step of real pretraining (act, step, store, update),
    from a fresh seed with the shipped demonstrations, and the share the updates take."""
    cfg = load_config(
        "paper", {"dqn.episodes": 10_000, "dqn.checkpoint_every": 10_000, "dqn.seeds": (0,)}
    )
    demos, _ = _demos()
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        log = train_seed(cfg, 0, demos, Path(d), stop_after=episodes, progress=False)
        dt = time.perf_counter() - t
    return {
        "steps": float(log["steps"].sum()),
        "updates": float(log["updates"][-1]),
        "per_step_s": dt / float(log["steps"].sum()),
    }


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
    p.add_argument("--episodes", type=int, default=4, help="episodes for the throughput runs")
    args = p.parse_args()
    torch.set_num_threads(1)
    m = update_vs_bare()
    print("DQN update (batch 200 = 100 agent + 100 demo, network 7-300-200-300-147, 1 thread)")
    print(f"  demonstrations          {_demos()[1]}")
    print(f"  full update             {m['update'] * 1e3:8.3f} ms")
    print(f"  update before #19       {m['reference'] * 1e3:8.3f} ms")
    print(f"  bare matrix products    {m['bare'] * 1e3:8.3f} ms")
    print(f"  six tanh passes         {m['tanh'] * 1e3:8.3f} ms")
    print(f"  ratio update / bare     {m['update'] / m['bare']:8.2f}   target <= 1.3")
    print(f"  ratio before #19 / bare {m['reference'] / m['bare']:8.2f}")
    print(f"  floor (bare + tanh)     {(m['bare'] + m['tanh']) / m['bare']:8.2f}   x bare")
    costs = variant_update_costs()
    print("sensitivity variants' updates (interleaved; ratio to the paper's update)")
    for name, t in costs.items():
        print(f"  {name:<23} {t * 1e3:8.3f} ms  x{t / costs['paper']:.2f}")
    print(f"bfloat16 products (CPU capability {torch.backends.cpu.get_cpu_capability()})")
    for b in (200, 2000):
        g32, g16 = bfloat16_vs_float32(b)
        print(f"  batch {b:4d}: float32 {g32:7.1f} GFLOP/s, bfloat16 {g16:7.1f}, x{g16 / g32:.2f}")
    cost = pretraining_step_cost(max(args.episodes, 3))
    per_update = cost["per_step_s"] * cost["steps"] / max(cost["updates"], 1.0)
    print(f"pretraining step (act, env step, store, update) over {cost['steps']:.0f} steps")
    print(f"  per step                {cost['per_step_s'] * 1e3:8.3f} ms")
    print(f"  per step with an update {per_update * 1e3:8.3f} ms (upper bound)")
    print(f"  update share            {m['update'] / per_update:8.2f}")
    steps_per_episode, source = _steps_per_episode()
    seed_h = cost["per_step_s"] * steps_per_episode * 10_000 / 3600
    print(
        f"  10,000-episode seed     {seed_h:8.1f} h at this rate "
        f"({steps_per_episode:.0f} steps per episode, {source})"
    )
    ours, steps = ours_steps_per_s(args.episodes)
    try:
        sb3 = sb3_steps_per_s(steps)
    except ImportError:
        print("  stable-baselines3 not installed: pip install -e '.[bench]'")
        return
    print(f"training throughput over {steps} env steps, one update per step")
    print(f"  lander.learn.dqn        {ours:8.1f} steps/s")
    print(f"  Stable-Baselines3 DQN   {sb3:8.1f} steps/s")
    print(f"  ratio ours / SB3        {ours / sb3:8.2f}   target >= 1.1")


if __name__ == "__main__":
    main()
