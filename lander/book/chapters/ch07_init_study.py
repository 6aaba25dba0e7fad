"""Chapter 7 (the initialisation study): the singular values with the cut-offs, the growth of
the norms, and the tables of the variants, the study, the A seeds, the recommendation and
the closed-form check."""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lander import artifacts
from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    stamp,
)
from lander.book.kit.layout import Code
from lander.config import Config
from lander.pipeline.stages import require_current

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


def singular_values_cutoffs(
    singular_values: np.ndarray, cutoffs: Mapping[str, float], *, scale_note: str
) -> Figure:
    """The singular values of H^T T (equation 9's matrix) with each pseudo-inverse cut-off
    (relative to the largest) drawn as a horizontal line and the number it keeps."""
    s = np.asarray(singular_values, dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ax.semilogy(np.arange(1, s.size + 1), s, "o", ms=3, color="C0", label="singular values")
    styles = ["--", ":", "-."]
    for (name, rcond), ls in zip(cutoffs.items(), styles * len(cutoffs), strict=False):
        level = rcond * s[0]
        kept = int(np.count_nonzero(s > level))
        ax.axhline(level, color="C3", ls=ls, lw=1.1, label=f"{name}: keeps {kept} of {s.size}")
    ax.set_xlabel("index (largest first)")
    ax.set_ylabel("singular value of $H^T T$")
    ax.set_title(f"$H^T T$ ({s.size} singular values, condition number {s[0] / s[-1]:.2g})")
    ax.legend(fontsize=8, loc="lower left")
    return stamp(fig, scale_note)


def norm_growth(df: pd.DataFrame, *, scale_note: str, labels: Mapping[str, str]) -> Figure:
    """||beta||_F (top) and ||A||_F (bottom, log scale) against the cumulative number of
    EQLM updates of each variant's offline (carried) run: the largest value within each
    episode, plotted at the episode's last update; diverged episodes leave a gap."""
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8.0, 6.4), sharex=True)
    for i, (v, g) in enumerate(df.groupby("variant", sort=False)):
        g = g.sort_values("episode")
        x = np.cumsum(g["updates"].to_numpy())
        color = f"C{i}"
        ax.plot(x, g["beta_norm_max"], color=color, lw=1.2, label=labels.get(v, v))
        ax2.semilogy(x, g["A_norm_max"], color=color, lw=1.2)
    ax.set_ylabel("largest $||\\beta||_F$ in the episode")
    ax2.set_ylabel("largest $||A||_F$ in the episode")
    ax2.set_xlabel("EQLM updates (offline, carried across episodes)")
    ax.set_title("Output weights and matrix over the offline updates", fontsize=10)
    ax.legend(fontsize=7.5, loc="upper left")
    return stamp(fig, scale_note)


def _median_sd(x: pd.Series) -> str:
    x = x.dropna()
    if x.empty:
        return "-"
    # no-break spaces: a median and its SD stay on one line
    return f"{np.median(x):.2f}\u00a0±\u00a0{np.std(x, ddof=1) if len(x) > 1 else 0.0:.2f}"


def _put_median_sd(row: dict, name: str, x: pd.Series, numbers: bool) -> None:
    """``row[name]`` = "median ± SD" of ``x``, or with ``numbers`` the two values in the
    columns "name: median" and "name: SD" (for the table's CSV file)."""
    if not numbers:
        row[name] = _median_sd(x)
        return
    x = x.dropna()
    row[f"{name}: median"] = float(np.median(x)) if len(x) else np.nan
    row[f"{name}: SD"] = float(np.std(x, ddof=1)) if len(x) > 1 else np.nan


def init_study_table(cfg: Config, *, numbers: bool = False) -> pd.DataFrame:
    """The initialisation study side by side (beyond the paper): per A variant (its name
    in code font: the value of ``eqlm.init`` that selects it) and protocol (offline updates
    carried; online from the variant's start), the terminal median ± SD of Table 5's
    metrics (with ``numbers``, the median and SD in columns of their own), landings,
    diverged episodes, the rank of A kept and ||beta||_F, ||A||_F at the start and their
    largest values over the updates."""
    from lander.pipeline.stages import load_records
    from lander.pipeline.study import STUDY_VARIANTS

    d = require_current(cfg, "init-study")
    info = artifacts.load_json(d / "study.json")["variants"]
    df = load_records(cfg, "init-study", include_diverged=True)
    rows = []
    for v in STUDY_VARIANTS:
        for protocol in ("offline", "online"):
            g = df[(df["variant"] == v) & (df["protocol"] == protocol)]
            ok = g[g["end_reason"] != "diverged"]
            vi = info[v]
            row = {"variant": Code(v), "protocol": protocol, "episodes": len(g)}
            for name, col in _TERMINAL:
                _put_median_sd(row, name, ok[col], numbers)
            row |= {
                "landed": int(ok["landed"].sum()),
                "diverged": int(len(g) - len(ok)),
                "rank of A": vi.get("rank", "-"),
                "||A||_F start": vi.get("A_norm_fro", np.nan),
                "||A||_F max": float(g["A_norm_max"].max()) if "A_norm_max" in g else np.nan,
                "||beta||_F start": vi.get("beta0_norm_fro", np.nan),
                "||beta||_F max": (
                    float(g["beta_norm_max"].max()) if "beta_norm_max" in g else np.nan
                ),
            }
            rows.append(row)
    return pd.DataFrame(rows).set_index(["variant", "protocol"])


#: Table 5's terminal metrics with their units, and their columns in the records.
_TERMINAL = (
    ("reward", "reward"),
    ("ij-position (m)", "ij_position"),
    ("ij-velocity (m/s)", "ij_velocity"),
    ("k-velocity (m/s)", "k_velocity"),
    ("fuel (kg)", "fuel_used"),
)


def a_seed_table(cfg: Config) -> pd.DataFrame:
    """Spread of the selection score over the best agent's A seeds, per A variant (the
    study's ``a_seeds`` x ``seed_episodes`` online episodes; lower scores are better)."""
    summary = artifacts.load_json(require_current(cfg, "init-study") / "study.json")
    rows = {}
    for v, scores in summary["a_seed_scores"].items():
        x = np.asarray(scores, dtype=float)
        finite = x[np.isfinite(x)]
        rows[Code(v)] = {
            "A seeds": len(x),
            "best": float(finite.min()) if finite.size else np.nan,
            "median": float(np.median(x)),
            "worst": float(x.max()),
            "worst - best": float(x.max() - finite.min()) if finite.size else np.nan,
            "diverged seeds": int((~np.isfinite(x)).sum()),
        }
    out = pd.DataFrame(rows).T
    out.index.name = "variant"
    return out


def study_recommendation(cfg: Config) -> dict[str, object]:
    """The A variant a user should pick, by a stated rule applied to the study: among the
    updating variants with no diverged episode, the lowest median selection score over the
    offline (carried) run; ties go to the earlier variant of ``STUDY_VARIANTS``."""
    from lander.pipeline.stages import load_records, run_score
    from lander.pipeline.study import STUDY_VARIANTS

    df = load_records(cfg, "init-study", include_diverged=True)
    scores = {}
    for v, spec in STUDY_VARIANTS.items():
        g = df[df["variant"] == v]
        diverged = int((g["end_reason"] == "diverged").sum())
        scores[v] = {
            "offline score": run_score(g[g["protocol"] == "offline"]),
            "online score": run_score(g[g["protocol"] == "online"]),
            "diverged": diverged,
            "updates": spec is not None,
        }
    eligible = [v for v, r in scores.items() if r["updates"] and r["diverged"] == 0]
    pick = min(eligible, key=lambda v: scores[v]["offline score"]) if eligible else None
    rule = (
        "among the variants that update and never diverged, the lowest median selection "
        "score (the select stage's rule) over the offline run"
    )
    fixed = scores.get("fixed", {}).get("offline score", np.nan)
    beats_fixed = bool(pick is not None and scores[pick]["offline score"] < fixed)
    return {"pick": pick, "rule": rule, "scores": scores, "beats_fixed": beats_fixed}


def recommendation_table(rec: dict[str, object]) -> pd.DataFrame:
    """The scores behind :func:`study_recommendation`, one row per variant."""
    out = pd.DataFrame(rec["scores"]).T
    out.index = pd.Index([Code(v) for v in out.index], name="variant")
    return out.rename(columns={"diverged": "diverged episodes", "updates": "updates weights"})


def variants_table() -> pd.DataFrame:
    """The variants of the study: the name (the value of ``eqlm.init``) and what it is."""
    from lander.pipeline.study import STUDY_LABELS

    return pd.DataFrame(
        {"what it is": list(STUDY_LABELS.values())},
        index=pd.Index([Code(v) for v in STUDY_LABELS], name="variant"),
    )


def closed_form_table(cfg: Config) -> pd.DataFrame:
    """The ``closed-form`` stage's checks (:func:`lander.pipeline.study.load_closed_form`),
    one column per study variant, as the page shows them."""
    from lander.pipeline.study import CLOSED_FORM_CHECKS, load_closed_form

    rows = load_closed_form(cfg)
    columns = {}
    for i, variant in enumerate(rows["variant"].tolist()):
        # Python ints and floats, as the check returns them
        values = {label: rows[col].tolist()[i] for col, label in CLOSED_FORM_CHECKS.items()}
        columns[Code(variant)] = pd.Series(values, dtype=object)
    out = pd.DataFrame(columns)
    out.index.name = "check"
    return out
