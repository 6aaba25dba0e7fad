"""Chapter 2 (the demonstrations): the demonstrations' figure beside the random actions, and
the tables of the two memories, their endings and the initial states."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from lander import artifacts
from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    field_of,
    stamp,
    target_along,
)
from lander.config import Config, EnvConfig
from lander.pipeline.stages import require_current

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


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
        states = np.asarray(field_of(run, "states"), dtype=float)
        thrusts = np.asarray(field_of(run, "thrusts"), dtype=float)
        t = np.arange(len(states)) * env_cfg.dt
        color = f"C{m_i}"
        axes[0, 0].plot(t, states[:, 2], color=color, label=method)
        err = np.linalg.norm(states[:, 3:6] - target_along(states, env_cfg), axis=1)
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
        rewards = [float(field_of(r, "total_reward", np.nan)) for r in rolls]
        fuels = [float(field_of(r, "fuel_used", np.nan)) for r in rolls]
        landed = [bool(field_of(r, "landed", False)) for r in rolls]
        hatches = ["" if ok else "//" for ok in landed]
        pos = x + (m_i - (len(methods) - 1) / 2) * width
        for ax, vals in ((axes[1, 0], rewards), (axes[1, 2], fuels)):
            bars = ax.bar(pos, vals, width, color=f"C{m_i}", label=method, edgecolor="0.2")
            for bar, hatch in zip(bars, hatches, strict=True):
                bar.set_hatch(hatch)
        terms = field_of(rolls[0], "reward_terms") or {}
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
    return stamp(fig, scale_note)


def _counts_text(counts: dict | None) -> str:
    """``{"time_limit": 3, "touchdown": 1}`` as "time limit 3, touchdown 1"."""
    if not counts:
        return "-"
    return ", ".join(f"{str(k).replace('_', ' ')} {v:,}" for k, v in counts.items())


def demo_memory_table(cfg: Config) -> pd.DataFrame:
    """The demonstration and random-action memories of this preset (``demo_stats.json``)."""
    stats = artifacts.load_json(require_current(cfg, "demos") / "demo_stats.json")
    d, r = stats["demonstrations"], stats["random"]
    rows = {
        "objective": d.get("objective"),
        "initial conditions attempted": d.get("attempted"),
        "plans solved": d.get("solved"),
        "tracked plans that landed (eq 18)": d.get("landed"),
        "success rate (landed / attempted)": d.get("success_rate"),
        "landing rate of solved plans": d.get("landing_rate_of_solved"),
        "demonstration transitions": d.get("transitions"),
        "mean episode reward of the landings": d.get("mean_reward_landed"),
        "mean fuel of the landings (kg)": d.get("mean_fuel_landed"),
        "mean solve time (s)": d.get("mean_solve_time"),
        "how the tracked plans ended": _counts_text(d.get("end_reasons")),
        "random-action transitions": r.get("transitions"),
        "random-action episodes": r.get("episodes"),
        "how the random-action episodes ended": _counts_text(r.get("end_reasons")),
    }
    out = pd.DataFrame({"ours": pd.Series(rows, dtype=object)})
    out.index.name = "memory"
    return out


#: Reader names of the per-demonstration columns of demo_stats.json.
_DEMO_COLUMNS = {
    "total_reward": "episode reward (eq 18)",
    "fuel_used": "fuel used (kg)",
    "ij_position": "ij-position (m)",
    "ij_velocity": "ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "steps": "steps",
}


def demo_terminal_table(cfg: Config) -> pd.DataFrame:
    """Terminal state and reward of every tracked plan: count, mean, median, minimum and
    maximum over the demonstrations (empty when none are recorded)."""
    stats = artifacts.load_json(require_current(cfg, "demos") / "demo_stats.json")
    per_demo = pd.DataFrame(stats["demonstrations"].get("per_demo", []))
    if not len(per_demo) or not set(_DEMO_COLUMNS) <= set(per_demo.columns):
        return pd.DataFrame()
    out = per_demo[list(_DEMO_COLUMNS)].describe().T[["count", "mean", "50%", "min", "max"]]
    out = out.rename(columns={"50%": "median", "min": "minimum", "max": "maximum"})
    out.index = pd.Index([_DEMO_COLUMNS[c] for c in out.index], name="over the demonstrations")
    return out


def initial_states_table(states: dict[str, np.ndarray]) -> pd.DataFrame:
    """Initial states (name to the 7 numbers of a state), one row each, every component
    named with its unit."""
    names = ["x_i (m)", "x_j (m)", "x_k (m)", "v_i (m/s)", "v_j (m/s)", "v_k (m/s)", "m (kg)"]
    out = pd.DataFrame(states, index=names).T
    out.index.name = "initial state"
    return out
