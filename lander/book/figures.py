"""The figures of the book: one function per figure, each returning a matplotlib Figure.

Every function takes data (arrays, DataFrames, dicts of per-seed logs, rollouts) plus the
``scale_note`` of the configuration that produced them, and writes that note on the figure
itself, in small grey text in the bottom-left corner, so that a figure copied out of the
book still says at what scale it was made. Nothing here trains, updates or selects: the
numbers come from :mod:`lander.pipeline.stages` artifacts; the only equations evaluated here
are those of :mod:`lander.sim.dynamics` (the target velocity of eqs 19-24), to draw them.

Figures 1-3 of the paper are method schematics; :func:`schematic_pretraining`,
:func:`schematic_initialisation` and :func:`schematic_onboard` redraw them as box-and-arrow
diagrams from the text of its section 2.

Figures are made with ``plt.subplots`` / ``plt.figure`` and never shown: the Agg backend
(or a notebook's inline backend) renders them. In a notebook, :func:`show` displays a
figure with its caption and closes it; elsewhere :func:`save_figure` writes a PNG.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import MaxNLocator

from lander.analysis.metrics import moving_average
from lander.book.figure_base import (  # noqa: F401
    _AGENT_COLORS,
    _AXIS_COLORS,
    _GREY,
    AGENT_LABELS,
    AGENTS,
    COLUMN_PX,
    DISPLAY_DPI,
    MIN_TEXT_PX,
    SCALE_NOTE_GID,
    SCHEMATIC_NOTE,
    _agent_rows,
    _agents_in,
    _get,
    _legible,
    _stamp,
    _symmetric_limit,
    _target_along,
    artifact_label,
    caption,
    min_font_pt,
    save_figure,
    show,
)
from lander.book.schematics import (  # noqa: F401
    schematic_initialisation,
    schematic_onboard,
    schematic_pretraining,
)
from lander.config import EnvConfig
from lander.sim import dynamics as dyn

__all__ = [
    "AGENTS",
    "AGENT_LABELS",
    "SCALE_NOTE_GID",
    "SCHEMATIC_NOTE",
    "artifact_label",
    "caption",
    "demo_comparison",
    "learning_curve",
    "pareto_scatter",
    "save_figure",
    "schematic_initialisation",
    "schematic_onboard",
    "schematic_pretraining",
    "show",
    "target_velocity_field",
    "terminal_k_velocity",
    "terminal_positions",
    "terminal_velocities",
    "trajectory_positions",
    "trajectory_thrusts",
    "trajectory_velocities",
    "update_time_histogram",
]


# ---------------------------------------------------------------------------------------
# The environment and the demonstrations
# ---------------------------------------------------------------------------------------


def _on_target_velocity(
    env_cfg: EnvConfig, xi: np.ndarray, xj: np.ndarray, xk: np.ndarray, iterations: int = 80
) -> np.ndarray:
    """Velocity (3, ...) of a lander flying exactly at the eq 19 target at each position.

    The target depends on the lander's own velocity through t_go (eq 21), so a field over
    positions needs a velocity; this is the fixed point v = v_targ(x, v), found by damped
    iteration from rest. Its direction is that of eq 19 at any velocity.
    """
    v = [np.zeros_like(xi), np.zeros_like(xi), np.zeros_like(xi)]
    kw = dyn.target_velocity_args(env_cfg)
    for _ in range(iterations):
        vt = dyn.target_velocity((xi, xj, xk), tuple(v), dyn.NUMPY_OPS, **kw)
        v = [0.5 * (a + b) for a, b in zip(v, vt, strict=True)]
    return np.stack(v)


def target_velocity_field(
    env_cfg: EnvConfig,
    trajectory: np.ndarray | None = None,
    *,
    scale_note: str,
    i_range: tuple[float, float] = (-150.0, 1200.0),
    j_range: tuple[float, float] = (-1200.0, 1200.0),
    k_range: tuple[float, float] = (0.0, 2700.0),
    zoom: float = 40.0,
    trajectory_label: str = "demonstration",
) -> Figure:
    """The eq 19-24 target velocity as streamlines in the (i, k) and (j, k) planes.

    Panels: the (i, k) plane at x_j = 0, the (j, k) plane at x_i = 0 and a close-up of the
    last ``zoom`` metres of the (i, k) plane, where the target turns vertical below the
    15 m switch altitude (eqs 22-24). Colour is the target speed for a lander flying at the
    target (see :func:`_on_target_velocity`). ``trajectory`` (n, 7) states in m, m/s, kg
    are overlaid, projected on each plane.
    """
    fig, axes = plt.subplots(1, 3, figsize=(12.5, 4.6), width_ratios=(1.0, 1.25, 0.9))
    planes = (
        ("i", i_range, 0, "$x_j$ = 0"),
        ("j", j_range, 1, "$x_i$ = 0"),
        ("i", (-zoom, zoom), 0, f"$x_j$ = 0, last {zoom:g} m"),
    )
    norm = Normalize(0.0, env_cfg.v0)
    for n, (ax, (axis, hrange, col, where)) in enumerate(zip(axes, planes, strict=True)):
        kr = (0.0, 2.5 * zoom) if n == 2 else k_range
        h = np.linspace(*hrange, 41)
        k = np.linspace(max(kr[0], 0.05), kr[1], 41)
        H, K = np.meshgrid(h, k)
        zeros = np.zeros_like(H)
        pos = (H, zeros, K) if col == 0 else (zeros, H, K)
        v = _on_target_velocity(env_cfg, *pos)
        speed = np.hypot(v[col], v[2])
        ax.streamplot(
            h, k, v[col], v[2], color=speed, cmap="viridis", norm=norm, density=1.1, linewidth=0.9
        )
        ax.axhline(env_cfg.switch_altitude, color="0.4", ls=":", lw=1.0)
        ax.plot([0], [0], marker="*", ms=12, color="crimson", ls="none", label="landing site")
        if trajectory is not None:
            tr = np.asarray(trajectory, dtype=float)
            sel = tr[:, 2] <= kr[1] if n == 2 else slice(None)
            ax.plot(tr[sel, col], tr[sel, 2], color="crimson", lw=1.8, label=trajectory_label)
            if n < 2:
                ax.plot(tr[0, col], tr[0, 2], "o", color="crimson", ms=5)
        ax.set_xlim(*hrange)
        ax.set_ylim(*kr)
        ax.set_xlabel(f"$x_{axis}$ (m)")
        ax.set_ylabel("altitude $x_k$ (m)")
        ax.set_title(f"target velocity, {where}", fontsize=9.5)
    axes[2].text(
        -0.95 * zoom,
        env_cfg.switch_altitude + 1.5,
        f"switch altitude {env_cfg.switch_altitude:g} m",
        fontsize=7,
        color="0.3",
    )
    axes[0].legend(fontsize=7.5, loc="upper left")
    fig.subplots_adjust(left=0.06, right=0.9, bottom=0.2, top=0.92, wspace=0.3)
    cax = fig.add_axes((0.915, 0.2, 0.012, 0.72))
    cbar = fig.colorbar(ScalarMappable(norm=norm, cmap="viridis"), cax=cax)
    cbar.set_label("target speed (m/s)")
    return _stamp(fig, scale_note, layout=False)


def demo_comparison(
    runs: Mapping[str, Sequence[Any]],
    env_cfg: EnvConfig,
    *,
    scale_note: str,
    ic_labels: Sequence[str] | None = None,
) -> Figure:
    """Demonstrations from different objectives (and the velocity tracker) side by side.

    Args:
        runs: method label (e.g. "shaped OCP", "min-fuel OCP", "velocity tracker") to a
            sequence of rollouts, one per initial condition, in the same order for every
            method. A rollout is a :class:`lander.demos.tracking.Rollout` or a mapping with
            ``states`` (n + 1, 7), ``thrusts`` (n, 3) in N, ``total_reward``, ``landed``,
            ``fuel_used`` (kg) and optionally ``reward_terms`` (dict of eq 18 terms).
        env_cfg: environment constants (dt, F_max, target velocity).
        ic_labels: names of the initial conditions (default IC 1, IC 2, ...).

    Top row, first initial condition: altitude, speed error to the eq 19 target and
    normalised control effort against time. Bottom row: the eq 18 episode reward per
    initial condition, its four terms for the first one, and fuel per initial condition
    (hatched bars did not land by the kappa criterion).
    """
    methods = list(runs)
    n_ic = min(len(runs[m]) for m in methods)
    labels = list(ic_labels) if ic_labels is not None else [f"IC {i + 1}" for i in range(n_ic)]
    fmax = np.asarray(env_cfg.thrust_max, dtype=float)
    fig, axes = plt.subplots(2, 3, figsize=(12.5, 7.0))
    for m_i, method in enumerate(methods):
        run = runs[method][0]
        states = np.asarray(_get(run, "states"), dtype=float)
        thrusts = np.asarray(_get(run, "thrusts"), dtype=float)
        t = np.arange(len(states)) * env_cfg.dt
        color = f"C{m_i}"
        axes[0, 0].plot(t, states[:, 2], color=color, label=method)
        err = np.linalg.norm(states[:, 3:6] - _target_along(states, env_cfg), axis=1)
        axes[0, 1].plot(t, err, color=color, label=method)
        effort = np.linalg.norm(thrusts / fmax, axis=1)
        axes[0, 2].step(t[1:], effort, where="pre", color=color, lw=0.7, alpha=0.8, label=method)
    axes[0, 0].set(xlabel="time (s)", ylabel="altitude $x_k$ (m)", title=f"{labels[0]}: altitude")
    axes[0, 1].set(
        xlabel="time (s)",
        ylabel="$\\|v - v_{targ}\\|$ (m/s)",
        title=f"{labels[0]}: error to the eq 19 target",
    )
    axes[0, 2].set(
        xlabel="time (s)",
        ylabel="$\\|F / F_{max}\\|$",
        title=f"{labels[0]}: control effort (eq 18)",
    )
    axes[0, 0].legend(fontsize=7.5)

    width = 0.8 / max(1, len(methods))
    x = np.arange(n_ic)
    for m_i, method in enumerate(methods):
        rolls = list(runs[method])[:n_ic]
        rewards = [float(_get(r, "total_reward", np.nan)) for r in rolls]
        fuels = [float(_get(r, "fuel_used", np.nan)) for r in rolls]
        landed = [bool(_get(r, "landed", False)) for r in rolls]
        hatches = ["" if ok else "//" for ok in landed]
        pos = x + (m_i - (len(methods) - 1) / 2) * width
        for ax, vals in ((axes[1, 0], rewards), (axes[1, 2], fuels)):
            bars = ax.bar(pos, vals, width, color=f"C{m_i}", label=method, edgecolor="0.2")
            for bar, hatch in zip(bars, hatches, strict=True):
                bar.set_hatch(hatch)
        terms = _get(rolls[0], "reward_terms") or {}
        names = ("tracking", "effort", "constant", "landing_bonus")
        tpos = np.arange(len(names)) + (m_i - (len(methods) - 1) / 2) * width
        axes[1, 1].bar(tpos, [float(terms.get(nm, 0.0)) for nm in names], width, color=f"C{m_i}")
    for ax in (axes[1, 0], axes[1, 2]):
        ax.set_xticks(x, labels[:n_ic])
    axes[1, 0].axhline(0.0, color="0.3", lw=0.8)
    axes[1, 0].set(ylabel="episode reward (eq 18)", title="total reward per initial condition")
    axes[1, 1].axhline(0.0, color="0.3", lw=0.8)
    axes[1, 1].set_xticks(np.arange(4), ["tracking", "effort", "constant", "landing"])
    axes[1, 1].set(ylabel="summed over the episode", title=f"{labels[0]}: eq 18 terms")
    axes[1, 2].set(ylabel="fuel used (kg)", title="fuel per initial condition")
    handles, names = axes[1, 2].get_legend_handles_labels()
    handles.append(Patch(fc="white", ec="0.2", hatch="//"))
    names.append("no landing (eq 18)")
    axes[1, 2].legend(handles, names, fontsize=7.5, loc="lower right")
    return _stamp(fig, scale_note)


# ---------------------------------------------------------------------------------------
# Figure 4: the learning curve
# ---------------------------------------------------------------------------------------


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
    return _stamp(fig, scale_note)


# ---------------------------------------------------------------------------------------
# Figures 5-7: terminal states of the three agents
# ---------------------------------------------------------------------------------------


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
    names = _agents_in(df, agents)
    fig, axes = plt.subplots(1, len(names), figsize=(3.9 * len(names), 4.3), squeeze=False)
    have = all(c in df.columns for c in cols)
    if have:
        lim = _symmetric_limit(
            [_agent_rows(df, a)[c].to_numpy(dtype=float) for a in names for c in cols],
            2.0 * limit,
        )
    norm_values = df[norm_col].to_numpy(dtype=float) if norm_col in df else np.zeros(0)
    norm_bins = np.histogram_bin_edges(np.append(norm_values, [0.0, 2.0 * limit]), bins=30)
    for ax, agent in zip(axes[0], names, strict=True):
        rows = _agent_rows(df, agent)
        color = _AGENT_COLORS.get(agent, "C3")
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
    return _stamp(fig, scale_note)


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
    names = _agents_in(df, agents)
    fig, axes = plt.subplots(
        1, len(names), figsize=(3.9 * len(names), 3.8), squeeze=False, sharey=True
    )
    all_v = df["k_velocity"].to_numpy(dtype=float)
    lo = min(float(np.nanmin(all_v)) if all_v.size else -4.0, -4.0)
    hi = max(float(np.nanmax(all_v)) if all_v.size else 0.5, 0.5)
    bins = np.linspace(lo, hi, 41)
    for ax, agent in zip(axes[0], names, strict=True):
        rows = _agent_rows(df, agent)
        vk = rows["k_velocity"].to_numpy(dtype=float)
        ax.hist(vk, bins=bins, color=_AGENT_COLORS.get(agent, "C3"), alpha=0.85)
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
    return _stamp(fig, scale_note)


# ---------------------------------------------------------------------------------------
# Figures 8-10: the sample trajectory
# ---------------------------------------------------------------------------------------


def trajectory_positions(t: np.ndarray, states: np.ndarray, *, scale_note: str) -> Figure:
    """Figure 8: positions x_i, x_j, x_k (m) against time (s), and the ground track.

    ``t`` (n,) and ``states`` (n, 7) as in ``trajectory/trajectory.npz``.
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(states, dtype=float)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.2), width_ratios=(1.6, 1.0))
    for c, name in enumerate("ijk"):
        ax.plot(t, s[:, c], color=_AXIS_COLORS[c], label=f"$x_{name}$")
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
    return _stamp(fig, scale_note)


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
    target = _target_along(s, env_cfg) if env_cfg is not None else None
    for c, name in enumerate("ijk"):
        ax.plot(t, s[:, 3 + c], color=_AXIS_COLORS[c], label=f"$v_{name}$")
        if target is not None:
            ax.plot(t, target[:, c], color=_AXIS_COLORS[c], ls="--", lw=0.9)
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
    return _stamp(fig, scale_note)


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
        ax.stairs(f[:, c], edges, color=_AXIS_COLORS[c], lw=1.0, baseline=None)
        ax.set_ylabel(f"$F_{name}$ (kN)")
    axes[0].set_title("thrusts over the trajectory (one discrete action per 0.2 s)")
    axes[-1].set_xlabel("time (s)")
    return _stamp(fig, scale_note)


# ---------------------------------------------------------------------------------------
# Figure 11: update times
# ---------------------------------------------------------------------------------------


def update_time_histogram(
    total_s: np.ndarray,
    sampling_time: float,
    scale_note: str,
    paper_note: str,
    *,
    paper_typical: tuple[float, float] = (0.05, 0.10),
    paper_max: float = 0.276,
    algebra_s: np.ndarray | None = None,
) -> Figure:
    """Figure 11: histogram of the time (s) of each online update, on a log time axis.

    Our updates and the paper's Jetson Nano updates (mostly 50-100 ms) can differ by orders
    of magnitude, so the axis is logarithmic to show both: our histogram, the paper's typical range
    ``paper_typical`` (shaded), its longest update ``paper_max`` and the control
    ``sampling_time``. ``algebra_s`` (optional) is the part spent in eqs 12-14 alone.
    ``paper_note`` is printed in a box (e.g. the paper's hardware and counts).
    """
    total = np.asarray(total_s, dtype=float)
    lo = min(float(total.min()) if total.size else 1e-3, paper_typical[0]) / 2.0
    hi = max(float(total.max()) if total.size else 0.0, paper_max, sampling_time) * 2.0
    bins = np.geomspace(lo, hi, 70)
    fig, ax = plt.subplots(figsize=(9.0, 4.4))
    ax.axvspan(*paper_typical, color="C1", alpha=0.18, label="paper: most updates (Jetson)")
    ax.hist(total, bins=bins, color="C0", alpha=0.85, label=f"ours: {total.size} updates")
    if algebra_s is not None:
        alg = np.asarray(algebra_s, dtype=float)
        ax.hist(alg, bins=bins, histtype="step", color="C4", lw=1.2, label="ours: eqs 12-14 only")
    ax.axvline(paper_max, color="C3", ls=":", lw=1.4, label=f"paper: max {paper_max:g} s")
    ax.axvline(
        sampling_time, color="0.1", ls="--", lw=1.3, label=f"sampling time {sampling_time:g} s"
    )
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    ax.set(xlabel="time of one update (s, log scale)", ylabel="updates")
    ax.set_title("Time to update the output weights online")
    ax.legend(fontsize=7.5, loc="upper center")
    ax.text(
        0.5,
        0.56,
        "\n".join(textwrap.wrap(paper_note, 60)),
        transform=ax.transAxes,
        ha="center",
        va="top",
        fontsize=7.3,
        bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.7"),
    )
    return _stamp(fig, scale_note)


# ---------------------------------------------------------------------------------------
# Pareto front of the hyperparameter pairs (section 4.2)
# ---------------------------------------------------------------------------------------


def pareto_scatter(
    df: pd.DataFrame,
    mask: np.ndarray,
    frequencies: Mapping[tuple[int, int], int] | None = None,
    *,
    scale_note: str,
    selected: tuple[int, int] | None = None,
    paper_pairs: Sequence[tuple[int, int]] = ((80, 4), (160, 16)),
) -> Figure:
    """The non-dominated episodes among all pair episodes, and how often each pair is on it.

    Args:
        df: one row per episode with ``minibatch``, ``steps_per_update``, ``ij_position``
            (m), ``ij_velocity`` (m/s) and ``k_velocity`` (m/s; its absolute value is the
            third objective), as in ``pareto/episodes.npz``.
        mask: True for the non-dominated episodes (:func:`lander.analysis.pareto.non_dominated`).
        frequencies: (minibatch, steps per update) to the number of non-dominated episodes;
            by default counted from ``mask``.
        selected: the pair chosen (highlighted); paper_pairs: the paper's two most frequent
            pairs, marked with an asterisk.

    Top: the three pairwise projections of the objectives (grey: all episodes; coloured:
    non-dominated, by pair). Bottom: non-dominated episodes per pair over the whole grid.
    """
    mask = np.asarray(mask, dtype=bool)
    obj = np.column_stack(
        [
            df["ij_position"].to_numpy(dtype=float),
            df["ij_velocity"].to_numpy(dtype=float),
            np.abs(df["k_velocity"].to_numpy(dtype=float)),
        ]
    )
    names = ("ij-position (m)", "ij-velocity (m/s)", "|k-velocity| (m/s)")
    pairs = list(zip(df["minibatch"].astype(int), df["steps_per_update"].astype(int), strict=True))
    grid = sorted(set(pairs))
    if frequencies is None:
        counts = dict.fromkeys(grid, 0)
        for p, m in zip(pairs, mask, strict=True):
            counts[p] += int(m)
    else:
        counts = {tuple(int(v) for v in k): int(c) for k, c in dict(frequencies).items()}
    is_sel = np.array([p == selected for p in pairs], dtype=bool)
    fig = plt.figure(figsize=(12.5, 7.2))
    gs = fig.add_gridspec(2, 3, height_ratios=(1.15, 1.0))
    for n, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
        ax = fig.add_subplot(gs[0, n])
        ax.scatter(obj[~mask, a], obj[~mask, b], s=5, color="0.72", lw=0, label="all episodes")
        front = mask & ~is_sel
        ax.scatter(
            obj[front, a], obj[front, b], s=26, color="C0", ec="0.1", lw=0.5, label="non-dominated"
        )
        if selected is not None:
            ax.scatter(
                obj[mask & is_sel, a],
                obj[mask & is_sel, b],
                s=70,
                marker="*",
                color="C3",
                ec="0.1",
                lw=0.5,
                label=f"non-dominated, selected {selected}",
            )
        for axis, col in (("x", a), ("y", b)):
            v = obj[:, col]
            if v.size and np.all(v > 0) and v.max() / v.min() > 50:
                getattr(ax, f"set_{axis}scale")("log")
        ax.set_xlabel(names[a])
        ax.set_ylabel(names[b])
    fig.axes[0].set_title(f"{int(mask.sum())} non-dominated of {len(df)} episodes", fontsize=9.5)
    fig.axes[0].legend(fontsize=7, loc="best")
    axb = fig.add_subplot(gs[1, :])
    all_pairs = sorted(set(grid) | set(counts))
    heights = [counts.get(p, 0) for p in all_pairs]
    colors = ["C3" if p == selected else "C0" for p in all_pairs]
    axb.bar(np.arange(len(all_pairs)), heights, color=colors, edgecolor="0.2")
    ticks = [f"{p[0]},{p[1]}" + ("*" if tuple(p) in set(paper_pairs) else "") for p in all_pairs]
    axb.set_xticks(np.arange(len(all_pairs)), ticks, rotation=60, fontsize=7.5)
    axb.set_xlabel("(minibatch k, steps per update $n_{step}$); * = the paper's two most frequent")
    axb.set_ylabel("non-dominated episodes")
    axb.yaxis.set_major_locator(MaxNLocator(integer=True))
    title = "Pareto-optimal episodes per hyperparameter pair"
    if selected is not None:
        title += f" (red: selected {selected[0]}, {selected[1]})"
    axb.set_title(title, fontsize=9.5)
    return _stamp(fig, scale_note)


# ---------------------------------------------------------------------------------------
# The initialisation study (beyond the paper)
# ---------------------------------------------------------------------------------------


def singular_values_cutoffs(
    singular_values: np.ndarray, cutoffs: Mapping[str, float], *, scale_note: str
) -> Figure:
    """The singular values of H^T T (equation 9's matrix) with each pseudo-inverse cut-off
    (relative to the largest) drawn as a horizontal line and the number it keeps."""
    s = np.asarray(singular_values, dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ax.semilogy(np.arange(1, s.size + 1), s, "o", ms=3, color="C0", label="singular values")
    styles = ["--", ":", "-."]
    for (name, rcond), ls in zip(cutoffs.items(), styles * len(cutoffs), strict=False):
        level = rcond * s[0]
        kept = int(np.count_nonzero(s > level))
        ax.axhline(level, color="C3", ls=ls, lw=1.1, label=f"{name}: keeps {kept} of {s.size}")
    ax.set_xlabel("index (largest first)")
    ax.set_ylabel("singular value of $H^T T$")
    ax.set_title(f"$H^T T$ ({s.size} singular values, condition number {s[0] / s[-1]:.2g})")
    ax.legend(fontsize=8, loc="lower left")
    return _stamp(fig, scale_note)


def norm_growth(df: pd.DataFrame, *, scale_note: str, labels: Mapping[str, str]) -> Figure:
    """||beta||_F (top) and ||A||_F (bottom, log scale) against the cumulative number of
    EQLM updates of each variant's offline (carried) run: the largest value within each
    episode, plotted at the episode's last update; diverged episodes leave a gap."""
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8.0, 6.4), sharex=True)
    for i, (v, g) in enumerate(df.groupby("variant", sort=False)):
        g = g.sort_values("episode")
        x = np.cumsum(g["updates"].to_numpy())
        color = f"C{i}"
        ax.plot(x, g["beta_norm_max"], color=color, lw=1.2, label=labels.get(v, v))
        ax2.semilogy(x, g["A_norm_max"], color=color, lw=1.2)
    ax.set_ylabel("largest $||\\beta||_F$ in the episode")
    ax2.set_ylabel("largest $||A||_F$ in the episode")
    ax2.set_xlabel("EQLM updates (offline, carried across episodes)")
    ax.set_title("Output weights and matrix over the offline updates", fontsize=10)
    ax.legend(fontsize=7.5, loc="upper left")
    return _stamp(fig, scale_note)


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
    return _stamp(fig, scale_note)
