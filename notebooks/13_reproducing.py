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
# # 13. Reproducing on another machine
#
# A reviewer's first question after "does it reproduce the paper?" is "do I get your
# numbers?". Every stage is deterministic: the same preset and seed give the same numbers on
# the same machine. Across machines, floating-point results are the same bit for bit only
# where the same *kernels* run: torch and the BLAS pick their code paths by the CPU's
# instruction sets (AVX2, AVX-512, AMX) and the BLAS by the core it detects. Two machines
# with the same kernel flags, torch CPU capability and BLAS core give identical episodes; on
# others an episode can part at one rounding and then diverge, so those numbers carry over
# statistically, not bit for bit. Every stage's provenance records these facts
# (`lander.artifacts.hardware`), and `lander verify --full STAGE` re-runs a whole stage on the
# reader's machine into a scratch folder and compares it episode by episode with the shipped
# one (`lander.pipeline.rerun`), keeping the result in `data/<preset>/reruns/`.
#
# ```bash
# lander verify --preset long                  # prefixes of every stage: minutes
# lander verify --full evaluate --preset long  # the whole stage (wall times below)
# ```

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (papermill needs the parameters cell before the imports)
from IPython.display import Markdown, display

from lander.artifacts import hardware
from lander.book.build import report_setup
from lander.book.chapters import ch13_reproducing as ch
from lander.book.kit.layout import show

cfg = report_setup(preset, recompute, namespace=globals())
here = hardware()
display(
    Markdown(
        f"This page was built on {here['cpu']} with kernel flags "
        f"`{' '.join(here['cpu_flags']) or 'none'}`, torch CPU capability "
        f"`{here['torch_cpu_capability']}`."
    )
)

# %% [markdown]
# ## Where each stage ran
#
# The machine each stage's provenance records. Stages written before the kernels were
# recorded say so; for them the CPU model alone does not say which kernels ran.

# %%
show(
    ch.kernels_table(cfg),
    "The CPU, kernel-selecting instruction sets, torch CPU capability and BLAS core each "
    "stage recorded (`provenance.json`; `lander.book.chapters.ch13_reproducing.kernels_table`).",
    cfg,
    name="kernels",
)

# %% [markdown]
# ## Whole stages re-run
#
# Each row is one `lander verify --full` run, recorded: where it ran, where the shipped
# stage was made, how many of its per-episode records came out identical, which differ,
# and how many of the report's claims move when the re-run replaces the shipped stage.

# %%
reruns = ch.reruns_table(ch.presets_shown(cfg))
if len(reruns):
    show(
        reruns,
        "Recorded whole-stage re-runs (`data/<preset>/reruns/`; "
        "`lander.book.chapters.ch13_reproducing.reruns_table`).",
        cfg,
        name="reruns",
    )
    moves = ch.median_moves(ch.presets_shown(cfg))
    moved = moves[moves["moved by"] != 0]
    display(
        Markdown(
            f"Of the {len(moves)} per-agent medians the re-runs recompute, {len(moved)} moved"
            + (
                f", by at most {moved['moved by'].abs().max():.3g} in their units."
                if len(moved)
                else "."
            )
        )
    )
    for sentence in ch.kernel_agreement(ch.presets_shown(cfg)):
        display(Markdown(sentence))
else:
    display(Markdown("No whole-stage re-run is recorded for this preset yet."))
