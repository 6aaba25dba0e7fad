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
# # 1. The environment
#
# This chapter states the Mars powered-descent environment of the paper's section 3.1 as it
# is implemented in `lander.sim.env` and `lander.sim.dynamics`, puts our constants beside
# the paper's, lists every choice we made where the paper is silent, and draws the target
# velocity that shapes the reward.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

import numpy as np
from IPython.display import Markdown, display

from lander import paper
from lander.book.build import chapter_setup
from lander.book.chapters import ch01_environment as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show
from lander.pipeline.stages import load_memories, stage_path
from lander.sim.env import N_ACTIONS

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("demos",), caption=ch.caption
)

# %% [markdown]
# ## The model
#
# The lander is a point mass with thrusters along its body axes, which never rotate (three
# degrees of freedom). Its position $\mathbf{x}$ (m) is measured from the landing site, with
# $k$ pointing up. The equations of motion (paper eqs 15-17) are
#
# $$
# \frac{d}{dt}\mathbf{x} = \dot{\mathbf{x}}, \qquad
# \frac{d}{dt}\dot{\mathbf{x}} = \frac{\mathbf{F}_{thrust} + \mathbf{F}_{env}}{m} + \mathbf{g},
# \qquad
# \frac{d}{dt} m = -\frac{\sum \mathrm{abs}(\mathbf{F}_{thrust})}{I_{sp}\, g_0},
# $$
#
# with $\mathbf{g} = (0, 0, -3.72)$ N/kg, $I_{sp} = 210$ s and $g_0 = 9.81$ N/kg. The
# disturbance $\mathbf{F}_{env}$ is drawn from $\mathcal{N}(0, 100^2)$ N per component every
# 5 control steps and interpolated linearly in between. The agent picks a thrust every
# 0.2 s; we integrate each step with one classical Runge-Kutta step, holding the thrust and
# letting the disturbance vary linearly inside the step.
#
# The reward of one step (eq 18) is
#
# $$
# \begin{aligned}
# r = {} & \alpha \|\dot{\mathbf{x}} - \dot{\mathbf{x}}_{targ}\|
#   + \beta \left\| \frac{\mathbf{F}_{thrust}}{\mathbf{F}^{max}_{thrust}} \right\|
#   + \eta \\
#   & + \kappa\,[\,r_z < 0.01 \wedge \|\mathbf{x}\| < x_{lim} \wedge
#     \|\dot{\mathbf{x}}\| < \dot{x}_{lim}\,],
# \end{aligned}
# $$
#
# with $\alpha = -0.01$, $\beta = -0.05$, $\eta = 0.01$, $\kappa = 10$, $x_{lim} = 5$ m and
# $\dot{x}_{lim} = 2$ m/s. The paper does not define $r_z$; we read it as the altitude, and the
# bonus is paid at touchdown. The target velocity (eqs 19-24) is
#
# $$
# \dot{\mathbf{x}}_{targ} = -v_0 \frac{\hat{\mathbf{r}}}{\|\hat{\mathbf{r}}\|}
#   \left(1 - e^{-t_{go}/\tau}\right), \qquad
# v_0 = 70, \qquad t_{go} = \frac{\|\hat{\mathbf{r}}\|}{\|\hat{\mathbf{v}}\|},
# $$
#
# $$
# \hat{\mathbf{r}} = \begin{cases} \mathbf{x} - (0, 0, 15) & x_3 > 15 \\
#   (0, 0, x_3) & \text{otherwise} \end{cases}, \qquad
# \hat{\mathbf{v}} = \begin{cases} \dot{\mathbf{x}} - (0, 0, -2) & x_3 > 15 \\
#   \dot{\mathbf{x}} - (0, 0, -1) & \text{otherwise,} \end{cases}
# $$
#
# $$
# \tau = \begin{cases} 20 & x_3 > 15 \\ 100 & \text{otherwise.} \end{cases}
# $$
#
# Above 15 m the target points at a spot 15 m above the site; below it, straight down. The
# network sees the scaled state (eqs 25-26)
#
# $$
# \mathbf{s} = \{\mathbf{x}, \dot{\mathbf{x}}, m\} \cdot \mathbf{s}_{scale}, \qquad
# \mathbf{s}_{scale} = \{0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.005\}.
# $$
#
# Each equation is written once, in `lander.sim.dynamics`, and used by the environment, the
# batched environment and the optimal-control problem of {doc}`chapter 2 <02_demonstrations>` alike.

# %% [markdown]
# ## The actions
#
# Thrust is discretised per axis: 7 levels in $i$ and $j$ over $[-10, 10]$ kN and 3 levels
# in $k$ over $[0, 13]$ kN, $7 \times 7 \times 3 = 147$ actions. Action $a$ has levels
# $(a \,//\, 21,\ (a \,//\, 3) \bmod 7,\ a \bmod 3)$.

# %%
show(
    ch.thrust_levels_table(cfg),
    "Thrust levels per axis, ours beside the paper's counts (`lander.sim.env`).",
    cfg,
    name="thrust-levels",
)

# %%
display(
    Markdown(
        f"Actions: **{N_ACTIONS}** (paper: {paper.SCALARS['sec3_1.n_actions'].value:g}). "
        "An excerpt of the action table:"
    )
)
show(
    ch.action_excerpt_table(),
    "An excerpt of the action table: thrust per axis of ten of the 147 actions.",
    cfg,
    name="action-excerpt",
)

# %% [markdown]
# ## Table 1: the initial conditions
#
# Every episode starts from a state drawn uniformly from the ranges of the paper's Table 1
# (printed there in km; here in m).

# %%
show(
    ch.table1_table(cfg),
    "Table 1: the ranges of the uniform initial state, the paper's (`lander.paper.table1`) "
    "beside ours (`env.init_low`, `env.init_high`).",
    cfg,
    name="table-1",
)

# %% [markdown]
# ## The constants of section 3.1 beside ours

# %%
show(
    ch.constants_table(cfg),
    "The constants of section 3.1 and equations 18-26, the paper's (`lander.paper.SCALARS`) "
    "beside this preset's config.",
    cfg,
    name="constants",
)

# %% [markdown]
# ## Where the paper is silent
#
# An episode has to end somehow, and the paper does not say how except by touchdown; the
# demonstrations need a tracker and solver settings, the EQLM updates a target network and
# a pseudo-inverse cut-off. These are the choices we made, each marked "(choice)" in
# `lander/config.py` (the single place where they are set, hashed with the stages that use
# them), with the value of this preset:

# %%
show(
    ch.choices_table(cfg),
    "Documented choices: every setting where the paper is silent, with its value, its "
    "config key and the reason, read from the field docstrings of `lander/config.py` "
    "(`lander.book.kit.config_docs.documented_choices`).",
    cfg,
    name="documented-choices",
    note="why",
)

# %% [markdown]
# ## The target velocity
#
# The reward pays for following $\dot{\mathbf{x}}_{targ}$: it points from the lander at a
# spot 15 m above the site, and its magnitude falls as the lander closes in,
# $v_0 (1 - e^{-t_{go}/\tau})$. Since $t_{go}$ divides the distance by the lander's own
# speed, the field depends on the velocity too; the figure colours it for a lander that
# flies exactly at the target (the fixed point $\dot{\mathbf{x}} = \dot{\mathbf{x}}_{targ}$),
# which is what a perfect tracker would do. The direction does not depend on the velocity.
# Over the last 15 m the target turns vertical, $\tau$ becomes 100 s, and the lander is asked
# to sink slowly onto the site. The red line is the first demonstration of our
# demonstration memory ({doc}`chapter 2 <02_demonstrations>`), a tracked optimal landing.

# %%
demo_memory, random_memory = load_memories(cfg)
end = int(np.flatnonzero(demo_memory.terminal)[0])
demo_states = np.vstack([demo_memory.obs[: end + 1], demo_memory.next_obs[end]])
demo_states = demo_states / np.asarray(cfg.env.state_scale)
fig = ch.target_velocity_field(cfg.env, demo_states, scale_note=cfg.scale_note)
fb.show(
    fig,
    cap(
        "Our figure (the paper has none)",
        "The target velocity of eqs 19-24 in the (i, k) plane at $x_j = 0$, the (j, k) plane "
        "at $x_i = 0$ and the last 40 m, coloured by the target speed of a lander flying at "
        f"the target; the red line is the first stored demonstration ({end + 1} steps of "
        "0.2 s), projected on each plane. The dotted line is the 15 m switch altitude.",
        artifact=fb.artifact_label(stage_path(cfg, "demos") / "demonstrations.npz"),
        function="target_velocity_field",
    ),
    name="target-velocity-field",
)

# %% [markdown]
# ## The method, in three parts
#
# The paper's Figures 1-3 draw the method as three schematics: pretraining with
# demonstrations (Figure 1), the offline initialisation of the EQLM matrix (Figure 2), and
# the onboard agent that updates its output weights online (Figure 3). We redraw each one in
# the chapter where that part is used: Figure 1 in {doc}`chapter 3 <03_pretraining>`, Figure 2
# in {doc}`chapter 4 <04_eqlm_selection>` and
# Figure 3 in {doc}`chapter 6 <06_offline_online>`.
