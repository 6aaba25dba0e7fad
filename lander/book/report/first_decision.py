"""Chapter 10's first-decision map per variant: where each variant's agents rank their own
first action of a free fall among the 147 by what they earn, judged against the baseline
seeds by the variants' rule (:func:`lander.book.report.variant_records.moved_side`)."""

from __future__ import annotations

import pandas as pd

from lander.analysis import bellman_stats
from lander.book.report.variant_records import (
    BASELINE,
    LengthRecords,
    moved_side,
    not_yet_judged,
    pending_variants,
)

#: The measures of the first-decision map a variant is judged on (per seed, its mapped free
#: falls; :func:`lander.analysis.bellman_stats.map_agent_table`), each with what a move up and a
#: move down mean.
FIRST_DECISION_MEASURES = {
    "rank": ("its own first action ranks worse", "its own first action ranks better"),
    "map_better_k2": ("more 13 kN first actions earn more", "fewer 13 kN first actions earn more"),
    "rho": ("orders the 147 better", "orders the 147 worse"),
}


def first_decision_table(lengths: list[LengthRecords]) -> pd.DataFrame:
    """Per variant of each length, its first-decision map on its first free falls
    (:func:`lander.pipeline.sensitivity_stage.mapped_episodes`), seeds side by side: the median
    rank of the agent's own first action among the 147 by what they earn (1: none earns
    more), the mean share of the k-braking (13 kN) first actions that earn more than it,
    and the median Spearman rho of Q(s_0, .) against what the 147 earn, each judged by the
    variants' rule against the same length's baseline seeds, the first row of each length
    (:data:`FIRST_DECISION_MEASURES`; a seed without a mapped free fall moves nothing); a
    variant with seeds still to finish is not yet judged."""
    rows = []
    for x in lengths:
        if x.first_map is None or not len(x.first_map):
            continue
        t = bellman_stats.map_agent_table(x.first_map, by=("variant", "seed"))
        ff = t[t["group"] == bellman_stats.FREE_FALL]
        base = ff[ff["variant"] == BASELINE]
        if not len(base):
            continue
        pending = pending_variants(x)
        mapped = x.first_map.groupby(["variant", "seed"])["episode"].nunique()
        rows.append({"episodes": x.episodes, **_seed_cells(BASELINE, base)} | {"verdict": BASE_ROW})
        for variant, v in ff[ff["variant"] != BASELINE].groupby("variant", sort=False):
            moves = []
            for col, (up, down) in FIRST_DECISION_MEASURES.items():
                lo, hi = float(base[col].min()), float(base[col].max())
                side = moved_side(v[col], v[col], lo, hi) if len(v) == mapped[variant].size else ""
                moves += [up] if side == "up" else [down] if side == "down" else []
            still = pending.get(variant)
            verdict = "; ".join(moves) if moves else "nothing measurable"
            rows.append(
                {"episodes": x.episodes, **_seed_cells(variant, v)}
                | {"verdict": not_yet_judged(still) if still else verdict}
            )
    return pd.DataFrame(rows)


#: The verdict cell of each length's baseline row.
BASE_ROW = "the range every variant is judged against"


def _seed_cells(variant: str, v: pd.DataFrame) -> dict[str, str]:
    """One agent group's cells of :func:`first_decision_table`, its seeds side by side."""
    return {
        "variant": variant,
        "seeds": ", ".join(str(s) for s in v["seed"]),
        "free falls mapped": ", ".join(str(int(n)) for n in v["n"]),
        "own first action's rank of 147 (median)": ", ".join(f"{r:.0f}" for r in v["rank"]),
        "13 kN first actions that earn more": ", ".join(
            f"{100 * b:.0f} %" for b in v["map_better_k2"]
        ),
        "Spearman rho (median)": ", ".join(f"{r:.2f}" for r in v["rho"]),
    }


def first_decision_sentence(table: pd.DataFrame, verdicts: pd.DataFrame | None = None) -> str:
    """:func:`first_decision_table` in a sentence: which judged variants change how their
    agents rank the first decision of a free fall; with the variants' own ``verdicts``
    (:func:`lander.book.report.sensitivity_findings.all_verdicts`), whether those that rank
    their own first action better also free-fall less."""
    if not len(table) or not (table["variant"] != BASELINE).any():
        return "No variant's first decision has been mapped yet."
    variants = table[table["variant"] != BASELINE]
    judged = variants[~variants["verdict"].str.startswith("not yet judged")]
    if not len(judged):
        return "No variant with its first decision mapped has finished all its seeds yet."
    moved = judged[judged["verdict"] != "nothing measurable"]
    if not len(moved):
        return (
            f"Of {len(judged)} variants judged on their first decisions, none moves any of "
            "the three measures beyond the baseline seeds' range."
        )
    said = "; ".join(
        f"{r['variant']} ({r['episodes']:,}): {r['verdict']}" for _, r in moved.iterrows()
    )
    rest = len(judged) - len(moved)
    text = f"Of {len(judged)} variants judged on their first decisions: {said}" + (
        f"; the other {rest} move none of the three measures." if rest else "."
    )
    found = ranked_better(table, verdicts)
    if found is not None:
        text += " " + ranked_better_sentence(*found)
    return text


def ranked_better(
    table: pd.DataFrame, verdicts: pd.DataFrame | None
) -> tuple[list[str], list[str]] | None:
    """The judged variants of :func:`first_decision_table` whose own first action ranks
    better than every baseline seed's, 'variant (episodes)', and those of them whose own
    ``verdicts`` lower the free-fall rate; None without such a variant or without verdicts."""
    if verdicts is None or not len(verdicts) or not len(table):
        return None
    better = table[table["verdict"].str.contains(FIRST_DECISION_MEASURES["rank"][1])]
    if not len(better):
        return None
    said = verdicts.set_index(["episodes", "variant"])["verdict"]
    names, lower = [], []
    for _, r in better.iterrows():
        names.append(f"{r['variant']} ({r['episodes']:,})")
        if "free fall down" in str(said.get((r["episodes"], r["variant"]), "")):
            lower.append(names[-1])
    return names, lower


def ranked_better_sentence(names: list[str], lower: list[str]) -> str:
    """:func:`ranked_better` in a sentence."""
    head = (
        "Of those whose own first action ranks better than every baseline seed's "
        f"({', '.join(names)}), "
    )
    if lower:
        return head + f"{', '.join(lower)} also lower the free-fall rate."
    return head + (
        "none lowers the free-fall rate: ranking the first decision better does not by "
        "itself remove the free fall."
    )
