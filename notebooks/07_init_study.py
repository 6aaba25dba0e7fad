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
# # 7. What equation 9 does (beyond the paper)
#
# *This chapter is the replication's own; the paper has no counterpart.* The paper's
# Table 3 says the A seed matters a great deal and its Table 5 shows an offline-updated
# agent that stays close to the pretrained one. Taken literally, equation 9 makes offline
# updates carry the agent far from the pretrained one; what keeps them close in the authors'
# implementation is a detail the paper never mentions: TensorFlow's pseudo-inverse drops
# small singular values. Here we
# derive what the updates of equations 12-14 do with equation 9's matrix, and fly every
# reasonable initialisation of $A^\dagger$ on the same episodes, so that a reader who wants
# to use EQLM on their own network knows which $A^\dagger$ is safe, and why.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

from IPython.display import Markdown, display

from lander import artifacts
from lander.book.build import chapter_setup
from lander.book.chapters import ch07_init_study as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show
from lander.pipeline.stages import load_records, stage_path
from lander.pipeline.study import STUDY_LABELS, STUDY_VARIANTS

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("init-study", "closed-form"), caption=ch.caption
)
study_dir = stage_path(cfg, "init-study")
study = artifacts.load_json(study_dir / "study.json")
data_file = fb.artifact_label(study_dir / "episodes.npz")

# %% [markdown]
# ## The closed form of the updates
#
# Write the thin SVD $\mathbf{H}^T\mathbf{T} = U S V^T$, keeping the $r$ singular values
# above the pseudo-inverse's cut-off. Equation 9 is then $A_0 = L R^T$ with
# $L = \beta_0 V_r S_r^{-1}$ and $R = U_r$, both $300 \times r$. Suppose that after some
# updates $A_t = L M_t^{-1} R^T$ with $M_t = I_r + R^T C_t L$, where $C_t$ is the sum of
# $\mathbf{H}_{IC}^T \mathbf{H}_{IC}$ over the updates so far ($M_0 = I_r$). For the next
# minibatch $\mathbf{H}$ put $P = \mathbf{H} L$ and $Q = \mathbf{H} R$; then
# $A_t \mathbf{H}^T = L M_t^{-1} Q^T$, $\mathbf{H} A_t = P M_t^{-1} R^T$, and equation 14 gives
#
# $$
# \begin{aligned}
# A_{t+1} &= L \left[M_t^{-1} - M_t^{-1} Q^T \left(I + P M_t^{-1} Q^T\right)^{-1} P M_t^{-1}
#   \right] R^T \\
#   &= L \left(M_t + Q^T P\right)^{-1} R^T ,
# \end{aligned}
# $$
#
# by the Woodbury identity, and $M_t + Q^T P = I_r + R^T (C_t + \mathbf{H}^T\mathbf{H}) L$.
# So, by induction,
#
# $$ A_t = L \left(I_r + R^T C_t L\right)^{-1} R^T . $$
#
# Three consequences. $A$ never gains rank: it stays at $r$. Every change of $\beta$
# ($\beta_{t+1} - \beta_t = A_{t+1} \mathbf{H}^T(\mathbf{T} - \mathbf{H}\beta_t)$) lies in
# the column space of $L$, inside that of $\beta_0$: the other directions are never updated.
# And for the symmetric positive semi-definite $A$ of recursive least squares the bracket
# only grows, so $A$ only shrinks; here $R^T C_t L$ is not symmetric and its symmetric part
# is indefinite, so the bracket can approach a singular matrix, and $A$ and $\beta$ can grow
# without bound along directions the memories barely excite. The fewer singular values
# kept, the smaller $L$ and the less room for that growth.
#
# The recursion and the closed form agree on the shipped agent (100 updates on its own
# memory minibatches; `lander.pipeline.study.closed_form_check`, and
# `tests/test_eqlm_algebra.py` checks the same on random matrices):

# %%
check = ch.closed_form_table(cfg)
show(
    check,
    "Equations 12-14 beside the closed form on the selected agent, from equation 9's "
    "matrix with the TensorFlow float32 and the numpy cut-offs (lander.pipeline."
    "study.closed_form_check).",
    cfg,
    name="closed-form-check",
)

# %% [markdown]
# ## How many singular values each cut-off keeps
#
# The pseudo-inverse drops the singular values of $\mathbf{H}^T\mathbf{T}$ below a cut-off
# relative to the largest: TensorFlow's default is $10 \max(M, N)\,\epsilon$ of the dtype
# (float32 in the authors' implementation), numpy's rank rule $\max(M, N)\,\epsilon_{64}$.

# %%
sv = artifacts.load_npz(study_dir / "singular_values.npz")["H_T_T"]
cutoffs = {
    STUDY_LABELS[v]: spec[1]
    for v, spec in STUDY_VARIANTS.items()
    if spec is not None and spec[0] == "eq9"
}
fb.show(
    ch.singular_values_cutoffs(sv, cutoffs, scale_note=cfg.scale_note),
    cap(
        "Study figure 1",
        "Singular values of $H^T T$ for the selected agent's initialisation batch "
        f"($k_0 = {cfg.eqlm.k0_demo + cfg.eqlm.k0_random}$, A seed "
        f"{study['selected']['init_seed']}), with each pseudo-inverse cut-off and how many "
        "values it keeps.",
        artifact=fb.artifact_label(study_dir / "singular_values.npz"),
        function="singular_values_cutoffs",
    ),
    name="study-figure-1",
)

# %% [markdown]
# ## Every initialisation on the same episodes
#
# The selected agent, A seed and pair fly each variant twice: offline, with updates
# carried across the offline stage's first episodes, and online, each episode restarting
# from the variant's initial $\beta_0$ and $A^\dagger$, on the evaluate stage's first
# episodes. Equation 7's variant is $A^\dagger = [I/\tilde\gamma + \mathbf{H}^T\mathbf{H}]^{-1}$
# (symmetric positive definite, $\tilde\gamma$ = `eqlm.gamma_reg`) with the pretrained
# $\beta_0$ kept, that is recursive least squares continued from the pretrained weights.
# Terminal statistics are median ± SD over the episodes that did not diverge (as in Table 5).

# %%
study_table = ch.init_study_table(cfg)
terminal = ["reward", "ij-position (m)", "ij-velocity (m/s)", "k-velocity (m/s)"]
show(
    study_table[[*terminal, "fuel (kg)", "landed", "diverged"]],
    "Study table 1: every initialisation of A on the same episodes, median ± SD of the "
    f"terminal state over the episodes that did not diverge; offline "
    f"{cfg.study.offline_episodes} episodes (carried), online {cfg.study.online_episodes} "
    f"episodes per variant (init-study stage, {data_file}; "
    "lander.book.chapters.ch07_init_study.init_study_table).",
    cfg,
    name="study-table-1",
    data=ch.init_study_table(cfg, numbers=True),
)
norms = ["rank of A", "||A||_F start", "||A||_F max", "||beta||_F start", "||beta||_F max"]
ranks = study_table.xs("offline", level="protocol")["rank of A"]
same = [v for v in ("eq9_tf64", "eq9_numpy") if ranks[v] == ranks["eq9_numpy"]]
display(
    Markdown(
        f"The TensorFlow float32 cut-off keeps **{ranks['eq9_tf32']}** of the 147 singular "
        f"values, the float64 one **{ranks['eq9_tf64']}** and numpy's **{ranks['eq9_numpy']}**"
        + (
            ": here the float64 cut-off is no cut-off at all, and its rows equal numpy's."
            if len(same) == 2
            else "."
        )
    )
)
show(
    study_table.xs("offline", level="protocol")[norms],
    "Study table 2: the rank of each variant's A and the Frobenius norms of A and beta at "
    "the start and at their largest over the offline run (init-study stage).",
    cfg,
    name="study-table-2",
)
show(
    ch.variants_table(),
    "The variants of the study (lander.pipeline.study.STUDY_VARIANTS).",
    cfg,
    name="variants",
)

# %%
offline_runs = load_records(cfg, "init-study", include_diverged=True)
offline_runs = offline_runs[
    (offline_runs["protocol"] == "offline") & (offline_runs["variant"] != "fixed")
]
fb.show(
    ch.norm_growth(offline_runs, scale_note=cfg.scale_note, labels=STUDY_LABELS),
    cap(
        "Study figure 2",
        "Largest $||\\beta||_F$ and $||A||_F$ within each offline episode of every updating "
        "variant, against the cumulative number of updates. Variants with the same A draw "
        "identical lines, the later one on top.",
        artifact=data_file,
        function="norm_growth",
    ),
    name="study-figure-2",
)

# %% [markdown]
# ## Does the A seed matter?
#
# Table 3 of the paper reports a strong effect of the A seed. The spread of the selection
# score ({doc}`chapter 4's <04_eqlm_selection>` rule) over the best agent's first A seeds, per
# variant, each seed over
# the select stage's first episodes (for the variant the select stage itself ran, read from
# its records):

# %%
show(
    ch.a_seed_table(cfg),
    f"Study table 3: the selection score over {cfg.study.a_seeds} A seeds x "
    f"{cfg.study.seed_episodes} online episodes per variant (init-study stage and the "
    f"select stage's records). Score rule: {study['score_rule']}.",
    cfg,
    name="study-table-3",
)

# %% [markdown]
# ## Which $A^\dagger$ to use

# %%
rec = ch.study_recommendation(cfg)
show(
    ch.recommendation_table(rec),
    "Median selection score of each variant's offline and online runs and its diverged "
    "episodes (lander.book.chapters.ch07_init_study.study_recommendation).",
    cfg,
    name="study-scores",
)
pick = rec["pick"]
verdict = (
    f"By the rule ({rec['rule']}), this run recommends **`{pick}`**: {STUDY_LABELS[pick]}."
    if pick
    else f"By the rule ({rec['rule']}), no updating variant qualifies in this run."
)
if pick and not rec["beats_fixed"]:
    verdict += (
        " But no offline-updated variant scores better than keeping the pretrained weights "
        "fixed over the same episodes: in this run, offline updating itself costs accuracy."
    )
display(Markdown(verdict + f" *Preset `{cfg.preset}`: {cfg.scale_note}.*"))
