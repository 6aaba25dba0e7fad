"""Helpers for the tests of the parallel backends, at module level so that process-pool
and Ray workers can import them by name. Not used by the pipeline itself."""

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
    """Test helper: :func:`lander.pipeline.pretraining._pretrain_one` whose first attempt (no
    ``marker`` file yet) stops after one episode, leaving the checkpoint a worker killed
    mid-seed leaves, and dies by SIGKILL; the retry runs the task as given (which should
    pass ``resume=True`` to continue from the checkpoint). Never call it in the test
    process itself."""
    from lander.pipeline.pretraining import _pretrain_one

    path = Path(marker)
    if not path.exists():
        _pretrain_one(**{**task, "stop_after": 1})
        path.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return _pretrain_one(**task)


def report_pid_and_sleep(folder: str, delay: float) -> int:
    """Test helper: write this worker's pid as a file name in ``folder``, then sleep
    ``delay`` seconds (a long task a killed parent leaves running, unless it dies too)."""
    Path(folder, str(os.getpid())).touch()
    time.sleep(delay)
    return os.getpid()
