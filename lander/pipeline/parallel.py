"""Where independent pieces (seeds, pairs, episode chunks) run: inline, a process pool or Ray.

Every worker runs one thread (``torch.set_num_threads(1)`` and one BLAS thread): two
single-thread processes scale on two cores, two threads in one process do not. Results
come back in task order, so the outcome does not depend on which worker finished first.

Two backends, with the same results:

* ``"local"`` (the default): in-process when ``workers <= 1`` or there is one task, else a
  spawn-context process pool of ``workers`` processes. The workers die with the process
  that started them, however it ends (``kill -9`` included): on Linux each asks the kernel
  for SIGKILL when its parent dies (``PR_SET_PDEATHSIG``), elsewhere a thread in each
  watches its parent; so no orphan goes on writing what a new run of the stage writes.
* ``"ray"`` (``pip install -e '.[ray]'``): one Ray task per piece, one CPU and one thread
  each. With no ``address`` a private local Ray instance is started (``workers`` CPUs,
  loopback only, no dashboard, no usage statistics) and shut down afterwards; with an
  ``address`` the pieces go to that existing cluster, whose every node needs the same
  ``lander`` installed and the artifact folders at the same path (a shared filesystem).
  That folder is checked before any task starts (:func:`check_shared_folder`). A worker
  process that dies mid-task (killed, out of memory, node lost) has its task re-run by Ray
  (measured on a two-node cluster on loopback: ``tests/test_ray_cluster.py``); a Python
  exception raised by a task is a real error and propagates.
  When the driver (the ``lander`` process) is killed, Ray ends its work itself: a private
  local instance's GCS and raylet are started with ``PR_SET_PDEATHSIG`` on Linux (Ray's
  kernel fate-sharing) and die at once, and the task workers exit when their raylet has
  gone (measured with ``kill -9`` of a driver running two tasks: workers gone after about
  2.5 s; Ray's dashboard and runtime-env agents, which write nothing of ours, after about
  60 s). On an existing cluster (a killed driver not measured here; a killed node is) the
  GCS marks the dead driver's job finished and the raylets end the job's workers.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager, suppress
from typing import Any

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: The valid values of ``backend``.
BACKENDS = ("local", "ray")
#: How to get the optional Ray dependency.
RAY_INSTALL = "pip install -e '.[ray]'"
#: How often Ray re-runs a task whose worker process died (not one that raised).
RAY_MAX_RETRIES = 3
_RAY_CLUSTER_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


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


#: ``prctl`` option: the signal this process gets when its parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1
#: How often a worker without ``prctl`` looks whether its parent is still there.
PARENT_POLL_S = 1.0


def die_with_parent(parent_pid: int) -> None:
    """End this process (SIGKILL) when ``parent_pid``, its parent, dies.

    On Linux the kernel does it (``prctl(PR_SET_PDEATHSIG, SIGKILL)``, asked for through
    ctypes); it fires when the thread that started this process ends, which for a process
    pool is the thread running :func:`run_tasks`, alive until the pool is shut down. If the
    parent died before the request was made, this process is an orphan already and exits.
    Elsewhere a daemon thread polls the parent pid every :data:`PARENT_POLL_S` seconds.
    """
    import signal
    import sys

    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        if os.getppid() != parent_pid:
            os._exit(1)
        return
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="lander-parent-watch", daemon=True).start()


def _init_worker(parent_pid: int | None = None) -> None:
    if parent_pid is not None:
        die_with_parent(parent_pid)
    limit_threads()


class SharedFilesystemError(RuntimeError):
    """A node of a Ray cluster cannot see the artifact folder the driver writes to."""


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[dict[str, Any]],
    workers: int,
    backend: str = "local",
    address: str | None = None,
    shared_dir: str | os.PathLike | None = None,
) -> list[Any]:
    """Run ``fn(**task)`` for every task and return the results in task order.

    ``fn`` must be importable by name in the workers (a module-level function of an
    installed module). ``backend`` is ``"local"`` or ``"ray"``; ``address`` (Ray only) is
    an existing cluster's address, ``None`` or empty for a private local instance. On an
    existing cluster every node must see ``shared_dir`` (default: the artifact folder,
    :data:`lander.artifacts.DATA_ROOT`) at the same path: it is checked first
    (:func:`check_shared_folder`), and a node that cannot is a
    :class:`SharedFilesystemError` before any task starts.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    if backend == "ray":
        return _run_ray(fn, tasks, workers, address or None, shared_dir)
    return _run_local(fn, tasks, workers)


# ---------------------------------------------------------------------------------------
# local
# ---------------------------------------------------------------------------------------


def _run_local(fn: Callable[..., Any], tasks: Sequence[dict[str, Any]], workers: int) -> list:
    """In-process when ``workers <= 1`` or one task, else a spawn-context process pool."""
    if workers <= 1 or len(tasks) <= 1:
        _init_worker()
        return [fn(**t) for t in tasks]
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: "1" for k in THREAD_VARS})  # inherited by spawned workers
    try:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(
            min(workers, len(tasks)),
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(os.getpid(),),
        ) as pool:
            futures = [pool.submit(fn, **t) for t in tasks]
            return [f.result() for f in futures]
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ---------------------------------------------------------------------------------------
# ray
# ---------------------------------------------------------------------------------------


def import_ray():
    """The ``ray`` module, or ImportError saying how to install the optional extra."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            f"backend 'ray' needs the optional Ray dependency: {RAY_INSTALL} "
            f"(or choose run.backend=local)"
        ) from exc
    return ray


@contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[Any]:
    """Ray initialised for the block; yields the ``ray`` module.

    Reuses an already initialised Ray (and leaves it running). Otherwise connects to
    ``address``, or starts a private local instance with ``workers`` CPUs, bound to the
    loopback interface, without dashboard, usage statistics or worker output on the
    driver's terminal (the workers' logs stay in Ray's session folder), and shuts down
    what it started when the block ends.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    common: dict[str, Any] = dict(log_to_driver=False, configure_logging=False)
    if address:
        ray.init(address=address, **common)
    else:
        with _loopback_only(ray):
            # "local" starts a new instance even if RAY_ADDRESS names a cluster
            ray.init(
                address="local",
                num_cpus=max(1, int(workers)),
                include_dashboard=False,
                _node_ip_address="127.0.0.1",
                **common,
            )
    try:
        yield ray
    finally:
        ray.shutdown()


@contextmanager
def _loopback_only(ray: Any) -> Iterator[None]:
    """Make Ray's local instance listen on 127.0.0.1 only, for the block.

    On Linux Ray replaces a loopback ``_node_ip_address`` by the host's routable address
    (so that other machines could join) unless its single-machine mode is on, the mode it
    uses by default on macOS and Windows: ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``. That
    variable is read when ``ray`` is imported, so the constant it sets is switched too,
    and both are restored after ``ray.init`` (Ray's own processes keep the environment
    they were started with; a later connection to a real cluster is unaffected).
    """
    consts = getattr(getattr(ray, "_private", None), "ray_constants", None)
    saved_env = os.environ.get(_RAY_CLUSTER_VAR)
    saved_const = getattr(consts, "ENABLE_RAY_CLUSTER", None)
    os.environ[_RAY_CLUSTER_VAR] = "0"
    if saved_const is not None:
        consts.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if saved_const is not None:
            consts.ENABLE_RAY_CLUSTER = saved_const
        if saved_env is None:
            os.environ.pop(_RAY_CLUSTER_VAR, None)
        else:
            os.environ[_RAY_CLUSTER_VAR] = saved_env


def _ray_call(fn: Callable[..., Any], task: dict[str, Any]) -> Any:
    """Body of one Ray task: one thread, then ``fn(**task)``."""
    limit_threads()
    return fn(**task)


def _sees_marker(path: str, token: str) -> tuple[str, bool]:
    """Body of the probe task: (this node's id, whether ``path`` holds ``token``)."""
    import ray

    node = ray.get_runtime_context().get_node_id()
    try:
        with open(path) as f:
            return node, f.read() == token
    except OSError:
        return node, False


def check_shared_folder(ray: Any, folder: str | os.PathLike) -> None:
    """Every alive node of the cluster sees ``folder`` as the driver does: the driver
    writes a marker file with a random token there and one probe task pinned to each node
    reads it back. Raises :class:`SharedFilesystemError` naming the nodes that cannot."""
    import secrets
    from pathlib import Path

    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    folder = Path(folder).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(16)
    marker = folder / f".lander-shared-{token[:12]}"
    marker.write_text(token)
    try:
        probe = ray.remote(num_cpus=0)(_sees_marker)
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        refs = [
            probe.options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
            ).remote(str(marker), token)
            for n in nodes
        ]
        blind = [
            f"{n['NodeManagerAddress']} ({node[:12]})"
            for n, (node, seen) in zip(nodes, ray.get(refs), strict=True)
            if not seen
        ]
    finally:
        marker.unlink(missing_ok=True)
    if blind:
        raise SharedFilesystemError(
            f"Ray node(s) {', '.join(blind)} cannot see the artifact folder {folder}: the ray "
            "backend on an existing cluster needs every node to see the artifact folders at "
            "the same path (a shared filesystem; set LANDER_DATA to a path every node mounts)"
        )


def _run_ray(
    fn: Callable[..., Any],
    tasks: Sequence[dict[str, Any]],
    workers: int,
    address: str | None,
    shared_dir: str | os.PathLike | None = None,
) -> list[Any]:
    """One Ray task per piece (1 CPU, 1 thread, retried if its worker dies); on an existing
    cluster, the shared folder checked first."""
    if not tasks:
        return []
    with ray_session(workers, address) as ray:
        if address:
            from lander.artifacts import DATA_ROOT

            check_shared_folder(ray, DATA_ROOT if shared_dir is None else shared_dir)
        remote = ray.remote(_ray_call).options(
            num_cpus=1,
            max_retries=RAY_MAX_RETRIES,
            retry_exceptions=False,
            runtime_env={"env_vars": {k: "1" for k in THREAD_VARS}},
        )
        refs = [remote.remote(fn, dict(t)) for t in tasks]
        try:
            return list(ray.get(refs))
        except BaseException:
            for ref in refs:  # stop the rest of the sweep; never mask the first error
                with suppress(Exception):
                    ray.cancel(ref, force=True)
            raise
