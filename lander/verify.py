"""``lander verify``: re-run short prefixes from scratch and compare with the shipped records.

Anyone can confirm that the shipped numbers came from this code: the first episodes of
one pretraining seed, and the first offline EQLM episodes, are recomputed from the
committed inputs and must equal the committed per-episode records exactly (same machine
type; floating-point results can differ across CPU instruction sets).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from lander import artifacts, experiments
from lander.config import Config

PRETRAIN_PREFIX = 20
OFFLINE_PREFIX = 10


def _shipped_pretrain_log(cfg: Config, seed: int) -> dict[str, np.ndarray] | None:
    from lander.dqn import seed_dir

    d = seed_dir(experiments.stage_path(cfg, "pretrain"), seed)
    if (d / "log.npz").exists():
        return artifacts.load_npz(d / "log.npz")
    if (d / "checkpoint.pt").exists():  # a run still in progress: its checkpointed log
        ck = artifacts.load_torch(d / "checkpoint.pt")
        return {k: v.numpy() for k, v in ck["log"].items()}
    return None


def verify_pretrain(cfg: Config, seed: int, episodes: int = PRETRAIN_PREFIX) -> tuple[bool, str]:
    """Recompute the first ``episodes`` pretraining episodes of ``seed`` and compare."""
    from lander.dqn import train_seed
    from lander.replay import Transitions

    shipped = _shipped_pretrain_log(cfg, seed)
    if shipped is None:
        return False, f"no shipped pretraining log for seed {seed}"
    n = min(episodes, len(shipped["reward"]))
    if n < episodes:
        return False, f"the shipped log of seed {seed} has only {n} episodes"
    demos = Transitions.load(experiments.require_current(cfg, "demos") / "demonstrations.npz")
    with tempfile.TemporaryDirectory() as tmp:
        log = train_seed(cfg, seed, demos, Path(tmp), stop_after=n, progress=False)
    bad = [k for k in log if not np.array_equal(log[k][:n], shipped[k][:n])]
    if bad:
        return False, f"pretrain seed {seed}: first {n} episodes differ in {bad}"
    return True, f"pretrain seed {seed}: first {n} episodes identical ({len(log)} fields)"


def verify_offline(cfg: Config, episodes: int = OFFLINE_PREFIX) -> tuple[bool, str]:
    """Recompute the first ``episodes`` offline EQLM episodes and compare."""
    st = experiments.stage_status(cfg, "offline")
    if not st["current"]:
        return False, f"offline stage not current ({st['reason']})"
    shipped = experiments.load_records(cfg, "offline")
    s = experiments._selected(cfg, None)
    rows = experiments._eqlm_run(
        cfg,
        "offline",
        experiments._qnet_path(cfg, s["agent_seed"], None),
        str(experiments.require_current(cfg, "demos")),
        s["agent_seed"],
        s["init_seed"],
        episodes,
        "offline",
        s["minibatch"],
        s["steps_per_update"],
    )
    ours = experiments._records_frame(rows)
    cols = [c for c in ours.columns if c in shipped.columns]
    head = shipped.iloc[:episodes][cols].reset_index(drop=True)
    bad = [c for c in cols if not np.array_equal(ours[c].to_numpy(), head[c].to_numpy())]
    if bad:
        return False, f"offline: first {episodes} episodes differ in {bad}"
    return True, f"offline: first {episodes} episodes identical ({len(cols)} columns)"


def verify(cfg: Config, quiet: bool = False) -> bool:
    """Run every check whose shipped artifacts exist; fail if a check fails or none ran."""
    results = []
    results.append(verify_pretrain(cfg, cfg.dqn.seeds[0]))
    if experiments.stage_status(cfg, "offline")["exists"]:
        results.append(verify_offline(cfg))
    else:
        results.append((None, "offline: not shipped yet for this preset (skipped)"))
    for ok, msg in results:
        if not quiet or ok is False:
            mark = {True: "ok  ", False: "FAIL", None: "skip"}[ok]
            print(f"[{mark}] {msg}")
    ran = [ok for ok, _ in results if ok is not None]
    return bool(ran) and all(ran)
