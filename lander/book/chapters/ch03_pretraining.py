"""Chapter 3 (pretraining): the method schematic of pretraining (the paper's Figure 1), the
learning curves (Figure 4) at one and at both training lengths, and the tables of Table 2,
the pretrained seeds, the best reward, the endings and the long run's grades."""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from lander import paper
from lander.analysis.metrics import moving_average
from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    SCHEMATIC_NOTE,
    stamp,
)
from lander.book.kit.layout import Code
from lander.book.kit.schematic_base import FlowBox, arrow, schematic_canvas
from lander.config import Config

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


def learning_curve(
    logs_by_seed: Mapping[int, Mapping[str, np.ndarray]],
    best_seed: int,
    window: int = 200,
    *,
    scale_note: str,
    paper_last100: float | None = None,
) -> Figure:
    """Figure 4: moving average of the cumulative episode reward during pretraining.

    Args:
        logs_by_seed: seed to its pretraining log (``reward``; optionally ``landed`` and
            ``epsilon``, one value per episode), as :func:`lander.pipeline.stages.
            load_pretrain_logs` returns.
        best_seed: the seed drawn bold; the others are drawn faint.
        window: moving-average window in episodes (the paper's is 200).
        paper_last100: the paper's mean reward over the last 100 episodes (-28.5), drawn as
            a dashed reference line.

    The lower panel shows the best seed's landing rate (same moving average) and its
    exploration rate epsilon.
    """
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9.0, 6.2), sharex=True, height_ratios=(2.2, 1.0))
    for seed, log in sorted(logs_by_seed.items()):
        if seed == best_seed:
            continue
        r = np.asarray(log["reward"], dtype=float)
        ax.plot(np.arange(1, r.size + 1), moving_average(r, window), color="0.6", lw=0.8)
    if len(logs_by_seed) > 1:
        ax.plot([], [], color="0.6", lw=0.8, label="other seeds")
    best = logs_by_seed[best_seed]
    r = np.asarray(best["reward"], dtype=float)
    ep = np.arange(1, r.size + 1)
    ax.plot(ep, r, ".", ms=1.5, color="C0", alpha=0.25, label=f"seed {best_seed}: each episode")
    ax.plot(ep, moving_average(r, window), color="C0", lw=2.0, label=f"seed {best_seed}: average")
    if paper_last100 is not None:
        ax.axhline(paper_last100, color="crimson", ls="--", lw=1.1)
        ax.text(
            ep[-1],
            paper_last100,
            f"paper: last-100 mean {paper_last100:g}",
            color="crimson",
            fontsize=7.5,
            ha="right",
            va="bottom",
        )
    ax.set_ylabel("cumulative reward")
    ax.set_title(f"Pretraining: {window}-episode moving average of the episode reward")
    ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax2.xaxis.set_major_locator(MaxNLocator(integer=True))
    if "landed" in best:
        landed = np.asarray(best["landed"], dtype=float)
        ax2.plot(ep, moving_average(landed, window), color="C2", label="landing rate (eq 18)")
    if "epsilon" in best:
        ax2.plot(
            ep, np.asarray(best["epsilon"], dtype=float), color="0.3", ls="--", label="epsilon"
        )
    ax2.set_ylim(-0.03, 1.03)
    ax2.set_xlabel("episode")
    ax2.set_ylabel(f"seed {best_seed}")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return stamp(fig, scale_note)


def learning_curve_lengths(
    short_logs: Mapping[int, Mapping[str, np.ndarray]],
    long_logs: Mapping[int, Mapping[str, np.ndarray]],
    window: int = 200,
    *,
    scale_note: str,
    paper_last100: float | None = None,
) -> Figure:
    """Figure 4 at the paper's length: the moving-average reward of the long seeds beside
    the preset's shorter seeds, on the episode axis (top) and on the fraction of each run's
    training (bottom, where the exploration schedules line up). A long seed still running
    is drawn dashed up to its checkpoint."""
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9.0, 7.0))
    for group, logs, color in (("short", short_logs, "0.55"), ("long", long_logs, "C0")):
        for i, (seed, log) in enumerate(sorted(logs.items())):
            r = np.asarray(log["reward"], dtype=float)
            if r.size == 0:
                continue
            ma = moving_average(r, window)
            ep = np.arange(1, r.size + 1)
            total = float(log.get("planned_episodes", r.size))
            style = "--" if log.get("partial", False) else "-"
            c = color if group == "short" else f"C{i}"
            label = f"seed {seed} ({r.size:,} of {int(total):,} episodes)"
            ax.plot(ep, ma, style, color=c, lw=1.0 if group == "short" else 1.6, label=label)
            ax2.plot(ep / total, ma, style, color=c, lw=1.0 if group == "short" else 1.6)
    for a in (ax, ax2):
        if paper_last100 is not None:
            a.axhline(paper_last100, color="crimson", ls=":", lw=1.1)
        a.set_ylabel(f"reward, {window}-episode average")
    ax.set_xlabel("episode")
    ax2.set_xlabel("fraction of the run's training episodes")
    ax.set_title("Pretraining at two lengths", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    return stamp(fig, scale_note)


#: Table 2's parameters: the reader's name (the paper's symbol, what it is) and the
#: dqn config field that sets it.
TABLE2_ROWS = {
    "hidden_units": ("hidden units per layer", "hidden"),
    "learning_rate": ("learning rate (RMSProp)", "learning_rate"),
    "epsilon_0": ("ε_0 (initial exploration rate)", "epsilon_start"),
    "n_epsilon": ("n_ε (episodes over which ε decays)", "epsilon_episodes"),
    "gamma": ("γ (discount factor)", "gamma"),
    "k": ("k (agent transitions per minibatch)", "batch_agent"),
    "k_demo": ("k_demo (demonstrations per minibatch)", "batch_demo"),
    "n_T": ("n_T (updates between target-network copies)", "target_sync"),
}


def _difference(paper_value: object, ours: object) -> object:
    if paper_value == ours:
        return "same"
    if np.isscalar(ours) and np.isscalar(paper_value):
        return ours - paper_value
    return "differs"


def table2_table(cfg: Config) -> pd.DataFrame:
    """Table 2: the DQN hyperparameters of the paper beside this preset's dqn section,
    each named in words with the paper's symbol and its config key, and the number and
    length of the pretraining runs."""
    dq = cfg.dqn
    t2 = paper.table2()
    rows = []
    for key, (label, field) in TABLE2_ROWS.items():
        ours = getattr(dq, field)
        rows.append((label, t2.loc[key, "value"], ours, Code(f"dqn.{field}")))
    rows += [
        (
            "episodes per pretraining run",
            paper.SCALARS["sec3_2.pretraining_episodes"].value,
            dq.episodes,
            Code("dqn.episodes"),
        ),
        ("pretraining runs (seeds)", 32, len(dq.seeds), Code("dqn.seeds")),
    ]
    out = pd.DataFrame(
        [
            {
                "parameter": label,
                "paper": p,
                "ours": o,
                "difference": _difference(p, o),
                "config key": k,
            }
            for label, p, o, k in rows
        ]
    ).set_index("parameter")
    return out.astype({"paper": object, "ours": object})


def best_pretrained_seed(cfg: Config, logs: dict) -> tuple[int, str]:
    """The seed Figure 4 shows and why: the EQLM selection's best agent (chapter 4) when
    that stage is current, otherwise the seed with the highest mean reward over its last
    100 episodes."""
    from lander.pipeline.stages import load_selection, stage_status

    if stage_status(cfg, "select")["current"]:
        return int(load_selection(cfg)["best_agent"]), "chosen by the EQLM selection of chapter 4"
    best = max(logs, key=lambda s: (np.mean(logs[s]["reward"][-100:]), -s))
    return int(best), "highest last-100 mean reward; the EQLM selection has not run yet"


def pretrain_seeds_table(logs: dict) -> pd.DataFrame:
    """Every pretraining seed at the end of its run (from its per-episode log)."""
    from lander.analysis.metrics import moving_average

    out = pd.DataFrame(
        {
            s: {
                "episodes": len(log["reward"]),
                "last-100 mean reward": np.mean(log["reward"][-100:]),
                "last-100 landing rate": np.mean(log["landed"][-100:]),
                "last-100 median fuel (kg)": np.median(log["fuel_used"][-100:]),
                "best-100 mean reward": np.max(moving_average(log["reward"], 100)),
                "final epsilon": log["epsilon"][-1],
                "gradient updates": int(log["updates"][-1]),
            }
            for s, log in logs.items()
        }
    ).T
    out.index.name = "seed"
    return out.astype({"episodes": int, "gradient updates": int})


def best_reward_table(cfg: Config, logs: dict, best_seed: int) -> pd.DataFrame:
    """Section 4.1: the best agent's mean reward over its last 100 pretraining episodes
    beside the paper's -28.5."""
    target = paper.SCALARS["sec4_1.best_pretrained_last100_mean_reward"].value
    ours = float(np.mean(logs[best_seed]["reward"][-100:]))
    return pd.DataFrame(
        {"ours": [ours], "paper": [target], "difference": [ours - target]},
        index=pd.Index([f"last-100 mean reward, best agent (seed {best_seed})"], name="claim"),
    )


def endings_table(logs: dict) -> pd.DataFrame:
    """How the last 100 episodes of each seed ended (touchdown includes crashes), and how
    many landed within eq 18's limits."""
    from lander.sim.env import END_REASONS

    out = (
        pd.DataFrame(
            {
                s: pd.Series([END_REASONS[int(i)] for i in log["end_reason"][-100:]]).value_counts()
                for s, log in logs.items()
            }
        )
        .T.fillna(0)
        .astype(int)
    )
    out.columns = [str(c).replace("_", " ") for c in out.columns]
    out["landed (eq 18)"] = [int(np.sum(log["landed"][-100:])) for log in logs.values()]
    out.index.name = "seed"
    return out


def long_pretrain_grades(cfg: Config) -> pd.DataFrame:
    """Section 4.1's -28.5 graded against each finished long seed
    (:func:`lander.book.report.report.long_pretrain_claims`), one row per seed; empty when none
    has finished."""
    from lander.book.report.report import long_pretrain_claims

    graded = long_pretrain_claims(cfg)
    if not len(graded):
        return graded
    out = graded[["seed", "ours", "paper", "ci_low", "ci_high", "verdict"]].rename(
        columns={
            "ours": "ours (last-100 mean)",
            "ci_low": "our 95 % interval, low",
            "ci_high": "our 95 % interval, high",
        }
    )
    return out.set_index("seed")


def schematic_pretraining(scale_note: str = SCHEMATIC_NOTE) -> Figure:
    """Figure 1: pretraining the Q-network with DQN and optimal-control demonstrations.

    Section 2.2: demonstrations derived by optimisation are stored in a separate
    demonstration replay memory; minibatches drawn from it and from the agent's own replay
    memory update the Q-network by gradient descent on the TD error of eqs 1-2, with a
    target network; the output is a pretrained Q-network.
    """
    fig, ax = schematic_canvas(11.5, 6.0, "Offline pretraining with optimal-control demonstrations")
    ocp = FlowBox(
        ax,
        0.3,
        5.0,
        2.9,
        1.5,
        "Optimal control problems\n(nominal dynamics,\nTable 1 initial states)",
        "compute",
    )
    demo = FlowBox(ax, 4.0, 5.0, 2.7, 1.5, "Demonstration\nreplay memory", "memory")
    env = FlowBox(
        ax, 0.3, 0.9, 2.9, 1.6, "Environment\nMars descent, eqs 15-26\n(random $F_{env}$)", "env"
    )
    mem = FlowBox(ax, 4.0, 0.9, 2.7, 1.6, "Agent's replay\nmemory", "memory")
    batch = FlowBox(
        ax, 7.5, 5.0, 3.0, 1.5, "Minibatch\n$k$ = 100 agent\n+ $k_{demo}$ = 100 demos", "compute"
    )
    grad = FlowBox(
        ax,
        7.5,
        2.95,
        3.0,
        1.4,
        "TD targets (eq 1), error (eq 2)\nRMSProp step on $\\theta$",
        "compute",
    )
    qnet = FlowBox(
        ax, 7.5, 0.9, 3.0, 1.6, "Agent: Q-network $Q_\\theta$\n(300, 200, 300) tanh", "agent"
    )
    target = FlowBox(
        ax, 11.2, 3.6, 2.5, 1.4, "Target network $\\theta^T$\ncopied every\n$n_T$ = 65", "agent"
    )
    out = FlowBox(ax, 11.2, 0.9, 2.5, 1.6, "Pretrained\nQ-network\n(output)", "output")

    arrow(ax, ocp.right(), demo.left(), "tracked with\ndiscrete actions", offset=(0, 0.45))
    arrow(ax, demo.right(), batch.left(), "$k_{demo}$", offset=(0, 0.22))
    arrow(ax, mem.top(0.8), batch.left(0.25), "$k$", offset=(-0.25, 0.0))
    arrow(ax, batch.bottom(), grad.top())
    arrow(ax, grad.bottom(), qnet.top(), "update $\\theta$", offset=(0.55, 0.0))
    arrow(ax, qnet.top(0.9), target.bottom(0.2), "copy", offset=(0.3, -0.1))
    arrow(ax, target.left(0.3), grad.right(0.7), "$\\max_a Q_{\\theta^T}$", offset=(0, 0.3))
    arrow(ax, env.right(0.5), mem.left(0.5), "$(s, a, r, s')$", offset=(0, 0.22))
    arrow(
        ax,
        qnet.bottom(0.3),
        env.bottom(0.7),
        "action $a$ ($\\epsilon$-greedy, 147)",
        rad=-0.28,
        offset=(0, -0.85),
    )
    arrow(ax, env.top(0.75), qnet.left(0.8), "state $s$, reward $r$", rad=-0.35, offset=(0, 0.6))
    arrow(ax, qnet.right(), out.left(), "after all\nepisodes", offset=(0.0, 0.35))
    return stamp(fig, scale_note)
