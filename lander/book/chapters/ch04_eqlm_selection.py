"""Chapter 4 (the EQLM initialisation and the selection): the method schematic of the
initialisation (the paper's Figure 2) and the eq 9 matrix table."""

from __future__ import annotations

from functools import partial

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lander.book.kit import figure_base
from lander.book.kit.figure_base import (
    SCHEMATIC_NOTE,
    stamp,
)
from lander.book.kit.schematic_base import FlowBox, arrow, schematic_canvas
from lander.config import Config

#: :func:`lander.book.kit.figure_base.caption` naming this module as the drawing code.
caption = partial(figure_base.caption, module=__name__)


def eq9_matrix_table(cfg: Config) -> pd.DataFrame:
    """Properties of the equation 9 matrix A = beta0 (H^T T)^+ of the selected agent and A
    seed: its rank (at most m = 147 of N~ = 300), how far from symmetric it is, and the
    extreme real parts of its eigenvalues (an RLS inverse covariance would be symmetric
    positive definite and of full rank)."""
    from lander.pipeline.stages import load_selection, pretrained_agent

    sel = load_selection(cfg)
    agent = pretrained_agent(cfg, sel["best_agent"], sel["best_init_seed"])
    A = np.asarray(agent.A, dtype=np.float64)
    eig = np.linalg.eigvals(A).real
    rows = {
        "shape": f"{A.shape[0]} x {A.shape[1]}",
        "numerical rank": int(np.linalg.matrix_rank(A)),
        "||A - A^T|| / ||A|| (Frobenius)": float(np.linalg.norm(A - A.T) / np.linalg.norm(A)),
        "smallest real part of an eigenvalue": float(eig.min()),
        "largest real part of an eigenvalue": float(eig.max()),
        "initialisation": cfg.eqlm.init,
    }
    return pd.DataFrame({"value": pd.Series(rows, dtype=object)})


def schematic_initialisation(scale_note: str = SCHEMATIC_NOTE) -> Figure:
    """Figure 2: the offline initialisation of the EQLM matrix A-dagger (eqs 3-9).

    Section 2.3: k0 experiences from the demonstration and random-action memories pass
    through the frozen hidden layers (eq 3) into H (eq 4); their eq 1 targets form T (eq 5);
    with the pretrained output weights beta_0, A-dagger = beta_0 [H^T T]^dagger (eq 9).
    """
    fig, ax = schematic_canvas(11.5, 5.6, "Offline EQLM initialisation of $A^\\dagger$")
    demo = FlowBox(ax, 0.2, 4.6, 2.6, 1.5, "Demonstration\nreplay memory", "memory")
    rand = FlowBox(ax, 0.2, 1.0, 2.6, 1.5, "Random-action\nreplay memory", "memory")
    batch = FlowBox(
        ax,
        3.5,
        2.7,
        2.6,
        1.8,
        "Initial minibatch\n$k_0$ = 2000:\n1000 demos + 1000 random\n$(s, a, r, s')$",
        "compute",
    )
    hidden = FlowBox(
        ax,
        6.8,
        4.6,
        2.9,
        1.5,
        "Pretrained hidden layers\n(frozen), eq 3\n$y = (f_3 \\circ f_2 \\circ f_1)(s)$",
        "agent",
    )
    targets = FlowBox(
        ax,
        6.8,
        1.0,
        2.9,
        1.5,
        "Targets $t_j$, eq 1\n($\\gamma$ = 0.9, current $\\beta_0$)",
        "compute",
    )
    beta = FlowBox(ax, 6.8, 2.95, 2.9, 1.3, "Pretrained output\nweights $\\beta_0$", "agent")
    hmat = FlowBox(ax, 10.4, 4.6, 1.5, 1.5, "$H$\n$k_0 \\times \\tilde N$\neq 4", "matrix")
    tmat = FlowBox(ax, 10.4, 1.0, 1.5, 1.5, "$T$\n$k_0 \\times m$\neq 5", "matrix")
    amat = FlowBox(
        ax,
        12.3,
        2.7,
        1.6,
        1.8,
        "$A^\\dagger_{t=0}$\n$= \\beta_0 [H^T T]^\\dagger$\neq 9",
        "matrix",
    )
    arrow(ax, demo.right(0.3), batch.left(0.75), "1000", offset=(0, 0.25))
    arrow(ax, rand.right(0.7), batch.left(0.25), "1000", offset=(0, -0.25))
    arrow(ax, batch.right(0.8), hidden.left(0.4), "states $s$", offset=(0, 0.2))
    arrow(ax, batch.right(0.2), targets.left(0.6), "$a, r, s'$", offset=(0, -0.2))
    arrow(ax, hidden.right(), hmat.left())
    arrow(ax, targets.right(), tmat.left())
    arrow(ax, beta.bottom(), targets.top(), "Q-values")
    arrow(ax, beta.right(), amat.left(0.5), offset=(0, 0.2))
    arrow(ax, hmat.right(0.3), amat.top(0.5), rad=-0.2)
    arrow(ax, tmat.right(0.7), amat.bottom(0.5), rad=0.2)
    ax.text(
        7.0,
        0.35,
        "No gradient step: only $A^\\dagger$ is computed; the output weights stay $\\beta_0$.",
        fontsize=7.5,
        color="0.3",
        ha="center",
    )
    return stamp(fig, scale_note)
