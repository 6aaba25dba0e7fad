"""Chapter 9's "the last metres": each agent's flights continued from fixed altitudes by
the eq 19-24 tracker (``branches`` in the gap stage's summary, from
:func:`lander.analysis.touchdown_stats.branch_summary`), written from the summary alone."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from lander.book.chapters.ch09_gap.figures import number_text, pct

#: The controllers that continue a branch, as the book names them.
CONTROLLER_NAMES = {
    "tracker": "tracker",
    "k_tracker": "k thrust of the tracker",
}


def _planned(summary: Mapping[str, Any]) -> dict[tuple[str, int], int]:
    """(length label, seed) -> the seed's planned pretraining episodes."""
    return {
        (r["length"], int(r["seed"])): int(r.get("planned_episodes") or r["trained_episodes"])
        for r in summary["lengths"]
    }


def _controller(r: Mapping[str, Any]) -> str:
    return f"{CONTROLLER_NAMES[r['controller']]}, K = {r['gain']:g}/s"


def branches_table(summary: Mapping[str, Any]) -> pd.DataFrame:
    """One row per agent and branch altitude: the branches, the agent's own continuation
    (eq 18 landings, median touchdown k-velocity, median time to the ground, the mean of
    max_a Q minus the discounted return it then earned) and, per continuing controller,
    the share of branches where it earns more discounted return / more eq 18 return than
    the agent's own, with its median touchdown k-velocity."""
    rows: dict[tuple, dict[str, str]] = {}
    planned = _planned(summary)
    for r in summary.get("branches", []):
        key = (r["length"], r["seed"], r["trained"], r["altitude"])
        if key not in rows:
            eps = planned.get((r["length"], int(r["seed"])), r["trained"])
            at = f", at {r['trained']:,}" if r["trained"] != eps else ""
            rows[key] = {
                "agent, from": f"seed {r['seed']} ({eps:,} episodes{at}), {r['altitude']:g} m",
                "flights": f"{r['n']}",
                "agent lands": pct(r["landed_agent"], 0),
                "agent touchdown (m/s)": number_text(r["k_velocity_agent"]),
                "agent to ground (s)": number_text(r["time_to_go_agent"], ".1f"),
                "max Q - earned": number_text(r["q_max_mean"] - r["discounted_agent_mean"]),
            }
        rows[key][_controller(r)] = (
            f"{pct(r['better']['rate'], 0)} / {pct(r['better_return']['rate'], 0)}, "
            f"{number_text(r['k_velocity'])} m/s"
        )
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(list(rows.values())).set_index("agent, from")


def _by_length(
    summary: Mapping[str, Any], altitude: float, controller: str = "k_tracker"
) -> list[tuple[int, dict[float, list[Mapping[str, Any]]]]]:
    """[(planned episodes, {gain: that length's ``controller`` records at ``altitude``})],
    shorter training first."""
    planned = _planned(summary)
    groups: dict[int, dict[float, list[Mapping[str, Any]]]] = {}
    for r in summary.get("branches", []):
        if r["altitude"] == altitude and r["controller"] == controller:
            eps = planned.get((r["length"], int(r["seed"])), r["trained"])
            groups.setdefault(eps, {}).setdefault(r["gain"], []).append(r)
    return sorted(groups.items())


def _range(values: Sequence[float], fmt) -> str:
    a, b = fmt(min(values)), fmt(max(values))
    return a if a == b else f"{a} to {b}"


def _rates(recs: Sequence[Mapping[str, Any]], key: str) -> str:
    """'23 to 27' (percent) of the ``key`` rate over the records."""
    return _range([r[key]["rate"] for r in recs], lambda x: f"{100 * x:.0f}")


def _values(recs: Sequence[Mapping[str, Any]], key: str, fmt: str = ".2f") -> str:
    """'a to b' of ``key`` over the records; ``fmt`` '%' gives percent ('75 %')."""
    if fmt == "%":
        return _range([r[key] for r in recs], lambda x: f"{100 * x:.0f}") + " %"
    return _range([r[key] for r in recs], lambda x: format(x, fmt))


def _per_gain(
    by_gain: Mapping[float, Sequence[Mapping[str, Any]]], key: str, fmt: str, unit: str
) -> str:
    """'A (K = 2/s) and B (K = 5/s)': ``key`` over each gain's records, formatted with
    ``fmt`` ('rate': its rate in percent) and followed by ``unit``."""
    return " and ".join(
        f"{_rates(rs, key) if fmt == 'rate' else _values(rs, key, fmt)}{unit} (K = {g:g}/s)"
        for g, rs in sorted(by_gain.items())
    )


def verdict(by_gain: Mapping[float, Sequence[Mapping[str, Any]]]) -> tuple[str, float | None]:
    """Whether the agents' own touchdown is what their objective asks for, from the k-only
    continuations of one length: ('short', K) when at some gain K the continuation earns
    more discounted return than the agent's own in most flights of every seed, the 95 %
    Wilson interval of that share above one half (a better policy exists); ('prefers',
    None) when at every gain that interval lies below one half for every seed (no softer
    touchdown tried pays); ('mixed', None) otherwise."""
    for g, recs in sorted(by_gain.items()):
        if all(r["better"]["low"] > 0.5 for r in recs):
            return "short", g
    if all(r["better"]["high"] < 0.5 for recs in by_gain.values() for r in recs):
        return "prefers", None
    return "mixed", None


def _lowest_altitude(summary: Mapping[str, Any]) -> float | None:
    """The branch altitude closest to the ground with k-only continuations (None: none)."""
    hs = [r["altitude"] for r in summary.get("branches", []) if r["controller"] == "k_tracker"]
    return min(hs) if hs else None


def branches_text(summary: Mapping[str, Any]) -> str:
    """The experiment's finding in sentences, per training length, from the lowest branch
    altitude, where the k-only continuation changes the touchdown and little else."""
    h = _lowest_altitude(summary)
    if h is None:
        return (
            "No flight was continued (no agent's flight without a free fall passed a branch "
            "altitude, or `gap.branch_altitudes` is empty)."
        )
    gamma = summary["gamma"]
    parts = []
    for eps, by_gain in _by_length(summary, h):
        recs = [r for rs in by_gain.values() for r in rs]
        n_seeds = len({(r["length"], r["seed"]) for r in recs})
        seeds = f"seed {recs[0]['seed']}" if n_seeds == 1 else f"{n_seeds} seeds"
        text = (
            f"For the {eps:,}-episode agents ({seeds}), from {h:g} m, the tracker's k thrust "
            "with the agent's own i and j thrust touches down at "
            f"{_per_gain(by_gain, 'k_velocity', '.2f', ' m/s')} against "
            f"the agents' {_values(recs, 'k_velocity_agent')} m/s, reaching the ground in "
            f"{_per_gain(by_gain, 'time_to_go', '.1f', ' s')} "
            f"against {_values(recs, 'time_to_go_agent', '.1f')} s. It earns more discounted "
            "return than the agent's own continuation in "
            f"{_per_gain(by_gain, 'better', 'rate', ' %')} of the flights (more eq 18 "
            f"return: {_per_gain(by_gain, 'better_return', 'rate', ' %')})."
        )
        kind, gain = verdict(by_gain)
        if kind == "short":
            text += (
                " So these agents fall short of their own objective near the ground: braking "
                f"as the tracker at K = {gain:g}/s does would earn more in most flights of "
                "every seed."
            )
        elif kind == "prefers":
            text += (
                " So at this length none of these softer touchdowns pays by the discounted "
                f"objective (gamma = {gamma:g}): they reach the ground, and the landing bonus, "
                "later, where the discount counts it for less."
            )
        else:
            text += " The seeds do not agree which is better by their objective."
        bias = [r["q_max_mean"] - r["discounted_agent_mean"] for r in recs]
        side = "exceeds" if min(bias) > 0 else "differs from"
        text += (
            f" At the branch states their max_a Q {side} the discounted return they then earn "
            f"by {_range(bias, '{:+.2f}'.format)} on average."
        )
        parts.append(text)
    parts += _far_text(summary)
    return " ".join(parts)


def _far_text(summary: Mapping[str, Any]) -> list[str]:
    """From the highest branch altitude, the whole tracker against the agents: eq 18
    landings, and how often it earns more by the plain sum and by the discounted one."""
    hs = [r["altitude"] for r in summary.get("branches", []) if r["controller"] == "tracker"]
    if not hs or max(hs) == _lowest_altitude(summary):
        return []
    h = max(hs)
    out = []
    for eps, by_gain in _by_length(summary, h, "tracker"):
        recs = [r for rs in by_gain.values() for r in rs]
        but = "but" if all(r["better"]["rate"] < 0.5 for r in recs) else "and"
        out.append(
            f"From {h:g} m the whole tracker lands by eq 18 in "
            f"{_per_gain(by_gain, 'landed', '%', '')} of the {eps:,}-episode agents' "
            f"flights, against their own {_values(recs, 'landed_agent', '%')}, and earns "
            f"more eq 18 return in {_per_gain(by_gain, 'better_return', 'rate', ' %')} of "
            f"them {but} more discounted return in "
            f"{_per_gain(by_gain, 'better', 'rate', ' %')}."
        )
    return out


def touchdown_cause(summary: Mapping[str, Any], own_episodes: int) -> tuple[str, str | None]:
    """(a clause for the closing table's touchdown row, its status or None) from the k-only
    continuations: 'measured (experiment)' when the :func:`verdict` of the agents trained
    ``own_episodes`` episodes is not mixed."""
    h = _lowest_altitude(summary)
    if h is None:
        return "", None
    groups = dict(_by_length(summary, h))
    clauses = [
        f"{_per_gain(by_gain, 'better', 'rate', ' %')} of the {eps:,}-episode agents' flights"
        for eps, by_gain in sorted(groups.items())
    ]
    text = (
        f"; braking from {h:g} m as the eq 19-24 tracker does (the agent's i and j thrust "
        f"kept) earns more discounted return (gamma = {summary['gamma']:g}, what DQN "
        f"maximises) than the agent's own continuation in {'; in '.join(clauses)}"
    )
    if own_episodes not in groups:
        return text, None
    kind, gain = verdict(groups[own_episodes])
    if kind == "short":
        return (
            text + f": at {own_episodes:,} episodes a learning shortfall (K = {gain:g}/s pays)",
            "measured (experiment)",
        )
    if kind == "prefers":
        return (
            text + f": at {own_episodes:,} episodes no softer touchdown tried pays",
            "measured (experiment)",
        )
    return text, None
