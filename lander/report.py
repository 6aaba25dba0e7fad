"""The reproduction report: every quantitative result claim of the paper beside ours.

:func:`build_report` gives one row per claim (Tables 3-5, the pretraining reward of Section
4.1, the Pareto search of Section 4.2, the update times of Figure 11 and the sample trajectory
of Section 4.3) with the paper's value, ours, the difference, our 95 % bootstrap interval where
one applies and a verdict by the rule :data:`VERDICT_RULE`. Every verdict is qualified by the
scale it was reached at: only the ``paper`` preset grades the paper; reduced presets mark every
verdict "(reduced scale)" and the smoke preset grades nothing.

:func:`across_seeds` goes beyond the paper's best-seed protocol (its conclusion asks for a
seed-agnostic assessment): medians and interquartile means over *all* pretraining seeds and
A-dagger seeds, next to the selected seed's values.

:func:`provenance_table`, :func:`notebook_table`, :func:`environment_table` and
:func:`rerun_table` feed the provenance chapter.

All randomness comes from ``np.random.default_rng(rng_seed)``, consumed in a fixed order, so a
report is a deterministic function of the artifacts and the seed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts, experiments, metrics, paper
from lander.config import Config
from lander.paper import METRICS, PaperValue

__all__ = [
    "AGREE",
    "DIFFER",
    "REDUCED_SUFFIX",
    "REPORT_COLUMNS",
    "REPORT_STAGES",
    "SMOKE_VERDICT",
    "TABLE3_MAPPING",
    "TABLE4_MAPPING",
    "TRAJECTORY_TOLERANCE",
    "VERDICT_RULE",
    "across_seeds",
    "build_report",
    "claim_group",
    "compare_claim",
    "display_frame",
    "environment_table",
    "exact_outcome",
    "grade",
    "interval_outcome",
    "notebook_table",
    "provenance_table",
    "require_stages",
    "rerun_table",
    "scale_of",
    "summary_sentence",
    "supports_markdown",
    "timing_outcome",
    "tolerance_outcome",
    "verdict_counts",
]

#: Terminal position / velocity / fuel tolerances of the sample-trajectory check.
TRAJECTORY_TOLERANCE: dict[str, float] = {
    "position_m": 5.0,
    "velocity_m_s": 1.0,
    "fuel_fraction": 0.10,
}

#: The rule every verdict of :func:`build_report` follows (printed in the report chapter).
#: The qualitative claims' thresholds, stated with their rules in the report.
QUALITATIVE_RULES = {
    "a_seed_sd_ratio": 2.0,
    "fuel_spread": 0.05,
    "landing_rate_end": 0.5,
}
QUALITATIVE_RULES_TEXT = {
    "a_seed_sd_ratio": f"{QUALITATIVE_RULES['a_seed_sd_ratio']:g}",
    "fuel_spread": f"{100 * QUALITATIVE_RULES['fuel_spread']:g} %",
    "landing_rate_end": f"{100 * QUALITATIVE_RULES['landing_rate_end']:g} %",
}

VERDICT_RULE = (
    "**Medians** (Tables 3-5): *consistent* if the paper's median lies inside our "
    "stratified-bootstrap 95 % interval of the median (2,000 percentile-bootstrap resamples "
    "of the episodes, `lander.metrics.compare_to_paper`), otherwise *differs*. "
    "**Standard deviations**: the same with the bootstrap interval of the sample SD (ddof=1). "
    "**Means and differences** (the -28.5 last-100-episode reward of Section 4.1; the 2 kg "
    "fuel difference of Section 4.3): the same with the bootstrap interval of the mean, or of "
    "the difference of medians (episodes paired, since every agent sees the same initial "
    "conditions). "
    "**Counts and choices** (number of Pareto-optimal episodes and of episodes searched, the "
    "two most frequent pairs compared as a set, their counts, the selected pair): *matches* "
    "on exact equality, otherwise *differs*. "
    "**Qualitative claims**: 'updates fit within the 0.2 s sampling time' *supports* if our "
    "longest timed update is < 0.2 s, otherwise *does not support*; Figure 7's statements "
    "likewise by counting episodes. The raw update times (median, maximum, number over 0.2 s) "
    "depend on the computer and are shown beside the Jetson Nano's but are *not graded "
    "(hardware-specific)*. The paper's readings of its results are graded the same way, "
    "each by its own stated rule (the rule column): Figures 5-6 (offline-updated landings "
    "further off centre, online updates steer back), Table 5 (the offline-updated agent has "
    "the most variable ij-velocity and the most fuel), Table 3 (the A seed matters: largest "
    f"k-velocity SD at least {QUALITATIVE_RULES_TEXT['a_seed_sd_ratio']} x the smallest; fuel "
    f"similar: spread of the seeds' median fuel at most {QUALITATIVE_RULES_TEXT['fuel_spread']}) "
    "and Section 4.1 (steepest rise in the first 1,000 episodes; at least "
    f"{QUALITATIVE_RULES_TEXT['landing_rate_end']} of the last 100 episodes landing). "
    "**Sample trajectory** (one episode under random disturbance, so a loose check): "
    f"*consistent* if each terminal position component is within "
    f"{TRAJECTORY_TOLERANCE['position_m']:g} m of the paper's, each velocity component within "
    f"{TRAJECTORY_TOLERANCE['velocity_m_s']:g} m/s and the fuel within "
    f"{100 * TRAJECTORY_TOLERANCE['fuel_fraction']:g} % of 455.5 kg, otherwise *differs*. "
    "A claim whose data this run does not hold is *not available*. "
    "*Consistent* means our data cannot tell our value from the paper's at the 95 % level; it "
    "does not prove equality. The intervals are conditional on our runs (episodes resampled "
    "within each run). "
    "**Scale**: a verdict grades the paper only at paper scale. Below it every verdict carries "
    "'(reduced scale)' and the column `graded_at` states the scale; the smoke preset grades "
    "nothing (*not graded (smoke)*)."
)

#: How Table 3's rows map to ours.
TABLE3_MAPPING = (
    "by A-seed index: the paper's 'Pretrained - seed i' (i = 1..5) is our best pretrained "
    "agent's A-dagger seed i - 1 (the select stage's first five init seeds); the paper's "
    "'Best A seed' is our selected best A seed (lander.experiments.SELECTION_RULE)"
)

#: How Table 4's rows map to ours.
TABLE4_MAPPING = (
    "by pair label: the paper's (80, 4) and (160, 16) rows are compared with our episodes of "
    "the same (minibatch, steps per update) pair, whatever rank that pair has among our "
    "Pareto frequencies (the rank is in the note); |k-velocity| as in the paper"
)

#: Stages the report reads, in pipeline order (notebook_setup checks they are current).
REPORT_STAGES: tuple[str, ...] = tuple(experiments.STAGES)

#: Outcomes that agree with the paper / disagree with it (before the scale suffix).
AGREE: tuple[str, ...] = ("consistent", "matches", "supports")
DIFFER: tuple[str, ...] = ("differs", "does not support")
#: Appended to every graded verdict below paper scale.
REDUCED_SUFFIX = " (reduced scale)"
#: The verdict of every claim under the smoke preset.
SMOKE_VERDICT = "not graded (smoke)"
_NOT_AVAILABLE = "not available"
_HARDWARE = "not graded (hardware-specific)"

#: Columns of :func:`build_report`, in order.
REPORT_COLUMNS: tuple[str, ...] = (
    "key",
    "claim",
    "ref",
    "unit",
    "paper",
    "ours",
    "difference",
    "ci_low",
    "ci_high",
    "n",
    "rule",
    "verdict",
    "graded_at",
    "note",
)

_TABLE5_AGENTS = {
    "Pretrained": "pretrained",
    "Offline updated": "offline_updated",
    "Online updated": "online_updated",
}


# ---------------------------------------------------------------------------------------
# Verdict logic (pure functions, tested on synthetic inputs)
# ---------------------------------------------------------------------------------------


def scale_of(cfg: Config) -> str:
    """'paper', 'reduced' or 'smoke': the scale a verdict is reached at.

    A ``paper`` preset changed by dotted overrides (its hash differs from the pristine
    preset's) counts as reduced (``Config.is_paper_scale``).
    """
    if cfg.preset == "smoke":
        return "smoke"
    if cfg.is_paper_scale:
        return "paper"
    return "reduced"


def graded_at(cfg: Config) -> str:
    """The scale statement of every row (the preset's scale note, plus any override)."""
    if cfg.preset == "paper" and not cfg.is_paper_scale:
        return f"{cfg.scale_note} (changed by overrides: NOT paper scale)"
    return cfg.scale_note


def grade(outcome: str, scale: str) -> str:
    """The verdict shown for a rule ``outcome`` at a ``scale`` (see :func:`scale_of`).

    At paper scale the outcome is the verdict; at reduced scale an agreeing or differing
    outcome gets :data:`REDUCED_SUFFIX`; under smoke nothing is graded.
    """
    if scale not in ("paper", "reduced", "smoke"):
        raise ValueError(f"unknown scale {scale!r}")
    if scale == "smoke":
        return SMOKE_VERDICT
    if scale == "reduced" and outcome in AGREE + DIFFER:
        return outcome + REDUCED_SUFFIX
    return outcome


def interval_outcome(paper_value: float, ci_low: float, ci_high: float) -> str:
    """'consistent' if ``ci_low <= paper_value <= ci_high``, 'differs' otherwise, and
    'not available' when the interval is undefined (NaN, e.g. an SD of one episode)."""
    if not (math.isfinite(ci_low) and math.isfinite(ci_high)):
        return _NOT_AVAILABLE
    return "consistent" if ci_low <= paper_value <= ci_high else "differs"


def exact_outcome(paper_value: Any, ours: Any) -> str:
    """'matches' on exact equality (sets compare as sets), 'differs' otherwise."""
    if ours is None:
        return _NOT_AVAILABLE
    return "matches" if paper_value == ours else "differs"


def timing_outcome(max_update_s: float, sampling_time_s: float = 0.2) -> str:
    """'supports' the claim that updates fit within the sampling time if the longest timed
    update is strictly shorter than it, else 'does not support'."""
    if not math.isfinite(max_update_s):
        return _NOT_AVAILABLE
    return "supports" if max_update_s < sampling_time_s else "does not support"


def tolerance_outcome(paper_value: float, ours: float, tolerance: float) -> str:
    """'consistent' if ``|ours - paper_value| <= tolerance``, else 'differs'."""
    if not math.isfinite(ours):
        return _NOT_AVAILABLE
    return "consistent" if abs(ours - paper_value) <= tolerance else "differs"


def _row(
    claim: PaperValue,
    *,
    paper_value: Any,
    ours: Any,
    outcome: str,
    rule: str,
    cfg: Config,
    difference: float = math.nan,
    ci: tuple[float, float] = (math.nan, math.nan),
    n: int | None = None,
    note: str = "",
) -> dict[str, Any]:
    return {
        "key": claim.key,
        "claim": claim.description,
        "ref": claim.ref,
        "unit": claim.unit,
        "paper": paper_value,
        "ours": ours,
        "difference": float(difference),
        "ci_low": float(ci[0]),
        "ci_high": float(ci[1]),
        "n": n,
        "rule": rule,
        "verdict": grade(outcome, scale_of(cfg)),
        "graded_at": graded_at(cfg),
        "note": note,
    }


def _missing_row(
    claim: PaperValue, rule: str, cfg: Config, note: str, *, paper_value: Any = None
) -> dict[str, Any]:
    return _row(
        claim,
        paper_value=claim.value if paper_value is None else paper_value,
        ours=math.nan,
        outcome=_NOT_AVAILABLE,
        rule=rule,
        cfg=cfg,
        n=0,
        note=note,
    )


def _strata(values: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    """One stratum for a 1-D array of numbers, else one stratum per element."""
    if isinstance(values, np.ndarray) and values.ndim == 1:
        return [values.astype(float)]
    items = list(values)
    if items and all(np.ndim(v) == 0 for v in items):
        return [np.asarray(items, dtype=float)]
    return [np.asarray(v, dtype=float).ravel() for v in items]


def _row_key(label: str) -> str:
    """Key fragment of a Table 3/5 row label, as in :func:`lander.paper.all_claims`
    ('Pretrained - seed 1' -> 'pretrained_seed1', 'Best A seed' -> 'best_a_seed')."""
    return label.lower().replace(" - ", "_").replace("seed ", "seed").replace(" ", "_")


def compare_claim(
    claim: PaperValue,
    values: np.ndarray | Sequence[np.ndarray],
    statistic: str,
    rng: np.random.Generator,
    cfg: Config,
    *,
    note: str = "",
    n_resamples: int = 2000,
) -> dict[str, Any]:
    """One report row: our ``statistic`` of ``values`` against the paper's, by the interval
    rule (the paper's value inside our stratified-bootstrap 95 % interval).

    Args:
        claim: The paper's claim (value in the unit of ``values``).
        values: Per-episode values (1-D), or one array per stratum (run).
        statistic: 'median', 'sd', 'mean' or 'iqm' (see :func:`metrics.compare_to_paper`).
        rng: Generator for the bootstrap.
        cfg: The configuration the values come from (its scale qualifies the verdict).
        note: Where our value comes from.
        n_resamples: Bootstrap resamples.
    """
    rule = f"paper {statistic} in our 95 % bootstrap CI of the {statistic}"
    arr = [a for a in _strata(values) if a.size]
    if not arr:
        return _missing_row(claim, rule, cfg, note or "no episodes")
    v = metrics.compare_to_paper(arr, claim, rng, statistic=statistic, n_resamples=n_resamples)
    return _row(
        claim,
        paper_value=v.paper,
        ours=v.ours,
        outcome=interval_outcome(v.paper, v.ci_low, v.ci_high),
        rule=rule,
        cfg=cfg,
        difference=v.difference,
        ci=(v.ci_low, v.ci_high),
        n=v.n,
        note=note,
    )


# ---------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------


def require_stages(cfg: Config, stages: Iterable[str], root: Path | None = None) -> None:
    """Raise :class:`~lander.artifacts.ArtifactError` naming every stage that is missing or
    stale, with the command that recomputes it."""
    bad = []
    for s in stages:
        st = experiments.stage_status(cfg, s, root)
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
                rows.append(_missing_row(claim, f"paper {stat} in our 95 % CI", cfg, note))
                continue
            values = records[metric].to_numpy(dtype=float)
            if absolute_k and metric == "k_velocity":
                values = np.abs(values)
            rows.append(
                compare_claim(claim, values, stat, rng, cfg, note=note, n_resamples=n_resamples)
            )
    return rows


def _table3(claims, cfg, rng, root, n_resamples) -> list[dict[str, Any]]:
    sel = experiments.load_selection(cfg, root)
    df = experiments.load_records(cfg, "select", root)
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
        rows += _table_rows(claims, "table3", _row_key(label), run, rng, cfg, note, n_resamples)
    return rows


def _table4(claims, cfg, rng, root, n_resamples) -> list[dict[str, Any]]:
    df = experiments.load_records(cfg, "pareto", root)
    par = experiments.load_pareto(cfg, root)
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


def _table5(claims, cfg, rng, root, n_resamples) -> list[dict[str, Any]]:
    df = experiments.load_records(cfg, "evaluate", root)
    rows = []
    for label, agent in _TABLE5_AGENTS.items():
        run = df[df["agent"] == agent]
        note = f"our '{agent}' agent, {len(run)} evaluation episodes"
        rows += _table_rows(claims, "table5", _row_key(label), run, rng, cfg, note, n_resamples)
    return rows


def _fuel_difference(claims, cfg, rng, root, n_resamples) -> list[dict[str, Any]]:
    claim = claims["sec4_3.fuel_difference_pretrained_vs_online"]
    rule = "paper value in our 95 % paired-bootstrap CI of the difference of medians"
    df = experiments.load_records(cfg, "evaluate", root)
    a = df[df["agent"] == "pretrained"].set_index("episode")["fuel_used"]
    b = df[df["agent"] == "online_updated"].set_index("episode")["fuel_used"]
    both = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner")
    if both.empty:
        return [_missing_row(claim, rule, cfg, "no evaluation episodes")]
    xa, xb = both["a"].to_numpy(float), both["b"].to_numpy(float)
    idx = rng.integers(0, len(both), size=(n_resamples, len(both)))
    reps = np.median(xa[idx], axis=1) - np.median(xb[idx], axis=1)
    low, high = (float(q) for q in np.quantile(reps, [0.025, 0.975]))
    ours = float(np.median(xa) - np.median(xb))
    return [
        _row(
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


def _figure7(claims, cfg, root) -> list[dict[str, Any]]:
    df = experiments.load_records(cfg, "evaluate", root)
    speed = df["k_velocity"].abs()
    frac = speed.lt(2.0).groupby(df["agent"]).mean()
    c1 = claims["fig7.k_velocity_majority_below"]
    worst = float(frac.min())
    rows = [
        _row(
            c1,
            paper_value="> 50 % below 2 m/s for every agent",
            ours=f"{100 * worst:.1f} % (lowest agent)",
            outcome="supports" if worst > 0.5 else "does not support",
            rule="supports if every agent has > 50 % of |v_k| < 2 m/s",
            cfg=cfg,
            n=len(df),
            note=", ".join(f"{a}: {100 * f:.1f} %" for a, f in frac.items()),
        )
    ]
    c2 = claims["fig7.k_velocity_outliers_above"]
    fast = int(speed.gt(3.0).sum())
    rows.append(
        _row(
            c2,
            paper_value="some episodes with |v_k| > 3 m/s",
            ours=f"{fast} of {len(df)} episodes",
            outcome="supports" if fast > 0 else "does not support",
            rule="supports if at least one episode has |v_k| > 3 m/s",
            cfg=cfg,
            n=len(df),
        )
    )
    return rows


def _supports(ok: bool) -> str:
    return "supports" if ok else "does not support"


def _qualitative(cfg, root) -> list[dict[str, Any]]:
    """The paper's qualitative readings of Figures 5-6, Table 5, Table 3 and Section 4.1,
    each graded by a stated rule, evaluated on the paper's own numbers too where it gives
    them."""
    rows: list[dict[str, Any]] = []
    ev = experiments.load_records(cfg, "evaluate", root)
    agents = {"pretrained": "Pretrained", "offline_updated": "Offline updated"}
    agents["online_updated"] = "Online updated"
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
        _row(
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
        _row(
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

    sel = experiments.load_selection(cfg, root)
    recs = experiments.load_records(cfg, "select", root)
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
        _row(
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
        _row(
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

    logs = experiments.load_pretrain_logs(cfg, root)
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
        _row(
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
        _row(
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


def _pretrain_reward(claims, cfg, rng, root, n_resamples) -> list[dict[str, Any]]:
    sel = experiments.load_selection(cfg, root)
    logs = experiments.load_pretrain_logs(cfg, root)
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


def _pareto_claims(claims, cfg, root) -> list[dict[str, Any]]:
    par = experiments.load_pareto(cfg, root)
    df = experiments.load_records(cfg, "pareto", root)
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
            _row(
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
        _row(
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
        _row(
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
        _row(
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


def _timing(claims, cfg, root) -> list[dict[str, Any]]:
    d = experiments.require_current(cfg, "timing", root)
    total = np.asarray(artifacts.load_npz(d / "timing.npz")["total_s"], dtype=float)
    summary = artifacts.load_json(d / "summary.json")
    hw = summary.get("hardware", {})
    where = f"timed on {hw.get('cpu', '?')} ({hw.get('cores', '?')} cores), 1 thread"
    dt = cfg.env.dt
    med, mx, over = float(np.median(total)), float(total.max()), int((total > dt).sum())
    lo, hi = claims["fig11.typical_update_time_low"], claims["fig11.typical_update_time_high"]
    rows = [
        _row(
            _custom(
                "fig11.typical_update_time",
                math.nan,
                "s",
                lo.ref,
                "most update times lie between 0.05 s and 0.10 s (ours: the median)",
            ),
            paper_value=f"{lo.value:g}-{hi.value:g}",
            ours=med,
            outcome=_HARDWARE,
            rule="shown, not graded (Jetson Nano 2GB vs our computer)",
            cfg=cfg,
            n=total.size,
            note=where,
        )
    ]
    for key, ours in (("fig11.max_update_time", mx), ("fig11.n_updates_over_sampling_time", over)):
        c = claims[key]
        rows.append(
            _row(
                c,
                paper_value=c.value,
                ours=ours,
                outcome=_HARDWARE,
                rule="shown, not graded (Jetson Nano 2GB vs our computer)",
                cfg=cfg,
                difference=ours - c.value,
                n=total.size,
                note=where,
            )
        )
    rows.append(
        _row(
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


def _trajectory(claims, cfg, root) -> list[dict[str, Any]]:
    d = experiments.require_current(cfg, "trajectory", root)
    final = np.asarray(artifacts.load_npz(d / "trajectory.npz")["states"], dtype=float)[-1]
    summary = artifacts.load_json(d / "summary.json")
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
                _row(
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
        _row(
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
    cfg: Config, rng_seed: int = 0, *, root: Path | None = None, n_resamples: int = 2000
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
    require_stages(cfg, REPORT_STAGES, root)
    rng = np.random.default_rng(rng_seed)
    claims = _claims()
    rows: list[dict[str, Any]] = []
    rows += _table3(claims, cfg, rng, root, n_resamples)
    rows += _table4(claims, cfg, rng, root, n_resamples)
    rows += _table5(claims, cfg, rng, root, n_resamples)
    rows += _fuel_difference(claims, cfg, rng, root, n_resamples)
    rows += _pretrain_reward(claims, cfg, rng, root, n_resamples)
    rows += _pareto_claims(claims, cfg, root)
    rows += _figure7(claims, cfg, root)
    rows += _timing(claims, cfg, root)
    rows += _trajectory(claims, cfg, root)
    rows += _qualitative(cfg, root)
    out = pd.DataFrame(rows, columns=list(REPORT_COLUMNS))
    out["paper"] = out["paper"].astype(object)
    out["ours"] = out["ours"].astype(object)
    out["n"] = out["n"].astype("Int64")
    return out


# ---------------------------------------------------------------------------------------
# Summaries generated from the report
# ---------------------------------------------------------------------------------------


def _base(verdict: str) -> str:
    return verdict.removesuffix(REDUCED_SUFFIX)


def verdict_counts(report: pd.DataFrame) -> dict[str, int]:
    """Claims that agree ('consistent', 'matches', 'supports'), differ ('differs', 'does not
    support') and are not graded (everything else), whatever the scale suffix."""
    base = report["verdict"].map(_base)
    agree = int(base.isin(AGREE).sum())
    differ = int(base.isin(DIFFER).sum())
    return {"consistent": agree, "differ": differ, "not graded": len(report) - agree - differ}


def summary_sentence(report: pd.DataFrame, cfg: Config) -> str:
    """'N claims consistent, M differ, K not graded', qualified by the scale."""
    c = verdict_counts(report)
    text = (
        f"{len(report)} claims: {c['consistent']} consistent with the paper (including "
        f"matches and supported claims), {c['differ']} differ, {c['not graded']} not graded."
    )
    scale = scale_of(cfg)
    if scale == "smoke":
        return text + " This is a smoke run: nothing is graded and its numbers mean nothing."
    if scale == "reduced":
        return (
            text + f" Every grade is at reduced scale ({graded_at(cfg)}), not a grade of the "
            "paper at its own scale."
        )
    return text + " Graded at the paper's scale."


#: Report groups by claim-key prefix (first match wins), in report order.
_GROUPS: tuple[tuple[str, str], ...] = (
    ("qual.table3.", "Table 3: the best pretrained agent's A-dagger seeds"),
    ("qual.table5.", "Table 5: pretrained, offline and online updated agents"),
    ("qual.sec4_1.", "Pretraining (Section 4.1)"),
    ("qual.figs5_6.", "Terminal positions (Figures 5-6)"),
    ("table3.", "Table 3: the best pretrained agent's A-dagger seeds"),
    ("table4.", "Table 4: the two most frequent Pareto pairs"),
    ("table5.", "Table 5: pretrained, offline and online updated agents"),
    ("sec4_3.fuel_difference", "Table 5: pretrained, offline and online updated agents"),
    ("sec4_1.", "Pretraining (Section 4.1)"),
    ("sec4_2.", "Hyperparameter selection (Section 4.2)"),
    ("fig7.", "Terminal k-velocity (Figure 7)"),
    ("fig11.", "Update times (Figure 11)"),
    ("sec4_3.updates", "Update times (Figure 11)"),
    ("sec4_3.sample.", "Sample trajectory (Section 4.3)"),
)


def claim_group(key: str) -> str:
    """The table, figure or section a report row belongs to (for summaries)."""
    for prefix, group in _GROUPS:
        if key.startswith(prefix):
            return group
    return "Other"


def _claim_line(kind: str, r: pd.Series) -> str:
    ci = f" (95 % CI {_fmt(r['ci_low'])} to {_fmt(r['ci_high'])})" if pd.notna(r["ci_low"]) else ""
    return f"    - {kind}: `{r['key']}`: paper {_fmt(r['paper'])}, ours {_fmt(r['ours'])}{ci}"


def supports_markdown(report: pd.DataFrame, cfg: Config, max_listed: int = 8) -> str:
    """Markdown for "What this run supports and what it does not", generated from the table.

    Groups the claims by the table, figure or section they come from and gives, for each
    group, how many agree, differ and are not graded, naming the differing claims (and, in
    small groups, the agreeing ones) with our value and the paper's.
    """
    scale = scale_of(cfg)
    if scale == "smoke":
        return (
            "This smoke run supports **nothing** about the paper: it only shows that every "
            "stage runs and that the report can be built. No claim is graded."
        )
    lines = []
    if scale == "reduced":
        lines.append(
            f"*All statements below are at reduced scale ({graded_at(cfg)}); they say what "
            "this replication found, not whether the paper holds at its own scale.*\n"
        )
    report = report.assign(
        _group=report["key"].map(claim_group), _base=report["verdict"].map(_base)
    )
    for group, g in report.groupby("_group", sort=False):
        agree = g[g["_base"].isin(AGREE)]
        differ = g[g["_base"].isin(DIFFER)]
        other = g[~g["_base"].isin(AGREE + DIFFER)]
        parts = [f"{len(agree)} of {len(g)} claims agree", f"{len(differ)} differ"]
        if len(other):
            why = ", ".join(
                f"{n} {v.removeprefix('not graded (').removesuffix(')')}"
                for v, n in other["_base"].value_counts().items()
            )
            parts.append(f"{len(other)} not graded ({why})")
        lines.append(f"- **{group}**: " + "; ".join(parts) + ".")
        if len(g) <= max_listed:
            lines += [_claim_line("agrees", r) for _, r in agree.iterrows()]
        lines += [_claim_line("differs", r) for _, r in differ.head(max_listed).iterrows()]
        if len(differ) > max_listed:
            lines.append(f"    - ... and {len(differ) - max_listed} more that differ")
    c = verdict_counts(report)
    lines.append(
        f"\nIn all, {c['consistent']} claims agree and {c['differ']} differ; "
        f"{c['not graded']} are not graded."
    )
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.4g}"
    return str(v)


def display_frame(frame: pd.DataFrame) -> pd.DataFrame:
    """A copy of a report-like frame with every number as text (4 significant digits),
    blanks for NaN; for display only."""
    return frame.map(_fmt)


# ---------------------------------------------------------------------------------------
# Across seeds (beyond the paper's best-seed protocol)
# ---------------------------------------------------------------------------------------

_STATISTICS: dict[str, Callable[..., Any]] = {
    "median": np.median,
    "iqm": metrics.iqm,
    "mean": np.mean,
}


def _ci(
    strata: list[np.ndarray], stat: str, rng: np.random.Generator, n_resamples: int
) -> tuple[float, float, float]:
    ci = metrics.stratified_bootstrap_ci(
        strata, _STATISTICS[stat], n_resamples=n_resamples, rng=rng
    )
    return ci.point, ci.low, ci.high


def across_seeds(
    cfg: Config, rng_seed: int = 0, *, root: Path | None = None, n_resamples: int = 2000
) -> pd.DataFrame:
    """Terminal metrics and pretraining reward over all seeds, next to the best seed's.

    Three scopes, each a pooled statistic with a stratified-bootstrap 95 % interval (strata =
    runs, episodes resampled within each run):

    * ``all``: every pretrained agent x its first ``select.init_seeds`` A-dagger seeds (the
      balanced grid of the select stage: each agent equally weighted);
    * ``best_agent``: the best pretrained agent x all its ``select.best_agent_seeds`` A seeds;
    * ``best_seed``: the selected run (best agent, best A seed), the paper's protocol.

    ``run_min``/``run_max`` are the lowest and highest per-run statistic in the ``all`` scope,
    and ``selection_gap`` is best_seed - all: how much the seed picking moves the number.
    ``paper_best_seed`` is Table 3's 'Best A seed' median (and -28.5 for the reward mean).
    The pretraining rows use each seed's last 100 episodes (strata = pretraining seeds).
    """
    require_stages(cfg, ("pretrain", "select"), root)
    rng = np.random.default_rng(rng_seed)
    sel = experiments.load_selection(cfg, root)
    df = experiments.load_records(cfg, "select", root)
    best_agent, best_init = sel["best_agent"], sel["best_init_seed"]
    scopes = {
        "all": df[df["init_seed"] < cfg.select.init_seeds],
        "best_agent": df[df["agent_seed"] == best_agent],
        "best_seed": df[(df["agent_seed"] == best_agent) & (df["init_seed"] == best_init)],
    }
    t3 = paper.table3()
    rows = []
    for metric in METRICS:
        for stat in ("median", "iqm"):
            row: dict[str, Any] = {
                "quantity": metric,
                "unit": {"fuel_used": "kg", "ij_position": "m"}.get(metric, "m/s"),
                "statistic": stat,
            }
            for scope, sub in scopes.items():
                strata = [
                    g[metric].to_numpy(float)
                    for _, g in sub.groupby(["agent_seed", "init_seed"], sort=True)
                ]
                point, low, high = _ci(strata, stat, rng, n_resamples)
                row |= {
                    scope: point,
                    f"{scope}_ci_low": low,
                    f"{scope}_ci_high": high,
                    f"{scope}_runs": len(strata),
                }
                if scope == "all":
                    per_run = [float(_STATISTICS[stat](s)) for s in strata]
                    row |= {"run_min": min(per_run), "run_max": max(per_run)}
            row["selection_gap"] = row["best_seed"] - row["all"]
            row["paper_best_seed"] = (
                float(t3.loc["Best A seed", (metric, "median")]) if stat == "median" else math.nan
            )
            rows.append(row)
    logs = experiments.load_pretrain_logs(cfg, root)
    last = {s: np.asarray(log["reward"], dtype=float)[-100:] for s, log in logs.items()}
    for stat in ("mean", "iqm"):
        row = {"quantity": "pretrain_last100_reward", "unit": "", "statistic": stat}
        point, low, high = _ci(list(last.values()), stat, rng, n_resamples)
        row |= {"all": point, "all_ci_low": low, "all_ci_high": high, "all_runs": len(last)}
        per_seed = [float(_STATISTICS[stat](v)) for v in last.values()]
        row |= {"run_min": min(per_seed), "run_max": max(per_seed)}
        point, low, high = _ci([last[best_agent]], stat, rng, n_resamples)
        row |= {
            "best_seed": point,
            "best_seed_ci_low": low,
            "best_seed_ci_high": high,
            "best_seed_runs": 1,
        }
        row["selection_gap"] = row["best_seed"] - row["all"]
        row["paper_best_seed"] = (
            paper.SCALARS["sec4_1.best_pretrained_last100_mean_reward"].value
            if stat == "mean"
            else math.nan
        )
        rows.append(row)
    columns = ["quantity", "unit", "statistic"]
    for scope in scopes:
        columns += [scope, f"{scope}_ci_low", f"{scope}_ci_high", f"{scope}_runs"]
    columns += ["run_min", "run_max", "selection_gap", "paper_best_seed"]
    out = pd.DataFrame(rows).reindex(columns=columns)
    for scope in scopes:
        out[f"{scope}_runs"] = out[f"{scope}_runs"].astype("Int64")
    return out


# ---------------------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------------------

_KEY_PACKAGES = ("python", "numpy", "scipy", "torch", "gymnasium", "casadi", "pandas")


def _join(d: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in d.items())


def provenance_table(
    cfg: Config, *, root: Path | None = None, allow_missing: bool = False
) -> pd.DataFrame:
    """One row per stage artifact, from its ``provenance.json``.

    Columns: stage, status ('current' or 'stale: why'), preset, config_hash, inputs, seeds,
    episodes, git_commit (12 digits), git_dirty, versions (key packages), hardware, started,
    finished, wall_time_s.

    Raises:
        ArtifactError: if a stage has no artifact (unless ``allow_missing``, which gives it a
            row with status 'missing').
    """
    rows, missing = [], []
    for stage in experiments.STAGES:
        st = experiments.stage_status(cfg, stage, root)
        if not st["exists"]:
            missing.append(stage)
            rows.append({"stage": stage, "status": "missing"})
            continue
        prov = artifacts.load_json(experiments.stage_path(cfg, stage, root) / "provenance.json")
        git = prov.get("git", {})
        versions = prov.get("versions", {})
        hw = prov.get("hardware", {})
        rows.append(
            {
                "stage": stage,
                "status": "current" if st["current"] else f"stale: {st['reason']}",
                "preset": prov.get("preset"),
                "config_hash": prov.get("config_hash"),
                "inputs": _join(prov.get("inputs", {})),
                "seeds": ", ".join(str(s) for s in prov.get("seeds", [])),
                "episodes": _join(prov.get("episodes", {})),
                "git_commit": (git.get("commit") or "")[:12] or None,
                "git_dirty": git.get("dirty"),
                "versions": _join({k: versions[k] for k in _KEY_PACKAGES if k in versions}),
                "hardware": f"{hw.get('cpu', '?')}, {hw.get('cores', '?')} cores, "
                f"{hw.get('system', '?')}",
                "started": prov.get("started"),
                "finished": prov.get("finished"),
                "wall_time_s": prov.get("wall_time_s"),
            }
        )
    if missing and not allow_missing:
        raise artifacts.ArtifactError(
            f"preset {cfg.preset!r} has no artifacts for stages {missing}; run "
            + "; ".join(f"`lander run {s} --preset {cfg.preset}`" for s in missing)
        )
    columns = [
        "stage", "status", "preset", "config_hash", "inputs", "seeds", "episodes", "git_commit",
        "git_dirty", "versions", "hardware", "started", "finished", "wall_time_s",
    ]  # fmt: skip
    return pd.DataFrame(rows).reindex(columns=columns)


def notebook_table(record: dict[str, Any] | None = None) -> pd.DataFrame:
    """Notebooks of the last book build: notebook, preset, papermill parameters (JSON) and
    duration (s), from :func:`lander.bookbuild.execution_record` (or ``record``)."""
    if record is None:
        from lander.bookbuild import execution_record

        record = execution_record()
    rows = [
        {
            "notebook": nb.get("notebook"),
            "preset": record.get("preset"),
            "parameters": json.dumps(nb.get("parameters", {}), sort_keys=True),
            "duration_s": nb.get("duration_s"),
        }
        for nb in record.get("notebooks", [])
    ]
    return pd.DataFrame(rows, columns=["notebook", "preset", "parameters", "duration_s"])


def environment_table(cfg: Config, *, root: Path | None = None) -> pd.DataFrame:
    """Package versions and hardware of this machine beside those recorded by the stages.

    Columns: item, this_machine, recorded (distinct values over the stages' provenance),
    same (whether every stage recorded this machine's value).
    """
    now: dict[str, Any] = artifacts.package_versions()
    hw = artifacts.hardware()
    now |= {f"hardware.{k}": v for k, v in hw.items()}
    recorded: dict[str, set[str]] = {k: set() for k in now}
    for stage in experiments.STAGES:
        p = experiments.stage_path(cfg, stage, root) / "provenance.json"
        if not p.exists():
            continue
        prov = artifacts.load_json(p)
        seen = dict(prov.get("versions", {}))
        seen |= {f"hardware.{k}": v for k, v in prov.get("hardware", {}).items()}
        for k in now:
            if k in seen:
                recorded[k].add(str(seen[k]))
    rows = [
        {
            "item": k,
            "this_machine": str(v),
            "recorded": ", ".join(sorted(recorded[k])),
            "same": recorded[k] <= {str(v)},
        }
        for k, v in now.items()
    ]
    return pd.DataFrame(rows, columns=["item", "this_machine", "recorded", "same"])


def rerun_table(cfg: Config, *, root: Path | None = None) -> pd.DataFrame:
    """How to re-run each stage: the command, what it needs, what it does and how long it
    took last time (s)."""
    rows = []
    for name, stage in experiments.STAGES.items():
        st = experiments.stage_status(cfg, name, root)
        rows.append(
            {
                "stage": name,
                "command": f"lander run {name} --preset {cfg.preset}",
                "needs": ", ".join(stage.inputs) or "-",
                "what": stage.description,
                "last_wall_time_s": st.get("wall_time_s"),
            }
        )
    return pd.DataFrame(rows)


def beside_paper(
    groups: dict,
    table: pd.DataFrame,
    cfg: Config,
    rng: np.random.Generator,
    names: tuple[str, ...] = ("row",),
    **kw: Any,
) -> pd.DataFrame:
    """Ours beside the paper for each row of a paper table (Tables 3-5): the median (with our
    95% interval and a verdict graded at this run's scale) and the SD of each metric.

    ``groups`` maps a paper row label to our per-episode records for that row; ``kw`` goes
    to :func:`lander.metrics.compare_summary` (e.g. ``absolute_k_velocity=True`` for Table 4).
    """
    scale = scale_of(cfg)
    parts = {
        row: metrics.compare_summary(g, table.loc[row], rng, **kw)
        for row, g in groups.items()
        if len(g)
    }
    long = pd.concat(parts, names=list(names))
    wide = long[["ours", "paper", "difference"]].unstack("statistic").swaplevel(axis=1)
    wide = wide.reindex(long.index.droplevel("statistic").unique())
    median = long.xs("median", level="statistic")
    ci = [f"[{lo:.2f}, {hi:.2f}]" for lo, hi in zip(median.ci_low, median.ci_high, strict=True)]
    wide[("median", "our 95% CI")] = pd.Series(ci, index=median.index)
    wide[("median", "verdict")] = [grade(v, scale) for v in median["verdict"]]
    order = ["ours", "paper", "difference", "our 95% CI", "verdict"]
    return wide[[("median", c) for c in order] + [("sd", c) for c in order[:3]]]


def long_pretrain_claims(cfg: Config, n_resamples: int = 2000) -> pd.DataFrame:
    """Section 4.1's -28.5 (the paper's best agent's mean reward over its last 100 of 10,000
    episodes) graded against each finished seed of the ``pretrain-long`` stage, beside the
    book's selected agent; the interval rule of :func:`compare_claim`. Empty when no long
    seed has finished."""
    claim = paper.SCALARS["sec4_1.best_pretrained_last100_mean_reward"]
    rng = np.random.default_rng(0)
    rows = []
    for s, log in experiments.load_long_pretrain_logs(cfg).items():
        if log["partial"]:
            continue
        r = np.asarray(log["reward"], dtype=float)
        note = f"long seed {s}: mean of its last 100 of {r.size} episodes"
        rows.append(
            {
                "seed": s,
                **compare_claim(
                    claim, r[-100:], "mean", rng, cfg, note=note, n_resamples=n_resamples
                ),
            }
        )
    return pd.DataFrame(rows)
