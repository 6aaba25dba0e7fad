"""Helpers for the tests of the parallel backends, at module level so that process-pool
and Ray workers can import them by name, and the pre-#19 DQN update that the tests and the
benchmark compare against. Not used by the pipeline itself."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

from lander.pipeline.parallel import THREAD_VARS


def square_after(x: int, delay: float = 0.0) -> int:
    """Test helper: ``x * x`` after sleeping ``delay`` seconds (deterministic)."""
    time.sleep(delay)
    return x * x


def fail_on(x: int, bad: int, attempts: str | None = None) -> int:
    """Test helper: ``x * x``, or ValueError when ``x == bad`` (a real task error); each
    attempt at the bad task appends a line to the file ``attempts`` when given."""
    if x == bad:
        if attempts is not None:
            with open(attempts, "a") as f:
                f.write(f"{os.getpid()}\n")
        raise ValueError(f"task {x} failed on purpose")
    return x * x


def worker_threads() -> dict[str, Any]:
    """Test helper: the thread settings a task runs with."""
    import torch
    from threadpoolctl import threadpool_info

    return {
        "torch": torch.get_num_threads(),
        "blas": sorted({d["num_threads"] for d in threadpool_info()}),
        **{k: os.environ.get(k) for k in THREAD_VARS},
    }


def crash_once(x: int, marker: str) -> int:
    """Test helper: the first attempt (no ``marker`` file yet) creates the marker and dies
    by SIGKILL, as a worker killed mid-task would; a later attempt returns ``x * x``.
    Never call it in the test process itself."""
    path = Path(marker)
    if not path.exists():
        path.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return x * x


def pretrain_crash_once(marker: str, **task: Any) -> dict[str, Any]:
    """Test helper: :func:`lander.pipeline.pretraining.pretrain_one` whose first attempt (no
    ``marker`` file yet) stops after one episode, leaving the checkpoint a worker killed
    mid-seed leaves, and dies by SIGKILL; the retry runs the task as given (which should
    pass ``resume=True`` to continue from the checkpoint). Never call it in the test
    process itself."""
    from lander.pipeline.pretraining import pretrain_one

    path = Path(marker)
    if not path.exists():
        pretrain_one(**{**task, "stop_after": 1})
        path.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return pretrain_one(**task)


def report_pid_and_sleep(folder: str, delay: float) -> int:
    """Test helper: write this worker's pid as a file name in ``folder``, then sleep
    ``delay`` seconds (a long task a killed parent leaves running, unless it dies too)."""
    Path(folder, str(os.getpid())).touch()
    time.sleep(delay)
    return os.getpid()


def reference_dqn_update(learner, demos, cfg) -> float:
    """The DQN update as written before #19: the target through ``nn.Module`` calls, the
    hand-written backward with fresh gradient tensors, ``optimizer.step()``, and
    ``load_state_dict`` target copies; returns the loss. An independent formulation of
    :func:`lander.learn.dqn.dqn_update`'s arithmetic: ``tests/test_dqn.py`` holds the two
    bitwise equal, ``bench/bench_dqn.py`` times it as the pre-#19 peer."""
    import numpy as np
    import torch
    from torch import nn

    from lander.learn.dqn import td_targets

    agent = learner.memory.sample(cfg.batch_agent)
    demo = demos.sample(cfg.batch_demo, learner.demo_rng)

    def batch(a, b):
        return torch.from_numpy(np.concatenate([a, b]))

    obs, action = batch(agent.obs, demo.obs), batch(agent.action, demo.action)
    reward, terminal = batch(agent.reward, demo.reward), batch(agent.terminal, demo.terminal)
    with torch.no_grad():
        nxt = learner.target(batch(agent.next_obs, demo.next_obs)).max(dim=1).values
        y = td_targets(reward, nxt, terminal, cfg.gamma)
        net = learner.online
        linears = [m for m in net.body if isinstance(m, nn.Linear)]
        acts = [obs]
        for lin in linears:
            acts.append(torch.tanh(torch.addmm(lin.bias, acts[-1], lin.weight.T)))
        top, w_rows = acts[-1], net.head.weight[action]
        err = (top * w_rows).sum(dim=1) - y
        loss = torch.mean(err * err)
        g = (2.0 / err.numel()) * err
        head_grad = torch.zeros_like(net.head.weight)
        head_grad.index_add_(0, action, g[:, None] * top)
        net.head.weight.grad = head_grad
        delta = (g[:, None] * w_rows) * (1.0 - top * top)
        for i in range(len(linears) - 1, -1, -1):
            linears[i].weight.grad = delta.T @ acts[i]
            linears[i].bias.grad = delta.sum(dim=0)
            if i > 0:
                delta = (delta @ linears[i].weight) * (1.0 - acts[i] * acts[i])
    learner.optimizer.step()
    learner.updates += 1
    if learner.updates % cfg.target_sync == 0:
        learner.target.load_state_dict(learner.online.state_dict())
    return float(loss)


def pretrain_hang_on_node(marker: str, hang_node: str, **task: Any) -> dict[str, Any]:
    """Test helper for a node killed mid-sweep: on the node whose ``LANDER_TEST_NODE``
    environment is ``hang_node``, the first attempt (no ``marker`` yet) pretrains one
    episode (its checkpoint), creates ``marker`` and then waits to be killed with its node;
    anywhere else, or once ``marker`` exists, it runs
    :func:`lander.pipeline.pretraining.pretrain_one` as given (``resume=True`` continues
    the checkpoint). Never call it in the test process itself."""
    from lander.pipeline.pretraining import pretrain_one

    path = Path(marker)
    if os.environ.get("LANDER_TEST_NODE") == hang_node and not path.exists():
        pretrain_one(**{**task, "stop_after": 1})
        path.touch()
        time.sleep(600)  # the test kills this node long before
    return pretrain_one(**task)


def random_transitions(n: int = 500, seed: int = 0):
    """Test helper: ``n`` random (obs, action, reward, next obs, terminal) transitions
    standing in for a demonstration memory, from ``default_rng(seed)``."""
    import numpy as np

    from lander.learn.replay import Transitions

    rng = np.random.default_rng(seed)
    return Transitions.from_lists(
        rng.normal(size=(n, 7)),
        rng.integers(0, 147, n),
        rng.normal(size=n),
        rng.normal(size=(n, 7)),
        (rng.random(n) < 0.05).astype(float),
    )


def filled_learner(cfg, seed: int = 0):
    """Test helper: :func:`lander.learn.dqn.make_learner` for the DQN config ``cfg`` with 300
    random transitions (reward 0.1, none terminal) in its replay memory, from
    ``default_rng(1)``, so that an update can sample a minibatch at once."""
    import numpy as np

    from lander.learn.dqn import make_learner

    learner = make_learner(cfg, seed)
    rng = np.random.default_rng(1)
    for _ in range(300):
        learner.memory.add(
            rng.normal(size=7), int(rng.integers(147)), 0.1, rng.normal(size=7), False
        )
    return learner
