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
# # 8. How long an update takes
#
# The point of the paper is that the updates can run onboard: an update must finish well
# within the control system's 0.2 s sampling time on flight-suitable hardware, the paper's
# NVIDIA Jetson Nano 2 GB. This chapter reproduces Figure 11 on our machine and puts the
# onboard memory the agent needs beside the Jetson's.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (imports follow papermill's parameters cell)

from IPython.display import Markdown, display

from lander import artifacts, paper
from lander.book.build import chapter_setup
from lander.book.chapters import ch08_timing as ch
from lander.book.kit import figure_base as fb
from lander.book.kit.layout import show
from lander.pipeline.stages import stage_path

cfg, cap = chapter_setup(
    preset, recompute, namespace=globals(), stages=("timing",), caption=ch.caption
)

# %% [markdown]
# ## What is timed
#
# The paper: "The time taken to update includes adding the most recent observation to the
# experience replay, sampling from all experience replays, and calculating and assigning the
# new weights." We time exactly that span in `lander.learn.eqlm.agent.EQLMAgent.observe`:
# from adding
# the latest experience to assigning the new $\beta$ and $A^\dagger$, for the updates that
# fall due (one every $n_{step}$ steps). The forward pass that picks each action is not part
# of it, as in the paper. The agent is the offline-updated one of
# {doc}`chapter 6 <06_offline_online>`, updating online
# with the pair chosen in {doc}`chapter 5 <05_pareto>`, over as many episodes as it takes to
# collect the timed
# updates, on one CPU thread, in float64. We also record the part spent in the matrix
# algebra of eqs 12-14 alone.

# %%
timing_dir = stage_path(cfg, "timing")
times = artifacts.load_npz(timing_dir / "timing.npz")
total, algebra = times["total_s"], times["algebra_s"]
dt = cfg.env.dt
paper_max = paper.SCALARS["fig11.max_update_time"].value
lo, hi = (paper.SCALARS[f"fig11.typical_update_time_{b}"].value for b in ("low", "high"))
show(
    ch.timing_table(cfg),
    "Figure 11's numbers: our timed online updates beside the paper's Jetson Nano "
    "(timing stage, timing.npz and summary.json).",
    cfg,
    name="figure-11-numbers",
)

paper_note = (
    f"Paper, Jetson Nano 2 GB (ARM A57, TensorFlow, unoptimised): most of its 500 updates "
    f"took {lo:g}-{hi:g} s, 2 took longer than {dt:g} s, the longest {paper_max:g} s."
)
fig = ch.update_time_histogram(
    total,
    dt,
    cfg.scale_note,
    paper_note,
    paper_typical=(lo, hi),
    paper_max=paper_max,
    algebra_s=algebra,
)
fb.show(
    fig,
    cap(
        "Figure 11",
        f"Histogram of the time of each of our {len(total)} online updates (log time axis), "
        "with the part spent in eqs 12-14 alone (outline). The shaded band is where most of "
        "the paper's Jetson Nano updates fell, the dotted line its longest update and the "
        "dashed line the 0.2 s sampling time.",
        artifact=fb.artifact_label(timing_dir / "timing.npz"),
        function="update_time_histogram",
    ),
    name="figure-11",
)

# %% [markdown]
# ## The hardware
#
# Our times come from a general-purpose x86 CPU, not from flight hardware, and the paper's
# from TensorFlow with the GPU available; the comparison says how much headroom the
# algorithm leaves, not how fast the Jetson would run our code.

# %%
show(
    ch.hardware_table(cfg),
    "The machine that timed our updates beside the paper's Jetson Nano 2 GB (timing "
    "stage, summary.json).",
    cfg,
    name="hardware",
)

# %% [markdown]
# ## Onboard memory
#
# Onboard, the agent needs the network, the output weights $\beta$ and matrix $A^\dagger$,
# and the two experience memories it samples from. We also cache the final hidden layer's
# output for every stored state (the hidden layers are frozen, so they never change); that
# cache is a speed-for-memory trade and could be dropped. The Jetson Nano has 2 GB in all,
# shared with the operating system.

# %%
show(
    ch.memory_table(cfg),
    "The onboard memory of the agent (bytes and MB), measured on the timed agent "
    "(lander.learn.eqlm.agent.EQLMAgent.memory_bytes).",
    cfg,
    name="memory",
)
summary = artifacts.load_json(timing_dir / "summary.json")
display(
    Markdown(
        f"The memories hold {cfg.demos.random_memory_size:,} random-action transitions and "
        "this preset's demonstrations; $A^\\dagger$ is $300 \\times 300$ in "
        f"{summary.get('dtype', 'float64')} for any memory size."
    )
)
