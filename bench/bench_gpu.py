"""``make bench-gpu``: pretraining and EQLM costs on a device, and the paper preset's wall time.

Run as ``python bench/bench_gpu.py [--device cpu|cuda] [--seconds S]`` (default device:
cuda when available, else cpu; S seconds per measurement, about 9 measurements). It
measures on that device:

(a) DQN pretraining of one seed (``lander.learn.dqn``, network 7-300-200-300-147, batch
    100 + 100): environment step + greedy action per second, updates per second, and the
    throughput of ``train_seed`` itself (environment steps and updates per second);
(b) the EQLM update (k = 80, N~ = 300, m = 147): ``lander.learn.eqlm.algebra.update`` on numpy
    (CPU only) and the same algebra in torch on the device, float32 and float64; and one
    EQLM episode's cost per step (agent, environment, updates every 4 steps);
(c) the extrapolated wall time of the ``paper`` preset on this machine with 1 and with N
    workers (N = cores), on Ray clusters of such machines, and on one GPU.

Everything runs one thread per process, as the stages do. Plain text; nothing asserted.
"""

from __future__ import annotations

import argparse
import inspect
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

import lander  # noqa: E402, F401  (registers the environment)
from lander.config import EQLMConfig, load_config  # noqa: E402
from lander.learn import dqn  # noqa: E402
from lander.learn.eqlm import algebra as alg  # noqa: E402
from lander.learn.eqlm.agent import EQLMAgent, run_episode  # noqa: E402
from lander.learn.qnet import QNetwork, squared_td_loss_backward  # noqa: E402
from lander.learn.replay import Transitions  # noqa: E402
from lander.pipeline.parallel import limit_threads  # noqa: E402

K, N_HIDDEN, M_ACTIONS = 80, 300, 147
STEPS_PER_EPISODE = 330  # the brief's average episode length for the extrapolation
PAPER_SEEDS, PAPER_EPISODES = 32, 10_000
# (name, independent runs, episodes per run) of the EQLM stages at the paper's scale
EQLM_STAGES = (
    ("select, all agents", 32 * 5, 500),
    ("select, best agent", 27, 500),
    ("pareto", 31, 200),
    ("offline", 1, 500),  # carried from episode to episode: one sequential run
    ("evaluate", 3, 500),
)
CLUSTERS = (4, 16)


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _rate(fn: Callable[[], int], seconds: float, device: str, warmup: int = 5) -> float:
    """Calls of ``fn`` (each returning how many items it did) per second over ``seconds``."""
    for _ in range(warmup):
        fn()
    _sync(device)
    done, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        done += fn()
    _sync(device)
    return done / (time.perf_counter() - t0)


def _synthetic(n: int, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    return Transitions.from_lists(
        rng.uniform(-1, 1, size=(n, 7)),
        rng.integers(0, M_ACTIONS, n),
        rng.normal(size=n),
        rng.uniform(-1, 1, size=(n, 7)),
        (rng.random(n) < 0.01).astype(float),
    )


def _fmt_time(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    if s < 2 * 3600:
        return f"{s / 60:.1f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


# ---------------------------------------------------------------------------------------
# (a) pretraining
# ---------------------------------------------------------------------------------------


def env_act_rate(device: str, seconds: float) -> float:
    """Environment steps per second with a greedy action from the network on ``device``."""
    cfg = load_config("paper")
    env = dqn.make_env(cfg)
    net = QNetwork(generator=torch.Generator().manual_seed(0)).to(device)
    state = {"obs": env.reset(seed=0)[0], "episode": 0}

    def step() -> int:
        obs, _, terminated, truncated, _ = env.step(dqn.greedy_action(net, state["obs"]))
        if terminated or truncated:
            state["episode"] += 1
            obs, _ = env.reset(seed=state["episode"])
        state["obs"] = obs
        return 1

    return _rate(step, seconds, device)


def dqn_supports_device() -> bool:
    """Whether ``lander.learn.dqn.make_learner`` takes a device."""
    return "device" in inspect.signature(dqn.make_learner).parameters


def update_rate(device: str, seconds: float) -> tuple[float, str]:
    """DQN updates per second on ``device``, and how they were measured."""
    cfg = load_config("paper").dqn
    demos = _synthetic(5_000, 0)
    if dqn_supports_device():
        learner = dqn.make_learner(cfg, 0, device)
        mem = _synthetic(1_000, 1)
        for i in range(len(mem)):
            learner.memory.add(mem.obs[i], mem.action[i], mem.reward[i], mem.next_obs[i], False)

        def real() -> int:
            dqn.dqn_update(learner, demos, cfg)
            return 1

        return _rate(real, seconds, device), f"lander.learn.dqn.dqn_update on {device}"
    # lander.learn.dqn has no device yet: the update alone, with torch directly
    online = QNetwork(cfg.hidden, generator=torch.Generator().manual_seed(0)).to(device)
    target = QNetwork(cfg.hidden).to(device)
    target.load_state_dict(online.state_dict())
    opt = torch.optim.RMSprop(
        online.parameters(), lr=cfg.learning_rate, alpha=cfg.rmsprop_alpha, eps=cfg.rmsprop_eps
    )
    rng = np.random.default_rng(2)
    b = cfg.batch_agent + cfg.batch_demo

    def one() -> int:
        batch = demos.take(rng.integers(0, len(demos), size=b))
        obs, nxt = torch.from_numpy(batch.obs).to(device), torch.from_numpy(batch.next_obs)
        with torch.no_grad():
            q_next = target(nxt.to(device)).max(dim=1).values
        r, term = torch.from_numpy(batch.reward), torch.from_numpy(batch.terminal)
        y = dqn.td_targets(r.to(device), q_next, term.to(device), cfg.gamma)
        loss = squared_td_loss_backward(online, obs, torch.from_numpy(batch.action).to(device), y)
        opt.step()
        float(loss)  # the real update reads the loss back every step
        return 1

    return _rate(one, seconds, device), "torch directly: lander.learn.dqn has no device support"


def train_seed_rate(device: str, seconds: float, per_step_s: float) -> dict[str, float] | None:
    """``lander.learn.dqn.train_seed`` for about ``seconds``: steps/s and updates/s (None when
    ``lander.learn.dqn`` cannot run on ``device``)."""
    if device != "cpu" and not dqn_supports_device():
        return None
    episodes = max(1, min(50, round(seconds / (STEPS_PER_EPISODE * per_step_s))))
    over = {"dqn.episodes": episodes, "dqn.seeds": (0,), "dqn.checkpoint_every": 10_000}
    if dqn_supports_device():
        over["run.device"] = device
    cfg = load_config("paper", over)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        log = dqn.train_seed(cfg, 0, _synthetic(5_000, 0), Path(d), progress=False)
        dt = time.perf_counter() - t0
    steps = float(log["steps"].sum())
    updates = float(log["updates"][-1])
    return {"episodes": episodes, "steps": steps, "steps_s": steps / dt, "updates_s": updates / dt}


# ---------------------------------------------------------------------------------------
# (b) EQLM
# ---------------------------------------------------------------------------------------


def _eqlm_inputs(dtype: np.dtype, seed: int = 0):
    rng = np.random.default_rng(seed)
    h0 = np.tanh(rng.normal(size=(2_000, N_HIDDEN))).astype(dtype)
    t0 = rng.normal(size=(2_000, M_ACTIONS)).astype(dtype)
    A, beta = alg.ridge_init(h0, t0, 1.0)
    H = np.tanh(rng.normal(size=(K, N_HIDDEN))).astype(dtype)
    T = rng.normal(size=(K, M_ACTIONS)).astype(dtype)
    return A.astype(dtype), beta.astype(dtype), H, T


def numpy_update_time(dtype: str, seconds: float) -> float:
    """Seconds per ``lander.learn.eqlm.algebra.update`` call (numpy, CPU)."""
    A, beta, H, T = _eqlm_inputs(np.dtype(dtype))

    def one() -> int:
        alg.update(A, beta, H, T)
        return 1

    return 1.0 / _rate(one, seconds, "cpu")


def torch_update_time(dtype: str, device: str, seconds: float) -> float:
    """Seconds per update of the same algebra (eqs 12-14 in gain form) in torch on ``device``:
    S = H A H^T + I, G = A H^T S^-1 (an LU solve), beta' = beta + G (T - H beta),
    A' = A - G (H A)."""
    tdt = {"float32": torch.float32, "float64": torch.float64}[dtype]
    A, beta, H, T = (
        torch.from_numpy(x).to(device=device, dtype=tdt) for x in _eqlm_inputs(np.dtype(dtype))
    )
    eye = torch.eye(K, dtype=tdt, device=device)

    def one() -> int:
        HA = H @ A
        S = HA @ H.T + eye
        G = torch.linalg.solve(S, A @ H.T, left=False)
        beta_new = beta + G @ (T - H @ beta)
        A_new = A - G @ HA
        del beta_new, A_new
        return 1

    return 1.0 / _rate(one, seconds, device)


def eqlm_step_time(device: str, seconds: float) -> tuple[float, float]:
    """Seconds per environment step of online EQLM episodes (k = 80, an update every 4
    steps, float64, network on ``device``), and the mean episode length seen."""
    cfg = load_config("paper")
    env = dqn.make_env(cfg)
    net = QNetwork(generator=torch.Generator().manual_seed(0)).to(device)
    ecfg = replace(EQLMConfig(), k0_demo=1_000, k0_random=1_000)
    agent = EQLMAgent(
        net, _synthetic(20_000, 3), _synthetic(20_000, 4), ecfg, np.random.default_rng(0)
    )
    agent.initialise()
    snap = agent.snapshot()
    steps, episodes = 0, 0
    run_episode(env, agent, 10**6, update=True)  # warm-up
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds or episodes == 0:
        agent.restore(snap)
        steps += run_episode(env, agent, episodes, update=True)["steps"]
        episodes += 1
    return (time.perf_counter() - t0) / steps, steps / episodes


# ---------------------------------------------------------------------------------------
# (c) extrapolation
# ---------------------------------------------------------------------------------------


def paper_wall(
    pretrain_step_s: float, eqlm_ep_s: float, workers: int, pretrain_workers: int | None = None
) -> tuple[float, float]:
    """(pretraining, EQLM stages) wall seconds of the paper preset with ``workers``
    single-thread processes; whole runs are the unit (32 seeds, 160 + 27 + 31 + 1 + 3 runs),
    so more workers than runs do not help. ``pretrain_workers`` overrides the seed slots."""
    seed_s = PAPER_EPISODES * STEPS_PER_EPISODE * pretrain_step_s
    pw = workers if pretrain_workers is None else pretrain_workers
    pre = math.ceil(PAPER_SEEDS / pw) * seed_s
    eq = sum(math.ceil(runs / workers) * eps * eqlm_ep_s for _, runs, eps in EQLM_STAGES)
    return pre, eq


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", choices=("cpu", "cuda"), default=None)
    p.add_argument("--seconds", type=float, default=10.0, help="budget per measurement (s)")
    args = p.parse_args()
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        p.error("--device cuda: torch sees no CUDA device")
    limit_threads()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    name = torch.cuda.get_device_name() if device == "cuda" else "CPU, 1 thread"
    print(f"bench_gpu: device {device} ({name}), {cores} cores, {args.seconds:g} s per measurement")
    print(f"  torch {torch.__version__}, numpy {np.__version__}, load {os.getloadavg()[0]:.2f}")

    # (a)
    print("\n(a) DQN pretraining, one seed (7-300-200-300-147, batch 100 + 100)")
    env_s = env_act_rate(device, args.seconds)
    upd_s, how = update_rate(device, args.seconds)
    per_step = 1.0 / env_s + 1.0 / upd_s
    print(f"  env step + greedy action     {env_s:10.1f} steps/s")
    print(f"  update ({how})")
    print(f"                               {upd_s:10.1f} updates/s")
    print(f"  one step with its update     {per_step * 1e3:10.3f} ms   (sum of the two)")
    tr = train_seed_rate(device, args.seconds, per_step)
    if tr is None:
        print(
            "  train_seed                   not measured (lander.learn.dqn has no device support)"
        )
    else:
        print(
            f"  train_seed, {tr['episodes']} episodes, {tr['steps']:.0f} steps"
            f" (updates start after 200 steps)"
        )
        print(f"                               {tr['steps_s']:10.1f} env steps/s")
        print(f"                               {tr['updates_s']:10.1f} updates/s")

    # (b)
    print(f"\n(b) EQLM update, k={K}, N~={N_HIDDEN}, m={M_ACTIONS} (mean over a timed loop)")
    for dt in ("float32", "float64"):
        t_np = numpy_update_time(dt, args.seconds / 2)
        t_t = torch_update_time(dt, device, args.seconds / 2)
        print(
            f"  {dt}: lander.learn.eqlm.algebra.update (numpy, CPU) {t_np * 1e3:8.3f} ms;"
            f"  torch on {device} {t_t * 1e3:8.3f} ms"
        )
    eq_step, eq_len = eqlm_step_time("cpu", args.seconds)
    eqlm_ep = eq_step * STEPS_PER_EPISODE
    print(
        f"  online EQLM episode on the CPU (k=80, update every 4 steps, float64): "
        f"{eq_step * 1e3:.3f} ms/step (episodes here averaged {eq_len:.0f} steps; "
        f"{STEPS_PER_EPISODE} steps -> {eqlm_ep:.2f} s/episode)"
    )

    # (c)
    cpu_step = per_step
    if device != "cpu":  # the CPU rate, for the CPU-only rows
        cpu_step = (
            1.0 / env_act_rate("cpu", args.seconds / 2)
            + 1.0 / (update_rate("cpu", args.seconds / 2)[0])
        )
    n_eq = sum(r * e for _, r, e in EQLM_STAGES)
    print(
        f"\n(c) paper preset, extrapolated: pretraining {PAPER_SEEDS} seeds x {PAPER_EPISODES:,}"
        f" episodes x ~{STEPS_PER_EPISODE} steps, one update per step"
        f" ({cpu_step * 1e3:.2f} ms/step on one CPU core);"
    )
    print(
        f"    EQLM stages {n_eq:,} episodes (select 32x5x500 + 27x500, pareto 31x200, offline"
        f" 500, evaluate 3x500) at {eqlm_ep:.2f} s/episode; whole runs per worker"
    )
    print(f"  {'where':44s} {'pretrain':>13s} {'EQLM stages':>13s} {'total':>13s}")
    rows = [("this machine, 1 worker", 1), (f"this machine, {cores} local workers", cores)]
    rows += [
        (f"Ray cluster of {m} such machines ({m * cores} workers)", m * cores) for m in CLUSTERS
    ]
    for label, w in rows:
        pre, eq = paper_wall(cpu_step, eqlm_ep, w)
        print(
            f"  {label:44s} {_fmt_time(pre):>13s} {_fmt_time(eq):>13s} {_fmt_time(pre + eq):>13s}"
        )
    if device == "cuda":
        pre, eq = paper_wall(per_step, eqlm_ep, cores, pretrain_workers=1)
        label = f"one GPU, seeds in turn (+{cores} CPU workers)"
        print(
            f"  {label:44s} {_fmt_time(pre):>13s} {_fmt_time(eq):>13s} {_fmt_time(pre + eq):>13s}"
        )
    else:
        print(f"  {'one GPU':44s} not measured (run with --device cuda on a GPU)")
    print(
        "  (Ray rows: linear in machines up to one seed per worker, plus ~10 s of Ray start-up"
        " per stage; local rows assume idle cores)"
    )


if __name__ == "__main__":
    main()
