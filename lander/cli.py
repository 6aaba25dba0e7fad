"""Command line: ``lander run STAGE --preset NAME``, ``status``, ``reproduce``, ``verify``,
``checksum``."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from lander.config import ConfigError, load_config, preset_names


def _config(args: argparse.Namespace):
    overrides = list(args.set or [])
    for flag in ("backend", "address", "device"):
        value = getattr(args, flag, None)
        if value is not None:
            overrides.append(f"run.{flag}={value}")
    return load_config(args.preset, overrides)


def _cmd_run(args: argparse.Namespace) -> int:
    from lander.pipeline import stages

    cfg = _config(args)
    stage = stages.ALL_STAGES[args.stage]
    kwargs: dict[str, Any] = {"resume": args.resume, "progress": not args.quiet}
    if args.seed:
        kwargs["seeds"] = args.seed
    if args.stop_after is not None:
        kwargs["stop_after"] = args.stop_after
    result = stage.run(cfg, **kwargs)
    if not args.quiet:
        brief = {k: v for k, v in result.items() if k not in ("config", "versions", "hardware")}
        print(json.dumps(brief, indent=2, default=str)[:4000])
    return 0


def _mark(r: dict[str, Any]) -> str:
    """A stage's state in one word."""
    if r["current"]:
        return "current"
    if r.get("modified"):
        return "MODIFIED"
    return "STALE" if r["exists"] else "missing"


def _reason(cfg, r: dict[str, Any]) -> str:
    """Why a stage is in its state, and who is running it now."""
    from lander.pipeline import stages

    holder = stages.running(cfg, r["stage"])
    return f"{r['reason']}; being run by {holder}" if holder else r["reason"]


def _episodes_done_text(cfg, seed: int) -> str:
    """A seed's pretraining episodes for the status line, or why its checkpoint is unusable."""
    from lander.artifacts import ArtifactError
    from lander.book.build import episodes_done

    try:
        return str(episodes_done(cfg, seed))
    except ArtifactError as exc:
        return f"UNREADABLE ({exc})"


def _cmd_status(args: argparse.Namespace) -> int:
    from lander.pipeline.framework import status_once

    with status_once():  # a read-only command: each stage's status once
        return _status(args)


def _status(args: argparse.Namespace) -> int:
    from lander.pipeline import stages

    cfg = _config(args)
    rows = [stages.stage_status(cfg, s) for s in stages.STAGES]
    print(f"preset {cfg.preset}: {cfg.scale_note}")
    for r in rows:
        h = r.get("config_hash", "-")
        print(f"  {r['stage']:<11} {_mark(r):<8} hash={h!s:<17} {_reason(cfg, r)}")
        if r["stage"] == "pretrain" and not r["current"]:
            done = ", ".join(f"seed {s}: {_episodes_done_text(cfg, s)}" for s in cfg.dqn.seeds)
            print(f"  {'':<11} checkpoints: {done} of {cfg.dqn.episodes} episodes")
    _print_sensitivity_status(cfg)
    if cfg.compare_with:
        from lander.book.report.lengths import progress_sentence

        # the other length the book sets beside this run (read only: nothing depends on it)
        print(f"compared with: {progress_sentence(cfg)}")
    return 1 if args.check and not all(r["current"] for r in rows) else 0


def _print_sensitivity_status(cfg) -> None:
    """The sensitivity stage (outside the pipeline: run by `lander run sensitivity`)."""
    from lander.pipeline import sensitivity_stage, stages

    r = stages.stage_status(cfg, "sensitivity")
    try:
        done = sensitivity_stage.finished_tasks(cfg)
        planned = sensitivity_stage.planned_tasks(cfg)
    except ConfigError as exc:  # e.g. dqn.seeds overridden without sensitivity.seeds
        print(f"beyond the pipeline:\n  {'sensitivity':<11} not planned: {exc}")
        return
    print(
        f"beyond the pipeline (lander run sensitivity --preset {cfg.preset}):\n"
        f"  {'sensitivity':<11} {_mark(r):<8} {len(done)} of {len(planned)} tasks finished "
        f"(variant, seed); variants {', '.join(cfg.sensitivity.variants) or 'none'}"
    )
    _print_protocol_status(cfg)
    running = sensitivity_stage.partial_logs(cfg)
    if running:
        print(
            f"  {'':<11} in progress: "
            + ", ".join(
                f"{v} seed {s}: {len(log['reward']):,} of {cfg.dqn.episodes:,} episodes"
                for (v, s), log in running.items()
            )
        )


def _print_protocol_status(cfg) -> None:
    """The protocol stage, when the preset lists variants for it (outside the pipeline:
    run by `lander run protocol`)."""
    from lander.pipeline import stages

    variants = cfg.sensitivity.protocol_variants
    if not variants:
        return
    r = stages.stage_status(cfg, "protocol")
    why = "" if r["current"] else f"; {_reason(cfg, r)}"
    print(
        f"  {'protocol':<11} {_mark(r):<8} the paper's protocol under {', '.join(variants)} "
        f"(lander run protocol --preset {cfg.preset}){why}"
    )


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from lander.pipeline import stages

    cfg = _config(args)
    for name, stage in stages.STAGES.items():
        st = stages.stage_status(cfg, name)
        if st["current"]:
            if not args.quiet:
                print(f"{name}: current, skipped")
            continue
        if not args.quiet:
            print(f"{name}: {st['reason']}; running ({stage.description})", flush=True)
        stage.run(cfg, resume=True, progress=not args.quiet)
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from lander.pipeline import verify

    cfg = _config(args)
    if args.full:
        from pathlib import Path

        from lander.book.chapters.ch13_reproducing import verdict_moves
        from lander.pipeline import rerun

        scratch = Path(args.scratch) if args.scratch else None
        rec = rerun.full_rerun(cfg, args.full, scratch=scratch, report=verdict_moves)
        path = rerun.write_record(cfg, rec)
        print(rerun.record_sentence(rec))
        for name, f in rec["files"].items():
            for d in f.get("differing", [])[:20]:
                print(f"  {name}: {d}")
        print(f"record: {path}")
        return 0
    if args.kernels:
        return _verify_emulated(args)
    ok = verify.verify(cfg, quiet=args.quiet)
    return 0 if ok else 1


def _verify_emulated(args: argparse.Namespace) -> int:
    """``verify --kernels avx2``: the same checks in a child process whose numpy and torch
    run their AVX2 kernels (:data:`lander.pipeline.kernels.EMULATE_AVX2`), another CPU kind
    emulated on this machine; said and skipped where this machine's own kernels are that
    kind already."""
    import os
    import subprocess
    import sys

    from lander.pipeline import kernels as kn

    env = {**os.environ, **kn.EMULATE_AVX2, kn.EMULATED_MARK: args.kernels}
    probe = "from lander.pipeline import kernels as k; print(repr(k.this_machine().kind()))"
    child = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True
    )
    own = kn.this_machine()
    if child.stdout.strip() == repr(own.kind()):
        print(
            f"verify --kernels {args.kernels}: this machine's own kernels are that kind "
            f"already ({own.label()}); the emulated run would repeat the first, skipped"
        )
        return 0
    argv = [a for a in sys.argv[1:] if not a.startswith("--kernels")]
    if "--kernels" in sys.argv:  # the separate-value form: drop its value too
        i = sys.argv.index("--kernels")
        argv = sys.argv[1:i] + sys.argv[i + 2 :]
    print(
        f"verify --kernels {args.kernels}: the checks again with numpy's and torch's "
        f"AVX-512 paths switched off, EMULATED on {own.label()} (not another machine)",
        flush=True,
    )
    return subprocess.run([sys.executable, "-m", "lander", *argv], env=env).returncode


def _cmd_checksum(args: argparse.Namespace) -> int:
    from lander.pipeline import stages

    cfg = _config(args)
    for name, what in stages.add_checksums(cfg):
        if not args.quiet:
            print(f"  {name:<13} {what}")
    bad = [s for s in stages.STAGES if not stages.stage_status(cfg, s)["current"]]
    if bad and not args.quiet:
        print(f"not current: {', '.join(bad)} (see `lander status --preset {cfg.preset}`)")
    return 0


def _cmd_book_notebooks(args: argparse.Namespace) -> int:
    from lander.book import build as bookbuild

    if args.preset == "auto":
        args.preset = bookbuild.default_book_preset()
        print(
            f"building the book of preset {args.preset!r} (the first complete of "
            f"{list(bookbuild.DEFAULT_BOOK_PRESETS)})",
            flush=True,
        )
    cfg = _config(args)
    return bookbuild.execute_notebooks(cfg, overrides=args.set or [])


def _cmd_smoke_data(args: argparse.Namespace) -> int:
    from lander.book import build as bookbuild

    bookbuild.make_smoke_data(progress=not args.quiet)
    missing = bookbuild.smoke_data_missing()
    if missing:
        print(f"still missing or stale: {', '.join(missing)}")
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    from lander.pipeline import stages

    p = argparse.ArgumentParser(prog="lander", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("--preset", default="book", help=f"one of {preset_names()}")
        sp.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override a config leaf, e.g. dqn.episodes=200 (repeatable)",
        )
        sp.add_argument("--quiet", action="store_true", help="no progress output")
        sp.add_argument(
            "--backend",
            choices=["local", "ray"],
            default=None,
            help="where independent seeds/pairs run (default local)",
        )
        sp.add_argument("--address", default=None, help="an existing Ray cluster's address")
        sp.add_argument(
            "--device",
            choices=["cpu", "cuda"],
            default=None,
            help="torch device of the networks (default cpu)",
        )

    r = sub.add_parser("run", help="run one stage")
    r.add_argument("stage", choices=list(stages.ALL_STAGES))
    common(r)
    r.add_argument("--seed", type=int, action="append", help="only these seeds (repeatable)")
    r.add_argument("--resume", action="store_true", help="continue from checkpoints")
    r.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="stop each seed after this many episodes in total (resumable pieces)",
    )
    r.set_defaults(fn=_cmd_run)
    s = sub.add_parser("status", help="which artifacts exist and whether they are current")
    common(s)
    s.add_argument("--check", action="store_true", help="exit with 1 unless every stage is current")
    s.set_defaults(fn=_cmd_status)
    rp = sub.add_parser("reproduce", help="run every stage that is missing or stale")
    common(rp)
    rp.set_defaults(fn=_cmd_reproduce)
    v = sub.add_parser("verify", help="re-run short prefixes and compare with shipped records")
    common(v)
    v.add_argument(
        "--full",
        metavar="STAGE",
        help="re-run the whole stage into a scratch folder, compare every episode, and "
        "write the record data/<preset>/reruns/<stage>-<cpu>.json",
    )
    v.add_argument("--scratch", help="keep the re-run in this folder (default: a temporary one)")
    v.add_argument(
        "--kernels",
        choices=["avx2"],
        help="run the checks with another CPU kind's kernels, emulated on this machine "
        "(numpy's and torch's AVX-512 paths off); skipped where they are this machine's own",
    )
    v.set_defaults(fn=_cmd_verify)
    c = sub.add_parser(
        "checksum",
        help="record the checksums of finished stages' files where their provenance has none",
        description=(
            "Record the SHA-256 of every file of each finished stage whose provenance.json "
            "has no checksums (artifacts written before they were recorded), without "
            "recomputing anything; stages stale for another reason, stages that have "
            "checksums and stages still running are left as they are. Run `lander verify` "
            "afterwards to re-derive what the files hold."
        ),
    )
    common(c)
    c.set_defaults(fn=_cmd_checksum)
    b = sub.add_parser(
        "book-notebooks",
        help="execute the notebooks with papermill (--preset auto: the first complete of "
        "long, book)",
    )
    common(b)
    b.set_defaults(fn=_cmd_book_notebooks)
    sd = sub.add_parser(
        "smoke-data",
        help="every stage the smoke books read (smoke and smoke-long), from empty folders",
    )
    sd.add_argument("--quiet", action="store_true", help="no progress output")
    sd.set_defaults(fn=_cmd_smoke_data)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lander`` console script and ``python -m lander``."""
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except ConfigError as exc:
        print(f"lander: configuration error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        from lander.artifacts import ArtifactError

        if isinstance(exc, ArtifactError):
            print(f"lander: {exc}", file=sys.stderr)
            return 3
        raise
