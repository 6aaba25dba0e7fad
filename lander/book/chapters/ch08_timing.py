"""Chapter 8 (timing): the histogram of the online update times (the paper's Figure 11) and
the tables of the timings, the hardware and the memories."""

from __future__ import annotations

import textwrap
from functools import partial

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lander import artifacts, paper
from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    stamp,
)
from lander.config import Config
from lander.pipeline.stages import load_pareto, require_current

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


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
    return stamp(fig, scale_note)


def timing_table(cfg: Config) -> pd.DataFrame:
    """Figure 11's numbers: our timed online updates beside the paper's Jetson Nano."""
    d = require_current(cfg, "timing")
    times = artifacts.load_npz(d / "timing.npz")
    total, algebra = times["total_s"], times["algebra_s"]
    pair = load_pareto(cfg)["selected"]
    dt = cfg.env.dt
    sc = paper.SCALARS
    lo, hi = (sc[f"fig11.typical_update_time_{b}"].value for b in ("low", "high"))
    rows = {
        "updates timed": (len(total), int(sc["fig11.n_updates"].value)),
        "median (s)": (f"{np.median(total):.5f}", f"most in {lo:g}-{hi:g}"),
        "99th percentile (s)": (f"{np.quantile(total, 0.99):.5f}", "not stated"),
        "maximum (s)": (f"{total.max():.5f}", f"{sc['fig11.max_update_time'].value:g}"),
        f"updates longer than the {dt:g} s sampling time": (
            int((total > dt).sum()),
            int(sc["fig11.n_updates_over_sampling_time"].value),
        ),
        "median of eqs 12-14 alone (s)": (f"{np.median(algebra):.5f}", "not stated"),
        "(minibatch, steps per update)": (
            f"({pair['minibatch']}, {pair['steps_per_update']})",
            "(80, 4)",
        ),
    }
    return pd.DataFrame(rows, index=["ours", "paper (Jetson Nano)"]).T


def hardware_table(cfg: Config) -> pd.DataFrame:
    """The machine that timed our updates beside the paper's Jetson Nano 2 GB."""
    summary = artifacts.load_json(require_current(cfg, "timing") / "summary.json")
    hw = summary.get("hardware", {})
    sc = paper.SCALARS
    rows = {
        "CPU": (hw.get("cpu", "unknown"), f"ARM A57 at {sc['sec3_3.cpu_clock'].value / 1e9:g} GHz"),
        "cores": (hw.get("cores", "unknown"), int(sc["sec3_3.cpu_cores"].value)),
        "threads used": (summary.get("threads", "unknown"), "not stated"),
        "architecture": (hw.get("machine", "unknown"), "aarch64"),
        "GPU": (
            "none used" if cfg.run.device == "cpu" else cfg.run.device,
            f"{int(sc['sec3_3.gpu_cores'].value)}-core Maxwell",
        ),
        "precision": (summary.get("dtype", "unknown"), "not stated (TensorFlow: float32)"),
    }
    return pd.DataFrame(rows, index=["ours", "paper (Jetson Nano 2 GB)"]).T


def memory_table(cfg: Config) -> pd.DataFrame:
    """Bytes of the onboard state (A, beta, memories, network, feature cache) against the
    Jetson Nano's 2 GB."""
    summary = artifacts.load_json(require_current(cfg, "timing") / "summary.json")
    memory = pd.Series(summary.get("memory_bytes", {}), dtype=float)
    jetson = paper.SCALARS["sec3_3.memory"].value * 1e9
    table = pd.DataFrame({"bytes": memory, "MB": memory / 1e6})
    table.loc["total"] = table.sum()
    if "cached_features" in table.index:
        table.loc["total without the cache"] = table.loc["total"] - table.loc["cached_features"]
    table["share of 2 GB (%)"] = [100 * b / jetson for b in table["bytes"]]
    table.index = pd.Index([MEMORY_NAMES.get(k, k) for k in table.index], name="onboard state")
    return table


#: Reader names of the parts of the onboard state (EQLMAgent.memory_bytes).
MEMORY_NAMES = {
    "A": "A-dagger (the EQLM matrix)",
    "beta": "output weights β",
    "cached_features": "cache of final hidden-layer outputs",
    "memories": "demonstration and random-action memories",
    "network": "Q-network",
}
