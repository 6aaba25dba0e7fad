"""Chapter 1 (the environment): its figure (the target velocity field of eqs 19-24) and its
tables (thrust levels, the action table, Table 1, the constants, the authors' choices)."""

from __future__ import annotations

from functools import partial

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from lander import paper
from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    stamp,
)
from lander.book.kit.layout import Named
from lander.config import Config, EnvConfig
from lander.sim import dynamics as dyn

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


def _on_target_velocity(
    env_cfg: EnvConfig, xi: np.ndarray, xj: np.ndarray, xk: np.ndarray, iterations: int = 80
) -> np.ndarray:
    """Velocity (3, ...) of a lander flying exactly at the eq 19 target at each position.

    The target depends on the lander's own velocity through t_go (eq 21), so a field over
    positions needs a velocity; this is the fixed point v = v_targ(x, v), found by damped
    iteration from rest. Its direction is that of eq 19 at any velocity.
    """
    v = [np.zeros_like(xi), np.zeros_like(xi), np.zeros_like(xi)]
    kw = dyn.target_velocity_args(env_cfg)
    for _ in range(iterations):
        vt = dyn.target_velocity((xi, xj, xk), tuple(v), dyn.NUMPY_OPS, **kw)
        v = [0.5 * (a + b) for a, b in zip(v, vt, strict=True)]
    return np.stack(v)


def target_velocity_field(
    env_cfg: EnvConfig,
    trajectory: np.ndarray | None = None,
    *,
    scale_note: str,
    i_range: tuple[float, float] = (-150.0, 1200.0),
    j_range: tuple[float, float] = (-1200.0, 1200.0),
    k_range: tuple[float, float] = (0.0, 2700.0),
    zoom: float = 40.0,
    trajectory_label: str = "demonstration",
) -> Figure:
    """The eq 19-24 target velocity as streamlines in the (i, k) and (j, k) planes.

    Panels: the (i, k) plane at x_j = 0, the (j, k) plane at x_i = 0 and a close-up of the
    last ``zoom`` metres of the (i, k) plane, where the target turns vertical below the
    15 m switch altitude (eqs 22-24). Colour is the target speed for a lander flying at the
    target (see :func:`_on_target_velocity`). ``trajectory`` (n, 7) states in m, m/s, kg
    are overlaid, projected on each plane.
    """
    fig, axes = plt.subplots(1, 3, figsize=(12.5, 4.6), width_ratios=(1.0, 1.25, 0.9))
    planes = (
        ("i", i_range, 0, "$x_j$ = 0"),
        ("j", j_range, 1, "$x_i$ = 0"),
        ("i", (-zoom, zoom), 0, f"$x_j$ = 0, last {zoom:g} m"),
    )
    norm = Normalize(0.0, env_cfg.v0)
    for n, (ax, (axis, hrange, col, where)) in enumerate(zip(axes, planes, strict=True)):
        kr = (0.0, 2.5 * zoom) if n == 2 else k_range
        h = np.linspace(*hrange, 41)
        k = np.linspace(max(kr[0], 0.05), kr[1], 41)
        H, K = np.meshgrid(h, k)
        zeros = np.zeros_like(H)
        pos = (H, zeros, K) if col == 0 else (zeros, H, K)
        v = _on_target_velocity(env_cfg, *pos)
        speed = np.hypot(v[col], v[2])
        ax.streamplot(
            h, k, v[col], v[2], color=speed, cmap="viridis", norm=norm, density=1.1, linewidth=0.9
        )
        ax.axhline(env_cfg.switch_altitude, color="0.4", ls=":", lw=1.0)
        ax.plot([0], [0], marker="*", ms=12, color="crimson", ls="none", label="landing site")
        if trajectory is not None:
            tr = np.asarray(trajectory, dtype=float)
            sel = tr[:, 2] <= kr[1] if n == 2 else slice(None)
            ax.plot(tr[sel, col], tr[sel, 2], color="crimson", lw=1.8, label=trajectory_label)
            if n < 2:
                ax.plot(tr[0, col], tr[0, 2], "o", color="crimson", ms=5)
        ax.set_xlim(*hrange)
        ax.set_ylim(*kr)
        ax.set_xlabel(f"$x_{axis}$ (m)")
        ax.set_ylabel("altitude $x_k$ (m)")
        ax.set_title(f"target velocity, {where}", fontsize=9.5)
    axes[2].text(
        -0.95 * zoom,
        env_cfg.switch_altitude + 1.5,
        f"switch altitude {env_cfg.switch_altitude:g} m",
        fontsize=7,
        color="0.3",
    )
    axes[0].legend(fontsize=7.5, loc="upper left")
    fig.subplots_adjust(left=0.06, right=0.9, bottom=0.2, top=0.92, wspace=0.3)
    cax = fig.add_axes((0.915, 0.2, 0.012, 0.72))
    cbar = fig.colorbar(ScalarMappable(norm=norm, cmap="viridis"), cax=cax)
    cbar.set_label("target speed (m/s)")
    return stamp(fig, scale_note, layout=False)


def thrust_levels_table(cfg: Config) -> pd.DataFrame:
    """Thrust levels per axis (:mod:`lander.sim.env`), ours beside the paper's counts."""
    from lander.sim.env import LEVELS_I, LEVELS_J, LEVELS_K

    levels = (LEVELS_I, LEVELS_J, LEVELS_K)
    return pd.DataFrame(
        {
            "levels (ours)": [len(lv) for lv in levels],
            "levels (paper)": [paper.SCALARS[f"sec3_1.n_actions_{a}"].value for a in "ijk"],
            "thrust of each level (kN)": [
                ", ".join(f"{v / 1000:.2f}" for v in lv) for lv in levels
            ],
        },
        index=pd.Index(["i", "j", "k"], name="axis"),
    )


def action_excerpt_table(actions: tuple[int, ...] = (0, 1, 2, 3, 72, 73, 74, 144, 145, 146)):
    """The thrust per axis (kN) of a few actions of the action table."""
    from lander.sim.env import THRUST_TABLE

    out = pd.DataFrame(
        THRUST_TABLE[list(actions)] / 1000, columns=["F_i (kN)", "F_j (kN)", "F_k (kN)"]
    )
    out.index = pd.Index(list(actions), name="action a")
    return out


#: Reader names of Table 1's variables (lander.paper.table1's index).
TABLE1_NAMES = {
    "i_position": "i-position",
    "j_position": "j-position",
    "k_position": "k-position (altitude)",
    "i_velocity": "i-velocity",
    "j_velocity": "j-velocity",
    "k_velocity": "k-velocity",
    "mass": "mass",
}


def table1_table(cfg: Config) -> pd.DataFrame:
    """Table 1: the ranges of the uniform initial state, the paper's beside ours
    (``env.init_low``, ``env.init_high``), each variable named with its unit."""
    t1 = paper.table1()
    out = pd.DataFrame(
        {
            "paper min": t1["min"].to_numpy(),
            "ours min": np.asarray(cfg.env.init_low, dtype=float),
            "paper max": t1["max"].to_numpy(),
            "ours max": np.asarray(cfg.env.init_high, dtype=float),
        },
        index=pd.Index(
            [f"{TABLE1_NAMES.get(v, v)} ({u})" for v, u in zip(t1.index, t1["unit"], strict=True)],
            name="initial state",
        ),
    )
    out["|ours - paper|, both ends"] = (out["ours min"] - out["paper min"]).abs() + (
        out["ours max"] - out["paper max"]
    ).abs()
    return out


def constants_table(cfg: Config) -> pd.DataFrame:
    """The constants of section 3.1 and equations 18-26, the paper's
    (:data:`lander.paper.SCALARS`) beside this preset's config."""
    e = cfg.env
    constants = [
        ("gravity, k (N/kg)", "sec3_1.gravity_k", e.gravity),
        ("I_sp (s)", "sec3_1.isp", e.isp),
        ("g_0 (N/kg)", "sec3_1.g0", e.g0),
        ("sampling time (s)", "sec3_1.dt", e.dt),
        ("F_i max (N)", "sec3_1.f_max_i", e.thrust_max[0]),
        ("F_j max (N)", "sec3_1.f_max_j", e.thrust_max[1]),
        ("F_k max (N)", "sec3_1.f_max_k", e.thrust_max[2]),
        ("disturbance SD (N)", "sec3_1.disturbance_sd", e.disturbance_std),
        ("disturbance interval (steps)", "sec3_1.disturbance_interval", e.disturbance_period),
        ("α (weight of the velocity error)", "eq18.alpha", e.alpha),
        ("β (weight of the thrust)", "eq18.beta", e.beta),
        ("η (reward per step)", "eq18.eta", e.eta),
        ("κ (landing bonus)", "eq18.kappa", e.kappa),
        ("x_lim (m)", "eq18.x_lim", e.x_lim),
        ("v_lim (m/s)", "eq18.v_lim", e.v_lim),
        ("r_z threshold (m, read as altitude)", "eq18.r_z_threshold", e.landing_altitude),
        ("v_0 (m/s)", "eq20.v0", e.v0),
        ("switch altitude (m)", "eq22.target_altitude", e.switch_altitude),
        ("v-hat k offset above (m/s)", "eq23.v_offset_high", e.v_hat_offset_high),
        ("v-hat k offset below (m/s)", "eq23.v_offset_low", e.v_hat_offset_low),
        ("τ above (s)", "eq24.tau_high", e.tau_high),
        ("τ below (s)", "eq24.tau_low", e.tau_low),
    ] + [
        (f"s_scale of {n}", f"eq26.s_scale_{n}", s)
        for n, s in zip(("x_i", "x_j", "x_k", "v_i", "v_j", "v_k", "m"), e.state_scale, strict=True)
    ]
    out = pd.DataFrame(
        [
            {
                "quantity": q,
                "paper": paper.SCALARS[k].value,
                "ours": float(v),
                "where in the paper": paper.SCALARS[k].ref,
            }
            for q, k, v in constants
        ]
    ).set_index("quantity")
    out.insert(2, "difference", out["ours"] - out["paper"])
    return out


def _split_doc(doc: str) -> tuple[str, str]:
    """A config field's docstring as (what it sets, why): the first clause, up to its first
    colon or full stop, and the rest."""
    cuts = [i for i in (doc.find(": "), doc.find(". ")) if i >= 0]
    if not cuts:
        return doc.strip().rstrip("."), ""
    i = min(cuts)
    rest = doc[i + 2 :].strip()
    return doc[:i].strip(), rest[:1].upper() + rest[1:]


def choices_table(cfg: Config) -> pd.DataFrame:
    """Every setting where the paper is silent
    (:func:`lander.book.kit.config_docs.documented_choices`):
    what it sets with its config key below it (in code font: the name to override it
    with, ``--set KEY=VALUE``), its value in this preset and why, from the field's
    docstring."""
    from lander.book.kit.config_docs import documented_choices

    rows = []
    for c in documented_choices(cfg):
        what, why = _split_doc(c["doc"])
        value = c["value"]
        rows.append(
            {
                "setting and config key": Named(what, c["key"]),
                "value": value if isinstance(value, int | float | str) else str(value),
                "why": why or "-",
            }
        )
    return pd.DataFrame(rows).set_index("setting and config key")
