"""What training length buys: every claim's verdict at this preset's pretraining length
beside the verdict of the preset ``cfg.compare_with`` names (``book``, 2,500 episodes per
seed, and ``long``, the paper's 10,000, name each other).

The comparison run is read, never an input: its progress makes nothing of ``cfg`` stale,
and until every stage of it is current the report says how far it has got instead.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from lander.book.kit.verdict_words import AGREE, DIFFER
from lander.book.report.claims import build_report
from lander.book.report.report import base_verdict, verdict_counts
from lander.book.report.verdicts import REPORT_STAGES
from lander.config import Config, load_config
from lander.pipeline import stages


def _outcome(verdict: str) -> str:
    base = base_verdict(verdict)
    return "agrees" if base in AGREE else "differs" if base in DIFFER else "not graded"


def comparison_state(cfg: Config, root: Path | None = None) -> tuple[Config | None, list[str]]:
    """(the comparison preset's config, its report stages that are not current); (None, [])
    when ``cfg`` compares with no other preset."""
    if not cfg.compare_with:
        return None, []
    other = load_config(cfg.compare_with)
    bad = [s for s in REPORT_STAGES if not stages.stage_status(other, s, root)["current"]]
    return other, bad


def progress_sentence(cfg: Config, root: Path | None = None) -> str:
    """Where the comparison run stands when it is not complete: its missing stages and how
    far its pretraining seeds have got (from their logs or checkpoints)."""
    other, bad = comparison_state(cfg, root)
    if other is None:
        return f"Preset `{cfg.preset}` is compared with no other preset."
    if not bad:
        return f"Preset `{other.preset}` is complete: every stage is current."
    _, logs = stages.load_comparison_pretrain_logs(cfg, root)
    seeds = "; ".join(
        f"seed {s}: {len(log['reward']):,} of {int(log['planned_episodes']):,}"
        for s, log in sorted(logs.items())
    )
    never = [s for s in other.dqn.seeds if s not in logs]
    if never:
        seeds += ("; " if seeds else "") + ", ".join(f"seed {s}: not started" for s in never)
    return (
        f"Preset `{other.preset}` ({other.dqn.episodes:,} pretraining episodes per seed) is "
        f"not complete yet, so its verdicts are not shown: stages {', '.join(bad)} are missing "
        f"or stale; its pretraining stands at {seeds}. They appear here once `lander status "
        f"--preset {other.preset}` shows every stage current."
    )


def verdicts_at_both_lengths(
    cfg: Config, report: pd.DataFrame, other_report: pd.DataFrame, other: Config
) -> pd.DataFrame:
    """One row per claim (in ``report``'s order): the paper's value, ours and the verdict at
    ``cfg``'s length and at ``other``'s, and whether the outcome (agrees / differs / not
    graded) changes between the two. A claim only one report holds is kept, the other
    side empty."""
    a = f"{cfg.dqn.episodes:,} episodes ({cfg.preset})"
    b = f"{other.dqn.episodes:,} episodes ({other.preset})"
    left = report.set_index("key")
    right = other_report.set_index("key")
    rows = []
    for key in list(left.index) + [k for k in right.index if k not in left.index]:
        here = left.loc[key] if key in left.index else None
        there = right.loc[key] if key in right.index else None
        ref = here if here is not None else there
        row = {
            "claim": ref["claim"],
            "ref": ref["ref"],
            "paper": ref["paper"],
            f"ours, {a}": None if here is None else here["ours"],
            f"verdict, {a}": "" if here is None else here["verdict"],
            f"ours, {b}": None if there is None else there["ours"],
            f"verdict, {b}": "" if there is None else there["verdict"],
        }
        oa = "" if here is None else _outcome(here["verdict"])
        ob = "" if there is None else _outcome(there["verdict"])
        row["outcome changes"] = "" if not (oa and ob) or oa == ob else f"{oa} -> {ob}"
        rows.append({"key": key, **row})
    return pd.DataFrame(rows)


def lengths_sentence(
    cfg: Config, report: pd.DataFrame, other_report: pd.DataFrame, other: Config
) -> str:
    """'At 2,500 episodes N claims agree ..., at 10,000 M ...; K outcomes change'."""
    both = verdicts_at_both_lengths(cfg, report, other_report, other)
    ca, cb = verdict_counts(report), verdict_counts(other_report)
    changed = int((both["outcome changes"] != "").sum())
    return (
        f"At {cfg.dqn.episodes:,} pretraining episodes per seed ({cfg.preset}) "
        f"{ca['consistent']} of {len(report)} claims agree with the paper and "
        f"{ca['differ']} differ; at {other.dqn.episodes:,} ({other.preset}) "
        f"{cb['consistent']} of {len(other_report)} agree and {cb['differ']} differ. "
        f"{changed} claims change outcome between the two lengths."
    )


def both_lengths(
    cfg: Config, report: pd.DataFrame, root: Path | None = None, rng_seed: int = 0
) -> tuple[pd.DataFrame | None, str]:
    """(the side-by-side table, its summary sentence) when the comparison run is complete;
    (None, where it stands) otherwise."""
    other, bad = comparison_state(cfg, root)
    if other is None or bad:
        return None, progress_sentence(cfg, root)
    other_report = build_report(other, rng_seed, root=root)
    return (
        verdicts_at_both_lengths(cfg, report, other_report, other),
        lengths_sentence(cfg, report, other_report, other),
    )
