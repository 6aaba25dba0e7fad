"""Chapter 9's "what following the target costs": the eq 19-24 velocity tracker of the gap
stage (``followers`` in its summary) beside every pretrained agent, fuel split between the
lateral (i, j) and the k thrusters, written from the stage's summary alone."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from lander.book.chapters.ch09_gap.figures import count_text, number_text


def _follower_name(r: Mapping[str, Any]) -> str:
    """'eq 19-24 tracker, K = 2/s, carry' for one follower row of the summary."""
    return f"eq 19-24 tracker, K = {r['gain']:g}/s, {r['quantiser']}"


def _agent_name(r: Mapping[str, Any]) -> str:
    """'pretrained agent, seed 4 (10,000 episodes, at 8,550)' for one row of the summary's
    lengths: its pretraining length, and where it stands while it still trains."""
    planned = r.get("planned_episodes") or r["trained_episodes"]
    at = f", at {r['trained_episodes']:,}" if r.get("partial") else ""
    return f"pretrained agent, seed {r['seed']} ({planned:,} episodes{at})"


def followers_table(summary: Mapping[str, Any], paper_fuel: float, paper_k: float) -> pd.DataFrame:
    """Each eq 19-24 follower and each pretrained agent on the evaluation episodes: free
    falls, then the medians of the episodes without one: fuel (kg), its lateral part (kg),
    touchdown k-velocity (m/s) and flight duration (s); then the demonstrations (their own
    initial states) and the paper's Table 5 pretrained row."""
    rows = []
    for r in summary.get("followers", []):
        rows.append(
            {
                "controller": _follower_name(r),
                "free falls": count_text(r),
                "fuel (kg)": number_text(r["median_fuel_used"], ".1f"),
                "of it on i and j (kg)": number_text(r["median_fuel_ij"], ".1f"),
                "touchdown k-velocity (m/s)": number_text(r["median_k_velocity"]),
                "flight (s)": number_text(r["median_duration"], ".1f"),
            }
        )
    for r in summary["lengths"]:
        rows.append(
            {
                "controller": _agent_name(r),
                "free falls": count_text(r),
                "fuel (kg)": number_text(r["median_fuel_bulk"], ".1f"),
                "of it on i and j (kg)": number_text(r.get("median_fuel_ij_bulk"), ".1f"),
                "touchdown k-velocity (m/s)": number_text(r["median_k_velocity_bulk"]),
                "flight (s)": number_text(r["median_duration_bulk"], ".1f"),
            }
        )
    demos = summary["bulk"]["demos"]

    def med(key: str, fmt: str) -> str:
        return number_text((demos.get(key) or {}).get("median"), fmt)

    rows.append(
        {
            "controller": "demonstrations (landed; nominal dynamics)",
            "free falls": "-",
            "fuel (kg)": med("fuel_used", ".1f"),
            "of it on i and j (kg)": med("fuel_ij", ".1f"),
            "touchdown k-velocity (m/s)": med("k_velocity", ".2f"),
            "flight (s)": med("duration_s", ".1f"),
        }
    )
    rows.append(
        {
            "controller": "paper, Table 5 pretrained",
            "free falls": "-",
            "fuel (kg)": f"{paper_fuel:g}",
            "of it on i and j (kg)": "not given",
            "touchdown k-velocity (m/s)": f"{paper_k:g}",
            "flight (s)": "not given",
        }
    )
    return pd.DataFrame(rows).set_index("controller")


def _span(rows: Sequence[Mapping[str, Any]], key: str, fmt: str) -> tuple[str, float, float]:
    """'a to b' over ``rows``' ``key`` (formatted), with the two ends."""
    vals = [r[key] for r in rows if r.get(key) is not None]
    lo, hi = min(vals), max(vals)
    a, b = format(lo, fmt), format(hi, fmt)
    return (a if a == b else f"{a} to {b}"), lo, hi


def follower_span(summary: Mapping[str, Any], paper_fuel: float) -> str:
    """'following eqs 19-24 with the agent's actions costs A to B kg (C to D on i and j) in
    the same episodes: the paper's P kg lies within (outside) that range' (empty without
    followers), for the closing table."""
    fol = summary.get("followers", [])
    if not fol:
        return ""
    fuel, lo, hi = _span(fol, "median_fuel_used", ".0f")
    lateral, _, _ = _span(fol, "median_fuel_ij", ".0f")
    where = "within" if lo <= paper_fuel <= hi else "outside"
    return (
        f"following eqs 19-24 with the agent's 147 actions costs {fuel} kg ({lateral} kg on "
        f"i and j) in the same episodes, by gain and quantiser: the paper's {paper_fuel:g} kg "
        f"lies {where} that range"
    )


def followers_text(summary: Mapping[str, Any], paper_fuel: float, paper_k: float) -> str:
    """The followers against the agents and the paper, in sentences (why the fuel is not set
    by the target alone)."""
    fol = summary.get("followers", [])
    if not fol:
        return "The gap stage flew no eq 19-24 follower (`gap.follower_gains` is empty)."
    agents = [r for r in summary["lengths"] if r.get("median_fuel_bulk") is not None]
    fuel, lo, hi = _span(fol, "median_fuel_used", ".0f")
    lateral, _, _ = _span(fol, "median_fuel_ij", ".0f")
    k_fuel = [
        {"k": r["median_fuel_used"] - r["median_fuel_ij"]}
        for r in fol
        if r["median_fuel_ij"] is not None
    ]
    vk, _, _ = _span(fol, "median_k_velocity", ".2f")
    ret, _, _ = _span(fol, "median_reward", ".1f")
    falls, flights = sum(r["k"] for r in fol), sum(r["n"] for r in fol)
    text = (
        "Following the target of eqs 19-24 with the agent's own 147 actions, through the "
        f"same disturbances, costs {fuel} kg (medians by gain and quantiser, of the flights "
        f"without a free fall), of which {lateral} kg on the i and j thrusters while the k "
        f"thrusters' share stays within {_span(k_fuel, 'k', '.0f')[0]} kg: the carry, which "
        "switches between neighbouring levels so that the thrust is the demanded one on "
        "average, and a higher gain both spend lateral fuel. The followers land at "
        f"{vk} m/s (paper {paper_k:g}), with {falls} free falls in {flights:,} flights, and "
        f"earn a median return of {ret} (eq 18)."
    )
    if agents:
        af, _, _ = _span(agents, "median_fuel_bulk", ".0f")
        al, _, _ = _span(agents, "median_fuel_ij_bulk", ".0f")
        ar, _, _ = _span(agents, "median_reward_bulk", ".1f")
        best_follower = max(r["median_reward"] for r in fol)
        best_agent = max(r["median_reward_bulk"] for r in agents)
        than = "better than" if best_follower > best_agent else "no better than"
        text += (
            f" Our pretrained agents burn {af} kg ({al} kg on i and j) and earn {ar} in the "
            "same episodes (their flights without a free fall): by eq 18's own measure a "
            f"plain tracker of its target flies {than} the best of them."
        )
    where = "within" if lo <= paper_fuel <= hi else "outside"
    text += (
        f" The paper's {paper_fuel:g} kg lies {where} the followers' range: the same target "
        "and reward can cost any of these amounts, set by how much the lateral thrusters "
        "work, which the paper does not report."
    )
    return text
