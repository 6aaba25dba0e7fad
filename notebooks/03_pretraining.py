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
# # 3. Pretraining with demonstrations
#
# The first part of the method (paper section 2.2) trains the whole Q-network by gradient
# descent, with DQN, from two replay memories: the agent's own experience and the
# demonstrations of {doc}`chapter 2 <02_demonstrations>`. EQLM later updates only the output
# layer, so this part is
# what gives the hidden layers a useful representation. This chapter reproduces Table 2 and
# Figure 4.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

from IPython.display import Markdown, display

from lander import paper
from lander.book.build import chapter_setup
from lander.book.chapters import ch03_pretraining as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show
from lander.learn.dqn import seed_dir
from lander.pipeline.stages import (
    load_pretrain_logs,
    logs_at_two_lengths,
    stage_path,
)

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("demos", "pretrain"), caption=ch.caption
)

# %% [markdown]
# ## The algorithm
#
# Each environment step the agent acts $\epsilon$-greedily, stores the transition in its
# replay memory and makes one gradient step on a minibatch of $k = 100$ of its own
# transitions and $k_{demo} = 100$ demonstrations. The target of a transition is (eq 1)
#
# $$
# t_j = \begin{cases} r_j & s_{j+1} \text{ terminal} \\
#   r_j + \gamma \max_a Q_{\theta^T}(s_{j+1}, a) & \text{otherwise,} \end{cases}
# $$
#
# with a target network $\theta^T$ copied from $\theta$ every $n_T$ updates, and the loss is
# the mean squared temporal-difference error $e_j = Q_\theta(s_j, a_j) - t_j$ (eq 2),
# minimised with RMSProp. The whole loop is `lander.learn.dqn.train_seed`.

# %%
fb.show(
    ch.schematic_pretraining(),
    cap(
        "Figure 1",
        "Pretraining with optimal-control demonstrations, redrawn from section 2.2: both "
        "replay memories feed the minibatch of each gradient step; the output is the "
        "pretrained Q-network.",
        artifact="none (method schematic)",
        function="schematic_pretraining",
    ),
    name=None,
)

# %% [markdown]
# ## Table 2: the pretraining hyperparameters

# %%
show(
    ch.table2_table(cfg),
    "Table 2: the DQN hyperparameters of the paper (`lander.paper.table2`) beside this "
    "preset's dqn section, and the number and length of the pretraining runs; the config "
    "key is the setting to change with `--set`.",
    cfg,
    name="table-2",
)

# %% [markdown]
# The paper's $\epsilon$ decays from $\epsilon_0 = 0.6$ over $n_\epsilon = 4000$ of its
# 10,000 episodes. A reduced preset keeps that *ratio*, 0.4, rather than the 4000 episodes,
# so that exploration ends at the same fraction of training:

# %%
dq = cfg.dqn
display(
    Markdown(
        f"Epsilon falls linearly from {dq.epsilon_start} to {dq.epsilon_end} over "
        f"**{dq.epsilon_episodes}** of **{dq.episodes}** episodes (ratio "
        f"{dq.epsilon_ratio}; paper: 4000 of 10,000). Other choices: RMSProp "
        f"$\\alpha$ = {dq.rmsprop_alpha}, $\\epsilon$ = {dq.rmsprop_eps:g} (TensorFlow's "
        f"defaults), replay memory {dq.buffer_size:,} transitions, first update after "
        f"{dq.learning_starts} steps."
    )
)

# %% [markdown]
# ## The runs
#
# The paper's Figure 4 shows "the best pretrained agent", the one chosen later by its
# performance with EQLM updates ({doc}`chapter 4 <04_eqlm_selection>`). When that selection
# exists for this preset we
# use its choice; otherwise the seed with the highest mean reward over its last 100
# episodes.

# %%
logs = load_pretrain_logs(cfg)
best_seed, rule = ch.best_pretrained_seed(cfg, logs)
display(Markdown(f"Best pretrained agent: **seed {best_seed}** ({rule})."))
show(
    ch.pretrain_seeds_table(logs),
    "Every pretraining seed at the end of its run (pretrain stage, `seed_XXX/log.npz`).",
    cfg,
    name="seeds",
)

# %%
target = paper.SCALARS["sec4_1.best_pretrained_last100_mean_reward"]
show(
    ch.best_reward_table(cfg, logs, best_seed),
    "Section 4.1: the best agent's mean reward over its last 100 pretraining episodes, "
    f"ours ({dq.episodes:,} episodes, best of {len(dq.seeds)}) beside the paper's "
    "(10,000 episodes, best of 32).",
    cfg,
    name="best-agent-reward",
)

# %% [markdown]
# How the last 100 episodes of each seed ended (touchdown includes crashes; a landing is a
# touchdown within the limits of eq 18):

# %%
show(
    ch.endings_table(logs),
    "How the last 100 episodes of each seed ended, and how many landed (eq 18's limits).",
    cfg,
    name="endings",
)

# %% [markdown]
# ## Figure 4: the learning curve

# %%
window = int(paper.SCALARS["fig4.moving_average_window"].value)
fig = ch.learning_curve(
    logs, best_seed, window=window, scale_note=cfg.scale_note, paper_last100=target.value
)
fb.show(
    fig,
    cap(
        "Figure 4",
        f"Cumulative reward per pretraining episode, {window}-episode moving average, of the "
        f"best pretrained agent (seed {best_seed}, bold) and of the other "
        f"{len(logs) - 1} seeds (grey); the dashed line is the paper's last-100-episode mean "
        f"of its best agent ({target.value:g}). Below: the best seed's landing rate (same "
        "moving average) and its exploration rate.",
        artifact=fb.artifact_label(stage_path(cfg, "pretrain") / "seed_XXX" / "log.npz"),
        function="learning_curve",
    ),
    name="figure-4",
)

# %% [markdown]
# The paper's curve rises fastest over its first 1000 episodes, then slowly, and ends with
# frequent landings and a last-100 mean of -28.5. Each seed's final weights are stored
# next to its log, and {doc}`chapter 4 <04_eqlm_selection>` selects among them:

# %%
weights = seed_dir(stage_path(cfg, "pretrain"), best_seed) / "qnet.pt"
display(Markdown(f"Best seed's weights: `{fb.artifact_label(weights)}`."))

# %% [markdown]
# ## At both lengths: 2,500 and 10,000 episodes per seed
#
# The `book` preset's seeds run a quarter of the paper's 10,000 episodes (with $\epsilon$
# decaying over the same fraction), and the paper's -28.5 is the best of 32 seeds. The
# `long` preset runs four seeds (4-7) at the paper's own length and schedule ($\epsilon$
# from 0.6 to 0 over 4,000 episodes) through every later stage; each preset's book shows the
# other's learning curves beside its own (`compare_with` in the config), so that the gap to
# -28.5 splits into what the number of episodes explains and what the best-of-32 selection
# does. Seeds still training are drawn to their last checkpoint.

# %%
two = logs_at_two_lengths(cfg)
long_logs = two["long"]
if not long_logs:
    display(Markdown("*No run at another length is available beside this preset's.*"))
else:
    progress = {
        s: f"{len(log['reward']):,} of {int(log['planned_episodes']):,}"
        + (" (in progress)" if log["partial"] else "")
        for s, log in long_logs.items()
    }
    display(
        Markdown(
            f"Long seeds (preset `{two['long_preset']}`): "
            + "; ".join(f"seed {s}: {p}" for s, p in progress.items())
        )
    )
    fb.show(
        ch.learning_curve_lengths(
            two["short"],
            long_logs,
            window=window,
            scale_note=cfg.scale_note,
            paper_last100=target.value,
        ),
        cap(
            "Figure 4 (paper length)",
            f"The {window}-episode moving average of the long seeds (colour) beside the "
            f"{len(two['short'])} seeds of {two['short_episodes']:,} episodes of preset "
            f"`{two['short_preset']}` (grey), on the episode axis and on the fraction of "
            f"each run's training; dotted: the paper's {target.value:g}. A seed still "
            "running is dashed, to its last checkpoint.",
            artifact=fb.artifact_label(two["long_dir"] / "seed_XXX"),
            function="learning_curve_lengths",
        ),
        name="figure-4-paper-length",
    )
    graded = ch.long_pretrain_grades(cfg)
    if len(graded):
        show(
            graded,
            "Section 4.1's -28.5 (the paper's best agent, last 100 of 10,000 episodes) graded "
            "against each long seed: its last-100 mean with a 95 % bootstrap interval "
            "(`lander.book.report.report.long_pretrain_claims`).",
            cfg,
            name="long-seeds-graded",
        )
    else:
        display(Markdown("*No long seed has finished yet, so the -28.5 claim is not graded.*"))

# %% [markdown]
# How the agents of both lengths fly, with fixed weights, the same evaluation episodes as
# Table 5's pretrained row (free falls, touchdown speed and fuel per seed) is in
# {doc}`chapter 9 <09_gap>`.
