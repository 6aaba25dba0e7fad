"""Tests for the figures of lander.book.chapters: every figure renders from small synthetic
data and carries the scale note; the method schematics (paper Figures 1-3) render."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from lander.book.chapters import ch01_environment as ch01  # noqa: E402
from lander.book.chapters import ch02_demonstrations as ch02  # noqa: E402
from lander.book.chapters import ch03_pretraining as ch03  # noqa: E402
from lander.book.chapters import ch04_eqlm_selection as ch04  # noqa: E402
from lander.book.chapters import ch05_pareto as ch05  # noqa: E402
from lander.book.chapters import ch06_offline_online as ch06  # noqa: E402
from lander.book.chapters import ch08_timing as ch08  # noqa: E402
from lander.book.kit import figure_base as fb  # noqa: E402
from lander.config import EnvConfig  # noqa: E402

NOTE = "SMOKE RUN: synthetic data for the plotting tests; a long note that has to wrap " * 2


@pytest.fixture(autouse=True)
def _close_figures() -> Iterator[None]:
    yield
    plt.close("all")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def stamped_note(fig: Figure) -> str:
    """The scale-note text of a figure, unwrapped."""
    texts = [t for t in fig.texts if t.get_gid() == fb.SCALE_NOTE_GID]
    assert len(texts) == 1, "a figure carries exactly one scale note"
    return " ".join(texts[0].get_text().split("\n"))


def check(fig: Figure, note: str = NOTE) -> None:
    """A rendered Figure with the scale note on it."""
    assert isinstance(fig, Figure)
    fig.canvas.draw()
    assert stamped_note(fig) == " ".join(note.split())
    # every text shows at least MIN_TEXT_PX tall once the figure is scaled to the column
    from matplotlib.text import Text

    need = fb.min_font_pt(fig)
    small = [
        (t.get_text(), t.get_fontsize())
        for t in fig.findobj(Text)
        if t.get_text() and t.get_visible() and t.get_fontsize() < need - 1e-9
    ]
    assert not small, f"text below {need:.1f} pt: {small[:5]}"


def synthetic_states(n: int = 60) -> np.ndarray:
    """A straight descent from Table 1 to the site: (n, 7) in m, m/s, kg."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    x0 = np.array([700.0, -300.0, 2500.0, -40.0, 10.0, -80.0, 2000.0])
    xf = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 1600.0])
    return x0 * (1.0 - s) + xf * s


def terminal_frame(rng: np.random.Generator, with_components: bool) -> pd.DataFrame:
    n = 20
    df = pd.DataFrame(
        {
            "agent": np.repeat(fb.AGENTS, n),
            "x_i": rng.normal(0, 6, 3 * n),
            "x_j": rng.normal(0, 6, 3 * n),
            "v_i": rng.normal(0, 0.7, 3 * n),
            "v_j": rng.normal(0, 0.7, 3 * n),
            "k_velocity": -np.abs(rng.normal(0.9, 0.6, 3 * n)),
        }
    )
    df["ij_position"] = np.hypot(df["x_i"], df["x_j"])
    df["ij_velocity"] = np.hypot(df["v_i"], df["v_j"])
    return df if with_components else df.drop(columns=["x_i", "x_j", "v_i", "v_j"])


@pytest.mark.parametrize(
    "schematic",
    [ch03.schematic_pretraining, ch04.schematic_initialisation, ch06.schematic_onboard],
)
def test_schematics_render(schematic) -> None:
    fig = schematic()
    check(fig, fb.SCHEMATIC_NOTE)
    ax = fig.axes[0]
    assert len(ax.patches) >= 8, "boxes and arrows are drawn"
    assert any("Demonstration" in t.get_text() for t in ax.texts)
    check(schematic(scale_note=NOTE))


def test_target_velocity_field(rng: np.random.Generator) -> None:
    check(ch01.target_velocity_field(EnvConfig(), synthetic_states(), scale_note=NOTE))
    check(ch01.target_velocity_field(EnvConfig(), None, scale_note=NOTE))


def test_on_target_velocity_points_at_the_target_point() -> None:
    xi, xj, xk = np.array([500.0]), np.array([0.0]), np.array([1015.0])
    v = ch01._on_target_velocity(EnvConfig(), xi, xj, xk)
    direction = v[:, 0] / np.linalg.norm(v[:, 0])
    expected = -np.array([500.0, 0.0, 1000.0]) / np.hypot(500.0, 1000.0)
    assert np.allclose(direction, expected)
    assert 0.0 < np.linalg.norm(v[:, 0]) < EnvConfig().v0


def test_demo_comparison() -> None:
    states = synthetic_states()
    run = {
        "states": states,
        "thrusts": np.full((len(states) - 1, 3), [0.0, 0.0, 6500.0]),
        "total_reward": -13.0,
        "landed": True,
        "fuel_used": 400.0,
        "reward_terms": {"tracking": -15.0, "effort": -12.0, "constant": 4.0, "landing_bonus": 10},
    }
    crash = {**run, "total_reward": -90.0, "landed": False, "reward_terms": {}}
    runs = {"shaped": [run, run], "min-fuel": [crash, crash], "tracker": [run, crash]}
    check(ch02.demo_comparison(runs, EnvConfig(), scale_note=NOTE, ic_labels=["a", "b"]))


def test_learning_curve(rng: np.random.Generator) -> None:
    logs = {
        s: {
            "reward": rng.normal(-50, 10, 300),
            "landed": (rng.random(300) < 0.3).astype(float),
            "epsilon": np.linspace(0.6, 0.0, 300),
        }
        for s in range(3)
    }
    check(ch03.learning_curve(logs, 1, window=50, scale_note=NOTE, paper_last100=-28.5))
    # a single seed with a reward-only log (fewer episodes than the window)
    check(ch03.learning_curve({7: {"reward": np.arange(5.0)}}, 7, scale_note=NOTE))


@pytest.mark.parametrize("with_components", [True, False])
def test_terminal_figures(rng: np.random.Generator, with_components: bool) -> None:
    df = terminal_frame(rng, with_components)
    for fn in (ch06.terminal_positions, ch06.terminal_velocities, ch06.terminal_k_velocity):
        fig = fn(df, scale_note=NOTE)
        check(fig)
        assert len([ax for ax in fig.axes if ax.get_title()]) == 3, "one panel per agent"


def test_terminal_figures_subset_of_agents(rng: np.random.Generator) -> None:
    df = terminal_frame(rng, True)
    fig = ch06.terminal_positions(df, scale_note=NOTE, agents=["online_updated"])
    check(fig)
    assert len(fig.axes) == 1


def test_trajectory_figures() -> None:
    states = synthetic_states()
    t = np.arange(len(states)) * 0.2
    thrusts = np.tile([3333.3, -10000.0, 13000.0], (len(states) - 1, 1))
    check(ch06.trajectory_positions(t, states, scale_note=NOTE))
    check(ch06.trajectory_velocities(t, states, scale_note=NOTE))
    check(ch06.trajectory_velocities(t, states, scale_note=NOTE, env_cfg=EnvConfig()))
    check(ch06.trajectory_thrusts(t, thrusts, scale_note=NOTE))
    check(ch06.trajectory_thrusts(t, thrusts, scale_note=NOTE, env_cfg=EnvConfig()))


def test_update_time_histogram(rng: np.random.Generator) -> None:
    total = rng.lognormal(np.log(1.2e-3), 0.2, 100)
    fig = ch08.update_time_histogram(
        total, 0.2, NOTE, "paper: 0.05-0.10 s, max 0.276 s", algebra_s=0.7 * total
    )
    check(fig)
    assert fig.axes[0].get_xscale() == "log"
    lo, hi = fig.axes[0].get_xlim()
    assert lo < total.min() and hi > 0.276, "both our times and the paper's are visible"


def test_pareto_scatter(rng: np.random.Generator) -> None:
    pairs = [(40, 2), (40, 4), (80, 4), (160, 16)]
    df = pd.DataFrame(
        [
            {
                "minibatch": k,
                "steps_per_update": n,
                "ij_position": abs(rng.normal(8, 6)),
                "ij_velocity": abs(rng.normal(1, 0.6)),
                "k_velocity": -abs(rng.normal(0.9, 0.6)),
            }
            for k, n in pairs
            for _ in range(10)
        ]
    )
    mask = np.zeros(len(df), dtype=bool)
    mask[[0, 11, 25, 33]] = True
    check(ch05.pareto_scatter(df, mask, scale_note=NOTE, selected=(80, 4)))
    freq = pd.Series({(40, 2): 1, (40, 4): 1, (80, 4): 1, (160, 16): 1})
    check(ch05.pareto_scatter(df, mask, freq, scale_note=NOTE))


def test_save_figure_and_captions(tmp_path: Path) -> None:
    fig = ch06.trajectory_positions(np.arange(3.0), synthetic_states(3), scale_note=NOTE)
    out = fb.save_figure(fig, tmp_path / "sub" / "fig.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = ch06.caption(
        "Figure 8",
        "Positions.",
        preset="smoke",
        scale_note="SMOKE RUN",
        artifact="data/smoke/trajectory/trajectory.npz",
        function="trajectory_positions",
    )
    for part in (
        "Figure 8",
        "smoke",
        "SMOKE RUN",
        "trajectory.npz",
        "lander.book.chapters.ch06_offline_online.trajectory_positions",
    ):
        assert part in text
    from lander.artifacts import REPO_ROOT

    assert fb.artifact_label(REPO_ROOT / "data" / "x.npz") == "data/x.npz"
