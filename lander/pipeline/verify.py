"""``lander verify``: re-run short prefixes from scratch and compare with the shipped records,
and re-derive the decisions the stages took from their records.

Anyone can confirm that the shipped numbers came from this code: the first episodes of
one pretraining seed and of one sensitivity variant's, and the first episodes of runs of
every EQLM stage (select, pareto, offline, evaluate), and two of the bellman stage's
flights with their residuals, are recomputed from the committed inputs and must equal the
committed records exactly (same machine type;
floating-point results can differ across CPU instruction sets). The best agent and A
seed are re-derived from the select stage's records and the Pareto front and pair from
the pareto stage's, by the functions the stages decide with
(:func:`lander.pipeline.stages.selection_summary`,
:func:`~lander.pipeline.stages.pareto_summary`), and must equal ``selection.json`` and
``pareto.json``; the stages after them must have run with that choice.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from lander import artifacts
from lander.config import Config
from lander.pipeline import kernels as kn
from lander.pipeline import stages

PRETRAIN_PREFIX = 20
OFFLINE_PREFIX = 10
EQLM_PREFIX = 5


def _shipped_seed_log(d: Path) -> tuple[dict[str, np.ndarray] | None, kn.Kernels | None]:
    """A seed folder's log (finished, or checkpointed in a run still going) and the kernels
    its first episodes ran on (its first run segment's hardware; None if not recorded)."""
    if (d / "log.npz").exists():
        segments = artifacts.load_json(d / "seed.json").get("segments", [])
        return artifacts.load_npz(d / "log.npz"), kn.kernels_of(kn.segment_hardware(segments))
    if (d / "checkpoint.pt").exists():  # a run still in progress: its checkpointed log
        from lander.learn.dqn import checkpoint_segments

        ck = artifacts.load_torch(d / "checkpoint.pt")
        hw = kn.segment_hardware(checkpoint_segments(ck))
        return {k: v.numpy() for k, v in ck["log"].items()}, kn.kernels_of(hw)
    return None, None


def _shipped_pretrain_log(cfg: Config, seed: int):
    from lander.learn.dqn import seed_dir

    return _shipped_seed_log(seed_dir(stages.stage_path(cfg, "pretrain"), seed))


def _compare_logs(label: str, shipped, made_on, log, n: int, here: kn.Kernels):
    cols = sorted(log)
    cmp = kn.compare_columns(
        {k: shipped[k][:n] for k in cols},
        {k: log[k][:n] for k in cols},
        exact=kn.is_exact(made_on, here),
    )
    return kn.judge(f"{label}: first {n} episodes ({len(cols)} fields)", cmp, made_on, here)


def _here(here: kn.Kernels | None) -> kn.Kernels:
    return kn.this_machine() if here is None else here


def verify_pretrain(
    cfg: Config, seed: int, episodes: int = PRETRAIN_PREFIX, here: kn.Kernels | None = None
) -> tuple[bool, str]:
    """Recompute the first ``episodes`` pretraining episodes of ``seed`` and compare."""
    from lander.learn.dqn import train_seed
    from lander.learn.replay import Transitions

    st = stages.stage_status(cfg, "pretrain")
    if st["exists"] and not st["current"]:  # a finished stage; a run in progress has none
        return False, f"pretrain stage not current ({st['reason']})"
    shipped, made_on = _shipped_pretrain_log(cfg, seed)
    if shipped is None:
        return False, f"no shipped pretraining log for seed {seed}"
    episodes = min(episodes, cfg.dqn.episodes)
    n = min(episodes, len(shipped["reward"]))
    if n < episodes:
        return False, f"the shipped log of seed {seed} has only {n} episodes"
    demos = Transitions.load(stages.require_current(cfg, "demos") / "demonstrations.npz")
    with tempfile.TemporaryDirectory() as tmp:
        log = train_seed(cfg, seed, demos, Path(tmp), stop_after=n, progress=False)
    return _compare_logs(f"pretrain seed {seed}", shipped, made_on, log, n, _here(here))


def _variant_log(cfg: Config, variant: str, seed: int):
    from lander.learn.dqn import seed_dir
    from lander.pipeline.sensitivity_stage import variant_dir

    return _shipped_seed_log(seed_dir(variant_dir(cfg, variant), seed))


def verify_sensitivity(
    cfg: Config, episodes: int = PRETRAIN_PREFIX, here: kn.Kernels | None = None
) -> tuple[bool | None, str]:
    """Recompute the first ``episodes`` pretraining episodes of the first variant of
    ``sensitivity.variants`` with a shipped log (finished, or checkpointed in a run still
    going), under that variant's config, and compare; skipped (None) when no variant has
    trained that far yet."""
    from lander.choices import variant_config
    from lander.learn.dqn import train_seed
    from lander.learn.replay import Transitions
    from lander.pipeline.sensitivity_stage import variant_demos

    for variant in cfg.sensitivity.variants:
        for seed in cfg.sensitivity.seeds:
            shipped, made_on = _variant_log(cfg, variant, seed)
            if shipped is None or len(shipped["reward"]) < min(episodes, cfg.dqn.episodes):
                continue
            vcfg = variant_config(cfg, variant)
            n = min(episodes, cfg.dqn.episodes)
            demos = Transitions.load(variant_demos(cfg, variant) / "demonstrations.npz")
            with tempfile.TemporaryDirectory() as tmp:
                log = train_seed(vcfg, seed, demos, Path(tmp), stop_after=n, progress=False)
            label = f"sensitivity {variant} seed {seed} pretraining"
            return _compare_logs(label, shipped, made_on, log, n, _here(here))
    return None, "sensitivity: no variant has trained its first episodes yet (skipped)"


def stage_kernels(cfg: Config, stage: str) -> kn.Kernels | None:
    """The kernels a shipped stage was made on (its provenance's hardware), or None."""
    prov = stages.stage_path(cfg, stage) / "provenance.json"
    return kn.kernels_of(artifacts.load_json(prov).get("hardware")) if prov.exists() else None


def _verify_prefix(
    cfg: Config,
    stage: str,
    label: str,
    where: dict,
    run: dict,
    episodes: int,
    here: kn.Kernels | None = None,
) -> tuple[bool, str]:
    """Re-run the first ``episodes`` of one task of ``stage`` (:func:`eqlm_run` arguments
    ``run``) and compare with the shipped records whose columns equal ``where``."""
    st = stages.stage_status(cfg, stage)
    if not st["current"]:
        return False, f"{stage} stage not current ({st['reason']})"
    shipped = stages.load_records(cfg, stage, include_diverged=True)
    for col, value in where.items():
        shipped = shipped[shipped[col] == value]
    if shipped.empty:
        return False, f"{label}: no shipped episodes"
    episodes = min(episodes, len(shipped))  # a smoke run's tasks are shorter than the prefix
    ours = stages.records_frame(stages.eqlm_run(cfg, stage, episodes=episodes, **run))
    cols = [c for c in ours.columns if c in shipped.columns]
    head = shipped.iloc[:episodes][cols].reset_index(drop=True)
    here, made_on = _here(here), stage_kernels(cfg, stage)
    cmp = kn.compare_columns(
        {c: head[c].to_numpy() for c in cols},
        {c: ours[c].to_numpy() for c in cols},
        exact=kn.is_exact(made_on, here),
    )
    return kn.judge(f"{label}: first {episodes} episodes ({len(cols)} columns)", cmp, made_on, here)


def _common(cfg: Config, agent_seed: int, init_seed: int) -> dict:
    return dict(
        qnet_path=stages.pretrained_qnet_path(cfg, agent_seed, None),
        demos_dir=str(stages.require_current(cfg, "demos")),
        agent_seed=agent_seed,
        init_seed=init_seed,
    )


def verify_select(cfg: Config, episodes: int = EQLM_PREFIX) -> list[tuple[bool, str]]:
    """The first episodes of the first pretrained agent's A seed 0 and of the best agent's
    best A seed (online EQLM runs of the select stage)."""
    sel = stages.load_selection(cfg)
    runs = [(cfg.dqn.seeds[0], 0), (sel["best_agent"], sel["best_init_seed"])]
    out = []
    for a, i in dict.fromkeys(runs):
        out.append(
            _verify_prefix(
                cfg,
                "select",
                f"select agent {a} A seed {i}",
                {"agent_seed": a, "init_seed": i},
                {**_common(cfg, a, i), "mode": "online"},
                episodes,
            )
        )
    return out


def verify_pareto(cfg: Config, episodes: int = EQLM_PREFIX) -> tuple[bool, str]:
    """The first episodes of the selected (minibatch, steps per update) pair."""
    s = stages.selected_run(cfg, None)
    k, n = s["minibatch"], s["steps_per_update"]
    return _verify_prefix(
        cfg,
        "pareto",
        f"pareto pair ({k}, {n})",
        {"minibatch": k, "steps_per_update": n},
        {
            **_common(cfg, s["agent_seed"], s["init_seed"]),
            "mode": "online",
            "minibatch": k,
            "steps_per_update": n,
        },
        episodes,
    )


def verify_offline(cfg: Config, episodes: int = OFFLINE_PREFIX) -> tuple[bool, str]:
    """Recompute the first ``episodes`` offline EQLM episodes (carried) and compare."""
    s = stages.selected_run(cfg, None)
    return _verify_prefix(
        cfg,
        "offline",
        "offline",
        {},
        {
            **_common(cfg, s["agent_seed"], s["init_seed"]),
            "mode": "offline",
            "minibatch": s["minibatch"],
            "steps_per_update": s["steps_per_update"],
        },
        episodes,
    )


def verify_evaluate(cfg: Config, episodes: int = EQLM_PREFIX) -> list[tuple[bool, str]]:
    """The first episodes of each of the three evaluated agents (Table 5)."""
    s = stages.selected_run(cfg, None)
    state = str(stages.require_current(cfg, "offline") / "offline_state.npz")
    base = {
        **_common(cfg, s["agent_seed"], s["init_seed"]),
        "minibatch": s["minibatch"],
        "steps_per_update": s["steps_per_update"],
    }
    agents = {
        "pretrained": {"mode": "fixed"},
        "offline_updated": {"mode": "fixed", "state_path": state},
        "online_updated": {"mode": "online", "state_path": state},
    }
    return [
        _verify_prefix(cfg, "evaluate", f"evaluate {a}", {"agent": a}, {**base, **kw}, episodes)
        for a, kw in agents.items()
    ]


def _differences(shipped: dict, derived: dict) -> list[str]:
    return sorted(k for k in set(shipped) | set(derived) if shipped.get(k) != derived.get(k))


def verify_selection_decision(cfg: Config) -> tuple[bool, str]:
    """Re-derive ``selection.json`` (best agent, best A seed, every score) from the select
    stage's records and compare."""
    d = stages.stage_path(cfg, "select")
    shipped = artifacts.load_json(d / "selection.json")
    records = artifacts.load_records(d / "episodes.npz")
    derived = stages.selection_summary(cfg, records)
    label = "select decision"
    bad = _differences(shipped, derived)
    for key, what in (("best_agent", "best agent"), ("best_init_seed", "best A seed")):
        if key in bad:
            return False, (
                f"{label}: selection.json says {what} {shipped.get(key)}, its "
                f"{len(records)} records give {derived[key]}"
            )
    if bad:
        return False, f"{label}: selection.json's {bad} differ from those of its records"
    return True, (
        f"{label}: best agent {derived['best_agent']}, best A seed "
        f"{derived['best_init_seed']} and {len(derived['run_scores'])} run scores re-derived "
        f"from {len(records)} records, as selection.json says"
    )


def verify_pareto_decision(cfg: Config) -> tuple[bool, str]:
    """Re-derive the Pareto front and ``pareto.json`` (counts, tie, chosen pair) from the
    pareto stage's records and compare."""
    d = stages.stage_path(cfg, "pareto")
    shipped = artifacts.load_json(d / "pareto.json")
    records = artifacts.load_records(d / "episodes.npz")
    mask, derived = stages.pareto_summary(cfg, records.drop(columns=["pareto_optimal"]))
    label = "pareto decision"
    if not np.array_equal(mask, records["pareto_optimal"].to_numpy(dtype=bool)):
        n = int((mask != records["pareto_optimal"].to_numpy(dtype=bool)).sum())
        return False, f"{label}: the records' pareto_optimal column differs in {n} episodes"
    bad = _differences(shipped, derived)
    if "selected" in bad:
        return False, (
            f"{label}: pareto.json says pair {shipped.get('selected')}, its "
            f"{len(records)} records give {derived['selected']}"
        )
    if bad:
        return False, f"{label}: pareto.json's {bad} differ from those of its records"
    sel = derived["selected"]
    return True, (
        f"{label}: pair ({sel['minibatch']}, {sel['steps_per_update']}) and a front of "
        f"{derived['n_pareto_optimal']} episodes re-derived from {len(records)} records, as "
        f"pareto.json says"
    )


def verify_choice_used(cfg: Config) -> tuple[bool, str]:
    """The pareto stage ran from selection.json's agent and A seed, and the offline stage
    with them and pareto.json's pair."""
    sel = artifacts.load_json(stages.stage_path(cfg, "select") / "selection.json")
    pair = artifacts.load_json(stages.stage_path(cfg, "pareto") / "pareto.json")["selected"]
    chosen = [sel["best_agent"], sel["best_init_seed"]]
    ran = artifacts.load_json(stages.stage_path(cfg, "pareto") / "provenance.json")["seeds"]
    if ran != chosen:
        return False, f"pareto ran from agent and A seed {ran}, selection.json chose {chosen}"
    prov = stages.stage_path(cfg, "offline") / "provenance.json"
    if prov.exists():
        want = {"agent_seed": chosen[0], "init_seed": chosen[1], **pair}
        got = artifacts.load_json(prov).get("selected")
        if got != want:
            return False, f"offline ran with {got}, selection.json and pareto.json chose {want}"
    return True, "pareto and offline ran with the chosen agent, A seed and pair"


def _guarded(label: str, check) -> list[tuple[bool | None, str]]:
    """Run one check; a missing, corrupt or stale artifact is its failure, not a crash."""
    try:
        out = check()
    except artifacts.ArtifactError as exc:
        return [(False, f"{label}: {exc}")]
    return out if isinstance(out, list) else [out]


def verify_bellman(cfg: Config, here: kn.Kernels | None = None) -> tuple[bool | None, str]:
    """Fly again the first free fall and the first other flight of the preset's first seed
    in the shipped ``bellman`` stage and compare their rows (eq 1's residuals summed) with
    the shipped ones (:func:`lander.pipeline.kernels.judge`); skipped (None) when the stage
    is not shipped or that seed
    has no such flights."""
    from lander.learn.dqn import seed_dir
    from lander.pipeline.bellman_stage import REPRODUCED, bellman_task
    from lander.pipeline.gap_stage import BOOK

    if not stages.stage_status(cfg, "bellman")["exists"]:
        return None, "bellman: not shipped yet for this preset (skipped)"
    stages.require_current(cfg, "bellman")
    shipped = artifacts.load_records(stages.stage_path(cfg, "bellman") / "flights.npz")
    gap = artifacts.load_records(stages.stage_path(cfg, "gap") / "agents.npz")
    seed = cfg.dqn.seeds[0]
    mine = shipped[(shipped["length"] == BOOK) & (shipped["seed"] == seed)]
    picked = [grp.iloc[0] for _, grp in mine.groupby("failed")]
    if not picked:
        return None, f"bellman: seed {seed} has no flights to re-fly (skipped)"
    flown = gap[(gap["length"] == BOOK) & (gap["seed"] == seed)].set_index("episode")
    expected = [
        {"episode": int(r["episode"]), "failed": bool(r["failed"])}
        | {c: flown.loc[int(r["episode"]), c] for c in REPRODUCED}
        for r in picked
    ]
    path = str(seed_dir(stages.stage_path(cfg, "pretrain"), seed) / "qnet.pt")
    rows, _, first_map = bellman_task(cfg, {"length": BOOK, "seed": seed}, expected, path=path)
    # the first-decision map of the flights re-flown (the other flight's only if mapped)
    maps = artifacts.load_records(stages.stage_path(cfg, "bellman") / "first_map.npz")
    mine = maps[(maps["length"] == BOOK) & (maps["seed"] == seed)]
    key = ["episode", "action"]  # the stage flies free falls first, this check in any order
    shipped_map = mine[mine["episode"].isin([e["episode"] for e in expected])].sort_values(key)
    again = sorted(first_map, key=lambda r: (r["episode"], r["action"]))
    eps = ", ".join(str(e["episode"]) for e in expected)
    label = f"bellman: seed {seed}'s flights {eps} re-flown"
    if len(shipped_map) != len(again):
        return False, (
            f"{label}: the first-decision map has {len(again)} rows, {len(shipped_map)} shipped"
        )
    cols = sorted(rows[0])
    map_cols = ("episode", "failed", "action", "q", "earned")
    shipped_cols = {c: np.array([a[c] for a in picked]) for c in cols} | {
        f"map {c}": shipped_map[c].to_numpy() for c in map_cols
    }
    again_cols = {c: np.array([b[c] for b in rows]) for c in cols} | {
        f"map {c}": np.array([r[c] for r in again]) for c in map_cols
    }
    here, made_on = _here(here), stage_kernels(cfg, "bellman")
    cmp = kn.compare_columns(shipped_cols, again_cols, exact=kn.is_exact(made_on, here))
    return kn.judge(f"{label} with the first-decision map ({len(again)} rows)", cmp, made_on, here)


#: The EQLM stages whose prefixes ``verify`` re-derives, in pipeline order.
EQLM_CHECKS = ("select", "pareto", "offline", "evaluate")


def verify(cfg: Config, quiet: bool = False) -> bool:
    """Re-derive the pretraining prefix, for every EQLM stage with shipped artifacts its
    prefixes and (select, pareto) its decisions, two of the bellman stage's flights, and a
    prefix of one sensitivity variant's pretraining. Fails if a check fails or none ran; a
    stage not shipped yet is reported as skipped (``lander status`` says which), and a
    stage shipped but stale or modified fails. Each line says whether it compared exactly
    (the record was made on this machine's kernels) or within the bound, and how many
    values differ (:mod:`lander.pipeline.kernels`)."""
    if not quiet:
        print(f"verify --preset {cfg.preset} on {kn.this_machine().label()}")
    results = _guarded("pretrain prefix", lambda: verify_pretrain(cfg, cfg.dqn.seeds[0]))
    # each check is guarded on its own: the decision checks read the files themselves, so
    # they run, and say what they find, even when a prefix check fails on a modified stage
    checks = {
        "select": (
            ("select prefixes", lambda: verify_select(cfg)),
            ("select decision", lambda: verify_selection_decision(cfg)),
        ),
        "pareto": (
            ("pareto prefix", lambda: verify_pareto(cfg)),
            ("pareto decision", lambda: verify_pareto_decision(cfg)),
            ("the choice used", lambda: verify_choice_used(cfg)),
        ),
        "offline": (("offline prefix", lambda: verify_offline(cfg)),),
        "evaluate": (("evaluate prefixes", lambda: verify_evaluate(cfg)),),
    }
    for stage in EQLM_CHECKS:
        if stages.stage_status(cfg, stage)["exists"]:
            for label, check in checks[stage]:
                results.extend(_guarded(label, check))
        else:
            results.append((None, f"{stage}: not shipped yet for this preset (skipped)"))
    results.extend(_guarded("bellman flights", lambda: verify_bellman(cfg)))
    results.extend(_guarded("sensitivity prefix", lambda: verify_sensitivity(cfg)))
    for ok, msg in results:
        if not quiet or ok is False:
            mark = {True: "ok  ", False: "FAIL", None: "skip"}[ok]
            print(f"[{mark}] {msg}")
    ran = [ok for ok, _ in results if ok is not None]
    return bool(ran) and all(ran)
