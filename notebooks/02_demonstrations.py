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
# # 2. Optimal-control demonstrations
#
# The agent is pretrained with a separate replay memory of *demonstrations*: landings
# "derived by optimisation procedures" from Table 1 initial conditions (paper section 2.2,
# which refers to the authors' earlier work for the details). The paper does not say what
# the optimisation minimised. This chapter shows why that matters, what our demonstration
# memory holds, and compares three ways of landing from a few fixed initial states.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)
import time

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from lander.book.build import chapter_setup
from lander.book.chapters import ch02_demonstrations as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show
from lander.demos import ocp
from lander.demos import tracking as demos

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("demos",), caption=ch.caption
)

# %% [markdown]
# ## Why the objective matters
#
# A demonstration teaches the agent which actions earn a high return under the reward of
# eq 18. The obvious optimal-control objective, minimum fuel, gives a bang-bang plan: the
# lander coasts, falling ever faster, and burns at full thrust at the last moment. That is
# optimal for fuel but far from the target velocity of eqs 19-24 for most of the descent, so
# eq 18 scores it badly, its tracking term alone costs tens of points. A demonstration that
# the reward rates as poor would teach the agent the wrong values.
#
# Our demonstrations therefore minimise a *shaped* objective (`lander.demos.ocp`, objective
# `"shaped"`): the continuous-time analogue of the tracking and effort terms of eq 18,
#
# $$
# J = \sum_n \frac{\Delta t_n}{\Delta t_{env}}\left(|\alpha|\,
#   \sqrt{\|\dot{\mathbf{x}} - \dot{\mathbf{x}}_{targ}\|^2 + \epsilon_t^2}
#   + |\beta|\, \sqrt{\|\mathbf{F}/\mathbf{F}_{max}\|^2 + \epsilon_e^2}\right),
# $$
#
# solved by multiple shooting with CasADi and IPOPT under the nominal dynamics
# ($\mathbf{F}_{env} = 0$), with touchdown at the site at 1 m/s as the end condition. The
# plan's thrust is continuous; the agent has 147 discrete actions. A demonstration is the
# plan *tracked* in closed loop with discrete actions (a PD correction on the plan's state
# and a quantiser that carries its rounding error to the next step), recorded as the
# environment produces it, and kept only if it lands by the $\kappa$ criterion of eq 18.

# %% [markdown]
# ## The demonstration memory
#
# The paper reports nothing about its demonstrations (how many, how many landed, their
# rewards), so there is no paper column here; these are our numbers for this preset.

# %%
show(
    ch.demo_memory_table(cfg),
    "The demonstration and random-action memories of this preset (demos stage, `demo_stats.json`).",
    cfg,
    name="memories",
)

# %% [markdown]
# Across all demonstrations, the terminal state and reward of each tracked plan:

# %%
per_demo = ch.demo_terminal_table(cfg)
if len(per_demo):
    show(
        per_demo,
        "Terminal state and reward of every tracked plan: count, mean, median, minimum and "
        "maximum over the demonstrations (`demo_stats.json`, per_demo).",
        cfg,
        name="demonstrations",
    )

# %% [markdown]
# The random-action memory, used by EQLM (chapters 4-6), is filled with uniformly random
# actions from Table 1 states in the disturbed environment; its episodes mostly end by
# crashing, which is the point: it covers states the demonstrations never visit.
#
# ## Three ways to land from the same state
#
# From three fixed initial states (the paper's sample-trajectory state of section 4.3, the
# centre of Table 1 and a far corner of it) we solve the shaped and the minimum-fuel
# problems with this preset's number of shooting intervals (printed below), track both
# plans with discrete actions, and fly the baseline that tracks the eq 19 target velocity directly,
# $\mathbf{F} = m\,(K(\dot{\mathbf{x}}_{targ} - \dot{\mathbf{x}}) - \mathbf{g})$, quantised in
# the same way. All three run in the nominal environment, live, in this notebook.

# %%
low, high = np.asarray(cfg.env.init_low), np.asarray(cfg.env.init_high)
initial_states = {
    "sample state (sec 4.3)": np.asarray(cfg.evaluate.trajectory_state, dtype=float),
    "Table 1 centre": (low + high) / 2,
    "Table 1 corner": np.where([1, 1, 1, 0, 1, 0, 1], high, low).astype(float),
}
show(
    ch.initial_states_table(initial_states),
    "The three initial states flown below.",
    cfg,
    name="initial-states",
)

# %%
methods = {"shaped OCP": "shaped", "min-fuel OCP": "min_fuel", "velocity tracker": None}
runs = {label: [] for label in methods}
rows = []
started = time.perf_counter()
for name, x0 in initial_states.items():
    for label, objective in methods.items():
        row = {"initial state": name, "method": label}
        if objective is None:
            run = demos.velocity_tracker_rollout(x0, cfg.env, cfg.demos)
        else:
            plan = ocp.solve_ocp(x0, cfg.env, cfg.demos, objective=objective)
            row.update(plan_tf=plan.tf, plan_fuel=plan.fuel, solve_s=plan.solve_time)
            run = demos.track_plan(plan, cfg.env, cfg.demos) if plan.success else None
        if run is not None:
            runs[label].append(run)
            row.update({k: v for k, v in run.metrics().items() if k != "reward_terms"})
        rows.append(row)
elapsed = time.perf_counter() - started
comparison = pd.DataFrame(rows).set_index(["initial state", "method"])
shown = {
    "total_reward": "reward (eq 18)",
    "landed": "landed",
    "fuel_used": "fuel (kg)",
    "ij_position": "ij-position (m)",
    "ij_velocity": "ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "steps": "steps",
    "plan_tf": "plan t_f (s)",
    "plan_fuel": "plan fuel (kg)",
    "solve_s": "solve (s)",
}
display(Markdown(f"{len(rows)} runs with {cfg.demos.n_intervals} intervals in {elapsed:.1f} s."))
show(
    comparison.reindex(columns=list(shown)).rename(columns=shown),
    "Three ways to land from each state: the shaped and minimum-fuel plans tracked with "
    "discrete actions, and the eq 19 velocity tracker; solved and flown live in this "
    "notebook (lander.demos.ocp.solve_ocp, lander.demos.tracking.track_plan and "
    "velocity_tracker_rollout).",
    cfg,
    name="three-ways",
)

# %%
reward = comparison["total_reward"].groupby(level="method")
display(
    Markdown(
        "Episode reward under eq 18, lowest to highest over these states: "
        + "; ".join(f"{m} {reward.min()[m]:.1f} to {reward.max()[m]:.1f}" for m in methods)
        + "."
    )
)

# %% [markdown]
# The minimum-fuel plans use less propellant but score far lower under eq 18: almost all of
# the loss is in the tracking term. The shaped plans and the velocity tracker score close
# to each other, the shaped optimum behaves much like a tracker of eq 19, which is what the
# reward asks for. (Tracked minimum-fuel plans may also miss the landing: a late full-thrust
# burn leaves the discrete tracker no margin.)

# %%
labels = list(initial_states)
complete = min(len(v) for v in runs.values())
fig = ch.demo_comparison(runs, cfg.env, scale_note=cfg.scale_note, ic_labels=labels)
fb.show(
    fig,
    cap(
        "Our figure (the paper has none)",
        f"Shaped and minimum-fuel optimal plans tracked with discrete actions, and the eq 19 "
        f"velocity tracker, from {complete} fixed initial states (computed live in this "
        "notebook with `lander.demos.ocp.solve_ocp`, `lander.demos.tracking.track_plan` and "
        "`lander.demos.tracking.velocity_tracker_rollout`). Top: the first state's altitude, speed "
        "error to the eq 19 target and control effort. Bottom: eq 18 reward per state, its "
        "terms for the first state, and fuel; hatched bars did not land.",
        artifact="none: computed live in this notebook",
        function="demo_comparison",
    ),
    name="demo-comparison",
)
