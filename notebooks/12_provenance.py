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
# # 12. Provenance
#
# Where every number in this book comes from: which artifact of which stage, made from which
# configuration, at which commit, with which packages, on which computer, and how long it
# took. Each stage writes a `provenance.json` beside its artifacts in
# `data/<preset>/<stage>/`; a stage is *current* only while its configuration hash and the
# provenance of its inputs still match.

# %% tags=["parameters"]
preset = "book"
recompute = False

# %%
# ruff: noqa: E402 (papermill needs the parameters cell before the imports)
from IPython.display import Markdown, display

from lander.book.build import report_setup
from lander.book.kit.layout import show
from lander.book.report import provenance, report
from lander.hashing import config_hash

cfg = report_setup(preset, recompute, namespace=globals())

# %% [markdown]
# ## Stage artifacts
#
# One row per stage: whether it is current, the preset and the hash of the configuration
# sections it depends on, the fingerprints of its inputs, its seeds and episode counts, the
# git commit it was computed at (and whether `lander/` had uncommitted changes), the key
# package versions, the hardware and the wall time in seconds.

# %%
prov = provenance.provenance_table(cfg)
show(
    report.for_reading(prov, "stage"),
    "Every stage's artifacts: status, config hash, seeds, episode counts, commit and wall "
    "time (`provenance.json` of each stage; `lander.book.report.provenance.provenance_table`).",
    cfg,
    name="stages",
    columns=["status", "config hash", "commit", "wall time (s)"],
)
total = prov["wall_time_s"].sum()
display(
    Markdown(
        f"Full configuration hash of preset `{cfg.preset}`: `{config_hash(cfg)}`. "
        f"{(prov['status'] == 'current').sum()} of {len(prov)} stages current; "
        f"recorded wall time of the last run of each stage: {total:,.1f} s in all "
        f"({total / 3600:.2f} h)."
    )
)

# %% [markdown]
# ## Notebooks
#
# The papermill parameters and execution time of each notebook of the last book build
# (`book/notebooks/execution.json`). The record is written after each notebook finishes, so
# this chapter's own run is not in it yet; outside a book build the table may be empty or
# describe an earlier build.

# %%
nbs = provenance.notebook_table()
if nbs.empty:
    display(Markdown("*No book build recorded yet (`make book` writes the record).*"))
else:
    show(
        report.for_reading(nbs, "notebook"),
        "The notebooks of the last book build (`book/notebooks/execution.json`).",
        cfg,
        name="notebooks",
    )
    if set(nbs["preset"]) != {cfg.preset}:
        display(
            Markdown(f"*Note: the recorded build used preset(s) {sorted(set(nbs['preset']))}.*")
        )

# %% [markdown]
# ## Environment
#
# The package versions and hardware of the machine building this page, beside those the
# stages recorded when they ran (*same* is "no" where a stage ran elsewhere or with other
# versions; timings in {doc}`chapter 8 <08_timing>` then describe that other machine).

# %%
env = provenance.environment_table(cfg)
show(
    report.for_reading(env, "item"),
    "Package versions and hardware of this machine beside those the stages recorded.",
    cfg,
    name="environment",
)
if not env["same"].all():
    display(
        Markdown("Differs from the recording machine: " + ", ".join(env.loc[~env["same"], "item"]))
    )

# %% [markdown]
# ## Where each pretraining seed ran
#
# A long pretraining run is resumed from its checkpoints over several sessions, possibly on
# different machines; each piece records where it ran (`seed.json`, "segments"). Seeds
# trained before the pieces were recorded say so.

# %%
segments = provenance.pretrain_segments_table(cfg)
if segments.empty:
    display(Markdown("*No pretraining seed of this preset has finished yet.*"))
else:
    show(
        segments,
        "The pieces of each pretraining seed's run: episodes, start (UTC), CPU, torch and "
        "commit (pretrain stage, `seed_XXX/seed.json`).",
        cfg,
        name="pretrain-segments",
    )

# %% [markdown]
# ## Re-running
#
# Every stage is one command (the console script `lander`, or `python -m lander`). A stage
# refuses to run on missing or stale inputs and says which command to run first.
# `lander status --preset NAME` lists every stage as current, stale (with the reason) or
# missing; `lander reproduce --preset NAME` runs every stage that is missing or stale, in
# order; `make book PRESET=NAME` executes the notebooks and builds this book.

# %%
show(
    report.for_reading(provenance.rerun_table(cfg), "stage"),
    "The command that recomputes each stage, what it needs and its last wall time (s); "
    "under each, what the stage does.",
    cfg,
    name="rerun",
    note="what it does",
)
display(
    Markdown(
        "```\n"
        f"lander status --preset {cfg.preset}\n"
        f"lander reproduce --preset {cfg.preset}\n"
        f"make book PRESET={cfg.preset}\n"
        "```"
    )
)
