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
            "vector target from the target network (the 2019 cartpole agent's)",
            "A silent choice (the name is historical): the 2019 cartpole agent "
            "(strath-ace/smart-ml ELM-RL/qnet_agent.py) forms the target as the target "
            "network's 147 Q(s) with the taken action's entry replaced by eq 1 (the paper "
            "writes t_j in bold) and sums the squared errors over the actions, so the other "
            "146 entries pull the online network toward the target network. The authors' "
            "lander-era QLearn does not: its vector's other entries are the online network's "
            "own (ours).",
            "open",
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
            "The authors' lander-era QLearn uses TF1's tf.train.RMSPropOptimizer: decay 0.9, "
            "epsilon 1e-10 inside the square root, mean square initialised to 1 (ours is "
            "TF2/Keras's: 1e-7 outside it, initialised to 0).",
            "evidenced",
        ),
        Variant(
            "authors_init",
            {"dqn.init": "uniform_0_0.1"},
            "authors' initial weights U[0, 0.1]",
            "The authors' lander-era QLearn draws every weight uniform in [0, 0.1] and the "
            "biases zero; ours is Keras's Glorot-uniform. All-positive weights start every "
            "Q-value with the same sign and a common offset.",
            "evidenced",
        ),
        Variant(
            "timeout_terminal",
            {"dqn.timeout_terminal": True},
            "time-limit end stored as terminal",
            "The authors' lander-era QLearn stores every end of an episode as terminal (no "
            "bootstrap), their lander's 120 s time limit included; ours bootstraps through "
            "the truncation, as Gymnasium separates the two. A hovering lander cut off at the "
            "limit then looks worse than a crash.",
            "evidenced",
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
            "per-sample steps (the 2019 cartpole agent's), by a stand-in",
            "A silent choice (the name is historical): the 2019 cartpole agent took one "
            "optimiser step per sampled experience until c449fca (2019-09-02); the "
            "authors' lander-era QLearn takes one per minibatch, as ours, and the cartpole "
            "agent's per-sample loop used plain gradient descent (RMSProp came in 4f6eb01, "
            "2019-12-04), so no version of their code ran per-sample RMSProp. At 200 steps "
            "per environment step, in that loop RMSProp divides each sample's gradient by "
            "the running mean of the per-sample squares, so the stand-in takes one step of "
            "lr x (the sum of the 200 per-sample gradients) / (their RMS), at the paper's "
            "lr = 1e-5 (lander.learn.per_sample; chapter 10 measures it against the loop). "
            "A first stand-in, one step of 200 x lr on the minibatch mean, moves the weights "
            "many times as far as the loop (the same table) and was replaced before it "
            "finished.",
            "open",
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
            "the 2019 cartpole agent's choices together",
            "A silent combination (the name is historical): the 2019 cartpole agent's vector "
            "target and per-sample steps, with TF1's RMSProp, U[0, 0.1] weights and every end "
            "terminal. Two of its five choices are not the authors' lander-era QLearn's, "
            "which clips and sums instead (measured by qlearn_defaults): together they may "
            "act differently from each alone, the vector target's pull toward the target "
            "network answered by 200 steps' worth of learning per environment step.",
            "open",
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


#: The authors' public code the ledger's evidence is read in (strath-ace/smart-ml): the
#: lander-era DQN with a demonstration memory, ``QLearn/`` (2020, the paper's), the
#: lander runs that call it, and, for the rows first read in it, the 2019 cartpole agent.
SOURCES: dict[str, dict[str, str]] = {
    "QLearn": {
        "files": "QLearn/q_agents.py, QLearn/networks.py",
        "commit": "aaab33893b685563261aacc00a940edc564ad46b",
        "date": "2020-04-10",
        "what": "the authors' lander-era DQN (agent, networks; the same lines as at 2d1540f, "
        "2020-03-25, whose script launches the lander runs)",
    },
    "lander runs": {
        "files": "Gaudet-Lander/run_qlearn_test.py, Gaudet-Lander/env_gaudet_lander.py, "
        "Gaudet-Lander/env_lib/env_mdr.py",
        "commit": "388437c22417dc71a3132ebbaacf1f23a528da90",
        "date": "2020-04-15",
        "what": "the QLearn runs on their lander environment (16 actions, a PPO policy's "
        "demonstrations): the arguments the runs pass",
    },
    "lander notebook": {
        "files": "Gaudet-Lander/run_qnet_nb.ipynb",
        "commit": "7e0aab4e75a1e41746010a0456b13ce76a208193",
        "date": "2020-03-21",
        "what": "the notebook that records the lander runs' demonstrations",
    },
    "cartpole agent": {
        "files": "ELM-RL/qnet_agent.py",
        "commit": "731cbe9f245c858df8da62d2afb7141aca837a3c",
        "date": "2019-08-30",
        "what": "the 2019 cartpole-era agent (one hidden layer; one step per sample until "
        "c449fca, 2019-09-02); not the paper's code",
    },
}


def source(name: str, lines: str) -> str:
    """'file@commit L..' of one of :data:`SOURCES`, for a ledger row's evidence."""
    src = SOURCES[name]
    return f"{name} ({src['commit'][:7]}, {src['date']}): {lines}"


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
    """What points to each alternative: the authors' code (:data:`SOURCES`), the paper,
    its ref [11], TensorFlow's defaults, Gaudet et al.'s environment."""
    sources: tuple[str, ...] = ()
    """The files, commits and lines the evidence rests on (:func:`source`); empty where it
    rests on the paper alone."""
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
        "The paper names no limit; Gaudet et al.'s 3-DOF environment limits episodes, and "
        "the authors' lander runs end every episode at tf_limit = 120 s.",
        (source("lander runs", "env_gaudet_lander.py L36; env_mdr.py L58-78"),),
    ),
    Choice(
        "episode end: time limit stored as terminal",
        ("dqn.timeout_terminal",),
        "lander.learn.dqn.train_seed",
        "truncation bootstraps (not terminal)",
        "every end terminal (no bootstrap)",
        "QLearn stores the environment's done, the 120 s limit included, and bootstraps no "
        "done transition; Gymnasium separates termination from truncation.",
        (
            source("QLearn", "q_agents.py L85-87, L98-99"),
            source("lander runs", "env_mdr.py L58-78"),
        ),
        ("timeout_terminal", "qlearn_defaults", "authors_code"),
    ),
    Choice(
        "episode end: dry mass and flying away",
        ("env.dry_mass", "env.climb_margin"),
        "lander.sim.env.MarsLanderEnv.step",
        "terminate at 1000 kg, or 500 m beyond the closest range so far",
        "no such ends (the time limit alone)",
        "The paper names touchdown only; the authors' lander runs also end an episode that "
        "flies away (range minus its minimum beyond a limit). Both ends are rarely reached.",
        (source("lander runs", "env_mdr.py L58-78"),),
    ),
    Choice(
        "TD target",
        ("dqn.td_target",),
        "lander.learn.dqn.dqn_update",
        "the taken action's eq 1 target; no error on the other 146 actions",
        "a 147-vector target from the target network's Q(s), the taken entry replaced by eq 1 "
        "(the other 146 pull the online network toward the target network)",
        "QLearn's target vector is the online network's own Q(s) with the taken entry "
        "replaced by eq 1: the other entries have zero error, so it is ours. The vector "
        "from the target network is the 2019 cartpole agent's (its measurement, "
        "authors_target, is of a silent choice, not of the paper's code).",
        (
            source("QLearn", "q_agents.py L104-107"),
            source("cartpole agent", "qnet_agent.py L114-119"),
        ),
        ("authors_target", "authors_code"),
    ),
    Choice(
        "one optimiser step per minibatch or per sample",
        ("dqn.per_sample",),
        "lander.learn.dqn.dqn_update, lander.learn.per_sample",
        "one step on the minibatch of k + k_demo = 200",
        "one step per sampled experience (200 steps per environment step)",
        "QLearn takes one step per environment step on the whole minibatch, as ours. The "
        "2019 cartpole agent stepped once per sample until c449fca (2019-09-02); its "
        "measurement (per_sample_standin, a stand-in of that loop) is of a silent choice.",
        (
            source("QLearn", "q_agents.py L89-108; networks.py L176-178"),
            source("cartpole agent", "qnet_agent.py L110-122"),
        ),
        ("per_sample_standin", "authors_code"),
    ),
    Choice(
        "loss reduction over the minibatch",
        ("dqn.loss_reduction",),
        "lander.learn.qnet.squared_td_loss_backward",
        "the mean over the 200 samples (eq 2's 1/N)",
        "the sum: 200 times the mean's gradient; it meets the clip below at 200 times the "
        "size, and RMSProp's epsilon at 1/200 of its relative weight",
        "QLearn sums the squared errors over the minibatch and the actions (tf.reduce_sum); "
        "the paper's eq 2 is a mean.",
        (source("QLearn", "networks.py L142"),),
        ("authors_clip", "qlearn_defaults"),
    ),
    Choice(
        "gradient clipping",
        ("dqn.clip_norm",),
        "lander.learn.dqn.clip_gradients",
        "none",
        "each variable's gradient clipped to norm 1.0 before the optimiser step",
        "QLearn's MLPQNet defaults clip_norm = 1.0 and passes each variable's gradient "
        "through tf.clip_by_norm (not the global norm); the lander runs keep the default. "
        "The paper does not mention clipping.",
        (
            source("QLearn", "networks.py L94, L144-147"),
            source("lander runs", "run_qlearn_test.py L13-21"),
        ),
        ("authors_clip", "qlearn_defaults"),
    ),
    Choice(
        "RMSProp constants",
        ("dqn.optimizer", "dqn.rmsprop_alpha", "dqn.rmsprop_eps"),
        "lander.learn.dqn.make_learner, lander.learn.tf1_rmsprop",
        "TF2/Keras RMSprop: decay 0.9, eps 1e-7 outside the root, mean square from 0",
        "TF1 RMSPropOptimizer: eps 1e-10 inside the root, mean square from 1",
        "QLearn builds tf.train.RMSPropOptimizer(alpha), every other constant TF1's default; "
        "Table 2 gives the learning rate only.",
        (source("QLearn", "networks.py L143"),),
        ("tf1_rmsprop", "qlearn_defaults", "authors_code"),
    ),
    Choice(
        "initial weights",
        ("dqn.init",),
        "lander.learn.qnet.QNetwork.reset_parameters",
        "Glorot-uniform weights, zero biases (Keras's default)",
        "every weight uniform in [0, 0.1], zero biases",
        "QLearn draws every weight tf.random_uniform(0, 0.1) and the biases zero.",
        (source("QLearn", "networks.py L107-110"),),
        ("authors_init", "qlearn_defaults", "authors_code"),
    ),
    Choice(
        "the head's bias",
        (),
        "lander.learn.qnet.QNetwork (head without bias)",
        "no bias in the output layer (so Q = h beta, the EQLM form of eq 3)",
        "a biased output layer",
        "Eq 3 writes Q = H beta with no bias term; QLearn's output layer has none either "
        "(the 2019 cartpole agent's hidden biases aside).",
        (source("QLearn", "networks.py L119"),),
    ),
    Choice(
        "target network: start and sync",
        ("dqn.target_sync",),
        "lander.learn.dqn.make_learner, sync_target",
        "a copy of the online network at the start; copied every 65 updates",
        "an independent initialisation; another count",
        "QLearn copies the online network at construction (since 0ba8382, 2020-03-11) and "
        "every update_steps network updates, default 50 (the lander runs keep it); Table 2's "
        "n_T = 65 is ours. The 2019 cartpole agent initialised its target network on its own.",
        (source("QLearn", "q_agents.py L34, L44, L110-113"),),
    ),
    Choice(
        "max in eq 1",
        ("dqn.double_q",),
        "lander.learn.dqn.dqn_update",
        "the target network's max (the paper's eq 1)",
        "double-DQN: the online network's argmax, the target network's value",
        "QLearn takes the target network's plain max, as eq 1. Double-DQN is beyond the "
        "paper: a remedy for over-estimation (van Hasselt et al. 2016), aimed at the free fall.",
        (source("QLearn", "q_agents.py L105-107"),),
        ("double_dqn",),
    ),
    Choice(
        "what the loss asks of the demonstrations",
        ("dqn.margin_loss", "dqn.margin"),
        "lander.learn.dqn.dqn_update",
        "eq 2 alone: a demonstration is a transition like any other of the minibatch",
        "DQfD's large-margin term: the demonstrated action's Q a margin above every other",
        "QLearn has no such term, nor the paper's eq 2: a remedy from Hester et al. 2018, "
        "whose demonstrations enter the minibatch as here, aimed at the free fall.",
        (source("QLearn", "networks.py L142"),),
        ("dqfd_margin",),
    ),
    Choice(
        "replay capacity and first update",
        ("dqn.buffer_size", "dqn.learning_starts"),
        "lander.learn.replay.ReplayBuffer, lander.learn.dqn.train_seed",
        "100,000 transitions, FIFO; updates from step 200",
        "an unbounded memory (QLearn's default); 500,000 (the authors' lander runs); updates "
        "once k = 100 transitions are held",
        "The paper gives the minibatch sizes only. QLearn's memory is unbounded by default "
        "and drops the oldest past a cap, which the lander runs set to 500,000; it updates "
        "once the memory holds k transitions.",
        (
            source("QLearn", "q_agents.py L15-30, L89"),
            source("lander runs", "run_qlearn_test.py L13-21"),
        ),
        ("replay_500k",),
    ),
    Choice(
        "sampling with or without replacement",
        ("dqn.sample_replacement",),
        "lander.learn.replay.draw_indices",
        "with replacement, from each memory",
        "k and k_demo distinct samples",
        "QLearn draws both with Python's random.sample, without replacement.",
        (source("QLearn", "q_agents.py L9, L27-30"),),
        ("qlearn_defaults",),
    ),
    Choice(
        "how demonstrations enter the memory",
        ("dqn.batch_demo",),
        "lander.learn.dqn.dqn_update",
        "a separate memory, k_demo = 100 of every minibatch, never evicted",
        "demonstrations in the agent's memory, evicted with it",
        "Table 2's k and k_demo imply two memories; QLearn keeps a separate demonstration "
        "memory, samples n_demo from it beside k from the agent's (100 + 100 in the lander "
        "runs) and never writes to it, as ours.",
        (
            source("QLearn", "q_agents.py L21-28"),
            source("lander runs", "run_qlearn_test.py L13-21"),
        ),
    ),
    Choice(
        "how many demonstrations, from which initial states",
        ("demos.n_demos", "demos.region_demos", "demos.region_v_i"),
        "lander.demos.tracking.demo_initial_states",
        "100 initial states uniform over Table 1",
        "more demonstrations; demonstrations added where the free falls start",
        "The paper says only 'from various initial conditions'. The authors' lander runs "
        "(another environment) recorded 20 episodes of a PPO policy from the environment's "
        "own resets, no chosen initial states.",
        (source("lander notebook", "cells 3, 5, 8 (heuristic_memory_demo, 20 episodes)"),),
        ("failure_region_demos",),
    ),
    Choice(
        "the demonstrations' objective",
        ("demos.objective",),
        "lander.demos.ocp",
        "a shaped cost, the continuous analogue of eq 18",
        "minimum fuel; minimum time",
        "The paper names no objective; its ref [11] solves for optimal trajectories. "
        "QLearn's lander runs imitate a PPO policy, not an optimal-control solver.",
        (),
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
        (),
        ("open_loop_demos",),
    ),
    Choice(
        "exploration schedule",
        ("dqn.epsilon_ratio", "dqn.epsilon_end"),
        "lander.learn.dqn.epsilon_at",
        "linear from 0.6 to 0 over 40 % of the episodes (the paper's 4,000 of 10,000)",
        "decay per step; a floor above 0",
        "Table 2 gives epsilon_0 and n_epsilon; QLearn decays epsilon linearly per episode "
        "to its final value (0 by default).",
        (source("QLearn", "q_agents.py L75-80"),),
    ),
    Choice(
        "seeds and selection",
        ("dqn.seeds",),
        "lander.config presets",
        "4 seeds per length; the select stage ranks them",
        "32 seeds, the best by its learning curve",
        "The paper pretrains 32 agents and keeps the best (section 3); chapter 10 measures "
        "what the best of 32 would give. The authors' lander runs launch 8 in parallel.",
        (source("lander runs", "run_qlearn_test.py L13-21"),),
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
                "source (file, commit, lines)": "; ".join(c.sources) if c.sources else "the paper",
                "measured by": ", ".join(c.variants) if c.variants else "-",
            }
        )
    return rows
