"""The EQLM initialisation study (beyond the paper; chapter 7): every A variant flown by
the best agent with the selected pair on the same episodes, offline and online, and the
A-seed sensitivity under each pseudo-inverse cut-off."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lander import artifacts
from lander.config import (
    NUMPY_PINV_RCOND,
    TF_FLOAT32_PINV_RCOND,
    TF_FLOAT64_PINV_RCOND,
    Config,
)
from lander.pipeline.stages import (
    EQLM_SECTIONS,
    SELECTION_RULE,
    StageRun,
    clear_tasks,
    load_records,
    pretrained_agent,
    register_stage,
    require_current,
    run_args,
    run_resumable_tasks,
    run_score,
    selected_run,
    stage_path,
)

STUDY_VARIANTS: dict[str, tuple[str, float] | None] = {
    "eq9_tf32": ("eq9", TF_FLOAT32_PINV_RCOND),
    "eq9_tf64": ("eq9", TF_FLOAT64_PINV_RCOND),
    "eq9_numpy": ("eq9", NUMPY_PINV_RCOND),
    "ridge_prior": ("ridge_prior", TF_FLOAT32_PINV_RCOND),
    "fixed": None,
}
#: What each variant is, for the book.
STUDY_LABELS = {
    "eq9_tf32": "eq 9, TensorFlow float32 cut-off (10 x 300 x 2^-23)",
    "eq9_tf64": "eq 9, TensorFlow float64 cut-off (10 x 300 x 2^-52)",
    "eq9_numpy": "eq 9, numpy cut-off (300 x 2^-52, every singular value)",
    "ridge_prior": "eq 7's A with beta0 kept (gamma~ = eqlm.gamma_reg)",
    "fixed": "fixed weights (no updates)",
}


def study_config(cfg: Config, variant: str) -> Config:
    """``cfg`` with the EQLM initialisation of one study variant (fixed: unchanged)."""
    from dataclasses import replace

    spec = STUDY_VARIANTS[variant]
    if spec is None:
        return cfg
    init, rcond = spec
    return replace(cfg, eqlm=replace(cfg.eqlm, init=init, pinv_rcond=rcond))


def _is_config_variant(cfg: Config, variant: str) -> bool:
    """True when the variant is what ``cfg`` itself runs (so the select stage ran it)."""
    spec = STUDY_VARIANTS[variant]
    if spec is None:
        return False
    init, rcond = spec
    return cfg.eqlm.init == init and (init == "ridge_prior" or cfg.eqlm.pinv_rcond == rcond)


@register_stage(
    "init-study",
    (*EQLM_SECTIONS, "study"),
    ("pareto",),
    "every A initialisation variant, offline and online, on the same episodes (beyond the paper)",
)
def run_init_study(
    cfg: Config, root: Path | None = None, *, resume: bool = False, **_: Any
) -> dict[str, Any]:
    """The initialisation study (beyond the paper): for every variant of
    :data:`STUDY_VARIANTS`, the best agent and A seed with the selected pair flies
    ``study.offline_episodes`` offline-updated episodes (carried; the offline stage's
    episodes) and ``study.online_episodes`` online episodes (each from the variant's initial
    beta and A; the evaluate stage's episodes), recording ||beta|| and ||A||; and, for the
    A-seed sensitivity, ``study.a_seeds`` A seeds x ``study.seed_episodes`` online episodes
    of the select stage's protocol (read from the select stage's records for the variant it
    ran). Every run is a resumable task."""
    job = StageRun(cfg, "init-study", root)
    s = selected_run(cfg, root)
    st = cfg.study
    pair = {"minibatch": s["minibatch"], "steps_per_update": s["steps_per_update"]}
    tasks: dict[str, dict[str, Any]] = {}
    for v in STUDY_VARIANTS:
        updating = STUDY_VARIANTS[v] is not None
        vcfg = study_config(cfg, v)
        for protocol, stage, n in (
            ("offline", "offline", st.offline_episodes),
            ("online", "evaluate", st.online_episodes),
        ):
            # each protocol flies the episodes of the stage it stands for
            tasks[f"{v}_{protocol}"] = run_args(
                cfg,
                stage,
                root,
                s["agent_seed"],
                s["init_seed"],
                run_cfg=vcfg,
                track_norms=updating,
                **pair,
                episodes=n,
                mode=protocol if updating else "fixed",
                labels={"variant": v, "protocol": protocol, "init_seed": s["init_seed"]},
            )
        if updating and not _is_config_variant(cfg, v):
            for i in range(st.a_seeds):
                tasks[f"{v}_seed{i:03d}"] = run_args(
                    cfg,
                    "select",
                    root,
                    s["agent_seed"],
                    i,
                    run_cfg=vcfg,
                    episodes=st.seed_episodes,
                    mode="online",
                    labels={"variant": v, "protocol": "a_seeds", "init_seed": i},
                )
    df = run_resumable_tasks(cfg, "init-study", root, tasks, job.inputs, resume)
    seeds = study_seed_scores(cfg, df, root)

    # what each variant's A is at the start (same draws for every variant: same A seed)
    variants = {}
    sv = None
    for v, spec in STUDY_VARIANTS.items():
        if spec is None:
            variants[v] = {"label": STUDY_LABELS[v], "init": "none", "pinv_rcond": None}
            continue
        agent = pretrained_agent(
            study_config(cfg, v), s["agent_seed"], s["init_seed"], root, **pair
        )
        A = np.asarray(agent.A, dtype=np.float64)
        sv = agent.init_info["singular_values"]
        variants[v] = {
            "label": STUDY_LABELS[v],
            "init": spec[0],
            "pinv_rcond": spec[1] if spec[0] == "eq9" else None,
            "rank": int(agent.init_info["rank"]),
            "A_norm_fro": float(np.linalg.norm(A)),
            "A_norm_2": float(np.linalg.norm(A, 2)),
            "A_asymmetry": float(np.linalg.norm(A - A.T) / np.linalg.norm(A)),
            "beta0_norm_fro": float(np.linalg.norm(agent.beta)),
            "is_config": _is_config_variant(cfg, v),
        }
    out = stage_path(cfg, "init-study", root)
    artifacts.save_records(out / "episodes.npz", df)
    artifacts.save_npz(out / "singular_values.npz", {"H_T_T": np.asarray(sv)})
    artifacts.save_json(
        out / "study.json",
        {
            "variants": variants,
            "a_seed_scores": seeds,
            "selected": s,
            "score_rule": SELECTION_RULE,
        },
    )
    clear_tasks(cfg, "init-study", root)
    return job.finish(
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={
            "offline_per_variant": st.offline_episodes,
            "online_per_variant": st.online_episodes,
            "a_seeds": st.a_seeds,
            "per_a_seed": st.seed_episodes,
            "total": len(df),
        },
        extra={"variants": list(STUDY_VARIANTS)},
    )


def study_seed_scores(cfg: Config, df, root: Path | None) -> dict[str, list[float]]:
    """Selection scores (:func:`run_score`) of the best agent's A seeds 0..a_seeds-1 over
    their first ``study.seed_episodes`` episodes, per updating variant; the variant the
    select stage ran is scored from the select stage's records (the same episodes)."""
    s = selected_run(cfg, root)
    st = cfg.study
    out = {}
    for v, spec in STUDY_VARIANTS.items():
        if spec is None:
            continue
        if _is_config_variant(cfg, v):
            sel = load_records(cfg, "select", root, include_diverged=True)
            g = sel[sel["agent_seed"] == s["agent_seed"]]
            runs = [g[g["init_seed"] == i].iloc[: st.seed_episodes] for i in range(st.a_seeds)]
        else:
            g = df[(df["variant"] == v) & (df["protocol"] == "a_seeds")]
            runs = [g[g["init_seed"] == i] for i in range(st.a_seeds)]
        out[v] = [run_score(r) for r in runs]
    return out


#: The study variants whose equation 9 matrix the closed-form stage checks: TensorFlow's
#: float32 cut-off (the paper's) and numpy's.
CLOSED_FORM_VARIANTS = ("eq9_tf32", "eq9_numpy")
#: Updates of equations 12-14 in each check.
CLOSED_FORM_UPDATES = 100
#: The columns of ``closed_form.npz`` (besides ``variant``) and what each holds.
CLOSED_FORM_CHECKS = {
    "updates": "updates",
    "rank_L": "rank of L (singular values kept)",
    "rank_A": "numerical rank of A after the updates",
    "max_rel_diff": "max |A_recursion - A_closed| / max |A|",
    "outside_span": "||change of beta outside span(L)|| / ||change||",
    "norm_start": "||A||_2 at the start",
    "norm_after": "||A||_2 after the updates",
}


def closed_form_check(
    cfg: Config, variant: str, n_updates: int = CLOSED_FORM_UPDATES, root: Path | None = None
) -> dict[str, Any]:
    """Equations 12-14 run ``n_updates`` times on the selected agent's own minibatches
    (memory samples, targets from its current weights) from the study variant's equation 9
    matrix, beside the closed form ``L (I + R^T C_t L)^-1 R^T``: their largest relative
    difference, the rank of A, and how much of the change of beta lies outside the column
    space of L (zero in exact arithmetic), keyed as :data:`CLOSED_FORM_CHECKS`."""
    from lander.learn.eqlm import algebra as alg

    vcfg = study_config(cfg, variant)
    s = selected_run(cfg, root)
    agent = pretrained_agent(vcfg, s["agent_seed"], s["init_seed"], root)
    # the initialisation batch, redrawn with the agent's own Generator seed
    agent.rng = np.random.default_rng([s["agent_seed"], s["init_seed"]])
    d, r = agent.sample_memories(vcfg.eqlm.k0_demo, vcfg.eqlm.k0_random)
    h = np.concatenate([d[0], r[0]])
    T = agent.targets(
        h,
        np.concatenate([d[1], r[1]]),
        np.concatenate([d[2], r[2]]),
        np.concatenate([d[3], r[3]]).astype(agent.dtype),
        np.concatenate([d[4], r[4]]),
    )
    L, R = alg.eq9_factors(agent.beta, h, T, vcfg.eqlm.pinv_rcond)
    A, beta0 = agent.A.copy(), agent.beta.copy()
    beta, C = beta0.copy(), np.zeros_like(A)
    k = vcfg.eqlm.minibatch
    for _ in range(n_updates):
        d, r = agent.sample_memories(k // 2, k - k // 2)
        hb = np.concatenate([d[0], r[0]])
        agent.beta = beta
        Tb = agent.targets(
            hb,
            np.concatenate([d[1], r[1]]),
            np.concatenate([d[2], r[2]]),
            np.concatenate([d[3], r[3]]).astype(agent.dtype),
            np.concatenate([d[4], r[4]]),
        )
        A, beta = alg.update(A, beta, hb, Tb, cond_warn=None)
        C += hb.T @ hb
    closed = alg.lowrank_closed_form(L, R, C)
    Q, _ = np.linalg.qr(L)
    change = beta - beta0
    outside = np.linalg.norm(change - Q @ (Q.T @ change)) / max(np.linalg.norm(change), 1e-300)
    return {
        "updates": n_updates,
        "rank_L": L.shape[1],
        "rank_A": int(np.linalg.matrix_rank(A, tol=1e-9 * np.abs(A).max())),
        "max_rel_diff": float(np.abs(A - closed).max() / np.abs(A).max()),
        "outside_span": float(outside),
        "norm_start": float(np.linalg.norm(L @ R.T, 2)),
        "norm_after": float(np.linalg.norm(A, 2)),
    }


@register_stage(
    "closed-form",
    (*EQLM_SECTIONS, "study"),
    ("select",),
    "equations 12-14 beside their closed form on the selected agent (beyond the paper)",
)
def run_closed_form(cfg: Config, root: Path | None = None, **_: Any) -> dict[str, Any]:
    """:func:`closed_form_check` for each of :data:`CLOSED_FORM_VARIANTS`, one row each in
    ``closed_form.npz`` (seconds, on one BLAS thread)."""
    import pandas as pd

    from lander.pipeline.parallel import limit_threads

    job = StageRun(cfg, "closed-form", root)
    limit_threads()
    rows = [{"variant": v, **closed_form_check(cfg, v, root=root)} for v in CLOSED_FORM_VARIANTS]
    artifacts.save_records(job.out / "closed_form.npz", pd.DataFrame(rows))
    s = selected_run(cfg, root)
    return job.finish(
        seeds=[s["agent_seed"], s["init_seed"]],
        episodes={"updates_per_variant": CLOSED_FORM_UPDATES},
        extra={"variants": list(CLOSED_FORM_VARIANTS)},
    )


def load_closed_form(cfg: Config, root: Path | None = None):
    """The stage's ``closed_form.npz`` (refused unless the stage is current)."""
    return artifacts.load_records(require_current(cfg, "closed-form", root) / "closed_form.npz")
