"""The figures and tables of chapter 9 (why our numbers differ from the paper's), drawn from
the ``gap`` stage's artifacts (:mod:`lander.pipeline.gap_stage`).

Like the other chapter modules: every figure function takes data plus the configuration's
``scale_note`` and stamps it on the figure; every table function returns a DataFrame for
:func:`lander.book.kit.layout.show`. The prose of the chapter is built here too
(:func:`closing_rows` and the ``*_text`` helpers): every number in it comes from the
artifacts, never from the notebook.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from lander.analysis import gap_stats
from lander.analysis.gap_stats import K_TOP, STATE_UNITS, k_levels
from lander.book.kit.figure_base import AXIS_COLORS, GREY, caption, stamp

#: How the stage labels the two training lengths (lander.pipeline.gap_stage.BOOK / LONG): the
#: preset's own seeds and those of ``gap.long_source``, the run at the other length.
PRESET_LENGTH, OTHER_LENGTH = "preset", "other length"
#: Reader names of the experiments.
EXPERIMENTS = {
    "takeover": "demonstrations' tracker first, then the agent",
    "k_brake": "agent with full k thrust forced first",
    "ij_brake": "agent with full i and j braking forced first",
    "full_brake": "full braking on every axis first, then the agent",
}


def gap_caption(paper_figure: str, text: str, **kw: Any) -> str:
    """:func:`lander.book.kit.figure_base.caption` for a figure drawn by this module."""
    return caption(paper_figure, text, module=__name__, **kw)


def pct(x: float | None, digits: int = 1) -> str:
    """A fraction as a percentage ("4.2 %"); "-" for None or NaN."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{100 * x:.{digits}f} %"


def count_text(r: Mapping[str, Any]) -> str:
    """``{"k": 21, "n": 500, "low": .., "high": ..}`` as "21 of 500 (4.2 %, 95 % CI 2.8-6.3 %)"."""
    if not r.get("n"):
        return "none of 0"
    return f"{r['k']} of {r['n']} ({pct(r['rate'])}, 95 % CI {pct(r['low'])}-{pct(r['high'])})"


def number_text(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def rate_by_variable(
    bins: Mapping[str, Sequence[Mapping[str, float]]],
    *,
    scale_note: str,
    order: Sequence[str] | None = None,
    marks: Mapping[str, Sequence[float]] | None = None,
) -> Figure:
    """The free-fall rate (%) in equal bins of each Table 1 variable, with 95 % Wilson
    intervals; ``order`` the panels (most separating first), ``marks`` dashed lines per
    variable (the failure region's edges)."""
    names = list(order or bins)
    fig, axes = plt.subplots(2, 3, figsize=(10.0, 6.0), sharey=True)
    for ax, name in zip(axes.ravel(), names, strict=False):
        t = pd.DataFrame(bins[name])
        mid = 0.5 * (t["lo"] + t["hi"])
        rate = 100 * t["rate"]
        err = np.vstack([rate - 100 * t["low"], 100 * t["high"] - rate])
        ax.errorbar(mid, rate, yerr=err, fmt="o", color="C3", ms=4, capsize=2, label="rate")
        for edge in (marks or {}).get(name, ()):
            ax.axvline(edge, color=GREY, ls="--", lw=0.9)
        ax.set(title=name, xlabel=f"initial {name} ({STATE_UNITS[name]})")
    for ax in axes[:, 0]:
        ax.set_ylabel("free falls (% of episodes)")
    for ax in axes.ravel()[len(names) :]:
        ax.set_visible(False)
    return stamp(fig, scale_note)


def rate_map(rows: Sequence[Mapping[str, float]], x: str, y: str, *, scale_note: str) -> Figure:
    """The free-fall rate over a grid of two initial variables: each cell coloured by its
    rate, labelled with free falls / episodes."""
    t = pd.DataFrame(rows)
    fig, ax = plt.subplots(figsize=(8.0, 6.0))
    cx, cy = 0.5 * (t["x_lo"] + t["x_hi"]), 0.5 * (t["y_lo"] + t["y_hi"])
    w, h = float((t["x_hi"] - t["x_lo"]).max()), float((t["y_hi"] - t["y_lo"]).max())
    sc = ax.scatter(cx, cy, c=100 * t["rate"], cmap="Reds", vmin=0, marker="s", s=1, alpha=0)
    for (_, r), px, py in zip(t.iterrows(), cx, cy, strict=True):
        if r["n"]:
            ax.text(px, py, f"{int(r['k'])}/{int(r['n'])}", ha="center", va="center", fontsize=8)
            colour = plt.get_cmap("Reds")(sc.norm(100 * r["rate"]))
            ax.add_patch(plt.Rectangle((px - w / 2, py - h / 2), w, h, color=colour, lw=0))
    fig.colorbar(sc, ax=ax, label="free falls (% of the cell's episodes)")
    ax.set(
        xlim=(t["x_lo"].min(), t["x_hi"].max()),
        ylim=(t["y_lo"].min(), t["y_hi"].max()),
        xlabel=f"initial {x} ({STATE_UNITS[x]})",
        ylabel=f"initial {y} ({STATE_UNITS[y]})",
        title=f"free-fall rate over initial {x} and {y}",
    )
    return stamp(fig, scale_note)


def rate_over_training(
    windows: pd.DataFrame, *, scale_note: str, running: Sequence[tuple[str, int]] = ()
) -> Figure:
    """The free-fall rate (%) per window of pretraining episodes for every seed of both
    lengths: all episodes (top), those starting in the failure region (middle), and the
    window's mean exploration rate epsilon (bottom). Seeds of the preset grey, those of the
    other length coloured; a seed still training (``running``: its (length, seed)) dashed."""
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 8.5), sharex=True)
    for i, ((length, seed), w) in enumerate(windows.groupby(["length", "seed"], sort=True)):
        mid = 0.5 * (w["start"] + w["stop"])
        long = length == OTHER_LENGTH
        colour = f"C{i % 10}" if long else "0.55"
        style = "--" if (length, seed) in set(running) else "-"
        label = f"seed {seed} ({int(w['episodes_logged'].iloc[0]):,} episodes logged)"
        axes[0].plot(
            mid, 100 * w["rate"], style, color=colour, lw=1.4 if long else 1.0, label=label
        )
        axes[1].plot(mid, 100 * w["rate_region"], style, color=colour, lw=1.4 if long else 1.0)
        axes[2].plot(mid, w["epsilon"], style, color=colour, lw=1.4 if long else 1.0)
    axes[0].set(ylabel="free falls (%)", title="all pretraining episodes")
    axes[1].set(ylabel="free falls (%)", title="episodes starting in the failure region")
    axes[2].set(ylabel="epsilon", xlabel="pretraining episode")
    axes[0].legend(fontsize=7, loc="upper right")
    return stamp(fig, scale_note)


def bulk_over_training(
    windows: pd.DataFrame,
    *,
    paper_k: float,
    paper_fuel: float,
    demo_k: float,
    demo_fuel: float,
    scale_note: str,
    running: Sequence[tuple[str, int]] = (),
) -> Figure:
    """The bulk's medians per window of pretraining episodes (the touchdowns that are not
    free falls), every seed of both lengths: touchdown k-velocity (m/s, top), fuel (kg,
    middle), flight duration (s, bottom); the paper's Table 5 pretrained medians dotted,
    the demonstrations' dashed. Seeds of the preset grey, those of the other length
    coloured; a seed still training (``running``) dashed."""
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 8.5), sharex=True)
    for i, ((length, seed), w) in enumerate(windows.groupby(["length", "seed"], sort=True)):
        mid = 0.5 * (w["start"] + w["stop"])
        other = length == OTHER_LENGTH
        style = dict(
            ls="--" if (length, seed) in set(running) else "-",
            color=f"C{i % 10}" if other else "0.55",
            lw=1.4 if other else 1.0,
        )
        label = f"seed {seed} ({int(w['episodes_logged'].iloc[0]):,} episodes logged)"
        axes[0].plot(mid, w["k_velocity_bulk"], label=label, **style)
        axes[1].plot(mid, w["fuel_bulk"], **style)
        axes[2].plot(mid, w["duration_bulk"], **style)
    for ax, paper, demo in ((axes[0], paper_k, demo_k), (axes[1], paper_fuel, demo_fuel)):
        ax.axhline(paper, color="crimson", ls=":", label="paper median (Table 5)")
        ax.axhline(demo, color="C2", ls="--", label="demonstrations' median")
    axes[0].set(ylabel="touchdown k-velocity (m/s)", title="the bulk's touchdowns (medians)")
    axes[1].set(ylabel="fuel used (kg)")
    axes[2].set(ylabel="flight duration (s)", xlabel="pretraining episode")
    axes[0].legend(fontsize=7, loc="lower right", ncol=2)
    return stamp(fig, scale_note)


def bulk_over_training_text(windows: pd.DataFrame) -> str:
    """Each length's bulk medians in its seeds' last window, beside the first window in
    which exploration has ended (mean epsilon 0)."""
    parts = []
    for length, g in windows.groupby("length", sort=False):
        last = g.loc[g.groupby("seed")["stop"].idxmax()]
        after = g[g["epsilon"] <= 0.0].groupby("seed").head(1)
        name = "the preset's seeds" if length == PRESET_LENGTH else "the other length's seeds"

        def rng(rows: pd.DataFrame, col: str, fmt: str) -> str:
            vals = rows[col].dropna()
            if vals.empty:
                return "-"
            lo, hi = format(vals.min(), fmt), format(vals.max(), fmt)
            return lo if lo == hi else f"{lo} to {hi}"

        text = (
            f"In their last window ({rng(last, 'start', ',.0f')} on), {name} land at median "
            f"{rng(last, 'k_velocity_bulk', '.2f')} m/s on "
            f"{rng(last, 'fuel_bulk', '.0f')} kg in {rng(last, 'duration_bulk', '.0f')} s"
        )
        if len(after):
            text += (
                f"; in the first window without exploration ({rng(after, 'start', ',.0f')} on) "
                f"at {rng(after, 'k_velocity_bulk', '.2f')} m/s on "
                f"{rng(after, 'fuel_bulk', '.0f')} kg"
            )
        parts.append(text + ".")
    return " ".join(parts)


def snapshots_table(summary: Mapping[str, Any]) -> pd.DataFrame:
    """Each seed's late-training snapshots and its final weights on the evaluation
    episodes: free falls and the bulk's median touchdown k-velocity, fuel and duration."""
    rows = [
        {
            "seed": r["seed"],
            "after episode": f"{r['trained_episodes']:,}" + (" (final)" if r["final"] else ""),
            "free falls": count_text(r),
            "bulk median k-velocity (m/s)": number_text(r["median_k_velocity_bulk"]),
            "bulk median fuel (kg)": number_text(r["median_fuel_bulk"], ".1f"),
            "bulk median duration (s)": number_text(r["median_duration_bulk"], ".1f"),
        }
        for r in summary.get("snapshots", [])
    ]
    return pd.DataFrame(rows).set_index(["seed", "after episode"]) if rows else pd.DataFrame()


def snapshots_text(summary: Mapping[str, Any], paper_k: float, paper_fuel: float) -> str:
    """How far each seed's greedy agent moves over its kept snapshots, against the paper's
    medians; what to run when the preset kept none."""
    shots = summary.get("snapshots", [])
    if not shots:
        return (
            "This preset's pretraining kept no late-training snapshots "
            "(`run.snapshots_before_end` is empty), so how much the greedy policy still "
            "moves at the end of training is not measured here; the `long` preset keeps "
            "four per seed."
        )
    parts = []
    for seed in sorted({r["seed"] for r in shots}):
        rows = [r for r in shots if r["seed"] == seed]
        ks = [r["median_k_velocity_bulk"] for r in rows if r["median_k_velocity_bulk"] is not None]
        fs = [r["median_fuel_bulk"] for r in rows if r["median_fuel_bulk"] is not None]
        ff = [r["k"] for r in rows]
        first = rows[0]["trained_episodes"]
        text = f"seed {seed} (from episode {first:,}): {min(ff)} to {max(ff)} free falls"
        if ks:
            text += f", bulk touchdown {min(ks):.2f} to {max(ks):.2f} m/s"
            text += f", fuel {min(fs):.0f} to {max(fs):.0f} kg"
        parts.append(text)
    ks = [r["median_k_velocity_bulk"] for r in shots if r["median_k_velocity_bulk"] is not None]
    fs = [r["median_fuel_bulk"] for r in shots if r["median_fuel_bulk"] is not None]
    where = ""
    if ks:
        inside_k = min(ks) <= paper_k <= max(ks)
        inside_f = min(fs) <= paper_fuel <= max(fs)
        where = (
            f" The paper's touchdown median ({paper_k:g} m/s) lies "
            f"{'within' if inside_k else 'outside'} the range of all these agents, its fuel "
            f"({paper_fuel:g} kg) {'within' if inside_f else 'outside'}."
        )
    return (
        "Over the last snapshots, the same seed's greedy agent gives: "
        + "; ".join(parts)
        + "."
        + where
    )


def lengths_table(summary: Mapping[str, Any]) -> pd.DataFrame:
    """Every agent flown on the evaluate episodes: its length, seed, training episodes and
    free falls (overall and in the failure region), with the bulk's median k-velocity and
    fuel, and the paper's bound from Table 5."""
    rows = []
    for r in summary["lengths"]:
        planned = r.get("planned_episodes")
        done = f"{r['trained_episodes']:,}" + (f" of {planned:,}" if planned else "")
        rows.append(
            {
                "agent": f"seed {r['seed']}"
                + (
                    " (evaluated)"
                    if r["length"] == PRESET_LENGTH and r["seed"] == summary["agent_seed"]
                    else ""
                ),
                "length": r["length"] + (" (checkpoint)" if r["partial"] else ""),
                "pretraining episodes": done,
                "free falls": count_text(r),
                "in the failure region": count_text(r["in_region"]),
                "bulk median k-velocity (m/s)": number_text(r["median_k_velocity_bulk"]),
                "bulk median fuel (kg)": number_text(r["median_fuel_bulk"], ".1f"),
            }
        )
    return pd.DataFrame(rows).set_index("agent")


def episode_figure(rep: Mapping[str, np.ndarray], *, scale_note: str, title: str) -> Figure:
    """One episode of the agent step by step (``replay.npz`` arrays without their prefix):
    altitude, distance from the site and the full-thrust stopping margin (m); velocities
    with the eq 19-24 target dashed (m/s); the thrust on each axis (kN); and the Q-values of
    the chosen action (the greedy maximum), of full braking on every axis, the best with
    full k thrust, and the lowest."""
    t, s = rep["t"], rep["states"]
    q, a, brake = rep["q"].astype(float), rep["actions"], rep["brake_action"]
    fig, axes = plt.subplots(4, 1, figsize=(9.0, 10.0), sharex=True)
    ax = axes[0]
    ax.plot(t, s[:, 2], color="C2", label="altitude $x_k$")
    ax.plot(t, np.hypot(s[:, 0], s[:, 1]), color="C0", label="distance $\\|x_{ij}\\|$")
    ax.plot(t, rep["margin"], color="C3", ls=":", label="stopping margin")
    ax.axhline(0, color="0.6", lw=0.7)
    ax.set(ylabel="m", title=title)
    ax.legend(fontsize=8, ncols=3)
    ax = axes[1]
    for c, name in enumerate("ijk"):
        ax.plot(t, s[:, 3 + c], color=AXIS_COLORS[c], label=f"$v_{name}$")
        ax.plot(t, rep["target"][:, c], color=AXIS_COLORS[c], ls="--", lw=0.9)
    ax.plot([], [], color="0.3", ls="--", lw=0.9, label="target (eqs 19-24)")
    ax.set(ylabel="velocity (m/s)")
    ax.legend(fontsize=8, ncols=4)
    ax = axes[2]
    f = rep["thrusts"] / 1000.0
    edges = t[: len(f) + 1]
    for c, name in enumerate("ijk"):
        ax.stairs(f[:, c], edges, color=AXIS_COLORS[c], lw=1.0, baseline=None, label=f"$F_{name}$")
    ax.set(ylabel="thrust (kN)")
    ax.legend(fontsize=8, ncols=3)
    ax = axes[3]
    tq = t[: len(a)]
    full_k = k_levels(np.arange(q.shape[1])) == K_TOP
    ax.plot(tq, q[np.arange(len(a)), a], color="k", lw=1.2, label="chosen (max)")
    ax.plot(tq, q[np.arange(len(a)), brake], color="C3", lw=1.0, label="full braking")
    ax.plot(tq, q[:, full_k].max(axis=1), color="C1", lw=0.9, ls="--", label="best full-k")
    ax.plot(tq, q.min(axis=1), color="0.6", lw=0.9, label="lowest")
    ax.set(ylabel="Q-value", xlabel="time (s)")
    ax.legend(fontsize=8, ncols=4)
    return stamp(fig, scale_note)


def experiments_figure(
    experiments: Sequence[Mapping[str, Any]],
    rescue: Sequence[Mapping[str, Any]],
    *,
    dt: float,
    scale_note: str,
) -> Figure:
    """Left: the share of the free-fall episodes that no longer free-fall when another
    controller flies the first N steps (then the agent), per experiment; dotted: the
    demonstrations' tracker for the whole episode. Right, per episode: when the agent's own
    flight ends, the last handover time after which a new plan still lands, the first after
    which it does not, and when full thrust can no longer stop the descent."""
    t = pd.DataFrame(experiments)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 6.2))
    for i, (name, label) in enumerate(EXPERIMENTS.items()):
        g = t[t["experiment"] == name].sort_values("steps_before")
        if g.empty:
            continue
        saved = 100 * (1 - g["free_falls"] / g["n"])
        a1.plot(g["steps_before"] * dt, saved, "o-", color=f"C{i}", label=label)
    tr = t[t["experiment"] == "tracker"]
    if not tr.empty:
        a1.axhline(
            100 * float(tr["landed"].sum() / tr["n"].sum()),
            color="k",
            ls=":",
            label="tracker all the way (landed)",
        )
    a1.set(
        xlabel="time flown by the other controller first (s)",
        ylabel="episodes no longer free-falling (%)",
        ylim=(-5, 105),
        title="who flies the first seconds",
    )
    a1.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16))
    r = pd.DataFrame(rescue)
    if not r.empty:
        r = r.sort_values("failure_steps").reset_index(drop=True)
        y = np.arange(len(r))
        a2.plot(r["failure_steps"] * dt, y, "x", color="k", label="agent's episode ends")
        ok = r["last_rescued_step"] >= 0
        a2.plot(
            r.loc[ok, "last_rescued_step"] * dt, y[ok], "o", color="C2", label="plan still lands"
        )
        a2.plot(
            r.loc[ok, "first_lost_step"] * dt,
            y[ok],
            "o",
            color="C3",
            mfc="none",
            label="plan fails",
        )
        nr = r["kinematic_no_return_step"] >= 0
        a2.plot(
            r.loc[nr, "kinematic_no_return_step"] * dt,
            y[nr],
            "|",
            color="C1",
            ms=12,
            label="full thrust cannot stop",
        )
        a2.set_yticks(y, [f"ep {int(e)}" for e in r["episode"]], fontsize=7)
    a2.set(xlabel="time of the handover to a new plan (s)", title="until when can it be saved")
    a2.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=2)
    return stamp(fig, scale_note)


def experiments_table(summary: Mapping[str, Any], dt: float) -> pd.DataFrame:
    """Per experiment and time flown first: free falls and landings among the experiment
    episodes, and their median final k-velocity."""
    names = {"tracker": "demonstrations' tracker all the way", **EXPERIMENTS}
    rows = [
        {
            "controller first": names[r["experiment"]],
            "time first (s)": "whole episode"
            if r["steps_before"] < 0
            else f"{r['steps_before'] * dt:g}",
            "free falls": f"{r['free_falls']} of {r['n']}",
            "landed (eq 18)": f"{r['landed']} of {r['n']}",
            "median final k-velocity (m/s)": number_text(r["median_k"]),
        }
        for r in summary["experiments"]
        if r["experiment"] in names
    ]
    return pd.DataFrame(rows).set_index(["controller first", "time first (s)"])


def _span(arrays: Sequence[np.ndarray], extra: Sequence[float]) -> tuple[float, float]:
    """(lowest, highest) finite value of the arrays and ``extra``."""
    values = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays] + [extra])
    values = values[np.isfinite(values)]
    return float(values.min()), float(values.max())


def _density(ax: Axes, values: np.ndarray, bins: np.ndarray, *, color: str, label: str) -> None:
    """A density histogram of ``values`` over ``bins``; with no value inside the bins (a
    smoke run whose agent never lands gently) the label says so and nothing is drawn, as a
    density of nothing is undefined."""
    inside = np.count_nonzero((values >= bins[0]) & (values <= bins[-1]))
    if inside:
        ax.hist(values, bins=bins, alpha=0.6, color=color, label=label, density=True)
    else:
        ax.plot([], [], color=color, label=f"{label}: none in range")


def bulk_figure(
    agent: pd.DataFrame,
    demos: pd.DataFrame,
    target: Mapping[str, np.ndarray],
    *,
    gates: Mapping[str, float],
    paper_k: float,
    paper_fuel: float,
    target_touchdown: float,
    scale_note: str,
) -> Figure:
    """Left: touchdown k-velocity (m/s) of the agent's non-failing evaluation episodes and
    of the demonstrations, with the paper's median (Table 5) and the touchdown of a lander
    that follows eqs 19-24 exactly. Middle: fuel (kg), the paper's median. Right: the
    descent speed against altitude of that lander, and the median k-velocity of the agent
    and of the demonstrations where they cross each gate altitude (``gates``: name -> m,
    the columns ``vk_<name>``) and at touchdown."""
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(11.0, 4.6))
    kv = [agent["k_velocity"].to_numpy(), demos["k_velocity"].to_numpy()]
    lo = _span(kv, (paper_k, target_touchdown))[0] - 0.2
    bins = np.linspace(lo, 0.0, 30)
    _density(a1, kv[0], bins, color="C0", label="agent (evaluation)")
    _density(a1, kv[1], bins, color="C2", label="demonstrations")
    a1.axvline(paper_k, color="crimson", ls=":", label="paper median (Table 5)")
    a1.axvline(target_touchdown, color="k", ls="--", label="following eqs 19-24")
    a1.set(xlabel="touchdown k-velocity (m/s)", ylabel="density", title="touchdown speed")
    a1.legend(fontsize=7)
    fu = [agent["fuel_used"].to_numpy(), demos["fuel_used"].to_numpy()]
    low, top = _span(fu, (paper_fuel,))
    fb = np.linspace(low - 5, top + 5, 30)
    _density(a2, fu[0], fb, color="C0", label="agent")
    _density(a2, fu[1], fb, color="C2", label="demonstrations")
    a2.axvline(paper_fuel, color="crimson", ls=":", label="paper median")
    a2.set(xlabel="fuel used (kg)", title="fuel")
    a2.legend(fontsize=7)
    a3.plot(-target["speed"], target["altitude"], color="k", ls="--", label="following eqs 19-24")
    heights = [*gates.values(), 0.0]
    for frame, colour, label in ((agent, "C0", "agent"), (demos, "C2", "demonstrations")):
        if frame.empty:
            continue
        med = [float(np.nanmedian(frame[f"vk_{g}"])) for g in gates]
        med.append(float(np.nanmedian(frame["k_velocity"])))
        a3.plot(med, heights, "o-", color=colour, label=f"{label} (medians)")
    a3.axvline(paper_k, color="crimson", ls=":", label="paper touchdown median")
    a3.set(xlabel="k-velocity (m/s)", ylabel="altitude (m)", title="the last metres")
    a3.legend(fontsize=7, loc="lower left")
    return stamp(fig, scale_note)


def bulk_table(summary: Mapping[str, Any]) -> pd.DataFrame:
    """The bulk (episodes that do not free-fall) against the paper's Table 5 pretrained row
    and the demonstrations: medians with 95 % bootstrap intervals."""
    b = summary["bulk"]
    names = {
        "k_velocity": "touchdown k-velocity (m/s)",
        "fuel_used": "fuel (kg)",
        "fuel_ij": "of it on i and j (kg)",
        "duration_s": "flight duration (s)",
        "ij_position": "ij-position (m)",
        "ij_velocity": "ij-velocity (m/s)",
    }

    def cell(d: Mapping[str, float] | None) -> str:
        if not d or not d.get("n"):
            return "-"
        return f"{d['median']:.2f} ({d['low']:.2f} to {d['high']:.2f})"

    rows = []
    for key, label in names.items():
        p = b["paper"].get(key)
        rows.append(
            {
                "metric": label,
                "agent, median (95 % CI)": cell(b["agent"].get(key)),
                "demonstrations": cell(b["demos"].get(key)),
                "paper (Table 5, pretrained)": "not given" if p is None else f"{p['median']:g}",
            }
        )
    return pd.DataFrame(rows).set_index("metric")


def overview_text(summary: Mapping[str, Any]) -> str:
    """The chapter's first numbers: the free falls and how the bulk compares with Table 5."""
    ev = summary["evaluate"]["pretrained"]
    b = summary["bulk"]
    ak, af = b["agent"]["k_velocity"], b["agent"]["fuel_used"]
    pk, pf = b["paper"]["k_velocity"]["median"], b["paper"]["fuel_used"]["median"]
    text = f"In our evaluation of the pretrained agent, {count_text(ev)} episodes are free falls."
    if ak.get("n"):
        text += (
            f" The other {ak['n']} touch down at a median {ak['median']:.2f} m/s "
            f"({'harder' if ak['median'] < pk else 'softer'} than the paper's {pk:g}) and "
            f"burn a median {af['median']:.1f} kg ({'less' if af['median'] < pf else 'more'} "
            f"than its {pf:g})."
        )
    return text


def reproduction_text(summary: Mapping[str, Any]) -> str:
    """How many evaluate-stage episodes the stage's flights of the agent reproduce."""
    text = (
        f"The stage's own flights of the agent reproduce {summary['reproduced']} of the "
        f"{summary['episodes']} evaluate-stage episodes exactly (reward, steps, touchdown "
        "velocity)."
    )
    other = summary.get("not_reproduced") or []
    if other:
        text += (
            f" In the other {len(other)} (episodes {', '.join(map(str, other))}) the evaluate "
            "stage's own agent, run by today's code, flies "
            f"{summary.get('pipeline_agent_agrees', 0)} exactly as the stage does: the shipped "
            "records of those were written by another state of the code or its libraries."
        )
    return text


def importance_table(importance: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """:func:`lander.analysis.gap_stats.variable_importance` rows for the book."""
    rows = [
        {
            "initial variable": r["variable"],
            "AUC": number_text(r["auc"]),
            "95 % interval": f"{number_text(r['low'])} to {number_text(r['high'])}",
            "separation |2 AUC - 1|": number_text(r["separation"]),
            "free falls start with": f"{r['direction']} values" if r["direction"] != "-" else "-",
        }
        for r in importance
    ]
    return pd.DataFrame(rows).set_index("initial variable")


def region_desc(region: Mapping[str, Any]) -> str:
    """The failure region (:func:`lander.analysis.gap_stats.failure_region`) in words."""
    v = region["variable"]
    close = "]" if region["closed"] else ")"
    return f"initial {v} in [{region['low']:g}, {region['high']:g}{close} {STATE_UNITS[v]}"


def region_text(summary: Mapping[str, Any]) -> str:
    """The free falls inside and outside the failure region, in one sentence."""
    ev = summary["evaluate"]["pretrained"]
    rule = summary["rule"]
    return (
        f"The failure region, the bin with the highest rate of the most separating "
        f"variable, is {region_desc(rule['region'])} ({pct(rule['region_share_table1'], 0)} "
        f"of its Table 1 range). Inside it: {count_text(ev['in_region'])}; outside it: "
        f"{count_text(ev['outside_region'])}."
    )


def lengths_text(summary: Mapping[str, Any], provenance: Mapping[str, Any]) -> str:
    """Where the other length's seeds came from (file, episode and SHA-256)."""
    longs = provenance.get("long_seeds", {})
    if not longs:
        return (
            f"No seed of the other length was found in `{provenance.get('long_source', '-')}` "
            "when the stage ran."
        )
    parts = [
        f"seed {s}: `{v['file']}` at episode {v['episode']:,}"
        + (" (still training)" if v["partial"] else " (finished)")
        + f", SHA-256 `{v['sha256'][:12]}...`"
        for s, v in sorted(longs.items(), key=lambda kv: int(kv[0]))
    ]
    text = "The other length's seeds as read by the stage: " + "; ".join(parts) + "."
    left = provenance.get("long_seeds_left_out", {})
    if left:
        text += (
            " Not compared, because they were still training beside finished seeds: "
            + ", ".join(
                f"seed {s} (at episode {e:,})"
                for s, e in sorted(left.items(), key=lambda kv: int(kv[0]))
            )
            + "."
        )
    return text


def episode_text(facts: Mapping[str, Any], dt: float, episode: int, falls: bool) -> str:
    """What the agent does in one replayed episode, from
    :func:`lander.analysis.gap_stats.episode_facts`; ``falls``: it is a free fall (then the time
    its stopping margin turns negative is stated)."""
    share = facts["k_share"]
    nr = facts["no_return_s"]
    text = (
        f"Episode {episode}: {facts['steps']} steps ({facts['steps'] * dt:.1f} s), starting "
        f"at {facts['start_speed']:.1f} m/s and ending at a k-velocity of "
        f"{facts['final_k_velocity']:.2f} m/s. The agent uses k thrust 0, half and full in "
        f"{pct(share[0], 0)}, {pct(share[1], 0)} and {pct(share[2], 0)} of its steps. Along "
        "the episode the chosen action's Q-value exceeds full braking's by a median "
        f"{facts['median_gap_to_brake']:.3f}, and all {facts['actions']} Q-values span a median "
        f"{facts['median_spread']:.3f}."
    )
    if falls and math.isfinite(nr):
        text += f" From {nr:.1f} s on, full k thrust could no longer stop the descent."
    return text


def demos_table(demos: pd.DataFrame, episodes: pd.DataFrame) -> pd.DataFrame:
    """Demonstrations and the agent's evaluation episodes inside and outside the failure
    region: how many, how many land (eq 18), free falls, median touchdown k-velocity and
    fuel."""
    rows = []
    for who, frame, region in (
        ("demonstrations", demos, demos["in_region"]),
        ("agent (evaluation)", episodes, episodes["in_region"]),
    ):
        for where, mask in (("in the region", region), ("outside", ~region)):
            f = frame[mask.to_numpy()]
            falls = int(f["failed"].sum()) if "failed" in f else 0
            rows.append(
                {
                    "episodes": f"{who}, {where}",
                    "n": len(f),
                    "landed (eq 18)": int(f["landed"].sum()),
                    "free falls": falls,
                    "median k-velocity (m/s)": number_text(float(f["k_velocity"].median()))
                    if len(f)
                    else "-",
                    "median fuel (kg)": number_text(float(f["fuel_used"].median()), ".1f")
                    if len(f)
                    else "-",
                }
            )
    return pd.DataFrame(rows).set_index("episodes")


def experiments_text(summary: Mapping[str, Any], dt: float) -> str:
    """The experiments' results in sentences."""
    n = len(summary["experiment_episodes"])
    tr = [r for r in summary["experiments"] if r["experiment"] == "tracker"]
    parts = []
    if tr:
        parts.append(
            f"The demonstrations' tracker lands {sum(r['landed'] for r in tr)} of the {n} "
            "episodes from their own initial states and disturbances: the landing is "
            "physically possible."
        )
    for name, label in EXPERIMENTS.items():
        best = gap_stats.takeover_threshold(summary, name)
        if best is None:
            continue
        parts.append(
            f"*{label[:1].upper() + label[1:]}*: at best {pct(best[1], 0)} no longer "
            f"free-fall, from {best[0] * dt:g} s flown first."
        )
    r = pd.DataFrame(summary["rescue"])
    if not r.empty and (r["last_rescued_step"] >= 0).any():
        ok = r[r["last_rescued_step"] >= 0]
        share = ok["last_rescued_step"] / ok["failure_steps"]
        parts.append(
            f"A new plan still lands after the agent has flown a median "
            f"{ok['last_rescued_step'].median() * dt:.0f} s of episodes that last a median "
            f"{ok['failure_steps'].median() * dt:.0f} s ({pct(float(share.median()), 0)} of "
            "the way)."
        )
        best = gap_stats.takeover_threshold(summary, "takeover")
        if best is not None and best[1] > 0 and best[0] < ok["last_rescued_step"].median():
            parts.append(
                f"So the free fall is decided in the first {best[0] * dt:g} s, when the agent "
                "chooses its first actions, but it stays recoverable for much longer: the agent "
                "never corrects it."
            )
        nr = r[r["kinematic_no_return_step"] >= 0]
        if len(nr):
            parts.append(
                "Full k thrust alone (the mass falling as it burns) could stop the descent until "
                f"a median {nr['kinematic_no_return_step'].median() * dt:.0f} s, near where "
                f"the rescue stops working (a median {ok['first_lost_step'].median() * dt:.0f} "
                "s)."
            )
    return " ".join(parts)


def bulk_text(summary: Mapping[str, Any], v_lim: float) -> str:
    """The bulk against the paper, the demonstrations and eqs 19-24, in sentences."""
    b = summary["bulk"]
    ak, dk = b["agent"]["k_velocity"], b["demos"]["k_velocity"]
    pk = b["paper"]["k_velocity"]["median"]
    text = (
        f"A lander that follows eqs 19-24 exactly touches down at {b['target_touchdown']:g} "
        f"m/s (its speed falls towards it at {b['target_slope']:.3f} m/s per metre of "
        f"altitude near the ground, and is {-b['target_gates']['switch']:.2f} m/s just "
        f"below the {b['gates_m']['switch']:g} m switch). The paper's median, {pk:g} m/s, "
        f"is {'slower' if abs(pk) < abs(b['target_touchdown']) else 'faster'} than that; our "
        f"demonstrations' median is {number_text(dk.get('median'))} m/s and the agent's "
        f"{number_text(ak.get('median'))} m/s."
    )
    if b.get("agent_within_v_lim") is not None:
        text += (
            f" {pct(b['agent_within_v_lim'], 0)} of the agent's non-failing touchdowns are "
            f"within the {v_lim:g} m/s speed limit of eq 18's landing bonus."
        )
    return text
