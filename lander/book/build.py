"""Executing the notebooks for the book, and the helpers each notebook starts with.

Notebook sources are jupytext percent files (``notebooks/NN_topic.py``): they diff well
and hold no outputs. ``make book PRESET=...`` converts each to ``.ipynb`` and executes it
with papermill into ``book/notebooks/``, then Jupyter Book renders those (execution off).

Parameters are validated: papermill by default only warns about an unknown parameter,
here an unknown or mistyped one stops the build (:func:`validate_parameters`), and the
notebook's first cell checks the preset and the staleness of what it reads
(:func:`notebook_setup`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from lander import artifacts
from lander.book.kit.datafiles import BOOK_DIR
from lander.book.report.provenance import EXECUTED_DIR, NOTEBOOK_DIR
from lander.config import Config, ConfigError, load_config

#: The parameters every notebook accepts, with their types.
PARAMETERS: dict[str, type] = {"preset": str, "recompute": bool}

#: Presets whose missing stages `make book` computes on its own (seconds, not hours).
AUTO_COMPUTE_PRESETS = ("smoke", "smoke-long")
#: What ``make book`` builds when no preset is named (``--preset auto``): the first of these
#: whose every stage is current, so the paper-length run becomes the book the moment it is
#: complete and a fresh clone builds the shipped one at every commit before that.
DEFAULT_BOOK_PRESETS = ("long", "book")


def default_book_preset(root: Path | None = None) -> str:
    """The first of :data:`DEFAULT_BOOK_PRESETS` with every pipeline stage current (the
    last one when none is: its missing stages are then reported as usual)."""
    from lander.pipeline import stages

    for name in DEFAULT_BOOK_PRESETS:
        cfg = load_config(name)
        if all(stages.stage_status(cfg, s, root)["current"] for s in stages.STAGES):
            return name
    return DEFAULT_BOOK_PRESETS[-1]


def notebook_sources() -> list[Path]:
    """The ordered notebook sources."""
    return sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.py"))


def validate_parameters(params: dict[str, Any]) -> None:
    """Refuse unknown or mistyped notebook parameters, naming the valid ones."""
    for key, value in params.items():
        if key not in PARAMETERS:
            raise ConfigError(
                f"unknown notebook parameter {key!r}; valid parameters: {sorted(PARAMETERS)}"
            )
        if not isinstance(value, PARAMETERS[key]):
            raise ConfigError(
                f"notebook parameter {key!r} must be {PARAMETERS[key].__name__}, got {value!r}"
            )


def unknown_parameters(namespace: dict[str, Any]) -> list[str]:
    """Parameters papermill injected into this notebook that are not ours.

    papermill only warns about a parameter the notebook does not declare and injects it
    anyway, as an assignment in a cell that starts with ``# Parameters``; IPython keeps the
    source of every executed cell in ``In``, so the injected names can be read back."""
    names: set[str] = set()
    for src in namespace.get("In", []) or []:
        if not isinstance(src, str) or not src.lstrip().startswith("# Parameters"):
            continue
        for line in src.splitlines():
            line = line.split("#", 1)[0]
            if "=" in line and not line.startswith((" ", "\t")):
                names.add(line.split("=", 1)[0].strip())
    return sorted(n for n in names if n and n not in PARAMETERS)


def notebook_setup(
    preset: str,
    recompute: bool = False,
    stages: tuple[str, ...] = (),
    namespace: dict[str, Any] | None = None,
) -> Config:
    """First call of every notebook: refuse unknown or mistyped parameters (pass
    ``namespace=globals()``), resolve the preset, check that the stages it reads are current
    (or recompute them when ``recompute``), and return the config."""
    if namespace is not None:
        extra = unknown_parameters(namespace)
        if extra:
            raise ConfigError(
                f"unknown notebook parameters {extra}; valid parameters: {sorted(PARAMETERS)}"
            )
    validate_parameters({"preset": preset, "recompute": recompute})
    cfg = load_config(preset)
    from lander.pipeline import stages as pipeline_stages
    from lander.pipeline.framework import remember_statuses
    from lander.pipeline.parallel import limit_threads

    # what a notebook recomputes from the artifacts (eq 9 matrices, the closed-form check)
    # runs on one BLAS thread, as the stages do: the same numbers, and no oversubscription
    limit_threads()
    # a notebook's kernel (its globals hold IPython's get_ipython) reads the same stages
    # in cell after cell: each status once for the kernel's life
    if namespace is not None and "get_ipython" in namespace:
        remember_statuses()

    for stage in stages:
        st = pipeline_stages.stage_status(cfg, stage)
        if st["current"]:
            continue
        if not recompute:
            raise artifacts.ArtifactError(
                f"stage {stage!r} of preset {preset!r} is {st['reason']}; run "
                f"`lander run {stage} --preset {preset}` or execute with recompute=True"
            )
        pipeline_stages.STAGES[stage].run(cfg, resume=True)
    return cfg


def scale_banner(cfg: Config) -> str:
    """The scale statement printed at the top of every page."""
    return f"**Preset `{cfg.preset}`.** {cfg.scale_note}."


def chapter_setup(
    preset: str,
    recompute: bool = False,
    *,
    namespace: dict[str, Any],
    stages: tuple[str, ...],
    caption: Callable[..., str] | None = None,
) -> tuple[Config, Callable[..., str] | None]:
    """The first cell of a chapter: :func:`notebook_setup` over the ``stages`` it reads, the
    scale banner shown, and the chapter's figure ``caption`` function with the preset and
    its scale note filled in (None without one); returns (config, caption)."""
    from IPython.display import Markdown, display

    cfg = notebook_setup(preset, recompute, stages, namespace)
    cap = (
        None if caption is None else partial(caption, preset=cfg.preset, scale_note=cfg.scale_note)
    )
    display(Markdown(scale_banner(cfg)))
    return cfg, cap


def report_setup(preset: str, recompute: bool = False, *, namespace: dict[str, Any]) -> Config:
    """The setup of the chapters that read every stage (the report, chapter 11, and the
    provenance, chapter 12): :func:`chapter_setup` over every stage of the pipeline."""
    from lander.pipeline import stages

    return chapter_setup(preset, recompute, namespace=namespace, stages=tuple(stages.STAGES))[0]


def _estimate_seconds(cfg: Config, stage: str) -> float:
    """Rough recomputation time from measured per-unit rates on the 2-core machine."""
    # Rates measured on the project's 2-core machine in the book run: 312 steps (one update
    # each) per pretraining episode on average, 5.9 ms per step with both cores busy
    # (4,624 s for 2,500 episodes); an EQLM episode ~0.2 s (bench/bench_gpu.py).
    workers = max(1, cfg.run.workers)
    if stage == "demos":
        return cfg.demos.n_demos * 0.8 / workers + 10
    if stage == "pretrain":
        remaining = sum(cfg.dqn.episodes - episodes_done(cfg, s) for s in cfg.dqn.seeds)
        return remaining * 312 * 5.9e-3 / min(workers, len(cfg.dqn.seeds))
    from lander.pipeline.study import STUDY_VARIANTS

    per_ep = 0.2
    sc = cfg.select
    counts = {
        "select": (len(cfg.dqn.seeds) * sc.init_seeds + sc.best_agent_seeds - sc.init_seeds)
        * sc.episodes
        / workers,
        "pareto": 31 * cfg.pareto.episodes / workers,
        "offline": cfg.evaluate.offline_episodes,
        "init-study": (
            len(STUDY_VARIANTS) * (cfg.study.offline_episodes + cfg.study.online_episodes)
            + 3 * cfg.study.a_seeds * cfg.study.seed_episodes
        )
        / workers,
        "evaluate": 3 * cfg.evaluate.eval_episodes / min(workers, 3),
        "trajectory": 1,
        "timing": cfg.evaluate.timing_updates / 70,
    }
    return counts.get(stage, 0) * per_ep


def episodes_done(cfg: Config, seed: int) -> int:
    """Pretraining episodes a seed has finished (from its checkpoint), 0 when it has none.

    Raises :class:`lander.artifacts.ArtifactError` for a checkpoint that cannot be read or
    is not a pretraining checkpoint: a status line must not report a corrupt file as a seed
    that has not started (resuming from it would refuse it too)."""
    from lander.learn.dqn import seed_dir
    from lander.pipeline.stages import stage_path

    d = seed_dir(stage_path(cfg, "pretrain"), seed)
    if (d / "qnet.pt").exists() and (d / "log.npz").exists():
        return cfg.dqn.episodes
    ck = d / "checkpoint.pt"
    if not ck.exists():
        return 0
    try:
        return int(artifacts.load_torch(ck)["episode"])
    except (KeyError, TypeError, ValueError) as exc:
        raise artifacts.ArtifactError(f"{ck} is not a pretraining checkpoint ({exc!r})") from exc


def _duration(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{max(1, round(seconds / 60))} min"


#: Every stage the smoke books read, in the order ``make smoke-data`` (and a smoke book from
#: a fresh clone) makes them: each quick preset's pipeline (the longer twin first), the
#: twin's gap stage once more, so that each gap stage finds the other's finished seeds,
#: and its bellman stage, which reads it; then both sensitivity stages and the twin's
#: protocol stage (chapter 10; outside the pipeline, so ``lander reproduce`` leaves them).
SMOKE_STEPS: tuple[tuple[str, str], ...] = (
    ("reproduce", "smoke-long"),
    ("reproduce", "smoke"),
    ("gap", "smoke-long"),
    ("bellman", "smoke-long"),
    ("sensitivity", "smoke-long"),
    ("sensitivity", "smoke"),
    ("protocol", "smoke-long"),
)


def smoke_data_missing(root: Path | None = None) -> list[str]:
    """'preset/stage' of every stage of :data:`SMOKE_STEPS` that is missing or stale."""
    from lander.pipeline import stages

    out = []
    for step, preset in SMOKE_STEPS:
        cfg = load_config(preset)
        names = stages.STAGES if step == "reproduce" else (step,)
        out += [
            f"{preset}/{s}"
            for s in names
            if not stages.stage_status(cfg, s, root)["current"] and f"{preset}/{s}" not in out
        ]
    return out


def make_smoke_data(progress: bool = False, root: Path | None = None) -> None:
    """Both quick presets' data from empty folders, step by step (:data:`SMOKE_STEPS`)."""
    import shutil

    from lander.pipeline import stages

    for preset in AUTO_COMPUTE_PRESETS:
        shutil.rmtree(artifacts.stage_dir(preset, "", root), ignore_errors=True)
    for step, preset in SMOKE_STEPS:
        cfg = load_config(preset)
        if step == "reproduce":
            for name, stage in stages.STAGES.items():
                if not stages.stage_status(cfg, name, root)["current"]:
                    print(f"[{preset}] {name}", flush=True)
                    stage.run(cfg, root, resume=True, progress=progress)
        else:
            print(f"[{preset}] {step}", flush=True)
            stages.ALL_STAGES[step].run(cfg, root, resume=True, progress=progress)


def check_or_compute(cfg: Config) -> list[str]:
    """Stages that are missing or stale; for the quick presets, everything their book reads
    is made here instead when any of it is (:func:`make_smoke_data`, a few minutes)."""
    from lander.pipeline import stages

    if cfg.preset in AUTO_COMPUTE_PRESETS:
        missing = smoke_data_missing()
        if missing:
            print(f"making the smoke data ({len(missing)} stages missing or stale)", flush=True)
            make_smoke_data()
        return []
    return [s for s in stages.STAGES if not stages.stage_status(cfg, s)["current"]]


def execute_notebooks(cfg: Config, overrides: list[str] | None = None) -> int:
    """Convert and execute every notebook under ``cfg.preset`` into ``book/notebooks``."""
    if overrides:
        raise ConfigError(
            "the book is built from a named preset only; --set overrides would make its "
            "artifacts disagree with the preset's hash"
        )
    bad = check_or_compute(cfg)
    if bad:
        from lander.pipeline import stages

        lines = [f"the {cfg.preset!r} artifacts of these stages are missing or stale:"]
        total = 0.0
        for s in bad:
            st = stages.stage_status(cfg, s)
            est = _estimate_seconds(cfg, s)
            total += est
            lines.append(f"  {s:<11} {st['reason']}  (recompute ~{_duration(est)})")
        lines.append(
            f"recomputing would take about {_duration(total)} on a 2-core machine: "
            f"`.venv/bin/python -m lander reproduce --preset {cfg.preset}`; "
            "or build the quick smoke book with `make book PRESET=smoke`"
        )
        print("\n".join(lines))
        return 4
    import os

    import jupytext
    import papermill as pm

    from lander.book.kit import datafiles

    EXECUTED_DIR.mkdir(parents=True, exist_ok=True)
    datafiles.reset()
    params = {"preset": cfg.preset, "recompute": False}
    validate_parameters(params)
    timings = []
    for src in notebook_sources():
        nb = jupytext.read(src)
        declared = _declared_parameters(nb)
        missing = set(PARAMETERS) - declared
        if missing:
            raise ConfigError(f"{src.name}: its parameters cell lacks {sorted(missing)}")
        raw = EXECUTED_DIR / f".{src.stem}.source.ipynb"
        jupytext.write(nb, raw)
        out = EXECUTED_DIR / f"{src.stem}.ipynb"
        t0 = time.perf_counter()
        print(f"executing {src.name} (preset {cfg.preset})", flush=True)
        # the kernel names the data files of this page's tables and figures after it
        os.environ[datafiles.PAGE_ENV] = src.stem
        try:
            pm.execute_notebook(
                str(raw),
                str(out),
                parameters=params,
                kernel_name="python3",
                progress_bar=False,
                cwd=str(EXECUTED_DIR),
            )
        finally:
            os.environ.pop(datafiles.PAGE_ENV, None)
        raw.unlink()
        tag_for_readers(out)
        timings.append(
            {
                "notebook": src.name,
                "parameters": params,
                "duration_s": round(time.perf_counter() - t0, 2),
            }
        )
        # written after every notebook, so the provenance chapter sees those before it
        artifacts.save_json(
            EXECUTED_DIR / "execution.json",
            {"preset": cfg.preset, "notebooks": timings, "finished": artifacts.now_iso()},
        )
    write_summary(cfg)
    return 0


#: The intro's summary of the build, written by :func:`write_summary` (not committed).
SUMMARY_PATH = BOOK_DIR / "generated" / "summary.md"


def write_summary(cfg: Config, path: Path = SUMMARY_PATH) -> Path:
    """The one-screen summary the intro includes: the findings in a few sentences
    (``sensitivity.headline_markdown``), then claims reproduced per paper item and the
    grading rule, computed from this preset's artifacts (``report.summary_markdown``)."""
    from lander.book.report import claims, report, sensitivity_findings
    from lander.pipeline.framework import status_once

    with status_once():
        headline = sensitivity_findings.headline_markdown(sensitivity_findings.findings(cfg))
        rep = claims.build_report(cfg, rng_seed=0)
    text = headline + "\n\n" + report.summary_markdown(rep, cfg)
    path.parent.mkdir(parents=True, exist_ok=True)
    artifacts.write_bytes(path, (text + "\n").encode())
    return path


#: Cell tags that myst-nb acts on, and what this book gives them.
READER_TAGS = ("remove-cell", "remove-input", "hide-input")


def tag_for_readers(path: Path) -> dict[str, int]:
    """Keep code out of the reader's way in an executed notebook (rewritten in place).

    * the parameters cell and papermill's injected-parameters cell: ``remove-cell``;
    * the setup cell right after them (imports, ``notebook_setup``): ``remove-input``, so
      its output (the scale banner) stays;
    * every other code cell: ``hide-input`` (the code behind a toggle, the output shown),
      unless the notebook already tagged it with one of :data:`READER_TAGS`;
    * outputs that would show nothing but an object's repr, such as an empty Markdown
      display (``<IPython.core.display.Markdown object>``), are dropped.

    Returns the count of cells per tag given.
    """
    import nbformat

    nb = nbformat.read(str(path), as_version=4)
    counts = dict.fromkeys(READER_TAGS, 0)
    setup_pending = True
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        tags = list(cell.metadata.get("tags", []))
        if any(t in tags for t in READER_TAGS):
            pass
        elif {"parameters", "injected-parameters"} & set(tags):
            tags.append("remove-cell")
        elif setup_pending:
            tags.append("remove-input")
            setup_pending = False
        else:
            tags.append("hide-input")
        for t in READER_TAGS:
            counts[t] += t in tags
        cell.metadata["tags"] = tags
        cell.outputs = [o for o in cell.get("outputs", []) if not _empty_display(o)]
    nbformat.write(nb, str(path))
    return counts


def _empty_display(output) -> bool:
    """True for a display whose only content for a reader is blank Markdown."""
    if output.get("output_type") not in ("display_data", "execute_result"):
        return False
    data = output.get("data", {})
    md = data.get("text/markdown")
    return md is not None and not str(md).strip()


def _declared_parameters(nb) -> set[str]:
    for cell in nb.cells:
        if cell.cell_type == "code" and "parameters" in cell.metadata.get("tags", []):
            names = set()
            for line in cell.source.splitlines():
                line = line.split("#", 1)[0].strip()
                if "=" in line:
                    names.add(line.split("=", 1)[0].strip())
            return names
    return set()
