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
# # 11. Reproduction report
#
# This chapter sets every quantitative result of the paper beside ours: the cells of
# Tables 3, 4 and 5, the pretraining reward of Section 4.1, the Pareto search of Section 4.2,
# the statements about Figure 7, the update times of Figure 11 and the sample trajectory of
# Section 4.3. Each row gets a verdict by one stated rule, and every verdict says the scale
# it was reached at. All numbers below are computed from the stage artifacts when this page is
# built; none is typed in by hand.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (papermill needs the parameters cell before the imports)
from IPython.display import Markdown, display

from lander import paper
from lander.book.build import report_setup
from lander.book.kit.layout import show, show_report
from lander.book.report import claims, lengths, report, sensitivity_findings, verdicts

cfg = report_setup(preset, recompute, namespace=globals())

# %% [markdown]
# ## Summary
#
# The findings first, generated from chapters 9 and 10's records; then one row per item of
# the paper, counting its claims by verdict; the rule and every claim follow below.

# %%
display(Markdown(sensitivity_findings.headline_markdown(sensitivity_findings.findings(cfg))))
rep = claims.build_report(cfg, rng_seed=0)
display(Markdown(report.summary_sentence(rep, cfg)))
show(
    report.verdict_grid(rep),
    "Claims per paper item and verdict (`lander.book.report.claims.build_report`); below paper "
    "scale every graded verdict is at reduced scale.",
    cfg,
    name="claims-per-item",
)

# %% [markdown]
# ## At both training lengths
#
# The same claims graded at the other preset's pretraining length (`compare_with` in the
# config: the `book` preset trains 2,500 episodes per seed, the `long` preset the paper's
# 10,000, both with every later stage at the paper's scale): what training length buys,
# claim by claim.

# %%
both, both_text = lengths.both_lengths(cfg, rep)
display(Markdown(both_text))
if both is not None:
    show(
        both.drop(columns=["key"]),
        "Every claim's verdict at both training lengths, and where the outcome changes "
        "(`lander.book.report.lengths.verdicts_at_both_lengths`).",
        cfg,
        name="report-both-lengths",
    )

# %% [markdown]
# ## The verdict rule
#
# The rule is fixed in `lander.book.report.verdicts.VERDICT_RULE` before any number is looked
# at, and is printed here from the code:

# %%
display(Markdown(verdicts.VERDICT_RULE))
display(
    Markdown(
        f"**Table 3 rows** are mapped {verdicts.TABLE3_MAPPING}.\n\n"
        f"**Table 4 rows** are mapped {verdicts.TABLE4_MAPPING}."
    )
)

# %% [markdown]
# ## The report, item by item
#
# One block per item of the paper (a table, a figure or a section), each with its count of
# verdicts; open one to read its claims together. In each, *ours / paper* is in the unit
# given after it (SI), and the details block gives every field of each claim: its key, the
# difference (ours minus the paper's), our 95 % bootstrap interval where one applies, the
# number of episodes (or timed updates) behind our value, the rule, and the scale it was
# graded at.

# %%
show_report(
    rep,
    "Every claim of the paper, ours beside it, with the verdict of the stated rule "
    "(`lander.book.report.claims.build_report`).",
    cfg,
    name="report",
    group_of=report.claim_group,
)
display(Markdown(f"All rows graded at: *{rep['graded_at'].iloc[0]}*"))

# %% [markdown]
# ## Across seeds: how much does the seed picking matter?
#
# The paper reports only the best of its seeded runs (Section 4: "for brevity we only show
# results of the best performing run"), and its conclusion asks for an assessment that does
# not depend on picking seeds. The table below gives, for each terminal metric of the select
# stage, the median and the interquartile mean (IQM, the mean of the middle 50 %) over three
# scopes, each with a stratified-bootstrap 95 % interval (strata = runs):
#
# * *all runs*: every pretrained agent with its first A-dagger seeds (equal weight per
#   agent);
# * *best agent*: the best pretrained agent with all of its A-dagger seeds;
# * *selected run*: the single selected run, as in the paper's Table 3 "Best A seed" row.
#
# *Lowest run* and *highest run* (in the details) are the lowest and highest per-run
# values, and the *selection gap* is the selected run minus all runs: how far picking the
# best seed moves the number. The last two rows do the same for the mean reward of the last
# 100 pretraining episodes across pretraining seeds.

# %%
seeds = report.across_seeds(cfg, rng_seed=0)
show(
    report.across_seeds_for_reading(seeds),
    "Terminal metrics over three scopes of seeds, with stratified-bootstrap 95 % intervals "
    "(`lander.book.report.report.across_seeds`).",
    cfg,
    name="across-seeds",
    columns=report.ACROSS_SEEDS_SHOWN,
)
display(Markdown(report.selection_gap_markdown(seeds)))

# %% [markdown]
# ## What this run supports and what it does not
#
# Generated from the report table above: for each table, figure or section, how many claims
# agree with the paper, how many differ, and which.

# %%
display(Markdown(report.supports_markdown(rep, cfg)))

# %% [markdown]
# ## What the paper leaves open
#
# Why the largest difference, the free fall, arises, from chapter 10's objective test and
# pretraining variants (beyond the paper; not graded here).

# %%
found = sensitivity_findings.findings(cfg)
display(Markdown(sensitivity_findings.findings_markdown(found, cfg.dqn.gamma)))
show(
    sensitivity_findings.findings_table(found),
    "What each variant moved, one row per variant and length after its baseline seeds: free "
    "falls per seed of the same evaluation flights, the verdict on the free falls and the "
    "bulk, the over-estimate of its free falls at their first state, and its own first "
    "action's rank among the 147 by what they earn (chapter 10's rule against the same "
    "length's baseline seeds; `lander.book.report.sensitivity_findings.findings_table`).",
    cfg,
    name="variant-findings",
)

# %% [markdown]
# ## The paper's own inconsistencies
#
# Some published numbers disagree with each other or with the paper's own definitions. They
# are listed in `lander.paper.KNOWN_ISSUES` so that a difference caused by them is not blamed
# on the replication:

# %%
display(Markdown("\n".join(f"{i}. {issue}" for i, issue in enumerate(paper.KNOWN_ISSUES, 1))))
