"""The ``stand-in`` stage (chapter 10, beyond the paper): how closely the per-sample stand-in
of :mod:`lander.learn.per_sample` (the ``per_sample_standin`` and ``authors_code`` variants)
follows a loop of one RMSProp step per sampled experience, on the preset's own
demonstrations and its first pretraining seed (seconds). Writes ``fidelity.npz``
(:func:`stand_in_fidelity_rows`); chapter 10 reads it with :func:`load_fidelity`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.config import Config
from lander.pipeline.stages import StageRun, register_stage, require_current, stage_path

#: Minibatches each network and loop order is measured on.
FIDELITY_BATCHES = 2


def stand_in_fidelity_rows(
    cfg: Config, root: Path | None = None, batches: int = FIDELITY_BATCHES
) -> pd.DataFrame:
    """How the per-sample stand-in of :mod:`lander.learn.per_sample` follows the authors'
    loop of one RMSProp step per sample (:func:`lander.learn.per_sample.stand_in_fidelity`),
    on the preset's own data: ``batches`` minibatches of k random-action transitions and
    k_demo demonstrations (the agent's replay is not shipped; the random-action memory
    stands in), each after one earlier minibatch that warms the loop's mean square, with
    eq 1's targets from the same weights, for two networks: the initial weights of the
    first pretraining seed and its pretrained weights, and two orders of the loop (the
    authors' order is not known): shuffled, and the agent's rows before the
    demonstrations'. One row per (network, loop order, stand-in, minibatch): the cosine of
    the weight change with the loop's and the ratio of their lengths. Draws come from
    ``np.random.default_rng([seed, 7, minibatch])``."""
    import torch

    from lander.learn.dqn import load_qnet, make_learner, seed_dir, td_targets
    from lander.learn.per_sample import stand_in_fidelity
    from lander.learn.qnet import max_q
    from lander.learn.replay import Transitions

    d = cfg.dqn
    seed = d.seeds[0]
    demos_dir = stage_path(cfg, "demos", root)
    demos = Transitions.load(demos_dir / "demonstrations.npz")
    agent = Transitions.load(demos_dir / "random_memory.npz")
    nets = {
        "initial weights": make_learner(d, seed).online,
        "pretrained": load_qnet(
            seed_dir(stage_path(cfg, "pretrain", root), seed) / "qnet.pt", d.hidden
        ),
    }
    names = {
        "chunks": f"{d.per_sample_chunks} chunks (the variants)",
        "one_chunk": "1 chunk",
        "lr_x_n": f"one step of {d.batch_agent + d.batch_demo} x lr (first stand-in)",
    }
    rows = []
    torch.set_num_threads(1)
    for b in range(batches):
        rng = np.random.default_rng([seed, 7, b])
        for label, net in nets.items():
            pair = []
            for _ in range(2):
                a, x = agent.sample(d.batch_agent, rng), demos.sample(d.batch_demo, rng)

                def cat(f, a=a, x=x):
                    return torch.from_numpy(np.concatenate([getattr(a, f), getattr(x, f)]))

                y = td_targets(cat("reward"), max_q(net, cat("next_obs")), cat("terminal"), d.gamma)
                pair.append((cat("obs"), cat("action"), y))
            (wo, wa, wy), (o, a_, y) = pair
            shuffle = torch.from_numpy(rng.permutation(len(y)))
            for order, idx in (("shuffled", shuffle), ("agent rows, then demonstrations", None)):
                o2, a2, y2 = (o, a_, y) if idx is None else (o[idx], a_[idx], y[idx])
                got = stand_in_fidelity(
                    net,
                    o2,
                    a2,
                    y2,
                    d.learning_rate,
                    d.per_sample_chunks,
                    d.rmsprop_alpha,
                    d.rmsprop_eps,
                    warm=(wo, wa, wy),
                )
                for key, r in got.items():
                    rows.append(
                        {
                            "network": label,
                            "loop order": order,
                            "stand-in": names[key],
                            "minibatch": b,
                            **r,
                        }
                    )
    return pd.DataFrame(rows)


@register_stage(
    "stand-in",
    ("env", "demos", "dqn"),
    ("demos", "pretrain"),
    "the per-sample stand-in against a loop of one RMSProp step per sample",
)
def run_stand_in(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """:func:`stand_in_fidelity_rows` on the preset's shipped data, as ``fidelity.npz``."""
    job = StageRun(cfg, "stand-in", root)
    require_current(cfg, "pretrain", root)
    rows = stand_in_fidelity_rows(cfg, root)
    artifacts.save_records(job.out / "fidelity.npz", rows)
    return job.finish(
        seeds=[cfg.dqn.seeds[0]],
        episodes={"minibatches": FIDELITY_BATCHES, "rows": len(rows)},
    )


def load_fidelity(cfg: Config, root: Path | None = None) -> pd.DataFrame:
    """The stage's ``fidelity.npz`` (refused unless the stage is current)."""
    return artifacts.load_records(require_current(cfg, "stand-in", root) / "fidelity.npz")
