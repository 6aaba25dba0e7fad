"""Chapter 10's reading of the ``bellman`` stage: eq 1's residuals along the free falls and
the first decision flown each way, each read by a rule stated in the chapter
(:func:`bellman_rules`), in a paragraph (:func:`bellman_sentence`) and in one sentence for
chapters 9 and 11 (:func:`bellman_short`, :func:`bellman_facts`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.analysis import bellman_stats, gap_stats
from lander.config import Config, load_config
from lander.pipeline.gap_stage import BOOK
from lander.pipeline.stages import stage_path


def bellman_records(cfg: Config, root: Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ``bellman`` stage's flight rows and per-step profile, each with ``episodes``
    (the agent's pretraining length) beside its ``length`` label."""
    out = stage_path(cfg, "bellman", root)
    other = load_config(cfg.gap.long_source.split("/", 1)[0]).dqn.episodes
    frames = []
    for name in ("flights.npz", "profile.npz"):
        df = artifacts.load_records(out / name)
        df.insert(0, "episodes", np.where(df["length"] == BOOK, cfg.dqn.episodes, other))
        frames.append(df)
    return frames[0], frames[1]


#: The rules :func:`bellman_sentence` states its reading by: the residual is *of one sign*
#: when mean |delta| exceeds the mean by at most this share on every agent's free falls...
BELLMAN_ONE_SIGN = 0.1
#: ... *steady* when delta (1 - gamma^T) / (1 - gamma) lies within this factor of the
#: over-estimate on every agent...
BELLMAN_STEADY = 1.5
#: ... and the ground lies *beyond the horizon* when the last step of every free fall
#: enters the first state's value with a weight gamma^(T-1) below this.
BELLMAN_BEYOND = 0.01
#: The first decision of a free fall is *ranked wrongly* when the lower 95 % bound of the
#: share of free falls in which braking at the first state earns more than the agent's own
#: action, though the Q-function values it lower, exceeds this, and the upper bound of the
#: same share for the opposite change (coasting) lies below it.
BELLMAN_WRONG = 0.5


def bellman_facts(flights: pd.DataFrame) -> dict[str, Any] | None:
    """The ranges over agents that :func:`bellman_sentence` states, and its three rules
    (None without both free falls and other flights)."""
    t = bellman_stats.agent_table(flights)
    ff, other = t[t["group"] == bellman_stats.FREE_FALL], t[t["group"] == bellman_stats.BULK]
    if not len(ff) or not len(other):
        return None

    def span(s: pd.Series, digits: int) -> str:
        return f"{s.min():.{digits}f} to {s.max():.{digits}f}"

    share, ratio = ff["over_horizon"] / ff["over"], ff["steady"] / ff["over"]
    sign = (ff["delta_abs"] - ff["delta_mean"].abs()) / ff["delta_abs"]
    keys = ["length", "seed"]
    paired = ff.merge(other, on=keys, suffixes=("", "_other"))
    ends = flights.loc[flights["failed"], "end_weight"]
    return {
        "agents": len(ff),
        "flights": int(ff["n"].sum()),
        "delta": span(ff["delta_mean"], 2),
        "delta_other": span(other["delta_mean"], 3),
        "sign": float(sign.max()),
        "one_sign": bool(sign.max() <= BELLMAN_ONE_SIGN),
        "vk_start": span(ff["vk_start"], 0),
        "vk_window": span(ff["vk_window"], 0),
        "vk_other": span(other["vk_window"], 0),
        "over": span(ff["over"], 2),
        "over_other": span(other["over"], 2),
        "ratio": span(ratio, 2),
        "steady": bool(((ratio >= 1 / BELLMAN_STEADY) & (ratio <= BELLMAN_STEADY)).all()),
        "share": f"{100 * share.min():.0f}-{100 * share.max():.0f} %",
        "end_weight": float(ends.max()),
        "beyond": bool(ends.max() < BELLMAN_BEYOND),
        "above": bool(len(paired) == len(ff))
        and bool((paired["delta_mean"] > paired["delta_mean_other"]).all()),
        "gap0": span(ff["brake1_gap"], 2),
        "gap0_other": span(other["brake1_gap"], 2),
        "k_gap": span(ff["k_gap_horizon"], 2),
        "k_gap_other": span(other["k_gap_horizon"], 3),
        "k_top": _pct_span(ff["k_top_horizon"]),
        "k_top_other": _pct_span(other["k_top_horizon"]),
        **_first_decision_facts(flights, ff, span),
    }


def _pct_span(s: pd.Series) -> str:
    return f"{100 * s.min():.0f}-{100 * s.max():.0f} %"


def _share(d: pd.DataFrame, b: str) -> tuple[int, int, float, float]:
    """k of n flights in which alternative ``b`` wins, among those where it differs from
    the agent's own first action, and the Wilson 95 % interval."""
    mine = d[d[f"{b}_differs"]]
    k, n = int(mine[f"{b}_wins"].sum()), len(mine)
    lo, hi = gap_stats.wilson_interval(k, n) if n else (np.nan, np.nan)
    return k, n, float(np.asarray(lo)), float(np.asarray(hi))


def _first_decision_facts(flights: pd.DataFrame, ff: pd.DataFrame, span) -> dict[str, Any]:
    """The first decision flown each way (:func:`lander.analysis.bellman_stats.first_decision`),
    pooled over every free fall and per agent (``ff``, the free-fall rows of the agent
    table), and the rule :data:`BELLMAN_WRONG`."""
    d = bellman_stats.first_decision(flights)
    falls, others = d[d["failed"]], d[~d["failed"]]

    def share(frame: pd.DataFrame, b: str) -> str:
        k, n, lo, hi = _share(frame, b)
        if not n:
            return "none of 0"
        return f"{k} of {n} ({100 * k / n:.0f} %; 95 % {100 * lo:.0f}-{100 * hi:.0f} %)"

    agents = falls.groupby(["length", "seed"])
    per_agent = [_share(g, "brake1") for _, g in agents if g["brake1_differs"].any()]
    agent_shares = pd.Series([k / n for k, n, _, _ in per_agent])

    def median_gain(b: str) -> str:
        g = falls.loc[falls[f"{b}_differs"], f"{b}_gain"]
        return f"{g.median():+.3f}" if len(g) else "-"

    k, n, lo, _ = _share(falls, "brake1")
    _, cn, _, c_hi = _share(falls, "coast1")
    return {
        "wins_k": k,
        "wins_n": n,
        "wins": share(falls, "brake1"),
        "wins_agents": _pct_span(agent_shares) if len(agent_shares) else "-",
        "wins_other": share(others, "brake1"),
        "k_wins": share(falls, "k_brake1"),
        "coast": share(falls, "coast1"),
        "second": share(falls, "second1"),
        "gain": median_gain("brake1"),
        "coast_gain": median_gain("coast1"),
        "second_gain": median_gain("second1"),
        "brake_over": span(ff["brake1_over"], 2),
        "wrong": bool(n and lo > BELLMAN_WRONG and cn and c_hi < BELLMAN_WRONG),
    }


def bellman_rules() -> str:
    """The rules by which :func:`bellman_sentence` reads the residuals, in words."""
    return (
        "**The rules**: the residuals single out the descent itself when, on every agent's "
        "free falls, the mean residual exceeds the same agent's on its other flights, is of "
        f"one sign (mean |delta| within {100 * BELLMAN_ONE_SIGN:.0f} % of |mean delta|) and "
        f"steady (delta (1 - gamma^T) / (1 - gamma) within a factor {BELLMAN_STEADY:g} of "
        "the over-estimate), and the ground lies beyond the horizon (the last step's weight "
        f"gamma^(T-1) below {BELLMAN_BEYOND:g}). The Q-function ranks the *first decision* "
        "of a free fall wrongly, toward not braking, when, flown each way from the first "
        "state (the agent's own action, or another first action and then the agent, with "
        "the same disturbances), full braking earns more of the agent's discounted return "
        "although the Q-function values it lower in a share of the free falls whose 95 % "
        f"interval lies above {BELLMAN_WRONG:g}, and the opposite change (the agent's action "
        "with its k thrust at zero) earns more in a share whose interval lies below "
        f"{BELLMAN_WRONG:g}: a change that merely perturbs a failed flight would win either "
        "way."
    )


def singles_out(f: Mapping[str, Any]) -> bool:
    return f["above"] and f["one_sign"] and f["steady"] and f["beyond"]


def bellman_sentence(flights: pd.DataFrame, gamma: float) -> str:
    """What eq 1's residuals along the flights say (chapter 10), from the per-agent table
    (:func:`lander.analysis.bellman_stats.agent_table`): the free falls' residual against the
    other flights', whether it is of one sign and steady and the ground beyond the horizon
    (the rules above), and its share of the over-estimate in the first steps."""
    f = bellman_facts(flights)
    if f is None:
        return "No agent has both free falls and other flights to compare."
    sign = "of one sign" if f["one_sign"] else "of both signs"
    text = (
        f"On the free falls of every agent ({f['agents']} agents, {f['flights']} flights) "
        f"eq 1's residual is {f['delta']} per step on average over the window, against "
        f"{f['delta_other']} on their other flights, and {sign} (mean |delta| exceeds "
        f"|mean| by at most {100 * f['sign']:.0f} %). The free falls' k-velocity is "
        f"{f['vk_start']} m/s at the start and {f['vk_window']} m/s at the window's end, "
        f"where the other flights have braked to {f['vk_other']} m/s. Summed with eq 1's "
        f"discount, the residuals are the over-estimate at the first state, q_0 - G_0 = "
        f"{f['over']} (other flights {f['over_other']}); a steady residual, delta (1 - "
        f"gamma^T) / (1 - gamma), gives {f['ratio']} times it, and the first "
        f"{bellman_stats.HORIZON_STEPS} steps (1 / (1 - gamma) = {1 / (1 - gamma):.1f}) carry "
        f"{f['share']} of it; the last step of a free fall enters the first state's value "
        f"with a weight of at most {f['end_weight']:.1e}."
    )
    if singles_out(f):
        text += (
            " **By the rules, the learnt Q-function does not misjudge the ground, "
            "which lies beyond its horizon, but the descent itself: a small error of one "
            "sign, repeated at every step, values each step above the reward it earns.**"
        )
    else:
        text += " By the rules, the residuals do not single out the descent itself."
    text += (
        f" At the first state of a free fall, max_a Q exceeds the value of full braking by "
        f"{f['gap0']} (other flights {f['gap0_other']}); over the first "
        f"{bellman_stats.HORIZON_STEPS} "
        f"steps the agent's action exceeds its k-braking twin by {f['k_gap']} on average, and "
        f"it k-brakes in {f['k_top']} of those steps (other flights: {f['k_gap_other']}, "
        f"k-braking in {f['k_top_other']}). Flown each way from the first state (each "
        "alternative counted on the flights where it is not the agent's own first action), "
        "full braking for one step and then the agent earns more than the agent's own "
        f"action, though valued lower, on {f['wins']} free falls (per agent "
        f"{f['wins_agents']}; other flights {f['wins_other']}), by a median {f['gain']}; "
        f"its k-braking twin on {f['k_wins']}. The controls: the opposite change, the k "
        f"thrust at zero, earns more on {f['coast']} (median {f['coast_gain']}), the "
        f"second-best action by Q on {f['second']} (median {f['second_gain']}): changing "
        "the first action of a free fall can help by itself, but coasting does not, and "
        "braking helps most. Q(s_0, braking) over-estimates what "
        f"braking earns by {f['brake_over']}, less than the over-estimate of the agent's own "
        f"action ({f['over']})."
    )
    if f["wrong"]:
        text += (
            " **By the rules, the Q-function ranks the first decision of a free fall "
            "wrongly, toward not braking: braking earns more and coasting less, but it "
            "over-values its own action by more than it over-values braking, and by more "
            "than the gap between them.**"
        )
    else:
        text += " By the rules, the first decision is not shown to be ranked wrongly."
    return text


def bellman_short(flights: pd.DataFrame) -> str:
    """:func:`bellman_sentence` in one sentence (chapter 11)."""
    f = bellman_facts(flights)
    if f is None:
        return ""
    reading = (
        "the Q-function misjudges the descent itself, not the ground beyond its horizon"
        if singles_out(f)
        else "they do not single out the descent itself"
    )
    gap = (
        f"; at their first state braking earns more than the agent's own action in "
        f"{f['wins_k']} of {f['wins_n']} (coasting: {f['coast']}), though the Q-function "
        f"values it {f['gap0']} lower: it ranks the first decision wrongly"
        if f["wrong"]
        else ""
    )
    return (
        f"Along the free falls, eq 1's residual is {f['delta']} per step (other flights "
        f"{f['delta_other']}), and its discounted sum is the over-estimate at the first "
        f"state ({f['over']}): {reading}{gap}."
    )


def first_map_records(cfg: Config, root: Path | None = None) -> pd.DataFrame:
    """Per flight of the stage's first-decision map (``first_map.npz``),
    :func:`lander.analysis.bellman_stats.first_map_summary`, with ``episodes`` (the agent's
    pretraining length) beside its ``length`` label."""
    out = stage_path(cfg, "bellman", root)
    other = load_config(cfg.gap.long_source.split("/", 1)[0]).dqn.episodes
    df = bellman_stats.first_map_summary(artifacts.load_records(out / "first_map.npz"))
    df.insert(0, "episodes", np.where(df["length"] == BOOK, cfg.dqn.episodes, other))
    return df


def first_map_facts(summary: pd.DataFrame) -> dict[str, Any] | None:
    """Pooled over the agents, per group (``ff``: free falls, ``other``): what
    :func:`first_map_sentence` states (None without both groups)."""
    groups = {"ff": summary[summary["failed"]], "other": summary[~summary["failed"]]}
    if not all(len(g) for g in groups.values()):
        return None
    per_agent = bellman_stats.map_agent_table(summary)
    out: dict[str, Any] = {"agents": int(summary.groupby(["length", "seed"]).ngroups)}
    for name, g in groups.items():
        rank = g["map_rank"]
        agents = per_agent[
            per_agent["group"] == (bellman_stats.FREE_FALL if name == "ff" else bellman_stats.BULK)
        ]
        out[name] = {
            "n": len(g),
            "rank": f"{rank.median():.0f}",
            "quartiles": f"{rank.quantile(0.25):.0f}-{rank.quantile(0.75):.0f}",
            "rank_agents": f"{agents['rank'].min():.0f}-{agents['rank'].max():.0f}",
            "own_best": f"{100 * np.mean(rank == 1):.0f} %",
            "gain": f"{g['map_gain'].median():.3f}",
            "best_brakes": f"{100 * np.mean(g['map_best_k'] == gap_stats.K_TOP):.0f} %",
            "rho": f"{g['map_rho'].median():.2f}",
            "rho_agents": f"{agents['rho'].min():.2f} to {agents['rho'].max():.2f}",
            **{
                f"k{k}": f"{100 * g[f'map_better_k{k}'].mean():.0f} %"
                for k in range(gap_stats.K_TOP + 1)
            },
        }
    return out


def first_map_sentence(summary: pd.DataFrame, map_others: int) -> str:
    """The first-decision map in a paragraph (chapter 10): where the agent's own first
    action ranks among the 147 by what they earn, what the best one gains and whether it
    k-brakes, which k levels beat the agent's, and how well Q(s_0, .) orders them."""
    f = first_map_facts(summary)
    if f is None:
        return "The first-decision map needs both free falls and other flights."
    ff, ot = f["ff"], f["other"]
    return (
        f"Flown with each of the 147 first actions ({ff['n']} free falls of the "
        f"{f['agents']} agents, and up to {map_others} other flights of each, the first "
        f"flown: {ot['n']} in all), "
        f"the agent's own first action ranks {ff['rank']} of 147 by what it earns on a free "
        f"fall (median; quartiles {ff['quartiles']}; per agent {ff['rank_agents']}) and is "
        f"the best on {ff['own_best']} of them; on the other flights it ranks {ot['rank']} "
        f"(quartiles {ot['quartiles']}) and is the best on {ot['own_best']}. On a free fall "
        f"{ff['k2']} of the k-braking first actions (13 kN) earn more than the agent's own, "
        f"{ff['k1']} of those at 6.5 kN and {ff['k0']} of the coasting ones (other flights: "
        f"{ot['k2']}, {ot['k1']}, {ot['k0']}); the best first action k-brakes on "
        f"{ff['best_brakes']} of the free falls (other flights {ot['best_brakes']}) and "
        f"earns a median {ff['gain']} more than the agent's ({ot['gain']}). Q(s_0, .) orders "
        f"the 147 first actions by what they earn with a median Spearman rho of {ff['rho']} "
        f"on the free falls (per agent {ff['rho_agents']}) and {ot['rho']} on the other "
        f"flights (per agent {ot['rho_agents']})."
    )


def first_map_short(summary: pd.DataFrame) -> str:
    """:func:`first_map_sentence` in one sentence (chapter 11)."""
    f = first_map_facts(summary)
    if f is None:
        return ""
    ff, ot = f["ff"], f["other"]
    return (
        f"Flown with each of the 147 first actions, the agent's own first action ranks "
        f"{ff['rank']} of 147 by what it earns on a free fall (median; the best on "
        f"{ff['own_best']}), {ot['rank']} on its other flights (the best on {ot['own_best']}); "
        f"Q(s_0, .) orders the 147 with a median Spearman rho of {ff['rho']} on the free "
        f"falls, {ot['rho']} on the other flights."
    )
