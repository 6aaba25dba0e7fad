"""Chapter 10 (what the paper leaves open): the ledger of the authors' choices, the objective
test's and the variants' tables and figures, and the pretraining curves of every variant
seed. The records and their grading are :mod:`lander.book.report.sensitivity_findings`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lander import paper
from lander.analysis import bellman_stats, gap_stats, objective_stats, sensitivity_stats
from lander.book.kit.figure_base import stamp
from lander.book.report.sensitivity_findings import PAPER_IJ_SD, pct_text, sd_without_free_falls
from lander.book.report.variant_records import BASELINE, LengthRecords, baseline_range
from lander.choices import VARIANTS, ledger_rows
from lander.config import Config


def group_label(failed: bool) -> str:
    """The name of a group of flights: the free falls or the other flights."""
    return bellman_stats.FREE_FALL if failed else bellman_stats.BULK


#: The paper's pretrained agent (Table 5 medians), beside each variant's bulk.
PAPER_BULK = {k: v.median for k, v in paper.TABLE5["Pretrained"].items()}


#: The paper's last-100 mean reward of its best pretrained agent (section 4.1).
PAPER_LAST100 = paper.get_claim("sec4_1.best_pretrained_last100_mean_reward").value


def ledger_table(cfg: Config) -> pd.DataFrame:
    """The ledger of silent choices (:data:`lander.choices.LEDGER`) with ``cfg``'s values."""
    return pd.DataFrame(ledger_rows(cfg))


def objective_display(table: pd.DataFrame) -> pd.DataFrame:
    """The objective table as the page shows it."""
    rows = []
    for _, r in table.iterrows():
        rows.append(
            {
                "Length (episodes)": f"{r['episodes']:,}",
                "Agent": r["agent"],
                "Part": r["part"],
                "Free falls": int(r["n"]),
                "Beaten by a landing controller": f"{r['beaten_k']} "
                f"({pct_text(r['beaten_rate'])}; "
                f"{pct_text(r['beaten_low'])}-{pct_text(r['beaten_high'])})"
                if r["n"]
                else "-",
                "Mean gain": _num(r["mean_gain"], 2),
                "Mean max_a Q": _num(r["mean_q_max"], 2),
                "Mean earned": _num(r["mean_agent"], 2),
                "Verdict": r["verdict"],
            }
        )
    return pd.DataFrame(rows)


def _label(variant: str) -> str:
    return variant if variant == BASELINE else f"{variant}: {VARIANTS[variant].title}"


def _per_seed(values: Any, fmt) -> str:
    return "; ".join(fmt(v) for v in values)


def objective_by_variant(table: pd.DataFrame) -> pd.DataFrame:
    """The objective test's body table: one row per length and variant, its seeds side by
    side (free falls, how many a landing controller beats, the first-state over-estimate)
    and the verdict of the seeds' free falls pooled (:func:`lander.analysis.objective_stats.
    verdict`); the per-seed and per-region rows are :func:`objective_display`'s."""
    rows = []
    whole = table[table["part"] == "all"]
    for (episodes, variant), g in whole.groupby(["episodes", "variant"], sort=False):
        k, n = int(g["beaten_k"].sum()), int(g["n"].sum())
        rows.append(
            {
                "Length (episodes)": f"{episodes:,}",
                "Variant": _label(variant),
                "Seeds": ", ".join(str(int(x)) for x in g["seed"]),
                "Free falls per seed": _per_seed(g["n"], lambda x: f"{int(x)}"),
                "Beaten by a landing controller": _per_seed(
                    zip(g["beaten_k"], g["n"], strict=True), lambda t: f"{int(t[0])}/{int(t[1])}"
                ),
                "First-state over-estimate": _per_seed(g["q_bias"], lambda x: _num(x, 2)),
                "Verdict (seeds pooled)": objective_stats.verdict(k, n) if n else "no free fall",
            }
        )
    return _baseline_first(pd.DataFrame(rows))


def controller_summary(lengths: list[LengthRecords]) -> pd.DataFrame:
    """The controllers' body table: one row per continuing controller from the first state
    of every baseline free fall, the lengths side by side (share beating the agent, share
    landed); every branch step is :func:`controller_display`'s."""
    full = controller_display(lengths)
    if not len(full):
        return full
    first = full[full["Branch step"] == 0]
    keys = ["Controller", "Gain (1/s) or brake steps"]
    out = None
    for n, g in first.groupby("Length (episodes)", sort=True):
        part = g.set_index(keys)[["Free falls", "Share beating the agent", "Share landed"]]
        part = part.rename(columns=lambda c, n=n: f"{c} ({n:,} episodes)")
        out = part if out is None else out.join(part, how="outer")
    out = out.reset_index()
    for c in out.columns:
        if c.startswith("Share"):
            out[c] = out[c].map(lambda x: "-" if pd.isna(x) else pct_text(x))
    return out


def variants_by_variant(agents: pd.DataFrame, verdicts: pd.DataFrame) -> pd.DataFrame:
    """The variants' body table: one row per length and variant, its seeds side by side
    (free falls of 1,000, the bulk's median fuel and touchdown k-velocity), with its
    verdict in words and the smallest change its seeds could show; every seed's row with
    its intervals is :func:`variants_display`'s."""
    said = {}
    if len(verdicts):
        said = {(int(r["episodes"]), r["variant"]): r for _, r in verdicts.iterrows()}
    rows = []
    for (episodes, variant), g in agents.groupby(["episodes", "variant"], sort=False):
        v = said.get((int(episodes), variant))
        base = variant == BASELINE
        rows.append(
            {
                "Length (episodes)": f"{episodes:,}",
                "Variant": _label(variant),
                "Seeds": ", ".join(str(int(x)) for x in g["seed"]),
                "Free falls of 1,000 per seed": _per_seed(
                    g["ff_all_k"] * 1000 / g["ff_all_n"], lambda x: f"{x:.0f}"
                ),
                "Bulk fuel (kg)": _per_seed(g["bulk_fuel_used"], lambda x: _num(x, 0)),
                "Bulk k-velocity (m/s)": _per_seed(g["bulk_k_velocity"], lambda x: _num(x, 2)),
                "Verdict": "the range the variants are judged against"
                if base
                else (v["verdict"] if v is not None else "not yet judged"),
                "Reruns at 10,000": "-"
                if base or v is None
                else ("yes" if v["qualifies"] else "no"),
            }
        )
    return _baseline_first(pd.DataFrame(rows))


def _baseline_first(df: pd.DataFrame) -> pd.DataFrame:
    """Rows in reading order: per length, the baseline, then the variants as
    :data:`lander.choices.VARIANTS` lists them."""
    if not len(df):
        return df
    order = {name: i for i, name in enumerate(VARIANTS)}
    names = df["Variant"].str.split(":").str[0]
    key = pd.DataFrame(
        {
            "n": df["Length (episodes)"].str.replace(",", "").astype(int),
            "v": names.map(lambda x: -1 if x == BASELINE else order.get(x, len(order))),
        }
    )
    return df.loc[key.sort_values(["n", "v"], kind="stable").index].reset_index(drop=True)


def crash_weight_sentence(lengths: list[LengthRecords], gamma: float, dt: float) -> str:
    """How far the crash lies beyond the objective's horizon: the median steps from the
    first state to the end of a free fall (``dt``: the control step, s), and the weight
    gamma^(T - 1) its last reward (the crash) gets in the discounted return."""
    steps = []
    for x in lengths:
        o = x.objective
        if len(o):
            own = o[(o["variant"] == BASELINE) & (o["controller"] == "agent")]
            steps.append(own[own["branch_step"] == 0]["steps_to_go"].to_numpy())
    if not steps or not sum(len(s) for s in steps):
        return ""
    t = float(np.median(np.concatenate(steps)))
    return (
        f"A free fall ends a median {t:.0f} steps ({t * dt:.0f} s) after its first state: "
        f"its crash enters the discounted return with weight gamma^{t - 1:.0f} = "
        f"{gamma ** (t - 1):.1e}, so what decides the comparison is the shaped reward of "
        "eq 18 over the first seconds, which the landing controllers earn more of, not the "
        "crash."
    )


def controller_display(lengths: list[LengthRecords]) -> pd.DataFrame:
    """Each continuing controller pooled over the baseline agents of each length."""
    frames = []
    for x in lengths:
        if not len(x.objective):
            continue
        o = x.objective[x.objective["variant"] == BASELINE]
        c = objective_stats.controller_table(o)
        c.insert(0, "episodes", x.episodes)
        frames.append(c)
    if not frames:
        return pd.DataFrame()
    c = pd.concat(frames, ignore_index=True)
    c["param"] = c["param"].map(lambda p: "" if pd.isna(p) else f"{p:g}")
    return c.rename(
        columns={
            "episodes": "Length (episodes)",
            "branch_step": "Branch step",
            "controller": "Controller",
            "param": "Gain (1/s) or brake steps",
            "n": "Free falls",
            "discounted": "Mean discounted return",
            "undiscounted": "Mean return (eq 18)",
            "landed": "Share landed",
            "beats_agent": "Share beating the agent",
        }
    ).drop(columns=["variant"])


def objective_figure(lengths: list[LengthRecords], scale_note: str) -> Figure:
    """Per free fall of each baseline agent (branch step 0): the agent's own discounted
    return (x) against the best landing continuation's (y); above the diagonal the landing
    earns more of the agent's own objective."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    lo, hi = np.inf, -np.inf
    for i, x in enumerate(lengths):
        if not len(x.objective):
            continue
        t = objective_stats.episode_table(x.objective, x.flights, x.summary["region"])
        t = t[(t["variant"] == BASELINE) & (t["branch_step"] == 0)]
        for inside, marker in ((False, "o"), (True, "^")):
            s = t[t["in_region"] == inside]
            if not len(s):
                continue
            ax.scatter(
                s["agent"],
                s["best_landing"],
                s=14,
                marker=marker,
                color=f"C{i}",
                alpha=0.7,
                label=f"{x.episodes:,} episodes, {'in' if inside else 'outside'} the region",
            )
        vals = pd.concat([t["agent"], t["best_landing"]]).dropna()
        if len(vals):
            lo, hi = min(lo, float(vals.min())), max(hi, float(vals.max()))
    if np.isfinite(lo):
        ax.plot([lo, hi], [lo, hi], color="0.4", lw=1, label="equal")
    ax.set_xlabel("agent's own continuation: discounted return")
    ax.set_ylabel("best landing continuation: discounted return")
    ax.legend(loc="upper left", fontsize=8)
    return stamp(fig, scale_note)


def all_agents(lengths: list[LengthRecords]) -> pd.DataFrame:
    """Every (variant, seed) of every length, with its ``episodes`` and ``preset``."""
    frames = []
    for x in lengths:
        a = x.agents.copy()
        a.insert(0, "preset", x.preset)
        a.insert(0, "episodes", x.episodes)
        frames.append(a)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def has_variant_curves(lengths: list[LengthRecords]) -> bool:
    """Whether any variant seed has a pretraining curve to draw (finished or running)."""
    return any(len(x.curves) and (x.curves["variant"] != BASELINE).any() for x in lengths)


def curves_figure(lengths: list[LengthRecords], scale_note: str) -> Figure:
    """Mean pretraining reward per 100 episodes of each variant seed of the shortest
    length with variants, the baseline seeds in grey; dashed: a seed still training."""
    x = next(
        (x for x in lengths if len(x.curves) and (x.curves["variant"] != BASELINE).any()), None
    )
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 3.8), sharex=True)
    if x is None:
        return stamp(fig, scale_note)
    variants = [v for v in dict.fromkeys(x.curves["variant"]) if v != BASELINE]
    first_base = x.curves[x.curves["variant"] == BASELINE]["seed"].min()
    for (variant, seed), g in x.curves.groupby(["variant", "seed"], sort=False):
        mid = (g["start"] + g["stop"]) / 2
        base = variant == BASELINE
        style = dict(
            color="0.6" if base else f"C{variants.index(variant)}",
            lw=1.0 if base else 1.6,
            ls="--" if bool(g["partial"].iloc[0]) else "-",
            label=("baseline seeds" if seed == first_base else None)
            if base
            else f"{variant} seed {seed}",
        )
        a1.plot(mid, g["reward"], **style)
        a2.plot(mid, 100 * g["free_fall"], **{**style, "label": None})
    a1.set_ylabel("mean reward per 100 episodes (eq 18)")
    a2.set_ylabel("free falls per 100 training episodes (%)")
    for ax in (a1, a2):
        ax.set_xlabel(f"pretraining episode ({x.episodes:,} per seed)")
    a1.legend(loc="lower right", fontsize=7)
    return stamp(fig, scale_note)


def variants_display(agents: pd.DataFrame) -> pd.DataFrame:
    """The per-(variant, seed) table as the page shows it, the paper's values last."""
    rows = []
    for _, r in agents.iterrows():
        v = r["variant"]
        rows.append(
            {
                "Length (episodes)": f"{r['episodes']:,}",
                "Variant": v if v == BASELINE else f"{v}: {VARIANTS[v].title}",
                "Seed": int(r["seed"]),
                "Last-100 reward": _num(r["reward_last100"], 1),
                "Free fall, all": _rate(r, "ff_all"),
                "Free fall, in the region": _rate(r, "ff_region"),
                "Bulk k-velocity (m/s)": _num(r["bulk_k_velocity"], 2),
                "Bulk fuel (kg)": _num(r["bulk_fuel_used"], 1),
                "Bulk ij-position (m)": _num(r["bulk_ij_position"], 2),
            }
        )
    rows.append(
        {
            "Length (episodes)": "10,000",
            "Variant": "paper (Table 5, pretrained; section 4.1)",
            "Seed": "best of 32",
            "Last-100 reward": _num(PAPER_LAST100, 1),
            "Free fall, all": "at most 1 of 500",
            "Free fall, in the region": "-",
            "Bulk k-velocity (m/s)": _num(PAPER_BULK["k_velocity"], 2),
            "Bulk fuel (kg)": _num(PAPER_BULK["fuel_used"], 1),
            "Bulk ij-position (m)": _num(PAPER_BULK["ij_position"], 2),
        }
    )
    return pd.DataFrame(rows)


def fidelity_display(rows: pd.DataFrame) -> pd.DataFrame:
    """The ``stand-in`` stage's rows (:func:`lander.pipeline.stand_in_stage.load_fidelity`)
    as the page shows it: per network, loop order and stand-in, the median cosine and
    length ratio over the minibatches with their range."""
    out = []
    keys = ["network", "loop order", "stand-in"]
    for key, g in rows.groupby(keys, sort=False):
        cell = dict(zip(keys, key, strict=True))
        for col, label, digits in (
            ("cosine", "cosine with the loop's change", 3),
            ("length_ratio", "length / the loop's", 2),
        ):
            v = g[col]
            cell[label] = (
                f"{_num(v.median(), digits)} ({_num(v.min(), digits)}-{_num(v.max(), digits)})"
            )
        cell["minibatches"] = len(g)
        out.append(cell)
    return pd.DataFrame(out)


def variants_figure(agents: pd.DataFrame, scale_note: str) -> Figure:
    """Each agent's free-fall rate with its 95 % interval, coloured by training length; the
    bands are each length's baseline seeds' range."""
    fig, ax = plt.subplots(figsize=(7.0, 0.35 * len(agents) + 1.8))
    lengths = sorted(agents["episodes"].unique())
    for i, n in enumerate(lengths):
        lo, hi = baseline_range(agents[agents["episodes"] == n], "ff_all_rate")
        ax.axvspan(100 * lo, 100 * hi, color=f"C{i}", alpha=0.15,
                   label=f"{n:,} episodes: baseline seeds' range")  # fmt: skip
    labels = []
    for k, (_, r) in enumerate(agents.iterrows()):
        y = len(agents) - 1 - k
        c = f"C{lengths.index(r['episodes'])}"
        rate, low, high = 100 * r["ff_all_rate"], 100 * r["ff_all_low"], 100 * r["ff_all_high"]
        marker = "s" if r["variant"] == BASELINE else "o"
        ax.errorbar(rate, y, xerr=[[rate - low], [high - rate]], fmt=marker, color=c, capsize=3)
        labels.append((y, f"{r['variant']} seed {int(r['seed'])}"))
    ax.axvline(100 * 1 / 500, color="C3", ls="--", lw=1, label="paper: at most 1 of 500")
    ax.set_yticks([y for y, _ in labels], [t for _, t in labels])
    ax.set_xlabel("free-fall rate on the evaluation episodes (%), 95 % Wilson interval")
    ax.legend(loc="lower right", fontsize=8)
    return stamp(fig, scale_note)


def table5_display(lengths: list[LengthRecords], threshold: float) -> pd.DataFrame:
    """Table 5's pretrained columns for every agent of every length: median / SD over its
    evaluation flights and, in brackets, the SD without its free falls
    (:func:`lander.analysis.sensitivity_stats.table5_columns`); the paper's row last."""
    rows = []
    for x in lengths:
        for _, r in sensitivity_stats.table5_columns(x.flights, threshold).iterrows():
            row = {
                "Length (episodes)": f"{x.episodes:,}",
                "Agent": f"{r['variant']} seed {int(r['seed'])}",
                "Free falls": f"{int(r['free_falls'])}/{int(r['n'])}",
            }
            for m in paper.METRICS:
                row[_TABLE5_HEADS[m]] = (
                    f"{r[f'{m}_median']:.2f} / {r[f'{m}_sd']:.2f} ({_num(r[f'{m}_sd_without'], 2)})"
                )
            rows.append(row)
    ours = paper.TABLE5["Pretrained"]
    row = {"Length (episodes)": "10,000", "Agent": "paper (Table 5, pretrained)"}
    row["Free falls"] = "at most 1 of 500"
    for m in paper.METRICS:
        row[_TABLE5_HEADS[m]] = f"{ours[m].median:.2f} / {ours[m].sd:.2f}"
    rows.append(row)
    return pd.DataFrame(rows)


def protocol_table5(lengths: list[LengthRecords]) -> pd.DataFrame:
    """Table 5 of every variant that flew the paper's protocol (the protocol stage's
    evaluation episodes, pretrained / offline- / online-updated agents) beside the paper's,
    as chapter 6 sets the preset's own (:func:`lander.book.report.report.beside_paper`,
    bootstrap generator seeded 0 per variant, as chapter 6's); empty when none has."""
    from lander.book.kit.figure_base import AGENT_LABELS
    from lander.book.report.report import beside_paper
    from lander.config import load_config

    parts = {}
    for x in lengths:
        if x.protocol is None:
            continue
        cfg = load_config(x.preset)
        for variant, g in x.protocol.groupby("variant", sort=False):
            groups = {label: g[g["agent"] == agent] for agent, label in AGENT_LABELS.items()}
            rng = np.random.default_rng(0)
            parts[(f"{x.episodes:,}", variant)] = beside_paper(
                groups, paper.table5(), cfg, rng, ("agent",)
            )
    if not parts:
        return pd.DataFrame()
    return pd.concat(parts, names=["episodes", "variant"])


def failure_profile_display(lengths: list[LengthRecords], threshold: float) -> pd.DataFrame:
    """:func:`lander.analysis.sensitivity_stats.failure_profile` of every agent of every length,
    for the book."""
    rows = []
    for x in lengths:
        for _, r in sensitivity_stats.failure_profile(x.flights, threshold).iterrows():
            rows.append(
                {
                    "Length (episodes)": f"{x.episodes:,}",
                    "Agent": f"{r['variant']} seed {int(r['seed'])}",
                    "Free falls": f"{int(r['free_falls'])}/{int(r['n'])}",
                    "v_k (m/s): median (10-90 %)": f"{_num(r['k_velocity_median'], 1)} "
                    f"({_num(r['k_velocity_q10'], 1)} to {_num(r['k_velocity_q90'], 1)})",
                    "Steps (median)": _num(r["steps_median"], 0),
                    "Fuel (kg, median)": _num(r["fuel_median"], 1),
                }
            )
    return pd.DataFrame(rows)


def sd_share_sentence(lengths: list[LengthRecords]) -> str:
    """How much of the baseline seeds' ij-position SD the free falls make, per length
    (:func:`lander.book.report.sensitivity_findings.sd_without_free_falls`)."""
    parts = []
    for d in sd_without_free_falls(lengths):
        rest = (
            f"{d['without'][0]:.2f}-{d['without'][1]:.2f} m without them"
            if d["without"] is not None
            else "none without them (fewer than two other episodes)"
        )
        parts.append(
            f"at {d['episodes']:,} episodes, {d['with'][0]:.1f}-{d['with'][1]:.1f} m with the "
            f"free falls and {rest} ({d['away']} of the {d['other']} other episodes end by the "
            "time limit or by climbing away)"
        )
    if not parts:
        return ""
    return (
        "The baseline seeds' ij-position SD, "
        + "; ".join(parts)
        + f". The paper's is {PAPER_IJ_SD:.2f} m; a variant's Table 5 SDs can come near it only "
        "if it removes the free falls and those other failures."
    )


#: Column heads of :func:`table5_display`, Table 5's metrics with their units.
_TABLE5_HEADS = {
    "ij_position": "ij-position (m)",
    "ij_velocity": "ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "fuel_used": "fuel (kg)",
}


def _num(x: Any, digits: int) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{float(x):.{digits}f}"


def _rate(r: Mapping[str, Any], prefix: str) -> str:
    n = r[f"{prefix}_n"]
    if not n:
        return "-"
    return (
        f"{int(r[f'{prefix}_k'])}/{int(n)} ({pct_text(r[f'{prefix}_rate'])}; "
        f"{pct_text(r[f'{prefix}_low'])}-{pct_text(r[f'{prefix}_high'])})"
    )


# ---------------------------------------------------------------------------------------
# Where the over-estimate sits: eq 1's residual along the flights (bellman stage)
# ---------------------------------------------------------------------------------------


def bellman_table(flights: pd.DataFrame) -> pd.DataFrame:
    """Per agent (length in episodes, seed) and group: :func:`lander.analysis.bellman_stats.
    agent_table` of the stage's flights."""
    return bellman_stats.agent_table(flights, by=("episodes", "length", "seed"))


def bellman_display(t: pd.DataFrame) -> pd.DataFrame:
    """:func:`bellman_table` as the page shows it."""
    shown = pd.DataFrame(
        {
            "Length (episodes)": t["episodes"].map(lambda e: f"{e:,}"),
            "Seed": t["seed"],
            "Flights": t["group"],
            "n": t["n"],
            "q_0 - G_0": t["over"].map(lambda v: _num(v, 2)),
            f"of it in steps 0-{bellman_stats.HORIZON_STEPS - 1}": t["over_horizon"].map(
                lambda v: _num(v, 2)
            ),
            "mean delta": t["delta_mean"].map(lambda v: _num(v, 3)),
            "mean |delta|": t["delta_abs"].map(lambda v: _num(v, 3)),
            "steady delta / (1 - gamma)": t["steady"].map(lambda v: _num(v, 2)),
            "v_k at 0 s (m/s)": t["vk_start"].map(lambda v: _num(v, 1)),
            "v_k at the window's end (m/s)": t["vk_window"].map(lambda v: _num(v, 1)),
            "steps": t["steps"].map(lambda v: _num(v, 0)),
            "gap to full braking at 0 s": t["brake1_gap"].map(lambda v: _num(v, 3)),
            f"gap to k-braking, steps 0-{bellman_stats.HORIZON_STEPS - 1}": t["k_gap_horizon"].map(
                lambda v: _num(v, 3)
            ),
            f"k-braking share, steps 0-{bellman_stats.HORIZON_STEPS - 1}": t["k_top_horizon"].map(
                lambda v: f"{100 * v:.0f} %"
            ),
            "braking at 0 s earns more, valued lower": t["brake1_wins"].map(
                lambda v: f"{100 * v:.0f} %"
            ),
            "braking's gain at 0 s": t["brake1_gain"].map(lambda v: _num(v, 3)),
            "coasting at 0 s earns more, valued lower": t["coast1_wins"].map(
                lambda v: f"{100 * v:.0f} %"
            ),
            "Q(s_0, braking) - what it earns": t["brake1_over"].map(lambda v: _num(v, 2)),
        }
    )
    return shown.reset_index(drop=True)


def bellman_figure(profile: pd.DataFrame, dt: float, scale_note: str) -> Figure:
    """Per step from the first state, pooled over the agents of each length: the mean
    residual delta_t of eq 1 (left), the mean k-velocity (middle) and the mean action gap
    to k-braking (right, :func:`lander.analysis.bellman_stats.action_gaps`), on the free falls
    and on the other flights."""
    fig, (ax_d, ax_v, ax_g) = plt.subplots(1, 3, figsize=(13.2, 4.0))
    pooled = bellman_stats.step_profile(profile.drop(columns=["episodes"]))
    episodes = profile.groupby("length")["episodes"].first()
    # coloured by training length, shorter first, whichever preset the page is built for
    for i, length in enumerate(episodes.sort_values().index):
        grp = pooled[pooled["length"] == length]
        for failed, style in ((True, "-"), (False, "--")):
            s = grp[grp["failed"] == failed]
            if not len(s):
                continue
            label = f"{episodes[length]:,} episodes, {group_label(failed)}"
            t = s["step"].to_numpy() * dt
            ax_d.plot(t, s["delta"], style, color=f"C{i}", label=label)
            ax_v.plot(t, s["vk"], style, color=f"C{i}", label=label)
            ax_g.plot(t, s["k_gap"], style, color=f"C{i}", label=label)
    ax_d.axhline(0.0, color="0.4", lw=0.8)
    ax_g.axhline(0.0, color="0.4", lw=0.8)
    ax_g.set_xlabel("time from the first state (s)")
    ax_g.set_ylabel("mean max_a Q - Q(k-braking twin)")
    ax_d.set_xlabel("time from the first state (s)")
    ax_d.set_ylabel("mean residual delta_t of eq 1")
    ax_v.set_xlabel("time from the first state (s)")
    ax_v.set_ylabel("mean k-velocity (m/s)")
    low, high = ax_v.get_ylim()
    ax_v.set_ylim(low, high + 0.6 * (high - low))  # room above the curves for the legend
    ax_v.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return stamp(fig, scale_note)


def first_map_table(summary: pd.DataFrame) -> pd.DataFrame:
    """Per agent (length in episodes, seed) and group: :func:`lander.analysis.bellman_stats.
    map_agent_table` of the first-decision map."""
    return bellman_stats.map_agent_table(summary, by=("episodes", "length", "seed"))


def first_map_display(t: pd.DataFrame) -> pd.DataFrame:
    """:func:`first_map_table` as the page shows it."""

    def pct(v: float) -> str:
        return f"{100 * v:.0f} %"

    shown = pd.DataFrame(
        {
            "Length (episodes)": t["episodes"].map(lambda e: f"{e:,}"),
            "Seed": t["seed"],
            "Flights": t["group"],
            "n": t["n"],
            "own first action's rank of 147 (median)": t["rank"].map(lambda v: _num(v, 0)),
            "own is the best": t["own_best"].map(pct),
            "best's gain (median)": t["gain"].map(lambda v: _num(v, 3)),
            "best k-brakes": t["best_brakes"].map(pct),
            "earn more: k at 13 kN": t["map_better_k2"].map(pct),
            "at 6.5 kN": t["map_better_k1"].map(pct),
            "at 0 kN": t["map_better_k0"].map(pct),
            "Spearman rho, Q vs earned (median)": t["rho"].map(lambda v: _num(v, 2)),
        }
    )
    return shown.reset_index(drop=True)


def first_map_figure(summary: pd.DataFrame, scale_note: str) -> Figure:
    """The first-decision map: the cumulative share of flights by the rank of the agent's
    own first action among the 147 by what they earn (left), and the mean share of the
    first actions at each k thrust level that earn more than the agent's (right), on the
    free falls and the other flights of each length."""
    fig, (ax_r, ax_k) = plt.subplots(1, 2, figsize=(11.0, 4.0))
    levels = [f"map_better_k{k}" for k in range(gap_stats.K_TOP + 1)]
    series = [
        (i, episodes, failed, style)
        for i, episodes in enumerate(sorted(summary["episodes"].unique()))
        for failed, style in ((True, "-"), (False, "--"))
    ]
    width = 0.8 / len(series)  # the bars of each k level side by side
    for bar, (i, episodes, failed, style) in enumerate(series):
        s = summary[(summary["episodes"] == episodes) & (summary["failed"] == failed)]
        if len(s):
            label = f"{episodes:,} episodes, {group_label(failed)}"
            rank = np.append(0.5, np.sort(s["map_rank"].to_numpy()))  # from a share of 0
            ax_r.step(
                rank,
                np.arange(rank.size) / (rank.size - 1),
                style,
                where="post",
                color=f"C{i}",
                label=label,
            )
            x = np.arange(len(levels)) + (bar - 0.5 * (len(series) - 1)) * width
            ax_k.bar(
                x,
                100 * s[levels].mean().to_numpy(),
                width,
                color=f"C{i}",
                alpha=1.0 if failed else 0.45,
                label=label,
            )
    ax_r.set(
        xlabel="rank of the agent's own first action of 147, by what it earns",
        ylabel="share of flights",
        xlim=(0.5, 147.5),
        ylim=(0.0, 1.02),
    )
    ax_r.legend(loc="lower right", fontsize=8)
    ax_k.set_xticks(np.arange(len(levels)), ["k at 0 kN", "k at 6.5 kN", "k at 13 kN"])
    ax_k.set_ylabel("of the first actions, earning more (%)")
    fig.tight_layout()
    return stamp(fig, scale_note)
