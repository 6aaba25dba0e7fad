# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 9. Why the numbers differ
#
# The report of {doc}`chapter 11 <11_report>` grades each claim; this chapter asks why ours
# differ where they do, and answers by measurement. Our evaluation of the pretrained agent
# (Table 5) is measured in two parts: the *free falls*, episodes in which the agent hits the
# ground at tens of metres per second, and the *bulk* of the other episodes, against the
# paper's medians. For the free fall we measure
# where in the initial state it happens, how it changes over pretraining and with the
# training length, what the agent does in one such episode, whether the demonstrations cover
# that region, and we test causes by experiment: other controllers fly the same episodes
# (the same initial states and disturbances) in place of the agent, for the whole episode or
# its first seconds. For the bulk we compare the agent with its demonstrations and with what
# the target velocity of eqs 19-24 implies at touchdown, and test whether its touchdown is
# what its own discounted objective asks for by continuing its flights from the last
# metres under a tracker of that target. Everything here is the `gap`
# stage's artifacts (`lander.pipeline.gap_stage`), beyond the paper.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

from IPython.display import Markdown, display

from lander import artifacts, paper
from lander.analysis import gap_stats
from lander.book.build import chapter_setup
from lander.book.chapters.ch09_gap import closing, figures, followers, touchdown
from lander.book.kit import figure_base as fb
from lander.book.kit.figure_base import artifact_label
from lander.book.kit.layout import show
from lander.book.report import sensitivity_findings
from lander.pipeline.stages import stage_path

cfg, cap = chapter_setup(
    preset,
    recompute,
    namespace=globals(),
    stages=("demos", "pretrain", "evaluate", "trajectory", "gap"),
    caption=figures.gap_caption,
)
gap_dir = stage_path(cfg, "gap")
S = artifacts.load_json(gap_dir / "summary.json")
prov = artifacts.load_json(gap_dir / "provenance.json")
episodes = artifacts.load_records(gap_dir / "episodes.npz")
agents = artifacts.load_records(gap_dir / "agents.npz")
demos = artifacts.load_records(gap_dir / "demos.npz")
replay = artifacts.load_npz(gap_dir / "replay.npz")
windows = artifacts.load_records(gap_dir / "pretrain_windows.npz")
target = artifacts.load_npz(gap_dir / "target.npz")
dt = cfg.env.dt
rule, ev = S["rule"], S["evaluate"]
ff = S["free_falls"]
display(Markdown(figures.overview_text(S)))

# %% [markdown]
# ## The free fall
#
# The rule (`gap.freefall_k_velocity` in `lander.config`): an episode is a free fall when it
# ends with its k-velocity below the threshold, whatever ended it (a touchdown, or a
# climb-away that cut short a lander still falling).

# %%
n_ff = ev["pretrained"]["k"]
bound = S["paper_free_fall_bound"].get("Table 5: Pretrained")
lines = [
    f"Threshold: {rule['freefall_k_velocity']:g} m/s. Of the {S['episodes']} evaluation "
    f"episodes of the pretrained agent (seed {S['agent_seed']}, fixed weights; the "
    f"evaluate stage), **{figures.count_text(ev['pretrained'])}** are free falls"
]
if n_ff:
    reasons = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in ff["end_reasons"].items())
    lines[0] += (
        f": they end at {ff['k_velocity'][0]:.1f} to {ff['k_velocity'][1]:.1f} m/s after "
        f"{ff['steps'][0]:.0f}-{ff['steps'][1]:.0f} steps, a median "
        f"{ff['median_ij_position']:.0f} m from the site, having burnt "
        f"{ff['fuel_used'][0]:.0f}-{ff['fuel_used'][1]:.0f} kg ({reasons})."
    )
    if ff["lowest_other_k_velocity"] is not None:
        lines.append(
            f"No other episode ends below {ff['lowest_other_k_velocity']:.1f} m/s, so any "
            "threshold between the two picks the same episodes."
        )
else:
    lines[0] += "."
lines.append(
    "The offline- and online-updated agents fly the same episodes: "
    f"{figures.count_text(ev['offline_updated'])} and {figures.count_text(ev['online_updated'])} "
    "free falls."
)
if bound is not None:
    lines.append(
        f"The paper's Table 5 gives the pretrained agent's k-velocity SD over its "
        f"{paper.SCALARS['sec4_3.evaluation_episodes'].value:.0f} episodes: if that SD is "
        f"over every episode, it holds at most **{bound}** below the threshold "
        "(`lander.analysis.gap_stats.max_count_below`: the smallest SD a sample with that median "
        "and so many low values can have)."
    )
lines.append(figures.reproduction_text(S))
display(Markdown(" ".join(lines)))

# %% [markdown]
# ### Over the initial state
#
# Which initial variables matter: each variable's area under the ROC curve as a predictor
# of the free fall (0.5: it says nothing; 0 or 1: it separates the two completely), with a
# 95 % bootstrap interval.

# %%
imp = S["importance"]
show(
    figures.importance_table(imp),
    f"How well each initial variable alone predicts the free fall over the {S['episodes']} "
    "evaluation episodes: AUC with its 95 % bootstrap interval (gap stage, summary.json).",
    cfg,
    name="importance",
)
region = rule["region"]
marks = {region["variable"]: (region["low"], region["high"])}
fb.show(
    figures.rate_by_variable(
        S["bins"], scale_note=cfg.scale_note, order=[r["variable"] for r in imp], marks=marks
    ),
    cap(
        "Our figure",
        f"The free-fall rate in {cfg.gap.bins} equal bins of each Table 1 variable, with 95 % "
        "Wilson intervals, most separating variable first; dashed, the edges of the failure "
        f"region, {figures.region_desc(region)}.",
        artifact=artifact_label(gap_dir / "summary.json"),
        function="rate_by_variable",
    ),
    name="rate-by-variable",
)
g = S["grid"]
fb.show(
    figures.rate_map(g["rows"], g["x"], g["y"], scale_note=cfg.scale_note),
    cap(
        "Our figure",
        f"The free-fall rate over the two most separating initial variables, {g['x']} and "
        f"{g['y']}: free falls / episodes in each cell.",
        artifact=artifact_label(gap_dir / "summary.json"),
        function="rate_map",
    ),
    name="rate-map",
)
display(Markdown(figures.region_text(S)))

# %% [markdown]
# ### Over pretraining, at both lengths
#
# The pretraining logs record each episode's touchdown velocity, so the same rule counts
# free falls during training; each episode's initial state is reproducible from its seed
# (`lander.learn.dqn.episode_seed`), which places it in or out of the failure region. The
# rate includes the exploration's random actions (epsilon, bottom panel), so it is high
# early for every seed. Beside the preset's seeds are those of the run at the other
# training length (`gap.long_source`), as far as they have got (a seed still training is
# read from its checkpoint, without making this stage stale: the provenance records each
# file's episode and SHA-256).

# %%
running = [(r["length"], r["seed"]) for r in S["lengths"] if r["partial"]]
fb.show(
    figures.rate_over_training(windows, scale_note=cfg.scale_note, running=running),
    cap(
        "Our figure",
        f"The free-fall rate per {rule['log_window']} pretraining episodes (Figure 4's "
        "window) of every seed, all "
        "episodes (top) and those starting in the failure region (middle), and the mean "
        "exploration rate epsilon (bottom); grey, the preset's seeds; coloured, those of "
        "the other length; dashed, a seed still training (its checkpoint).",
        artifact=artifact_label(gap_dir / "pretrain_windows.npz"),
        function="rate_over_training",
    ),
    name="rate-over-training",
)
show(
    figures.lengths_table(S),
    f"Every pretrained agent, fixed weights, greedy, on the same {S['episodes']} evaluation "
    "episodes: free falls overall and in the failure region (95 % Wilson intervals), and "
    "the median touchdown k-velocity and fuel of its other episodes (gap stage, agents.npz).",
    cfg,
    name="lengths",
)
display(Markdown(figures.lengths_text(S, prov)))

# %% [markdown]
# ### What the agent does in a free fall
#
# One free-fall episode of the evaluated agent, step by step, and the landing in the same
# region whose initial state is nearest to it. The Q-values are those of the agent's
# network at each step: the chosen action's (the greedy maximum), that of full braking on
# every axis (full k thrust and full i, j thrust against the velocity), the best of the
# actions with full k thrust, and the lowest. The stopping margin is the altitude left if
# full k thrust were applied from then on, the mass falling as eq 17 burns it
# (`lander.analysis.gap_stats.stopping_margin`); below zero nothing can stop the descent.

# %%
rep_f = {k[len("failure_") :]: v for k, v in replay.items() if k.startswith("failure_")}
rep_c = {k[len("contrast_") :]: v for k, v in replay.items() if k.startswith("contrast_")}
e_f, e_c = S["replay"]["failure_episode"], S["replay"]["contrast_episode"]
kind = "a free fall" if S["replay"]["is_free_fall"] else "no free fall: the lowest k-velocity"
fb.show(
    figures.episode_figure(rep_f, scale_note=cfg.scale_note, title=f"episode {e_f} ({kind})"),
    cap(
        "Our figure",
        f"Evaluation episode {e_f} of the pretrained agent ({kind}): positions, velocities "
        "with the eq 19-24 target (dashed), thrusts and Q-values along it.",
        artifact=artifact_label(gap_dir / "replay.npz"),
        function="episode_figure",
    ),
    name="free-fall-episode",
)
display(
    Markdown(
        figures.episode_text(
            gap_stats.episode_facts(rep_f, dt), dt, e_f, S["replay"]["is_free_fall"]
        )
    )
)
if rep_c:
    fb.show(
        figures.episode_figure(rep_c, scale_note=cfg.scale_note, title=f"episode {e_c} (lands)"),
        cap(
            "Our figure",
            f"For contrast, evaluation episode {e_c}: the episode that does not free-fall "
            f"whose initial state is nearest to episode {e_f}'s.",
            artifact=artifact_label(gap_dir / "replay.npz"),
            function="episode_figure",
        ),
        name="contrast-episode",
    )
    display(Markdown(figures.episode_text(gap_stats.episode_facts(rep_c, dt), dt, e_c, False)))

# %% [markdown]
# ### The demonstrations in that region

# %%
show(
    figures.demos_table(demos, episodes),
    "The demonstrations (optimal plans flown by the tracker in the nominal environment, "
    "chapter 2) and the agent's evaluation episodes, inside and outside the failure region "
    "(gap stage, demos.npz and episodes.npz).",
    cfg,
    name="demos-region",
)

# %% [markdown]
# ## Experiments: where the policy goes wrong
#
# On the free-fall episodes of the evaluated agent, each flown again with its own initial
# state and disturbances:
#
# * *tracker*: the demonstrations' controller (an optimal plan from the initial state,
#   flown by the closed-loop tracker of chapter 2) for the whole episode: can it land?
# * *takeover*: that tracker for the first N steps, then the agent;
# * *k brake*: the agent's own i and j actions with full k thrust forced for the first N
#   steps; *full brake*: full braking on every axis for the first N steps, then the agent;
# * *rescue*: the agent for the first N steps, then a new optimal plan from the state it
#   reached, flown by the tracker; the last N after which it still lands is found by
#   bisection (to `gap.rescue_resolution` steps).

# %%
fb.show(
    figures.experiments_figure(S["experiments"], S["rescue"], dt=dt, scale_note=cfg.scale_note),
    cap(
        "Our figure",
        f"The experiments on the {len(S['experiment_episodes'])} free-fall episodes: the "
        "share that no longer free-falls when another controller flies the first seconds "
        "(left), and until when a new plan can still land each one (right).",
        artifact=artifact_label(gap_dir / "experiments.npz"),
        function="experiments_figure",
    ),
    name="experiments",
)
show(
    figures.experiments_table(S, dt),
    "Each experiment on the free-fall episodes: free falls, landings by eq 18 and the "
    "median final k-velocity (gap stage, experiments.npz).",
    cfg,
    name="experiments-table",
)
display(Markdown(figures.experiments_text(S, dt)))

# %% [markdown]
# ## The bulk
#
# The episodes that do not free-fall, against the paper's Table 5 (pretrained agent) and
# against the demonstrations the agent learnt from. The paper gives no flight duration.
#
# **What eqs 19-24 imply at touchdown.** Directly above the site and below the switch
# altitude of eq 22, $\hat{\mathbf r} = (0, 0, x_k)$ and $\hat{\mathbf v} = \mathbf v -
# (0, 0, \hat v_{low})$ with the low offset of eq 23, so a lander descending at speed $u$
# whose velocity *is* its target (eq 19, with eqs 20, 21 and 24) satisfies
#
# $$u = v_0 \left(1 - e^{-x_k / (\tau_{low} |u + \hat v_{low}|)}\right).$$
#
# The right side falls as $u$ grows and is $v_0$ at $u = -\hat v_{low}$, so there is one
# root above $-\hat v_{low}$, the branch a lander coming from above stays on. As
# $x_k \to 0$ the exponential must stay at $1 - (-\hat v_{low})/v_0$, so
# $u + \hat v_{low} \to 0$ in proportion to $x_k$: the lander touches down at exactly the
# offset, $v_k = \hat v_{low}$ (`lander.analysis.gap_stats.target_following_speed`, the root by
# bisection on the environment's own eqs 19-24, tested against this limit).

# %%
show(
    figures.bulk_table(S),
    "The bulk (episodes that do not free-fall) of the evaluated pretrained agent, and the "
    "demonstrations, beside the paper's Table 5 pretrained medians: medians with 95 % "
    "bootstrap intervals (gap stage, summary.json).",
    cfg,
    name="bulk",
)
bulk_agent = agents[
    (agents["length"] == figures.PRESET_LENGTH)
    & (agents["seed"] == S["agent_seed"])
    & ~agents["failed"]
]
landed_demos = demos[demos["landed"]]
t5 = paper.TABLE5["Pretrained"]
b = S["bulk"]
fb.show(
    figures.bulk_figure(
        bulk_agent,
        landed_demos,
        target,
        gates=b["gates_m"],
        paper_k=t5["k_velocity"].median,
        paper_fuel=t5["fuel_used"].median,
        target_touchdown=b["target_touchdown"],
        scale_note=cfg.scale_note,
    ),
    cap(
        "Our figure",
        "Touchdown k-velocity and fuel of the agent's non-failing evaluation episodes and of "
        "the demonstrations, with the paper's medians (dotted) and the touchdown of a lander "
        "that follows eqs 19-24 exactly (dashed); right, the median k-velocity where each "
        f"crosses {b['gates_m']['switch']:g} m (eq 22's switch) and "
        f"{b['gates_m']['floor']:g} m (the demonstrations' braking floor), and that lander's "
        "descent speed over altitude.",
        artifact=artifact_label(gap_dir / "agents.npz"),
        function="bulk_figure",
    ),
    name="bulk-figure",
)
display(Markdown(figures.bulk_text(S, cfg.env.v_lim)))

# %% [markdown]
# ### What following the target costs
#
# Eq 18 charges for the distance from the target velocity and for the thrust, but it does
# not say how the 147 discrete levels are to be used. Chapter 2's velocity tracker,
# $\mathbf F = m\,(K(\dot{\mathbf x}_{targ} - \dot{\mathbf x}) - \mathbf g)$, flies the
# same evaluation episodes (the same disturbances) at the gains `gap.follower_gains`, once
# with its sigma-delta carry (it switches between neighbouring levels so that the thrust
# is the demanded one on average) and once with the nearest level. Beside it, every
# pretrained agent of both lengths, with the fuel of the lateral (i, j) thrusters split
# off: eq 17's mass flow is the sum of the three axes', so each step's mass drop divides
# exactly by thrust (`lander.analysis.gap_stats.lateral_fuel`).

# %%
show(
    followers.followers_table(S, t5["fuel_used"].median, t5["k_velocity"].median),
    "The eq 19-24 velocity tracker at each gain and quantiser and every pretrained agent on "
    f"the same {S['episodes']} evaluation episodes: free falls, then medians of the other "
    "flights (gap stage, followers.npz and agents.npz), and the paper's Table 5 pretrained "
    "medians.",
    cfg,
    name="followers",
)
display(Markdown(followers.followers_text(S, t5["fuel_used"].median, t5["k_velocity"].median)))

# %% [markdown]
# ### The last metres: is the touchdown what the agent's objective asks for?
#
# A plain tracker earning more by eq 18 does not yet say the agent learnt badly: DQN
# maximises the *discounted* return of eq 1 ($\gamma$ = 0.926, Table 2, a horizon of
# about 13 steps or 2.7 s), while the returns in this book, like the paper's learning
# curves, are eq 18's rewards summed without discount. So every flight of every agent that
# is not a free fall is continued from its first state below each of
# `gap.branch_altitudes`, in the same episode and disturbances (the environment is copied
# there, its generator with it), by the tracker above with the nearest action, whole
# ("tracker") or for the k thrust only, keeping the agent's own i and j thrust ("k thrust
# of the tracker", which changes the vertical profile alone). Each continuation is scored
# both ways (`lander.analysis.touchdown_stats`).

# %%
branches = touchdown.branches_table(S)
if len(branches):
    show(
        branches,
        "Each agent's flights without a free fall continued from the first state below each "
        "altitude: the agent's own continuation (eq 18 landings, median touchdown k-velocity, "
        "median time to the ground, mean of max_a Q minus the discounted return it then "
        "earned) and, per controller, the share of the flights where its continuation earns "
        f"more discounted return (gamma = {S['gamma']:g}) / more eq 18 return than the "
        "agent's own, and its median touchdown k-velocity (gap stage, branches.npz).",
        cfg,
        name="branches",
    )
display(Markdown(touchdown.branches_text(S)))

# %% [markdown]
# ### The bulk over pretraining, at both lengths
#
# The pretraining logs hold each episode's end, touchdown velocity, fuel and length, so the
# bulk's medians (its touchdowns that are not free falls) can be followed over training,
# with exploration's random actions included
# while epsilon is above 0 (the top figure of the free-fall section shows it), and the
# other length's seeds to where they have got.

# %%
fb.show(
    figures.bulk_over_training(
        windows,
        paper_k=t5["k_velocity"].median,
        paper_fuel=t5["fuel_used"].median,
        demo_k=b["demos"]["k_velocity"]["median"],
        demo_fuel=b["demos"]["fuel_used"]["median"],
        scale_note=cfg.scale_note,
        running=running,
    ),
    cap(
        "Our figure",
        f"The medians per {rule['log_window']} pretraining episodes of the episodes that "
        "touch down without a free fall, every seed of both lengths: k-velocity (top), fuel "
        "(middle) and flight duration (bottom); dotted, the paper's Table 5 pretrained "
        "medians; dashed green, the demonstrations'; grey, the preset's seeds; coloured, "
        "those of the other length; a dashed seed is still training.",
        artifact=artifact_label(gap_dir / "pretrain_windows.npz"),
        function="bulk_over_training",
    ),
    name="bulk-over-training",
)
display(Markdown(figures.bulk_over_training_text(windows)))

# %% [markdown]
# ### How much the policy still moves at the end of training
#
# Table 5 is one agent's weights at one moment. Where the pretraining kept copies of each
# seed's network in its last episodes (`run.snapshots_before_end`), each copy flies the same
# evaluation episodes with fixed weights, so the spread between copies of one seed, a few
# hundred episodes apart, is measured against the differences from the paper.

# %%
snapshots = figures.snapshots_table(S)
if len(snapshots):
    show(
        snapshots,
        "Each seed's late-training snapshots and its final weights, fixed and greedy, on the "
        f"same {S['episodes']} evaluation episodes (gap stage, snapshots.npz and agents.npz).",
        cfg,
        name="snapshots",
    )
display(Markdown(figures.snapshots_text(S, t5["k_velocity"].median, t5["fuel_used"].median)))

# %% [markdown]
# ## Every difference, and its cause
#
# Each difference this chapter measures, with the cause an experiment or comparison here
# located, or marked unexplained.

# %%
sample = {
    "fuel_used": paper.SCALARS["sec4_3.sample.fuel_used"].value,
    "k_velocity": paper.SCALARS["sec4_3.sample.v_final_k"].value,
}
show(
    closing.closing_rows(
        S,
        dt,
        int(paper.SCALARS["sec3_2.pretraining_episodes"].value),
        shared=gap_stats.shared_free_falls(episodes),
        trajectory=artifacts.load_json(stage_path(cfg, "trajectory") / "summary.json"),
        paper_trajectory=sample,
        why=sensitivity_findings.closing_row(sensitivity_findings.findings(cfg)),
    ),
    "The differences from the paper measured in this chapter, each with its measured cause "
    "or marked unexplained (gap stage).",
    cfg,
    name="differences",
)
