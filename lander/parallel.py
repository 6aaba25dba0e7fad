"""Where independent pieces (seeds, pairs, episode chunks) run: inline or a process pool.

Every worker runs one thread (``torch.set_num_threads(1)`` and one BLAS thread): two
single-thread processes scale on two cores, two threads in one process do not. Results
come back in task order, so the outcome does not depend on which worker finished first.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads() -> None:
    """One thread for torch and for numpy's BLAS in this process.

    On a shared 2-core machine a multithreaded BLAS oversubscribes the cores and a 2 ms
    EQLM update can take hundreds of milliseconds; the paper's onboard timing is a
    single-core measurement anyway.
    """
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)


def _init_worker() -> None:
    limit_threads()


def run_tasks(fn: Callable[..., Any], tasks: Sequence[dict[str, Any]], workers: int) -> list[Any]:
    """Run ``fn(**task)`` for every task; in-process when ``workers <= 1`` or one task."""
    if workers <= 1 or len(tasks) <= 1:
        _init_worker()
        return [fn(**t) for t in tasks]
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})  # inherited by spawned workers
    try:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(
            min(workers, len(tasks)), mp_context=ctx, initializer=_init_worker
        ) as pool:
            futures = [pool.submit(fn, **t) for t in tasks]
            return [f.result() for f in futures]
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
