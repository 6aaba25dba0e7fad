"""Tables of the book that set our numbers beside the paper's (built from stage artifacts).

Each function reads a current stage through :mod:`lander.pipeline.stages` and returns a
DataFrame with an ``ours`` and a ``paper`` column, so the notebooks only display them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lander import artifacts, paper
from lander.config import Config
from lander.pipeline.stages import load_pareto, require_current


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
    from lander.pipeline.stages import _qnet_path, load_selection, make_agent

    sel = load_selection(cfg)
    agent = make_agent(
        cfg,
        _qnet_path(cfg, sel["best_agent"], None),
        str(require_current(cfg, "demos")),
        agent_seed=sel["best_agent"],
        init_seed=sel["best_init_seed"],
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


def _median_sd(x: pd.Series) -> str:
    x = x.dropna()
    if x.empty:
        return "-"
    return f"{np.median(x):.2f} ± {np.std(x, ddof=1) if len(x) > 1 else 0.0:.2f}"


def init_study_table(cfg: Config) -> pd.DataFrame:
    """The initialisation study side by side (beyond the paper): per A variant and
    protocol (offline updates carried; online from the variant's start), the terminal
    median ± SD of Table 5's metrics, landings, diverged episodes, the rank of A kept and
    ||beta||_F, ||A||_F at the start and their largest values over the updates."""
    from lander.pipeline.stages import load_records
    from lander.pipeline.study import STUDY_VARIANTS

    d = require_current(cfg, "init-study")
    info = artifacts.load_json(d / "study.json")["variants"]
    df = load_records(cfg, "init-study", include_diverged=True)
    rows = []
    for v in STUDY_VARIANTS:
        for protocol in ("offline", "online"):
            g = df[(df["variant"] == v) & (df["protocol"] == protocol)]
            ok = g[g["end_reason"] != "diverged"]
            vi = info[v]
            row = {
                "variant": v,
                "protocol": protocol,
                "episodes": len(g),
                "reward": _median_sd(ok["reward"]),
                "ij-position (m)": _median_sd(ok["ij_position"]),
                "ij-velocity (m/s)": _median_sd(ok["ij_velocity"]),
                "k-velocity (m/s)": _median_sd(ok["k_velocity"]),
                "fuel (kg)": _median_sd(ok["fuel_used"]),
                "landed": int(ok["landed"].sum()),
                "diverged": int(len(g) - len(ok)),
                "rank of A": vi.get("rank", "-"),
                "||A||_F start": vi.get("A_norm_fro", np.nan),
                "||A||_F max": float(g["A_norm_max"].max()) if "A_norm_max" in g else np.nan,
                "||beta||_F start": vi.get("beta0_norm_fro", np.nan),
                "||beta||_F max": (
                    float(g["beta_norm_max"].max()) if "beta_norm_max" in g else np.nan
                ),
            }
            rows.append(row)
    return pd.DataFrame(rows).set_index(["variant", "protocol"])


def a_seed_table(cfg: Config) -> pd.DataFrame:
    """Spread of the selection score over the best agent's A seeds, per A variant (the
    study's ``a_seeds`` x ``seed_episodes`` online episodes; lower scores are better)."""
    summary = artifacts.load_json(require_current(cfg, "init-study") / "study.json")
    rows = {}
    for v, scores in summary["a_seed_scores"].items():
        x = np.asarray(scores, dtype=float)
        finite = x[np.isfinite(x)]
        rows[v] = {
            "A seeds": len(x),
            "best": float(finite.min()) if finite.size else np.nan,
            "median": float(np.median(x)),
            "worst": float(x.max()),
            "worst - best": float(x.max() - finite.min()) if finite.size else np.nan,
            "diverged seeds": int((~np.isfinite(x)).sum()),
        }
    return pd.DataFrame(rows).T


def study_recommendation(cfg: Config) -> dict[str, object]:
    """The A variant a user should pick, by a stated rule applied to the study: among the
    updating variants with no diverged episode, the lowest median selection score over the
    offline (carried) run; ties go to the earlier variant of ``STUDY_VARIANTS``."""
    from lander.pipeline.stages import load_records, run_score
    from lander.pipeline.study import STUDY_VARIANTS

    df = load_records(cfg, "init-study", include_diverged=True)
    scores = {}
    for v, spec in STUDY_VARIANTS.items():
        g = df[df["variant"] == v]
        diverged = int((g["end_reason"] == "diverged").sum())
        scores[v] = {
            "offline score": run_score(g[g["protocol"] == "offline"]),
            "online score": run_score(g[g["protocol"] == "online"]),
            "diverged": diverged,
            "updates": spec is not None,
        }
    eligible = [v for v, r in scores.items() if r["updates"] and r["diverged"] == 0]
    pick = min(eligible, key=lambda v: scores[v]["offline score"]) if eligible else None
    rule = (
        "among the variants that update and never diverged, the lowest median selection "
        "score (the select stage's rule) over the offline run"
    )
    fixed = scores.get("fixed", {}).get("offline score", np.nan)
    beats_fixed = bool(pick is not None and scores[pick]["offline score"] < fixed)
    return {"pick": pick, "rule": rule, "scores": scores, "beats_fixed": beats_fixed}


def closed_form_check(cfg: Config, variant: str, n_updates: int = 100) -> pd.DataFrame:
    """Equations 12-14 run ``n_updates`` times on the selected agent's own minibatches
    (memory samples, targets from its current weights) from the study variant's equation 9
    matrix, beside the closed form ``L (I + R^T C_t L)^-1 R^T``: their largest relative
    difference, the rank of A, and how much of the change of beta lies outside the column
    space of L (zero in exact arithmetic)."""
    from lander.learn.eqlm import algebra as alg
    from lander.pipeline.stages import _qnet_path, _selected, make_agent
    from lander.pipeline.study import study_config

    vcfg = study_config(cfg, variant)
    s = _selected(cfg, None)
    agent = make_agent(
        vcfg,
        _qnet_path(cfg, s["agent_seed"], None),
        str(require_current(cfg, "demos")),
        agent_seed=s["agent_seed"],
        init_seed=s["init_seed"],
    )
    # the initialisation batch, redrawn with the agent's own Generator seed
    agent.rng = np.random.default_rng([s["agent_seed"], s["init_seed"]])
    d, r = agent._sample(vcfg.eqlm.k0_demo, vcfg.eqlm.k0_random)
    h = np.concatenate([d[0], r[0]])
    T = agent._targets(
        h,
        np.concatenate([d[1], r[1]]),
        np.concatenate([d[2], r[2]]),
        np.concatenate([d[3], r[3]]).astype(agent.dtype),
        np.concatenate([d[4], r[4]]),
    )
    L, R = alg.eq9_factors(agent.beta, h, T, vcfg.eqlm.pinv_rcond)
    A, beta0 = agent.A.copy(), agent.beta.copy()
    beta, C = beta0.copy(), np.zeros_like(A)
    k = vcfg.eqlm.minibatch
    for _ in range(n_updates):
        d, r = agent._sample(k // 2, k - k // 2)
        hb = np.concatenate([d[0], r[0]])
        agent.beta = beta
        Tb = agent._targets(
            hb,
            np.concatenate([d[1], r[1]]),
            np.concatenate([d[2], r[2]]),
            np.concatenate([d[3], r[3]]).astype(agent.dtype),
            np.concatenate([d[4], r[4]]),
        )
        A, beta = alg.update(A, beta, hb, Tb, cond_warn=None)
        C += hb.T @ hb
    closed = alg.lowrank_closed_form(L, R, C)
    Q, _ = np.linalg.qr(L)
    change = beta - beta0
    outside = np.linalg.norm(change - Q @ (Q.T @ change)) / max(np.linalg.norm(change), 1e-300)
    rows = {
        "updates": n_updates,
        "rank of L (singular values kept)": L.shape[1],
        "numerical rank of A after the updates": int(
            np.linalg.matrix_rank(A, tol=1e-9 * np.abs(A).max())
        ),
        "max |A_recursion - A_closed| / max |A|": float(np.abs(A - closed).max() / np.abs(A).max()),
        "||change of beta outside span(L)|| / ||change||": float(outside),
        "||A||_2 at the start": float(np.linalg.norm(L @ R.T, 2)),
        "||A||_2 after the updates": float(np.linalg.norm(A, 2)),
    }
    return pd.DataFrame({variant: pd.Series(rows, dtype=object)})


def long_agents_table(cfg: Config) -> pd.DataFrame:
    """The long pretraining seeds flown with fixed weights on the evaluation episodes of
    Table 5's pretrained row, beside the book's selected agent on the same episodes:
    median ± SD of the terminal metrics and landings."""
    from lander.pipeline.stages import load_records, load_selection

    long = artifacts.load_records(require_current(cfg, "pretrain-long") / "evaluation.npz")
    ev = load_records(cfg, "evaluate", include_diverged=True)
    best = load_selection(cfg)["best_agent"]
    groups = {
        f"book agent (seed {best}, {cfg.dqn.episodes:,} episodes)": ev[ev["agent"] == "pretrained"]
    }
    for s, g in long.groupby("agent_seed"):
        groups[f"long seed {int(s)} ({cfg.long_pretrain.episodes:,} episodes)"] = g
    rows = {}
    for name, g in groups.items():
        rows[name] = {
            "episodes": len(g),
            "reward": _median_sd(g["reward"]),
            "ij-position (m)": _median_sd(g["ij_position"]),
            "ij-velocity (m/s)": _median_sd(g["ij_velocity"]),
            "k-velocity (m/s)": _median_sd(g["k_velocity"]),
            "fuel (kg)": _median_sd(g["fuel_used"]),
            "landed": int(g["landed"].sum()),
        }
    return pd.DataFrame(rows).T
