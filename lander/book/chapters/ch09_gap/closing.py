"""Chapter 9's closing table: every difference from the paper the gap stage measures, each
with its measured cause or marked unexplained, written from the stage's summary alone."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import pandas as pd

from lander.analysis import gap_stats
from lander.book.chapters.ch09_gap.figures import (
    OTHER_LENGTH,
    PRESET_LENGTH,
    count_text,
    number_text,
    pct,
    region_desc,
)
from lander.book.chapters.ch09_gap.followers import follower_span
from lander.book.chapters.ch09_gap.touchdown import touchdown_cause


def _range_text(rows: Sequence[Mapping[str, Any]], key: str, fmt) -> str:
    """ "a" or "a to b": the smallest and largest ``key`` of ``rows``, each through ``fmt``."""
    vals = [r[key] for r in rows if r.get(key) is not None]
    if not vals:
        return "-"
    lo, hi = fmt(min(vals)), fmt(max(vals))
    return lo if lo == hi else f"{lo} to {hi}"


def _planned(rows: Sequence[Mapping[str, Any]]) -> int:
    """The pretraining length the seeds of ``rows`` (one length) run to."""
    return int(rows[0].get("planned_episodes") or rows[0]["trained_episodes"])


def _seeds_name(rows: Sequence[Mapping[str, Any]]) -> str:
    """'the 10,000-episode seeds', with 'at their checkpoints' while one still trains."""
    still = " at their checkpoints" if any(r["partial"] for r in rows) else ""
    return f"the {_planned(rows):,}-episode seeds{still}"


def _apart_text(
    own: Sequence[Mapping[str, Any]], other: Sequence[Mapping[str, Any]], key: str
) -> str:
    """': the ranges do not overlap: the 10,000-episode seeds burn 1 to 23 kg less' (the
    gap between the two ranges' near and far ends, longer training against shorter)."""
    short, long = (own, other) if _planned(own) < _planned(other) else (other, own)
    s = [r[key] for r in short]
    v = [r[key] for r in long]
    if max(v) < min(s):
        near, far, side = min(s) - max(v), max(s) - min(v), "less"
    else:
        near, far, side = min(v) - max(s), max(v) - min(s), "more"
    return (
        f": the ranges do not overlap: {_seeds_name(long)} burn {near:.1f} to {far:.1f} kg "
        f"{side} per seed"
    )


def _follower_touchdown(summary: Mapping[str, Any]) -> str:
    """'; the eq 19-24 tracker with the same actions lands at A to B m/s in the same episodes
    and earns C to D by eq 18 (the agents' flights without a free fall: E to F)'."""
    fol = summary.get("followers", [])
    if not fol or any(r["median_k_velocity"] is None for r in fol):
        return ""
    text = (
        f"; the eq 19-24 tracker with the same actions lands at "
        f"{_range_text(fol, 'median_k_velocity', '{:.2f}'.format)} m/s in the same episodes "
        f"and earns {_range_text(fol, 'median_reward', '{:.1f}'.format)} by eq 18"
    )
    agents = [r for r in summary["lengths"] if r.get("median_reward_bulk") is not None]
    if agents:
        text += (
            f" (the agents' flights without a free fall: "
            f"{_range_text(agents, 'median_reward_bulk', '{:.1f}'.format)}"
        )
        best_f = max(r["median_reward"] for r in fol)
        best_a = max(r["median_reward_bulk"] for r in agents)
        better = "): eq 18 rates the tracker's flights, softer at touchdown, above every agent's"
        text += better if best_f > best_a else ")"
    return text


def _seed_spread(
    own: Sequence[Mapping[str, Any]],
    other: Sequence[Mapping[str, Any]],
    key: str,
    paper: float,
    fmt: str,
) -> str:
    """'; the preset's seeds ...: the paper's X lies within (outside) the range of our N
    seeds' medians': whether the seed-to-seed spread at both lengths covers the paper's."""
    seeds = [r for r in [*own, *other] if r.get(key) is not None]
    if not seeds:
        return ""
    vals = [r[key] for r in seeds]
    where = "within" if min(vals) <= paper <= max(vals) else "outside"
    return (
        f"; per seed, {_seeds_name(own)} give {_range_text(own, key, fmt.format)}: the "
        f"paper's {fmt.format(paper)} lies {where} the range of our {len(seeds)} seeds' "
        f"medians ({_range_text(seeds, key, fmt.format)})"
    )


def _snapshot_spread(summary: Mapping[str, Any], key: str, fmt: str | Callable) -> str:
    """'; one seed's late snapshots span A to B': the widest range of ``key`` over one
    seed's kept snapshots and final weights (nothing when the run kept none); ``fmt`` a
    format string or a function."""
    show = fmt.format if isinstance(fmt, str) else fmt
    by_seed: dict[int, list[float]] = {}
    for r in summary.get("snapshots", []):
        if r.get(key) is not None:
            by_seed.setdefault(r["seed"], []).append(r[key])
    if not by_seed:
        return ""
    seed, vals = max(by_seed.items(), key=lambda kv: max(kv[1]) - min(kv[1]))
    return (
        f"; over its last snapshots one seed's greedy agent (seed {seed}) spans "
        f"{show(min(vals))} to {show(max(vals))}"
    )


def _lateral_row(
    summary: Mapping[str, Any],
    key: str,
    own: Sequence[Mapping[str, Any]],
    other: Sequence[Mapping[str, Any]],
    unit: str,
    running: bool,
) -> tuple[str, str, str, str, str]:
    """(difference, ours, paper, cause, status) of the bulk's median norm ij-position or
    ij-velocity (``key``; Table 5, pretrained) against the paper's: no difference when the
    paper's median lies in our 95 % interval; otherwise the comparisons this chapter makes
    (both lengths, the seeds' spread, late snapshots, the eq 19-24 followers where they
    record ``key``) and, as no experiment tests a cause, unexplained."""
    ours, paper = summary["bulk"]["agent"][key], summary["bulk"]["paper"][key]["median"]
    fmt, col = "{:.2f} " + unit, f"median_{key}_bulk"
    shown = "-"
    if not ours.get("n"):
        cause, status = "no episode without a free fall", "not measured"
    elif ours["low"] <= paper <= ours["high"]:
        cause, status = "none: the paper's median lies in our interval", "no difference"
    else:
        closer = ours["median"] < paper
        if key == "ij_position":
            side = "closer to the site" if closer else "further from the site"
        else:
            side = "slower" if closer else "faster"
        cause = f"the evaluated agent's flights end {side} than the paper's"
        if other and all(r.get(col) is not None for r in [*own, *other]):
            cause += f"; {_seeds_name(other)} give {_range_text(other, col, fmt.format)}"
            cause += f" (they train on to {_planned(other):,} episodes)" if running else ""
        if own and all(r.get(col) is not None for r in own):
            cause += _seed_spread(own, other, col, paper, fmt)
            cause += _snapshot_spread(summary, col, fmt)
        fol = [r for r in summary.get("followers", []) if r.get(f"median_{key}") is not None]
        if fol:
            cause += (
                "; a lander following eqs 19-24 with the agent's actions ends at "
                f"{_range_text(fol, f'median_{key}', fmt.format)} in the same episodes"
            )
        cause += "; no experiment here tests why"
        status = "open" if running else "unexplained"
    if ours.get("n"):
        low, high = number_text(ours["low"]), number_text(ours["high"])
        shown = f"{number_text(ours['median'])} {unit} (95 % CI {low} to {high})"
    difference = f"{key.replace('_', '-')} of the bulk (median)"
    return difference, shown, f"{paper:g} {unit}", cause, status


def free_fall_cause(summary: Mapping[str, Any], dt: float) -> tuple[str, str]:
    """(measured cause, status) of the free fall, from the experiments."""
    n = len(summary["experiment_episodes"])
    tr = [r for r in summary["experiments"] if r["experiment"] == "tracker"]
    if not tr:
        return "no experiment ran", "unexplained"
    parts = [f"the demonstrations' tracker lands {sum(r['landed'] for r in tr)} of the {n}"]
    moved = False
    for name, label in (
        ("takeover", "the tracker"),
        ("full_brake", "full braking on every axis"),
        ("ij_brake", "full i, j braking (the agent's k)"),
        ("k_brake", "full k thrust (the agent's i, j)"),
    ):
        best = gap_stats.takeover_threshold(summary, name)
        if best is None:
            continue
        moved |= best[1] > 0
        parts.append(f"{label} for the first {best[0] * dt:g} s: {pct(best[1], 0)} avoid it")
    return "; ".join(parts), "measured (experiment)" if moved else "unexplained"


def closing_rows(
    summary: Mapping[str, Any],
    dt: float,
    paper_episodes: int,
    shared: Mapping[str, int] | None = None,
    trajectory: Mapping[str, Any] | None = None,
    paper_trajectory: Mapping[str, float] | None = None,
    why: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    """Every difference from the paper this chapter measures, with its measured cause or
    marked unexplained. A cause is *measured* when an experiment or a comparison of this
    chapter shows it (the numbers are in the cell); *located* when the chapter finds where
    the difference arises but tests no cause; *unexplained* otherwise. ``trajectory``: the
    trajectory stage's summary (fuel_used kg, k_velocity m/s); ``paper_trajectory``: the
    paper's values of the same keys (section 4.3); ``shared``: :func:`shared_free_falls`;
    ``why``: chapter 10's row on why the agent free-falls
    (:func:`lander.book.report.sensitivity_findings.closing_row`), set after the free fall's."""
    ev = summary["evaluate"]
    n_ev = summary["episodes"]
    bound = summary["paper_free_fall_bound"].get("Table 5: Pretrained")
    b = summary["bulk"]
    rows = []

    def add(difference, ours, paper, cause, status):
        rows.append(
            {
                "difference": difference,
                "ours": ours,
                "paper": paper,
                "measured cause": cause,
                "status": status,
            }
        )

    cause, status = free_fall_cause(summary, dt)
    add(
        "free falls of the pretrained agent",
        count_text(ev["pretrained"]),
        f"at most {bound} of {n_ev} (Table 5's SD)" if bound is not None else "-",
        cause,
        status,
    )
    if why is not None:
        add(**why)
    imp = summary["importance"][0] if summary["importance"] else None
    d = summary["demos"]
    if imp is not None and math.isfinite(imp["auc"]):
        add(
            "where the free falls start",
            f"{imp['direction']} initial {imp['variable']} (AUC {imp['auc']:.2f}); in the "
            f"region: {count_text(ev['pretrained']['in_region'])}",
            "not reported",
            f"{d['in_region']} of {d['n']} demonstrations start in the region "
            f"({region_desc(summary['rule']['region'])}) and "
            f"{d['in_region_landed']} of them land: the region is demonstrated; the agent "
            "does not brake there",
            "measured (count)",
        )
    for agent in ("offline_updated", "online_updated"):
        if agent in ev:
            add(
                f"free falls of the {agent.replace('_', '-')} agent",
                count_text(ev[agent]),
                f"at most {summary['paper_free_fall_bound'].get(_TABLE5_ROWS[agent], '-')} "
                f"of {n_ev} (Table 5's SD)",
                "EQLM changes only the output weights of the same network: "
                f"{(shared or {}).get(agent, '-')} of them are free "
                "falls of the pretrained agent too",
                "inherited (count)",
            )
    own = [r for r in summary["lengths"] if r["length"] == PRESET_LENGTH]
    other = [r for r in summary["lengths"] if r["length"] == OTHER_LENGTH]
    running = [r for r in other if r["partial"]]
    if own:
        ours = f"{_seeds_name(own)}: {_range_text(own, 'rate', pct)}"
        if other:
            ours += (
                f"; {_seeds_name(other)} (at "
                f"{_range_text(other, 'trained_episodes', '{:,}'.format)} episodes): "
                f"{_range_text(other, 'rate', pct)}"
            )
            short, long = (own, other) if _planned(own) < _planned(other) else (other, own)
            inside = gap_stats.count_within_range(long, short, "rate")
            cause = (
                f"per seed, {inside} of the {len(long)} rates of {_seeds_name(long)} "
                f"{'lies' if inside == 1 else 'lie'} within the range of {_seeds_name(short)}"
                + (f"; they train on to {_planned(other):,} episodes" if running else "")
                + _snapshot_spread(summary, "rate", pct)
            )
            status = "open" if running else "measured (comparison)"
        else:
            cause, status = "no seed of the other length was found", "open"
        add(
            "free falls against the training length",
            ours,
            f"{paper_episodes:,} episodes",
            cause,
            status,
        )
    for key, unit in (("ij_position", "m"), ("ij_velocity", "m/s")):
        add(*_lateral_row(summary, key, own, other, unit, bool(running)))
    ak, dk = b["agent"]["k_velocity"], b["demos"]["k_velocity"]
    ag, dg = b["agent_gates"]["switch"], b["demo_gates"]["switch"]
    pk = b["paper"]["k_velocity"]["median"]
    if not ak.get("n"):
        cause, status = "no episode without a free fall", "not measured"
    elif gap_stats.intervals_overlap(ak, dk):
        cause, status = "the agent lands as its demonstrations do", "measured (comparison)"
    else:
        side = "harder" if ak["median"] < dk["median"] else "softer"
        cause = (
            f"the agent lands {side} than its demonstrations ({number_text(dk.get('median'))} m/s) "
            f"and than a lander following eqs 19-24 ({b['target_touchdown']:g} m/s); it "
            f"already crosses {b['gates_m']['switch']:g} m at {number_text(ag.get('median'))} m/s "
            f"(demonstrations {number_text(dg.get('median'))}, eqs 19-24 "
            f"{number_text(b['target_gates']['switch'])} m/s)"
        )
        if other and other[0].get("median_k_velocity_bulk") is not None:
            cause += (
                f"; {_seeds_name(other)} land at "
                f"{_range_text(other, 'median_k_velocity_bulk', '{:.2f} m/s'.format)}"
            )
        cause += _seed_spread(own, other, "median_k_velocity_bulk", pk, "{:.2f} m/s")
        cause += _snapshot_spread(summary, "median_k_velocity_bulk", "{:.2f} m/s")
        cause += _follower_touchdown(summary)
        clause, measured = touchdown_cause(summary, _planned(own)) if own else ("", None)
        cause += clause or "; why the agent learns to fly faster than both is not tested"
        status = measured or (
            "located, not caused" if gap_stats.intervals_overlap(ag, dg) is False else "unexplained"
        )
    add(
        "touchdown k-velocity of the bulk (median)",
        f"{number_text(ak.get('median'))} m/s",
        f"{pk:g} m/s",
        cause,
        status,
    )
    af, df_ = b["agent"]["fuel_used"], b["demos"]["fuel_used"]
    pf = b["paper"]["fuel_used"]["median"]
    same = gap_stats.intervals_overlap(af, df_)
    cause = f"our demonstrations burn {number_text(df_.get('median'), '.1f')} kg" + (
        ": the evaluated agent burns what its demonstrations burn" if same else ""
    )
    if other and other[0].get("median_fuel_bulk") is not None:
        known = all(r.get("median_fuel_bulk") is not None for r in [*other, *own])
        apart = known and not gap_stats.ranges_overlap(other, own, "median_fuel_bulk")
        cause += (
            f"; {_seeds_name(other)} burn "
            f"{_range_text(other, 'median_fuel_bulk', '{:.0f} kg'.format)} in flights of "
            f"{_range_text(other, 'median_duration_bulk', '{:.0f} s'.format)} "
            f"({_seeds_name(own)}: {_range_text(own, 'median_fuel_bulk', '{:.0f} kg'.format)}"
            f", {_range_text(own, 'median_duration_bulk', '{:.0f} s'.format)})"
            + (_apart_text(own, other, "median_fuel_bulk") if apart else "")
            + (": the two ranges overlap" if known and not apart else "")
            + "; the paper does not give its demonstrations' fuel"
        )
    cause += _seed_spread(own, other, "median_fuel_bulk", pf, "{:.0f} kg")
    cause += _snapshot_spread(summary, "median_fuel_bulk", "{:.0f} kg")
    span = follower_span(summary, pf)
    cause += f"; {span}" if span else ""
    add(
        "fuel of the bulk (median)",
        f"{number_text(af.get('median'), '.1f')} kg",
        f"{pf:g} kg",
        cause,
        "open" if running else ("measured (comparison)" if same else "unexplained"),
    )
    add(
        "flight duration of the bulk (median)",
        f"{number_text(b['agent']['duration_s'].get('median'), '.1f')} s",
        "not given",
        f"demonstrations {number_text(b['demos']['duration_s'].get('median'), '.1f')} s",
        "no paper value",
    )
    if trajectory and paper_trajectory:
        add(
            "the sample trajectory (paper's initial state)",
            f"{trajectory['fuel_used']:.1f} kg, v_k {trajectory['k_velocity']:.2f} m/s",
            f"{paper_trajectory['fuel_used']:g} kg, v_k {paper_trajectory['k_velocity']:g} m/s",
            "one episode of the same agents: its fuel and touchdown follow the bulk's (rows above)",
            "as the bulk",
        )
    return pd.DataFrame(rows).set_index("difference")


#: The paper's Table 5 row of each of our agents.
_TABLE5_ROWS = {
    "pretrained": "Table 5: Pretrained",
    "offline_updated": "Table 5: Offline updated",
    "online_updated": "Table 5: Online updated",
}
