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
# # 6. Offline and online updates
#
# The third part of the method (paper section 2.4) runs onboard: every $n_{step}$ steps the
# agent updates its output weights from its latest experiences and from samples of the two
# memories it carries. Before flight the paper adds a step: 500 episodes of the same EQLM
# updates *offline*, carried from episode to episode. This chapter compares the three
# agents of section 4.3 (Table 5, Figures 5-7) and flies the sample trajectory of
# Figures 8-10.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

import numpy as np
from IPython.display import Markdown, display

from lander import artifacts, paper
from lander.book.build import chapter_setup
from lander.book.chapters import ch06_offline_online as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show, show_beside
from lander.book.report import report
from lander.book.report.online_effect import online_effect
from lander.pipeline.stages import diverged_note, load_pareto, load_records, stage_path

cfg, cap = chapter_setup(
    preset,
    recompute,
    namespace=globals(),
    stages=("offline", "evaluate", "trajectory"),
    caption=ch.caption,
)
rng = np.random.default_rng(0)

# %% [markdown]
# ## The online update
#
# After $N$ experiences, a new minibatch of $k$ experiences gives the incremental matrices
# $\mathbf{H}_{IC}$ ($k \times \tilde N$, final hidden layer outputs) and $\mathbf{T}_{IC}$
# ($k \times m$, eq 1 targets) of eqs 10-11, and the recursive least-squares update
# (eqs 12-14)
#
# $$
# \begin{aligned}
# K_t &= I - A_t^\dagger \mathbf{H}_{IC}^T
#   \left(\mathbf{H}_{IC} A_t^\dagger \mathbf{H}_{IC}^T + I_{k \times k}\right)^\dagger
#   \mathbf{H}_{IC}, \\
# \beta_{t+1} &= K_t \beta_t + K_t A_t^\dagger \mathbf{H}_{IC}^T \mathbf{T}_{IC}, \\
# A_{t+1}^\dagger &= K_t A_t^\dagger .
# \end{aligned}
# $$
#
# The minibatch is the last $n_{step}$ experiences plus $(k - n_{step})/2$ from each of the
# demonstration and random-action memories, with the pair chosen in {doc}`chapter 5 <05_pareto>`.
# As eq 1
# says, the $\max_a Q(s', a)$ of the targets comes from a target copy of the output weights,
# refreshed every 50 EQLM updates (`eqlm.target_every`, the default `target_steps` of the
# authors' EQLM agent; a documented choice, since the paper does not give the number);
# every online episode restarts the target with $\beta$.

# %%
fb.show(
    ch.schematic_onboard(
        minibatch=load_pareto(cfg)["selected"]["minibatch"],
        steps_per_update=load_pareto(cfg)["selected"]["steps_per_update"],
    ),
    cap(
        "Figure 3",
        "The onboard agent with online updates, redrawn from section 2.4: observed "
        "experiences and samples of the two stored memories form $H_{IC}$ and $T_{IC}$, and "
        "eqs 12-14 give new output weights every $n_{step}$ steps; drawn with this run's "
        "selected pair (chapter 5).",
        artifact="none (method schematic)",
        function="schematic_onboard",
    ),
    name=None,
)

# %% [markdown]
# ## Three agents
#
# * *Pretrained*: the best pretrained agent's weights, fixed.
# * *Offline updated*: the best agent and A seed after 500 episodes of EQLM updates carried
#   across episodes, then fixed.
# * *Online updated*: the offline-updated weights and $A^\dagger$ at the start of every
#   episode, updated online during it (each episode restarts from the same weights).
#
# All three fly the same evaluation episodes (the same initial states and disturbances).

# %%
show(
    ch.protocol_table(cfg),
    "The protocol of section 4.3: the agent, A seed and pair selected in chapters 4-5 and "
    "the number of offline and evaluation episodes, ours beside the paper's.",
    cfg,
    name="protocol",
)

# %% [markdown]
# ## Table 5

# %%
evaluation = load_records(cfg, "evaluate")
display(Markdown(diverged_note(evaluation)))
groups = {
    label: evaluation[evaluation["agent"] == agent] for agent, label in ch.AGENT_LABELS.items()
}


show_beside(
    report.beside_paper(groups, paper.table5(), cfg, rng, ("agent",)),
    "Table 5: the pretrained, offline-updated and online-updated agents on the same "
    "evaluation episodes, ours / the paper's, median and SD (evaluate stage, "
    "episodes.npz); the verdict grades the median by the interval rule.",
    cfg,
    name="table-5",
)

# %% [markdown]
# The verdict says whether the paper's median lies in the 95 % bootstrap interval of ours.
# The paper's own reading: the three agents perform similarly, the offline-updated one with
# the most variable ij-velocity and the highest median fuel, and the pretrained and online
# agents' fuel differs by "only 2kg" (its medians differ by 1.5 kg). The landings by the
# $\kappa$ criterion of eq 18, which the paper does not report:

# %%
show(
    ch.landing_table(groups),
    "How often each agent lands by eq 18's limits and meets each limit alone, in % of its "
    "evaluation episodes (not reported in the paper; evaluate stage).",
    cfg,
    name="landings",
)
show(
    ch.fuel_claim_table(groups),
    "Section 4.3's fuel claim: the pretrained agent's median fuel minus the online-updated "
    "agent's, ours beside Table 5's medians and the paper's text.",
    cfg,
    name="fuel-claim",
)

# %% [markdown]
# ### What the online updates change
#
# The paper reads Figures 5-6 as the online updates steering the agent back toward the
# pretrained one. Whether ours steer at all shows flight by flight, since both updated
# agents fly the same episodes:

# %%
display(Markdown(ch.online_effect_text(online_effect(cfg))))

# %% [markdown]
# ## Figures 5-7: terminal states

# %%
evaluate_file = fb.artifact_label(stage_path(cfg, "evaluate") / "episodes.npz")
n_eval = cfg.evaluate.eval_episodes
components = {"x_i", "x_j", "v_i", "v_j"} <= set(evaluation.columns)
how = (
    "scatter of the terminal i and j components"
    if components
    else "histogram of the norm (the i and j components are not in the per-episode records)"
)
fb.show(
    ch.terminal_positions(evaluation, scale_note=cfg.scale_note, x_lim=cfg.env.x_lim),
    cap(
        "Figure 5",
        f"Terminal ij-positions of each agent over its {n_eval} evaluation episodes, {how}; "
        f"the dashed line is the eq 18 landing limit of {cfg.env.x_lim:g} m.",
        artifact=evaluate_file,
        function="terminal_positions",
    ),
    name="figure-5",
)

# %%
fb.show(
    ch.terminal_velocities(evaluation, scale_note=cfg.scale_note, v_lim=cfg.env.v_lim),
    cap(
        "Figure 6",
        f"Terminal ij-velocities of each agent over its {n_eval} evaluation episodes, {how}; "
        f"the dashed line is the eq 18 speed limit of {cfg.env.v_lim:g} m/s.",
        artifact=evaluate_file,
        function="terminal_velocities",
    ),
    name="figure-6",
)

# %%
fb.show(
    ch.terminal_k_velocity(evaluation, scale_note=cfg.scale_note, v_lim=cfg.env.v_lim),
    cap(
        "Figure 7",
        f"Terminal k-velocities of each agent over its {n_eval} evaluation episodes. The "
        "paper: for all agents most magnitudes are below 2 m/s (dashed), some episodes land "
        "faster than 3 m/s (dotted).",
        artifact=evaluate_file,
        function="terminal_k_velocity",
    ),
    name="figure-7",
)

# %% [markdown]
# {doc}`Chapter 7 <07_init_study>` flies this protocol again with every other initialisation of
# $A^\dagger$ (the
# numpy and float64 pseudo-inverse cut-offs, equation 7's matrix, fixed weights) on the
# same episodes, and explains what equation 9's matrix does to the updates.

# %% [markdown]
# ## Figures 8-10: a sample trajectory
#
# The online-updating agent flies once from the paper's initial state,
# $\mathbf{x}_0 = (0.53, -0.89, 2.45)$ km, $\dot{\mathbf{x}}_0 = (-15.6, -30.7, -76.2)$ m/s,
# $m_0 = 2000$ kg, with disturbances.

# %%
trajectory_file = stage_path(cfg, "trajectory") / "trajectory.npz"
tr = artifacts.load_npz(trajectory_file)
summary = artifacts.load_json(stage_path(cfg, "trajectory") / "summary.json")
t, states, thrusts = tr["t"], tr["states"], tr["thrusts"]
show(
    ch.trajectory_table(cfg),
    "The end of the sample trajectory, ours beside the paper's (section 4.3; trajectory "
    "stage, summary.json and trajectory.npz).",
    cfg,
    name="trajectory-end",
)
display(
    Markdown(
        f"Our episode: {summary['steps']} steps ({t[-1]:.1f} s), {summary['updates']} online "
        f"updates, end reason *{summary['end_reason']}*, landed by eq 18: "
        f"**{summary['landed']}**, reward {summary['reward']:.1f}."
    )
)

# %% [markdown]
# The paper's sample landing ends $\|\mathbf{x}\| = 9.0$ m from the site, outside the
# $x_{lim} = 5$ m of its own landing criterion (eq 18): by the $\kappa$ term it is not a
# successful landing, though its speed, 1.34 m/s, is within the 2 m/s limit. (If $r_z$ is
# the altitude, its final 0.024 m also exceeds the 0.01 threshold.)

# %%
traj_label = fb.artifact_label(trajectory_file)
fb.show(
    ch.trajectory_positions(t, states, scale_note=cfg.scale_note),
    cap(
        "Figure 8",
        "Positions over the sample trajectory of the online-updating agent, and its ground track.",
        artifact=traj_label,
        function="trajectory_positions",
    ),
    name="figure-8",
)

# %%
fb.show(
    ch.trajectory_velocities(t, states, scale_note=cfg.scale_note, env_cfg=cfg.env),
    cap(
        "Figure 9",
        "Velocities over the sample trajectory; dashed, the eq 19 target velocity at each "
        "state. The paper: the lander first accelerates towards its target velocity, then "
        "slows towards zero.",
        artifact=traj_label,
        function="trajectory_velocities",
    ),
    name="figure-9",
)

# %%
fb.show(
    ch.trajectory_thrusts(t, thrusts, scale_note=cfg.scale_note, env_cfg=cfg.env),
    cap(
        "Figure 10",
        "Thrusts over the sample trajectory, one discrete action per 0.2 s step; the grey "
        "lines are the 7, 7 and 3 thrust levels.",
        artifact=traj_label,
        function="trajectory_thrusts",
    ),
    name="figure-10",
)
