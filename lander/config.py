"""Every constant of the paper and every knob of the replication, in one place.

The configuration is a tree of frozen dataclasses. Each leaf carries its unit in the
docstring of its dataclass. Named *presets* (``smoke``, ``book``, ``paper``) are complete
configurations; dotted overrides (``dqn.episodes=200``) change single leaves and are
validated (unknown key, wrong type, out-of-range value all raise :class:`ConfigError`).

Each field's range sits beside it (:func:`positive`, :func:`non_negative`,
:func:`unit_interval`, :func:`one_of`); the rules between fields are :func:`validate`'s.
The hashes that tie an artifact to its configuration are :mod:`lander.hashing`'s.

Choices where the paper is silent are made *here* and nowhere else; each is marked
"(choice)" in its docstring and listed in the book's environment chapter
(:mod:`lander.book.kit.config_docs` reads them).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field, replace
from typing import Any

from lander.config_rules import check_rules
from lander.fields import (
    ConfigError,
    check_ranges,
    leaf_keys,
    non_negative,
    one_of,
    positive,
    set_leaves,
    unit_interval,
)

#: tf.linalg.pinv's default relative cut-off for a 300 x 147 float32 matrix: 10 max(M, N) eps.
TF_FLOAT32_PINV_RCOND = 10 * 300 * 2.0**-23
#: The same rule in float64 (10 x 300 x 2^-52).
TF_FLOAT64_PINV_RCOND = 10 * 300 * 2.0**-52
#: numpy's numerical-rank cut-off for the same matrix in float64: max(M, N) eps.
NUMPY_PINV_RCOND = 300 * 2.0**-52


@dataclass(frozen=True)
class EnvConfig:
    """The 3-DOF Mars powered-descent environment (paper section 3.1, eqs 15-26, Table 1).

    Units: metres, seconds, kilograms, newtons; accelerations in N/kg (= m/s^2).
    """

    gravity: float = -3.72
    """k-component of Mars gravity g (N/kg); i and j components are zero (eq 16)."""
    isp: float = positive(210.0)
    """Specific impulse of each thruster I_sp (s) (eq 17)."""
    g0: float = positive(9.81)
    """Reference gravity g_0 (N/kg) (eq 17)."""
    dt: float = positive(0.2)
    """Control period / sampling time (s)."""
    thrust_max: tuple[float, float, float] = (10_000.0, 10_000.0, 13_000.0)
    """F_max per axis (N): i and j in [-F, F], k in [0, F]."""
    thrust_levels: tuple[int, int, int] = (7, 7, 3)
    """Discrete levels per axis; 7 x 7 x 3 = 147 actions."""
    disturbance_std: float = non_negative(100.0)
    """Standard deviation of each component of F_env (N); 0 gives nominal conditions."""
    disturbance_period: int = positive(5)
    """F_env is drawn every this many control steps and linearly interpolated between draws."""
    rk4_substeps: int = positive(1)
    """(choice) RK4 substeps per control step. One RK4 step per 0.2 s is already accurate
    to within a centimetre over an episode because the dynamics are smooth within a step
    (thrust constant, disturbance linear); see tests/test_env.py
    (test_rk4_matches_high_accuracy_reference_within_a_centimetre)."""
    # reward, eq 18
    alpha: float = -0.01
    """Weight of the velocity-tracking error ||v - v_targ|| (per m/s)."""
    beta: float = -0.05
    """Weight of the control effort ||F / F_max|| (dimensionless)."""
    eta: float = 0.01
    """Constant reward per step."""
    kappa: float = 10.0
    """Landing bonus."""
    landing_altitude: float = 0.01
    """Altitude below which the lander is on the ground for the kappa term, r_z (m)."""
    x_lim: float = positive(5.0)
    """Landing position limit on ||x|| (m)."""
    v_lim: float = positive(2.0)
    """Landing speed limit on ||v|| (m/s)."""
    # target velocity, eqs 19-24
    v0: float = positive(70.0)
    """Target speed scale v_0 (m/s) (eq 20)."""
    switch_altitude: float = 15.0
    """Altitude where the target velocity switches to vertical (m) (eqs 22-24)."""
    v_hat_offset_high: float = -2.0
    """k-offset of v-hat above the switch altitude (m/s) (eq 23)."""
    v_hat_offset_low: float = -1.0
    """k-offset of v-hat below the switch altitude (m/s) (eq 23)."""
    tau_high: float = positive(20.0)
    """Time constant tau above the switch altitude (s) (eq 24)."""
    tau_low: float = positive(100.0)
    """Time constant tau below the switch altitude (s) (eq 24)."""
    tgo_eps: float = positive(1e-6)
    """(choice) Guard on ||v-hat|| in t_go = ||r-hat|| / max(||v-hat||, eps) (m/s) (eq 21)."""
    # observation, eqs 25-26
    state_scale: tuple[float, float, float, float, float, float, float] = (
        0.01,
        0.01,
        0.01,
        0.1,
        0.1,
        0.1,
        0.005,
    )
    """s_scale of eq 26, applied to (x, v, m)."""
    # starting state, Table 1
    init_low: tuple[float, float, float, float, float, float, float] = (
        400.0,
        -1100.0,
        2400.0,
        -75.0,
        -35.0,
        -95.0,
        2000.0,
    )
    """Lower bounds of the uniform initial state (m, m/s, kg) (Table 1)."""
    init_high: tuple[float, float, float, float, float, float, float] = (
        1100.0,
        1100.0,
        2600.0,
        -5.0,
        35.0,
        -65.0,
        2000.0,
    )
    """Upper bounds of the uniform initial state (m, m/s, kg) (Table 1)."""
    # episode end (all choices: the paper is silent)
    max_steps: int = positive(600)
    """(choice) Time limit as truncation: 600 steps = 120 s, following Gaudet et al.'s
    3-DOF environment. Set at registration (gymnasium TimeLimit)."""
    dry_mass: float = positive(1000.0)
    """(choice) Dry mass (kg): the episode terminates when the mass reaches it. The paper's
    landings use about 440 kg of the 2000 kg, so 1000 kg of propellant is ample and is only
    reached by an agent that burns at full thrust for a minute or more."""
    climb_margin: float = positive(500.0)
    """(choice) Terminate when the range ||x|| grows this far (m) beyond its minimum so far
    in the episode: the lander is flying away from the site."""


@dataclass(frozen=True)
class DemoConfig:
    """Optimal-control demonstrations (paper section 2.2) and the random-action memory."""

    n_demos: int = positive(100)
    """Number of Table 1 initial conditions solved (one demonstration each)."""
    objective: str = one_of("shaped", ("shaped", "min_fuel"))
    """'shaped' (continuous analogue of eq 18) or 'min_fuel'."""
    n_intervals: int = positive(60)
    """Multiple-shooting intervals of the transcription."""
    tf_bounds: tuple[float, float] = (20.0, 110.0)
    """Bounds on the free final time (s)."""
    eps_track: float = positive(0.05)
    """Smoothing of ||v - v_targ|| in the shaped cost (m/s)."""
    eps_effort: float = positive(0.01)
    """Smoothing of ||F / F_max|| in the shaped cost (dimensionless)."""
    touchdown_speed: float = 1.0
    """Downward speed at touchdown required of the plan (m/s)."""
    thrust_margin: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Fraction of F_max the plan may use per axis (feedback keeps the rest)."""
    track_kp: float = positive(0.05)
    """(choice) Position gain K_p of the plan tracker (1/s^2; times the mass gives N/m):
    natural frequency 0.22 rad/s, damping 0.67. Of the pairs tried, (0.05, 0.3), (0.09,
    0.6), (0.2, 1.0), (0.4, 1.5), this one had the lowest worst touchdown speed and the best
    mean reward over 120 shaped plans."""
    track_kd: float = positive(0.3)
    """(choice) Velocity gain K_d of the plan tracker (1/s; times the mass gives N s/m)."""
    tracking: str = one_of("closed_loop", ("closed_loop", "open_loop"))
    """(choice) How a plan is flown into a demonstration: 'closed_loop' (the plan tracker's
    PD feedback on the plan's state, ours) or 'open_loop' (the plan's own thrust, rounded to
    the actions with the sigma-delta carry and no feedback: ref [11]'s abstract describes
    its demonstrations as "open-loop control for optimal trajectories"). Either way only
    the landings are kept."""
    brake_floor_altitude: float = non_negative(5.0)
    """(choice) Altitude (m) below which the plan tracker's k thrust is at least the
    constant-deceleration braking to the touchdown speed. On 40 Table 1 states the worst
    touchdown speed was 2.03 m/s without the floor (one miss), 1.18 m/s with it from 5 m and
    1.43 m/s from 15 m; from 5 m, 120 of 120 shaped plans from three seeds landed."""
    vt_gain: float = positive(2.0)
    """(choice) Gain K (1/s) of the eq 19 velocity tracker, the baseline chapter 2 compares
    the demonstrations with (on 40 Table 1 states K = 0.5 landed 30, K = 1, 2, 3 all 40;
    K = 2 had the best mean reward)."""
    ipopt_mu_init: float = positive(1e-2)
    """(choice) IPOPT's initial barrier parameter, with the monotone strategy: iterates stay
    near the straight-line guess (on 16 Table 1 states with 60 intervals the default 0.1
    solved 7/16, adaptive mu 6/16, 1e-2 all 16 in about 0.5 s each)."""
    ipopt_mu_strategy: str = one_of("monotone", ("monotone", "adaptive"))
    """(choice) IPOPT's barrier update strategy."""
    ipopt_tol: float = positive(1e-6)
    """(choice) IPOPT's convergence tolerance."""
    ipopt_acceptable_tol: float = positive(1e-4)
    """(choice) IPOPT's 'acceptable' tolerance, reached for ipopt_acceptable_iter iterations."""
    ipopt_acceptable_iter: int = positive(15)
    """(choice) Iterations at the acceptable tolerance that end a solve."""
    ipopt_max_iter: int = positive(2000)
    """(choice) IPOPT's iteration limit."""
    ipopt_linear_solver: str = "mumps"
    """IPOPT's linear solver (MUMPS ships with CasADi's wheels)."""
    ipopt_retry_mu_init: tuple[float, ...] = positive((1e-3, 1e-2))
    """(choice) Initial barrier parameter of the retries, cycled, each with a perturbed
    initial guess: 1e-3 solved the one 20-interval case that 1e-2 missed."""
    region_demos: int = non_negative(0)
    """(choice) Demonstrations added after Table 1's, from Table 1 with the i-velocity
    uniform in ``region_v_i`` (where free falls start, chapter 10); 0 = none (ours)."""
    region_v_i: tuple[float, float] = (-75.0, -60.0)
    """(choice) The i-velocity range (m/s, low inclusive) of the ``region_demos``."""
    max_retries: int = non_negative(1)
    """Retries of a failed solve (with a perturbed initial guess) before skipping it."""
    random_memory_size: int = positive(20_000)
    """Transitions in the uniformly-random-action memory used by EQLM."""
    seed: int = 0
    """Seed of the initial conditions and of the random-action memory."""


@dataclass(frozen=True)
class DQNConfig:
    """DQN pretraining with demonstrations (paper section 2.2, Table 2)."""

    hidden: tuple[int, int, int] = (300, 200, 300)
    """Hidden units; tanh activations (Table 2)."""
    learning_rate: float = positive(1e-5)
    """RMSProp learning rate (Table 2)."""
    rmsprop_alpha: float = 0.9
    """(choice) RMSProp smoothing constant, TensorFlow's default (the authors used TF)."""
    rmsprop_eps: float = 1e-7
    """(choice) RMSProp epsilon, TensorFlow's default."""
    epsilon_start: float = unit_interval(0.6)
    """Initial exploration rate epsilon_0 (Table 2)."""
    epsilon_end: float = unit_interval(0.0)
    """Final exploration rate after n_epsilon episodes."""
    epsilon_ratio: float = unit_interval(0.4)
    """n_epsilon / episodes; the paper's 4000 / 10000. Scales with reduced presets."""
    episodes: int = positive(10_000)
    """Pretraining episodes per seed."""
    gamma: float = unit_interval(0.926)
    """Discount factor (Table 2)."""
    batch_agent: int = positive(100)
    """k: samples from the agent's own memory per update (Table 2)."""
    batch_demo: int = positive(100)
    """k_demo: samples from the demonstration memory per update (Table 2)."""
    target_sync: int = positive(65)
    """n_T: updates between target-network copies (Table 2)."""
    buffer_size: int = positive(100_000)
    """(choice) Capacity of the agent's replay memory (transitions)."""
    learning_starts: int = non_negative(200)
    """(choice) Environment steps before the first update (one full minibatch available)."""
    td_target: str = one_of("taken_action", ("taken_action", "vector"))
    """(choice) What the loss of eq 2 compares: 'taken_action' (Q(s, a) of the taken action
    against eq 1's y, the minibatch mean of the squared errors) or 'vector' (the authors'
    public Q-network agent: the target network's 147 Q(s) with the taken action's entry
    replaced by y, the squared errors summed over the 147 actions, then averaged over the
    minibatch). The sensitivity stage measures the difference (chapter 10)."""
    per_sample: bool = False
    """(choice) False: one optimiser step per minibatch on its mean loss (ours). True: the
    authors' public code's one step per sampled experience (200 per environment step), by
    the mean-field stand-in of :mod:`lander.learn.per_sample` (same learning rate)."""
    per_sample_chunks: int = positive(8)
    """(choice) Chunks of the minibatch the per-sample stand-in steps through in turn, each
    at the weights the previous left, so that it follows the weights' motion within the
    authors' 200-step loop (chapter 10 measures how closely, against 1 chunk)."""
    double_q: bool = False
    """(beyond the paper) Double-DQN targets: eq 1's max_a' Q_target(s', a') replaced by
    Q_target(s', argmax_a' Q_online(s', a')). Off in the paper; a remedy the sensitivity
    stage tries on the free fall."""
    optimizer: str = one_of("rmsprop", ("rmsprop", "tf1_rmsprop"))
    """(choice) 'rmsprop': torch's RMSprop, which is TF2/Keras's (mean square v starts at 0,
    update lr g / (sqrt(v) + eps)); 'tf1_rmsprop': TF1's tf.train.RMSPropOptimizer, which
    the authors' public code uses (v starts at 1, update lr g / sqrt(v + eps); with
    rmsprop_eps = 1e-10, its default)."""
    init: str = one_of("glorot", ("glorot", "uniform_0_0.1"))
    """(choice) Initial weights: 'glorot' (Keras's default: Glorot-uniform weights, zero
    biases) or 'uniform_0_0.1' (the authors' public code: every weight uniform in [0, 0.1],
    zero biases)."""
    timeout_terminal: bool = False
    """(choice) Whether the end of an episode at the time limit (env.max_steps) is stored
    as terminal, with no bootstrap in eq 1. False: the truncation bootstraps. The ledger
    of chapter 10 gives the evidence for each value."""
    loss_reduction: str = one_of("mean", ("mean", "sum"))
    """(choice) The minibatch's squared TD errors averaged ('mean', eq 2, ours) or summed
    ('sum', the authors' QLearn: 200 times the gradient, which meets ``clip_norm``)."""
    clip_norm: float = non_negative(0.0)
    """(choice) Each parameter tensor's gradient clipped to this L2 norm before the step
    (TF's ``tf.clip_by_norm``; QLearn: 1.0); 0 = none (ours)."""
    sample_replacement: bool = True
    """(choice) Minibatches drawn with replacement (ours) or without (QLearn)."""
    margin_loss: float = non_negative(0.0)
    """Weight of an optional DQfD large-margin loss on demonstrations; 0 = off (paper)."""
    margin: float = 0.8
    """Margin of the optional large-margin loss."""
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    """Pretraining seeds."""
    checkpoint_every: int = positive(50)
    """Episodes between checkpoints."""

    @property
    def epsilon_episodes(self) -> int:
        """n_epsilon: episodes over which epsilon decays linearly (4000 at paper scale)."""
        return max(1, round(self.epsilon_ratio * self.episodes))


@dataclass(frozen=True)
class EQLMConfig:
    """Extreme Q-Learning Machine updates (paper sections 2.3, 2.4, 3.2)."""

    gamma: float = unit_interval(0.9)
    """Discount factor for initialisation and online updates."""
    k0_demo: int = positive(1000)
    """Initialisation experiences from the demonstration memory."""
    k0_random: int = positive(1000)
    """Initialisation experiences from the random-action memory (k0 = 2000 in all)."""
    minibatch: int = positive(80)
    """k: minibatch of an online update (selected pair)."""
    steps_per_update: int = positive(4)
    """n_step: environment steps between updates (selected pair)."""
    dtype: str = one_of("float64", ("float32", "float64"))
    """Precision of A and beta: 'float64' or 'float32'."""
    init: str = one_of("eq9", ("eq9", "ridge_prior"))
    """How A is initialised: 'eq9' (the paper: A = beta0 (H^T T)^+, equation 9) or
    'ridge_prior' (A = (I / gamma_reg + H^T H)^-1 of equation 7 with the pretrained beta0
    kept, i.e. recursive least squares continued from the pretrained weights; symmetric
    positive definite, offered because equation 9's A has rank at most 147 < 300)."""
    gamma_reg: float = positive(0.001)
    """Regularisation gamma-tilde of equation 7 (used by 'ridge_prior'; the authors' EQLM
    code defaults to 0.001)."""
    target_every: int = non_negative(50)
    """(choice) EQLM updates between copies of beta into the target output weights that give
    max_a Q(s', a) in equation 1 (0 = use the current beta). The paper does not state it;
    the authors' EQLM agent (strath-ace/smart-ml, EQLM/q_agents.py) keeps a target network
    refreshed every target_steps = 50 updates, its default. Online episodes restart the
    target with beta."""
    pinv_rcond: float = positive(TF_FLOAT32_PINV_RCOND)
    """(choice) Relative singular-value cut-off of the pseudo-inverse [H^T T]^+ of equation 9
    (values below pinv_rcond x the largest are dropped). The paper does not state it; its
    implementation is TensorFlow in float32 (section 3.3), whose tf.linalg.pinv default is
    10 x max(rows, cols) x eps = 10 x 300 x 2^-23 = 3.58e-4 for the 300 x 147 H^T T. With
    cond(H^T T) near 5e6 this keeps about 8-9 of the 147 singular values and keeps A small;
    numpy's cut-off (NUMPY_PINV_RCOND = 300 x 2^-52, all 147 kept) lets offline updates
    diverge (chapter 7)."""


@dataclass(frozen=True)
class SelectConfig:
    """Selection of the best pretrained agent and A-matrix seed (sections 3.2, 4.1; Table 3)."""

    init_seeds: int = positive(5)
    """A-initialisation seeds per pretrained agent."""
    episodes: int = positive(500)
    """EQLM-updated episodes per (agent, init seed) run."""
    best_agent_seeds: int = positive(32)
    """A-initialisation seeds tried for the best agent."""


@dataclass(frozen=True)
class ParetoConfig:
    """Hyperparameter selection by Pareto front (sections 3.2, 4.2; Table 4)."""

    steps_per_update: tuple[int, ...] = (2, 4, 8, 16, 32, 64, 128)
    """Grid of n_step."""
    minibatch: tuple[int, ...] = (40, 80, 120, 160, 200)
    """Grid of k; pairs with n_step > k are excluded (31 pairs)."""
    episodes: int = positive(200)
    """Episodes per pair."""
    max_pairs: int = non_negative(0)
    """Use only the first this many pairs (0 = all); the smoke preset reduces it."""


@dataclass(frozen=True)
class EvalConfig:
    """Offline updating, evaluation, trajectory and timing (sections 3.2, 4.3; Table 5)."""

    offline_episodes: int = positive(500)
    """Episodes of offline EQLM updates (carried across episodes)."""
    eval_episodes: int = positive(500)
    """Evaluation episodes per agent (pretrained, offline updated, online updated)."""
    timing_updates: int = positive(500)
    """Online updates timed for Figure 11."""
    trajectory_state: tuple[float, float, float, float, float, float, float] = (
        530.0,
        -890.0,
        2450.0,
        -15.6,
        -30.7,
        -76.2,
        2000.0,
    )
    """Initial state of the sample trajectory (m, m/s, kg) (section 4.3)."""
    seed: int = 12345
    """Seed of the evaluation episodes' initial conditions and disturbances."""


@dataclass(frozen=True)
class StudyConfig:
    """The EQLM initialisation study (beyond the paper; chapter 7): every A variant flown
    by the best agent with the selected pair on the same episodes."""

    offline_episodes: int = positive(300)
    """Episodes of offline updates (carried) per variant, on the offline stage's episodes."""
    online_episodes: int = positive(300)
    """Online episodes (each from the variant's initial beta and A) per variant, on the
    evaluate stage's episodes."""
    a_seeds: int = positive(8)
    """A seeds of the best agent per variant for the A-seed sensitivity."""
    seed_episodes: int = positive(50)
    """Online episodes per A seed (the select stage's first episodes, so the variant the
    select stage ran is read from its records, not re-run)."""


@dataclass(frozen=True)
class GapConfig:
    """Why our numbers differ from the paper's (stage ``gap``, chapter 9; beyond the paper)."""

    freefall_k_velocity: float = -10.0
    """An episode is a free fall when it ends with v_k below this (m/s; 5 v_lim of eq 18)."""
    bins: int = 7
    """Bins per Table 1 variable; the failure region is the worst bin of the best predictor."""
    takeover_steps: tuple[int, ...] = (0, 5, 10, 15, 20, 30, 40)
    """Control steps another controller flies before the agent does (the experiments)."""
    experiment_episodes: int = 0
    """Free-fall episodes flown in the experiments, the first ones (0: all)."""
    long_source: str = "long/pretrain"
    """``preset/stage`` of the paper-length seeds compared (read only; never an input)."""
    follower_gains: tuple[float, ...] = positive((2.0, 5.0))
    """(choice) Gains K (1/s) of the eq 19-24 velocity tracker flown on the evaluation
    episodes, with and without the sigma-delta carry, for what following the target costs:
    2 is chapter 2's ``demos.vt_gain``, 5 = 1 / dt asks for the target within one step."""
    branch_altitudes: tuple[float, ...] = positive((50.0, 15.0))
    """(choice) Altitudes (m) from which each agent's flights are continued by the tracker
    at those gains, the last metres' experiment (15 m is eq 22's switch altitude)."""


@dataclass(frozen=True)
class BellmanConfig:
    """Where the learnt Q-function's over-estimate of a free fall sits (stage ``bellman``,
    chapter 10; beyond the paper): every agent the gap stage flies, flown again on its free
    falls and on some of its other episodes, with eq 1's one-step residual at every step."""

    bulk_episodes: int = non_negative(50)
    """(choice) Episodes per agent that are not free falls flown beside its free falls, for
    the comparison: the first ones of the gap stage's flights."""
    profile_steps: int = positive(60)
    """(choice) Control steps of each flight in the step-by-step profile (12 s, about four
    of eq 1's horizons 1 / (1 - gamma) at gamma = 0.926)."""
    map_others: int = non_negative(10)
    """(choice) Other flights per agent (the first ones flown) whose first decision is
    flown with each of the 147 first actions beside every free fall's, for the comparison
    of the first-decision map (147 flights each: about 3 s for a free fall and 7 s for a
    longer landing on AMD EPYC AVX2, so fewer than ``bulk_episodes``)."""


@dataclass(frozen=True)
class SensitivityConfig:
    """What the paper leaves open, measured (stage ``sensitivity``, chapter 10; beyond the
    paper): pretraining variants of its silent choices (:data:`lander.choices.VARIANTS`),
    each seed trained for ``dqn.episodes`` and flown greedily on the evaluate stage's
    episodes beside the preset's own pretrained seeds."""

    variants: tuple[str, ...] = ()
    """Names of the variants trained (keys of :data:`lander.choices.VARIANTS`)."""
    seeds: tuple[int, ...] = (0, 1)
    """Pretraining seeds of every variant: seeds of ``dqn.seeds``, so that each variant
    seed is paired with the preset's own seed of the same number (same episodes, same
    exploration draws until the policies part)."""
    eval_episodes: int = positive(1000)
    """Greedy evaluation episodes per agent, the evaluate stage's episodes 0, 1, ... (its
    first ``evaluate.eval_episodes`` are exactly the evaluate stage's)."""
    objective_steps: tuple[int, ...] = non_negative((0, 10))
    """(choice) Control steps after which each free-fall flight is continued by other
    controllers in the objective test (:mod:`lander.pipeline.objective_flights`): the initial
    state, and 2 s later."""
    objective_brake_steps: tuple[int, ...] = positive((10, 25))
    """(choice) Steps of full braking (2 s and 5 s) before the agent takes over again in the
    objective test's braking continuations."""
    map_free_falls: int = non_negative(20)
    """(choice) Free falls per agent (the first ones flown) whose first decision is flown
    with each of the 147 first actions: chapter 10's first-decision map, per variant."""
    map_others: int = non_negative(10)
    """(choice) Other flights per agent (the first ones flown) mapped beside them."""
    protocol_variants: tuple[str, ...] = ()
    """(rule) Variants of ``variants`` that also fly the paper's whole protocol (select,
    pareto, offline, evaluate) with ``seeds`` as the pretrained agents, for a Table 5 row
    beside the paper's (stage ``protocol``): those whose free-fall rate at 2,500 episodes
    lies below every baseline seed's (chapter 10's rule)."""


@dataclass(frozen=True)
class RunConfig:
    """How the stages run (not part of any result's hash)."""

    workers: int = positive(2)
    """Parallel worker processes (one thread each)."""
    backend: str = one_of("local", ("local", "ray"))
    """Where independent pieces run: 'local' (a process pool) or 'ray' (pip install .[ray])."""
    address: str = ""
    """Address of an existing Ray cluster; empty starts a local Ray instance."""
    device: str = one_of("cpu", ("cpu", "cuda"))
    """Torch device of the networks: 'cpu' (the tested default) or 'cuda'."""
    snapshots_before_end: tuple[int, ...] = positive(())
    """Pretraining episodes before the end at which each seed keeps a copy of its online
    network (``seed_XXX/snapshots/qnet_EEEEEE.pt``), for chapter 9's check of how much the
    greedy policy still moves late in training; no number depends on it (empty: none)."""


@dataclass(frozen=True)
class Config:
    """A complete, resolved configuration."""

    preset: str
    """Name of the preset this came from (recorded; part of the hash)."""
    scale_note: str
    """Human-readable statement of the scale, printed on every page and figure."""
    compare_with: str = ""
    """The preset whose run the book sets beside this one, to show what training length
    buys (chapter 3's learning curves, the report's verdicts at both lengths): ``book``
    (2,500 episodes per seed) and ``long`` (10,000) name each other, as do ``smoke`` and
    ``smoke-long``; empty: none."""
    env: EnvConfig = field(default_factory=EnvConfig)
    demos: DemoConfig = field(default_factory=DemoConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)
    eqlm: EQLMConfig = field(default_factory=EQLMConfig)
    select: SelectConfig = field(default_factory=SelectConfig)
    pareto: ParetoConfig = field(default_factory=ParetoConfig)
    evaluate: EvalConfig = field(default_factory=EvalConfig)
    study: StudyConfig = field(default_factory=StudyConfig)
    gap: GapConfig = field(default_factory=GapConfig)
    bellman: BellmanConfig = field(default_factory=BellmanConfig)
    sensitivity: SensitivityConfig = field(default_factory=SensitivityConfig)
    run: RunConfig = field(default_factory=RunConfig)

    @property
    def is_smoke(self) -> bool:
        """True for the CI presets (``smoke`` and its longer twin ``smoke-long``)."""
        return self.preset in ("smoke", "smoke-long")

    @property
    def is_paper_scale(self) -> bool:
        """True only for the paper preset without overrides (the paper's full scale)."""
        return self.preset == "paper" and _content(self) == _content(_paper())

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON-serialisable)."""
        return dataclasses.asdict(self)


def _content(cfg: Config) -> dict[str, Any]:
    """What a config computes: everything but ``run`` (how it runs)."""
    d = cfg.to_dict()
    d.pop("run")
    return d


# ----------------------------------------- Presets -----------------------------------------


def _paper() -> Config:
    return Config(
        preset="paper",
        scale_note="paper scale: 32 seeds x 10,000 pretraining episodes",
        dqn=DQNConfig(episodes=10_000, seeds=tuple(range(32))),
    )


def _book() -> Config:
    return Config(
        preset="book",
        scale_note=(
            "REDUCED SCALE (book preset): pretraining 4 seeds x 2,500 episodes "
            "(paper: 32 x 10,000); later stages at the paper's scale"
        ),
        compare_with="long",
        dqn=DQNConfig(episodes=2_500, seeds=(0, 1, 2, 3)),
        # chapter 10's variants, in the order they run (the ledger says why each)
        sensitivity=SensitivityConfig(
            variants=(
                "authors_target",
                "double_dqn",
                "tf1_rmsprop",
                "open_loop_demos",
                "dqfd_margin",
                "per_sample_standin",
                "timeout_terminal",
                "authors_init",
                "authors_code",
                "min_fuel_demos",
                "authors_clip",
                "qlearn_defaults",
                "failure_region_demos",
                "replay_500k",
            ),
            seeds=(0, 1),
        ),
    )


def _long() -> Config:
    return Config(
        preset="long",
        scale_note=(
            "REDUCED SCALE (long preset): pretraining 4 of the paper's 32 seeds x 10,000 "
            "episodes (the paper's length); later stages at the paper's scale"
        ),
        compare_with="book",
        # seeds 4-7: seeds 4 and 5 began as the book preset's extra long seeds
        dqn=DQNConfig(episodes=10_000, seeds=(4, 5, 6, 7)),
        run=RunConfig(snapshots_before_end=(1000, 750, 500, 250)),
        gap=GapConfig(long_source="book/pretrain"),  # chapter 9's other length
        # a variant that beats every book seed's free-fall rate reruns here at 10,000
        # and QLearn's defaults run at the paper's length whatever their 2,500 result (#44)
        sensitivity=SensitivityConfig(variants=("qlearn_defaults",), seeds=(4, 5)),
    )


def _smoke() -> Config:
    return Config(
        preset="smoke",
        scale_note="SMOKE RUN: a handful of episodes per stage, for CI only; numbers mean nothing",
        demos=DemoConfig(n_demos=4, n_intervals=30, random_memory_size=3_000),
        dqn=DQNConfig(episodes=4, seeds=(0, 1), buffer_size=5_000, checkpoint_every=2),
        eqlm=EQLMConfig(k0_demo=200, k0_random=200),
        select=SelectConfig(init_seeds=2, episodes=2, best_agent_seeds=3),
        # the two pairs the paper compares in Table 4, and their cross terms
        pareto=ParetoConfig(steps_per_update=(4, 16), minibatch=(80, 160), episodes=2),
        evaluate=EvalConfig(offline_episodes=2, eval_episodes=3, timing_updates=20),
        study=StudyConfig(offline_episodes=2, online_episodes=2, a_seeds=2, seed_episodes=2),
        compare_with="smoke-long",
        gap=GapConfig(experiment_episodes=1, long_source="smoke-long/pretrain"),
        bellman=BellmanConfig(map_others=1),
        sensitivity=SensitivityConfig(
            variants=("authors_target", "double_dqn"),
            seeds=(0,),
            eval_episodes=3,
            map_free_falls=1,
            map_others=1,
        ),
        run=RunConfig(snapshots_before_end=(1,)),
    )


def _smoke_long() -> Config:
    # smoke's longer twin: CI runs the pages that set the book and long runs side by side
    smoke = _smoke()
    return replace(
        smoke,
        preset="smoke-long",
        scale_note="SMOKE RUN (smoke's longer twin), for CI only; numbers mean nothing",
        compare_with="smoke",
        dqn=replace(smoke.dqn, episodes=6, seeds=(2, 3)),
        gap=replace(smoke.gap, long_source="smoke/pretrain"),
        # as the long preset would for a variant that qualified: double_dqn flies the
        # protocol here only so that CI runs the stage (no rule chose it)
        sensitivity=replace(smoke.sensitivity, seeds=(2,), protocol_variants=("double_dqn",)),
    )


PRESETS: dict[str, typing.Callable[[], Config]] = {
    "smoke": _smoke,
    "smoke-long": _smoke_long,
    "book": _book,
    "long": _long,
    "paper": _paper,
}


def validate(cfg: Config) -> Config:
    """Check every leaf's range (:func:`lander.fields.check_ranges`) and the rules between
    fields (:func:`lander.config_rules.check_rules`); return ``cfg`` unchanged."""
    check_ranges(cfg)
    check_rules(cfg, tuple(PRESETS))
    return cfg


# --------------------------------- Presets and overrides ---------------------------------


def preset_names() -> list[str]:
    """The valid preset names."""
    return sorted(PRESETS)


def valid_keys() -> list[str]:
    """Every dotted key that an override may name."""
    return leaf_keys(PRESETS["paper"]())


def apply_overrides(cfg: Config, overrides: dict[str, Any] | list[str] | None) -> Config:
    """``cfg`` with dotted overrides (``{"dqn.episodes": 200}`` or ``["dqn.episodes=200"]``)
    applied, each parsed and range-checked (:mod:`lander.fields`), then :func:`validate`d."""
    return validate(set_leaves(cfg, overrides or {}, valid_keys()))


def load_config(preset: str, overrides: dict[str, Any] | list[str] | None = None) -> Config:
    """Resolve a named preset plus dotted overrides into a validated :class:`Config`."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; valid presets: {preset_names()}")
    return apply_overrides(PRESETS[preset](), overrides)
