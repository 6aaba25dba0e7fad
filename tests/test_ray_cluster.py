"""A real two-node Ray cluster on loopback, as a user who outgrows one machine meets it.

``ray start --head`` (node a) and ``ray start --address`` (node b, its own process group)
make a cluster of two nodes with one CPU each, token-authenticated; the sweep goes through
``run_tasks(..., address=...)`` exactly as ``lander run --backend ray --address`` sends it.
Node b is killed mid-sweep; a third node started in its own mount namespace cannot see the
artifact folder. Slow (Ray starts three times): ``make test`` runs it in its own process.
"""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

ray = pytest.importorskip("ray", reason="the Ray backend needs the extra: pip install -e '.[ray]'")

from lander import artifacts  # noqa: E402
from lander.config import load_config  # noqa: E402
from lander.learn.dqn import seed_dir  # noqa: E402
from lander.pipeline.parallel import SharedFilesystemError, run_tasks  # noqa: E402
from lander.pipeline.pretraining import pretrain_one  # noqa: E402
from lander.testing import pretrain_hang_on_node, random_transitions  # noqa: E402

TINY = {"dqn.hidden": (16, 16, 16), "dqn.episodes": 3, "dqn.checkpoint_every": 1}
RAY = str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """The head node and the worker nodes started for the module."""

    def __init__(self, tmp: Path) -> None:
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "RAY_AUTH_MODE": "token",
            "RAY_AUTH_TOKEN": secrets.token_hex(16),
            "RAY_USAGE_STATS_ENABLED": "0",
            # Ray refuses a second node in its single-machine mode
            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "1",
        }
        self.tmp = tmp
        self.nodes: dict[str, subprocess.Popen] = {}

    def start_head(self) -> None:
        subprocess.run(
            [RAY, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={self.port}",
             "--num-cpus=1", '--resources={"node_a": 1}', "--include-dashboard=false",
             "--disable-usage-stats"],
            env={**self.env, "LANDER_TEST_NODE": "a"},
            check=True,
            capture_output=True,
            timeout=120,
        )  # fmt: skip

    def start_node(self, name: str, wrap: list[str] | None = None) -> None:
        """A worker node in its own process group (``--block``: killing the group kills
        the node), optionally started through ``wrap`` (a shell line ending in exec)."""
        cmd = [RAY, "start", f"--address={self.address}", "--node-ip-address=127.0.0.1",
               "--num-cpus=1", f'--resources={{"node_{name}": 1}}', "--block"]  # fmt: skip
        if wrap:  # the shell line of wrap's last word, then exec of the node
            cmd = [*wrap[:-1], wrap[-1] + " " + " ".join(f"'{c}'" for c in cmd)]
        log = open(self.tmp / f"node_{name}.log", "w")  # noqa: SIM115 - lives with the node
        self.nodes[name] = subprocess.Popen(
            cmd,
            env={**self.env, "LANDER_TEST_NODE": name},
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def alive(self) -> list[dict]:
        return [n for n in ray.nodes() if n.get("Alive")]

    def wait_for(self, n_alive: int, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if len(self.alive()) == n_alive:
                return
            time.sleep(0.5)
        raise TimeoutError(f"{len(self.alive())} Ray nodes alive, waited for {n_alive}")

    def kill(self, name: str) -> None:
        os.killpg(self.nodes[name].pid, signal.SIGKILL)
        self.nodes[name].wait(timeout=30)

    def stop(self) -> None:
        for p in self.nodes.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
        subprocess.run([RAY, "stop", "--force"], env=self.env, capture_output=True, timeout=120)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("ray_cluster"))
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN")}
    os.environ.update({k: c.env[k] for k in saved})  # the driver authenticates too
    try:
        c.start_head()
        c.start_node("b")
        ray.init(address=c.address, log_to_driver=False, configure_logging=False)
        c.wait_for(2)
        yield c
    finally:
        ray.shutdown()
        c.stop()
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)


def _demos_file(path, n=500, seed=0):
    random_transitions(n, seed).save(path)
    return str(path)


def _tasks(cfg, out, demos, resume=False):
    return [
        dict(cfg=cfg, seed=s, out_dir=str(out), demos_path=demos, resume=resume,
             stop_after=None, progress=False)
        for s in (0, 1)
    ]  # fmt: skip


def _assert_same(a, b):
    for s in (0, 1):
        la = artifacts.load_npz(seed_dir(a, s) / "log.npz")
        lb = artifacts.load_npz(seed_dir(b, s) / "log.npz")
        for k in la:
            np.testing.assert_array_equal(la[k], lb[k], err_msg=f"seed {s} log {k}")
        wa = artifacts.load_torch(seed_dir(a, s) / "qnet.pt")
        wb = artifacts.load_torch(seed_dir(b, s) / "qnet.pt")
        assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_sweep_through_the_address_equals_the_local_backend(cluster, tmp_path):
    # two nodes, each with its own resource (Ray registers them under the host's address
    # in cluster mode; the driver and the nodes reach the head on loopback)
    res = [n["Resources"] for n in cluster.alive()]
    assert sorted(k for r in res for k in r if k.startswith("node_")) == ["node_a", "node_b"]
    cfg = load_config("smoke", TINY)
    demos = _demos_file(tmp_path / "demos.npz")
    local, viaray = tmp_path / "local", tmp_path / "ray"
    run_tasks(pretrain_one, _tasks(cfg, local, demos), 1)
    ran = run_tasks(
        pretrain_one, _tasks(cfg, viaray, demos), 2, "ray", cluster.address, shared_dir=tmp_path
    )
    assert [r["seed"] for r in ran] == [0, 1]
    _assert_same(local, viaray)


def test_a_node_that_cannot_see_the_artifact_folder_is_a_clear_error(cluster, tmp_path):
    if shutil.which("unshare") is None:
        pytest.skip("needs util-linux unshare to give a node its own mount namespace")
    probe = subprocess.run(
        ["unshare", "--mount", "--propagation", "private", "true"], capture_output=True
    )
    if probe.returncode:
        pytest.skip(f"no mount namespace here: {probe.stderr.decode().strip()}")
    # node c sees an empty tmpfs where the driver's artifact folder is
    cluster.start_node(
        "c",
        ["unshare", "--mount", "--propagation", "private", "sh", "-c",
         f"mount -t tmpfs tmpfs '{tmp_path}' && exec"],
    )  # fmt: skip
    try:
        cluster.wait_for(3)
        with pytest.raises(SharedFilesystemError, match="cannot see the artifact folder") as e:
            run_tasks(pretrain_one, [], 1, "ray", cluster.address, shared_dir=tmp_path)
            run_tasks(len, [dict(obj=[1])], 1, "ray", cluster.address, shared_dir=tmp_path)
        assert str(tmp_path) in str(e.value) and "shared filesystem" in str(e.value)
        assert not list(tmp_path.glob(".lander-shared-*"))  # the marker is removed
    finally:
        cluster.kill("c")
        cluster.wait_for(2)


def test_a_node_killed_mid_sweep_has_its_task_rerun_on_the_other(cluster, tmp_path):
    cfg = load_config("smoke", TINY)
    demos = _demos_file(tmp_path / "demos.npz")
    local, viaray = tmp_path / "local", tmp_path / "ray"
    run_tasks(pretrain_one, _tasks(cfg, local, demos), 1)
    marker = tmp_path / "hung_on_b"
    tasks = [dict(t, marker=str(marker), hang_node="b") for t in _tasks(cfg, viaray, demos, True)]
    out: dict = {}

    def sweep():
        try:
            out["ran"] = run_tasks(
                pretrain_hang_on_node, tasks, 2, "ray", cluster.address, shared_dir=tmp_path
            )
        except BaseException as exc:  # noqa: BLE001 - reported below
            out["error"] = exc

    t = threading.Thread(target=sweep)
    t.start()
    deadline = time.monotonic() + 180
    while not marker.exists():
        assert time.monotonic() < deadline and t.is_alive(), out.get("error")
        time.sleep(0.2)
    cluster.kill("b")  # node b dies with its seed's checkpoint one episode in
    t.join(timeout=300)
    assert not t.is_alive() and "error" not in out, out.get("error")
    assert [r["seed"] for r in out["ran"]] == [0, 1]
    _assert_same(local, viaray)  # the retried seed resumed on node a: nothing lost
    cluster.wait_for(1)  # and the cluster has marked node b dead
