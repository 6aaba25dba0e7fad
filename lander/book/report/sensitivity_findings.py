"""Chapter 10's records graded with pure functions: the objective test's verdict, each
variant's verdict, the best of 32 seeds, and the findings that chapters 9 and 11 quote
(:func:`findings`, :func:`findings_markdown`, :func:`closing_row`). The records themselves,
one training length at a time, are :mod:`lander.book.report.variant_records`."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import paper
from lander.analysis import gap_stats, objective_stats, sensitivity_stats
from lander.book.report import bellman_reading
from lander.book.report.first_decision import (
    first_decision_table,
    ranked_better,
    ranked_better_sentence,
)
from lander.book.report.variant_records import (
    BASELINE,
    LengthRecords,
    baseline_range,
    load_chapter,
    moved_side,
    not_yet_judged,
    pending_by_length,
    pending_variants,
)
from lander.config import Config
from lander.pipeline.stages import stage_status

#: Table 5's SD of the pretrained agent's ij-position (m).
PAPER_IJ_SD = paper.TABLE5["Pretrained"]["ij_position"].sd


#: The best-of-32 table's column of the chance of reaching the paper's bound.
P_COLUMN = "P(best of 32 <= paper's bound)"


#: Generator label of the best-of-32 draws (beside the evaluate stage's seed).
_BEST_OF_STREAM = 30


def status_text(lengths: list[LengthRecords]) -> str:
    """Which runs of the stage have finished, per preset: a partial run says so."""
    parts = []
    for x in lengths:
        s = x.summary
        done, missing = len(s["finished"]), len(s["missing"])
        training = s.get("training", {})
        running = (
            "; in training, from their checkpoints: "
            + ", ".join(
                f"{t} at {n:,} of {s['episodes_per_seed']:,} episodes" for t, n in training.items()
            )
            if training
            else ""
        )
        state = (
            "complete"
            if x.complete
            else f"**STILL RUNNING: {done} of {done + missing} (variant, seed) tasks finished**"
            f" (missing: {', '.join(s['missing'])}{running})"
        )
        parts.append(
            f"Preset `{x.preset}` ({x.episodes:,} pretraining episodes per seed, "
            f"{s['eval_episodes']:,} evaluation episodes per agent): {state}."
        )
        for task, rec in s.get("diverged", {}).items():
            parts.append(
                f"**{task} diverged** (a non-finite loss at update {rec['update']:,}, "
                f"episode {rec['episode']:,}): it has no agent to fly."
            )
    return " ".join(parts)


def qualifying(lengths: list[LengthRecords]) -> tuple[int, list[str]] | None:
    """The shortest length's episodes and its variants that qualify for the paper-length
    rerun (:func:`variant_verdicts`), None when none of its variants has finished."""
    if not lengths:
        return None
    v = variant_verdicts(lengths[0].agents, pending_variants(lengths[0]))
    if not len(v):
        return None
    return lengths[0].episodes, [str(n) for n in v.loc[v["qualifies"], "variant"]]


def protocol_text(lengths: list[LengthRecords]) -> str:
    """Which variants qualify for the rerun at the paper's length, which the longest length
    pretrains without having qualified, which it lists for the paper's protocol, and where
    each of them stands."""
    found = qualifying(lengths)
    if found is None:
        return "No variant has finished at the shorter length yet, so none can qualify."
    episodes, qualified = found
    lo = baseline_range(lengths[0].agents, "ff_all_rate")[0]
    longest = lengths[-1]
    listed = list(longest.protocol_variants) if longest is not lengths[0] else []
    parts = [
        f"At {episodes:,} episodes, "
        + (
            f"**{', '.join(qualified)}** bring the free-fall rate below every baseline seed's "
            f"(the lowest {100 * lo:.1f} %)."
            if qualified
            else f"no finished variant brings the free-fall rate below every baseline seed's "
            f"(the lowest {100 * lo:.1f} %): none qualifies for the rerun at the paper's "
            + ("length." if listed else "length, and none has flown the paper's protocol.")
        )
    ]
    if longest is not lengths[0]:
        training = pending_variants(longest)
        for v in (v for v in longest.variants if v not in qualified):
            state = (
                f"**still to finish** (seeds {', '.join(map(str, training[v]))})"
                if v in training
                else "finished, judged in this chapter's tables at that length"
            )
            parts.append(
                f"Preset `{longest.preset}` pretrains {v} at {longest.episodes:,} episodes "
                f"although it did not qualify (it is in that preset's "
                f"`sensitivity.variants`, to be measured at that length whatever its "
                f"{episodes:,}-episode result): {state}."
            )
    unlisted = [v for v in qualified if v not in listed]
    if unlisted:
        parts.append(
            f"**Not yet rerun**: {', '.join(unlisted)} "
            f"{'is' if len(unlisted) == 1 else 'are'} not yet among "
            f"`sensitivity.protocol_variants` of preset `{longest.preset}`."
        )
    for v in listed:
        why = (
            "it qualified" if v in qualified else "**it did not qualify**: listed to run the stage"
        )
        state = (
            "its Table 5 row is below"
            if longest.protocol is not None
            else f"**not yet run** (`lander run protocol --preset {longest.preset}`)"
        )
        parts.append(
            f"Preset `{longest.preset}` ({longest.episodes:,} episodes) flies the paper's "
            f"protocol under {v} ({why}): {state}."
        )
    return " ".join(parts)


def objective_table(lengths: list[LengthRecords], step: int = 0) -> pd.DataFrame:
    """Per pretrained agent (the baseline seeds of both lengths, then the variants), the
    objective test's verdict from branch step ``step``: all free falls, in the failure
    region and outside it."""
    frames = []
    for x in lengths:
        if not len(x.objective):
            continue
        region = x.summary["region"]
        t = objective_stats.episode_table(x.objective, x.flights, region)
        v = objective_stats.agent_verdicts(t)
        v.insert(0, "episodes", x.episodes)
        frames.append(v[v["branch_step"] == step])
    if not frames:
        return pd.DataFrame()
    out = pd.concat(frames, ignore_index=True)
    out["agent"] = out["variant"] + " seed " + out["seed"].astype(str)
    return out


def objective_verdict(table: pd.DataFrame) -> dict[str, Any]:
    """The chapter's verdict over every baseline agent (all free falls pooled, step 0): the
    pooled counts, their verdict by :func:`lander.analysis.objective_stats.verdict`, the agents'
    verdicts and the mean bias of max_a Q over what the agent then earns."""
    base = table[(table["variant"] == BASELINE) & (table["part"] == "all")]
    k, n = int(base["beaten_k"].sum()), int(base["n"].sum())
    w = base["n"] / max(1, n)
    return {
        "agents": int(len(base)),
        "k": k,
        "n": n,
        "verdict": objective_stats.verdict(k, n),
        "agent_verdicts": base["verdict"].value_counts().to_dict(),
        "q_bias": float((base["q_bias"] * w).sum()) if n else float("nan"),
        "mean_q_max": float((base["mean_q_max"] * w).sum()) if n else float("nan"),
        "mean_earned": float((base["mean_agent"] * w).sum()) if n else float("nan"),
        "mean_gain": float((base["mean_gain"] * w).sum()) if n else float("nan"),
    }


def objective_sentence(v: Mapping[str, Any], gamma: float) -> str:
    """The verdict in words, with its numbers."""
    if not v["n"]:
        return "No baseline agent has a free fall to test yet."
    what = {
        "Q-function fails": "**the free fall is a failure of the learnt Q-function, not "
        "what the objective asks for**",
        "objective asks for it": "**the objective itself asks for the free fall**",
        "undecided": "the test does not decide between the two",
    }[v["verdict"]]
    return (
        f"Over the {v['n']} free falls of the {v['agents']} pretrained agents of both "
        f"lengths, a controller that lands earns more of the agent's own discounted return "
        f"(gamma = {gamma}) than the agent's own continuation in **{v['k']} of {v['n']}**, "
        f"by {v['mean_gain']:.2f} on average: {what}. At the first state the agent's "
        f"max_a Q is {v['mean_q_max']:.2f} on average while it then earns "
        f"{v['mean_earned']:.2f}: it "
        + (
            f"over-estimates the free fall's value by {v['q_bias']:.2f}"
            + (
                f", more than the {v['mean_gain']:.2f} that a landing would gain."
                if v["q_bias"] > v["mean_gain"]
                else f" (a landing would gain {v['mean_gain']:.2f})."
            )
            if v["q_bias"] > 0
            else f"under-estimates it by {-v['q_bias']:.2f}."
        )
    )


def all_verdicts(lengths: list[LengthRecords]) -> pd.DataFrame:
    """:func:`variant_verdicts` of every length (each against its own baseline seeds)."""
    frames = []
    for x in lengths:
        v = variant_verdicts(x.agents, pending_variants(x))
        if len(v):
            v.insert(0, "episodes", x.episodes)
            frames.append(v)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def variant_verdicts(
    agents: pd.DataFrame, pending: Mapping[str, list[int]] | None = None
) -> pd.DataFrame:
    """The chapter's rule, per variant with every planned seed finished: it *moves* a
    measure when every seed of it lies outside the baseline seeds' range on the same side
    (for the free-fall rate: its 95 % Wilson interval lies wholly outside). ``qualifies``:
    its free-fall rate is below every baseline seed's (the 10,000-episode rerun's rule).
    A variant of ``pending`` (its seeds still to finish, :func:`pending_variants`) is not
    judged on the seeds it has: its verdict says so and it does not qualify."""
    out = []
    pending = pending or {}
    lo_ff, hi_ff = baseline_range(agents, "ff_all_rate")
    shown = shown_change_text(agents)
    for variant, g in agents[agents["variant"] != BASELINE].groupby("variant", sort=False):
        if variant in pending:
            out.append(
                {
                    "variant": variant,
                    "seeds": ", ".join(str(s) for s in g["seed"]),
                    "verdict": not_yet_judged(pending[variant]),
                    "smallest shown change": shown,
                    "qualifies": False,
                }
            )
            continue
        # the free-fall rate by its interval: the whole interval outside the range
        moves = {"free fall": moved_side(g["ff_all_high"], g["ff_all_low"], lo_ff, hi_ff)}
        for col, name in (
            ("bulk_fuel_used", "fuel"),
            ("bulk_k_velocity", "touchdown k-velocity"),
            ("bulk_ij_position", "ij-position"),
        ):
            moves[name] = moved_side(g[col], g[col], *baseline_range(agents, col))
        moved = [f"{k} {v}" for k, v in moves.items() if v]
        verdict = "moves " + ", ".join(moved) if moved else "nothing measurable"
        if not moves["free fall"]:
            outside = _seeds_outside(g, lo_ff, hi_ff)
            verdict += (
                f"; free fall: the seeds disagree ({outside}), so no change shows"
                if outside
                else f"; free fall: no change as large as {shown}"
            )
        out.append(
            {
                "variant": variant,
                "seeds": ", ".join(str(s) for s in g["seed"]),
                "verdict": verdict,
                "smallest shown change": shown,
                "qualifies": bool((g["ff_all_rate"] < lo_ff).all()),
            }
        )
    return pd.DataFrame(out)


def _seeds_outside(g: pd.DataFrame, lo: float, hi: float) -> str:
    """The seeds of one variant whose free-fall interval lies wholly outside the baseline
    seeds' range [lo, hi], and the others, in words ('' when none lies outside)."""
    above = [int(s) for s, low in zip(g["seed"], g["ff_all_low"], strict=True) if low > hi]
    below = [int(s) for s, high in zip(g["seed"], g["ff_all_high"], strict=True) if high < lo]
    if not above and not below:
        return ""
    rest = [int(s) for s in g["seed"] if int(s) not in above + below]

    def seeds(xs: list[int]) -> str:
        return ("seed " if len(xs) == 1 else "seeds ") + ", ".join(str(x) for x in xs)

    sides = [(above, "above"), (below, "below"), (rest, "within")]
    parts = [f"{seeds(xs)} {where}" for xs, where in sides if xs]
    return "; ".join(parts) + " the baseline seeds' range"


def shown_change_text(agents: pd.DataFrame) -> str:
    """The smallest change in free falls per 1,000 that a variant's seeds could show against
    ``agents``' baseline seeds (:func:`lander.analysis.sensitivity_stats.smallest_shown_change`),
    in words: '+X or -Y per 1,000' (or 'a rise of +X per 1,000' where no fall can show)."""
    base = agents[agents["variant"] == BASELINE]
    if not len(base):
        return "-"
    n = int(base["ff_all_n"].min())
    up, down = sensitivity_stats.smallest_shown_change(base["ff_all_rate"], n)
    if down is None:
        return f"+{up:.0f} per 1,000 (no fall can show)"
    return f"+{up:.0f} or -{down:.0f} per 1,000"


def over_estimation_table(
    objective: pd.DataFrame, pending: Mapping[int, Mapping[str, list[int]]] | None = None
) -> pd.DataFrame:
    """Per variant of each length: how far its agents over-estimate their free falls at the
    first state (mean max_a Q minus the discounted return the agent then earns, the
    objective test's ``q_bias`` over all its free falls; :func:`objective_table`), each seed
    against the same length's baseline seeds, judged by the variants' rule
    (:func:`variant_verdicts`); a variant with seeds still to finish (``pending``, per
    length's episodes: :func:`pending_by_length`) is not yet judged. Double-DQN, the
    remedy, is aimed at exactly this."""
    if not len(objective):
        return pd.DataFrame()
    rows = []
    whole = objective[objective["part"] == "all"]
    for episodes, g in whole.groupby("episodes", sort=True):
        base = g[g["variant"] == BASELINE]["q_bias"].dropna()
        if not len(base):
            continue
        lo, hi = float(base.min()), float(base.max())
        for variant, v in g[g["variant"] != BASELINE].groupby("variant", sort=False):
            side = moved_side(v["q_bias"], v["q_bias"], lo, hi)
            still = (pending or {}).get(int(episodes), {}).get(variant)
            verdict = f"moves it {side}" if side else "nothing measurable"
            rows.append(
                {
                    "episodes": int(episodes),
                    "variant": variant,
                    "seeds": ", ".join(str(s) for s in v["seed"]),
                    "free falls": ", ".join(str(int(n)) for n in v["n"]),
                    "over-estimation per seed": ", ".join(_num(b) for b in v["q_bias"]),
                    "baseline seeds": f"{lo:.2f}-{hi:.2f}",
                    "verdict": not_yet_judged(still) if still else verdict,
                }
            )
    return pd.DataFrame(rows)


def remedy_sentences(over: pd.DataFrame, verdicts: pd.DataFrame) -> str:
    """Each finished remedy variant (``kind == 'remedy'`` in :data:`lander.choices.VARIANTS`)
    in words: what it does to the over-estimation it is aimed at, and to the free fall."""
    from lander.choices import VARIANTS

    if not len(over):
        return ""
    said = []
    verdict_of = {(r["episodes"], r["variant"]): r["verdict"] for _, r in verdicts.iterrows()}
    for _, r in over.iterrows():
        v = VARIANTS.get(r["variant"])
        if v is None or v.kind != "remedy":
            continue
        if r["verdict"] == "nothing measurable":
            effect = "leaves the over-estimation within the baseline seeds' range"
        elif r["verdict"].startswith("not yet judged"):
            effect = f"is {r['verdict']}"
        else:
            effect = f"{r['verdict']}, beyond every baseline seed"
        judged = verdict_of.get((r["episodes"], r["variant"]), "not yet judged")
        said.append(
            f"At {r['episodes']:,} episodes the remedy {r['variant']} over-estimates its free "
            f"falls by {r['over-estimation per seed']} at their first state (seeds "
            f"{r['seeds']}), against the baseline seeds' {r['baseline seeds']}: it {effect}. "
            f"Its verdict on the free fall, fuel, touchdown k-velocity and ij-position: "
            f"**{judged}**."
        )
    return " ".join(said)


def _num(x: Any) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{float(x):.2f}"


#: The label of the best-of-32 rows that draw from the variants' seeds with the baseline's.
_EVERY_AGENT = "every variant's seeds too"


def best_of_32_table(lengths: list[LengthRecords], cfg: Config, bound: float) -> pd.DataFrame:
    """:func:`lander.analysis.sensitivity_stats.best_of_n` of each length's baseline seeds (and of
    both pooled), for the paper's 32 seeds; then of each length's every agent, the variants'
    seeds with the baseline's, as if the authors' silent choices were drawn from ours too
    (appended, so that the baseline rows keep their generators)."""
    rows = []
    groups = [
        (f"{x.episodes:,} episodes", x.agents[x.agents["variant"] == BASELINE]) for x in lengths
    ]
    if len(groups) > 1:
        groups.append(("both lengths", pd.concat([g for _, g in groups])))
    for x in lengths:
        if (x.agents["variant"] != BASELINE).any():
            groups.append((f"{x.episodes:,} episodes, {_EVERY_AGENT}", x.agents))
    for i, (name, g) in enumerate(groups):
        if len(g) < 2:
            continue
        n = int(g["ff_all_n"].iloc[0])
        rng = np.random.default_rng([cfg.evaluate.seed, _BEST_OF_STREAM, i])
        r = sensitivity_stats.best_of_n(g["ff_all_k"].to_numpy(), n, 32, bound, rng)
        for method in ("resampled", "logit_normal"):
            d = r[method]
            rows.append(
                {
                    "Seeds": f"{name} ({r['seeds']} seeds)",
                    "Our best / median seed": (
                        f"{pct_text(r['our_best'])} / {pct_text(r['our_median'])}"
                    ),
                    "Method": method.replace("_", "-"),
                    "Best of 32: median (5-95 %)": f"{pct_text(d['median'])} "
                    f"({pct_text(d['q05'])}-{pct_text(d['q95'])})",
                    P_COLUMN: f"{d['p_at_or_below_bound']:.3f}",
                }
            )
    return pd.DataFrame(rows)


def pct_text(x: Any) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * float(x):.1f} %"


def sd_without_free_falls(lengths: list[LengthRecords]) -> list[dict[str, Any]]:
    """Per length, the baseline seeds' ij-position SD (m) over every evaluation flight and
    without the free falls (lowest and highest seed;
    :func:`lander.analysis.sensitivity_stats.table5_columns`), and how many of the other flights
    end by the time limit or by climbing away."""
    out = []
    for x in lengths:
        base = x.flights[x.flights["variant"] == BASELINE] if len(x.flights) else x.flights
        if not len(base):
            continue
        threshold = float(x.summary["freefall_k_velocity"])
        t = sensitivity_stats.table5_columns(base, threshold)
        kept = ~gap_stats.free_fall(base["k_velocity"].to_numpy(), threshold)
        without = t["ij_position_sd_without"].dropna()
        out.append(
            {
                "episodes": x.episodes,
                "with": (float(t["ij_position_sd"].min()), float(t["ij_position_sd"].max())),
                "without": (float(without.min()), float(without.max())) if len(without) else None,
                "other": int(kept.sum()),
                "away": int(base["end_reason"][kept].isin(["time_limit", "climb_away"]).sum()),
            }
        )
    return out


def findings(cfg: Config, root: Path | None = None) -> dict[str, Any] | None:
    """The chapter's findings from the records: the objective test's verdict, each
    finished variant's verdict per length, and the best of 32 (None before any record)."""
    lengths = load_chapter(cfg, root)
    if not lengths:
        return None
    obj = objective_table(lengths, step=0)
    best = best_of_32_table(lengths, cfg, PAPER_FREE_FALL_BOUND)
    return {
        "status": status_text(lengths),
        "baseline_free_falls": [
            {
                "episodes": x.episodes,
                "seeds": len(b),
                "n": int(b["ff_all_n"].min()),
                "low": int(b["ff_all_k"].min()),
                "high": int(b["ff_all_k"].max()),
            }
            for x in lengths
            if len(b := x.agents[x.agents["variant"] == BASELINE])
        ],
        "pending": {x.episodes: pending_variants(x) for x in lengths},
        "objective": objective_verdict(obj) if len(obj) else None,
        "variants": all_verdicts(lengths),
        "over_estimation": over_estimation_table(obj, pending_by_length(lengths)),
        "first_decision": first_decision_table(lengths),
        "best_of_32": best,
        "sd": sd_without_free_falls(lengths),
        **(
            {
                "bellman": bellman_reading.bellman_records(cfg, root)[0],
                "first_map": bellman_reading.first_map_records(cfg, root),
            }
            if stage_status(cfg, "bellman", root)["current"]
            else {"bellman": None, "first_map": None}
        ),
    }


#: The most free falls Table 5's SDs allow the paper's pretrained agent: 1 in 500 (chapter 9).
PAPER_FREE_FALL_BOUND = 1 / 500


def _named(rows: pd.DataFrame) -> str:
    """Verdict rows' variants with their pretraining lengths: 'a (2,500), b (10,000)'."""
    return ", ".join(f"{r['variant']} ({r['episodes']:,})" for _, r in rows.iterrows())


def headline_markdown(found: Mapping[str, Any] | None) -> str:
    """The findings of chapters 9 and 10 in a few generated sentences, for the intro and
    chapter 11: how often ours free-fall and the paper's, what the objective test says,
    which choices were measured and what each moved, and what remains unexplained."""
    if found is None or not found.get("baseline_free_falls"):
        return "The sensitivity stage has not run for this preset: no findings yet."
    per = 1000
    ff = found["baseline_free_falls"]
    rates = "; ".join(
        f"{round(d['low'] * per / d['n'])}-{round(d['high'] * per / d['n'])} per {per:,} "
        f"evaluation flights over {d['seeds']} seeds at {d['episodes']:,} pretraining episodes"
        for d in ff
    )
    parts = [
        f"**The free fall.** Our pretrained agents free-fall on {rates}; Table 5's SDs allow "
        f"the paper's at most {PAPER_FREE_FALL_BOUND * per:.0f} per {per:,}."
    ]
    o = found.get("objective")
    if o is not None and o["n"]:
        says = {
            "Q-function fails": "a failure of the learnt Q-function, not what its objective "
            "asks for",
            "objective asks for it": "what the agent's own objective asks for",
            "undecided": "neither shown to be what the objective asks for nor a failure",
        }[o["verdict"]]
        parts.append(
            f"The objective test finds it {says}: on {o['k']} of {o['n']} free falls a "
            "landing controller earns more of the agent's own discounted return, and the "
            f"agents value the first state {o['q_bias']:.2f} above what they then earn."
        )
    v = found.get("variants", pd.DataFrame())
    pending = {e: p for e, p in found.get("pending", {}).items() if p}
    if len(v):
        still = [r["variant"] in pending.get(r["episodes"], {}) for _, r in v.iterrows()]
        judged = v[~pd.Series(still, index=v.index, dtype=bool)]
        moved = {
            side: [i for i, r in judged.iterrows() if f"free fall {side}" in r["verdict"]]
            for side in ("down", "up")
        }
        split = [i for i, r in judged.iterrows() if "seeds disagree" in r["verdict"]]
        rest = judged.drop(index=moved["down"] + moved["up"] + split)
        clauses = [
            f"{_named(judged.loc[moved['down']])} lower the free-fall rate"
            if moved["down"]
            else "none lowers the free-fall rate"
        ]
        if moved["up"]:
            clauses.append(f"{_named(judged.loc[moved['up']])} raise it")
        if split:
            clauses.append(
                f"the seeds of {_named(judged.loc[split])} disagree (one "
                "outside the baseline seeds' range, the other within it or on its other side)"
            )
        if len(rest):
            # each length's own baseline seeds set what two seeds could show at that length
            shown = ", ".join(
                f"{change} at {e:,} episodes"
                for e, change in rest.groupby("episodes")["smallest shown change"].first().items()
            )
            clauses.append(f"the other {len(rest)} move it by no change as large as {shown}")
        n_variants = judged["variant"].nunique()
        runs = f" ({len(judged)} variant-length runs)" if n_variants < len(judged) else ""
        text = f"Of {n_variants} variants of the paper's silent choices judged so far{runs}, "
        text += "; ".join(clauses) + "."
        parts.append(text)
    better = ranked_better(found.get("first_decision", pd.DataFrame()), v)
    if better is not None:
        names, lower = better
        parts.append(
            f"Flown from the first state of their free falls with all 147 first actions, "
            f"the agents of {', '.join(names)} rank their own first action better than every "
            "baseline seed's; "
            + (
                f"{', '.join(lower)} also lower the free-fall rate."
                if lower
                else "none of them lowers the free-fall rate."
            )
        )
    if pending:
        parts.append(
            "Still running: "
            + "; ".join(
                f"{', '.join(names)} at {e:,} episodes" for e, names in sorted(pending.items())
            )
            + "."
        )
    lowest = min(d["low"] / d["n"] for d in ff)
    parts.append(
        "What the authors did that keeps their agent from free-falling remains unexplained: "
        + (
            "none of our baseline seeds comes within the paper's bound."
            if lowest > PAPER_FREE_FALL_BOUND
            else "at least one of our baseline seeds comes within the paper's bound."
        )
    )
    return " ".join(parts)


def findings_markdown(found: Mapping[str, Any] | None, gamma: float) -> str:
    """Chapter 10's findings as a short list (chapter 11 shows it, with
    :func:`findings_table` for what each variant moved)."""
    if found is None:
        return "Chapter 10's sensitivity stage has not run for this preset."
    items = [f"**Where the runs stand.** {found['status']}"]
    if found["objective"] is not None:
        items.append(f"**The objective test.** {objective_sentence(found['objective'], gamma)}")
    if found.get("bellman") is not None:
        items.append(f"**Eq 1's residual.** {bellman_reading.bellman_short(found['bellman'])}")
    if found.get("first_map") is not None:
        items.append(
            "**The first decision, flown each way.** "
            + bellman_reading.first_map_short(found["first_map"])
        )
    v = found["variants"]
    if len(v):
        items.append(
            f"**The variants.** {len(v)} variant runs of the paper's silent choices, each "
            "judged against its own length's baseline seeds (the table below; chapter 10 "
            "gives each in full). "
            + (
                ranked_better_sentence(*better)
                if (better := ranked_better(found.get("first_decision", pd.DataFrame()), v))
                else ""
            )
        )
    sds = [d for d in found.get("sd", []) if d["without"] is not None]
    if sds:
        items.append(
            "**Without the free falls.** The baseline seeds' ij-position SD falls from "
            + "; ".join(
                f"{d['with'][0]:.0f}-{d['with'][1]:.0f} m to {d['without'][0]:.1f}-"
                f"{d['without'][1]:.1f} m at {d['episodes']:,} episodes"
                for d in sds
            )
            + f" (Table 5: {PAPER_IJ_SD:.2f} m)."
        )
    b = found["best_of_32"]
    if len(b):
        fits = b[b["Method"] == "logit-normal"]
        mixed = fits["Seeds"].str.contains(_EVERY_AGENT)
        fit = fits[~mixed].iloc[-1]
        text = (
            f"**The best of 32.** Keeping the best of 32 seeds by free-fall rate "
            f"({fit['Seeds']}, logit-normal spread) gives a median best of "
            f"{fit['Best of 32: median (5-95 %)']}, and reaches the paper's bound of 1 in 500 "
            f"with probability {fit[P_COLUMN]}."
        )
        for _, m in fits[mixed].iterrows():
            text += (
                f" Drawn from every agent ({m['Seeds']}), as if the authors' silent choices "
                f"were drawn from ours too: a median best of "
                f"{m['Best of 32: median (5-95 %)']}, the bound with probability {m[P_COLUMN]}."
            )
        items.append(text)
    return "\n".join(f"- {item}" for item in items)


def findings_table(found: Mapping[str, Any] | None) -> pd.DataFrame:
    """One row per variant and length, after each length's baseline row (the ranges it is
    judged against): its free falls of the evaluation flights per seed (the objective
    test's count of them), its verdict on the free falls and the bulk (:func:`variant_verdicts`),
    the over-estimation of its free falls at the first state per seed with its verdict
    (:func:`over_estimation_table`), and its own first action's rank among the 147 per seed
    with the first-decision verdict (:func:`first_decision_table`); '-' where a measure has
    no record."""
    if found is None or not len(found.get("variants", pd.DataFrame())):
        return pd.DataFrame()
    over = found.get("over_estimation", pd.DataFrame())
    first = found.get("first_decision", pd.DataFrame())
    over = over.set_index(["episodes", "variant"]) if len(over) else None
    first = first.set_index(["episodes", "variant"]) if len(first) else None
    rank = "own first action's rank of 147 (median)"

    def cell(table: pd.DataFrame | None, key: tuple[int, str], value: str) -> str:
        if table is None or key not in table.index:
            return "-"
        r = table.loc[key]
        return f"{r[value]}: {r['verdict']}"

    rows = []
    verdicts = found["variants"]
    for episodes, g in verdicts.groupby("episodes", sort=True):
        base = next(d for d in found["baseline_free_falls"] if d["episodes"] == episodes)
        some = over.loc[episodes] if over is not None and episodes in over.index else None
        base_first = (episodes, BASELINE)
        rows.append(
            {
                "Length (episodes)": f"{episodes:,}",
                "Variant": f"{BASELINE} ({base['seeds']} seeds)",
                "Free falls, per seed": f"{base['low']}-{base['high']} of {base['n']:,} (range)",
                "Verdict: free falls and the bulk": "the range a variant is judged against; "
                f"changes of {g['smallest shown change'].iloc[0]} can show",
                "Over-estimate at the first state, per seed": (
                    f"{some['baseline seeds'].iloc[0]} (range)" if some is not None else "-"
                ),
                "Own first action's rank of 147, per seed": (
                    first.loc[base_first][rank]
                    if first is not None and base_first in first.index
                    else "-"
                ),
            }
        )
        for _, r in g.iterrows():
            key = (episodes, r["variant"])
            rows.append(
                {
                    "Length (episodes)": f"{episodes:,}",
                    "Variant": f"{r['variant']} (seeds {r['seeds']})",
                    "Free falls, per seed": (
                        over.loc[key]["free falls"]
                        if over is not None and key in over.index
                        else "-"
                    ),
                    "Verdict: free falls and the bulk": r["verdict"],
                    "Over-estimate at the first state, per seed": cell(
                        over, key, "over-estimation per seed"
                    ),
                    "Own first action's rank of 147, per seed": cell(first, key, rank),
                }
            )
    return pd.DataFrame(rows)


def closing_row(found: Mapping[str, Any] | None) -> dict[str, str] | None:
    """Chapter 9's closing-table row on why the agent free-falls, as keyword arguments of its
    rows (difference, ours, paper, cause, status; None before any record)."""
    if found is None or found["objective"] is None:
        return None
    o = found["objective"]
    b = (
        bellman_reading.bellman_facts(found["bellman"])
        if found.get("bellman") is not None
        else None
    )
    residual = (
        f"; eq 1's residual along them is {b['delta']} per step (other flights {b['delta_other']})"
        if b is not None
        else ""
    )
    where = (
        ", which over-values every step of the descent (chapter 10's residuals)"
        if b is not None and bellman_reading.singles_out(b)
        else ""
    )
    if b is not None and b["wrong"]:
        residual += (
            f"; braking for one step at their first state earns more in {b['wins_k']} of "
            f"{b['wins_n']} (coasting: {b['coast']}), though valued {b['gap0']} lower"
        )
        where += (
            ", and over-values its own first action by more than braking: it ranks the "
            "first decision wrongly (chapter 10's first decision flown each way)"
        )
    return {
        "difference": "why the agent free-falls",
        "ours": f"a landing controller earns more of the agent's own discounted return in "
        f"{o['k']} of {o['n']} free falls ({o['agents']} agents); max_a Q over-estimates "
        f"the free fall by {o['q_bias']:.2f}{residual}",
        "paper": "-",
        "cause": f"the learnt Q-function, not the objective (chapter 10's objective test){where}"
        if o["verdict"] == "Q-function fails"
        else f"chapter 10's objective test: {o['verdict']}",
        "status": "measured (experiment)" if o["verdict"] != "undecided" else "unexplained",
    }
