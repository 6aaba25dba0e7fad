"""Tables of the book that set our numbers beside the paper's (built from stage artifacts).

Each function reads a current stage through :mod:`lander.experiments` and returns a
DataFrame with an ``ours`` and a ``paper`` column, so the notebooks only display them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lander import artifacts, paper
from lander.config import Config
from lander.experiments import load_pareto, require_current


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
    table["share of 2 GB"] = [f"{100 * b / jetson:.3f} %" for b in table["bytes"]]
    return table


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


def eq9_matrix_table(cfg: Config) -> pd.DataFrame:
    """Properties of the equation 9 matrix A = beta0 (H^T T)^+ of the selected agent and A
    seed: its rank (at most m = 147 of N~ = 300), how far from symmetric it is, and the
    extreme real parts of its eigenvalues (an RLS inverse covariance would be symmetric
    positive definite and of full rank)."""
    from lander.experiments import _make_agent, _qnet_path, load_selection

    sel = load_selection(cfg)
    agent = _make_agent(
        cfg,
        _qnet_path(cfg, sel["best_agent"], None),
        str(require_current(cfg, "demos")),
        sel["best_init_seed"],
        sel["best_agent"],
    )
    A = np.asarray(agent.A, dtype=np.float64)
    eig = np.linalg.eigvals(A).real
    rows = {
        "shape": f"{A.shape[0]} x {A.shape[1]}",
        "numerical rank": int(np.linalg.matrix_rank(A)),
        "||A - A^T|| / ||A|| (Frobenius)": float(np.linalg.norm(A - A.T) / np.linalg.norm(A)),
        "smallest real part of an eigenvalue": float(eig.min()),
        "largest real part of an eigenvalue": float(eig.max()),
        "initialisation": cfg.eqlm.init,
    }
    return pd.DataFrame({"value": pd.Series(rows, dtype=object)})


def variant_table(cfg: Config) -> pd.DataFrame:
    """Medians of the offline-updating run and of the offline- and online-updated agents
    under the paper's A initialisation (stages ``offline``/``evaluate``) beside the other
    initialisation (stage ``variant``), on the same episodes."""
    from lander.experiments import load_records, variant_init

    ours = {
        "offline_updating": load_records(cfg, "offline"),
        "offline_updated": None,
        "online_updated": None,
    }
    ev = load_records(cfg, "evaluate")
    for agent in ("offline_updated", "online_updated"):
        ours[agent] = ev[ev["agent"] == agent]
    var = load_records(cfg, "variant")
    metrics = ["reward", "ij_position", "ij_velocity", "k_velocity", "fuel_used"]
    rows = []
    for agent, df in ours.items():
        for init, d in ((cfg.eqlm.init, df), (variant_init(cfg), var[var["agent"] == agent])):
            row = {"agent": agent, "init": init, "episodes": len(d)}
            row.update(
                {f"median {m}": float(np.median(d[m])) if len(d) else np.nan for m in metrics}
            )
            row["median |k_velocity|"] = (
                float(np.median(np.abs(d["k_velocity"]))) if len(d) else np.nan
            )
            rows.append(row)
    return pd.DataFrame(rows).set_index(["agent", "init"]).drop(columns="median k_velocity")
