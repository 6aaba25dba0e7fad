"""The ``gap`` stage (beyond the paper; chapter 9): why our numbers differ from the paper's,
measured.

It reads the demos, pretrain and evaluate stages (its inputs) and, read only and outside
the staleness rule, the seeds of the run at the other training length, ``gap.long_source``
(each file's episode and SHA-256 go into the provenance's extra fields, so a checkpoint
rewritten by a running pretraining never makes this stage stale). It writes:

* ``episodes.npz``: the evaluate stage's episodes, their initial states joined with the
  outcomes of its three agents (the free-fall rule of :mod:`lander.analysis.gap_stats`);
* ``agents.npz``: every pretrained agent of this preset (``dqn.seeds``) and every
  other-length seed found, fixed weights, greedy, on the same episodes;
* ``replay.npz``: one free-fall episode of the evaluated agent step by step (state, action,
  thrust, all 147 Q-values, the eq 19-24 target) and the landing in the same region
  nearest to it in initial state;
* ``demos.npz``: the demonstrations, their initial states and whether they land;
* ``experiments.npz``: the experiments on the free-fall episodes (below);
* ``pretrain_windows.npz``: the free-fall rate per window of pretraining episodes, from
  the logs, overall and in the failure region, for both lengths;
* ``snapshots.npz``: the late-training snapshots (``run.snapshots_before_end``) of this
  preset's seeds and of the other length's finished seeds, each on the same episodes;
* ``followers.npz``: the eq 19-24 velocity tracker (``gap.follower_gains``, with and
  without its quantisation carry) on the same episodes: what following the target costs;
* ``branches.npz``: each agent's flights that are not free falls, continued from the first
  state below each ``gap.branch_altitudes`` by itself and by the tracker (whole, or for
  the k thrust only), with the return and discounted return from there
  (:mod:`lander.analysis.touchdown_stats`): is the touchdown what the agent's objective asks?
* ``target.npz``: the descent speed of a lander that follows eqs 19-24 exactly;
* ``summary.json``: the numbers the chapter states.

The experiments, on the free-fall episodes of the evaluated agent, each the same episode
(initial state and disturbances) as the evaluate stage flew:

* ``tracker``: the demonstrations' controller (an optimal plan from the initial state,
  :func:`lander.demos.ocp.solve_ocp`, flown by :func:`lander.demos.tracking.plan_tracker`)
  for the whole episode: is the landing physically possible?
* ``takeover``: that tracker for the first N steps, then the agent;
* ``k_brake``: the agent's actions with full k thrust forced for the first N steps;
* ``ij_brake``: the agent's k thrust with full i and j braking forced for the first N steps;
* ``full_brake``: full braking on every axis (:func:`lander.analysis.gap_stats.braking_action`)
  for the first N steps, then the agent;
* ``rescue``: the agent for the first N steps, then a new plan from the state reached,
  flown by the tracker; the last N (to a disturbance period, ``env.disturbance_period``
  steps) after which it still lands is found by bisection.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.analysis import gap_stats, touchdown_stats
from lander.config import Config
from lander.pipeline import study  # noqa: F401 - every other stage registers before this one
from lander.pipeline.flights import (
    GreedyAgent,
    Policy,
    agent_task,
    fly,
    follower_rows,
    net_from_state,
)
from lander.pipeline.stages import (
    StageRun,
    eval_episode_seed,
    load_records,
    register_stage,
    require_current,
    stage_path,
)

#: Labels of the two lengths in the artifacts.
BOOK, LONG = "preset", "other length"
#: Generator labels, beside evaluate.seed: bootstrap of the intervals.
_BOOTSTRAP_STREAM = 18
#: The medians of each eq 19-24 follower in the summary.
_FOLLOWER_COLUMNS = ("fuel_used", "fuel_ij", "k_velocity", "ij_position", "reward")


# ---------------------------------------------------------------------------------------
# The other length's seeds
# ---------------------------------------------------------------------------------------


def long_seed_weights(
    cfg: Config, root: Path | None
) -> tuple[dict[int, dict[str, Any]], dict[int, int]]:
    """The other-length seeds of ``gap.long_source`` (``preset/stage``) to compare, and those
    left out (seed -> episodes trained). Finished seeds are read from qnet.pt and log.npz,
    running ones from checkpoint.pt (its online weights and log). Once any seed has
    finished, the seeds still training are left out: one a few hundred episodes in would set
    its exploration beside finished agents; before that, every running seed is read at its
    checkpoint. Each file is read with :func:`lander.artifacts.load_torch` between two
    SHA-256 sums that must agree (a checkpoint rewritten meanwhile is read again), and must
    carry that preset's per-seed config hash (:class:`~lander.artifacts.ArtifactError`
    otherwise), whether it is compared or not. Never writes there."""
    from lander.config import load_config
    from lander.learn.dqn import legacy_seed_hash, seed_config_hash, snapshot_paths

    preset, stage = cfg.gap.long_source.split("/", 1)
    other = load_config(preset)
    hashes = (seed_config_hash(other), legacy_seed_hash(other))
    folder = artifacts.stage_dir(preset, stage, root)
    out: dict[int, dict[str, Any]] = {}
    for sd in sorted(folder.glob("seed_[0-9][0-9][0-9]")) if folder.is_dir() else []:
        seed = int(sd.name.split("_")[1])
        finished = (sd / "qnet.pt").exists() and (sd / "log.npz").exists()
        path = sd / ("qnet.pt" if finished else "checkpoint.pt")
        if not path.exists():
            continue
        for _ in range(5):
            before = artifacts.sha256_file(path)
            obj = artifacts.load_torch(path)
            if artifacts.sha256_file(path) == before:
                break
        else:
            raise artifacts.ArtifactError(f"{path} kept changing while it was read")
        if finished:
            log = artifacts.load_npz(sd / "log.npz")
            state = obj
            trained_under = artifacts.load_json(sd / "seed.json")["config_hash"]
        else:
            log = {k: np.asarray(v, dtype=float) for k, v in obj["log"].items()}
            state = obj["online"]
            trained_under = obj.get("config_hash")
        if trained_under not in hashes:
            raise artifacts.ArtifactError(
                f"{path} was trained under other settings than preset {preset!r}'s "
                f"(config hash {trained_under!r}, expected one of {list(hashes)})"
            )
        out[seed] = {
            "net": net_from_state(cfg, state),
            "log": log,
            "episode": int(len(log["reward"])),
            "file": f"{preset}/{stage}/{sd.name}/{path.name}",
            "sha256": before,
            "partial": not finished,
            "planned_episodes": other.dqn.episodes,
            # a finished seed's late-training snapshots (episode -> file), as its own
            # preset's gap stage flies them
            "snapshots": snapshot_paths(sd) if finished else {},
        }
    if any(not v["partial"] for v in out.values()):
        left_out = {s: v["episode"] for s, v in out.items() if v["partial"]}
        return {s: v for s, v in out.items() if not v["partial"]}, left_out
    return out, {}


# ---------------------------------------------------------------------------------------
# The controllers of the experiments
# ---------------------------------------------------------------------------------------


def solve_plan(cfg: Config, state: np.ndarray, rescue: bool):
    """The optimal plan (:func:`lander.demos.ocp.solve_ocp`, the demos stage's problem and
    solver settings) from ``state``; a rescue plan (from mid-flight) gets no retry."""
    from lander.demos.ocp import solve_ocp

    return solve_ocp(state, cfg.env, cfg.demos, max_retries=0 if rescue else None)


def tracker_policy(cfg: Config, plan) -> Policy | None:
    """A fresh demonstrations' tracker (:func:`lander.demos.tracking.plan_tracker`, its own
    quantiser carry) flying ``plan`` from the step it takes over; None for a failed plan."""
    from lander.demos.tracking import plan_tracker

    if not plan.success:
        return None
    track = plan_tracker(plan, cfg.env, cfg.demos)
    dt = cfg.env.dt
    return lambda obs, s, step: track(step * dt, s)


def _k_brake(agent: GreedyAgent) -> Policy:
    """The agent's i and j levels with the k thrust at its top level."""

    def policy(obs, state, step):
        return int(gap_stats.with_k_level(agent(obs, state, step), gap_stats.K_TOP))

    return policy


def _full_brake(obs, state, step) -> int:
    return gap_stats.braking_action(state)


def _ij_brake(agent: GreedyAgent) -> Policy:
    """Full braking in i and j (:func:`lander.analysis.gap_stats.braking_action`) with the
    agent's own k thrust level."""

    def policy(obs, state, step):
        a, b = agent(obs, state, step), gap_stats.braking_action(state)
        return int(gap_stats.with_k_level(b, gap_stats.k_levels(a)))

    return policy


def _replay(env, cfg: Config, agent: GreedyAgent, episode: int) -> dict[str, np.ndarray]:
    """One episode of the agent step by step: states, actions, thrusts (N), the Q-values of
    all actions (float32), the braking action's index, the eq 19-24 target (m/s), rewards."""
    from lander.sim import dynamics as dyn
    from lander.sim.env import THRUST_TABLE

    rec = fly(
        env, eval_episode_seed(cfg, "evaluate", episode), [(None, lambda s: agent)], trace=True
    )
    s = rec["states"]
    q = np.array([agent.q(o) for o in rec["observations"]], dtype=np.float32)
    vt = dyn.target_velocity(
        tuple(s[:, 0:3].T), tuple(s[:, 3:6].T), dyn.NUMPY_OPS, **dyn.target_velocity_args(cfg.env)
    )
    return {
        "t": np.arange(len(s)) * cfg.env.dt,
        "states": s,
        "actions": rec["actions"],
        "thrusts": THRUST_TABLE[rec["actions"]],
        "q": q,
        "brake_action": np.array([gap_stats.braking_action(x) for x in s[:-1]], dtype=np.int64),
        "target": np.stack(vt, axis=1),
        "margin": gap_stats.stopping_margin(s, cfg.env),
    }


# ---------------------------------------------------------------------------------------
# The experiments
# ---------------------------------------------------------------------------------------


def _record(name: str, ep: int, n: int | None, rec: dict, threshold: float, status: str = ""):
    """One row of ``experiments.npz``: experiment, episode, steps_before (-1: the whole
    episode), the outcome (k-velocity m/s, fuel kg, ij-position m) and the plan's status."""
    kv = rec.get("k_velocity", math.nan)
    return {
        "experiment": name,
        "episode": ep,
        "steps_before": -1 if n is None else n,
        "flown": rec["flown"],
        "k_velocity": kv,
        "fuel_used": rec.get("fuel_used", math.nan),
        "ij_position": rec.get("ij_position", math.nan),
        "steps": rec["steps"],
        "landed": bool(rec.get("landed", False)),
        "failed": bool(gap_stats.free_fall(kv, threshold)),
        "end_reason": rec.get("end_reason", "no plan"),
        "status": status,
    }


def _rescue_flight(env, cfg: Config, agent: GreedyAgent, seed: int, n: int) -> tuple[dict, str]:
    """The agent for ``n`` steps, then a new plan from the state reached, tracked."""
    status: list[str] = []

    def make(state):
        plan = solve_plan(cfg, state, rescue=True)
        status.append(plan.status)
        return tracker_policy(cfg, plan)

    rec = fly(env, seed, [(n, lambda s: agent), (None, make)])
    return rec, status[0] if status else "ended before the handover"


def experiment_episode(env, cfg: Config, agent: GreedyAgent, ep: int, threshold: float):
    """Every experiment of the module docstring on evaluate episode ``ep``; returns (rows,
    the rescue's summary: the last handover step after which the tracker lands, the first
    after which it does not, and the first step of the agent's own flight from which full
    k thrust cannot stop the descent, :func:`lander.analysis.gap_stats.stopping_margin`)."""
    seed = eval_episode_seed(cfg, "evaluate", ep)
    alone = fly(env, seed, [(None, lambda s: agent)], trace=True)
    plan = solve_plan(cfg, alone["states"][0], rescue=False)

    def start_plan(state):
        return tracker_policy(cfg, plan)

    rows = [
        _record("tracker", ep, None, fly(env, seed, [(None, start_plan)]), threshold, plan.status)
    ]
    firsts = {
        "takeover": start_plan,
        "k_brake": lambda s: _k_brake(agent),
        "ij_brake": lambda s: _ij_brake(agent),
        "full_brake": lambda s: _full_brake,
    }
    for n in sorted({int(n) for n in cfg.gap.takeover_steps}):
        for name, first in firsts.items():
            rec = fly(env, seed, [(n, first), (None, lambda s: agent)])
            rows.append(_record(name, ep, n, rec, threshold))
    res = max(1, int(cfg.env.disturbance_period))
    tried: dict[int, bool] = {}

    def rescued(n: int) -> bool:
        if n not in tried:
            rec, status = _rescue_flight(env, cfg, agent, seed, n)
            rows.append(_record("rescue", ep, n, rec, threshold, status))
            tried[n] = bool(rec.get("landed", False))
        return tried[n]

    lo, hi = 0, max(1, math.ceil(alone["steps"] / res))
    ok = rescued(0)
    while ok and hi - lo > 1:  # bisection: the handover step after which it stops landing
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if rescued(mid * res) else (lo, mid)
    summary = {
        "episode": ep,
        "failure_steps": int(alone["steps"]),
        "last_rescued_step": lo * res if ok else -1,
        "first_lost_step": hi * res if ok else 0,
        "kinematic_no_return_step": gap_stats.first_negative(
            gap_stats.stopping_margin(alone["states"], cfg.env)
        ),
        "plans_tried": len(tried),
    }
    return rows, summary


# ---------------------------------------------------------------------------------------
# Pretraining logs and demonstrations
# ---------------------------------------------------------------------------------------


def demo_records(cfg: Config, root: Path | None, region: dict) -> pd.DataFrame:
    """Every demonstration of the demos stage: its initial state, whether it landed, its
    touchdown k-velocity (m/s), fuel (kg), steps, whether it starts in the failure region,
    its k-velocity where it crosses the switch and braking-floor altitudes and the fuel of
    its i and j thrusters (kg; from the demonstration memory, which holds the landed ones in
    order, the mass read off the float32 observations, to about 2e-4 kg a step)."""
    from lander.learn.replay import Transitions
    from lander.sim.env import THRUST_TABLE

    d = require_current(cfg, "demos", root)
    per = artifacts.load_json(d / "demo_stats.json")["demonstrations"]["per_demo"]
    mem = Transitions.load(d / "demonstrations.npz")
    scale = np.asarray(cfg.env.state_scale)
    ends = np.flatnonzero(mem.terminal > 0.5)
    starts = np.concatenate([[0], ends[:-1] + 1])
    gates = (cfg.env.switch_altitude, cfg.demos.brake_floor_altitude)
    crossings, lateral = [], []
    for a, b in zip(starts, ends, strict=True):
        s = np.vstack([mem.obs[a : b + 1], mem.next_obs[b : b + 1]]).astype(float) / scale
        crossings.append(gap_stats.crossing_values(s[:, 2], s[:, 5], gates))
        lateral.append(gap_stats.lateral_fuel(s[:, 6], THRUST_TABLE[mem.action[a : b + 1]]))
    rows, landed_i = [], 0
    for r in per:
        x0 = np.asarray(r["x0"], dtype=float)
        landed = bool(r.get("landed", False))
        known = landed and landed_i < len(crossings)
        vk = crossings[landed_i] if known else (math.nan,) * 2
        fuel_ij = lateral[landed_i] if known else math.nan
        landed_i += int(landed)
        rows.append(
            {
                "index": int(r["index"]),
                **{n: x0[i] for i, n in enumerate(gap_stats.STATE_NAMES)},
                "solved": bool(r.get("solved", False)),
                "landed": landed,
                "k_velocity": float(r.get("k_velocity", math.nan)),
                "fuel_used": float(r.get("fuel_used", math.nan)),
                "steps": int(r.get("steps", 0)),
                "in_region": bool(gap_stats.in_region(x0, region)[0]),
                "vk_switch": vk[0],
                "vk_floor": vk[1],
                "fuel_ij": fuel_ij,
            }
        )
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------
# The stage
# ---------------------------------------------------------------------------------------


def _pipeline_agent_agrees(cfg, root, agent_seed, init_seed, ref, episodes) -> int:
    """Of the evaluate episodes whose shipped records the stage's flights do not reproduce,
    how many the evaluate stage's own fixed-weight agent (``make_agent`` and ``run_episode``,
    the code the evaluate stage runs) flies today exactly as the stage does: those records
    were written by another state of the code or its libraries, not mis-flown here."""
    if not episodes:
        return 0
    import gymnasium as gym

    from lander.learn.eqlm.agent import run_episode
    from lander.pipeline.stages import pretrained_agent

    agent = pretrained_agent(cfg, agent_seed, init_seed, root)
    env = gym.make("lander/MarsLander-v0", config=cfg.env)
    ours = ref.set_index("episode")
    agree = 0
    for ep in episodes:
        rec = run_episode(env, agent, eval_episode_seed(cfg, "evaluate", ep), update=False)
        agree += int(
            rec["reward"] == ours.loc[ep, "reward"] and rec["steps"] == ours.loc[ep, "steps"]
        )
    return agree


@register_stage(
    "gap",
    ("env", "demos", "dqn", "evaluate", "gap"),
    ("demos", "pretrain", "evaluate"),
    "why our numbers differ from the paper's: the free fall and the bulk, measured",
)
def run_gap(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """The gap analysis (module docstring): every agent of the preset and every other-length
    seed on the evaluate stage's episodes, one free fall replayed, the demonstrations in
    the failure region, the experiments, the pretraining logs, and eqs 19-24 at touchdown."""
    from lander import paper
    from lander.learn.dqn import load_qnet, seed_dir, snapshot_paths
    from lander.pipeline.framework import pool_options
    from lander.pipeline.parallel import limit_threads, run_tasks
    from lander.sim.env import MarsLanderEnv

    job = StageRun(cfg, "gap", root)
    for name in ("demos", "pretrain"):
        require_current(cfg, name, root)
    ev_dir = require_current(cfg, "evaluate", root)
    limit_threads()
    g = cfg.gap
    thr = g.freefall_k_velocity
    rng = np.random.default_rng([cfg.evaluate.seed, _BOOTSTRAP_STREAM])
    env = MarsLanderEnv(config=cfg.env)
    n_ep = cfg.evaluate.eval_episodes
    out = stage_path(cfg, "gap", root)
    agent_seed, init_seed = artifacts.load_json(ev_dir / "provenance.json")["seeds"][:2]

    # (a) the evaluate episodes: initial states joined with the outcomes
    x0 = np.array(
        [env.reset(seed=eval_episode_seed(cfg, "evaluate", e))[1]["state"] for e in range(n_ep)]
    )
    ev = load_records(cfg, "evaluate", root, include_diverged=True)
    by_agent = {
        a: grp.sort_values("episode").reset_index(drop=True) for a, grp in ev.groupby("agent")
    }
    pre = by_agent["pretrained"]
    failed = gap_stats.free_fall(pre["k_velocity"], thr)
    lo, hi = cfg.env.init_low, cfg.env.init_high
    rates = gap_stats.initial_state_rates(x0[:, :6], failed, lo, hi, g.bins, rng)
    region_def = gap_stats.failure_region(rates)
    region = gap_stats.in_region(x0, region_def)
    episodes = pd.DataFrame({"episode": np.arange(n_ep)})
    for i, name in enumerate(gap_stats.STATE_NAMES):
        episodes[name] = x0[:, i]
    for col in ("k_velocity", "fuel_used", "ij_position", "ij_velocity", "steps", "reward"):
        episodes[col] = pre[col].to_numpy()
    episodes["landed"] = pre["landed"].to_numpy().astype(bool)
    episodes["end_reason"] = pre["end_reason"].astype(str).to_numpy()
    episodes["failed"] = failed
    episodes["in_region"] = region
    for a, grp in by_agent.items():
        if a != "pretrained":
            episodes[f"failed_{a}"] = gap_stats.free_fall(grp["k_velocity"], thr)
    artifacts.save_records(out / "episodes.npz", episodes)

    # every agent of the preset and every other-length seed on the same episodes
    agents: dict[tuple[str, int], GreedyAgent] = {}
    logs: dict[tuple[str, int], dict] = {}
    lengths_meta: dict[tuple[str, int], dict[str, Any]] = {}
    pre_dir = stage_path(cfg, "pretrain", root)
    for s in cfg.dqn.seeds:
        agents[(BOOK, s)] = GreedyAgent(load_qnet(seed_dir(pre_dir, s) / "qnet.pt", cfg.dqn.hidden))
        logs[(BOOK, s)] = artifacts.load_npz(seed_dir(pre_dir, s) / "log.npz")
        lengths_meta[(BOOK, s)] = {"partial": False, "planned_episodes": cfg.dqn.episodes}
    long_seeds, long_left_out = long_seed_weights(cfg, root)
    for s, info in long_seeds.items():
        agents[(LONG, s)] = GreedyAgent(info["net"])
        logs[(LONG, s)] = info["log"]
        lengths_meta[(LONG, s)] = {
            k: v for k, v in info.items() if k not in ("net", "log", "snapshots")
        }
    # every agent's flights (with their branches), then every kept snapshot's, one pool
    # task each: each episode starts from its own reset, so no task depends on another.
    # The snapshots (run.snapshots_before_end) show how far the greedy policy still moves
    # late in training: this preset's seeds' and the other length's finished ones'.
    tasks = []
    for length, s in agents:
        labels = {"length": length, "seed": s, "trained": int(len(logs[(length, s)]["reward"]))}
        src = (
            {"path": str(seed_dir(pre_dir, s) / "qnet.pt")}
            if length == BOOK
            else {"state": long_seeds[s]["net"].state_dict()}
        )
        tasks.append({"cfg": cfg, "labels": labels, "branches": True, **src})
    kept = [(BOOK, s, snapshot_paths(seed_dir(pre_dir, s))) for s in cfg.dqn.seeds]
    kept += [(LONG, s, info["snapshots"]) for s, info in long_seeds.items()]
    for length, s, paths in kept:
        for e, path in paths.items():
            labels = {"length": length, "seed": s, "trained": e}
            tasks.append({"cfg": cfg, "labels": labels, "branches": False, "path": str(path)})
    flown = run_tasks(agent_task, tasks, **pool_options(cfg))
    n = len(agents)
    rows = [row for agent_rows, _ in flown[:n] for row in agent_rows]
    branch = [row for _, agent_branches in flown[:n] for row in agent_branches]
    shots = [row for shot_rows, _ in flown[n:] for row in shot_rows]
    flights = pd.DataFrame(rows)
    flights["failed"] = gap_stats.free_fall(flights["k_velocity"], thr)
    artifacts.save_records(out / "agents.npz", flights)
    branches = pd.DataFrame(branch)
    if len(branches):
        artifacts.save_records(out / "branches.npz", branches)
    followers = pd.DataFrame(follower_rows(env, cfg))
    artifacts.save_records(out / "followers.npz", followers)
    ref = flights[(flights["length"] == BOOK) & (flights["seed"] == agent_seed)]
    same = (
        (ref["reward"].to_numpy() == pre["reward"].to_numpy())
        & (ref["steps"].to_numpy() == pre["steps"].to_numpy())
        & (ref["k_velocity"].to_numpy() == pre["k_velocity"].to_numpy())
    )
    differ = [int(e) for e in np.flatnonzero(~same)]
    agrees = _pipeline_agent_agrees(cfg, root, agent_seed, init_seed, ref, differ)

    # (b) one free fall replayed, and the nearest landing in the same region
    ref_agent = agents[(BOOK, agent_seed)]
    fails = np.flatnonzero(failed)
    in_reg = np.flatnonzero(failed & region)
    shown = (
        int(in_reg[0])
        if in_reg.size
        else int(fails[0])
        if fails.size
        else int(np.argmin(pre["k_velocity"]))
    )
    span = np.asarray(cfg.env.init_high[:6]) - np.asarray(cfg.env.init_low[:6])
    contrast = gap_stats.nearest_index(x0[:, :6], ~failed & region, shown, span)
    if contrast < 0:
        contrast = gap_stats.nearest_index(x0[:, :6], ~failed, shown, span)
    rep = {f"failure_{k}": v for k, v in _replay(env, cfg, ref_agent, shown).items()}
    if contrast >= 0:
        rep.update({f"contrast_{k}": v for k, v in _replay(env, cfg, ref_agent, contrast).items()})
    artifacts.save_npz(out / "replay.npz", rep)

    # (c) the demonstrations
    demos = demo_records(cfg, root, region_def)
    artifacts.save_records(out / "demos.npz", demos)

    # (d) the experiments
    exp_eps = [int(e) for e in fails] or [shown]
    if g.experiment_episodes:
        exp_eps = exp_eps[: g.experiment_episodes]
    exp_rows, rescue = [], []
    for ep in exp_eps:
        r, summ = experiment_episode(env, cfg, ref_agent, ep, thr)
        exp_rows += r
        rescue.append(summ)
    exp_df = pd.DataFrame(exp_rows)
    artifacts.save_records(out / "experiments.npz", exp_df)

    # pretraining logs, both lengths
    window = int(paper.SCALARS["fig4.moving_average_window"].value)  # Figure 4's window
    windows = gap_stats.pretrain_windows(env, logs, thr, region_def, window)
    artifacts.save_records(out / "pretrain_windows.npz", windows)

    # the snapshots flown above, beside the final weights
    snapshots = pd.DataFrame(shots)
    if len(snapshots):
        snapshots["failed"] = gap_stats.free_fall(snapshots["k_velocity"], thr)
        artifacts.save_records(out / "snapshots.npz", snapshots)

    # eqs 19-24: the descent speed of a lander following the target exactly
    heights = np.concatenate([np.geomspace(1e-3, cfg.env.switch_altitude, 60)])
    speeds = np.array([gap_stats.target_following_speed(h, cfg.env) for h in heights])
    artifacts.save_npz(out / "target.npz", {"altitude": heights, "speed": speeds})

    summary = _summary(
        cfg,
        episodes,
        by_agent,
        flights,
        demos,
        exp_df,
        rescue,
        lengths_meta,
        rng,
        snapshots=snapshots,
        followers=followers,
        branches=branches,
        rates=rates,
        region=region_def,
        window=window,
        reproduced=int(same.sum()),
        not_reproduced=differ,
        pipeline_agrees=agrees,
        agent_seed=int(agent_seed),
        shown=shown,
        contrast=contrast,
        experiment_episodes=exp_eps,
    )
    artifacts.save_json(out / "summary.json", summary)
    long_extra = {
        str(s): {
            **{k: lengths_meta[(LONG, s)][k] for k in ("file", "episode", "sha256", "partial")},
            "snapshots": {str(e): artifacts.sha256_file(p) for e, p in info["snapshots"].items()},
        }
        for s, info in long_seeds.items()
    }
    return job.finish(
        seeds=[int(agent_seed), int(init_seed)],
        episodes={
            "evaluate_episodes": n_ep,
            "agents_flown": len(agents),
            "snapshots_flown": int(snapshots.groupby(["seed", "trained"]).ngroups)
            if len(snapshots)
            else 0,
            "experiment_episodes": len(exp_eps),
            "experiment_flights": len(exp_df),
        },
        extra={
            "long_seeds": long_extra,
            "long_seeds_left_out": {str(s): e for s, e in long_left_out.items()},
            "long_source": g.long_source,
        },
    )


def _summary(
    cfg: Config,
    episodes: pd.DataFrame,
    by_agent: dict[str, pd.DataFrame],
    flights: pd.DataFrame,
    demos: pd.DataFrame,
    exp_df: pd.DataFrame,
    rescue: list[dict],
    lengths_meta: dict,
    rng: np.random.Generator,
    **facts: Any,
) -> dict[str, Any]:
    """``summary.json``: every number the chapter states, from the records above."""
    from lander import paper

    g, env = cfg.gap, cfg.env
    thr = g.freefall_k_velocity
    failed = episodes["failed"].to_numpy()
    region = episodes["in_region"].to_numpy()
    evaluate = {
        a: {
            **gap_stats.rate_record(f),
            "in_region": gap_stats.rate_record(f, region),
            "outside_region": gap_stats.rate_record(f, ~region),
        }
        for a, grp in by_agent.items()
        for f in [gap_stats.free_fall(grp["k_velocity"], thr)]
    }

    def flown(grp: pd.DataFrame) -> dict[str, Any]:
        # one agent's flights: free falls (overall, in the region) and the bulk's medians
        f = grp["failed"].to_numpy()
        ok = grp[~f]
        return {
            "trained_episodes": int(grp["trained"].iloc[0]),
            **gap_stats.rate_record(f),
            "in_region": gap_stats.rate_record(f, region[grp["episode"].to_numpy()]),
            "median_k_velocity_bulk": float(ok["k_velocity"].median()) if len(ok) else None,
            "median_fuel_bulk": float(ok["fuel_used"].median()) if len(ok) else None,
            "median_fuel_ij_bulk": float(ok["fuel_ij"].median()) if len(ok) else None,
            "median_ij_position_bulk": float(ok["ij_position"].median()) if len(ok) else None,
            "median_ij_velocity_bulk": float(ok["ij_velocity"].median()) if len(ok) else None,
            "median_reward_bulk": float(ok["reward"].median()) if len(ok) else None,
            "median_duration_bulk": float(ok["steps"].median() * env.dt) if len(ok) else None,
        }

    lengths = []
    for (length, seed), grp in flights.groupby(["length", "seed"], sort=False):
        meta = lengths_meta[(length, seed)]
        lengths.append(
            {
                "length": length,
                "seed": int(seed),
                "planned_episodes": meta.get("planned_episodes"),
                "partial": bool(meta.get("partial", False)),
                "sha256": meta.get("sha256"),
                **flown(grp),
            }
        )
    # each seed's kept snapshots beside its final weights (none when the run kept none)
    shots, late = facts["snapshots"], []
    if len(shots):
        kept = set(zip(shots["length"], shots["seed"], strict=True))
        with_shots = [
            (a, b) in kept for a, b in zip(flights["length"], flights["seed"], strict=True)
        ]
        finals = flights[np.array(with_shots, dtype=bool)]
        both = pd.concat([shots.assign(final=False), finals.assign(final=True)])
        for (length, seed, _), grp in both.groupby(["length", "seed", "trained"], sort=True):
            final = bool(grp["final"].iloc[0])
            late.append({"length": length, "seed": int(seed), "final": final, **flown(grp)})
    ref = flights[(flights["length"] == BOOK) & (flights["seed"] == facts["agent_seed"])]
    bulk_ref = ref[~ref["failed"].to_numpy()]
    landed = demos[demos["landed"]]
    gates = {"switch": env.switch_altitude, "floor": cfg.demos.brake_floor_altitude}
    t5 = paper.TABLE5["Pretrained"]
    bulk = {
        "agent": gap_stats.bulk_summary(bulk_ref, env.dt, rng),
        "demos": gap_stats.bulk_summary(landed, env.dt, rng),
        "paper": {m: {"median": t5[m].median, "sd": t5[m].sd} for m in t5},
        "paper_duration": None,
        "gates_m": gates,
        "agent_gates": {k: gap_stats.median_interval(bulk_ref[f"vk_{k}"], rng) for k in gates},
        "demo_gates": {k: gap_stats.median_interval(landed[f"vk_{k}"], rng) for k in gates},
        "target_gates": {k: -gap_stats.target_following_speed(h, env) for k, h in gates.items()},
        "target_touchdown": gap_stats.target_following_touchdown(env),
        "target_slope": gap_stats.target_following_slope(env),
        "agent_within_v_lim": float((bulk_ref["k_velocity"].abs() < env.v_lim).mean())
        if len(bulk_ref)
        else None,
    }
    in_demos = demos[demos["in_region"]]
    followers = []  # each follower: free falls, landings, the medians of its other flights
    for (gain, q), grp in facts["followers"].groupby(["gain", "quantiser"], sort=False):
        f = gap_stats.free_fall(grp["k_velocity"], thr)
        ok = grp[~f]
        followers.append(
            {
                "gain": float(gain),
                "quantiser": str(q),
                **gap_stats.rate_record(f),
                "landed": int(grp["landed"].sum()),
                **{
                    f"median_{c}": float(ok[c].median()) if len(ok) else None
                    for c in _FOLLOWER_COLUMNS
                },
                "median_duration": float(ok["steps"].median() * env.dt) if len(ok) else None,
            }
        )
    return {
        "rule": {
            "freefall_k_velocity": thr,
            "region": facts["region"],
            "region_share_table1": 1.0 / g.bins,
            "log_window": facts["window"],
        },
        "agent_seed": facts["agent_seed"],
        "episodes": len(episodes),
        "reproduced": facts["reproduced"],
        "not_reproduced": facts["not_reproduced"],
        "pipeline_agent_agrees": facts["pipeline_agrees"],
        "evaluate": evaluate,
        "free_falls": gap_stats.free_fall_facts(episodes),
        **facts["rates"],
        "demos": {
            "n": len(demos),
            "landed": int(demos["landed"].sum()),
            "in_region": len(in_demos),
            "in_region_landed": int(in_demos["landed"].sum()),
        },
        "replay": {
            "failure_episode": facts["shown"],
            "contrast_episode": facts["contrast"],
            "is_free_fall": bool(failed[facts["shown"]]),
        },
        "lengths": lengths,
        "snapshots": late,
        "experiment_episodes": facts["experiment_episodes"],
        "experiments": gap_stats.as_rows(gap_stats.takeover_summary(exp_df)),
        "rescue": rescue,
        "bulk": bulk,
        "followers": followers,
        "branches": touchdown_stats.branch_summary(facts["branches"], env.dt),
        "gamma": cfg.dqn.gamma,
        "paper_free_fall_bound": gap_stats.paper_free_fall_bounds(
            thr, {"Table 5": paper.TABLE5, "Table 3": paper.TABLE3}, len(episodes)
        ),
    }
