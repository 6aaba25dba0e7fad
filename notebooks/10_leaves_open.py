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
# # 10. What the paper leaves open
#
# {doc}`Chapter 9 <09_gap>` locates our largest difference from the paper, the free fall:
# a few per cent of our pretrained agents' episodes hit the ground at tens of metres per
# second, where Table 5's SD allows the paper's agent at most 1 in 500. This chapter asks
# *why*. Two explanations were open. Either the agent's own objective (eq 1 with
# gamma = 0.926) prefers the free fall, so that any faithful replication learns it, or a
# choice the paper leaves open, made differently by the authors, decides it. We test the
# first on every free fall of every pretrained agent of both lengths (the *objective test*),
# list every silent choice that can change what the agent learns (the *ledger*), and
# pretrain variants of those choices on the same seeds and fly them on the same episodes
# (the *sensitivity* stage, `lander.pipeline.sensitivity_stage`). Everything here is beyond the
# paper.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)
from IPython.display import Markdown, display

from lander.book.build import chapter_setup
from lander.book.chapters import ch10_leaves_open as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show
from lander.book.report import (
    bellman_reading,
    first_decision,
    sensitivity_findings,
    variant_records,
)
from lander.pipeline import stand_in_stage

cfg, _ = chapter_setup(
    preset,
    recompute,
    namespace=globals(),
    stages=("demos", "pretrain", "gap", "bellman", "stand-in"),
)
lengths = variant_records.load_chapter(cfg)
display(
    Markdown(
        sensitivity_findings.status_text(lengths)
        or "The sensitivity stage has not run for this preset."
    )
)

# %% [markdown]
# ## The ledger of silent choices
#
# Every place where the paper is silent and the choice can change what the agent learns,
# with our choice (the config values this preset ran), the alternatives, the evidence for
# each with the file, commit and lines it rests on, and the sensitivity variant that
# measures it. The table is `lander.choices.LEDGER`; the environment's and the solver's
# numerical choices that cannot change the policy (integrator substeps, IPOPT's
# tolerances) are listed in {doc}`chapter 1 <01_environment>`.
#
# The evidence is the authors' lander-era DQN, the `QLearn/` module of strath-ace/smart-ml
# (March-April 2020, with the separate demonstration memory the paper's pretraining uses),
# and the lander runs that call it. An earlier reading took it from `ELM-RL/qnet_agent.py`,
# the authors' 2019 cartpole agent; read against QLearn, three of the variants measured
# then do not describe the paper's code: the vector target from the target network
# (`authors_target`), per-sample steps (`per_sample_standin`) and the two together with
# three QLearn choices (`authors_code`). Their names are kept (they name the data folders)
# and their titles now say what they measure: silent choices of the cartpole agent, whose
# numbers below still hold as such. What QLearn does that those did not, a per-variable
# gradient clip at norm 1.0 on a loss summed over the minibatch, sampling without
# replacement, is measured by `authors_clip` and `qlearn_defaults`.

# %%
show(
    ch.ledger_table(cfg),
    "The paper's silent choices in pretraining, ours and the alternatives, with the "
    "evidence for each (`lander.choices.LEDGER`).",
    cfg,
    name="ledger",
    columns=["choice", "ours", "alternatives", "measured by"],
)

# %% [markdown]
# ## The objective test: is the free fall what the agent's objective asks for?
#
# DQN learns Q-values that estimate the discounted return of eq 1 with gamma = 0.926, whose
# horizon is about 1 / (1 - gamma) = 14 steps (2.7 s). From the first state of every free
# fall (and 10 steps later), the same episode, with its disturbances, is continued by the
# agent itself and by controllers that do not free-fall: the eq 19-24 velocity tracker (whole,
# or for the k thrust only), and full braking for 2 s or 5 s before the agent takes over
# (`lander.pipeline.objective_flights`). Each continuation is scored by the agent's own discounted
# return from there. **The rule**: the free fall is a *failure of the learnt Q-function*
# when the 95 % Wilson interval of the share of free falls in which a landing continuation
# earns more discounted return than the agent's own lies wholly above one half; the
# *objective asks for it* when that interval lies wholly below one half; otherwise the test
# is undecided.

# %%
obj = sensitivity_findings.objective_table(lengths, step=0)
if len(obj):
    verdict = sensitivity_findings.objective_verdict(obj)
    display(Markdown(sensitivity_findings.objective_sentence(verdict, cfg.dqn.gamma)))
    display(Markdown(ch.crash_weight_sentence(lengths, cfg.dqn.gamma, cfg.env.dt)))
    show(
        ch.objective_by_variant(obj),
        "The objective test from the first state of every free fall, per variant with its "
        "seeds side by side: free falls, how many a landing controller's continuation beats "
        "on the agent's own discounted return, the agent's first-state over-estimate (mean "
        "max_a Q minus what it then earns), and the verdict of the seeds' free falls pooled "
        "(sensitivity stage, each seed's objective.npz).",
        cfg,
        name="objective-by-variant",
        details=(
            ch.objective_display(obj),
            "every seed, in the failure region and outside it, with the 95 % Wilson interval, "
            "the mean gain, mean max_a Q and mean earned",
            "objective",
        ),
    )
    fb.show(
        ch.objective_figure(lengths, cfg.scale_note),
        "**Our figure.** Each free fall of a baseline agent from its first state: the "
        "agent's own discounted return against the best landing continuation's. Above the "
        f"diagonal, landing earns more of the objective the agent maximises. *Preset "
        f"`{cfg.preset}`: {cfg.scale_note}.* Data: `data/*/sensitivity/*/seed_*/objective.npz`. "
        "Drawn by `lander.book.chapters.ch10_leaves_open.objective_figure`.",
        name="objective-scatter",
    )
    show(
        ch.controller_summary(lengths),
        "Every continuing controller from the first state of the baseline agents' free "
        "falls, the two lengths side by side: the share of free falls on which it earns more "
        "of the agent's own discounted return, and the share on which it lands (sensitivity "
        "stage, each seed's objective.npz).",
        cfg,
        name="objective-controllers-summary",
        details=(
            ch.controller_display(lengths),
            "every controller at both branch steps, with its mean returns",
            "objective-controllers",
        ),
    )
else:
    display(Markdown("No free fall has been tested yet for this preset."))

# %% [markdown]
# ### Where the over-estimate sits
#
# The agent's max_a Q at the first state of a free fall exceeds what it then earns. Along a
# greedy flight, with q_t = max_a Q(s_t, a) and eq 1's one-step residual
# delta_t = q_t - (r_t + gamma q_(t+1)) (q_T = 0: nothing is earned after the end), the
# over-estimate is exactly the discounted sum of the residuals, q_0 - G_0 =
# sum_t gamma^t delta_t, so the residuals say where the Q-function misjudges the flight: at
# the ground, or along the way. Every agent of the gap stage flies its free falls again,
# and its first other flights for comparison, with the 147 Q-values at every state
# (`lander.pipeline.bellman_stage`; `lander.analysis.bellman_stats`); each flight ends bit
# for bit as the gap stage recorded it.
#
# The same Q-values say how close the choice is. The *action gap* at a state is max_a Q
# minus the value of a braking action there: full braking (the k thrust at its top, the i
# and j thrusts against the lateral velocity), or the agent's own action with only its k
# thrust raised to the top. And the first decision can be flown each way: from the first
# state (a copy of the episode, so the same disturbances follow) the agent's own action, or
# another first action and then the agent. Q(s_0, a) estimates exactly what each of these
# earns, so the flights say whether the Q-function ranks that decision rightly, and how
# much it over-values each action. Changing the first action of a flight that failed may
# improve it by chance alone, so two controls fly beside braking: the opposite change (the
# agent's action with its k thrust at zero) and the second-best action by Q.

# %%
bellman_flights, bellman_profile = bellman_reading.bellman_records(cfg)
bellman_table = ch.bellman_table(bellman_flights)
display(Markdown(bellman_reading.bellman_rules()))
display(Markdown(bellman_reading.bellman_sentence(bellman_flights, cfg.dqn.gamma)))
show(
    ch.bellman_display(bellman_table),
    "Eq 1's residual along each agent's free falls and other flights (the gap stage's "
    f"evaluation episodes; the first {cfg.bellman.profile_steps} steps are the window): the "
    "over-estimate at the first state and its part in the first steps, the mean residual "
    "and its mean magnitude over the window, what a steady residual would give, the "
    "k-velocity at the window's start and end, the flight's length, and the action gaps: "
    "max_a Q minus full braking's value at the first state, minus the k-braking twin's "
    "value on average over the first steps, and the share of those steps in which the "
    "agent k-brakes itself; the first decision flown each way: the share of flights in "
    "which braking for the first step earns more than the agent's action although valued "
    "lower, the mean of what it earns more, braking's own over-estimate at the first "
    "state, and the share in which coasting (the k thrust at zero) earns more, valued "
    "lower (0 % where the agent coasts itself) (bellman stage, flights.npz).",
    cfg,
    name="bellman-residual",
    data=bellman_table,
)
fb.show(
    ch.bellman_figure(bellman_profile, cfg.env.dt, cfg.scale_note),
    "**Our figure.** Eq 1's residual (left), the k-velocity (middle) and the action gap to "
    "k-braking (right, max_a Q minus the value of the agent's action with its k thrust at "
    "the top; 0 where it k-brakes) step by step from the first state, pooled over the "
    "agents of each length: on the free falls (solid) and on the other flights (dashed). "
    "*Preset "
    f"`{cfg.preset}`: {cfg.scale_note}.* Data: `data/{cfg.preset}/bellman/profile.npz`. "
    "Drawn by `lander.book.chapters.ch10_leaves_open.bellman_figure`.",
    name="bellman-profile",
)

# %% [markdown]
# The four alternatives are single points of a larger map: from the first state of every
# free fall, and of the first other flights of each agent, the first decision is flown with
# each of the 147 actions and then the agent, so the whole first decision can be ranked by
# what each action earns and set beside how the Q-function ranks it (Spearman's rho of
# Q(s_0, .) against the returns; 1 is a perfect order).

# %%
first_map = bellman_reading.first_map_records(cfg)
display(Markdown(bellman_reading.first_map_sentence(first_map, cfg.bellman.map_others)))
first_map_table = ch.first_map_table(first_map)
show(
    ch.first_map_display(first_map_table),
    "The first-decision map per agent and group (free falls; the first "
    f"{cfg.bellman.map_others} other flights): flights mapped, the median rank of the "
    "agent's own first action among the 147 by what they earn (1: none earns more), the "
    "share of flights on which it is the best, what the best first action earns more "
    "(median) and the share on which it k-brakes, the share of first actions at each k "
    "thrust level that earn more than the agent's own, and the median Spearman rho of "
    "Q(s_0, .) against what the 147 earn (bellman stage, first_map.npz).",
    cfg,
    name="first-decision-map",
    data=first_map_table,
)
fb.show(
    ch.first_map_figure(first_map, cfg.scale_note),
    "**Our figure.** The first decision flown with each of the 147 actions: the cumulative "
    "share of flights by the rank of the agent's own first action by what it earns (left; "
    "1 is the best), and the mean share of the first actions at each k thrust level that "
    "earn more than the agent's own (right), on the free falls (solid, full colour) and "
    "the other flights (dashed, pale) of each length. *Preset "
    f"`{cfg.preset}`: {cfg.scale_note}.* Data: `data/{cfg.preset}/bellman/first_map.npz`. "
    "Drawn by `lander.book.chapters.ch10_leaves_open.first_map_figure`.",
    name="first-decision-map-figure",
)

# %% [markdown]
# ## The variants
#
# Each variant changes one silent choice (`lander.choices.VARIANTS`) and is pretrained with
# the seeds of this preset's own first seeds, so its seed *s* meets the same episodes and,
# until the policies part, the same exploration draws as baseline seed *s*. Each agent then
# flies the evaluate stage's first episodes greedily with fixed weights, as chapter 9 flies
# the baseline. **The rule**: a variant *moves* a measure when every one of its seeds lies
# outside the baseline seeds' range on the same side (for the free-fall rate, its whole
# 95 % interval); otherwise it moves nothing measurable at this number of seeds. A variant
# whose free-fall rate lies below every baseline seed of its length runs again at 10,000
# episodes; QLearn's defaults together (`qlearn_defaults`) run at 10,000 whatever their
# 2,500-episode result, as the authors' code at the paper's length.
#
# Two seeds can only show a change larger than the baseline seeds' spread: for a seed to
# count, its whole 95 % interval on 1,000 flights must clear the baseline range, so each
# verdict that leaves the free fall unmoved says how large a change its seeds could have
# shown (`lander.analysis.sensitivity_stats.smallest_shown_change`; a lower bound, since the
# variant's own seeds scatter too). "Nothing measurable" reads as "nothing larger than
# that". Where one seed's interval lies outside the baseline range and the other's does
# not (or lies on its other side), the verdict says the seeds disagree: two seeds then
# cannot tell whether the choice moves the free fall.

# %%
if ch.has_variant_curves(lengths):
    fb.show(
        ch.curves_figure(lengths, cfg.scale_note),
        "**Our figure.** Pretraining of every variant seed beside the baseline seeds of the same "
        "length: mean reward and the share of free falls per 100 training episodes (exploration "
        "included); dashed, a seed still training, from its last checkpoint. *Preset "
        f"`{cfg.preset}`: {cfg.scale_note}.* Data: `data/*/sensitivity/curves.npz`. Drawn by "
        "`lander.book.chapters.ch10_leaves_open.curves_figure`.",
        name="variant-curves",
    )
agents = ch.all_agents(lengths)
verdicts = sensitivity_findings.all_verdicts(lengths)
if len(verdicts):
    show(
        ch.variants_by_variant(agents, verdicts),
        "Every variant of both lengths on the same evaluation episodes, its seeds side by "
        "side: free falls of 1,000, the bulk's median fuel and touchdown k-velocity, its "
        "verdict by the rule above against its own length's baseline seeds (with the "
        "smallest change in free falls that its seeds could show), and whether it reruns "
        "at 10,000 episodes (sensitivity stage, agents.npz).",
        cfg,
        name="variant-verdicts",
        details=(
            ch.variants_display(agents),
            "every agent with its last-100 pretraining reward, free falls with their 95 % "
            "Wilson intervals overall and in chapter 9's failure region, and the bulk's "
            "medians, the paper's last",
            "variants",
        ),
    )
    fb.show(
        ch.variants_figure(agents, cfg.scale_note),
        "**Our figure.** Free-fall rate of each agent with its 95 % interval; the bands are "
        "each length's baseline seeds' range, the dashed line the paper's bound. *Preset "
        f"`{cfg.preset}`: {cfg.scale_note}.* Data: `data/*/sensitivity/agents.npz`. Drawn by "
        "`lander.book.chapters.ch10_leaves_open.variants_figure`.",
        name="variants-freefall",
    )
else:
    display(Markdown("No variant has finished its pretraining yet."))

# %% [markdown]
# ### What each agent's free falls are
#
# The count above takes every episode that ends faster than the threshold below, and that
# holds two failures: chapter 9's free fall, tens of metres per second down after a short
# flight on little fuel, and a hard landing, just over the threshold after a descent of
# normal length and fuel. Their touchdown velocities, lengths and fuel tell which one each
# agent makes, so that a variant's verdict on the count is read with it.

# %%
show(
    ch.failure_profile_display(lengths, cfg.gap.freefall_k_velocity),
    "The free falls of every agent: the 10 %, 50 % and 90 % points of their touchdown "
    f"k-velocity (below {cfg.gap.freefall_k_velocity:g} m/s), and their median length "
    f"({cfg.env.dt:g} s control steps) and fuel "
    "(`lander.analysis.sensitivity_stats.failure_profile`; "
    "sensitivity stage, each seed's flights.npz).",
    cfg,
    name="failure-profile",
)

# %% [markdown]
# ### The paper's protocol under a variant that qualified
#
# A variant that qualifies is pretrained again at the paper's length (2 seeds x 10,000
# episodes, in the long preset's sensitivity stage) and then flies the paper's whole
# protocol with those two seeds as its pretrained agents: the selection of the best agent
# and A seed (chapter 4), the Pareto front (chapter 5), offline updating and the
# evaluation of section 4.3 (chapter 6). The `protocol` stage (`lander.pipeline.protocol`)
# runs the pipeline's own stages under the variant's settings, reusing its demonstrations
# and trained seeds, so that its Table 5 can be set beside the paper's.

# %%
display(Markdown(sensitivity_findings.protocol_text(lengths)))
protocol_rows = ch.protocol_table5(lengths)
if len(protocol_rows):
    show(
        protocol_rows,
        "Table 5 under each variant that flew the paper's protocol: its pretrained, "
        "offline- and online-updated agents on the evaluate stage's episodes, ours / the "
        "paper's, median and SD; the verdict grades the median by the interval rule "
        "(protocol stage, evaluate.npz).",
        cfg,
        name="protocol-table-5",
    )

# %% [markdown]
# ### The per-sample stand-in against a per-sample loop
#
# The 2019 cartpole agent took one optimiser step per sampled experience (plain gradient
# descent, until c449fca); the authors' lander-era QLearn takes one per minibatch, as
# ours, so no version of their code ran the loop measured here: one RMSProp step per
# sample, 200 per environment step. The `per_sample_standin` and `authors_code` variants,
# a silent choice, replace that loop by the stand-in of `lander.learn.per_sample`: the
# loop's steps summed at fixed weights, each sample's mean square replaced by the
# minibatch's mean, taken in chunks. How closely it follows the loop is measured here, on
# this preset's own data (random-action transitions standing in for the agent's replay,
# with demonstrations), at the first seed's initial and pretrained weights: the cosine of
# each stand-in's weight change with the loop's, and the ratio of their lengths (1 is the
# loop's). The first stand-in tried, one step of 200 x lr on the minibatch mean, is
# measured beside it; it was replaced before it finished.

# %%
fidelity = stand_in_stage.load_fidelity(cfg)
show(
    ch.fidelity_display(fidelity),
    "Stand-ins of 200 per-sample RMSProp steps against the loop itself, per "
    "network and loop order: median (range) over minibatches "
    "(`lander.pipeline.stand_in_stage.stand_in_fidelity_rows`).",
    cfg,
    name="stand-in-fidelity",
    data=fidelity,
)

# %% [markdown]
# ### What the variants do to the over-estimation
#
# The objective test finds every free fall over-estimated at its first state: the agent's
# max_a Q lies above the discounted return it then earns. Double-DQN targets, the remedy, are
# aimed at one source of such a bias, eq 1's max over the target network's own noisy
# estimates. The same numbers, per variant seed, say whether a variant removes it, by the
# variants' rule (every seed outside the baseline seeds' range on one side).

# %%
over = sensitivity_findings.over_estimation_table(obj, variant_records.pending_by_length(lengths))
if len(over):
    show(
        over,
        "Over-estimation of each variant seed's free falls at their first state: the mean of "
        "max_a Q minus the discounted return the agent then earns (the objective test, all "
        "its free falls), against the baseline seeds of the same length "
        "(`lander.book.report.sensitivity_findings.over_estimation_table`).",
        cfg,
        name="over-estimation",
    )
    display(Markdown(sensitivity_findings.remedy_sentences(over, verdicts)))
else:
    display(Markdown("No variant's free falls have been tested yet."))

# %% [markdown]
# ### How each variant ranks its first decision
#
# The first-decision map above, drawn for every agent of the sensitivity stage on its first
# free falls and first other flights (`sensitivity.map_free_falls`, `sensitivity.map_others`):
# where the agent's own first action ranks among the 147 by what they earn, how many of the
# k-braking first actions earn more, and how well Q(s_0, .) orders the 147. Each measure is
# judged by the variants' rule against the baseline seeds mapped the same way.

# %%
decisions = first_decision.first_decision_table(lengths)
if len(decisions):
    display(Markdown(first_decision.first_decision_sentence(decisions, verdicts)))
    show(
        decisions,
        "The first decision of each variant's free falls, its seeds side by side: free falls "
        "mapped, the median rank of the agent's own first action among the 147 by what they "
        "earn (1: none earns more), the mean share of the 13 kN (k-braking) first actions "
        "that earn more than it, the median Spearman rho of Q(s_0, .) against what the 147 "
        "earn, and the verdict by the variants' rule against the range of the baseline seeds "
        "(each length's first row; sensitivity stage, first_map_summary.npz).",
        cfg,
        name="variant-first-decision",
    )
else:
    display(Markdown("No variant's first decision has been mapped yet."))

# %% [markdown]
# ### Table 5's columns, agent by agent
#
# Table 5 gives the pretrained agent's median and SD over all its evaluation episodes. The
# same statistics of every agent's flights above, with the SD again without its free falls:
# a free fall ends tens of metres per second down and hundreds of metres off target, so a
# few per cent of them set the SDs.

# %%
threshold = cfg.gap.freefall_k_velocity
show(
    ch.table5_display(lengths, threshold),
    "Table 5's pretrained columns for every agent on the sensitivity stage's evaluation "
    "episodes: median / SD, and in brackets the SD without the agent's free falls "
    f"(k-velocity below {threshold:g} m/s; `lander.analysis.sensitivity_stats.table5_columns`).",
    cfg,
    name="table5-per-agent",
)
display(Markdown(ch.sd_share_sentence(lengths)))

# %% [markdown]
# ## The best of 32
#
# The paper pretrains 32 agents and keeps the best. Could that selection alone explain a
# free-fall rate of at most 1 in 500? From our seeds' free-fall counts: drawing 32 seeds
# from ours (which can never beat our best seed), and drawing 32 seeds from a logit-normal
# spread of per-seed rates fitted to ours, each measured on as many episodes as ours, then
# keeping the best *by its free-fall rate itself*, the most any selection could achieve.
# The last rows draw from every agent of a length, the variants' seeds with the baseline's,
# as if the authors' silent choices were themselves drawn from ours: selection over seeds
# and choices together.

# %%
bound = 1 / 500
best = sensitivity_findings.best_of_32_table(lengths, cfg, bound)
if len(best):
    show(
        best,
        "What keeping the best of 32 seeds by free-fall rate would give, from our seeds "
        "(`lander.analysis.sensitivity_stats.best_of_n`, 20,000 draws).",
        cfg,
        name="best-of-32",
    )
