"""What the paper leaves open: the variants the sensitivity stage trains (chapter 10).

Each variant is a named set of config overrides of the pretraining (``dqn.*`` and
``demos.*`` keys only: a variant changes what the agent learns, never how it is scored),
with the evidence that made it worth measuring. The ledger of every silent choice, which
names these variants where one was measured, is :data:`LEDGER` below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lander.config import Config, ConfigError, apply_overrides


@dataclass(frozen=True)
class Variant:
    """One pretraining variant: its overrides and why it is measured."""

    name: str
    overrides: dict[str, Any]
    title: str
    """A few words for tables and legends."""
    rationale: str
    """Why it is measured: the evidence that the authors may have chosen it, or the failure
    it is aimed at."""
    kind: str
    """'evidenced' (the authors' public material points to it), 'open' (a silent choice
    measured for its own sake) or 'remedy' (beyond the paper, aimed at the free fall)."""


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant(
            "authors_target",
            {"dqn.td_target": "vector"},
            "authors' vector target and summed loss",
            "strath-ace/smart-ml ELM-RL/qnet_agent.py forms the target as the target "
            "network's 147 Q(s) with the taken action's entry replaced by eq 1 (the paper "
            "writes t_j in bold) and sums the squared errors over the actions. The other 146 "
            "entries pull the online network toward the target network.",
            "evidenced",
        ),
        Variant(
            "double_dqn",
            {"dqn.double_q": True},
            "double-DQN targets (remedy)",
            "Beyond the paper: eq 1's max over the target network's own estimates is biased "
            "upward (van Hasselt et al. 2016); a free fall is a long flight whose return is "
            "judged from over-estimated values of states the agent rarely visits. Double-DQN "
            "decouples the argmax (online network) from its value (target network).",
            "remedy",
        ),
        Variant(
            "dqfd_margin",
            {"dqn.margin_loss": 1.0, "dqn.margin": 0.8},
            "DQfD's large-margin loss (remedy)",
            "Beyond the paper, the second remedy: the objective test finds the free fall a "
            "failure of the learnt Q-function in a region the demonstrations cover (chapter "
            "9: every demonstration that starts there lands), and double-DQN targets leave "
            "its over-estimation where it was. DQfD's large-margin loss (Hester et al. 2018, "
            "weight 1 and margin 0.8 as there) asks, on every demonstration of the minibatch, "
            "that the demonstrated action's Q lie a margin above every other action's: it "
            "pushes down exactly the over-valued actions of demonstrated states.",
            "remedy",
        ),
        Variant(
            "tf1_rmsprop",
            {"dqn.optimizer": "tf1_rmsprop", "dqn.rmsprop_eps": 1e-10},
            "TF1's RMSProp",
            "The authors' public code uses TF1's tf.train.RMSPropOptimizer: decay 0.9, "
            "epsilon 1e-10 inside the square root, mean square initialised to 1 (ours is "
            "TF2/Keras's: 1e-7 outside it, initialised to 0).",
            "evidenced",
        ),
        Variant(
            "authors_init",
            {"dqn.init": "uniform_0_0.1"},
            "authors' initial weights U[0, 0.1]",
            "The authors' public code draws every weight uniform in [0, 0.1] and the biases "
            "zero; ours is Keras's Glorot-uniform. All-positive weights start every Q-value "
            "with the same sign and a common offset.",
            "open",
        ),
        Variant(
            "timeout_terminal",
            {"dqn.timeout_terminal": True},
            "time-limit end stored as terminal",
            "The authors' public code stores every end of an episode as terminal (no "
            "bootstrap), the 600-step time limit included; ours bootstraps through the "
            "truncation, as Gymnasium separates the two. A hovering lander cut off at the "
            "limit then looks worse than a crash.",
            "open",
        ),
        Variant(
            "open_loop_demos",
            {"demos.tracking": "open_loop"},
            "open-loop demonstrations",
            "The abstract of the paper's ref [11] says its demonstrations 'provide open-loop "
            "control for optimal trajectories'. Ours fly each plan with a closed-loop PD "
            "tracker; open loop, the plan's own thrust is rounded to the 147 actions with no "
            "feedback and only the plans that still land are kept (a new demonstration set, "
            "solved and flown by the variant's own demos stage).",
            "evidenced",
        ),
        Variant(
            "per_sample_standin",
            {"dqn.per_sample": True},
            "per-sample steps, by the mean-field stand-in",
            "The authors' public code takes one optimiser step per sampled experience, 200 "
            "per environment step; in that loop RMSProp divides each sample's gradient by "
            "the running mean of the per-sample squares, so the stand-in takes one step of "
            "lr x (the sum of the 200 per-sample gradients) / (their RMS), at the paper's "
            "lr = 1e-5 (lander.learn.per_sample; chapter 10 measures it against the loop). "
            "A first stand-in, one step of 200 x lr on the minibatch mean, moves the weights "
            "many times as far as the loop (the same table) and was replaced before it "
            "finished.",
            "evidenced",
        ),
        Variant(
            "authors_code",
            {
                "dqn.td_target": "vector",
                "dqn.per_sample": True,
                "dqn.optimizer": "tf1_rmsprop",
                "dqn.rmsprop_eps": 1e-10,
                "dqn.init": "uniform_0_0.1",
                "dqn.timeout_terminal": True,
            },
            "the authors' public code's choices together",
            "Each of the authors' choices alone is one variant; together (their vector target "
            "and summed loss, per-sample steps by the stand-in, TF1's RMSProp, U[0, 0.1] "
            "weights, every end terminal) they may act differently from each alone: the "
            "vector target's pull toward the target network is answered by 200 steps' "
            "worth of learning per environment step.",
            "evidenced",
        ),
        Variant(
            "min_fuel_demos",
            {"demos.objective": "min_fuel"},
            "minimum-fuel demonstrations",
            "The paper names no objective for its optimal-control demonstrations; minimum "
            "fuel is the classic powered-descent optimum (ours is a shaped analogue of eq "
            "18). The demonstrations' fuel sets the bulk's fuel the agent imitates.",
            "open",
        ),
        Variant(
            "authors_clip",
            {"dqn.loss_reduction": "sum", "dqn.clip_norm": 1.0},
            "QLearn's gradient clip and summed loss",
            "strath-ace/smart-ml QLearn/networks.py (the authors' lander-era DQN, 2020): "
            "MLPQNet's loss is tf.reduce_sum over the minibatch and the actions, and "
            "clip_norm=1.0 passes every variable's gradient through tf.clip_by_norm before "
            "the RMSProp step. With 200 summed samples the clip is active at nearly every "
            "step, so it bounds how far one update can move the over-estimated first-state "
            "value that the objective test finds at the free fall's start.",
            "evidenced",
        ),
        Variant(
            "qlearn_defaults",
            {
                "dqn.loss_reduction": "sum",
                "dqn.clip_norm": 1.0,
                "dqn.optimizer": "tf1_rmsprop",
                "dqn.rmsprop_eps": 1e-10,
                "dqn.init": "uniform_0_0.1",
                "dqn.sample_replacement": False,
                "dqn.timeout_terminal": True,
            },
            "the authors' lander-era QLearn defaults together",
            "strath-ace/smart-ml QLearn/ (q_agents.py, networks.py, 2020) together: summed "
            "loss with per-variable clipping at 1.0, TF1's RMSProp (epsilon 1e-10), weights "
            "U[0, 0.1] and zero biases with a bias-free output layer, the target network "
            "copied at the start (as ours), minibatches drawn without replacement, every "
            "gym done stored as terminal; the TD target is the taken action's (as ours: "
            "their vector's other entries are the online network's own, with zero error).",
            "evidenced",
        ),
        Variant(
            "failure_region_demos",
            {"demos.region_demos": 100},
            "100 more demonstrations where free falls start (remedy)",
            "The paper says only that its demonstrations start 'from various initial "
            "conditions'. Ours are 100 draws over Table 1; the free falls start mostly at "
            "i-velocities in [-75, -60) m/s (chapter 10's failure region). A silent choice "
            "and a candidate remedy: 100 more demonstrations from Table 1 with the "
            "i-velocity drawn in that range (200 in all), so that the demonstration half of "
            "every minibatch holds about three times as many samples from there.",
            "remedy",
        ),
        Variant(
            "replay_500k",
            {"dqn.buffer_size": 500_000},
            "replay capacity 500,000",
            "The paper gives no replay capacity; ours holds 100,000 transitions, about 10 % "
            "of a 2,500-episode run's, so the early exploratory flights (the free falls "
            "among them) leave the memory within a few hundred episodes. The authors' "
            "lander-era QLearn runs (strath-ace/smart-ml Gaudet-Lander/run_qlearn_test.py, "
            "2d1540f) pass memory_size=500000; QLearn's own default is unbounded.",
            "evidenced",
        ),
    )
}


def check_variants(cfg: Config) -> Config:
    """``cfg``, or a :class:`ConfigError` naming every unknown name of
    ``sensitivity.variants`` (and the valid ones) or a seed of ``sensitivity.seeds`` that
    is not one of ``dqn.seeds`` (the sensitivity stage and ``lander status`` check before
    they plan anything)."""
    unknown = [v for v in cfg.sensitivity.variants if v not in VARIANTS]
    if unknown:
        raise ConfigError(f"unknown sensitivity variants {unknown}; valid: {sorted(VARIANTS)}")
    if not set(cfg.sensitivity.seeds) <= set(cfg.dqn.seeds):
        raise ConfigError(
            f"sensitivity.seeds {list(cfg.sensitivity.seeds)} must be seeds of dqn.seeds "
            f"{list(cfg.dqn.seeds)} (each variant seed is paired with the preset's own)"
        )
    return cfg


def variant(name: str) -> Variant:
    """The variant named ``name``, or a :class:`ConfigError` naming the valid ones."""
    if name not in VARIANTS:
        raise ConfigError(f"unknown sensitivity variant {name!r}; valid: {sorted(VARIANTS)}")
    return VARIANTS[name]


def variant_config(cfg: Config, name: str) -> Config:
    """``cfg`` with variant ``name``'s overrides applied (validated)."""
    v = variant(name)
    bad = [k for k in v.overrides if k.split(".")[0] not in ("dqn", "demos")]
    if bad:
        raise ConfigError(f"variant {name!r} overrides {bad}: only dqn.* and demos.* may change")
    return apply_overrides(cfg, v.overrides)


# ---------------------------------------------------------------------------------------
# The ledger of silent choices
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Choice:
    """One place the paper is silent that can change what the agent learns."""

    topic: str
    keys: tuple[str, ...]
    """The config keys that hold our choice (empty: fixed in the code, ``where`` says)."""
    where: str
    """Where the choice is implemented."""
    ours: str
    """Our choice in words (the config values are read beside it by :func:`ledger_rows`)."""
    alternatives: str
    evidence: str
    """What points to each alternative: the authors' public code, the paper's ref [11],
    TensorFlow's defaults, Gaudet et al.'s environment."""
    variants: tuple[str, ...] = ()
    """The sensitivity variants that measure it (keys of :data:`VARIANTS`)."""


#: Every silent choice of the pretraining, in the order of the training loop. The book's
#: ledger table is :func:`ledger_rows` of this list.
LEDGER: tuple[Choice, ...] = (
    Choice(
        "episode end: time limit",
        ("env.max_steps",),
        "lander.sim.env (gymnasium TimeLimit at registration)",
        "600 steps (120 s), a truncation",
        "no limit; another limit",
        "Gaudet et al.'s 3-DOF environment limits episodes; the paper names no limit.",
    ),
    Choice(
        "episode end: time limit stored as terminal",
        ("dqn.timeout_terminal",),
        "lander.learn.dqn.train_seed",
        "truncation bootstraps (not terminal)",
        "every end terminal (no bootstrap)",
        "The authors' public code (strath-ace/smart-ml ELM-RL/qnet_agent.py) stores every "
        "done as terminal; Gymnasium separates termination from truncation.",
        ("timeout_terminal", "authors_code", "qlearn_defaults"),
    ),
    Choice(
        "episode end: dry mass and flying away",
        ("env.dry_mass", "env.climb_margin"),
        "lander.sim.env.MarsLanderEnv.step",
        "terminate at 1000 kg, or 500 m beyond the closest range so far",
        "no such ends (the time limit alone)",
        "The paper names touchdown only; both ends are ours and rarely reached.",
    ),
    Choice(
        "TD target and loss",
        ("dqn.td_target",),
        "lander.learn.dqn.dqn_update",
        "taken action's TD error, squared, minibatch mean",
        "147-vector target: the target network's Q(s) with the taken entry replaced by eq 1, "
        "summed over actions",
        "The authors' public code builds the vector target and sums over actions; the paper "
        "writes the target t_j in bold (a vector).",
        ("authors_target", "authors_code"),
    ),
    Choice(
        "one optimiser step per minibatch or per sample",
        ("dqn.per_sample",),
        "lander.learn.dqn.dqn_update, lander.learn.per_sample",
        "one step on the minibatch of k + k_demo = 200",
        "one step per sampled experience (200 steps per environment step)",
        "The authors' public code loops over the minibatch, one step per sample; at 200 "
        "steps per environment step a 2,500-episode seed would take days on our cores, so "
        "a stand-in is measured: the loop's RMSProp steps summed at the minibatch's "
        "weights, each sample's mean square replaced by their mean.",
        ("per_sample_standin", "authors_code"),
    ),
    Choice(
        "RMSProp constants",
        ("dqn.optimizer", "dqn.rmsprop_alpha", "dqn.rmsprop_eps"),
        "lander.learn.dqn.make_learner, lander.learn.tf1_rmsprop",
        "TF2/Keras RMSprop: decay 0.9, eps 1e-7 outside the root, mean square from 0",
        "TF1 RMSPropOptimizer: eps 1e-10 inside the root, mean square from 1",
        "The authors' public code uses TF1's tf.train.RMSPropOptimizer with its defaults; "
        "Table 2 gives the learning rate only.",
        ("tf1_rmsprop", "authors_code", "qlearn_defaults"),
    ),
    Choice(
        "initial weights",
        ("dqn.init",),
        "lander.learn.qnet.QNetwork.reset_parameters",
        "Glorot-uniform weights, zero biases (Keras's default)",
        "every weight uniform in [0, 0.1]",
        "The authors' public code draws tf.random_uniform(0, 0.1) weights and zero biases.",
        ("authors_init", "authors_code", "qlearn_defaults"),
    ),
    Choice(
        "target network: start and sync",
        ("dqn.target_sync",),
        "lander.learn.dqn.make_learner, sync_target",
        "a copy of the online network at the start; copied every 65 updates",
        "an independent initialisation; sync counted in environment steps",
        "The authors' public code initialises the target network on its own and syncs every "
        "update_steps environment steps; Table 2's n_T = 65 does not say which count.",
    ),
    Choice(
        "max in eq 1",
        ("dqn.double_q",),
        "lander.learn.dqn.dqn_update",
        "the target network's max (the paper's eq 1)",
        "double-DQN: the online network's argmax, the target network's value",
        "Beyond the paper: a remedy for over-estimation (van Hasselt et al. 2016), aimed at "
        "the free fall.",
        ("double_dqn",),
    ),
    Choice(
        "what the loss asks of the demonstrations",
        ("dqn.margin_loss", "dqn.margin"),
        "lander.learn.dqn.dqn_update",
        "eq 2 alone: a demonstration is a transition like any other of the minibatch",
        "DQfD's large-margin term: the demonstrated action's Q a margin above every other",
        "Beyond the paper (its eq 2 has no such term): a remedy from Hester et al. 2018, whose "
        "demonstrations enter the minibatch as here, aimed at the free fall in the "
        "demonstrated region.",
        ("dqfd_margin",),
    ),
    Choice(
        "replay memory and first update",
        ("dqn.buffer_size", "dqn.learning_starts"),
        "lander.learn.replay.ReplayBuffer, lander.learn.dqn.train_seed",
        "100,000 transitions, FIFO; updates from step 200",
        "a memory of every transition; a longer warm-up",
        "The paper gives the minibatch sizes only; 100,000 holds about 300 episodes.",
        ("replay_500k",),
    ),
    Choice(
        "gradient clipping",
        ("dqn.clip_norm",),
        "lander.learn.dqn.clip_gradients",
        "none",
        "each variable's gradient clipped to norm 1.0 before the optimiser step",
        "The authors' lander-era QLearn clips every variable's gradient with "
        "tf.clip_by_norm at clip_norm = 1.0; the paper does not mention clipping.",
        ("authors_clip", "qlearn_defaults"),
    ),
    Choice(
        "loss reduction over the minibatch",
        ("dqn.loss_reduction",),
        "lander.learn.qnet.squared_td_loss_backward",
        "the mean over the 200 samples (eq 2's 1/N)",
        "the sum (200 times the mean's gradient: it meets the clip, and RMSProp's epsilon "
        "at a 200-times smaller relative size)",
        "The authors' lander-era QLearn sums with tf.reduce_sum over samples and actions.",
        ("authors_clip", "qlearn_defaults"),
    ),
    Choice(
        "sampling with or without replacement",
        ("dqn.sample_replacement",),
        "lander.learn.replay.draw_indices",
        "with replacement, from each memory",
        "200 distinct samples (random.sample)",
        "The authors' lander-era QLearn draws with Python's random.sample (without replacement).",
        ("qlearn_defaults",),
    ),
    Choice(
        "how many demonstrations, from which initial states",
        ("demos.n_demos", "demos.region_demos", "demos.region_v_i"),
        "lander.demos.tracking.demo_initial_states",
        "100 initial states uniform over Table 1",
        "more demonstrations; demonstrations where the free falls start",
        "The paper says only 'from various initial conditions'.",
        ("failure_region_demos",),
    ),
    Choice(
        "how demonstrations enter the memory",
        ("dqn.batch_demo",),
        "lander.learn.dqn.dqn_update",
        "a separate memory, k_demo = 100 of every minibatch, never evicted",
        "demonstrations in the agent's memory, evicted with it (DQfD keeps them)",
        "Table 2's k and k_demo imply two memories; the paper does not say the demonstration "
        "memory is permanent.",
    ),
    Choice(
        "the demonstrations' objective",
        ("demos.objective",),
        "lander.demos.ocp",
        "a shaped cost, the continuous analogue of eq 18",
        "minimum fuel; minimum time",
        "The paper names no objective; its ref [11] solves for optimal trajectories.",
        ("min_fuel_demos",),
    ),
    Choice(
        "open- or closed-loop demonstrations",
        ("demos.tracking", "demos.track_kp", "demos.track_kd"),
        "lander.demos.tracking.plan_tracker",
        "optimal plans flown by a closed-loop PD tracker (in the undisturbed environment)",
        "the plans' own thrust rounded to the actions, open loop",
        "The abstract of ref [11] says its demonstrations 'provide open-loop control for "
        "optimal trajectories'.",
        ("open_loop_demos",),
    ),
    Choice(
        "exploration schedule",
        ("dqn.epsilon_ratio", "dqn.epsilon_end"),
        "lander.learn.dqn.epsilon_at",
        "linear from 0.6 to 0 over 40 % of the episodes (the paper's 4,000 of 10,000)",
        "decay per step; a floor above 0",
        "Table 2 gives epsilon_0 and n_epsilon; the authors' public code decays linearly.",
    ),
    Choice(
        "the head's bias",
        (),
        "lander.learn.qnet.QNetwork (head without bias)",
        "no bias in the output layer (so Q = h beta, the EQLM form of eq 3)",
        "a biased output layer",
        "Eq 3 writes Q = H beta with no bias term; the authors' public code gives its layers "
        "biases (initialised to zero).",
    ),
    Choice(
        "seeds and selection",
        ("dqn.seeds",),
        "lander.config presets",
        "4 seeds per length; the select stage ranks them",
        "32 seeds, the best by its learning curve",
        "The paper pretrains 32 agents and keeps the best (section 3); chapter 10 measures "
        "what the best of 32 would give.",
    ),
)


def ledger_rows(cfg: Config) -> list[dict[str, str]]:
    """The ledger as table rows, with each choice's config values read from ``cfg`` (so the
    table says what the preset ran)."""
    flat = cfg.to_dict()
    rows = []
    for c in LEDGER:
        values = []
        for key in c.keys:
            section, leaf = key.split(".")
            values.append(f"{key} = {flat[section][leaf]}")
        rows.append(
            {
                "choice": c.topic,
                "ours": c.ours,
                "config": "; ".join(values) if values else f"(code) {c.where}",
                "alternatives": c.alternatives,
                "evidence": c.evidence,
                "measured by": ", ".join(c.variants) if c.variants else "-",
            }
        )
    return rows
