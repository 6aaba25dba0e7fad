"""The reproduction report's verdict rules and the grading of one claim (pure functions,
tested on synthetic inputs)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from lander.analysis import metrics
from lander.book.kit.verdict_words import AGREE, DIFFER, REDUCED_SUFFIX
from lander.config import Config
from lander.paper import PaperValue
from lander.pipeline import stages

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
    "of the episodes, `lander.analysis.metrics.compare_to_paper`), otherwise *differs*. "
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
    "'(reduced scale)' and the column *graded at* states the scale; the smoke preset grades "
    "nothing (*not graded (smoke)*)."
)

#: How Table 3's rows map to ours.
TABLE3_MAPPING = (
    "by A-seed index: the paper's 'Pretrained - seed i' (i = 1..5) is our best pretrained "
    "agent's A-dagger seed i - 1 (the select stage's first five init seeds); the paper's "
    "'Best A seed' is our selected best A seed (lander.pipeline.stages.SELECTION_RULE)"
)

#: How Table 4's rows map to ours.
TABLE4_MAPPING = (
    "by pair label: the paper's (80, 4) and (160, 16) rows are compared with our episodes of "
    "the same (minibatch, steps per update) pair, whatever rank that pair has among our "
    "Pareto frequencies (the rank is in the note); |k-velocity| as in the paper"
)

#: Stages the report reads, in pipeline order (notebook_setup checks they are current).
REPORT_STAGES: tuple[str, ...] = tuple(stages.STAGES)

#: The verdict of every claim under the smoke preset.
SMOKE_VERDICT = "not graded (smoke)"
_NOT_AVAILABLE = "not available"
HARDWARE_NOTE = "not graded (hardware-specific)"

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


# ---------------------------------------------------------------------------------------
# Verdict logic (pure functions, tested on synthetic inputs)
# ---------------------------------------------------------------------------------------


def scale_of(cfg: Config) -> str:
    """'paper', 'reduced' or 'smoke': the scale a verdict is reached at.

    A ``paper`` preset changed by dotted overrides (its hash differs from the pristine
    preset's) counts as reduced (``Config.is_paper_scale``).
    """
    if cfg.is_smoke:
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


def claim_row(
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


def missing_claim_row(
    claim: PaperValue, rule: str, cfg: Config, note: str, *, paper_value: Any = None
) -> dict[str, Any]:
    return claim_row(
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
        return missing_claim_row(claim, rule, cfg, note or "no episodes")
    v = metrics.compare_to_paper(arr, claim, rng, statistic=statistic, n_resamples=n_resamples)
    return claim_row(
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
