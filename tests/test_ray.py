"""The Ray backend of lander.pipeline.parallel against the local one, on a real local Ray instance.

One Ray instance (2 CPUs, loopback only) serves the module; one test starts and stops its
own through ``run_tasks``. Task helpers live in ``lander.pipeline.parallel`` (tests/ is not a
package, so Ray workers could not import them from here).
"""

import sys

import numpy as np
import pytest
import torch

ray = pytest.importorskip("ray", reason="the Ray backend needs the extra: pip install -e '.[ray]'")

from lander import artifacts  # noqa: E402
from lander.config import load_config  # noqa: E402
from lander.learn.dqn import seed_dir  # noqa: E402
from lander.pipeline.parallel import (  # noqa: E402
    RAY_INSTALL,
    ray_session,
    run_tasks,
)
from lander.pipeline.pretraining import pretrain_one  # noqa: E402
from lander.testing import (  # noqa: E402
    crash_once,
    fail_on,
    pretrain_crash_once,
    random_transitions,
    square_after,
    worker_threads,
)

TINY = {"dqn.hidden": (16, 16, 16), "dqn.episodes": 2, "dqn.checkpoint_every": 1}


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance for the module, started as run_tasks starts its own."""
    with ray_session(2) as r:
        yield r


def _demos_file(path, n=500, seed=0):
    random_transitions(n, seed).save(path)
    return str(path)


def _pretrain_tasks(cfg, out, demos_path, resume=False):
    return [
        dict(
            cfg=cfg,
            seed=s,
            out_dir=str(out),
            demos_path=demos_path,
            resume=resume,
            stop_after=None,
            progress=False,
        )
        for s in (0, 1)
    ]


def _assert_same_seeds(a, b, seeds=(0, 1)):
    for s in seeds:
        la = artifacts.load_npz(seed_dir(a, s) / "log.npz")
        lb = artifacts.load_npz(seed_dir(b, s) / "log.npz")
        assert la.keys() == lb.keys()
        for k in la:
            np.testing.assert_array_equal(la[k], lb[k], err_msg=f"seed {s} log {k}")
        wa = artifacts.load_torch(seed_dir(a, s) / "qnet.pt")
        wb = artifacts.load_torch(seed_dir(b, s) / "qnet.pt")
        assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_run_tasks_starts_and_stops_its_own_instance():
    was = ray.is_initialized()
    tasks = [dict(x=i) for i in range(3)]
    assert run_tasks(square_after, tasks, 2, backend="ray") == [0, 1, 4]
    assert ray.is_initialized() == was  # shut down what it started, kept what it found


def test_unknown_backend_names_the_valid_ones():
    with pytest.raises(ValueError, match="'local', 'ray'|local, ray"):
        run_tasks(square_after, [dict(x=1)], 1, backend="dask")


def test_results_in_task_order_equal_local(ray_instance):
    # later tasks finish first: the order must still be the tasks' order
    tasks = [dict(x=i, delay=0.3 * (3 - i)) for i in range(4)]
    want = run_tasks(square_after, tasks, 1)
    assert run_tasks(square_after, tasks, 2, backend="ray") == want == [0, 1, 4, 9]
    assert run_tasks(square_after, [], 2, backend="ray") == []


def test_local_instance_is_loopback_only_with_one_thread_per_task(ray_instance):
    assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}
    assert ray.cluster_resources()["CPU"] == 2
    (threads,) = run_tasks(worker_threads, [{}], 2, backend="ray")
    assert threads["torch"] == 1 and threads["blas"] in ([], [1])
    assert threads["OMP_NUM_THREADS"] == threads["OPENBLAS_NUM_THREADS"] == "1"


def test_task_exception_propagates_without_retry(ray_instance, tmp_path):
    attempts = tmp_path / "attempts.txt"
    tasks = [dict(x=i, bad=1, attempts=str(attempts)) for i in range(3)]
    with pytest.raises(ValueError, match="task 1 failed on purpose"):
        run_tasks(fail_on, tasks, 2, backend="ray")
    assert len(attempts.read_text().splitlines()) == 1


def test_killed_worker_is_retried(ray_instance, tmp_path):
    tasks = [dict(x=i, marker=str(tmp_path / f"crashed_{i}")) for i in range(3)]
    got = run_tasks(crash_once, tasks, 2, backend="ray")
    assert all((tmp_path / f"crashed_{i}").exists() for i in range(3))  # each died once
    assert got == run_tasks(square_after, [dict(x=i) for i in range(3)], 1)


def test_pretraining_sweep_ray_equals_local(ray_instance, tmp_path):
    cfg = load_config("smoke", TINY)
    demos = _demos_file(tmp_path / "demos.npz")
    local, viaray = tmp_path / "local", tmp_path / "ray"
    run_tasks(pretrain_one, _pretrain_tasks(cfg, local, demos), 1)
    ran = run_tasks(pretrain_one, _pretrain_tasks(cfg, viaray, demos), 2, backend="ray")
    assert [r["seed"] for r in ran] == [0, 1] and all(r["episodes_done"] == 2 for r in ran)
    _assert_same_seeds(local, viaray)


def test_pretraining_worker_killed_mid_seed_resumes_to_the_same_result(ray_instance, tmp_path):
    cfg = load_config("smoke", TINY)
    demos = _demos_file(tmp_path / "demos.npz")
    local, viaray = tmp_path / "local", tmp_path / "ray"
    run_tasks(pretrain_one, _pretrain_tasks(cfg, local, demos), 1)
    tasks = [
        dict(t, marker=str(tmp_path / f"killed_{t['seed']}"))
        for t in _pretrain_tasks(cfg, viaray, demos, resume=True)
    ]
    run_tasks(pretrain_crash_once, tasks, 2, backend="ray")
    assert all((tmp_path / f"killed_{s}").exists() for s in (0, 1))
    _assert_same_seeds(local, viaray)


def test_missing_ray_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(ImportError) as exc:
        run_tasks(square_after, [dict(x=1)], 2, backend="ray")
    assert RAY_INSTALL in str(exc.value) and "pip install" in RAY_INSTALL
