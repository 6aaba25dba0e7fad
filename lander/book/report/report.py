"""The reproduction report as chapter 11 shows it: the graded claims
(:func:`lander.book.report.claims.build_report`, one row per claim of Tables 3-5, the
pretraining reward of Section 4.1, the Pareto search of Section 4.2, the update times of
Figure 11 and the sample trajectory of Section 4.3, each with a verdict by the rule
:data:`lander.book.report.verdicts.VERDICT_RULE`) summarised in grids and sentences
(:func:`summary_markdown`, :func:`verdict_grid`, :func:`supports_markdown`), and beyond the
paper's best-seed protocol (its conclusion asks for a seed-agnostic assessment):
:func:`across_seeds`, medians and interquartile means over *all* pretraining seeds and
A-dagger seeds, next to the selected seed's values. Every verdict is qualified by the scale
it was reached at: only the ``paper`` preset grades the paper; reduced presets mark every
verdict "(reduced scale)" and the smoke preset grades nothing.

All randomness comes from ``np.random.default_rng(rng_seed)``, consumed in a fixed order, so a
report is a deterministic function of the artifacts and the seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import paper
from lander.analysis import metrics
from lander.book.kit.layout import Code
from lander.book.kit.verdict_words import AGREE, DIFFER, REDUCED_SUFFIX
from lander.book.report.claims import require_stages
from lander.book.report.verdicts import (
    compare_claim,
    grade,
    graded_at,
    scale_of,
)
from lander.config import Config
from lander.paper import METRICS
from lander.pipeline import stages

# ---------------------------------------------------------------------------------------
# Summaries generated from the report
# ---------------------------------------------------------------------------------------


def base_verdict(verdict: str) -> str:
    return verdict.removesuffix(REDUCED_SUFFIX)


def verdict_counts(report: pd.DataFrame) -> dict[str, int]:
    """Claims that agree ('consistent', 'matches', 'supports'), differ ('differs', 'does not
    support') and are not graded (everything else), whatever the scale suffix."""
    base = report["verdict"].map(base_verdict)
    agree = int(base.isin(AGREE).sum())
    differ = int(base.isin(DIFFER).sum())
    return {"consistent": agree, "differ": differ, "not graded": len(report) - agree - differ}


def summary_grid(report: pd.DataFrame) -> pd.DataFrame:
    """One row per item of the paper (:func:`claim_group`, in report order), counting its
    claims reproduced (consistent, matches, supports), not reproduced (differs, does not
    support) and not graded."""
    rows: dict[str, dict[str, int]] = {}
    for key, verdict in zip(report["key"], report["verdict"], strict=True):
        row = rows.setdefault(
            claim_group(key), {"reproduced": 0, "not reproduced": 0, "not graded": 0}
        )
        base = base_verdict(verdict)
        col = "reproduced" if base in AGREE else "not reproduced" if base in DIFFER else None
        row[col or "not graded"] += 1
    out = pd.DataFrame.from_dict(rows, orient="index")
    out.index.name = "paper item"
    return out


#: The grading rule in one small table (claim kind, statistic, pass rule); the full text is
#: :data:`VERDICT_RULE`.
GRADING_TABLE: tuple[tuple[str, str, str], ...] = (
    ("Tables 3-5 cells", "median, SD", "paper's value inside our 95 % bootstrap interval"),
    ("Section 4.1 reward, 4.3 fuel gap", "mean, difference", "paper's value inside our 95 % CI"),
    ("Pareto counts and pairs", "count, pair", "exact match"),
    ("Qualitative readings", "stated per claim", "supports / does not support"),
    ("Sample trajectory", "terminal state, fuel", "within 5 m, 1 m/s, 10 % of the fuel"),
    ("Update times", "median, max", "shown, not graded (hardware)"),
)


def summary_markdown(report: pd.DataFrame, cfg: Config) -> str:
    """The one-screen summary the intro opens with: the sentence, the grid and the rule,
    each table's CSV written to the intro's data files (:mod:`lander.book.kit.datafiles`)."""
    from lander.book.kit import datafiles
    from lander.book.kit.layout import table_html

    grid = summary_grid(report)
    rule = pd.DataFrame(GRADING_TABLE, columns=["claim kind", "statistic", "pass rule"])
    rule = rule.set_index("claim kind")
    grid_href = datafiles.write_csv(grid, "claims-per-item", what="summary", page="intro")
    rule_href = datafiles.write_csv(rule, "grading-rule", what="rule", page="intro")
    return "\n\n".join(
        [
            summary_sentence(report, cfg),
            "```{raw} html\n"
            + table_html(
                grid,
                f"Claims of the paper reproduced, not reproduced and not graded, per item; "
                f"preset {cfg.preset}: {cfg.scale_note} (chapter 11 lists every claim).",
                grid_href,
            )
            + "\n```",
            "```{raw} html\n"
            + table_html(rule, "How a claim is graded (the full rule is in chapter 11).", rule_href)
            + "\n```",
        ]
    )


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


def verdict_grid(report: pd.DataFrame) -> pd.DataFrame:
    """Claims per paper item (:func:`claim_group`, in report order) and verdict, the
    verdicts that agree first, then those that differ, then the rest; the scale suffix
    (the same on every graded verdict of a run) is left to the caption."""
    grid = report.assign(
        group=report["key"].map(claim_group), verdict=report["verdict"].map(base_verdict)
    ).pivot_table(
        index="group", columns="verdict", values="key", aggfunc="count", fill_value=0, sort=False
    )
    order = [v for v in (*AGREE, *DIFFER) if v in grid.columns]
    grid = grid[order + [c for c in grid.columns if c not in order]]
    grid.index.name, grid.columns.name = "paper item", None
    return grid


#: Reader names of the provenance chapter's columns (the frames above keep their keys).
READER_NAMES = {
    "stage": "stage",
    "status": "status",
    "preset": "preset",
    "config_hash": "config hash",
    "inputs": "inputs (fingerprints)",
    "seeds": "seeds",
    "episodes": "episodes",
    "git_commit": "commit",
    "git_dirty": "uncommitted changes",
    "versions": "package versions",
    "hardware": "hardware",
    "started": "started",
    "finished": "finished",
    "wall_time_s": "wall time (s)",
    "notebook": "notebook",
    "parameters": "papermill parameters",
    "duration_s": "duration (s)",
    "item": "package or hardware item",
    "this_machine": "this machine",
    "recorded": "recorded by the stages",
    "same": "same",
    "command": "command",
    "needs": "needs",
    "what": "what it does",
    "last_wall_time_s": "last wall time (s)",
}
#: Columns whose values are names a reader types or looks up (shown in code font).
_CODE_COLUMNS = ("stage", "config_hash", "git_commit", "notebook", "command", "item")


def for_reading(frame: pd.DataFrame, index: str | None = None) -> pd.DataFrame:
    """A provenance table as the chapter shows it: identifiers (stage names, hashes,
    commits, commands) in code font, the columns under their reader names
    (:data:`READER_NAMES`), ``index`` (a column) as the row labels."""
    out = frame.copy()
    for c in _CODE_COLUMNS:
        if c in out:
            out[c] = [Code(v) if isinstance(v, str) and v else v for v in out[c]]
    out = out.rename(columns=READER_NAMES)
    return out.set_index(READER_NAMES.get(index, index)) if index else out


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
        _group=report["key"].map(claim_group), _base=report["verdict"].map(base_verdict)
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

#: Reader names of the scopes of :func:`across_seeds` and of its quantities.
SCOPE_NAMES = {"all": "all runs", "best_agent": "best agent", "best_seed": "selected run"}
QUANTITY_NAMES = {
    "ij_position": "ij-position (m)",
    "ij_velocity": "ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "fuel_used": "fuel used (kg)",
    "pretrain_last100_reward": "last-100 pretraining reward",
}


#: The columns of :func:`across_seeds_for_reading` the chapter shows (the rest in details).
ACROSS_SEEDS_SHOWN = [
    "all runs",
    "best agent",
    "selected run",
    "selection gap (selected run - all runs)",
    "paper (best A seed)",
]


def across_seeds_for_reading(seeds: pd.DataFrame) -> pd.DataFrame:
    """:func:`across_seeds` under reader names: rows by quantity (with its unit) and
    statistic, columns "all runs", "all runs: 95 % low", ..., "selection gap"."""
    out = seeds.copy()
    out["quantity"] = [QUANTITY_NAMES.get(q, q) for q in out["quantity"]]
    names = {
        "run_min": "lowest run",
        "run_max": "highest run",
        "selection_gap": "selection gap (selected run - all runs)",
        "paper_best_seed": "paper (best A seed)",
    }
    for key, label in SCOPE_NAMES.items():
        names |= {
            key: label,
            f"{key}_ci_low": f"{label}: 95 % low",
            f"{key}_ci_high": f"{label}: 95 % high",
            f"{key}_runs": f"{label}: runs",
        }
    out = out.drop(columns=["unit"]).rename(columns=names)
    return out.set_index(["quantity", "statistic"])


def selection_gap_markdown(seeds: pd.DataFrame) -> str:
    """One line per quantity and statistic of :func:`across_seeds`: all runs with their
    interval, the selected run, and the spread of the per-run values."""
    lines = []
    for _, r in seeds.dropna(subset=["selection_gap"]).iterrows():
        spread = r["run_max"] - r["run_min"]
        lines.append(
            f"- {QUANTITY_NAMES.get(r['quantity'], r['quantity'])} ({r['statistic']}): all "
            f"runs {r['all']:.4g} [{r['all_ci_low']:.4g}, {r['all_ci_high']:.4g}], selected "
            f"run {r['best_seed']:.4g}; per-run values span {spread:.4g} {r['unit']}".rstrip()
        )
    return "\n".join(lines)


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
    sel = stages.load_selection(cfg, root)
    df = stages.load_records(cfg, "select", root)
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
    logs = stages.load_pretrain_logs(cfg, root)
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
    to :func:`lander.analysis.metrics.compare_summary` (e.g. ``absolute_k_velocity=True``
    for Table 4).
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
    episodes) graded against each finished seed of the longer of the two runs chapter 3
    sets side by side (:func:`lander.pipeline.stages.logs_at_two_lengths`: the ``long``
    preset's seeds in both its book and the ``book`` preset's); the interval rule of
    :func:`compare_claim`. Empty when no long seed has finished."""
    claim = paper.SCALARS["sec4_1.best_pretrained_last100_mean_reward"]
    rng = np.random.default_rng(0)
    rows = []
    for s, log in stages.logs_at_two_lengths(cfg)["long"].items():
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
