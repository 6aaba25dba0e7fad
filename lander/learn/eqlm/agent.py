"""The EQLM agent: a pretrained network whose output weights are updated by recursive
least squares (paper sections 2.3-2.4, equations 3-14).

The hidden layers are frozen after pretraining, so y = features(s) (eq 3) never changes
for a stored state. The agent therefore caches the features of every state in the
demonstration and random-action memories once (``cache_features=True``, the default):
an update then only gathers rows. The other choice, recomputing features of the sampled
states at every update, is kept for the measurement in ``bench/bench_eqlm.py``.

Targets (eq 1 with gamma = 0.9, eqs 5 and 11): T is the current Q-values of all actions
with the taken action's entry replaced by r + gamma max_a' Q(s', a'). As equation 1 says,
max_a' Q(s', a') comes from a *target* copy of the output weights, refreshed every
``eqlm.target_every`` EQLM updates (50, the default of the authors' EQLM agent; 0 uses the
current beta). The hidden layers are frozen, so the target network differs from the
current one only in beta.

Equation 9's pseudo-inverse drops singular values of H^T T below ``eqlm.pinv_rcond`` x the
largest (TensorFlow's float32 default in the ``book`` and ``paper`` presets; see the field's
docstring in :mod:`lander.config`).

Modes (section 3.2): *offline* updating carries beta and A from episode to episode;
*online* updating starts every episode from the same beta and A.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from lander.config import EQLMConfig
from lander.learn.eqlm import algebra as alg
from lander.learn.qnet import QNetwork
from lander.learn.replay import Transitions


@dataclass
class UpdateTiming:
    """Per-update wall times (s) of the onboard update as the paper defines it."""

    total: list[float] = field(default_factory=list)
    algebra: list[float] = field(default_factory=list)


class EQLMAgent:
    """Greedy agent with EQLM-updated output weights beta and matrix A.

    Args:
        net: the pretrained Q-network (its hidden layers are used frozen).
        demo_memory, random_memory: the demonstration and random-action memories.
        cfg: EQLM settings (gamma, k0 split, minibatch k, n_step, dtype).
        rng: the Generator of every minibatch draw (initialisation and updates).
        cache_features: precompute features of all memory states (see module docstring).
    """

    def __init__(
        self,
        net: QNetwork,
        demo_memory: Transitions,
        random_memory: Transitions,
        cfg: EQLMConfig,
        rng: np.random.Generator,
        cache_features: bool = True,
    ):
        self.net = net
        self.cfg = cfg
        self.dtype = np.dtype(cfg.dtype)
        self.rng = rng
        self.demo = demo_memory
        self.random = random_memory
        self.cache_features = cache_features
        self.beta = net.beta().astype(self.dtype)
        self.beta_target = self.beta.copy()
        self._since_target = 0
        self.A: np.ndarray | None = None
        if cache_features:
            self._demo_h = self.features(demo_memory.obs)
            self._demo_hn = self.features(demo_memory.next_obs)
            self._rand_h = self.features(random_memory.obs)
            self._rand_hn = self.features(random_memory.next_obs)
        self._recent: list[tuple[np.ndarray, int, float, np.ndarray, float]] = []
        self.timing = UpdateTiming()
        self.n_updates = 0
        #: what initialise() found: the singular values of H^T T and the rank of A kept
        self.init_info: dict[str, object] = {}
        #: largest ||beta||_F and ||A||_F since reset_norm_max(), when track_norms is set
        self.track_norms = False
        self.norm_max = (0.0, 0.0)

    # -- network pieces ---------------------------------------------------------------
    @torch.no_grad()
    def features(self, obs: np.ndarray) -> np.ndarray:
        """Final hidden layer outputs y (eq 3) of scaled observations, (n, 300)."""
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32).reshape(-1, 7))
        x = x.to(self.net.head.weight.device)
        return self.net.features(x).cpu().numpy().astype(self.dtype)

    def act(self, h: np.ndarray) -> int:
        """Greedy action for one state's features ``h`` (300,)."""
        return int(np.argmax(h @ self.beta))

    # -- minibatches --------------------------------------------------------------------
    def _memory_rows(self, mem: Transitions, which: str, idx: np.ndarray):
        if self.cache_features:
            h = getattr(self, f"_{which}_h")[idx]
            hn = getattr(self, f"_{which}_hn")[idx]
        else:
            h = self.features(mem.obs[idx])
            hn = self.features(mem.next_obs[idx])
        return h, hn, mem.action[idx], mem.reward[idx], mem.terminal[idx]

    def sample_memories(self, n_demo: int, n_random: int):
        """``n_demo`` demonstration and ``n_random`` random-action experiences, uniform with
        replacement from the agent's Generator: each a tuple (h, h', action, reward,
        terminal) of features, as :meth:`targets` takes them."""
        di = self.rng.integers(0, len(self.demo), size=n_demo)
        ri = self.rng.integers(0, len(self.random), size=n_random)
        return self._memory_rows(self.demo, "demo", di), self._memory_rows(self.random, "rand", ri)

    def targets(self, h, hn, a, r, term) -> np.ndarray:
        """T of eqs 5 / 11: current Q-values, the taken action's entry from equation 1 with
        max_a' Q(s', a') of the target weights (the current beta when target_every = 0)."""
        q = h @ self.beta
        b_next = self.beta_target if self.cfg.target_every else self.beta
        q_next = (hn @ b_next).max(axis=1)
        return alg.q_targets(q, a, r, q_next, term, self.cfg.gamma)

    # -- initialisation (section 2.3) -----------------------------------------------------
    def initialise(self) -> None:
        """A from equation 9 on k0 = k0_demo + k0_random experiences drawn with ``rng``
        (or, with ``init='ridge_prior'``, A of equation 7 with beta0 kept)."""
        d, r = self.sample_memories(self.cfg.k0_demo, self.cfg.k0_random)
        h = np.concatenate([d[0], r[0]])
        hn = np.concatenate([d[1], r[1]])
        a = np.concatenate([d[2], r[2]])
        rew = np.concatenate([d[3], r[3]]).astype(self.dtype)
        term = np.concatenate([d[4], r[4]])
        T = self.targets(h, hn, a, rew, term)
        s = np.linalg.svd(h.T @ T, compute_uv=False)
        if self.cfg.init == "ridge_prior":
            self.A = alg.ridge_init(h, T, self.cfg.gamma_reg)[0]
            rank = self.A.shape[0]
        else:
            # the cut-off is deliberate (config), so its rank deficiency is not warned about
            self.A = alg.pretrained_init(self.beta, h, T, rtol=self.cfg.pinv_rcond, cond_warn=None)
            rank = int(np.count_nonzero(s > self.cfg.pinv_rcond * s[0]))
        self.init_info = {"singular_values": s, "rank": rank}
        self._reset_target()

    def _reset_target(self) -> None:
        self.beta_target = self.beta.copy()
        self._since_target = 0

    # -- online updates (section 2.4) ---------------------------------------------------
    def observe(self, h, action: int, reward: float, hn, terminal: bool) -> bool:
        """Add the latest experience; run an EQLM update every n_step experiences.

        Returns True when an update ran. The time from adding the experience to assigning
        the new weights is recorded in :attr:`timing` (the paper's definition, Fig. 11).
        """
        t0 = time.perf_counter()
        self._recent.append((h, action, reward, hn, float(terminal)))
        if len(self._recent) < self.cfg.steps_per_update:
            return False
        self._update(t0)
        return True

    def _update(self, t0: float) -> None:
        if self.A is None:
            raise RuntimeError("initialise() the agent (equation 9) before updating it")
        n_step = len(self._recent)
        n_each = (self.cfg.minibatch - n_step) // 2
        d, r = self.sample_memories(n_each, n_each)
        h = np.concatenate([np.stack([e[0] for e in self._recent]), d[0], r[0]])
        hn = np.concatenate([np.stack([e[3] for e in self._recent]), d[1], r[1]])
        a = np.concatenate([np.array([e[1] for e in self._recent], dtype=np.int64), d[2], r[2]])
        rew = np.concatenate([np.array([e[2] for e in self._recent]), d[3], r[3]])
        term = np.concatenate([np.array([e[4] for e in self._recent]), d[4], r[4]])
        self._recent.clear()
        T = self.targets(h, hn, a, rew.astype(self.dtype), term)
        t1 = time.perf_counter()
        self.A, self.beta = alg.update(self.A, self.beta, h, T)
        t2 = time.perf_counter()
        self.n_updates += 1
        self._since_target += 1
        if self.cfg.target_every and self._since_target >= self.cfg.target_every:
            self._reset_target()
        if self.track_norms:
            nb, na = float(np.linalg.norm(self.beta)), float(np.linalg.norm(self.A))
            self.norm_max = (max(self.norm_max[0], nb), max(self.norm_max[1], na))
        self.timing.algebra.append(t2 - t1)
        self.timing.total.append(t2 - t0)

    def reset_norm_max(self) -> None:
        """Restart the running maxima of ||beta||_F and ||A||_F at their current values."""
        self.norm_max = (float(np.linalg.norm(self.beta)), float(np.linalg.norm(self.A)))

    def flush_recent(self) -> None:
        """Drop experiences that did not fill an update at the end of an episode."""
        self._recent.clear()

    # -- state ------------------------------------------------------------------------------
    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (beta, A), to restart online episodes from."""
        if self.A is None:
            raise RuntimeError("initialise() first")
        return self.beta.copy(), self.A.copy()

    def restore(self, snap: tuple[np.ndarray, np.ndarray]) -> None:
        """Set (beta, A) from :meth:`snapshot`; the target weights restart as beta."""
        self.beta, self.A = snap[0].copy(), snap[1].copy()
        self._reset_target()
        self._recent.clear()

    def memory_bytes(self) -> dict[str, int]:
        """Bytes of the onboard state: A, beta, memories and cached features."""
        out = {
            "A": 0 if self.A is None else self.A.nbytes,
            "beta": self.beta.nbytes,
            "memories": sum(
                a.nbytes for m in (self.demo, self.random) for a in m.to_arrays().values()
            ),
            "network": sum(p.numel() * p.element_size() for p in self.net.parameters()),
        }
        out["cached_features"] = (
            sum(getattr(self, n).nbytes for n in ("_demo_h", "_demo_hn", "_rand_h", "_rand_hn"))
            if self.cache_features
            else 0
        )
        return out


def run_episode(
    env,
    agent: EQLMAgent,
    seed: int,
    *,
    update: bool,
    state: np.ndarray | None = None,
    record_trajectory: bool = False,
) -> dict:
    """One greedy episode; EQLM updates every n_step steps when ``update``.

    Returns the end-of-episode metrics, cumulative reward, steps, number of updates and,
    with ``record_trajectory``, the per-step states and thrusts (Figures 8-10).
    """
    options = {"state": list(state)} if state is not None else None
    obs, info = env.reset(seed=seed, options=options)
    h = agent.features(obs)[0]
    total, steps, done, n_up = 0.0, 0, False, 0
    states, thrusts = [info["state"]], []
    while not done:
        a = agent.act(h)
        obs, reward, terminated, truncated, info = env.step(a)
        hn = agent.features(obs)[0]
        if update and agent.observe(h, a, reward, hn, terminated):
            n_up += 1
        h = hn
        total += reward
        steps += 1
        done = terminated or truncated
        if record_trajectory:
            states.append(info["state"])
            thrusts.append(info["thrust"])
    agent.flush_recent()
    rec = {
        "reward": total,
        "steps": steps,
        "updates": n_up,
        "fuel_used": info["fuel_used"],
        "ij_position": info["ij_position"],
        "ij_velocity": info["ij_velocity"],
        "k_velocity": info["k_velocity"],
        # terminal components, for the scatter plots of Figures 5 and 6
        "x_i": float(info["state"][0]),
        "x_j": float(info["state"][1]),
        "v_i": float(info["state"][3]),
        "v_j": float(info["state"][4]),
        "landed": bool(info["landed"]),
        "end_reason": info["end_reason"],
    }
    if record_trajectory:
        rec["states"] = np.array(states)
        rec["thrusts"] = np.array(thrusts)
    return rec
