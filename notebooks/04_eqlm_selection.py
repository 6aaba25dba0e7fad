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
# # 4. EQLM initialisation and the choice of agent
#
# The second part of the method (paper section 2.3) prepares the pretrained network for
# Extreme Q-Learning Machine (EQLM) updates: it freezes the hidden layers and computes,
# offline, the matrix $A^\dagger$ that the online updates of
# {doc}`chapter 6 <06_offline_online>` carry along. Because
# both pretraining and this initialisation are random, the paper tries several of each and
# keeps the best; this chapter reproduces that selection and Table 3.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from lander import paper
from lander.book.build import chapter_setup
from lander.book.chapters import ch04_eqlm_selection as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show, show_beside
from lander.book.report import report
from lander.pipeline.stages import (
    SELECTION_RULE,
    diverged_note,
    load_records,
    load_selection,
    stage_path,
)

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("select",), caption=ch.caption
)
rng = np.random.default_rng(0)

# %% [markdown]
# ## From a pretrained network to $A^\dagger$
#
# The output of the $i$-th hidden layer for a (scaled) state $s$ is a composition of the
# layers before it (eq 3),
#
# $$ y_i = (f_i \circ f_{i-1} \circ \dots \circ f_1)(s). $$
#
# For an initial minibatch of $k_0$ states, the final hidden layer's outputs form the rows of
# $\mathbf{H}$ and their eq 1 targets the rows of $\mathbf{T}$ (eqs 4-5),
#
# $$
# \mathbf{H} = \begin{bmatrix} \mathbf{y}|_{s = s_1}^T \\ \vdots \\
#   \mathbf{y}|_{s = s_{k_0}}^T \end{bmatrix}_{k_0 \times \tilde N}, \qquad
# \mathbf{T} = \begin{bmatrix} \mathbf{t}|_{s = s_1}^T \\ \vdots \\
#   \mathbf{t}|_{s = s_{k_0}}^T \end{bmatrix}_{k_0 \times m},
# $$
#
# with $\tilde N = 300$ hidden units and $m = 147$ actions. Output weights $\beta$ that fit
# the targets exactly satisfy $\mathbf{H}\beta = \mathbf{T}$ (eq 6). EQLM started from random
# weights would initialise with a regularised least-squares solution (eqs 7-8),
#
# $$
# A^\dagger_{t=0} = \left[\frac{I}{\tilde\gamma} + \mathbf{H}^T\mathbf{H}\right]^\dagger,
# \qquad \beta_{t=0} = A^\dagger_{t=0}\,\mathbf{H}^T\mathbf{T},
# $$
#
# but after pretraining the output weights $\beta_{t=0}$ are already good, so the paper
# keeps them and solves eq 8 for the matrix instead (eq 9):
#
# $$ A^\dagger_{t=0} = \beta_{t=0}\,[\mathbf{H}^T\mathbf{T}]^\dagger. $$
#
# The minibatch is $k_0 = 2000$ experiences, 1000 from the demonstrations and 1000 from the
# random-action memory, and the targets use $\gamma = 0.9$ (section 3.2). Which 2000 are
# drawn is the random part, the *A seed*. The code is
# `lander.learn.eqlm.agent.EQLMAgent.initialise`.

# %%
fb.show(
    ch.schematic_initialisation(),
    cap(
        "Figure 2",
        "Initialising the matrix for EQLM updates, redrawn from section 2.3: the frozen "
        "hidden layers map the initial minibatch to $H$, its targets form $T$, and eq 9 "
        "gives $A^\\dagger$ from the pretrained output weights.",
        artifact="none (method schematic)",
        function="schematic_initialisation",
    ),
    name=None,
)

# %% [markdown]
# ### What kind of matrix equation 9 gives
#
# In recursive least squares, $A^\dagger$ is the inverse of the regularised information
# matrix of eq 7: symmetric, positive definite and of full rank $\tilde N = 300$. Equation 9
# instead multiplies the $300 \times 147$ output weights by the $147 \times 300$
# pseudo-inverse of $\mathbf{H}^T\mathbf{T}$, so its rank is at most $m = 147$, and nothing
# makes it symmetric. With every singular value kept it reproduces $\beta_0$ exactly
# ($A^\dagger \mathbf{H}^T\mathbf{T} = \beta_0$, tested in `tests/test_eqlm_algebra.py`),
# but the updates of eqs 12-14 then multiply by a matrix that is not an inverse covariance.
#
# **The pseudo-inverse's cut-off (a documented choice).** The paper does not say how
# $[\mathbf{H}^T\mathbf{T}]^\dagger$ is computed. Its implementation is TensorFlow in
# float32 (section 3.3), and `tf.linalg.pinv` drops the singular values below
# $10 \max(300, 147)\,\epsilon_{32} = 10 \cdot 300 \cdot 2^{-23} \approx 3.6 \times 10^{-4}$
# times the largest. $\mathbf{H}^T\mathbf{T}$ has a condition number of millions, so
# that cut-off keeps only a handful of its 147 singular values, and $A^\dagger$ is small;
# numpy's rank cut-off ($300\,\epsilon_{64}$) keeps all of them. This book uses
# TensorFlow's (`eqlm.pinv_rcond`; numpy's stays reachable with
# `--set eqlm.pinv_rcond=6.66e-14`), and {doc}`chapter 7 <07_init_study>` flies both. The table
# shows the matrix of the
# selected agent and A seed, computed now from the shipped network and memories
# (`lander.book.chapters.ch04_eqlm_selection.eq9_matrix_table`);
# {doc}`chapter 6 <06_offline_online>` shows what the updates do with it.

# %%
show(
    ch.eq9_matrix_table(cfg),
    "Equation 9's matrix for the selected agent and A seed, recomputed from the shipped "
    "network and memories (lander.book.chapters.ch04_eqlm_selection.eq9_matrix_table).",
    cfg,
    name="eq9-matrix",
)

# %%
show(
    pd.DataFrame(
        {
            "paper": [2000, 1000, 1000, 0.9],
            "ours": [
                cfg.eqlm.k0_demo + cfg.eqlm.k0_random,
                cfg.eqlm.k0_demo,
                cfg.eqlm.k0_random,
                cfg.eqlm.gamma,
            ],
        },
        index=[
            "k_0 (initialisation batch)",
            "of which demonstrations",
            "of which random actions",
            "γ (EQLM discount factor)",
        ],
    ).assign(difference=lambda t: t["ours"] - t["paper"]),
    "The initialisation batch and discount of section 3.2 beside this preset's eqlm section.",
    cfg,
    name="initialisation-batch",
)

# %% [markdown]
# ## The selection
#
# Every pretrained agent is initialised with several A seeds (the paper: 32 agents x 5
# seeds) and each (agent, seed) pair runs a fixed number of episodes with online EQLM
# updates (the paper: 500). The paper keeps "the best" without saying how it scored them. We
# score them by one number per run, written down before any run was made:

# %%
display(Markdown(f"> {SELECTION_RULE}"))
sel = load_selection(cfg)
sc = cfg.select
show(
    pd.DataFrame(
        {
            "paper": [32, 5, 32, 500],
            "ours": [len(cfg.dqn.seeds), sc.init_seeds, sc.best_agent_seeds, sc.episodes],
        },
        index=[
            "pretrained agents",
            "A seeds per agent",
            "A seeds for the best agent",
            "EQLM episodes per run",
        ],
    ).assign(difference=lambda t: t["ours"] - t["paper"]),
    "The size of the selection, the paper's (section 3.2) beside this preset's.",
    cfg,
    name="selection-size",
)

# %% [markdown]
# Run scores (lower is better), one row per A seed, one column per pretrained agent, and
# the agent score, the median over its first A seeds:

# %%
scores = pd.DataFrame(sel["run_scores"]).pivot(
    index="agent_seed", columns="init_seed", values="score"
)
scores["agent score"] = pd.Series({int(k): v for k, v in sel["agent_scores"].items()})
by_seed = scores.T
by_seed.columns = [f"agent {a}" for a in by_seed.columns]
by_seed.index.name = "A seed"
show(
    by_seed,
    "Run scores (lower is better): one row per A seed, one column per pretrained agent, and "
    "each agent's score, the median over its first A seeds, in the last row (select stage, "
    "selection.json; only the best agent ran every A seed).",
    cfg,
    name="run-scores",
)
display(
    Markdown(
        f"Best pretrained agent: **seed {sel['best_agent']}**; best A seed: "
        f"**{sel['best_init_seed']}** of its {sc.best_agent_seeds}."
    )
)

# %% [markdown]
# ## Table 3: the best agent's A seeds
#
# Table 3 gives, for the best pretrained agent, the median and standard deviation of the
# terminal state and fuel over the 500 episodes of each of its first five A seeds, and of
# its best A seed out of 32. Ours are beside the paper's. The paper's seed numbers are
# labels, not the same random draws as ours, so row by row only the *spread* across seeds is
# comparable. The "verdict" says whether the paper's median lies in the 95 % bootstrap
# interval of ours; "differs" at a reduced scale is expected. The last row is selected on
# the very episodes it is reported on, so it is optimistic in both tables.

# %%
episodes = load_records(cfg, "select")
display(Markdown(diverged_note(episodes)))
best = episodes[episodes["agent_seed"] == sel["best_agent"]]
groups = {f"Pretrained - seed {i + 1}": best[best["init_seed"] == i] for i in range(sc.init_seeds)}
groups["Best A seed"] = best[best["init_seed"] == sel["best_init_seed"]]


show_beside(
    report.beside_paper(groups, paper.table3(), cfg, rng, ("row",)),
    "Table 3: terminal state and fuel of the best pretrained agent's first A seeds and of "
    "its best A seed, ours / the paper's, median and SD over each row's episodes (select "
    "stage, episodes.npz); the verdict grades the median by the interval rule.",
    cfg,
    name="table-3",
)
display(Markdown(f"Episodes per row: {', '.join(str(len(g)) for g in groups.values())}."))

# %% [markdown]
# The paper reads Table 3 as showing that the A seed matters: its seed 3 crashes often
# (k-velocity SD 6.96 m/s) while seed 4 does not (0.61 m/s), with broadly the same median
# fuel for all seeds. Our spread across A seeds, for the agent and seeds above, is what to
# compare with that.

# %%
caption_data = fb.artifact_label(stage_path(cfg, "select") / "episodes.npz")
display(Markdown(f"Data of this chapter: `{caption_data}` and `selection.json` beside it."))
