"""``lander verify``: re-run short prefixes from scratch and compare with the shipped records.

Anyone can confirm that the shipped numbers came from this code: the first episodes of
one pretraining seed, and the first episodes of runs of every EQLM stage (select, pareto,
offline, evaluate), are recomputed from the committed inputs and must equal the committed
per-episode records exactly (same machine type; floating-point results can differ across
CPU instruction sets).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from lander import artifacts
from lander.config import Config
from lander.pipeline import stages

PRETRAIN_PREFIX = 20
OFFLINE_PREFIX = 10
EQLM_PREFIX = 5


def _shipped_pretrain_log(cfg: Config, seed: int) -> dict[str, np.ndarray] | None:
    from lander.learn.dqn import seed_dir

    d = seed_dir(stages.stage_path(cfg, "pretrain"), seed)
    if (d / "log.npz").exists():
        return artifacts.load_npz(d / "log.npz")
    if (d / "checkpoint.pt").exists():  # a run still in progress: its checkpointed log
        ck = artifacts.load_torch(d / "checkpoint.pt")
        return {k: v.numpy() for k, v in ck["log"].items()}
    return None


def verify_pretrain(cfg: Config, seed: int, episodes: int = PRETRAIN_PREFIX) -> tuple[bool, str]:
    """Recompute the first ``episodes`` pretraining episodes of ``seed`` and compare."""
    from lander.learn.dqn import train_seed
    from lander.learn.replay import Transitions

    shipped = _shipped_pretrain_log(cfg, seed)
    if shipped is None:
        return False, f"no shipped pretraining log for seed {seed}"
    episodes = min(episodes, cfg.dqn.episodes)
    n = min(episodes, len(shipped["reward"]))
    if n < episodes:
        return False, f"the shipped log of seed {seed} has only {n} episodes"
    demos = Transitions.load(stages.require_current(cfg, "demos") / "demonstrations.npz")
    with tempfile.TemporaryDirectory() as tmp:
        log = train_seed(cfg, seed, demos, Path(tmp), stop_after=n, progress=False)
    bad = [k for k in log if not np.array_equal(log[k][:n], shipped[k][:n])]
    if bad:
        return False, f"pretrain seed {seed}: first {n} episodes differ in {bad}"
    return True, f"pretrain seed {seed}: first {n} episodes identical ({len(log)} fields)"


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a.astype(str), b.astype(str)))


def _verify_prefix(
    cfg: Config, stage: str, label: str, where: dict, run: dict, episodes: int
) -> tuple[bool, str]:
    """Re-run the first ``episodes`` of one task of ``stage`` (:func:`eqlm_run` arguments
    ``run``) and compare with the shipped records whose columns equal ``where``."""
    st = stages.stage_status(cfg, stage)
    if not st["current"]:
        return False, f"{stage} stage not current ({st['reason']})"
    shipped = stages.load_records(cfg, stage, include_diverged=True)
    for col, value in where.items():
        shipped = shipped[shipped[col] == value]
    if shipped.empty:
        return False, f"{label}: no shipped episodes"
    episodes = min(episodes, len(shipped))  # a smoke run's tasks are shorter than the prefix
    ours = stages._records_frame(stages.eqlm_run(cfg, stage, episodes=episodes, **run))
    cols = [c for c in ours.columns if c in shipped.columns]
    head = shipped.iloc[:episodes][cols].reset_index(drop=True)
    bad = [c for c in cols if not _same(ours[c].to_numpy(), head[c].to_numpy())]
    if bad:
        return False, f"{label}: first {episodes} episodes differ in {bad}"
    return True, f"{label}: first {episodes} episodes identical ({len(cols)} columns)"


def _common(cfg: Config, agent_seed: int, init_seed: int) -> dict:
    return dict(
        qnet_path=stages._qnet_path(cfg, agent_seed, None),
        demos_dir=str(stages.require_current(cfg, "demos")),
        agent_seed=agent_seed,
        init_seed=init_seed,
    )


def verify_select(cfg: Config, episodes: int = EQLM_PREFIX) -> list[tuple[bool, str]]:
    """The first episodes of the first pretrained agent's A seed 0 and of the best agent's
    best A seed (online EQLM runs of the select stage)."""
    sel = stages.load_selection(cfg)
    runs = [(cfg.dqn.seeds[0], 0), (sel["best_agent"], sel["best_init_seed"])]
    out = []
    for a, i in dict.fromkeys(runs):
        out.append(
            _verify_prefix(
                cfg,
                "select",
                f"select agent {a} A seed {i}",
                {"agent_seed": a, "init_seed": i},
                {**_common(cfg, a, i), "mode": "online"},
                episodes,
            )
        )
    return out


def verify_pareto(cfg: Config, episodes: int = EQLM_PREFIX) -> tuple[bool, str]:
    """The first episodes of the selected (minibatch, steps per update) pair."""
    s = stages._selected(cfg, None)
    k, n = s["minibatch"], s["steps_per_update"]
    return _verify_prefix(
        cfg,
        "pareto",
        f"pareto pair ({k}, {n})",
        {"minibatch": k, "steps_per_update": n},
        {
            **_common(cfg, s["agent_seed"], s["init_seed"]),
            "mode": "online",
            "minibatch": k,
            "steps_per_update": n,
        },
        episodes,
    )


def verify_offline(cfg: Config, episodes: int = OFFLINE_PREFIX) -> tuple[bool, str]:
    """Recompute the first ``episodes`` offline EQLM episodes (carried) and compare."""
    s = stages._selected(cfg, None)
    return _verify_prefix(
        cfg,
        "offline",
        "offline",
        {},
        {
            **_common(cfg, s["agent_seed"], s["init_seed"]),
            "mode": "offline",
            "minibatch": s["minibatch"],
            "steps_per_update": s["steps_per_update"],
        },
        episodes,
    )


def verify_evaluate(cfg: Config, episodes: int = EQLM_PREFIX) -> list[tuple[bool, str]]:
    """The first episodes of each of the three evaluated agents (Table 5)."""
    s = stages._selected(cfg, None)
    state = str(stages.require_current(cfg, "offline") / "offline_state.npz")
    base = {
        **_common(cfg, s["agent_seed"], s["init_seed"]),
        "minibatch": s["minibatch"],
        "steps_per_update": s["steps_per_update"],
    }
    agents = {
        "pretrained": {"mode": "fixed"},
        "offline_updated": {"mode": "fixed", "state_path": state},
        "online_updated": {"mode": "online", "state_path": state},
    }
    return [
        _verify_prefix(cfg, "evaluate", f"evaluate {a}", {"agent": a}, {**base, **kw}, episodes)
        for a, kw in agents.items()
    ]


#: The EQLM stages whose prefixes ``verify`` re-derives, in pipeline order.
EQLM_CHECKS = ("select", "pareto", "offline", "evaluate")


def verify(cfg: Config, quiet: bool = False) -> bool:
    """Re-derive the pretraining prefix and, for every EQLM stage with shipped artifacts,
    its prefixes. Fails if a check fails or none ran; a stage not shipped yet is reported
    as skipped (``lander status`` says which), and a stage shipped but stale fails."""
    results = [verify_pretrain(cfg, cfg.dqn.seeds[0])]
    checks = {
        "select": lambda: verify_select(cfg),
        "pareto": lambda: [verify_pareto(cfg)],
        "offline": lambda: [verify_offline(cfg)],
        "evaluate": lambda: verify_evaluate(cfg),
    }
    for stage in EQLM_CHECKS:
        if stages.stage_status(cfg, stage)["exists"]:
            results.extend(checks[stage]())
        else:
            results.append((None, f"{stage}: not shipped yet for this preset (skipped)"))
    for ok, msg in results:
        if not quiet or ok is False:
            mark = {True: "ok  ", False: "FAIL", None: "skip"}[ok]
            print(f"[{mark}] {msg}")
    ran = [ok for ok, _ in results if ok is not None]
    return bool(ran) and all(ran)
