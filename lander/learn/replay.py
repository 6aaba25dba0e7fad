"""Experience memories: fixed transition sets and preallocated ring buffers.

A transition is (s, a, r, s', terminal) with s the scaled float32 observation of eq 25.
``terminal`` is 1 only for a true termination (touchdown, out of fuel, climb away); a
time-limit truncation is stored with terminal = 0 so its target still bootstraps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

OBS_DIM = 7
_FIELDS = ("obs", "action", "reward", "next_obs", "terminal")


def draw_indices(size: int, n: int, rng: np.random.Generator, replace: bool) -> np.ndarray:
    """``n`` indices into a memory of ``size`` transitions, uniform with replacement
    (``rng.integers``, the draw every shipped run made) or ``n`` distinct ones."""
    if replace:
        return rng.integers(0, size, size=n)
    if n > size:
        raise ValueError(f"cannot draw {n} distinct samples from a memory of {size}")
    return rng.choice(size, size=n, replace=False)


@dataclass(frozen=True)
class Transitions:
    """A batch or a whole memory of transitions, as numpy arrays of equal length."""

    obs: np.ndarray  # (n, 7) float32
    action: np.ndarray  # (n,) int64
    reward: np.ndarray  # (n,) float32
    next_obs: np.ndarray  # (n, 7) float32
    terminal: np.ndarray  # (n,) float32, 1.0 where the episode terminated

    def __post_init__(self) -> None:
        n = len(self.action)
        for name in _FIELDS:
            arr = getattr(self, name)
            if len(arr) != n:
                raise ValueError(f"Transitions.{name} has length {len(arr)}, expected {n}")
        if self.obs.ndim != 2 or self.obs.shape[1] != OBS_DIM:
            raise ValueError(f"Transitions.obs must be (n, {OBS_DIM}), got {self.obs.shape}")

    def __len__(self) -> int:
        return len(self.action)

    @staticmethod
    def from_lists(obs, action, reward, next_obs, terminal) -> Transitions:
        """Build from per-step Python lists."""
        return Transitions(
            obs=np.asarray(obs, dtype=np.float32).reshape(-1, OBS_DIM),
            action=np.asarray(action, dtype=np.int64),
            reward=np.asarray(reward, dtype=np.float32),
            next_obs=np.asarray(next_obs, dtype=np.float32).reshape(-1, OBS_DIM),
            terminal=np.asarray(terminal, dtype=np.float32),
        )

    @staticmethod
    def concat(parts: list[Transitions]) -> Transitions:
        """Concatenate memories in order."""
        if not parts:
            raise ValueError("nothing to concatenate")
        return Transitions(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS)  # type: ignore[arg-type]
        )

    def take(self, idx: np.ndarray) -> Transitions:
        """The transitions at integer indices ``idx``."""
        return Transitions(*(getattr(self, f)[idx] for f in _FIELDS))  # type: ignore[arg-type]

    def sample(self, n: int, rng: np.random.Generator, replace: bool = True) -> Transitions:
        """``n`` transitions drawn uniformly using ``rng``, with replacement or (``replace``
        False, as Python's ``random.sample``) ``n`` distinct ones."""
        if len(self) == 0:
            raise ValueError("cannot sample from an empty memory")
        return self.take(draw_indices(len(self), n, rng, replace))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Field name to array (for npz artifacts)."""
        return {f: getattr(self, f) for f in _FIELDS}

    @staticmethod
    def from_arrays(arrays) -> Transitions:
        """Inverse of :meth:`to_arrays`; checks that every field is present."""
        missing = [f for f in _FIELDS if f not in arrays]
        if missing:
            raise ValueError(f"transition arrays lack fields {missing}")
        return Transitions(
            obs=np.asarray(arrays["obs"], dtype=np.float32),
            action=np.asarray(arrays["action"], dtype=np.int64),
            reward=np.asarray(arrays["reward"], dtype=np.float32),
            next_obs=np.asarray(arrays["next_obs"], dtype=np.float32),
            terminal=np.asarray(arrays["terminal"], dtype=np.float32),
        )

    def save(self, path: Path) -> None:
        """Write as a compressed npz (atomically, through lander.artifacts)."""
        from lander.artifacts import save_npz

        save_npz(path, self.to_arrays())

    @staticmethod
    def load(path: Path) -> Transitions:
        """Read an npz written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            return Transitions.from_arrays(dict(z))


class ReplayBuffer:
    """A preallocated ring buffer of transitions with its own ``numpy.random.Generator``.

    Once full, the oldest transition is overwritten. Sampling is uniform with replacement
    over the filled part.
    """

    def __init__(self, capacity: int, rng: np.random.Generator):
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self.capacity = int(capacity)
        self.rng = rng
        self.obs = np.zeros((capacity, OBS_DIM), dtype=np.float32)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, OBS_DIM), dtype=np.float32)
        self.terminal = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action: int, reward: float, next_obs, terminal: bool) -> None:
        """Store one transition at the ring index."""
        i = self.pos
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminal[i] = float(terminal)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int, replace: bool = True) -> Transitions:
        """``n`` transitions uniformly, with replacement or (``replace`` False) ``n``
        distinct ones, drawn with the buffer's Generator."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = draw_indices(self.size, n, self.rng, replace)
        return Transitions(
            self.obs[idx],
            self.action[idx],
            self.reward[idx],
            self.next_obs[idx],
            self.terminal[idx],
        )

    def state_dict(self) -> dict[str, np.ndarray | int]:
        """Everything needed to restore the buffer bit for bit (not the Generator)."""
        n = self.size
        return {
            "obs": self.obs[:n].copy(),
            "action": self.action[:n].copy(),
            "reward": self.reward[:n].copy(),
            "next_obs": self.next_obs[:n].copy(),
            "terminal": self.terminal[:n].copy(),
            "pos": self.pos,
            "size": self.size,
        }

    def packed_state(self) -> bytes:
        """The filled part of the buffer as compressed npz bytes, exactly restorable by
        :meth:`load_packed_state` (about half of :meth:`state_dict`'s size).

        Consecutive slots hold consecutive steps, so ``next_obs[i]`` equals ``obs[i + 1]``
        except at an episode's end and at the ring's write position; only those rows of
        ``next_obs`` are stored. Actions (< 256) and terminal flags (0/1) are stored as
        bytes; the float32 observations and rewards bit for bit.
        """
        import io

        n = self.size
        obs, nxt = self.obs[:n], self.next_obs[:n]
        same = np.zeros(n, dtype=bool)
        same[:-1] = (nxt[:-1] == obs[1:]).all(axis=1)
        rows = np.flatnonzero(~same)
        action, terminal = self.action[:n], self.terminal[:n]
        if n and (action.min() < 0 or action.max() > 255):
            raise ValueError("actions outside [0, 255] cannot be packed into bytes")
        if n and not np.isin(terminal, (0.0, 1.0)).all():
            raise ValueError("terminal flags other than 0/1 cannot be packed into bytes")
        out = io.BytesIO()
        np.savez_compressed(
            out,
            obs=obs,
            action=action.astype(np.uint8),
            reward=self.reward[:n],
            terminal=terminal.astype(np.uint8),
            next_obs_rows=rows.astype(np.int64),
            next_obs_values=nxt[rows],
            pos=np.int64(self.pos),
            size=np.int64(n),
        )
        return out.getvalue()

    def load_packed_state(self, data: bytes) -> None:
        """Restore from :meth:`packed_state` (the Generator is restored separately)."""
        import io

        with np.load(io.BytesIO(data)) as z:
            n = int(z["size"])
            obs = z["obs"]
            nxt = np.empty_like(obs)
            nxt[:-1] = obs[1:]
            nxt[z["next_obs_rows"]] = z["next_obs_values"]
            self.load_state_dict(
                {
                    "obs": obs,
                    "action": z["action"].astype(np.int64),
                    "reward": z["reward"],
                    "next_obs": nxt,
                    "terminal": z["terminal"].astype(np.float32),
                    "pos": int(z["pos"]),
                    "size": n,
                }
            )

    def load_state_dict(self, d) -> None:
        """Restore from :meth:`state_dict`."""
        n = int(d["size"])
        if n > self.capacity:
            raise ValueError(f"checkpoint buffer holds {n} > capacity {self.capacity}")
        for f in _FIELDS:
            getattr(self, f)[:n] = np.asarray(d[f])
        self.size = n
        self.pos = int(d["pos"])
