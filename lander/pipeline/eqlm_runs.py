"""EQLM runs shared by every EQLM stage: the episodes of one (agent, A seed, pair) run,
their records, resumable tasks, and the selection score.

Every stage's episodes use common random numbers: the same initial conditions and
disturbances for every agent and A seed of a stage (:func:`eval_episode_seed`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from lander import artifacts
from lander.config import Config
from lander.pipeline.framework import pool_options, require_current, stage_hash, stage_path

#: Stage tags mixed into episode seeds, so each stage sees its own initial conditions.
_SEED_TAGS = {
    "select": 1,
    "pareto": 2,
    "offline": 3,
    "evaluate": 4,
    "trajectory": 5,
    "timing": 6,
    "eqlm-smoke": 7,
}

#: How a selection run is scored (lower is better); stated in the book.
SELECTION_RULE = (
    "run score = median over the run's episodes of ||x_ij||/5 m + ||v_ij||/2 m/s + "
    "|v_k|/2 m/s (the terminal errors scaled by the landing limits of eq 18); an agent's "
    "score is the median of its init-seed runs' scores; the best agent has the lowest agent "
    "score, and the best A seed is the lowest-scoring of the best agent's init seeds"
)


def eval_episode_seed(cfg: Config, stage: str, episode: int) -> int:
    """Environment seed of one evaluation episode: the same for every agent and A seed of a
    stage (common random numbers make the comparison between runs fairer)."""
    ss = np.random.SeedSequence([cfg.evaluate.seed, _SEED_TAGS[stage], episode])
    return int(ss.generate_state(1)[0])


#: The terminal errors the selection rules weigh, each divided by its landing limit of
#: eq 18 (x_lim = 5 m, v_lim = 2 m/s); |v_k| is scaled like the speed. Used by the run score
#: (:func:`run_score`) and the Pareto tie-break (:func:`scaled_median_sum`).
TERMINAL_SCALES: tuple[tuple[str, float], ...] = (
    ("ij_position", 5.0),
    ("ij_velocity", 2.0),
    ("k_velocity", 2.0),
)


def _terminal(records, metric: str):
    return np.abs(records[metric]) if metric == "k_velocity" else records[metric]


def run_score(records) -> float:
    """Score of one run (see :data:`SELECTION_RULE`): the median over its episodes of the
    sum of the scaled terminal errors (:data:`TERMINAL_SCALES`); a diverged episode scores
    +inf."""
    (m1, s1), (m2, s2), (m3, s3) = TERMINAL_SCALES
    e = _terminal(records, m1) / s1 + _terminal(records, m2) / s2 + _terminal(records, m3) / s3
    return float(np.median(np.nan_to_num(np.asarray(e, dtype=float), nan=np.inf)))


def scaled_median_sum(records) -> float:
    """The sum over :data:`TERMINAL_SCALES` of each terminal error's median divided by its
    limit (the Pareto stage's tie-break between equally frequent pairs)."""
    return float(sum(_terminal(records, m).median() / s for m, s in TERMINAL_SCALES))


def make_agent(
    cfg: Config,
    qnet_path: str,
    demos_dir: str,
    *,
    agent_seed: int,
    init_seed: int,
    minibatch: int | None = None,
    steps_per_update: int | None = None,
    state_path: str | None = None,
):
    from dataclasses import replace

    from lander.learn.dqn import load_qnet
    from lander.learn.eqlm.agent import EQLMAgent
    from lander.learn.replay import Transitions

    ecfg = cfg.eqlm
    if minibatch is not None:
        ecfg = replace(ecfg, minibatch=minibatch, steps_per_update=steps_per_update)
    net = load_qnet(Path(qnet_path), cfg.dqn.hidden).to(cfg.run.device)
    demo = Transitions.load(Path(demos_dir) / "demonstrations.npz")
    rand = Transitions.load(Path(demos_dir) / "random_memory.npz")
    agent = EQLMAgent(net, demo, rand, ecfg, np.random.default_rng([agent_seed, init_seed]))
    if state_path is not None:
        st = artifacts.load_npz(Path(state_path))
        agent.restore((st["beta"].astype(agent.dtype), st["A"].astype(agent.dtype)))
    else:
        agent.initialise()
    return agent


def eqlm_run(
    cfg: Config,
    stage: str,
    qnet_path: str,
    demos_dir: str,
    *,
    agent_seed: int,
    init_seed: int,
    episodes: int,
    mode: str,
    minibatch: int | None = None,
    steps_per_update: int | None = None,
    state_path: str | None = None,
    labels: dict | None = None,
    save_state: str | None = None,
    track_norms: bool = False,
) -> list[dict]:
    """Episodes of one (agent, A seed, hyperparameter) run; mode is 'online', 'offline'
    (updates carried across episodes) or 'fixed' (no updates). With ``track_norms`` each
    record also has ||beta||_F and ||A||_F at the episode's end and their largest values
    over its updates (``beta_norm``, ``A_norm``, ``beta_norm_max``, ``A_norm_max``)."""
    import gymnasium as gym

    from lander.learn.eqlm.agent import run_episode
    from lander.pipeline.parallel import limit_threads

    limit_threads()
    env = gym.make("lander/MarsLander-v0", config=cfg.env)
    agent = make_agent(
        cfg,
        qnet_path,
        demos_dir,
        agent_seed=agent_seed,
        init_seed=init_seed,
        minibatch=minibatch,
        steps_per_update=steps_per_update,
        state_path=state_path,
    )
    from lander.learn.eqlm.algebra import EQLMNumericalError

    start = agent.snapshot()
    agent.track_norms = track_norms
    out = []
    for ep in range(episodes):
        if mode == "online":
            agent.restore(start)
        last_good = agent.snapshot()
        agent.reset_norm_max()
        try:
            rec = run_episode(
                env, agent, eval_episode_seed(cfg, stage, ep), update=mode in ("online", "offline")
            )
        except EQLMNumericalError as exc:
            # A diverged update is a result of the method, recorded rather than raised: the
            # episode is cut there (its terminal metrics are NaN) and the carried weights
            # fall back to those at the episode's start.
            rec = diverged_record(str(exc))
            agent.restore(last_good)
        if track_norms:
            diverged = rec["end_reason"] == "diverged"
            nan = float("nan")
            rec["beta_norm"] = nan if diverged else float(np.linalg.norm(agent.beta))
            rec["A_norm"] = nan if diverged else float(np.linalg.norm(agent.A))
            rec["beta_norm_max"] = nan if diverged else agent.norm_max[0]
            rec["A_norm_max"] = nan if diverged else agent.norm_max[1]
        out.append({**(labels or {}), "episode": ep, **rec})
    if save_state is not None:
        artifacts.save_npz(Path(save_state), {"beta": agent.beta, "A": agent.A})
    return out


def diverged_record(reason: str) -> dict[str, Any]:
    """The record of an episode cut short by a non-finite EQLM update."""
    nan = float("nan")
    return {
        "reward": nan,
        "steps": 0,
        "updates": 0,
        "fuel_used": nan,
        "ij_position": nan,
        "ij_velocity": nan,
        "k_velocity": nan,
        "x_i": nan,
        "x_j": nan,
        "v_i": nan,
        "v_j": nan,
        "landed": False,
        "end_reason": "diverged",
        "note": reason[:200],
    }


def records_frame(rows: list[dict]):
    import pandas as pd

    return pd.DataFrame(rows)


def pretrained_qnet_path(cfg: Config, agent_seed: int, root: Path | None) -> str:
    from lander.learn.dqn import seed_dir

    return str(seed_dir(stage_path(cfg, "pretrain", root), agent_seed) / "qnet.pt")


def task_checksum_path(records_path: Path) -> Path:
    """Where the SHA-256 of a task's records is kept: ``tasks/<key>.sha256``."""
    return Path(records_path).with_suffix(".sha256")


def task_file_ok(records_path: Path) -> bool:
    """True when a task's records exist and still have the checksum written with them (a
    task killed between the two writes, or a changed file, is not done)."""
    path, digest = Path(records_path), task_checksum_path(records_path)
    if not (path.is_file() and digest.is_file()):
        return False
    return digest.read_text().strip() == artifacts.sha256_file(path)


def eqlm_task(records_path: str, **run: Any) -> str:
    """One EQLM run (see :func:`eqlm_run`) whose records are written atomically to
    ``records_path`` as soon as it finishes, so an interrupted stage keeps every finished
    task, then their SHA-256 beside them (:func:`task_checksum_path`). Returns
    ``records_path``."""
    t0 = time.perf_counter()
    rows = eqlm_run(**run)
    path = Path(records_path)
    artifacts.save_records(path, records_frame(rows))
    artifacts.write_bytes(task_checksum_path(path), f"{artifacts.sha256_file(path)}\n".encode())
    print(
        f"[{run['stage']}] {Path(records_path).stem}: {len(rows)} episodes in "
        f"{time.perf_counter() - t0:.0f} s",
        flush=True,
    )
    return records_path


def run_resumable_tasks(
    cfg: Config,
    stage: str,
    root: Path | None,
    tasks: dict[str, dict[str, Any]],
    inputs: dict[str, str],
    resume: bool,
):
    """Run the EQLM tasks (key -> :func:`eqlm_run` arguments) of a stage, each saving its
    records under ``<stage>/tasks/<key>.npz`` when it finishes; return their records as one
    DataFrame, in the order of ``tasks``.

    With ``resume`` the finished tasks of an earlier, interrupted run are kept when that
    run had the same stage hash and inputs (``tasks/manifest.json``); otherwise the folder
    starts empty. A kept task file whose checksum (``tasks/<key>.sha256``) is missing or
    differs is run again. Either way the records are read back from the task files, each
    checked against its checksum, so a resumed stage writes exactly what an uninterrupted
    one does.
    """
    import shutil

    import pandas as pd

    from lander.pipeline.parallel import run_tasks

    d = stage_path(cfg, stage, root) / "tasks"
    manifest = {"config_hash": stage_hash(cfg, stage), "inputs": inputs}
    mpath = d / "manifest.json"
    keep = resume and mpath.exists() and artifacts.load_json(mpath) == manifest
    if d.exists() and not keep:
        shutil.rmtree(d)
    d.mkdir(parents=True, exist_ok=True)
    artifacts.save_json(mpath, manifest)
    paths = {key: d / f"{key}.npz" for key in tasks}
    todo = []
    for key, task in tasks.items():
        if task_file_ok(paths[key]):
            continue
        if paths[key].exists():
            print(f"[{stage}] {paths[key]} has no matching checksum: running it again", flush=True)
        todo.append({**task, "records_path": str(paths[key])})
    if len(todo) < len(tasks):
        print(f"[{stage}] {len(tasks) - len(todo)} of {len(tasks)} tasks already done", flush=True)
    run_tasks(eqlm_task, todo, **pool_options(cfg))
    for key in tasks:
        if paths[key].exists() and not task_file_ok(paths[key]):
            raise artifacts.ArtifactError(
                f"task file {paths[key]} changed after its run wrote it (its checksum in "
                f"{task_checksum_path(paths[key]).name} differs); rerun the stage"
            )
    frames = [artifacts.load_records(paths[key]) for key in tasks]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def clear_tasks(cfg: Config, stage: str, root: Path | None) -> None:
    """Remove a finished stage's task files (its records are in ``episodes.npz``)."""
    import shutil

    shutil.rmtree(stage_path(cfg, stage, root) / "tasks", ignore_errors=True)


def load_records(cfg: Config, stage: str, root: Path | None = None, include_diverged: bool = False):
    """Per-episode records of a current stage as a DataFrame.

    Episodes cut short by a non-finite EQLM update (``end_reason == "diverged"``, NaN
    terminal state) are left out unless ``include_diverged``; their number is in
    ``df.attrs["n_diverged"]`` so that a table can say how many it excludes.
    """
    df = artifacts.load_records(require_current(cfg, stage, root) / "episodes.npz")
    diverged = (df["end_reason"] == "diverged") if "end_reason" in df else None
    n = int(diverged.sum()) if diverged is not None else 0
    if n and not include_diverged:
        df = df[~diverged].reset_index(drop=True)
    df.attrs["n_diverged"] = n
    return df


def diverged_note(df) -> str:
    """A sentence for the book when records exclude diverged episodes (else empty)."""
    n = df.attrs.get("n_diverged", 0)
    if not n:
        return ""
    return (
        f"*{n} episode(s) of this stage were cut short by a non-finite EQLM update "
        "(recorded as 'diverged') and are excluded from these statistics.*"
    )
