"""The claims of the paper, each compared with ours by the rules of
:mod:`lander.book.report.verdicts`; :func:`build_report` assembles them."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts, paper
from lander.analysis import metrics
from lander.book.report.online_effect import identical_note, online_effect
from lander.book.report.verdicts import (
    HARDWARE_NOTE,
    QUALITATIVE_RULES,
    REPORT_COLUMNS,
    REPORT_STAGES,
    TRAJECTORY_TOLERANCE,
    claim_row,
    compare_claim,
    exact_outcome,
    interval_outcome,
    missing_claim_row,
    timing_outcome,
    tolerance_outcome,
)
from lander.config import Config
from lander.paper import METRICS, PaperValue
from lander.pipeline import stages

# ---------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------


def require_stages(cfg: Config, names: Iterable[str], root: Path | None = None) -> None:
    """Raise :class:`~lander.artifacts.ArtifactError` naming every stage of ``names`` that is
    missing or stale, with the command that recomputes it."""
    bad = []
    for s in names:
        st = stages.stage_status(cfg, s, root)
        if not st["current"]:
            bad.append(f"  {s}: {st['reason']} -> `lander run {s} --preset {cfg.preset}`")
    if bad:
        raise artifacts.ArtifactError(
            f"the report of preset {cfg.preset!r} needs stages that are missing or stale:\n"
            + "\n".join(bad)
            + f"\n(or run them all: `lander reproduce --preset {cfg.preset}`)"
        )


def _claims() -> dict[str, PaperValue]:
    return {c.key: c for c in paper.all_claims()}


def _custom(key: str, value: float, unit: str, ref: str, description: str) -> PaperValue:
    return PaperValue(key=key, value=float(value), unit=unit, ref=ref, description=description)


@dataclass(frozen=True)
class ReportRecords:
    """What the report grades, each stage read once (:func:`load_report_records`); the
    graders below are pure functions of it, the configuration's constants and the RNG."""

    selection: dict[str, Any]
    """select stage: selection.json (the best agent and its A seed)."""
    select: pd.DataFrame
    """select stage: every episode of every (agent, A seed) run."""
    pareto: dict[str, Any]
    """pareto stage: pareto.json (front, frequencies, the selected pair)."""
    pareto_records: pd.DataFrame
    """pareto stage: every episode of every hyperparameter pair."""
    evaluate: pd.DataFrame
    """evaluate stage: the three agents' evaluation episodes."""
    pretrain_logs: dict[int, Any]
    """pretrain stage: each seed's training log."""
    timing_total_s: np.ndarray
    """timing stage: each online update's total time (s)."""
    timing_summary: dict[str, Any]
    """timing stage: summary.json (with the hardware)."""
    trajectory_final: np.ndarray
    """trajectory stage: the sample episode's final state (x_ijk m, v_ijk m/s, ...)."""
    trajectory_summary: dict[str, Any]
    """trajectory stage: summary.json (end reason, steps, fuel)."""
    online_effect: dict[str, Any]
    """:func:`~lander.book.report.online_effect.online_effect` of the evaluate records."""


def load_report_records(cfg: Config, root: Path | None = None) -> ReportRecords:
    """Read every stage of :data:`REPORT_STAGES` once (each must be current)."""
    evaluate = stages.load_records(cfg, "evaluate", root)
    timing = stages.require_current(cfg, "timing", root)
    trajectory = stages.require_current(cfg, "trajectory", root)
    states = artifacts.load_npz(trajectory / "trajectory.npz")["states"]
    return ReportRecords(
        selection=stages.load_selection(cfg, root),
        select=stages.load_records(cfg, "select", root),
        pareto=stages.load_pareto(cfg, root),
        pareto_records=stages.load_records(cfg, "pareto", root),
        evaluate=evaluate,
        pretrain_logs=stages.load_pretrain_logs(cfg, root),
        timing_total_s=np.asarray(
            artifacts.load_npz(timing / "timing.npz")["total_s"], dtype=float
        ),
        timing_summary=artifacts.load_json(timing / "summary.json"),
        trajectory_final=np.asarray(states, dtype=float)[-1],
        trajectory_summary=artifacts.load_json(trajectory / "summary.json"),
        online_effect=online_effect(cfg, root, evaluate=evaluate),
    )


def _table_rows(
    claims: dict[str, PaperValue],
    table: str,
    row_key: str,
    records: pd.DataFrame | None,
    rng: np.random.Generator,
    cfg: Config,
    note: str,
    n_resamples: int,
    *,
    absolute_k: bool = False,
) -> list[dict[str, Any]]:
    rows = []
    for metric in METRICS:
        for stat in paper.STATS:
            key = f"{table}.{row_key}.{metric}.{stat}"
            if key not in claims:
                continue  # Table 4 has no fuel column
            claim = claims[key]
            if records is None or len(records) == 0:
                rows.append(missing_claim_row(claim, f"paper {stat} in our 95 % CI", cfg, note))
                continue
            values = records[metric].to_numpy(dtype=float)
            if absolute_k and metric == "k_velocity":
                values = np.abs(values)
            rows.append(
                compare_claim(claim, values, stat, rng, cfg, note=note, n_resamples=n_resamples)
            )
    return rows


def _table3(claims, rec: ReportRecords, cfg, rng, n_resamples) -> list[dict[str, Any]]:
    sel, df = rec.selection, rec.select
    best = df[df["agent_seed"] == sel["best_agent"]]
    rows = []
    for label in paper.TABLE3:
        if label == "Best A seed":
            init = int(sel["best_init_seed"])
            note = (
                f"our best agent {sel['best_agent']}, selected A seed {init} of "
                f"{cfg.select.best_agent_seeds}"
            )
        else:
            init = int(label.rsplit(" ", 1)[1]) - 1
            note = f"our best agent {sel['best_agent']}, A seed {init} (seed index)"
        run = best[best["init_seed"] == init]
        rows += _table_rows(
            claims, "table3", paper.row_key(label), run, rng, cfg, note, n_resamples
        )
    return rows


def _table4(claims, rec: ReportRecords, cfg, rng, n_resamples) -> list[dict[str, Any]]:
    df, par = rec.pareto_records, rec.pareto
    freq = {(f["minibatch"], f["steps_per_update"]): f["count"] for f in par["frequencies"]}
    ranked = list(freq)
    rows = []
    for k, n in paper.TABLE4:
        run = df[(df["minibatch"] == k) & (df["steps_per_update"] == n)]
        if len(run):
            rank = ranked.index((k, n)) + 1 if (k, n) in freq else None
            where = (
                f"rank {rank} among our Pareto frequencies ({freq[(k, n)]} points)"
                if rank
                else "not on our Pareto front"
            )
            note = f"our episodes of pair ({k}, {n}); {where}"
        else:
            note = f"pair ({k}, {n}) was not run at this preset"
        rows += _table_rows(
            claims, "table4", f"{k}_{n}", run, rng, cfg, note, n_resamples, absolute_k=True
        )
    return rows


def _table5(claims, rec: ReportRecords, cfg, rng, n_resamples) -> list[dict[str, Any]]:
    df = rec.evaluate
    rows = []
    for agent, label in paper.TABLE5_AGENTS.items():
        run = df[df["agent"] == agent]
        note = f"our '{agent}' agent, {len(run)} evaluation episodes"
        rows += _table_rows(
            claims, "table5", paper.row_key(label), run, rng, cfg, note, n_resamples
        )
    return rows


def _fuel_difference(claims, rec: ReportRecords, cfg, rng, n_resamples) -> list[dict[str, Any]]:
    claim = claims["sec4_3.fuel_difference_pretrained_vs_online"]
    rule = "paper value in our 95 % paired-bootstrap CI of the difference of medians"
    df = rec.evaluate
    a = df[df["agent"] == "pretrained"].set_index("episode")["fuel_used"]
    b = df[df["agent"] == "online_updated"].set_index("episode")["fuel_used"]
    both = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner")
    if both.empty:
        return [missing_claim_row(claim, rule, cfg, "no evaluation episodes")]
    xa, xb = both["a"].to_numpy(float), both["b"].to_numpy(float)
    idx = rng.integers(0, len(both), size=(n_resamples, len(both)))
    reps = np.median(xa[idx], axis=1) - np.median(xb[idx], axis=1)
    low, high = (float(q) for q in np.quantile(reps, [0.025, 0.975]))
    ours = float(np.median(xa) - np.median(xb))
    return [
        claim_row(
            claim,
            paper_value=claim.value,
            ours=ours,
            outcome=interval_outcome(claim.value, low, high),
            rule=rule,
            cfg=cfg,
            difference=ours - claim.value,
            ci=(low, high),
            n=len(both),
            note="median fuel of the pretrained minus the online updated agent (Table 5 "
            "medians: 437.2 - 435.7 = 1.5 kg)",
        )
    ]


def _figure7(claims, rec: ReportRecords, cfg) -> list[dict[str, Any]]:
    df = rec.evaluate
    speed = df["k_velocity"].abs()
    c1 = claims["fig7.k_velocity_majority_below"]
    frac = speed.lt(c1.value).groupby(df["agent"]).mean()
    worst = float(frac.min())
    rows = [
        claim_row(
            c1,
            paper_value=f"> 50 % below {c1.value:g} m/s for every agent",
            ours=f"{100 * worst:.1f} % (lowest agent)",
            outcome="supports" if worst > 0.5 else "does not support",
            rule=f"supports if every agent has > 50 % of |v_k| < {c1.value:g} m/s",
            cfg=cfg,
            n=len(df),
            note=", ".join(f"{a}: {100 * f:.1f} %" for a, f in frac.items()),
        )
    ]
    c2 = claims["fig7.k_velocity_outliers_above"]
    fast = int(speed.gt(c2.value).sum())
    rows.append(
        claim_row(
            c2,
            paper_value=f"some episodes with |v_k| > {c2.value:g} m/s",
            ours=f"{fast} of {len(df)} episodes",
            outcome="supports" if fast > 0 else "does not support",
            rule=f"supports if at least one episode has |v_k| > {c2.value:g} m/s",
            cfg=cfg,
            n=len(df),
        )
    )
    return rows


def _supports(ok: bool) -> str:
    return "supports" if ok else "does not support"


def _qualitative(rec: ReportRecords, cfg) -> list[dict[str, Any]]:
    """The paper's qualitative readings of Figures 5-6, Table 5, Table 3 and Section 4.1,
    each graded by a stated rule, evaluated on the paper's own numbers too where it gives
    them."""
    rows: list[dict[str, Any]] = []
    ev = rec.evaluate
    agents = paper.TABLE5_AGENTS
    by = {label: ev[ev["agent"] == a] for a, label in agents.items()}
    t5 = paper.table5()

    def centre(get):
        return {k: get(k, "ij_position", "median") for k in agents.values()}

    ours = centre(lambda k, m, s: float(by[k][m].median()))
    theirs = centre(lambda k, m, s: float(t5.loc[k, (m, s)]))

    def steer(v):
        off = v["Offline updated"]
        return off > v["Pretrained"] and v["Online updated"] < off

    fmt = "median ||x_ij||: pretrained {Pretrained:.2f}, offline {Offline updated:.2f}, online {Online updated:.2f} m"  # noqa: E501
    rows.append(
        claim_row(
            _custom(
                "qual.figs5_6.online_back_offline_off_centre",
                math.nan,
                "m",
                "Section 4.3 / Figures 5-6",
                "offline-updated landings lie further off centre; online updates steer back "
                "toward the pretrained agent's",
            ),
            paper_value=fmt.format(**theirs) + (" (holds)" if steer(theirs) else ""),
            ours=fmt.format(**ours),
            outcome=_supports(steer(ours)),
            rule="supports if the offline-updated agent's median ||x_ij|| exceeds the "
            "pretrained agent's and the online-updated agent's is below the offline one's",
            cfg=cfg,
            n=len(ev),
            note=identical_note(rec.online_effect),
        )
    )

    def largest(v, key):
        return max(v, key=v.get) == key

    sd_v = {k: float(by[k]["ij_velocity"].std(ddof=1)) for k in agents.values()}
    fuel = {k: float(by[k]["fuel_used"].median()) for k in agents.values()}
    p_sd = {k: float(t5.loc[k, ("ij_velocity", "sd")]) for k in agents.values()}
    p_fuel = {k: float(t5.loc[k, ("fuel_used", "median")]) for k in agents.values()}
    off = "Offline updated"
    rows.append(
        claim_row(
            _custom(
                "qual.table5.offline_largest_velocity_spread_and_fuel",
                math.nan,
                "",
                "Section 4.3 / Table 5",
                "the offline-updated agent has the most variable ij-velocity and the highest "
                "median fuel",
            ),
            paper_value=f"SD ||v_ij|| {p_sd[off]:.2f} m/s, fuel {p_fuel[off]:.1f} kg"
            + (" (both largest)" if largest(p_sd, off) and largest(p_fuel, off) else ""),
            ours=f"SD ||v_ij|| {sd_v[off]:.2f} m/s, fuel {fuel[off]:.1f} kg; largest: "
            f"{max(sd_v, key=sd_v.get)}, {max(fuel, key=fuel.get)}",
            outcome=_supports(largest(sd_v, off) and largest(fuel, off)),
            rule="supports if the offline-updated agent has both the largest SD of ||v_ij|| "
            "and the largest median fuel of the three agents",
            cfg=cfg,
            n=len(ev),
        )
    )

    sel, recs = rec.selection, rec.select
    best = recs[recs["agent_seed"] == sel["best_agent"]]
    first = [best[best["init_seed"] == i] for i in range(cfg.select.init_seeds)]
    first = [g for g in first if len(g) > 1]
    t3 = paper.table3().iloc[:5]
    ratio = QUALITATIVE_RULES["a_seed_sd_ratio"]
    sds = [float(g["k_velocity"].std(ddof=1)) for g in first]
    p_sds = t3[("k_velocity", "sd")].astype(float)
    ours_ratio = max(sds) / max(min(sds), 1e-12) if sds else math.nan
    p_ratio = float(p_sds.max() / p_sds.min())
    rows.append(
        claim_row(
            _custom(
                "qual.table3.a_seed_matters",
                ratio,
                "",
                "Section 4.1 / Table 3",
                "the A seed matters: some seeds crash often (k-velocity SD), others do not",
            ),
            paper_value=f"largest / smallest k-velocity SD over seeds 1-5: {p_ratio:.1f}",
            ours=f"{ours_ratio:.2f} over {len(sds)} A seeds",
            outcome=_supports(bool(sds) and ours_ratio >= ratio),
            rule=f"supports if the largest k-velocity SD of the first A seeds is at least "
            f"{ratio:g} x the smallest",
            cfg=cfg,
            n=sum(len(g) for g in first),
        )
    )
    spread = QUALITATIVE_RULES["fuel_spread"]
    fuels = [float(g["fuel_used"].median()) for g in first]
    p_f = t3[("fuel_used", "median")].astype(float)
    ours_spread = (max(fuels) - min(fuels)) / np.mean(fuels) if fuels else math.nan
    p_spread = float((p_f.max() - p_f.min()) / p_f.mean())
    rows.append(
        claim_row(
            _custom(
                "qual.table3.fuel_similar_across_seeds",
                spread,
                "",
                "Section 4.1 / Table 3",
                "the median fuel is broadly the same for every A seed",
            ),
            paper_value=f"(max - min) / mean of the seeds' median fuel: {100 * p_spread:.1f} %",
            ours=f"{100 * ours_spread:.1f} %",
            outcome=_supports(bool(fuels) and ours_spread <= spread),
            rule=f"supports if (max - min) / mean of the first A seeds' median fuel is at "
            f"most {100 * spread:g} %",
            cfg=cfg,
            n=sum(len(g) for g in first),
        )
    )

    logs = rec.pretrain_logs
    r = np.asarray(logs[sel["best_agent"]]["reward"], dtype=float)
    landed = np.asarray(logs[sel["best_agent"]]["landed"], dtype=float)
    window = int(paper.SCALARS["fig4.moving_average_window"].value)
    ma = metrics.moving_average(r, window)
    split = 1000
    if r.size > split + window:
        early = (ma[split - 1] - ma[window - 1]) / (split - window)
        late = (ma[-1] - ma[split - 1]) / (r.size - split)
        rise_ok, rise = early > late, f"{early:.3f} vs {late:.3f} per episode"
    else:
        rise_ok, rise = False, f"only {r.size} episodes"
    rows.append(
        claim_row(
            _custom(
                "qual.sec4_1.steepest_rise_first_1000",
                math.nan,
                "",
                "Section 4.1 / Figure 4",
                "the learning curve rises most steeply over the first 1,000 episodes",
            ),
            paper_value="yes (Figure 4, 10,000 episodes)",
            ours=f"{window}-episode average gain, episodes {window}-{split} vs after: {rise}",
            outcome=_supports(rise_ok),
            rule=f"supports if the {window}-episode moving average gains more per episode "
            f"from episode {window} to {split} than from {split} to the end",
            cfg=cfg,
            n=int(r.size),
            note=f"best pretrained agent (seed {sel['best_agent']})",
        )
    )
    rate = QUALITATIVE_RULES["landing_rate_end"]
    end_rate = float(landed[-100:].mean()) if landed.size else math.nan
    rows.append(
        claim_row(
            _custom(
                "qual.sec4_1.frequent_landings_at_the_end",
                rate,
                "",
                "Section 4.1",
                "by the end of pretraining the agent lands frequently",
            ),
            paper_value="frequent landings (not quantified)",
            ours=f"{100 * end_rate:.0f} % of the last 100 episodes landed (eq 18)",
            outcome=_supports(end_rate >= rate),
            rule=f"supports if at least {100 * rate:g} % of the last 100 pretraining episodes "
            "land by eq 18's limits",
            cfg=cfg,
            n=min(100, int(landed.size)),
            note=f"best pretrained agent (seed {sel['best_agent']})",
        )
    )
    return rows


def _pretrain_reward(claims, rec: ReportRecords, cfg, rng, n_resamples) -> list[dict[str, Any]]:
    sel, logs = rec.selection, rec.pretrain_logs
    reward = np.asarray(logs[sel["best_agent"]]["reward"], dtype=float)
    last = reward[-100:]
    note = (
        f"our best pretrained agent (seed {sel['best_agent']}): mean of its last {last.size} of "
        f"{reward.size} episodes"
    )
    return [
        compare_claim(
            claims["sec4_1.best_pretrained_last100_mean_reward"],
            last,
            "mean",
            rng,
            cfg,
            note=note,
            n_resamples=n_resamples,
        )
    ]


def _pareto_claims(claims, rec: ReportRecords, cfg) -> list[dict[str, Any]]:
    par, df = rec.pareto, rec.pareto_records
    rule = "exact match"
    rows = []
    for key, ours in (
        ("sec4_2.n_pareto_points", par["n_pareto_optimal"]),
        ("sec4_2.n_pareto_candidate_episodes", par["n_episodes"]),
        (
            "sec4_2.n_hyperparameter_pairs",
            len(df[["minibatch", "steps_per_update"]].drop_duplicates()),
        ),
    ):
        c = claims[key]
        rows.append(
            claim_row(
                c,
                paper_value=int(c.value),
                ours=int(ours),
                outcome=exact_outcome(int(c.value), int(ours)),
                rule=rule,
                cfg=cfg,
                difference=int(ours) - c.value,
            )
        )
    paper_top = {(80, 4), (160, 16)}
    ours_top = [tuple(p) for p in par["top_two"]]
    counts = [f["count"] for f in par["frequencies"]]
    tie = len(counts) > 2 and counts[2] == counts[1]
    rows.append(
        claim_row(
            _custom(
                "sec4_2.top_two_pairs",
                math.nan,
                "",
                "Section 4.2 / Table 4",
                "the two most frequent (minibatch, steps per update) pairs among the "
                "Pareto-optimal episodes",
            ),
            paper_value="(80, 4), (160, 16)",
            ours=", ".join(f"({k}, {n})" for k, n in ours_top),
            outcome=exact_outcome(paper_top, set(ours_top)),
            rule="exact match (as a set)",
            cfg=cfg,
            note="tie for second place: the order of first appearance decides" if tie else "",
        )
    )
    c = claims["sec4_2.top_pair_pareto_count"]
    top_counts = counts[:2]
    paper_counts = [int(c.value)] * 2  # the paper: each of its two most frequent pairs
    rows.append(
        claim_row(
            c,
            paper_value=", ".join(str(x) for x in paper_counts),
            ours=", ".join(str(x) for x in top_counts),
            outcome=exact_outcome(paper_counts, top_counts),
            rule=rule,
            cfg=cfg,
        )
    )
    sel = par["selected"]
    ours_pair = (sel["minibatch"], sel["steps_per_update"])
    rows.append(
        claim_row(
            _custom(
                "sec4_2.selected_pair",
                math.nan,
                "",
                "Section 4.2 / Table 4",
                "the selected (minibatch, steps per update) pair",
            ),
            paper_value="(80, 4)",
            ours=f"({ours_pair[0]}, {ours_pair[1]})",
            outcome=exact_outcome((80, 4), ours_pair),
            rule=rule,
            cfg=cfg,
            note=par.get("rule", ""),
        )
    )
    return rows


def _timing(claims, rec: ReportRecords, cfg) -> list[dict[str, Any]]:
    total, summary = rec.timing_total_s, rec.timing_summary
    hw = summary.get("hardware", {})
    where = f"timed on {hw.get('cpu', '?')} ({hw.get('cores', '?')} cores), 1 thread"
    dt = cfg.env.dt
    med, mx, over = float(np.median(total)), float(total.max()), int((total > dt).sum())
    lo, hi = claims["fig11.typical_update_time_low"], claims["fig11.typical_update_time_high"]
    rows = [
        claim_row(
            _custom(
                "fig11.typical_update_time",
                math.nan,
                "s",
                lo.ref,
                "most update times lie between 0.05 s and 0.10 s (ours: the median)",
            ),
            paper_value=f"{lo.value:g}-{hi.value:g}",
            ours=med,
            outcome=HARDWARE_NOTE,
            rule="shown, not graded (Jetson Nano 2GB vs our computer)",
            cfg=cfg,
            n=total.size,
            note=where,
        )
    ]
    for key, ours in (("fig11.max_update_time", mx), ("fig11.n_updates_over_sampling_time", over)):
        c = claims[key]
        rows.append(
            claim_row(
                c,
                paper_value=c.value,
                ours=ours,
                outcome=HARDWARE_NOTE,
                rule="shown, not graded (Jetson Nano 2GB vs our computer)",
                cfg=cfg,
                difference=ours - c.value,
                n=total.size,
                note=where,
            )
        )
    rows.append(
        claim_row(
            _custom(
                "sec4_3.updates_within_sampling_time",
                dt,
                "s",
                "Section 4.3 / Figure 11",
                f"online EQLM updates fit within the {dt:g} s sampling time",
            ),
            paper_value="498 of 500 within 0.2 s (max 0.276 s)",
            ours=f"{total.size - over} of {total.size} within {dt:g} s (max {mx:.4f} s)",
            outcome=timing_outcome(mx, dt),
            rule=f"supports if our max update time < {dt:g} s",
            cfg=cfg,
            n=total.size,
            note=where,
        )
    )
    return rows


def _trajectory(claims, rec: ReportRecords, cfg) -> list[dict[str, Any]]:
    final, summary = rec.trajectory_final, rec.trajectory_summary
    tol = TRAJECTORY_TOLERANCE
    end = (
        f"our episode ended by {summary.get('end_reason', '?')} after {summary.get('steps')} steps"
    )
    rows = []
    for kind, offset, t, unit in (
        ("x", 0, tol["position_m"], "m"),
        ("v", 3, tol["velocity_m_s"], "m/s"),
    ):
        for i, axis in enumerate("ijk"):
            c = claims[f"sec4_3.sample.{kind}_final_{axis}"]
            ours = float(final[offset + i])
            rows.append(
                claim_row(
                    c,
                    paper_value=c.value,
                    ours=ours,
                    outcome=tolerance_outcome(c.value, ours, t),
                    rule=f"|ours - paper| <= {t:g} {unit}",
                    cfg=cfg,
                    difference=ours - c.value,
                    n=1,
                    note=end,
                )
            )
    c = claims["sec4_3.sample.fuel_used"]
    fuel = float(summary["fuel_used"])
    rows.append(
        claim_row(
            c,
            paper_value=c.value,
            ours=fuel,
            outcome=tolerance_outcome(c.value, fuel, tol["fuel_fraction"] * c.value),
            rule=f"|ours - paper| <= {100 * tol['fuel_fraction']:g} % of the paper's",
            cfg=cfg,
            difference=fuel - c.value,
            n=1,
            note=end,
        )
    )
    return rows


def build_report(
    cfg: Config,
    rng_seed: int = 0,
    *,
    root: Path | None = None,
    n_resamples: int = 2000,
    stale_ok: tuple[str, ...] = (),
) -> pd.DataFrame:
    """One row per result claim of the paper, ours beside it, with a verdict.

    Args:
        cfg: The configuration whose artifacts are compared (all of :data:`REPORT_STAGES`
            must be current).
        rng_seed: Seed of ``np.random.default_rng`` that drives every bootstrap.
        root: Data root (default ``data/``).
        n_resamples: Bootstrap resamples per interval.

    Returns:
        DataFrame with the columns of :data:`REPORT_COLUMNS`: ``paper`` and ``ours`` are
        numbers, or text for pairs and qualitative claims; ``difference`` is ours - paper;
        ``ci_low``/``ci_high`` our 95 % interval (NaN where none applies); ``n`` the
        episodes (or timed updates) behind ours; ``verdict`` follows :data:`VERDICT_RULE`,
        qualified by the scale; ``graded_at`` states the scale. Row order: Table 3, Table 4,
        Table 5, Section 4.1, Section 4.2, Figure 7, Figure 11, the sample trajectory.

    Raises:
        ArtifactError: if a stage the report reads is missing or stale.
    """
    # stale_ok: stages read as they are although an input changed (only `lander verify
    # --full`, whose re-run stage replaces an input of the stages after it in a scratch copy)
    from lander.pipeline.framework import status_once

    with status_once():  # each stage's status once, not again at every loader
        require_stages(cfg, [s for s in REPORT_STAGES if s not in stale_ok], root)
        records = load_report_records(cfg, root)
    return grade_report(records, cfg, rng_seed, n_resamples=n_resamples)


def grade_report(
    rec: ReportRecords, cfg: Config, rng_seed: int = 0, *, n_resamples: int = 2000
) -> pd.DataFrame:
    """The report of :func:`build_report` from records already loaded: a pure function of
    ``rec``, the constants of ``cfg`` (scale, tolerances, seeds) and ``rng_seed``."""
    rng = np.random.default_rng(rng_seed)
    claims = _claims()
    rows: list[dict[str, Any]] = []
    rows += _table3(claims, rec, cfg, rng, n_resamples)
    rows += _table4(claims, rec, cfg, rng, n_resamples)
    rows += _table5(claims, rec, cfg, rng, n_resamples)
    rows += _fuel_difference(claims, rec, cfg, rng, n_resamples)
    rows += _pretrain_reward(claims, rec, cfg, rng, n_resamples)
    rows += _pareto_claims(claims, rec, cfg)
    rows += _figure7(claims, rec, cfg)
    rows += _timing(claims, rec, cfg)
    rows += _trajectory(claims, rec, cfg)
    rows += _qualitative(rec, cfg)
    out = pd.DataFrame(rows, columns=list(REPORT_COLUMNS))
    out["paper"] = out["paper"].astype(object)
    out["ours"] = out["ours"].astype(object)
    out["n"] = out["n"].astype("Int64")
    return out
