"""Figures 1-3 of the paper: schematics of the method (section 2), redrawn."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Rectangle

from lander.book.figure_base import (
    SCHEMATIC_NOTE,
    _stamp,
)

_BOX_COLORS = {
    "env": "#dbe9f6",
    "agent": "#fde7c8",
    "memory": "#e3f1dc",
    "compute": "#efe3f5",
    "matrix": "#fbe0e0",
    "output": "#f2f2f2",
}


class _Box:
    """A rounded box of a schematic, with anchor points on its sides."""

    def __init__(self, ax: Axes, x: float, y: float, w: float, h: float, text: str, kind: str):
        self.x, self.y, self.w, self.h = x, y, w, h
        ax.add_patch(
            FancyBboxPatch(
                (x, y),
                w,
                h,
                boxstyle="round,pad=0.02,rounding_size=0.15",
                fc=_BOX_COLORS[kind],
                ec="0.3",
                lw=1.1,
            )
        )
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=8.3)

    def left(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x, self.y + f * self.h)

    def right(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x + self.w, self.y + f * self.h)

    def top(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x + f * self.w, self.y + self.h)

    def bottom(self, f: float = 0.5) -> tuple[float, float]:
        return (self.x + f * self.w, self.y)


def _arrow(
    ax: Axes,
    start: tuple[float, float],
    end: tuple[float, float],
    label: str | None = None,
    *,
    rad: float = 0.0,
    offset: tuple[float, float] = (0.0, 0.0),
    color: str = "0.2",
    style: str = "-|>",
    ls: str = "-",
) -> None:
    ax.add_patch(
        FancyArrowPatch(
            start,
            end,
            arrowstyle=style,
            mutation_scale=13,
            lw=1.2,
            color=color,
            ls=ls,
            connectionstyle=f"arc3,rad={rad}",
            shrinkA=3,
            shrinkB=3,
        )
    )
    if label:
        mx = (start[0] + end[0]) / 2 + offset[0]
        my = (start[1] + end[1]) / 2 + offset[1]
        ax.text(
            mx,
            my,
            label,
            ha="center",
            va="center",
            fontsize=7.3,
            color="0.15",
            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85),
        )


def _canvas(width: float, height: float, title: str) -> tuple[Figure, Axes]:
    fig, ax = plt.subplots(figsize=(width, height))
    ax.set_xlim(0, 14)
    ax.set_ylim(-0.6, 7.0)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10.5)
    return fig, ax


def schematic_pretraining(scale_note: str = SCHEMATIC_NOTE) -> Figure:
    """Figure 1: pretraining the Q-network with DQN and optimal-control demonstrations.

    Section 2.2: demonstrations derived by optimisation are stored in a separate
    demonstration replay memory; minibatches drawn from it and from the agent's own replay
    memory update the Q-network by gradient descent on the TD error of eqs 1-2, with a
    target network; the output is a pretrained Q-network.
    """
    fig, ax = _canvas(11.5, 6.0, "Offline pretraining with optimal-control demonstrations")
    ocp = _Box(
        ax,
        0.3,
        5.0,
        2.9,
        1.5,
        "Optimal control problems\n(nominal dynamics,\nTable 1 initial states)",
        "compute",
    )
    demo = _Box(ax, 4.0, 5.0, 2.7, 1.5, "Demonstration\nreplay memory", "memory")
    env = _Box(
        ax, 0.3, 0.9, 2.9, 1.6, "Environment\nMars descent, eqs 15-26\n(random $F_{env}$)", "env"
    )
    mem = _Box(ax, 4.0, 0.9, 2.7, 1.6, "Agent's replay\nmemory", "memory")
    batch = _Box(
        ax, 7.5, 5.0, 3.0, 1.5, "Minibatch\n$k$ = 100 agent\n+ $k_{demo}$ = 100 demos", "compute"
    )
    grad = _Box(
        ax,
        7.5,
        2.95,
        3.0,
        1.4,
        "TD targets (eq 1), error (eq 2)\nRMSProp step on $\\theta$",
        "compute",
    )
    qnet = _Box(
        ax, 7.5, 0.9, 3.0, 1.6, "Agent: Q-network $Q_\\theta$\n(300, 200, 300) tanh", "agent"
    )
    target = _Box(
        ax, 11.2, 3.6, 2.5, 1.4, "Target network $\\theta^T$\ncopied every\n$n_T$ = 65", "agent"
    )
    out = _Box(ax, 11.2, 0.9, 2.5, 1.6, "Pretrained\nQ-network\n(output)", "output")

    _arrow(ax, ocp.right(), demo.left(), "tracked with\ndiscrete actions", offset=(0, 0.45))
    _arrow(ax, demo.right(), batch.left(), "$k_{demo}$", offset=(0, 0.22))
    _arrow(ax, mem.top(0.8), batch.left(0.25), "$k$", offset=(-0.25, 0.0))
    _arrow(ax, batch.bottom(), grad.top())
    _arrow(ax, grad.bottom(), qnet.top(), "update $\\theta$", offset=(0.55, 0.0))
    _arrow(ax, qnet.top(0.9), target.bottom(0.2), "copy", offset=(0.3, -0.1))
    _arrow(ax, target.left(0.3), grad.right(0.7), "$\\max_a Q_{\\theta^T}$", offset=(0, 0.3))
    _arrow(ax, env.right(0.5), mem.left(0.5), "$(s, a, r, s')$", offset=(0, 0.22))
    _arrow(
        ax,
        qnet.bottom(0.3),
        env.bottom(0.7),
        "action $a$ ($\\epsilon$-greedy, 147)",
        rad=-0.28,
        offset=(0, -0.85),
    )
    _arrow(ax, env.top(0.75), qnet.left(0.8), "state $s$, reward $r$", rad=-0.35, offset=(0, 0.6))
    _arrow(ax, qnet.right(), out.left(), "after all\nepisodes", offset=(0.0, 0.35))
    return _stamp(fig, scale_note)


def schematic_initialisation(scale_note: str = SCHEMATIC_NOTE) -> Figure:
    """Figure 2: the offline initialisation of the EQLM matrix A-dagger (eqs 3-9).

    Section 2.3: k0 experiences from the demonstration and random-action memories pass
    through the frozen hidden layers (eq 3) into H (eq 4); their eq 1 targets form T (eq 5);
    with the pretrained output weights beta_0, A-dagger = beta_0 [H^T T]^dagger (eq 9).
    """
    fig, ax = _canvas(11.5, 5.6, "Offline EQLM initialisation of $A^\\dagger$")
    demo = _Box(ax, 0.2, 4.6, 2.6, 1.5, "Demonstration\nreplay memory", "memory")
    rand = _Box(ax, 0.2, 1.0, 2.6, 1.5, "Random-action\nreplay memory", "memory")
    batch = _Box(
        ax,
        3.5,
        2.7,
        2.6,
        1.8,
        "Initial minibatch\n$k_0$ = 2000:\n1000 demos + 1000 random\n$(s, a, r, s')$",
        "compute",
    )
    hidden = _Box(
        ax,
        6.8,
        4.6,
        2.9,
        1.5,
        "Pretrained hidden layers\n(frozen), eq 3\n$y = (f_3 \\circ f_2 \\circ f_1)(s)$",
        "agent",
    )
    targets = _Box(
        ax,
        6.8,
        1.0,
        2.9,
        1.5,
        "Targets $t_j$, eq 1\n($\\gamma$ = 0.9, current $\\beta_0$)",
        "compute",
    )
    beta = _Box(ax, 6.8, 2.95, 2.9, 1.3, "Pretrained output\nweights $\\beta_0$", "agent")
    hmat = _Box(ax, 10.4, 4.6, 1.5, 1.5, "$H$\n$k_0 \\times \\tilde N$\neq 4", "matrix")
    tmat = _Box(ax, 10.4, 1.0, 1.5, 1.5, "$T$\n$k_0 \\times m$\neq 5", "matrix")
    amat = _Box(
        ax,
        12.3,
        2.7,
        1.6,
        1.8,
        "$A^\\dagger_{t=0}$\n$= \\beta_0 [H^T T]^\\dagger$\neq 9",
        "matrix",
    )
    _arrow(ax, demo.right(0.3), batch.left(0.75), "1000", offset=(0, 0.25))
    _arrow(ax, rand.right(0.7), batch.left(0.25), "1000", offset=(0, -0.25))
    _arrow(ax, batch.right(0.8), hidden.left(0.4), "states $s$", offset=(0, 0.2))
    _arrow(ax, batch.right(0.2), targets.left(0.6), "$a, r, s'$", offset=(0, -0.2))
    _arrow(ax, hidden.right(), hmat.left())
    _arrow(ax, targets.right(), tmat.left())
    _arrow(ax, beta.bottom(), targets.top(), "Q-values")
    _arrow(ax, beta.right(), amat.left(0.5), offset=(0, 0.2))
    _arrow(ax, hmat.right(0.3), amat.top(0.5), rad=-0.2)
    _arrow(ax, tmat.right(0.7), amat.bottom(0.5), rad=0.2)
    ax.text(
        7.0,
        0.35,
        "No gradient step: only $A^\\dagger$ is computed; the output weights stay $\\beta_0$.",
        fontsize=7.5,
        color="0.3",
        ha="center",
    )
    return _stamp(fig, scale_note)


def schematic_onboard(
    scale_note: str = SCHEMATIC_NOTE, *, minibatch: int = 80, steps_per_update: int = 4
) -> Figure:
    """Figure 3: the onboard agent with online EQLM updates (eqs 10-14).

    Section 2.4: every n_step environment steps the agent's last n_step experiences and
    (k - n_step) / 2 samples from each of the demonstration and random-action memories
    form H_IC and T_IC (eqs 10-11); eqs 12-14 give new output weights beta and A-dagger.
    ``minibatch`` (k) and ``steps_per_update`` (n_step) label the boxes: the run's selected
    pair (the paper's is (80, 4)).
    """
    k, n = int(minibatch), int(steps_per_update)
    each = (k - n) // 2
    fig, ax = _canvas(11.5, 6.0, "Onboard agent with online EQLM updates")
    ax.add_patch(
        Rectangle((3.0, -0.35), 10.9, 7.1, fc="none", ec="0.35", lw=1.2, ls="--", zorder=0)
    )
    ax.text(3.15, 6.45, "Onboard computer (the paper: Jetson Nano 2 GB)", fontsize=8, color="0.3")
    env = _Box(ax, 0.2, 2.3, 2.4, 1.8, "Spacecraft in\nthe environment\n(disturbed)", "env")
    qnet = _Box(
        ax,
        3.4,
        4.5,
        3.0,
        1.6,
        "Q-network: frozen hidden\nlayers + output weights $\\beta$\ngreedy action",
        "agent",
    )
    update = _Box(
        ax,
        10.2,
        4.5,
        3.5,
        1.7,
        "EQLM update (eqs 12-14)\n$\\beta_{t+1} = K_t\\beta_t + K_t A_t^\\dagger H_{IC}^T T_{IC}$\n"
        "$A^\\dagger_{t+1} = K_t A^\\dagger_t$ (carried)",
        "compute",
    )
    batch = _Box(
        ax,
        6.6,
        2.3,
        3.0,
        1.6,
        f"Minibatch $k$ = {k}:\n$n_{{step}}$ observed\n+ $(k - n_{{step}})/2$ from each memory",
        "compute",
    )
    hmats = _Box(ax, 10.2, 2.3, 3.5, 1.4, "$H_{IC}$, $T_{IC}$\n(eqs 10-11)", "matrix")
    recent = _Box(
        ax, 3.4, 0.0, 2.8, 1.4, f"Observed experiences\n(last $n_{{step}}$ = {n})", "memory"
    )
    demo = _Box(ax, 6.6, 0.0, 1.45, 1.4, "Demonstration\nmemory", "memory")
    rand = _Box(ax, 8.15, 0.0, 1.45, 1.4, "Random-action\nmemory", "memory")
    _arrow(ax, qnet.left(0.6), env.top(0.6), "thrust action $a$\nevery 0.2 s", rad=0.3)
    _arrow(ax, env.right(0.7), qnet.bottom(0.15), "state $s$", offset=(-0.1, 0.0))
    _arrow(ax, env.bottom(0.6), recent.left(0.5), "$(s, a, r, s')$", rad=0.3, offset=(-0.3, -0.25))
    _arrow(ax, recent.top(0.8), batch.left(0.3), "$n_{step}$", offset=(-0.1, 0.2))
    _arrow(ax, demo.top(), batch.bottom(0.25), str(each), offset=(0.2, 0.0))
    _arrow(ax, rand.top(), batch.bottom(0.75), str(each), offset=(0.2, 0.0))
    _arrow(ax, batch.right(0.6), hmats.left())
    _arrow(ax, hmats.top(), update.bottom())
    _arrow(ax, update.left(), qnet.right(), "new $\\beta$ every $n_{step}$ steps", offset=(0, 0.25))
    return _stamp(fig, scale_note)
