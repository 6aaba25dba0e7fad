"""DQN pretraining with optimal-control demonstrations (paper section 2.2, Table 2).

Read :func:`train_seed` top to bottom: it is the whole algorithm. Each minibatch holds
k = 100 transitions from the agent's own replay memory and k_demo = 100 from the
demonstration memory; targets follow equation 1 with a target network copied every
n_T = 65 updates, and the loss is the mean squared temporal-difference error of
equation 2, minimised by RMSProp (learning rate 1e-5), one update per environment step.
Epsilon decays linearly from 0.6 to 0 over n_epsilon = 0.4 x episodes (4000 of 10,000).

Long runs write a checkpoint (weights, target, optimiser, replay memory, every RNG
state, episode and update counters, the per-episode log) atomically every
``checkpoint_every`` episodes; ``resume=True`` continues from it and ends bitwise equal
to an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lander import artifacts
from lander.config import Config, DQNConfig
from lander.hashing import section_hash
from lander.learn.per_sample import per_sample_update
from lander.learn.qnet import QNetwork, greedy_actions, max_q, squared_td_loss_backward
from lander.learn.replay import ReplayBuffer, Transitions
from lander.learn.tf1_rmsprop import TF1RMSprop
from lander.sim.env import END_REASONS, N_ACTIONS

#: 2: the replay memory packed (:meth:`ReplayBuffer.packed_state`); 1 (still read): raw.
CHECKPOINT_FORMAT = 2
#: The sections of the config a pretraining run depends on (its hash refuses stale files).
PRETRAIN_SECTIONS = ("env", "demos", "dqn")


def seed_config_hash(cfg: Config) -> str:
    """Hash of everything that shapes one seed's run: the ``env``, ``demos`` and ``dqn``
    sections without the list of seeds, so that adding a seed to a preset leaves every
    finished or checkpointed seed current. The seed number itself is stored beside it."""
    return section_hash(replace(cfg, dqn=replace(cfg.dqn, seeds=())), PRETRAIN_SECTIONS)


def legacy_seed_hash(cfg: Config) -> str:
    """The hash seed files carried before :func:`seed_config_hash` (#18): the same sections
    with the preset's whole list of seeds in them. Still accepted for a seed of ``cfg``'s
    own list (the book run's seeds 0-3 were written so)."""
    return section_hash(cfg, PRETRAIN_SECTIONS)


LOG_FIELDS = (
    "reward",
    "steps",
    "epsilon",
    "fuel_used",
    "ij_position",
    "ij_velocity",
    "k_velocity",
    "landed",
    "end_reason",
    "updates",
)


def epsilon_at(episode: int, cfg: DQNConfig) -> float:
    """Exploration rate of episode ``episode`` (0-based): linear from epsilon_0 to the end
    value over n_epsilon episodes, then constant (Table 2; the authors' code decays
    linearly to a final value)."""
    frac = min(1.0, episode / cfg.epsilon_episodes)
    return cfg.epsilon_start + (cfg.epsilon_end - cfg.epsilon_start) * frac


def td_targets(
    reward: torch.Tensor, next_q_max: torch.Tensor, terminal: torch.Tensor, gamma: float
) -> torch.Tensor:
    """Equation 1: y = r + gamma max_a' Q_target(s', a') for non-terminal s', y = r if terminal."""
    return reward + gamma * (1.0 - terminal) * next_q_max


def episode_seed(seed: int, episode: int) -> int:
    """The environment seed of one episode, so that a resumed run needs no env RNG state."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def make_env(cfg: Config) -> gym.Env:
    """The registered environment (with its 600-step time limit) built from ``cfg.env``."""
    return gym.make("lander/MarsLander-v0", config=cfg.env)


class TrainingDiverged(FloatingPointError):
    """A DQN update gave a loss that is not finite: the run has diverged (its last
    checkpoint is kept; resuming it would diverge again)."""

    def __init__(self, seed: int, episode: int, update: int, loss: float) -> None:
        super().__init__(
            f"pretraining seed {seed} diverged: update {update} (episode {episode}) gave a "
            f"loss of {loss}"
        )
        self.seed, self.episode, self.update, self.loss = seed, episode, update, loss


@dataclass
class Learner:
    """The trainable state of one seed: networks, optimiser, memory and RNGs."""

    online: QNetwork
    target: QNetwork
    optimizer: torch.optim.Optimizer
    memory: ReplayBuffer
    explore_rng: np.random.Generator
    demo_rng: np.random.Generator
    updates: int = 0
    wall_s: float = 0.0  # wall time of all pieces of the run so far (not part of the results)
    # where each piece of the run ran (:func:`run_segment`; not part of the results)
    segments: list[dict[str, Any]] = field(default_factory=list)


def run_segment(start_episode: int) -> dict[str, Any]:
    """One piece of a seed's run, from ``start_episode`` to ``to_episode`` (filled in at each
    checkpoint): when it started, the machine and the package versions, so that a seed
    trained over several sessions and machines says where each of its episodes ran."""
    versions = artifacts.package_versions()
    return {
        "from_episode": int(start_episode),
        "to_episode": int(start_episode),
        "started": artifacts.now_iso(),
        "hardware": artifacts.hardware(),
        "versions": {k: versions[k] for k in ("lander", "numpy", "torch")},
        "git": artifacts.git_state(),
    }


def make_learner(cfg: DQNConfig, seed: int, device: str = "cpu") -> Learner:
    """Fresh networks (Glorot init on the CPU from ``torch.Generator(seed)``, so every device
    starts from the same weights) on ``device``, and seeded RNGs."""
    gen = torch.Generator().manual_seed(seed)
    online = QNetwork(cfg.hidden, generator=gen, init=cfg.init).to(device)
    target = QNetwork(cfg.hidden).to(device)
    target.load_state_dict(online.state_dict())
    for p in target.parameters():
        p.requires_grad_(False)
    optimizer: torch.optim.Optimizer
    if cfg.optimizer == "tf1_rmsprop":
        optimizer = TF1RMSprop(
            online.parameters(), lr=cfg.learning_rate, alpha=cfg.rmsprop_alpha, eps=cfg.rmsprop_eps
        )
    elif cfg.optimizer == "rmsprop":
        optimizer = torch.optim.RMSprop(
            online.parameters(), lr=cfg.learning_rate, alpha=cfg.rmsprop_alpha, eps=cfg.rmsprop_eps
        )
    else:
        raise ValueError(f"unknown dqn.optimizer {cfg.optimizer!r}")
    return Learner(
        online=online,
        target=target,
        optimizer=optimizer,
        memory=ReplayBuffer(cfg.buffer_size, np.random.default_rng([seed, 2])),
        explore_rng=np.random.default_rng([seed, 1]),
        demo_rng=np.random.default_rng([seed, 3]),
    )


def dqn_update(learner: Learner, demos: Transitions, cfg: DQNConfig) -> float:
    """One gradient step on k agent + k_demo demonstration samples; returns the loss.

    The loss is the mean over the minibatch of the squared TD error (eq 2), plus, only
    when ``cfg.margin_loss > 0``, a DQfD large-margin loss on the demonstration part. The
    variants of the sensitivity stage: ``cfg.double_q`` (double-DQN targets),
    ``cfg.td_target == "vector"`` (the authors' 147-vector target, :func:`_vector_loss_backward`),
    ``cfg.per_sample`` (their step per sample, :func:`_per_sample_update`) and
    ``cfg.optimizer == "tf1_rmsprop"``; the paper's path is the hand-written one.
    """
    agent = learner.memory.sample(cfg.batch_agent, replace=cfg.sample_replacement)
    demo = demos.sample(cfg.batch_demo, learner.demo_rng, replace=cfg.sample_replacement)
    dev = learner.online.head.weight.device  # .to() is a no-op on the CPU

    def batch(a: np.ndarray, b: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.concatenate([a, b])).to(dev)

    obs = batch(agent.obs, demo.obs)
    action = batch(agent.action, demo.action)
    reward = batch(agent.reward, demo.reward)
    next_obs = batch(agent.next_obs, demo.next_obs)
    terminal = batch(agent.terminal, demo.terminal)

    if cfg.double_q:
        next_q = double_q_values(learner.online, learner.target, next_obs)
    else:
        next_q = max_q(learner.target, next_obs)
    y = td_targets(reward, next_q, terminal, cfg.gamma)
    if cfg.per_sample:  # computes its own step
        loss = _per_sample_update(learner, obs, action, y, cfg)
    else:
        if cfg.margin_loss > 0:
            loss = _autograd_loss_backward(learner, obs, action, y, cfg)
        elif cfg.td_target == "vector":
            loss = _vector_loss_backward(learner, obs, action, y, cfg.loss_reduction)
        else:
            loss = squared_td_loss_backward(learner.online, obs, action, y, cfg.loss_reduction)
        if cfg.clip_norm > 0:
            clip_gradients(learner.online, cfg.clip_norm)
        if isinstance(learner.optimizer, torch.optim.RMSprop):
            rmsprop_step(learner.optimizer)
        else:
            learner.optimizer.step()
    learner.updates += 1
    if learner.updates % cfg.target_sync == 0:
        sync_target(learner)
    return float(loss.detach())


@torch.no_grad()
def double_q_values(online: QNetwork, target: QNetwork, next_obs: torch.Tensor) -> torch.Tensor:
    """Double-DQN's replacement for eq 1's max (van Hasselt et al. 2016):
    Q_target(s', argmax_a' Q_online(s', a')) for each row of ``next_obs``."""
    best = greedy_actions(online, next_obs)
    return target(next_obs).gather(1, best[:, None]).squeeze(1)


def _vector_loss_backward(
    learner: Learner, obs, action, y, reduction: str = "mean"
) -> torch.Tensor:
    """The cartpole-era agent's loss (strath-ace/smart-ml ``ELM-RL/qnet_agent.py``), through
    autograd: the target is the target network's 147 Q(s) with the taken action's entry
    replaced by eq 1's y; the squared errors are summed over the actions and averaged (or,
    ``reduction='sum'``, summed) over the minibatch."""
    with torch.no_grad():
        t = learner.target(obs)
        t[torch.arange(len(action)), action] = y
    err = learner.online(obs) - t
    per_sample = torch.sum(err * err, dim=1)
    loss = torch.mean(per_sample) if reduction == "mean" else torch.sum(per_sample)
    learner.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    return loss.detach()


@torch.no_grad()
def _per_sample_update(learner: Learner, obs, action, y, cfg: DQNConfig) -> torch.Tensor:
    """The stand-in of one optimiser step per sampled experience, in
    ``cfg.per_sample_chunks`` chunks (:func:`lander.learn.per_sample.per_sample_update`), on
    each sample's eq 2 error or the authors' vector error (``cfg.td_target``)."""
    if cfg.margin_loss > 0:
        raise ValueError("dqn.per_sample does not combine with the margin loss")
    target_q = learner.target(obs) if cfg.td_target == "vector" else None
    return per_sample_update(
        learner.online, learner.optimizer, obs, action, y, cfg.per_sample_chunks, target_q
    )


def _autograd_loss_backward(learner: Learner, obs, action, y, cfg: DQNConfig) -> torch.Tensor:
    """Eq 2 plus the DQfD large-margin loss on the demonstration part, through autograd."""
    q_all = learner.online(obs)
    q = q_all.gather(1, action[:, None]).squeeze(1)
    loss = torch.mean((y - q) ** 2)
    qd = q_all[cfg.batch_agent :]
    ad = action[cfg.batch_agent :]
    margins = torch.full_like(qd, cfg.margin)
    margins.scatter_(1, ad[:, None], 0.0)
    expert_q = qd.gather(1, ad[:, None]).squeeze(1)
    loss = loss + cfg.margin_loss * torch.mean((qd + margins).max(dim=1).values - expert_q)
    learner.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    return loss.detach()


@torch.no_grad()
def clip_gradients(net: QNetwork, clip_norm: float) -> None:
    """Per-variable gradient clipping, as TF's ``tf.clip_by_norm`` that the authors' QLearn
    applies to each variable's gradient: g <- g c / max(||g||_2, c), in place, for each
    weight and bias tensor separately (not the global norm)."""
    for p in net.parameters():
        if p.grad is None:
            continue
        norm = float(torch.linalg.vector_norm(p.grad))
        if norm > clip_norm:
            p.grad.mul_(clip_norm / norm)


def greedy_action(net: QNetwork, obs: np.ndarray) -> int:
    """argmax_a Q(s, a) for one scaled observation."""
    return int(greedy_actions(net, torch.from_numpy(obs)[None].to(net.head.weight.device)))


@torch.no_grad()
def sync_target(learner: Learner) -> None:
    """Copy the online weights into the target network (Table 2's n_T), in place."""
    for t, o in zip(learner.target.parameters(), learner.online.parameters(), strict=True):
        t.copy_(o)


@torch.no_grad()
def rmsprop_step(optimizer: torch.optim.RMSprop) -> None:
    """One step of ``optimizer``, bitwise what ``optimizer.step()`` computes, without its
    per-call machinery (hooks, profiler records, capturable and complex checks).

    torch's single-tensor RMSprop (no momentum, not centred, no weight decay, which is how
    :func:`make_learner` builds it): per parameter, v <- alpha v + (1 - alpha) g^2, then
    p <- p - lr g / (sqrt(v) + eps), with the same in-place operations in the same order.
    The ``torch._foreach_*`` calls run, on the CPU, the same per-tensor kernels one tensor
    at a time (so each tensor's vectorised part and scalar tail are what ``step()`` gives)
    in five calls instead of thirty-five. The state (``step``, ``square_avg``) stays in
    torch's own format, so checkpoints load either way (``tests/test_dqn.py`` compares).
    """
    for group in optimizer.param_groups:
        if group["momentum"] or group["centered"] or group["weight_decay"] or group["maximize"]:
            raise ValueError("rmsprop_step implements plain RMSprop only")
        params = [p for p in group["params"] if p.grad is not None]
        for p in params:
            state = optimizer.state[p]
            if not state:  # torch's lazy initialisation
                state["step"] = torch.zeros((), dtype=torch.float32)
                state["square_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        grads = [p.grad for p in params]
        square_avgs = [optimizer.state[p]["square_avg"] for p in params]
        torch._foreach_add_([optimizer.state[p]["step"] for p in params], 1)
        torch._foreach_mul_(square_avgs, group["alpha"])
        torch._foreach_addcmul_(square_avgs, grads, grads, value=1 - group["alpha"])
        avgs = torch._foreach_sqrt(square_avgs)
        torch._foreach_add_(avgs, group["eps"])
        torch._foreach_addcdiv_(params, grads, avgs, value=-group["lr"])


# ---------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------


def _rng_state(g: np.random.Generator) -> dict[str, Any]:
    return g.bit_generator.state


def _set_rng_state(g: np.random.Generator, state: dict[str, Any]) -> None:
    g.bit_generator.state = state


def save_checkpoint(
    path: Path,
    learner: Learner,
    log: dict[str, list],
    episode: int,
    h: str,
    seed: int,
) -> None:
    """Write everything needed to continue bit for bit, atomically."""
    packed = learner.memory.packed_state()
    rngs = {
        "explore": _rng_state(learner.explore_rng),
        "demo": _rng_state(learner.demo_rng),
        "memory": _rng_state(learner.memory.rng),
    }
    artifacts.save_torch(
        path,
        {
            "format": CHECKPOINT_FORMAT,
            "config_hash": h,
            "seed": seed,
            "episode": episode,
            "updates": learner.updates,
            "online": learner.online.state_dict(),
            "target": learner.target.state_dict(),
            "optimizer": learner.optimizer.state_dict(),
            "memory_packed": torch.frombuffer(bytearray(packed), dtype=torch.uint8),
            "rng": json.dumps(rngs),
            "log": {k: torch.tensor(np.asarray(v, dtype=np.float64)) for k, v in log.items()},
            "wall_s": float(learner.wall_s),
            "segments": json.dumps(learner.segments),
        },
    )


def checkpoint_segments(ck: dict[str, Any]) -> list[dict[str, Any]]:
    """The run segments a loaded checkpoint records (stored as JSON text, as its RNG
    states): one unrecorded segment for a checkpoint written before the pieces of a run
    were recorded."""
    if "segments" not in ck:
        return [{"from_episode": 0, "to_episode": int(ck["episode"]), "recorded": False}]
    return json.loads(ck["segments"])


def load_checkpoint(
    path: Path, learner: Learner, h: str | tuple[str, ...], seed: int
) -> tuple[int, dict[str, list]]:
    """Restore ``learner`` from ``path``; returns (episodes done, log). Refuses a stale file
    (a config hash not among ``h``)."""
    accepted = (h,) if isinstance(h, str) else tuple(h)
    ck = artifacts.load_torch(path)
    if not isinstance(ck, dict) or ck.get("format") not in (1, CHECKPOINT_FORMAT):
        raise artifacts.ArtifactError(
            f"{path} is not a lander DQN checkpoint (format 1 or {CHECKPOINT_FORMAT})"
        )
    if ck["config_hash"] not in accepted:
        raise artifacts.ArtifactError(
            f"checkpoint {path} was written with config hash {ck['config_hash']}, but this run "
            f"has {accepted[0]}: the configuration changed. Delete the checkpoint or restore "
            "the config."
        )
    if ck["seed"] != seed:
        raise artifacts.ArtifactError(f"checkpoint {path} is for seed {ck['seed']}, not {seed}")
    learner.online.load_state_dict(ck["online"])
    learner.target.load_state_dict(ck["target"])
    learner.optimizer.load_state_dict(ck["optimizer"])
    if ck["format"] == 1:
        mem = {k: v.numpy() for k, v in ck["memory"].items()}
        mem["pos"], mem["size"] = ck["memory_pos"], ck["memory_size"]
        learner.memory.load_state_dict(mem)
    else:
        try:
            learner.memory.load_packed_state(ck["memory_packed"].numpy().tobytes())
        except Exception as exc:
            raise artifacts.ArtifactError(f"corrupt replay memory in {path}: {exc}") from exc
    rngs = json.loads(ck["rng"])
    _set_rng_state(learner.explore_rng, rngs["explore"])
    _set_rng_state(learner.demo_rng, rngs["demo"])
    _set_rng_state(learner.memory.rng, rngs["memory"])
    learner.updates = int(ck["updates"])
    learner.wall_s = float(ck.get("wall_s", 0.0))  # absent in checkpoints before 0.1.0
    learner.segments = checkpoint_segments(ck)
    log = {k: v.numpy().tolist() for k, v in ck["log"].items()}
    return int(ck["episode"]), log


# ---------------------------------------------------------------------------------------
# The training loop
# ---------------------------------------------------------------------------------------


def seed_dir(out_dir: Path, seed: int) -> Path:
    """Folder of one seed's files inside the pretraining stage folder."""
    return Path(out_dir) / f"seed_{seed:03d}"


def snapshot_path(sdir: Path, episode: int) -> Path:
    """Where a seed keeps its online network as it was after ``episode`` episodes."""
    return Path(sdir) / "snapshots" / f"qnet_{episode:06d}.pt"


def snapshot_paths(sdir: Path) -> dict[int, Path]:
    """Every snapshot a seed folder holds: episode -> path, in episode order."""
    found = sorted((Path(sdir) / "snapshots").glob("qnet_[0-9]*.pt"))
    return {int(p.stem.split("_")[1]): p for p in found}


def train_seed(
    cfg: Config,
    seed: int,
    demos: Transitions,
    out_dir: Path,
    *,
    resume: bool = False,
    stop_after: int | None = None,
    progress: bool | None = None,
    log_lines: bool = False,
) -> dict[str, np.ndarray]:
    """Pretrain one seed for ``cfg.dqn.episodes`` episodes; returns the per-episode log.

    Writes ``seed_XXX/checkpoint.pt`` every ``checkpoint_every`` episodes, a copy of the
    online network ``run.snapshots_before_end`` episodes before the end
    (:func:`snapshot_path`), and at the end
    ``seed_XXX/qnet.pt`` (final weights) and ``seed_XXX/log.npz``. ``stop_after`` ends
    the run early after that many episodes in total (after checkpointing), for resumable
    pieces and tests. ``log_lines`` prints one line per checkpoint (for background logs).
    """
    d = cfg.dqn
    torch.set_num_threads(1)
    h = seed_config_hash(cfg)
    sdir = seed_dir(out_dir, seed)
    ckpt = sdir / "checkpoint.pt"
    if len(demos) == 0:
        raise ValueError("the demonstration memory is empty")

    learner = make_learner(d, seed, cfg.run.device)
    log: dict[str, list] = {k: [] for k in LOG_FIELDS}
    start = 0
    if resume and ckpt.exists():
        start, log = load_checkpoint(ckpt, learner, (h, legacy_seed_hash(cfg)), seed)
    elif ckpt.exists() and not resume:
        raise artifacts.ArtifactError(
            f"{ckpt} exists; pass resume=True (--resume) to continue it, or delete it"
        )
    learner.segments.append(run_segment(start))
    env = make_env(cfg)
    end = d.episodes if stop_after is None else min(d.episodes, stop_after)
    snapshot_at = {d.episodes - k for k in cfg.run.snapshots_before_end}
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=d.episodes, initial=start, desc=f"pretrain seed {seed}", unit="ep")
    wall, prior_wall = time.perf_counter(), learner.wall_s

    for episode in range(start, end):
        epsilon = epsilon_at(episode, d)
        obs, _ = env.reset(seed=episode_seed(seed, episode))
        total, steps, done = 0.0, 0, False
        while not done:
            if learner.explore_rng.random() < epsilon:
                action = int(learner.explore_rng.integers(0, N_ACTIONS))
            else:
                action = greedy_action(learner.online, obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            # the authors' code stores every end as terminal (dqn.timeout_terminal)
            learner.memory.add(
                obs, action, reward, next_obs, terminated or (truncated and d.timeout_terminal)
            )
            if len(learner.memory) >= max(d.learning_starts, d.batch_agent):
                loss = dqn_update(learner, demos, d)
                if not math.isfinite(loss):
                    raise TrainingDiverged(seed, episode, learner.updates, loss)
            obs, total, steps = next_obs, total + reward, steps + 1
            done = terminated or truncated
        for key, value in (
            ("reward", total),
            ("steps", steps),
            ("epsilon", epsilon),
            ("fuel_used", info["fuel_used"]),
            ("ij_position", info["ij_position"]),
            ("ij_velocity", info["ij_velocity"]),
            ("k_velocity", info["k_velocity"]),
            ("landed", float(info["landed"])),
            ("end_reason", float(END_REASONS.index(info["end_reason"]))),
            ("updates", learner.updates),
        ):
            log[key].append(value)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(mean100=f"{np.mean(log['reward'][-100:]):.1f}", eps=f"{epsilon:.2f}")
        if episode + 1 in snapshot_at:
            # a run resumed from an earlier checkpoint writes the same weights here again
            artifacts.save_torch(snapshot_path(sdir, episode + 1), learner.online.state_dict())
        if (episode + 1) % d.checkpoint_every == 0 or episode + 1 == end:
            learner.wall_s = prior_wall + time.perf_counter() - wall
            learner.segments[-1]["to_episode"] = episode + 1
            save_checkpoint(ckpt, learner, log, episode + 1, h, seed)
            if log_lines:
                print(
                    f"pretrain seed {seed}: episode {episode + 1}/{d.episodes} "
                    f"mean100 {np.mean(log['reward'][-100:]):.1f} "
                    f"landed100 {np.mean(log['landed'][-100:]):.2f} eps {epsilon:.3f} "
                    f"updates {learner.updates} wall {time.perf_counter() - wall:.0f}s",
                    file=sys.stderr,
                    flush=True,
                )

    if bar is not None:
        bar.close()
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in log.items()}
    if len(arrays["reward"]) == d.episodes:
        artifacts.save_torch(sdir / "qnet.pt", learner.online.state_dict())
        artifacts.save_npz(sdir / "log.npz", arrays)
        artifacts.save_json(
            sdir / "seed.json",
            {
                "seed": seed,
                "config_hash": h,
                "hash_rule": "seed_config_hash",
                "episodes": d.episodes,
                "epsilon_episodes": d.epsilon_episodes,
                "updates": learner.updates,
                "wall_time_s": prior_wall + time.perf_counter() - wall,
                "segments": learner.segments,
            },
        )
    return arrays


def adopt_checkpoint(src: Path, src_cfg: Config, dst: Path, cfg: Config, seed: int) -> None:
    """Move seed ``seed``'s checkpoint from a run under ``src_cfg`` to ``dst`` for ``cfg``,
    relabelled with ``cfg``'s :func:`seed_config_hash`; nothing else in it changes.

    Refused unless the checkpoint carries ``src_cfg``'s hash (either form) and is for
    ``seed``, and the two configs shape a seed identically (equal seed hashes): adoption
    moves a run between presets, it never changes what the run computes. Atomic: ``dst``
    is complete before ``src`` is removed.
    """
    if seed_config_hash(src_cfg) != seed_config_hash(cfg):
        raise artifacts.ArtifactError(
            f"presets {src_cfg.preset!r} and {cfg.preset!r} train a seed differently "
            f"({seed_config_hash(src_cfg)} vs {seed_config_hash(cfg)}); cannot adopt {src}"
        )
    ck = artifacts.load_torch(src)
    known = (seed_config_hash(src_cfg), legacy_seed_hash(src_cfg))
    if not isinstance(ck, dict) or ck.get("config_hash") not in known or ck.get("seed") != seed:
        raise artifacts.ArtifactError(
            f"{src} is not seed {seed}'s checkpoint of preset {src_cfg.preset!r} (hash "
            f"{ck.get('config_hash') if isinstance(ck, dict) else None}, expected one of {known})"
        )
    if dst.exists():
        raise artifacts.ArtifactError(f"{dst} exists; refusing to overwrite it")
    ck["config_hash"] = seed_config_hash(cfg)
    artifacts.save_torch(dst, ck)
    src.unlink()


def load_qnet(path: Path, hidden: tuple[int, ...] = (300, 200, 300)) -> QNetwork:
    """Load pretrained weights saved by :func:`train_seed` (``weights_only=True``)."""
    net = QNetwork(hidden)
    state = artifacts.load_torch(path)
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise artifacts.ArtifactError(f"{path} does not hold QNetwork weights: {exc}") from exc
    net.eval()
    return net
