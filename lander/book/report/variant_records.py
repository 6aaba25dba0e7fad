"""Chapter 10's records of the sensitivity stage, one training length at a time
(:class:`LengthRecords`), and the variants' rule they are judged by (:func:`moved_side`): what
:mod:`lander.book.report.sensitivity_findings` and :mod:`lander.book.report.first_decision` read."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from lander import artifacts
from lander.config import Config, load_config
from lander.pipeline.protocol import load_protocol
from lander.pipeline.sensitivity_stage import (
    BASELINE,
    load_flights,
    load_objective,
    summary_tasks,
    task_of,
)


@dataclass(frozen=True)
class LengthRecords:
    """One preset's sensitivity stage as the chapter reads it."""

    preset: str
    episodes: int
    """Pretraining episodes per seed."""
    summary: dict[str, Any]
    agents: pd.DataFrame
    flights: pd.DataFrame
    objective: pd.DataFrame
    curves: pd.DataFrame
    """Pretraining curves per 100 episodes (the seeds still training from checkpoints)."""
    complete: bool
    """Whether every planned (variant, seed) has finished (the stage's provenance exists)."""
    variants: tuple[str, ...] = ()
    """The variants this preset pretrains (``sensitivity.variants``)."""
    protocol_variants: tuple[str, ...] = ()
    """The variants this preset flies the paper's protocol under
    (``sensitivity.protocol_variants``)."""
    protocol: pd.DataFrame | None = None
    """Their evaluation episodes (the protocol stage's ``evaluate.npz``), None until the
    stage is current (:func:`lander.pipeline.protocol.load_protocol`)."""
    first_map: pd.DataFrame | None = None
    """Every finished agent's first-decision map, one row per mapped flight
    (``first_map_summary.npz``), None before any."""


def load_length(cfg: Config, root: Path | None = None) -> LengthRecords | None:
    """The sensitivity stage of ``cfg``'s preset (None when nothing of it has finished)."""
    out = artifacts.stage_dir(cfg.preset, "sensitivity", root)
    path = out / "summary.json"
    if not path.exists() or not (out / "agents.npz").exists():
        return None
    summary = artifacts.load_json(path)
    curves, first_map = out / "curves.npz", out / "first_map_summary.npz"
    tasks = summary_tasks(summary)  # the seeds agents.npz was made from, read from their files
    return LengthRecords(
        preset=cfg.preset,
        episodes=cfg.dqn.episodes,
        summary=summary,
        agents=artifacts.load_records(out / "agents.npz"),
        flights=load_flights(cfg, root, tasks),
        objective=load_objective(cfg, root, tasks),
        curves=artifacts.load_records(curves) if curves.exists() else pd.DataFrame(),
        complete=(out / artifacts.PROVENANCE_NAME).exists() and not summary["missing"],
        variants=tuple(cfg.sensitivity.variants),
        protocol_variants=tuple(cfg.sensitivity.protocol_variants),
        protocol=load_protocol(cfg, root) if cfg.sensitivity.protocol_variants else None,
        first_map=artifacts.load_records(first_map) if first_map.exists() else None,
    )


def load_chapter(cfg: Config, root: Path | None = None) -> list[LengthRecords]:
    """This preset's records, then the compared preset's (each only when present), the
    shorter training length first."""
    lengths = [load_length(cfg, root)]
    if cfg.compare_with:
        lengths.append(load_length(load_config(cfg.compare_with), root))
    found = [x for x in lengths if x is not None]
    return sorted(found, key=lambda x: x.episodes)


def pending_variants(x: LengthRecords) -> dict[str, list[int]]:
    """The variants of one length with a planned seed still to finish (in training or not
    started), each with those seeds: the summary's ``missing`` tasks, 'variant seed N'."""
    if "missing" not in x.summary:
        raise ValueError(
            f"the {x.preset} sensitivity summary has no 'missing' list of unfinished tasks; "
            "rewrite it with `lander run sensitivity --stop-after 0`"
        )
    out: dict[str, list[int]] = {}
    for task in x.summary["missing"]:
        variant, seed = task_of(task)
        out.setdefault(variant, []).append(seed)
    return out


def pending_by_length(lengths: list[LengthRecords]) -> dict[int, dict[str, list[int]]]:
    """:func:`pending_variants` of every length, keyed by its pretraining episodes."""
    return {x.episodes: pending_variants(x) for x in lengths}


def not_yet_judged(seeds: list[int]) -> str:
    """The verdict of a variant with seeds still to finish."""
    return "not yet judged (seed " + ", ".join(str(s) for s in seeds) + " still to finish)"


def baseline_range(agents: pd.DataFrame, col: str) -> tuple[float, float]:
    base = agents[agents["variant"] == BASELINE][col]
    return float(base.min()), float(base.max())


def moved_side(upper: pd.Series, lower: pd.Series, lo: float, hi: float) -> str:
    """The variants' rule for one measure: 'down' when every seed's ``upper`` end lies below
    the baseline seeds' range [lo, hi], 'up' when every ``lower`` end lies above it, else ''
    (a missing value never moves anything)."""
    if bool((upper < lo).all()):
        return "down"
    return "up" if bool((lower > hi).all()) else ""
