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
# # 5. Choosing the update hyperparameters by Pareto front
#
# An online EQLM update has two hyperparameters: the minibatch size $k$ and the number of
# environment steps per update $n_{step}$. Each update uses the agent's last $n_{step}$
# experiences plus $(k - n_{step})/2$ from each of the demonstration and random-action
# memories. A larger $k$ costs time onboard; a smaller $n_{step}$ updates more often. The
# paper (sections 3.2 and 4.2) runs every pair of a grid from the best agent and A seed of
# {doc}`chapter 4 <04_eqlm_selection>` and picks the pair that is most often *Pareto-optimal*.
# This chapter reproduces
# that choice and Table 4.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from lander import paper
from lander.analysis.metrics import terminal_summary
from lander.book.build import chapter_setup
from lander.book.chapters import ch05_pareto as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import metric_labels, show, show_beside
from lander.book.report import report
from lander.pipeline.stages import (
    diverged_note,
    load_pareto,
    load_records,
    pareto_pairs,
    stage_path,
)

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("pareto",), caption=ch.caption
)
rng = np.random.default_rng(0)

# %% [markdown]
# ## The grid
#
# $n_{step} \in \{2, 4, 8, 16, 32, 64, 128\}$ and $k \in \{40, 80, 120, 160, 200\}$,
# excluding pairs with $n_{step} > k$: 31 pairs, 200 episodes each. Each episode starts
# from the best agent's output weights and $A^\dagger$ and updates online. The pairs this
# preset ran (marked x):

# %%
grid = pd.DataFrame("", index=list(cfg.pareto.minibatch), columns=list(cfg.pareto.steps_per_update))
for k, n in pareto_pairs(cfg):
    grid.loc[k, n] = "x"
grid.index.name, grid.columns.name = "minibatch k", "steps per update n_step"
show(
    grid,
    "The (minibatch, steps per update) pairs this preset ran, marked x.",
    cfg,
    name="grid",
)

# %% [markdown]
# ## The front
#
# Each episode is a point in three objectives, all minimised: the norm of the terminal
# ij-position, the norm of the terminal ij-velocity and the absolute terminal k-velocity.
# An episode is *non-dominated* when no other episode is at least as good in all three and
# better in one. The pair that owns the most non-dominated episodes wins
# (`lander.analysis.pareto.non_dominated`, `lander.analysis.pareto.pair_frequencies`).

# %%
par = load_pareto(cfg)
episodes = load_records(cfg, "pareto")
display(Markdown(diverged_note(episodes)))
claims = {
    "episodes searched": ("sec4_2.n_pareto_candidate_episodes", par["n_episodes"]),
    "Pareto-optimal episodes": ("sec4_2.n_pareto_points", par["n_pareto_optimal"]),
    "hyperparameter pairs": ("sec4_2.n_hyperparameter_pairs", len(pareto_pairs(cfg))),
    "episodes per pair": ("sec3_2.episodes_per_pair", cfg.pareto.episodes),
}
show(
    pd.DataFrame(
        {
            "ours": [v for _, v in claims.values()],
            "paper": [paper.SCALARS[k].value for k, _ in claims.values()],
        },
        index=list(claims),
    ).assign(difference=lambda t: t["ours"] - t["paper"]),
    "The size of the Pareto search and of its front, ours (pareto.json) beside section 4.2's.",
    cfg,
    name="search-size",
)

# %% [markdown]
# How many non-dominated episodes each pair owns (pairs with none are omitted):

# %%
freq = pd.DataFrame(par["frequencies"]).set_index(["minibatch", "steps_per_update"])["count"]
freq.index.names = ["minibatch k", "steps per update n_step"]
show(
    freq.to_frame("Pareto-optimal episodes"),
    "Non-dominated episodes per pair (pairs with none omitted; pareto.json).",
    cfg,
    name="front-per-pair",
)
top = [tuple(p) for p in par["top_two"]]
paper_top = [tuple(p) for p in paper.TABLE4]
show(
    pd.DataFrame(
        {
            "ours": [str(p) for p in top]
            + [str((par["selected"]["minibatch"], par["selected"]["steps_per_update"]))],
            "count (ours)": [int(freq.get(p, 0)) for p in top] + [""],
            "paper": [str(p) for p in paper_top] + ["(80, 4)"],
            "count (paper)": [int(paper.SCALARS["sec4_2.top_pair_pareto_count"].value)] * 2 + [""],
        },
        index=["most frequent", "second most frequent", "selected"],
    ),
    "The two most frequent pairs and the selected one, ours beside Table 4's.",
    cfg,
    name="top-pairs",
)

# %%
mask = episodes["pareto_optimal"].to_numpy(dtype=bool)
selected = (par["selected"]["minibatch"], par["selected"]["steps_per_update"])
fig = ch.pareto_scatter(
    episodes, mask, freq.to_dict(), scale_note=cfg.scale_note, selected=selected
)
fb.show(
    fig,
    cap(
        "Our figure (section 4.2 has none)",
        f"Top: the three pairwise projections of the objectives for all {len(episodes)} "
        f"episodes (grey) and the {int(mask.sum())} non-dominated ones (blue; stars: the "
        f"selected pair {selected}). Bottom: non-dominated episodes per pair; * marks the "
        "paper's two most frequent pairs, (80, 4) and (160, 16), with 4 each.",
        artifact=fb.artifact_label(stage_path(cfg, "pareto") / "episodes.npz"),
        function="pareto_scatter",
    ),
    name="pareto-front",
)

# %% [markdown]
# ## Table 4: the two most frequent pairs
#
# The paper selects the pair whose episodes are non-dominated most often. Its two most
# frequent pairs tied (4 episodes each), and it chose (80, 4) between them because it
# "shows lower median and standard deviations across all performance criteria" over all of
# its 200 episodes. We do the same: a pair strictly more frequent than every other is
# selected outright, and only a tie for the highest count is broken, among *all* tied
# pairs, by the lower sum of the medians scaled by the landing limits (`pareto.json`
# records the rule and the tied pairs). Note that Table 4 reports the
# k-velocity as its absolute value (0.86 and 0.88 m/s, where Tables 3 and 5 are signed), so
# our k-velocity below is $|v_k|$ too. First our episodes of the paper's two pairs, beside
# the paper's, when this preset ran them:


# %%
def pair_rows(pair: tuple[int, int]) -> pd.DataFrame:
    """Our episodes of one (minibatch, steps per update) pair."""
    k, n = pair
    return episodes[(episodes["minibatch"] == k) & (episodes["steps_per_update"] == n)]


ran = {p: pair_rows(p) for p in paper_top if len(pair_rows(p))}
if ran:
    show_beside(
        report.beside_paper(
            ran,
            paper.table4(),
            cfg,
            rng,
            ("minibatch k", "steps per update n_step"),
            absolute_k_velocity=True,
        ),
        "Table 4: our episodes of the paper's two pairs, ours / the paper's, median and SD "
        "(|k-velocity| as Table 4 reports it; pareto stage, episodes.npz).",
        cfg,
        name="table-4",
    )
else:
    display(Markdown(f"*This preset did not run the paper's pairs {paper_top}.*"))

# %% [markdown]
# And our own two most frequent pairs, in the layout of Table 4 (again with $|v_k|$):

# %%
ours_top = pd.concat([pair_rows(p) for p in top], ignore_index=True)
ours_top["k_velocity"] = ours_top["k_velocity"].abs()
ours_top["pair"] = [
    f"({k}, {n})" for k, n in ours_top[["minibatch", "steps_per_update"]].to_numpy()
]
show(
    metric_labels(terminal_summary(ours_top, by="pair")),
    "Our own two most frequent pairs in the layout of Table 4 (|k-velocity|; pareto stage).",
    cfg,
    name="our-top-pairs",
)
display(
    Markdown(
        f"Selected pair: minibatch **{selected[0]}**, **{selected[1]}** steps per update "
        f"(paper: 80 and 4), so each update samples {(selected[0] - selected[1]) // 2} "
        "experiences from each memory (paper: 38). Rule: " + par["rule"] + "."
    )
)
