"""The ``protocol`` stage (beyond the paper; chapter 10): the paper's whole protocol flown
under a variant that qualified, so that its Table 5 row can be set beside the paper's.

A variant whose free-fall rate lies below every baseline seed's in the sensitivity stage
(chapter 10's rule) is listed in ``sensitivity.protocol_variants`` of the paper-length
preset, which also trains it (``sensitivity.variants``, seeds ``sensitivity.seeds``, at
10,000 episodes). This stage then runs, for each such variant, the stages of sections
3.2 and 4 with the variant's settings and those seeds as the pretrained agents:

    demos -> pretrain -> select -> pareto -> offline -> evaluate

into ``protocol/<variant>/run/<preset>/<stage>/``, the same code as the preset's own
pipeline. Nothing is trained twice: the variant's demonstrations and its finished
sensitivity seeds (``qnet.pt``, ``log.npz``, ``seed.json``: same hash, same files) are
copied in, and the pretrain stage, finding every seed finished, only writes its
provenance. Each nested stage is cached and resumable as in the pipeline, so an
interrupted run resumes at the stage (and the task within it) where it stopped.

It writes ``protocol/evaluate.npz``: every protocol variant's evaluation episodes (the
evaluate stage's records, with ``variant`` in front) and ``protocol/summary.json``: the
agent and A seed each selected. The stage's provenance covers all of it.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd

from lander import artifacts
from lander.config import Config
from lander.pipeline.framework import (
    ALL_STAGES,
    StageRun,
    register_stage,
    require_current,
    stage_path,
    stage_status,
)

#: The pipeline's stages the protocol flies, in order (trajectory and timing do not enter
#: Table 5; the demos and the pretrained seeds are copied in, not recomputed).
PROTOCOL_STAGES = ("pretrain", "select", "pareto", "offline", "evaluate")
#: What of a finished sensitivity seed the pretrain stage reads as a finished seed.
SEED_FILES = ("qnet.pt", "log.npz", "seed.json")


def protocol_root(cfg: Config, variant: str, root: Path | None = None) -> Path:
    """The data root of one variant's protocol run (its stages sit in ``<preset>/<stage>``)."""
    return stage_path(cfg, "protocol", root) / variant / "run"


def protocol_config(cfg: Config, variant: str) -> Config:
    """``cfg`` with variant ``variant``'s settings and ``sensitivity.seeds`` as the
    pretrained agents (the config's validation holds the protocol variants to
    ``sensitivity.variants``, whose seeds the protocol flies)."""
    from lander.choices import check_variants, variant_config

    vcfg = variant_config(check_variants(cfg), variant)
    return replace(vcfg, dqn=replace(vcfg.dqn, seeds=tuple(cfg.sensitivity.seeds)))


def _copy_file(src: Path, dst: Path) -> None:
    """``src`` to ``dst`` atomically (an interrupted copy leaves no partial file)."""
    with artifacts.atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _copy_tree(src: Path, dst: Path) -> None:
    """Every file under ``src`` (its provenance last, so that a half-copied stage is never
    current) to the same place under ``dst``."""
    files = sorted(p for p in src.rglob("*") if p.is_file() and not p.name.startswith("."))
    last = [p for p in files if p.name == artifacts.PROVENANCE_NAME and p.parent == src]
    for p in [p for p in files if p not in last] + last:
        _copy_file(p, dst / p.relative_to(src))


def _seed_in(cfg: Config, variant: str, pcfg: Config, root: Path | None) -> None:
    """The variant's demonstrations and finished sensitivity seeds into its protocol root."""
    from lander.learn.dqn import seed_dir
    from lander.pipeline.sensitivity_stage import variant_demos, variant_dir

    vroot = protocol_root(cfg, variant, root)
    if not stage_status(pcfg, "demos", vroot)["current"]:
        _copy_tree(variant_demos(cfg, variant, root), stage_path(pcfg, "demos", vroot))
    for seed in pcfg.dqn.seeds:
        src = seed_dir(variant_dir(cfg, variant, root), seed)
        dst = seed_dir(stage_path(pcfg, "pretrain", vroot), seed)
        for name in SEED_FILES:
            if not (dst / name).exists():
                _copy_file(src / name, dst / name)


def run_variant_protocol(
    cfg: Config, variant: str, root: Path | None = None, progress: bool = False
) -> dict[str, Any]:
    """One variant's protocol: each stage of :data:`PROTOCOL_STAGES` not yet current, in
    order, under :func:`protocol_config` in :func:`protocol_root`. Returns the stages it
    ran, the selection and the evaluate stage's records (``records``)."""
    from lander.pipeline.stages import load_selection

    pcfg = protocol_config(cfg, variant)
    vroot = protocol_root(cfg, variant, root)
    _seed_in(cfg, variant, pcfg, root)
    ran = []
    for name in PROTOCOL_STAGES:
        if not stage_status(pcfg, name, vroot)["current"]:
            ALL_STAGES[name].run(pcfg, vroot, resume=True, progress=progress)
            ran.append(name)
    records = artifacts.load_records(stage_path(pcfg, "evaluate", vroot) / "episodes.npz")
    return {
        "variant": variant,
        "ran": ran,
        "selection": load_selection(pcfg, vroot),
        "records": records,
    }


@register_stage(
    "protocol",
    ("env", "demos", "dqn", "eqlm", "select", "pareto", "evaluate", "sensitivity"),
    ("sensitivity",),
    "the paper's protocol (select .. evaluate) under each variant that qualified",
    pipeline=False,  # hours under a variant: run by `lander run protocol`, never by `make book`
)
def run_protocol(
    cfg: Config, root: Path | None = None, *, progress: bool = False, **_: Any
) -> dict[str, Any]:
    """:func:`run_variant_protocol` for every ``sensitivity.protocol_variants`` (the
    sensitivity stage must be complete: every variant seed trained and flown), then
    ``evaluate.npz`` and ``summary.json`` of them all, and the stage's provenance."""
    job = StageRun(cfg, "protocol", root)
    require_current(cfg, "sensitivity", root)
    results = [
        run_variant_protocol(cfg, v, root, progress) for v in cfg.sensitivity.protocol_variants
    ]
    frames = [r.pop("records").assign(variant=r["variant"]) for r in results]
    frames = [df[["variant", *df.columns[:-1]]] for df in frames]
    if frames:
        artifacts.save_records(job.out / "evaluate.npz", pd.concat(frames, ignore_index=True))
    summary = {r["variant"]: r["selection"] for r in results}
    artifacts.save_json(job.out / "summary.json", summary)
    return job.finish(
        seeds=list(cfg.sensitivity.seeds),
        episodes={"per_seed": cfg.dqn.episodes, "eval_episodes": cfg.evaluate.eval_episodes},
        extra={"variants": list(cfg.sensitivity.protocol_variants), "ran": results},
    )


def load_protocol(cfg: Config, root: Path | None = None) -> pd.DataFrame | None:
    """``evaluate.npz`` of a current protocol stage (None when the stage is not current or
    no variant has qualified)."""
    if not stage_status(cfg, "protocol", root)["current"]:
        return None
    path = stage_path(cfg, "protocol", root) / "evaluate.npz"
    return artifacts.load_records(path) if path.exists() else None
