"""The published numbers of Wilson & Riccardi, held as data so reports can cite them.

Every quantitative claim in the paper ("Enabling Intelligent Onboard Guidance, Navigation, and
Control Using Near-Term Flight Hardware") is recorded here with the table, figure, section or
equation it comes from. Values are stored in SI units (m, m/s, kg, s, N); where the paper prints
another unit (km in Table 1 and in the sample trajectory) the description says so.

Metric names match the per-episode record columns used by :mod:`lander.analysis.metrics`:
``ij_position`` (norm of the terminal i/j position, m), ``ij_velocity`` (norm of the terminal
i/j velocity, m/s), ``k_velocity`` (terminal k velocity, m/s, signed: negative is downwards) and
``fuel_used`` (kg).

Inconsistencies in the paper itself are :data:`KNOWN_ISSUES` (chapter 11 lists them), so that
a reproduction report does not blame them on the replication.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd

__all__ = [
    "KNOWN_ISSUES",
    "METRICS",
    "METRIC_LABELS",
    "STATS",
    "MedianSD",
    "PaperValue",
    "SCALARS",
    "TABLE1",
    "TABLE2",
    "TABLE3",
    "TABLE4",
    "TABLE4_K_VELOCITY_IS_ABSOLUTE",
    "TABLE5",
    "all_claims",
    "claims_frame",
    "get_claim",
    "sample_trajectory_terminal_distance",
    "table1",
    "table2",
    "table3",
    "table4",
    "table5",
]


@dataclass(frozen=True)
class PaperValue:
    """One quantitative claim of the paper.

    Attributes:
        key: Unique dotted identifier, e.g. ``"table5.online_updated.fuel_used.median"``.
        value: The number as published, converted to the SI unit in ``unit``.
        unit: Unit of ``value`` ("m", "m/s", "kg", "s", "N", "" for dimensionless/counts).
        ref: Where the paper states it (table, figure, section or equation).
        description: What the number means, plus any caveat.
    """

    key: str
    value: float
    unit: str
    ref: str
    description: str


class MedianSD(NamedTuple):
    """A (median, standard deviation) cell pair as printed in Tables 3-5 (same unit)."""

    median: float
    sd: float


#: Terminal metrics in the column order of Tables 3 and 5.
METRICS: tuple[str, ...] = ("ij_position", "ij_velocity", "k_velocity", "fuel_used")
#: Statistic names used as the second level of the table column MultiIndex.
STATS: tuple[str, ...] = ("median", "sd")
#: Human-readable headers as printed in the paper, with units.
METRIC_LABELS: dict[str, str] = {
    "ij_position": "Norm ij-position (m)",
    "ij_velocity": "Norm ij-velocity (m/s)",
    "k_velocity": "k-velocity (m/s)",
    "fuel_used": "Fuel (kg)",
}
_METRIC_UNITS: dict[str, str] = {
    "ij_position": "m",
    "ij_velocity": "m/s",
    "k_velocity": "m/s",
    "fuel_used": "kg",
}

# --------------------------------------------------------------------------------------------
# Table 1: range of initial conditions (paper prints positions in km; stored here in m).
# --------------------------------------------------------------------------------------------
#: variable -> (min, max, SI unit). Sampled uniformly at the start of each episode (Sec. 3.2).
TABLE1: dict[str, tuple[float, float, str]] = {
    "i_position": (400.0, 1100.0, "m"),
    "j_position": (-1100.0, 1100.0, "m"),
    "k_position": (2400.0, 2600.0, "m"),
    "i_velocity": (-75.0, -5.0, "m/s"),
    "j_velocity": (-35.0, 35.0, "m/s"),
    "k_velocity": (-95.0, -65.0, "m/s"),
    "mass": (2000.0, 2000.0, "kg"),
}

# --------------------------------------------------------------------------------------------
# Table 2: pretraining hyperparameters (taken by the paper from its ref. [11]).
# --------------------------------------------------------------------------------------------
#: name -> value. ``k`` and ``k_demo`` are experiences per update from the agent's own replay
#: memory and from the demonstrations; together they give the 200-experience minibatch.
TABLE2: dict[str, float | tuple[int, ...]] = {
    "hidden_units": (300, 200, 300),
    "learning_rate": 1e-5,
    "epsilon_0": 0.6,
    "n_epsilon": 4000,
    "gamma": 0.926,
    "k": 100,
    "k_demo": 100,
    "n_T": 65,
}
_TABLE2_DESCRIPTIONS: dict[str, str] = {
    "hidden_units": "hidden layer widths of the Q-network (tanh activations, RMSProp)",
    "learning_rate": "RMSProp learning rate for pretraining",
    "epsilon_0": "initial epsilon of the epsilon-greedy exploration",
    "n_epsilon": "parameter controlling the epsilon decay rate",
    "gamma": "discount factor for pretraining",
    "k": "experiences per update sampled from the agent's own replay memory",
    "k_demo": "experiences per update sampled from the optimal-control demonstrations",
    "n_T": "timesteps between target network updates",
}

# --------------------------------------------------------------------------------------------
# Table 3: best pretrained agent, 5 A-dagger initialisation seeds + best of 32 seeds.
# 500 online-update episodes per row.
# --------------------------------------------------------------------------------------------
TABLE3: dict[str, dict[str, MedianSD]] = {
    "Pretrained - seed 1": {
        "ij_position": MedianSD(9.35, 7.00),
        "ij_velocity": MedianSD(1.08, 1.05),
        "k_velocity": MedianSD(-0.92, 5.05),
        "fuel_used": MedianSD(439.1, 27.4),
    },
    "Pretrained - seed 2": {
        "ij_position": MedianSD(9.58, 6.82),
        "ij_velocity": MedianSD(0.90, 1.51),
        "k_velocity": MedianSD(-1.05, 1.03),
        "fuel_used": MedianSD(436.1, 39.5),
    },
    "Pretrained - seed 3": {
        "ij_position": MedianSD(14.59, 12.12),
        "ij_velocity": MedianSD(1.83, 3.92),
        "k_velocity": MedianSD(-1.79, 6.96),
        "fuel_used": MedianSD(432.8, 62.4),
    },
    "Pretrained - seed 4": {
        "ij_position": MedianSD(11.63, 6.88),
        "ij_velocity": MedianSD(0.95, 0.62),
        "k_velocity": MedianSD(-0.93, 0.61),
        "fuel_used": MedianSD(438.1, 33.6),
    },
    "Pretrained - seed 5": {
        "ij_position": MedianSD(9.12, 5.45),
        "ij_velocity": MedianSD(1.01, 1.00),
        "k_velocity": MedianSD(-0.74, 0.65),
        "fuel_used": MedianSD(438.3, 28.9),
    },
    "Best A seed": {
        "ij_position": MedianSD(7.35, 5.89),
        "ij_velocity": MedianSD(1.03, 0.59),
        "k_velocity": MedianSD(-0.88, 0.54),
        "fuel_used": MedianSD(438.9, 26.2),
    },
}

# --------------------------------------------------------------------------------------------
# Table 4: the two most frequently Pareto-optimal (minibatch, steps per update) pairs,
# 200 episodes each (Sec. 3.2). No fuel column in the paper.
# --------------------------------------------------------------------------------------------
#: The paper prints k-velocity in Table 4 as positive 0.86 / 0.88 m/s: it is the absolute
#: terminal k-velocity (the Pareto objective of Sec. 4.2), not the signed value of Tables 3/5.
#: Compare it with ``abs(k_velocity)`` from our runs.
TABLE4_K_VELOCITY_IS_ABSOLUTE: bool = True
TABLE4: dict[tuple[int, int], dict[str, MedianSD]] = {
    (80, 4): {
        "ij_position": MedianSD(7.77, 5.74),
        "ij_velocity": MedianSD(0.95, 0.63),
        "k_velocity": MedianSD(0.86, 0.58),  # absolute value, see TABLE4_K_VELOCITY_IS_ABSOLUTE
    },
    (160, 16): {
        "ij_position": MedianSD(8.02, 7.37),
        "ij_velocity": MedianSD(1.08, 1.80),
        "k_velocity": MedianSD(0.88, 0.96),  # absolute value, see TABLE4_K_VELOCITY_IS_ABSOLUTE
    },
}

# --------------------------------------------------------------------------------------------
# Table 5: the three agents run on the Jetson Nano, 500 episodes each.
# --------------------------------------------------------------------------------------------
TABLE5: dict[str, dict[str, MedianSD]] = {
    "Pretrained": {
        "ij_position": MedianSD(7.39, 6.01),
        "ij_velocity": MedianSD(0.92, 0.58),
        "k_velocity": MedianSD(-0.84, 0.56),
        "fuel_used": MedianSD(437.2, 21.5),
    },
    "Offline updated": {
        "ij_position": MedianSD(14.85, 4.03),
        "ij_velocity": MedianSD(0.91, 0.91),
        "k_velocity": MedianSD(-0.90, 0.47),
        "fuel_used": MedianSD(449.7, 23.1),
    },
    "Online updated": {
        "ij_position": MedianSD(7.21, 7.37),
        "ij_velocity": MedianSD(0.92, 0.66),
        "k_velocity": MedianSD(-0.91, 0.56),
        "fuel_used": MedianSD(435.7, 22.8),
    },
}

#: Hyperparameter grid searched in Sec. 3.2; the pairs are
#: ``lander.analysis.pareto.grid_pairs(MINIBATCH_SIZES, STEPS_PER_UPDATE)`` (steps <= minibatch).
MINIBATCH_SIZES: tuple[int, ...] = (40, 80, 120, 160, 200)
STEPS_PER_UPDATE: tuple[int, ...] = (2, 4, 8, 16, 32, 64, 128)

#: Our evaluated agents (the evaluate stage's ``agent`` column) and Table 5's row for each,
#: as the paper prints them.
TABLE5_AGENTS: dict[str, str] = {
    "pretrained": "Pretrained",
    "offline_updated": "Offline updated",
    "online_updated": "Online updated",
}

#: Plain-language list of the paper's internal inconsistencies, each a sentence chapter 11
#: prints; the detail behind each is in the comment above it.
KNOWN_ISSUES: tuple[str, ...] = (
    # ends at x = (-0.089, -9.011, 0.024) m; its speed, 1.34 m/s, is within the 2 m/s limit;
    # if the undefined r_z of eq. 18 is the altitude, 0.024 m also exceeds its 0.01 threshold
    "The sample landing (Sec. 4.3, Figs. 8-10) ends 9.0 m from the site, which fails the "
    "paper's own landing criterion ||x|| < x_lim = 5 m (eq. 18).",
    # Sec. 4.3: "in most cases each agent is able to successfully land close to the desired
    # location"; fewer than half of the episodes of any configuration meet the limit
    "All median terminal ij-positions in Tables 3-5 (7.2-14.9 m) exceed x_lim = 5 m, so most "
    "episodes miss the eq. 18 position limit despite Sec. 4.3 describing most landings as "
    "successful.",
    # the absolute value is the Pareto objective
    "Table 4 reports k-velocity as an absolute value (0.86, 0.88 m/s); Tables 3 and 5 report "
    "it signed.",
    # Table 5's medians are 437.2 and 435.7 kg (2 kg after rounding)
    "Sec. 4.3 quotes a 2 kg fuel difference between pretrained and online updated agents; "
    "Table 5 medians differ by 1.5 kg.",
    # -28.5 cannot be read off the figure
    "Sec. 4.1 quotes a last-100-episode mean reward while Fig. 4 shows 200-episode averages.",
    # judged on the same kind of 500-episode run it is reported on
    "The best A-dagger seed row of Table 3 is the best of 32 seeds, so it is biased upwards by "
    "selection.",
)


def _scalar(key: str, value: float, unit: str, ref: str, description: str) -> PaperValue:
    return PaperValue(key=key, value=float(value), unit=unit, ref=ref, description=description)


_SCALAR_LIST: list[PaperValue] = [
    # ---- Results: pretraining (Sec. 4.1, Fig. 4) ----
    _scalar(
        "sec4_1.best_pretrained_last100_mean_reward",
        -28.5,
        "",
        "Figure 4 / Section 4.1",
        "mean cumulative episode reward of the best pretrained agent over its last 100 "
        "training episodes",
    ),
    _scalar(
        "fig4.moving_average_window",
        200,
        "episodes",
        "Figure 4 caption",
        "learning curve rewards are averaged over 200 episodes",
    ),
    _scalar(
        "sec4_1.rapid_learning_episodes",
        1000,
        "episodes",
        "Section 4.1",
        "mean cumulative reward increases most rapidly over the first 1000 episodes",
    ),
    # ---- Results: hyperparameter selection (Sec. 4.2) ----
    _scalar(
        "sec4_2.n_pareto_points",
        23,
        "",
        "Section 4.2",
        "non-dominated episodes (ij-position, ij-velocity, |k-velocity|) among all episodes",
    ),
    _scalar(
        "sec4_2.n_pareto_candidate_episodes",
        6200,
        "episodes",
        "Section 4.2",
        "episodes searched for the Pareto front (31 pairs x 200 episodes)",
    ),
    _scalar(
        "sec4_2.n_hyperparameter_pairs",
        31,
        "",
        "Sections 3.2 / 4.2",
        "(minibatch, steps per update) pairs with steps <= minibatch",
    ),
    _scalar(
        "sec3_2.episodes_per_pair",
        200,
        "episodes",
        "Section 3.2",
        "episodes run for each hyperparameter pair",
    ),
    _scalar(
        "sec4_2.top_pair_pareto_count",
        4,
        "episodes",
        "Section 4.2",
        "Pareto-optimal episodes for each of the two most frequent pairs (80,4) and (160,16)",
    ),
    _scalar(
        "sec4_2.top_pair_a_minibatch",
        80,
        "",
        "Section 4.2",
        "first most-frequent Pareto pair: minibatch size",
    ),
    _scalar(
        "sec4_2.top_pair_a_steps_per_update",
        4,
        "steps",
        "Section 4.2",
        "first most-frequent Pareto pair: steps per update",
    ),
    _scalar(
        "sec4_2.top_pair_b_minibatch",
        160,
        "",
        "Section 4.2",
        "second most-frequent Pareto pair: minibatch size",
    ),
    _scalar(
        "sec4_2.top_pair_b_steps_per_update",
        16,
        "steps",
        "Section 4.2",
        "second most-frequent Pareto pair: steps per update",
    ),
    _scalar(
        "sec4_2.selected_minibatch",
        80,
        "",
        "Section 4.2 / Table 4",
        "selected EQLM minibatch size k (lower median and SD than (160,16) in Table 4)",
    ),
    _scalar(
        "sec4_2.selected_steps_per_update",
        4,
        "steps",
        "Section 4.2 / Table 4",
        "selected n_step: update every 4 timesteps using the previous 4 experiences",
    ),
    _scalar(
        "sec4_2.demo_samples_per_update",
        38,
        "",
        "Section 4.2",
        "experiences sampled from the demonstrations per update ((80 - 4) / 2)",
    ),
    _scalar(
        "sec4_2.random_samples_per_update",
        38,
        "",
        "Section 4.2",
        "experiences sampled from the random-action memory per update ((80 - 4) / 2)",
    ),
    # ---- Results: online updates (Sec. 4.3, Figs. 7, 11, Table 5 text) ----
    _scalar(
        "sec4_3.fuel_difference_pretrained_vs_online",
        2.0,
        "kg",
        "Section 4.3",
        "quoted fuel difference between pretrained and online updated agents (Table 5 "
        "medians differ by 1.5 kg)",
    ),
    _scalar(
        "fig7.k_velocity_majority_below",
        2.0,
        "m/s",
        "Figure 7 / Section 4.3",
        "for all agents the majority of terminal k-velocity magnitudes are below 2 m/s",
    ),
    _scalar(
        "fig7.k_velocity_outliers_above",
        3.0,
        "m/s",
        "Figure 7 / Section 4.3",
        "some episodes land faster than 3 m/s",
    ),
    _scalar(
        "fig11.n_updates",
        500,
        "updates",
        "Figure 11 / Section 4.3",
        "number of timed online updates on the Jetson Nano 2GB",
    ),
    _scalar(
        "fig11.typical_update_time_low",
        0.05,
        "s",
        "Figure 11 / Section 4.3",
        "most update times lie between 0.05 s and 0.10 s (lower bound)",
    ),
    _scalar(
        "fig11.typical_update_time_high",
        0.10,
        "s",
        "Figure 11 / Section 4.3",
        "most update times lie between 0.05 s and 0.10 s (upper bound)",
    ),
    _scalar(
        "fig11.n_updates_over_sampling_time",
        2,
        "updates",
        "Figure 11 / Section 4.3",
        "updates that took longer than the 0.2 s sampling time",
    ),
    _scalar(
        "fig11.max_update_time",
        0.276,
        "s",
        "Figure 11 / Section 4.3",
        "longest update time (Jetson Nano 2GB, unoptimised TensorFlow code)",
    ),
    # ---- Sample trajectory (Sec. 4.3, Figs. 8-10), online updating agent ----
    *[
        _scalar(
            f"sec4_3.sample.x0_{axis}",
            value,
            "m",
            "Section 4.3 / Figures 8-10",
            f"sample trajectory initial {axis}-position (paper prints km)",
        )
        for axis, value in zip("ijk", (530.0, -890.0, 2450.0), strict=True)
    ],
    *[
        _scalar(
            f"sec4_3.sample.v0_{axis}",
            value,
            "m/s",
            "Section 4.3 / Figures 8-10",
            f"sample trajectory initial {axis}-velocity",
        )
        for axis, value in zip("ijk", (-15.6, -30.7, -76.2), strict=True)
    ],
    _scalar(
        "sec4_3.sample.m0",
        2000.0,
        "kg",
        "Section 4.3 / Figures 8-10",
        "sample trajectory initial mass",
    ),
    *[
        _scalar(
            f"sec4_3.sample.x_final_{axis}",
            value,
            "m",
            "Section 4.3 / Figures 8-10",
            f"sample trajectory terminal {axis}-position (9.0 m from the site overall: fails "
            "the 5 m landing limit of eq. 18)",
        )
        for axis, value in zip("ijk", (-0.089, -9.011, 0.024), strict=True)
    ],
    *[
        _scalar(
            f"sec4_3.sample.v_final_{axis}",
            value,
            "m/s",
            "Section 4.3 / Figures 8-10",
            f"sample trajectory terminal {axis}-velocity",
        )
        for axis, value in zip("ijk", (-0.71, -1.12, -0.15), strict=True)
    ],
    _scalar(
        "sec4_3.sample.fuel_used",
        455.5,
        "kg",
        "Section 4.3 / Figures 8-10",
        "sample trajectory fuel consumption",
    ),
    # ---- Experimental protocol (Sec. 3.2, 3.3) ----
    _scalar(
        "sec3_2.n_pretraining_seeds",
        32,
        "runs",
        "Section 3.2 / Section 4.1",
        "independent pretraining runs (random seeds)",
    ),
    _scalar(
        "sec3_2.pretraining_episodes",
        10000,
        "episodes",
        "Section 3.2",
        "DQN-with-demonstrations pretraining episodes per run",
    ),
    _scalar(
        "sec3_2.n_init_seeds_per_agent",
        5,
        "seeds",
        "Section 3.2 / Section 4.1",
        "A-dagger initialisation seeds per pretrained agent for agent selection",
    ),
    _scalar(
        "sec3_2.n_init_seeds_best_agent",
        32,
        "seeds",
        "Section 3.2 / Section 4.1",
        "A-dagger initialisation seeds tried for the best pretrained agent",
    ),
    _scalar(
        "sec4_1.selection_episodes",
        500,
        "episodes",
        "Section 4.1 / Table 3",
        "EQLM-update episodes used to evaluate each pretrained agent / seed",
    ),
    _scalar(
        "sec3_2.offline_update_episodes",
        500,
        "episodes",
        "Section 3.2 / Section 4.3",
        "offline EQLM update episodes before online deployment",
    ),
    _scalar(
        "sec4_3.evaluation_episodes",
        500,
        "episodes",
        "Section 4.3 / Table 5",
        "evaluation episodes per agent on the Jetson Nano",
    ),
    _scalar(
        "sec3_2.k0",
        2000,
        "",
        "Section 3.2",
        "initial minibatch size used to initialise A-dagger",
    ),
    _scalar(
        "sec3_2.k0_demo",
        1000,
        "",
        "Section 3.2",
        "experiences of k0 sampled from the agent demonstrations",
    ),
    _scalar(
        "sec3_2.k0_random",
        1000,
        "",
        "Section 3.2",
        "experiences of k0 sampled from random actions",
    ),
    _scalar(
        "sec3_2.gamma_eqlm",
        0.9,
        "",
        "Section 3.2",
        "EQLM discount factor for initialisation and online updates",
    ),
    _scalar(
        "sec3_2.pretraining_minibatch",
        200,
        "",
        "Section 3.2 / Table 2",
        "total pretraining minibatch k + k_demo",
    ),
    # ---- Environment and reward (Sec. 3.1) ----
    _scalar("sec3_1.gravity_k", -3.72, "m/s^2", "Section 3.1, eq. 16", "Mars gravity (k)"),
    _scalar("sec3_1.isp", 210.0, "s", "Section 3.1, eq. 17", "thruster specific impulse"),
    _scalar("sec3_1.g0", 9.81, "m/s^2", "Section 3.1, eq. 17", "reference gravity"),
    _scalar("sec3_1.f_max_i", 10000.0, "N", "Section 3.1", "maximum |F_i| (symmetric range)"),
    _scalar("sec3_1.f_max_j", 10000.0, "N", "Section 3.1", "maximum |F_j| (symmetric range)"),
    _scalar("sec3_1.f_max_k", 13000.0, "N", "Section 3.1", "maximum F_k (0 <= F_k)"),
    _scalar("sec3_1.n_actions_i", 7, "", "Section 3.1", "discrete thrust levels in i"),
    _scalar("sec3_1.n_actions_j", 7, "", "Section 3.1", "discrete thrust levels in j"),
    _scalar("sec3_1.n_actions_k", 3, "", "Section 3.1", "discrete thrust levels in k"),
    _scalar("sec3_1.n_actions", 147, "", "Section 3.1", "size of the discrete action space"),
    _scalar("sec3_1.disturbance_mean", 0.0, "N", "Section 3.1", "mean of the disturbance force"),
    _scalar(
        "sec3_1.disturbance_sd",
        100.0,
        "N",
        "Section 3.1",
        "standard deviation of the normally distributed disturbance force",
    ),
    _scalar(
        "sec3_1.disturbance_interval",
        5,
        "steps",
        "Section 3.1",
        "timesteps between disturbance samples (linearly interpolated between them)",
    ),
    _scalar("sec3_1.dt", 0.2, "s", "Section 3.1", "control system sampling time"),
    _scalar("eq18.alpha", -0.01, "", "Section 3.1, eq. 18", "velocity-tracking reward weight"),
    _scalar("eq18.beta", -0.05, "", "Section 3.1, eq. 18", "control-effort reward weight"),
    _scalar("eq18.eta", 0.01, "", "Section 3.1, eq. 18", "per-step constant reward"),
    _scalar("eq18.kappa", 10.0, "", "Section 3.1, eq. 18", "successful landing reward"),
    _scalar("eq18.x_lim", 5.0, "m", "Section 3.1, eq. 18", "landing limit on ||x||"),
    _scalar("eq18.v_lim", 2.0, "m/s", "Section 3.1, eq. 18", "landing limit on ||v||"),
    _scalar(
        "eq18.r_z_threshold",
        0.01,
        "",
        "Section 3.1, eq. 18",
        "threshold on r_z in the landing condition (r_z is not defined in the paper)",
    ),
    _scalar("eq20.v0", 70.0, "m/s", "Section 3.1, eq. 20", "target velocity magnitude scale"),
    _scalar(
        "eq22.target_altitude",
        15.0,
        "m",
        "Section 3.1, eq. 22",
        "target point height above the site; vertical-only guidance below it",
    ),
    _scalar(
        "eq23.v_offset_high",
        -2.0,
        "m/s",
        "Section 3.1, eq. 23",
        "k-velocity offset in v_hat above 15 m",
    ),
    _scalar(
        "eq23.v_offset_low",
        -1.0,
        "m/s",
        "Section 3.1, eq. 23",
        "k-velocity offset in v_hat at or below 15 m",
    ),
    _scalar("eq24.tau_high", 20.0, "s", "Section 3.1, eq. 24", "tau above 15 m"),
    _scalar("eq24.tau_low", 100.0, "s", "Section 3.1, eq. 24", "tau at or below 15 m"),
    *[
        _scalar(
            f"eq26.s_scale_{name}",
            value,
            "",
            "Section 3.1, eq. 26",
            f"network input scale factor for {name}",
        )
        for name, value in zip(
            ("x_i", "x_j", "x_k", "v_i", "v_j", "v_k", "m"),
            (0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.005),
            strict=True,
        )
    ],
    # ---- Hardware (Sec. 3.3) ----
    _scalar("sec3_3.cpu_clock", 1.43e9, "Hz", "Section 3.3", "Jetson Nano 2GB ARM A57 clock"),
    _scalar("sec3_3.cpu_cores", 4, "", "Section 3.3", "Jetson Nano 2GB CPU cores"),
    _scalar("sec3_3.gpu_cores", 128, "", "Section 3.3", "Jetson Nano 2GB Maxwell GPU cores"),
    _scalar("sec3_3.memory", 2.0, "GB", "Section 3.3", "Jetson Nano 2GB LPDDR4 memory"),
]

#: Every scalar (non-table) claim, keyed by ``PaperValue.key``.
SCALARS: dict[str, PaperValue] = {v.key: v for v in _SCALAR_LIST}


def row_key(label: str) -> str:
    """Key fragment of a Table 3/5 row label, as the claims' keys use it ('Pretrained -
    seed 1' -> 'pretrained_seed1', 'Best A seed' -> 'best_a_seed')."""
    return label.lower().replace(" - ", "_").replace("seed ", "seed").replace(" ", "_")


def _summary_frame(rows: dict, index: pd.Index) -> pd.DataFrame:
    """Build a (row) x (metric, stat) DataFrame from a dict of {metric: MedianSD}."""
    metrics = [m for m in METRICS if m in next(iter(rows.values()))]
    columns = pd.MultiIndex.from_product([metrics, STATS], names=["metric", "stat"])
    data = [[getattr(cells[m], s) for m in metrics for s in STATS] for cells in rows.values()]
    return pd.DataFrame(data, index=index, columns=columns, dtype=float)


def table1() -> pd.DataFrame:
    """Table 1, initial-condition ranges, in SI units.

    Returns:
        DataFrame indexed by state variable with columns ``min``, ``max`` (m, m/s or kg) and
        ``unit``.
    """
    frame = pd.DataFrame.from_dict(TABLE1, orient="index", columns=["min", "max", "unit"])
    frame.index.name = "variable"
    return frame


def table2() -> pd.DataFrame:
    """Table 2, pretraining hyperparameters.

    Returns:
        DataFrame indexed by parameter name with columns ``value`` (object: the hidden-unit
        tuple is kept as a tuple) and ``description``.
    """
    frame = pd.DataFrame(
        {
            "value": pd.Series(TABLE2, dtype=object),
            "description": pd.Series(_TABLE2_DESCRIPTIONS),
        }
    )
    frame.index.name = "parameter"
    return frame


def table3() -> pd.DataFrame:
    """Table 3 as a DataFrame: 6 rows (5 A-dagger seeds + best seed), (metric, stat) columns.

    Units: ij_position m, ij_velocity m/s, k_velocity m/s (signed), fuel_used kg.
    """
    return _summary_frame(TABLE3, pd.Index(list(TABLE3), name="row"))


def table4() -> pd.DataFrame:
    """Table 4 as a DataFrame indexed by (minibatch, steps_per_update).

    Columns are (metric, stat) for ij_position (m), ij_velocity (m/s) and k_velocity (m/s).
    The k_velocity values are absolute values (see :data:`TABLE4_K_VELOCITY_IS_ABSOLUTE`);
    the paper gives no fuel column here.
    """
    index = pd.MultiIndex.from_tuples(list(TABLE4), names=["minibatch", "steps_per_update"])
    return _summary_frame(TABLE4, index)


def table5() -> pd.DataFrame:
    """Table 5 as a DataFrame: Pretrained / Offline updated / Online updated rows.

    Columns are (metric, stat); units as in :func:`table3` (k_velocity signed).
    """
    return _summary_frame(TABLE5, pd.Index(list(TABLE5), name="agent"))


def _table_claims(
    table: str, rows: dict, ref: str, context: str, abs_k: bool = False
) -> list[PaperValue]:
    claims = []
    for label, cells in rows.items():
        key = f"{label[0]}_{label[1]}" if isinstance(label, tuple) else row_key(label)
        for metric, cell in cells.items():
            for stat in STATS:
                note = " (absolute value)" if abs_k and metric == "k_velocity" else ""
                claims.append(
                    PaperValue(
                        key=f"{table}.{key}.{metric}.{stat}",
                        value=float(getattr(cell, stat)),
                        unit=_METRIC_UNITS[metric],
                        ref=ref,
                        description=f"{context} {label}: {stat} of {METRIC_LABELS[metric]}{note}",
                    )
                )
    return claims


def all_claims() -> list[PaperValue]:
    """Every quantitative claim of the paper, for the reproduction report.

    Includes each cell of Tables 1-5 (Table 2's hidden units as one entry per layer) followed
    by the scalar claims of :data:`SCALARS`. Keys are unique.
    """
    claims: list[PaperValue] = []
    for var, (lo, hi, unit) in TABLE1.items():
        for bound, value in (("min", lo), ("max", hi)):
            claims.append(
                PaperValue(
                    f"table1.{var}.{bound}",
                    value,
                    unit,
                    "Table 1",
                    f"{bound} initial {var.replace('_', ' ')}",
                )
            )
    for name, value in TABLE2.items():
        if isinstance(value, tuple):
            for layer, width in enumerate(value, start=1):
                claims.append(
                    PaperValue(
                        f"table2.{name}.layer{layer}",
                        float(width),
                        "units",
                        "Table 2",
                        f"{_TABLE2_DESCRIPTIONS[name]}: layer {layer}",
                    )
                )
        else:
            claims.append(
                PaperValue(
                    f"table2.{name}", float(value), "", "Table 2", _TABLE2_DESCRIPTIONS[name]
                )
            )
    claims += _table_claims("table3", TABLE3, "Table 3", "best pretrained agent,")
    claims += _table_claims(
        "table4", TABLE4, "Table 4", "(minibatch, steps per update) =", abs_k=True
    )
    claims += _table_claims("table5", TABLE5, "Table 5", "Jetson Nano agent")
    claims += list(SCALARS.values())
    return claims


def get_claim(key: str) -> PaperValue:
    """Look up one claim by key.

    Raises:
        KeyError: if no claim has this key.
    """
    for claim in all_claims():
        if claim.key == key:
            return claim
    raise KeyError(key)


def claims_frame() -> pd.DataFrame:
    """All claims as a DataFrame indexed by key with value, unit, ref and description."""
    return pd.DataFrame([vars(c) for c in all_claims()]).set_index("key")


def sample_trajectory_terminal_distance() -> float:
    """Distance (m) of the Sec. 4.3 sample trajectory's end point from the landing site.

    About 9.01 m, which exceeds the eq. 18 landing limit x_lim = 5 m (see module docstring).
    """
    x = np.array([SCALARS[f"sec4_3.sample.x_final_{a}"].value for a in "ijk"])
    return float(np.linalg.norm(x))
