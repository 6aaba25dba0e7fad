"""Tables of the book that set our numbers beside the paper's (built from stage artifacts).

Each function reads a current stage through :mod:`lander.pipeline.stages` and returns a
DataFrame with an ``ours`` and a ``paper`` column, so the notebooks only display them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lander import artifacts, paper
from lander.book.layout import Code, Named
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
    # no-break spaces: a median and its SD stay on one line
    return f"{np.median(x):.2f}\u00a0±\u00a0{np.std(x, ddof=1) if len(x) > 1 else 0.0:.2f}"


def _put_median_sd(row: dict, name: str, x: pd.Series, numbers: bool) -> None:
    """``row[name]`` = "median ± SD" of ``x``, or with ``numbers`` the two values in the
    columns "name: median" and "name: SD" (for the table's CSV file)."""
    if not numbers:
        row[name] = _median_sd(x)
        return
    x = x.dropna()
    row[f"{name}: median"] = float(np.median(x)) if len(x) else np.nan
    row[f"{name}: SD"] = float(np.std(x, ddof=1)) if len(x) > 1 else np.nan


def init_study_table(cfg: Config, *, numbers: bool = False) -> pd.DataFrame:
    """The initialisation study side by side (beyond the paper): per A variant (its name
    in code font: the value of ``eqlm.init`` that selects it) and protocol (offline updates
    carried; online from the variant's start), the terminal median ± SD of Table 5's
    metrics (with ``numbers``, the median and SD in columns of their own), landings,
    diverged episodes, the rank of A kept and ||beta||_F, ||A||_F at the start and their
    largest values over the updates."""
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
            row = {"variant": Code(v), "protocol": protocol, "episodes": len(g)}
            for name, col in _TERMINAL:
                _put_median_sd(row, name, ok[col], numbers)
            row |= {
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


#: Table 5's terminal metrics with their units, and their columns in the records.
_TERMINAL = (
    ("reward", "reward"),
    ("ij-position (m)", "ij_position"),
    ("ij-velocity (m/s)", "ij_velocity"),
    ("k-velocity (m/s)", "k_velocity"),
    ("fuel (kg)", "fuel_used"),
)


def a_seed_table(cfg: Config) -> pd.DataFrame:
    """Spread of the selection score over the best agent's A seeds, per A variant (the
    study's ``a_seeds`` x ``seed_episodes`` online episodes; lower scores are better)."""
    summary = artifacts.load_json(require_current(cfg, "init-study") / "study.json")
    rows = {}
    for v, scores in summary["a_seed_scores"].items():
        x = np.asarray(scores, dtype=float)
        finite = x[np.isfinite(x)]
        rows[Code(v)] = {
            "A seeds": len(x),
            "best": float(finite.min()) if finite.size else np.nan,
            "median": float(np.median(x)),
            "worst": float(x.max()),
            "worst - best": float(x.max() - finite.min()) if finite.size else np.nan,
            "diverged seeds": int((~np.isfinite(x)).sum()),
        }
    out = pd.DataFrame(rows).T
    out.index.name = "variant"
    return out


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


def recommendation_table(rec: dict[str, object]) -> pd.DataFrame:
    """The scores behind :func:`study_recommendation`, one row per variant."""
    out = pd.DataFrame(rec["scores"]).T
    out.index = pd.Index([Code(v) for v in out.index], name="variant")
    return out.rename(columns={"diverged": "diverged episodes", "updates": "updates weights"})


def variants_table() -> pd.DataFrame:
    """The variants of the study: the name (the value of ``eqlm.init``) and what it is."""
    from lander.pipeline.study import STUDY_LABELS

    return pd.DataFrame(
        {"what it is": list(STUDY_LABELS.values())},
        index=pd.Index([Code(v) for v in STUDY_LABELS], name="variant"),
    )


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
    out = pd.DataFrame({Code(variant): pd.Series(rows, dtype=object)})
    out.index.name = "check"
    return out


# ---------------------------------------------------------------------------------------
# Chapter 1: the environment
# ---------------------------------------------------------------------------------------


def thrust_levels_table(cfg: Config) -> pd.DataFrame:
    """Thrust levels per axis (:mod:`lander.sim.env`), ours beside the paper's counts."""
    from lander.sim.env import LEVELS_I, LEVELS_J, LEVELS_K

    levels = (LEVELS_I, LEVELS_J, LEVELS_K)
    return pd.DataFrame(
        {
            "levels (ours)": [len(lv) for lv in levels],
            "levels (paper)": [paper.SCALARS[f"sec3_1.n_actions_{a}"].value for a in "ijk"],
            "thrust of each level (kN)": [
                ", ".join(f"{v / 1000:.2f}" for v in lv) for lv in levels
            ],
        },
        index=pd.Index(["i", "j", "k"], name="axis"),
    )


def action_excerpt_table(actions: tuple[int, ...] = (0, 1, 2, 3, 72, 73, 74, 144, 145, 146)):
    """The thrust per axis (kN) of a few actions of the action table."""
    from lander.sim.env import THRUST_TABLE

    out = pd.DataFrame(
        THRUST_TABLE[list(actions)] / 1000, columns=["F_i (kN)", "F_j (kN)", "F_k (kN)"]
    )
    out.index = pd.Index(list(actions), name="action a")
    return out


#: Reader names of Table 1's variables (lander.paper.table1's index).
TABLE1_NAMES = {
    "i_position": "i-position",
    "j_position": "j-position",
    "k_position": "k-position (altitude)",
    "i_velocity": "i-velocity",
    "j_velocity": "j-velocity",
    "k_velocity": "k-velocity",
    "mass": "mass",
}


def table1_table(cfg: Config) -> pd.DataFrame:
    """Table 1: the ranges of the uniform initial state, the paper's beside ours
    (``env.init_low``, ``env.init_high``), each variable named with its unit."""
    t1 = paper.table1()
    out = pd.DataFrame(
        {
            "paper min": t1["min"].to_numpy(),
            "ours min": np.asarray(cfg.env.init_low, dtype=float),
            "paper max": t1["max"].to_numpy(),
            "ours max": np.asarray(cfg.env.init_high, dtype=float),
        },
        index=pd.Index(
            [f"{TABLE1_NAMES.get(v, v)} ({u})" for v, u in zip(t1.index, t1["unit"], strict=True)],
            name="initial state",
        ),
    )
    out["|ours - paper|, both ends"] = (out["ours min"] - out["paper min"]).abs() + (
        out["ours max"] - out["paper max"]
    ).abs()
    return out


def constants_table(cfg: Config) -> pd.DataFrame:
    """The constants of section 3.1 and equations 18-26, the paper's
    (:data:`lander.paper.SCALARS`) beside this preset's config."""
    e = cfg.env
    constants = [
        ("gravity, k (N/kg)", "sec3_1.gravity_k", e.gravity),
        ("I_sp (s)", "sec3_1.isp", e.isp),
        ("g_0 (N/kg)", "sec3_1.g0", e.g0),
        ("sampling time (s)", "sec3_1.dt", e.dt),
        ("F_i max (N)", "sec3_1.f_max_i", e.thrust_max[0]),
        ("F_j max (N)", "sec3_1.f_max_j", e.thrust_max[1]),
        ("F_k max (N)", "sec3_1.f_max_k", e.thrust_max[2]),
        ("disturbance SD (N)", "sec3_1.disturbance_sd", e.disturbance_std),
        ("disturbance interval (steps)", "sec3_1.disturbance_interval", e.disturbance_period),
        ("α (weight of the velocity error)", "eq18.alpha", e.alpha),
        ("β (weight of the thrust)", "eq18.beta", e.beta),
        ("η (reward per step)", "eq18.eta", e.eta),
        ("κ (landing bonus)", "eq18.kappa", e.kappa),
        ("x_lim (m)", "eq18.x_lim", e.x_lim),
        ("v_lim (m/s)", "eq18.v_lim", e.v_lim),
        ("r_z threshold (m, read as altitude)", "eq18.r_z_threshold", e.landing_altitude),
        ("v_0 (m/s)", "eq20.v0", e.v0),
        ("switch altitude (m)", "eq22.target_altitude", e.switch_altitude),
        ("v-hat k offset above (m/s)", "eq23.v_offset_high", e.v_hat_offset_high),
        ("v-hat k offset below (m/s)", "eq23.v_offset_low", e.v_hat_offset_low),
        ("τ above (s)", "eq24.tau_high", e.tau_high),
        ("τ below (s)", "eq24.tau_low", e.tau_low),
    ] + [
        (f"s_scale of {n}", f"eq26.s_scale_{n}", s)
        for n, s in zip(("x_i", "x_j", "x_k", "v_i", "v_j", "v_k", "m"), e.state_scale, strict=True)
    ]
    out = pd.DataFrame(
        [
            {
                "quantity": q,
                "paper": paper.SCALARS[k].value,
                "ours": float(v),
                "where in the paper": paper.SCALARS[k].ref,
            }
            for q, k, v in constants
        ]
    ).set_index("quantity")
    out.insert(2, "difference", out["ours"] - out["paper"])
    return out


def _split_doc(doc: str) -> tuple[str, str]:
    """A config field's docstring as (what it sets, why): the first clause, up to its first
    colon or full stop, and the rest."""
    cuts = [i for i in (doc.find(": "), doc.find(". ")) if i >= 0]
    if not cuts:
        return doc.strip().rstrip("."), ""
    i = min(cuts)
    rest = doc[i + 2 :].strip()
    return doc[:i].strip(), rest[:1].upper() + rest[1:]


def choices_table(cfg: Config) -> pd.DataFrame:
    """Every setting where the paper is silent (:func:`lander.config.documented_choices`):
    what it sets with its config key below it (in code font: the name to override it
    with, ``--set KEY=VALUE``), its value in this preset and why, from the field's
    docstring."""
    from lander.config import documented_choices

    rows = []
    for c in documented_choices(cfg):
        what, why = _split_doc(c["doc"])
        value = c["value"]
        rows.append(
            {
                "setting and config key": Named(what, c["key"]),
                "value": value if isinstance(value, int | float | str) else str(value),
                "why": why or "-",
            }
        )
    return pd.DataFrame(rows).set_index("setting and config key")


# ---------------------------------------------------------------------------------------
# Chapter 2: the demonstrations
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Chapter 3: pretraining
# ---------------------------------------------------------------------------------------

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
    (:func:`lander.book.report.long_pretrain_claims`), one row per seed; empty when none
    has finished."""
    from lander.book.report import long_pretrain_claims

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


# ---------------------------------------------------------------------------------------
# Chapter 6: offline and online updates
# ---------------------------------------------------------------------------------------


def protocol_table(cfg: Config) -> pd.DataFrame:
    """The protocol of section 4.3: the agent, A seed and pair selected in chapters 4-5
    and the number of offline and evaluation episodes, ours beside the paper's."""
    from lander.pipeline.stages import load_pareto, load_records, load_selection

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
