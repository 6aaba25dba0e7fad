"""Chapter 6 (offline and online updates): the method schematic of the onboard updates (the
paper's Figure 3), the terminal states (Figures 5-7), the sample trajectory (Figures 8-10),
the tables of the protocol, the landings, the fuel claim and the trajectory, and the
sentence on how much the online updates change."""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from matplotlib.ticker import MaxNLocator

from lander import artifacts, paper
from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    AGENT_COLORS,
    AGENT_LABELS,
    AXIS_COLORS,
    SCHEMATIC_NOTE,
    agents_in,
    rows_of_agent,
    stamp,
    symmetric_limit,
    target_along,
)
from lander.book.kit.schematic_base import FlowBox, arrow, schematic_canvas
from lander.config import Config, EnvConfig
from lander.pipeline.stages import load_pareto, require_current

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


def _terminal_planar(
    df: pd.DataFrame,
    cols: tuple[str, str],
    norm_col: str,
    limit: float,
    what: str,
    unit: str,
    scale_note: str,
    agents: Sequence[str] | None,
) -> Figure:
    names = agents_in(df, agents)
    fig, axes = plt.subplots(1, len(names), figsize=(3.9 * len(names), 4.3), squeeze=False)
    have = all(c in df.columns for c in cols)
    if have:
        lim = symmetric_limit(
            [rows_of_agent(df, a)[c].to_numpy(dtype=float) for a in names for c in cols],
            2.0 * limit,
        )
    norm_values = df[norm_col].to_numpy(dtype=float) if norm_col in df else np.zeros(0)
    norm_bins = np.histogram_bin_edges(np.append(norm_values, [0.0, 2.0 * limit]), bins=30)
    for ax, agent in zip(axes[0], names, strict=True):
        rows = rows_of_agent(df, agent)
        color = AGENT_COLORS.get(agent, "C3")
        title = f"{AGENT_LABELS.get(agent, agent)} ({len(rows)} episodes)"
        if have:
            ax.scatter(rows[cols[0]], rows[cols[1]], s=9, color=color, alpha=0.6, lw=0)
            ax.add_patch(Circle((0, 0), limit, fill=False, ec="crimson", ls="--", lw=1.0))
            ax.axhline(0, color="0.7", lw=0.6)
            ax.axvline(0, color="0.7", lw=0.6)
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_aspect("equal")
            ax.set_xlabel(f"terminal i-{what} ({unit})")
            ax.set_ylabel(f"terminal j-{what} ({unit})")
        else:
            vals = rows[norm_col].to_numpy(dtype=float)
            ax.hist(vals, bins=norm_bins, color=color, alpha=0.8)
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.axvline(limit, color="crimson", ls="--", lw=1.0)
            ax.set_xlabel(f"norm of terminal ij-{what} ({unit})")
            ax.set_ylabel("episodes")
            title += "\n(i, j components not recorded: norm shown)"
        ax.set_title(title, fontsize=9.5)
    axes[0, 0].plot([], [], color="crimson", ls="--", label=f"eq 18 limit {limit:g} {unit}")
    axes[0, 0].legend(fontsize=7.5, loc="upper left")
    return stamp(fig, scale_note)


def terminal_positions(
    df: pd.DataFrame,
    *,
    scale_note: str,
    agents: Sequence[str] | None = None,
    x_lim: float = 5.0,
) -> Figure:
    """Figure 5: terminal i/j positions of each agent, one panel per agent.

    ``df`` holds one row per episode with an ``agent`` column (``evaluate/episodes.npz``).
    With columns ``x_i`` and ``x_j`` (terminal position, m) the panels are scatter plots
    with the eq 18 landing radius ``x_lim``; without them, histograms of ``ij_position``.
    """
    return _terminal_planar(
        df, ("x_i", "x_j"), "ij_position", x_lim, "position", "m", scale_note, agents
    )


def terminal_velocities(
    df: pd.DataFrame,
    *,
    scale_note: str,
    agents: Sequence[str] | None = None,
    v_lim: float = 2.0,
) -> Figure:
    """Figure 6: terminal i/j velocities of each agent, one panel per agent.

    As :func:`terminal_positions`, with columns ``v_i`` and ``v_j`` (m/s) or, without them,
    histograms of ``ij_velocity``; the circle is the eq 18 speed limit ``v_lim``.
    """
    return _terminal_planar(
        df, ("v_i", "v_j"), "ij_velocity", v_lim, "velocity", "m/s", scale_note, agents
    )


def terminal_k_velocity(
    df: pd.DataFrame,
    *,
    scale_note: str,
    agents: Sequence[str] | None = None,
    v_lim: float = 2.0,
) -> Figure:
    """Figure 7: histograms of the terminal k-velocity (signed, m/s) of each agent.

    Dashed lines at -``v_lim`` (the paper: "the majority ... less than 2 m/s") and at
    -3 m/s (its "more than 3 m/s" outliers); shared bins across agents.
    """
    names = agents_in(df, agents)
    fig, axes = plt.subplots(
        1, len(names), figsize=(3.9 * len(names), 3.8), squeeze=False, sharey=True
    )
    all_v = df["k_velocity"].to_numpy(dtype=float)
    lo = min(float(np.nanmin(all_v)) if all_v.size else -4.0, -4.0)
    hi = max(float(np.nanmax(all_v)) if all_v.size else 0.5, 0.5)
    bins = np.linspace(lo, hi, 41)
    for ax, agent in zip(axes[0], names, strict=True):
        rows = rows_of_agent(df, agent)
        vk = rows["k_velocity"].to_numpy(dtype=float)
        ax.hist(vk, bins=bins, color=AGENT_COLORS.get(agent, "C3"), alpha=0.85)
        ax.axvline(-v_lim, color="crimson", ls="--", lw=1.0)
        ax.axvline(-3.0, color="0.35", ls=":", lw=1.0)
        share = float(np.mean(np.abs(vk) < v_lim)) if vk.size else float("nan")
        ax.set_title(
            f"{AGENT_LABELS.get(agent, agent)}: {100 * share:.0f}% with $|v_k|$ < {v_lim:g} m/s",
            fontsize=9.5,
        )
        ax.set_xlabel("terminal k-velocity (m/s)")
    axes[0, 0].set_ylabel("episodes")
    axes[0, 0].plot([], [], color="crimson", ls="--", label=f"-{v_lim:g} m/s")
    axes[0, 0].plot([], [], color="0.35", ls=":", label="-3 m/s")
    axes[0, 0].legend(fontsize=7.5, loc="upper left")
    return stamp(fig, scale_note)


def trajectory_positions(t: np.ndarray, states: np.ndarray, *, scale_note: str) -> Figure:
    """Figure 8: positions x_i, x_j, x_k (m) against time (s), and the ground track.

    ``t`` (n,) and ``states`` (n, 7) as in ``trajectory/trajectory.npz``.
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(states, dtype=float)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.2), width_ratios=(1.6, 1.0))
    for c, name in enumerate("ijk"):
        ax.plot(t, s[:, c], color=AXIS_COLORS[c], label=f"$x_{name}$")
    ax.axhline(0, color="0.6", lw=0.7)
    ax.set(xlabel="time (s)", ylabel="position (m)", title="positions over the trajectory")
    ax.legend(fontsize=8)
    end = s[-1]
    ax.text(
        0.98,
        0.97,
        f"end: x = ({end[0]:.2f}, {end[1]:.2f}, {end[2]:.2f}) m",
        transform=ax.transAxes,
        ha="right",
        va="top",
        fontsize=7.5,
    )
    ax2.plot(s[:, 0], s[:, 1], color="0.25")
    ax2.plot(s[0, 0], s[0, 1], "o", color="C0", label="start")
    ax2.plot(s[-1, 0], s[-1, 1], "s", color="C3", label="end")
    ax2.plot([0], [0], marker="*", ms=11, color="crimson", ls="none", label="site")
    ax2.set(xlabel="$x_i$ (m)", ylabel="$x_j$ (m)", title="ground track")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.legend(fontsize=7.5)
    return stamp(fig, scale_note)


def trajectory_velocities(
    t: np.ndarray,
    states: np.ndarray,
    *,
    scale_note: str,
    env_cfg: EnvConfig | None = None,
) -> Figure:
    """Figure 9: velocities v_i, v_j, v_k (m/s) against time (s).

    With ``env_cfg`` the eq 19-24 target velocity along the trajectory is drawn dashed in
    the same colours, which shows the policy following it.
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(states, dtype=float)
    fig, ax = plt.subplots(figsize=(9.0, 4.2))
    target = target_along(s, env_cfg) if env_cfg is not None else None
    for c, name in enumerate("ijk"):
        ax.plot(t, s[:, 3 + c], color=AXIS_COLORS[c], label=f"$v_{name}$")
        if target is not None:
            ax.plot(t, target[:, c], color=AXIS_COLORS[c], ls="--", lw=0.9)
    if target is not None:
        ax.plot([], [], color="0.3", ls="--", lw=0.9, label="target (eq 19)")
    ax.axhline(0, color="0.6", lw=0.7)
    end = s[-1]
    ax.text(
        0.98,
        0.04,
        f"end: v = ({end[3]:.2f}, {end[4]:.2f}, {end[5]:.2f}) m/s",
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        fontsize=7.5,
    )
    ax.set(xlabel="time (s)", ylabel="velocity (m/s)", title="velocities over the trajectory")
    ax.legend(fontsize=8, ncols=2)
    return stamp(fig, scale_note)


def trajectory_thrusts(
    t: np.ndarray,
    thrusts: np.ndarray,
    *,
    scale_note: str,
    env_cfg: EnvConfig | None = None,
) -> Figure:
    """Figure 10: thrusts F_i, F_j, F_k (kN) held over each 0.2 s step, one panel each.

    ``thrusts`` (n - 1, 3) in N for the steps starting at ``t[:-1]``. With ``env_cfg`` the
    discrete thrust levels are drawn as faint grid lines.
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(thrusts, dtype=float) / 1000.0
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 6.0), sharex=True)
    edges = np.append(t[: len(f)], t[len(f)] if len(t) > len(f) else t[-1])
    for c, (ax, name) in enumerate(zip(axes, "ijk", strict=True)):
        if env_cfg is not None:
            fm = env_cfg.thrust_max[c] / 1000.0
            lo = 0.0 if c == 2 else -fm
            for level in np.linspace(lo, fm, env_cfg.thrust_levels[c]):
                ax.axhline(level, color="0.85", lw=0.7, zorder=0)
        ax.stairs(f[:, c], edges, color=AXIS_COLORS[c], lw=1.0, baseline=None)
        ax.set_ylabel(f"$F_{name}$ (kN)")
    axes[0].set_title("thrusts over the trajectory (one discrete action per 0.2 s)")
    axes[-1].set_xlabel("time (s)")
    return stamp(fig, scale_note)


def trajectory_table(cfg: Config) -> pd.DataFrame:
    """The sample trajectory's terminal state and fuel beside the paper's (section 4.3)."""
    d = require_current(cfg, "trajectory")
    states = artifacts.load_npz(d / "trajectory.npz")["states"]
    end = states[-1]
    keys = {
        "x_i (m)": ("sec4_3.sample.x_final_i", end[0]),
        "x_j (m)": ("sec4_3.sample.x_final_j", end[1]),
        "x_k (m)": ("sec4_3.sample.x_final_k", end[2]),
        "v_i (m/s)": ("sec4_3.sample.v_final_i", end[3]),
        "v_j (m/s)": ("sec4_3.sample.v_final_j", end[4]),
        "v_k (m/s)": ("sec4_3.sample.v_final_k", end[5]),
        "fuel (kg)": ("sec4_3.sample.fuel_used", states[0, 6] - end[6]),
    }
    table = pd.DataFrame(
        {
            "ours": [float(v) for _, v in keys.values()],
            "paper": [paper.SCALARS[k].value for k, _ in keys.values()],
        },
        index=list(keys),
    )
    table.loc["distance from the site (m)"] = [
        float(np.linalg.norm(end[:3])),
        paper.sample_trajectory_terminal_distance(),
    ]
    table["difference"] = table["ours"] - table["paper"]
    return table


def protocol_table(cfg: Config) -> pd.DataFrame:
    """The protocol of section 4.3: the agent, A seed and pair selected in chapters 4-5
    and the number of offline and evaluation episodes, ours beside the paper's."""
    from lander.pipeline.stages import load_records, load_selection

    sel, par = load_selection(cfg), load_pareto(cfg)["selected"]
    offline = load_records(cfg, "offline")
    rows = {
        "pretrained agent (seed)": (sel["best_agent"], "best of 32"),
        "A seed": (sel["best_init_seed"], "best of 32"),
        "(minibatch, steps per update)": (
            f"({par['minibatch']}, {par['steps_per_update']})",
            "(80, 4)",
        ),
        "offline episodes": (len(offline), 500),
        "offline updates": (int(offline["updates"].sum()), "not stated"),
        "evaluation episodes per agent": (cfg.evaluate.eval_episodes, 500),
    }
    out = pd.DataFrame(rows, index=["ours", "paper"]).T
    out.index.name = "protocol"
    return out


def landing_table(groups: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """How often each agent lands by eq 18's limits and meets each limit alone (share of
    its evaluation episodes, %)."""
    out = pd.DataFrame(
        {
            "episodes": [len(g) for g in groups.values()],
            "landed (eq 18), %": [100 * g["landed"].mean() for g in groups.values()],
            "ij-position < 5 m, %": [100 * (g["ij_position"] < 5).mean() for g in groups.values()],
            "|k-velocity| < 2 m/s, %": [
                100 * (g["k_velocity"].abs() < 2).mean() for g in groups.values()
            ],
        },
        index=pd.Index(list(groups), name="agent"),
    )
    return out


def fuel_claim_table(groups: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Section 4.3's fuel claim: the pretrained agent's median fuel minus the
    online-updated agent's, ours beside Table 5's medians and the paper's text."""
    t5 = paper.table5()
    fuel = {label: g["fuel_used"].median() for label, g in groups.items()}
    return pd.DataFrame(
        {
            "ours": [fuel["Pretrained"] - fuel["Online updated"]],
            "paper (Table 5)": [
                t5.loc["Pretrained", ("fuel_used", "median")]
                - t5.loc["Online updated", ("fuel_used", "median")]
            ],
            "paper (text)": [paper.SCALARS["sec4_3.fuel_difference_pretrained_vs_online"].value],
        },
        index=pd.Index(["median fuel, pretrained minus online updated (kg)"], name="claim"),
    )


def schematic_onboard(
    scale_note: str = SCHEMATIC_NOTE, *, minibatch: int = 80, steps_per_update: int = 4
) -> Figure:
    """Figure 3: the onboard agent with online EQLM updates (eqs 10-14).

    Section 2.4: every n_step environment steps the agent's last n_step experiences and
    (k - n_step) / 2 samples from each of the demonstration and random-action memories
    form H_IC and T_IC (eqs 10-11); eqs 12-14 give new output weights beta and A-dagger.
    ``minibatch`` (k) and ``steps_per_update`` (n_step) label the boxes: the run's selected
    pair (the paper's is (80, 4)).
    """
    k, n = int(minibatch), int(steps_per_update)
    each = (k - n) // 2
    fig, ax = schematic_canvas(11.5, 6.0, "Onboard agent with online EQLM updates")
    ax.add_patch(
        Rectangle((3.0, -0.35), 10.9, 7.1, fc="none", ec="0.35", lw=1.2, ls="--", zorder=0)
    )
    ax.text(3.15, 6.45, "Onboard computer (the paper: Jetson Nano 2 GB)", fontsize=8, color="0.3")
    env = FlowBox(ax, 0.2, 2.3, 2.4, 1.8, "Spacecraft in\nthe environment\n(disturbed)", "env")
    qnet = FlowBox(
        ax,
        3.4,
        4.5,
        3.0,
        1.6,
        "Q-network: frozen hidden\nlayers + output weights $\\beta$\ngreedy action",
        "agent",
    )
    update = FlowBox(
        ax,
        10.2,
        4.5,
        3.5,
        1.7,
        "EQLM update (eqs 12-14)\n$\\beta_{t+1} = K_t\\beta_t + K_t A_t^\\dagger H_{IC}^T T_{IC}$\n"
        "$A^\\dagger_{t+1} = K_t A^\\dagger_t$ (carried)",
        "compute",
    )
    batch = FlowBox(
        ax,
        6.6,
        2.3,
        3.0,
        1.6,
        f"Minibatch $k$ = {k}:\n$n_{{step}}$ observed\n+ $(k - n_{{step}})/2$ from each memory",
        "compute",
    )
    hmats = FlowBox(ax, 10.2, 2.3, 3.5, 1.4, "$H_{IC}$, $T_{IC}$\n(eqs 10-11)", "matrix")
    recent = FlowBox(
        ax, 3.4, 0.0, 2.8, 1.4, f"Observed experiences\n(last $n_{{step}}$ = {n})", "memory"
    )
    demo = FlowBox(ax, 6.6, 0.0, 1.45, 1.4, "Demonstration\nmemory", "memory")
    rand = FlowBox(ax, 8.15, 0.0, 1.45, 1.4, "Random-action\nmemory", "memory")
    arrow(ax, qnet.left(0.6), env.top(0.6), "thrust action $a$\nevery 0.2 s", rad=0.3)
    arrow(ax, env.right(0.7), qnet.bottom(0.15), "state $s$", offset=(-0.1, 0.0))
    arrow(ax, env.bottom(0.6), recent.left(0.5), "$(s, a, r, s')$", rad=0.3, offset=(-0.3, -0.25))
    arrow(ax, recent.top(0.8), batch.left(0.3), "$n_{step}$", offset=(-0.1, 0.2))
    arrow(ax, demo.top(), batch.bottom(0.25), str(each), offset=(0.2, 0.0))
    arrow(ax, rand.top(), batch.bottom(0.75), str(each), offset=(0.2, 0.0))
    arrow(ax, batch.right(0.6), hmats.left())
    arrow(ax, hmats.top(), update.bottom())
    arrow(ax, update.left(), qnet.right(), "new $\\beta$ every $n_{step}$ steps", offset=(0, 0.25))
    return stamp(fig, scale_note)


def online_effect_text(effect: dict[str, Any]) -> str:
    """The measurement in sentences, for chapter 6."""
    n, same = effect["n"], effect["identical"]
    text = (
        "The online-updated agent starts every evaluation episode from the offline-updated "
        f"agent's weights and updates them as it flies. It flies {same} of the {n} episodes "
        "exactly as the offline-updated agent does (the same reward, length and terminal "
        "state to the last bit)" + (": in those its updates changed nothing." if same else ".")
    )
    m = effect["moved"]
    if m["ij_position"] is not None:
        text += (
            f" In the other {n - same} the median change is {m['ij_position']:.2f} m of "
            f"terminal ij-position, {m['k_velocity']:.2f} m/s of k-velocity and "
            f"{m['fuel_used']:.1f} kg of fuel."
        )
    a0, a1 = effect["A_init"], effect["A_after"]
    if a0:
        text += (
            f" The online updates continue from the offline ones: over the "
            f"{effect['offline_episodes']} offline episodes $\\|A^\\dagger\\|_F$ went from "
            f"{a0:.3g} at its initialisation ({effect['A_init_label']}) to {a1:.3g}"
        )
        if a1 < a0:
            ratio = f"{a0 / a1:,.0f}" if a0 / a1 >= 10 else f"{a0 / a1:.2f}"
            text += (
                f", {ratio} times smaller. Each change of $\\beta$ by eqs 12-14 is "
                r"$A_{t+1}^\dagger \mathbf{H}_{IC}^T (\mathbf{T}_{IC} - \mathbf{H}_{IC} \beta_t)$, "
                r"in proportion to $A^\dagger$"
                + (
                    ": the small matrix the offline updates leave agrees with how few flights "
                    "the online ones change"
                    if 2 * same > n
                    else ""
                )
            )
        text += (
            " ({doc}`chapter 7 <07_init_study>` derives the updates in closed form and follows "
            r"$\|A^\dagger\|_F$ over them)."
        )
    return text
