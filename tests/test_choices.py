"""What the paper leaves open: the pretraining variants against independent formulations,
the ledger, the config's guards and the objective test's rule."""

import numpy as np
import pandas as pd
import pytest
import torch

from lander import artifacts
from lander.analysis import objective_stats as ob
from lander.choices import LEDGER, VARIANTS, ledger_rows, variant_config
from lander.config import ConfigError, load_config
from lander.hashing import config_hash
from lander.learn.dqn import (
    double_q_values,
    dqn_update,
    legacy_seed_hash,
    make_learner,
    seed_config_hash,
    sync_target,
    train_seed,
)
from lander.learn.qnet import QNetwork
from lander.learn.replay import ReplayBuffer
from lander.learn.tf1_rmsprop import TF1RMSprop
from lander.pipeline.sensitivity_stage import planned_tasks
from lander.testing import filled_learner, random_transitions

SMALL = {"dqn.hidden": (16, 16, 16)}


def _demos(n=500, seed=0):
    return random_transitions(n, seed)


# ----------------------------------------- TF1 RMSProp -----------------------------------


def test_tf1_rmsprop_follows_tf1s_update_rule():
    """ms <- rho ms + (1 - rho) g^2 from ms = 1; p <- p - lr g / sqrt(ms + eps), in numpy."""
    g = np.random.default_rng(0)
    p0 = g.normal(size=(4, 3))
    grads = [g.normal(size=(4, 3)) * 10.0 ** g.integers(-3, 2) for _ in range(6)]
    lr, rho, eps = 1e-2, 0.9, 1e-10
    p = torch.tensor(p0, requires_grad=True)
    opt = TF1RMSprop([p], lr=lr, alpha=rho, eps=eps)
    ms, ref = np.ones_like(p0), p0.copy()
    for gr in grads:
        p.grad = torch.tensor(gr)
        opt.step()
        ms = rho * ms + (1 - rho) * gr**2
        ref = ref - lr * gr / np.sqrt(ms + eps)
    np.testing.assert_allclose(p.detach().numpy(), ref, rtol=1e-12, atol=1e-15)


def test_tf1_rmsprop_differs_from_torchs_where_tf1_does():
    """From ms = 0 (torch) the first step is lr sign(g)-sized; from ms = 1 (TF1) lr g."""
    a = torch.zeros(3, requires_grad=True)
    b = torch.zeros(3, requires_grad=True)
    ta, tb = TF1RMSprop([a], lr=0.1), torch.optim.RMSprop([b], lr=0.1, alpha=0.9, eps=1e-7)
    a.grad = b.grad = torch.tensor([1e-3, 1.0, -2.0])
    ta.step()
    tb.step()
    tf1 = -0.1 * a.grad / torch.sqrt(0.9 + 0.1 * a.grad**2)
    torch.testing.assert_close(a.detach(), tf1)
    assert abs(float(b.detach()[0])) > 100 * abs(
        float(a.detach()[0])
    )  # torch's first step is ~ lr / sqrt(0.1)


def test_tf1_rmsprop_refuses_bad_settings():
    with pytest.raises(ValueError, match="invalid TF1RMSprop"):
        TF1RMSprop([torch.zeros(1, requires_grad=True)], lr=0.0)


# ----------------------------------------- the vector target -----------------------------


def _vector_loss_reference(online, target, obs, action, y):
    """The authors' loss written out per sample: for each j, the target network's 147
    Q(s_j), entry a_j replaced by y_j, squared errors summed over actions; then the mean."""
    total = 0.0
    for j in range(len(action)):
        t = target(obs[j : j + 1]).detach().clone()[0]
        t[action[j]] = y[j]
        total = total + torch.sum((online(obs[j : j + 1])[0] - t) ** 2)
    return total / len(action)


def test_vector_loss_equals_the_per_sample_formulation():
    from lander.learn.dqn import _vector_loss_backward

    cfg = load_config("smoke", {**SMALL, "dqn.td_target": "vector"}).dqn
    learner = make_learner(cfg, 0)
    with torch.no_grad():  # the two networks apart, so the 146 other entries matter
        for p in learner.target.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
    g = torch.Generator().manual_seed(2)
    obs = torch.randn(12, 7, generator=g)
    action = torch.randint(0, 147, (12,), generator=g)
    action[:3] = 4
    y = torch.randn(12, generator=g)
    loss = _vector_loss_backward(learner, obs, action, y)
    got = [p.grad.clone() for p in learner.online.parameters()]
    learner.online.zero_grad()
    ref = _vector_loss_reference(learner.online, learner.target, obs, action, y)
    ref.backward()
    assert float(loss) == pytest.approx(float(ref.detach()), rel=1e-5)
    for a, b in zip(got, (p.grad for p in learner.online.parameters()), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)


def test_vector_loss_at_a_sync_has_the_taken_action_gradient():
    """With the target network a copy of the online one, the 146 other entries have zero
    error: the vector loss's gradient is the paper's (taken action, minibatch mean)."""
    from lander.learn.dqn import _vector_loss_backward
    from lander.learn.qnet import squared_td_loss_backward

    cfg = load_config("smoke", SMALL).dqn
    learner = make_learner(cfg, 3)
    sync_target(learner)
    g = torch.Generator().manual_seed(4)
    obs, action = torch.randn(20, 7, generator=g), torch.randint(0, 147, (20,), generator=g)
    y = torch.randn(20, generator=g)
    _vector_loss_backward(learner, obs, action, y)
    vec = [p.grad.clone() for p in learner.online.parameters()]
    squared_td_loss_backward(learner.online, obs, action, y)
    for a, b in zip(vec, (p.grad for p in learner.online.parameters()), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)


# ----------------------------------------- per-sample steps ------------------------------


def _autograd_per_sample_grads(net, obs, sample_loss):
    """Each row's gradient on its own, through autograd (the authors' loop's gradients)."""
    out = []
    for i in range(len(obs)):
        net.zero_grad()
        sample_loss(net(obs[i : i + 1])[0], i).backward()
        out.append([p.grad.clone() for p in net.parameters()])
    return out


@pytest.mark.parametrize("target", ["taken_action", "vector"])
def test_per_sample_moments_equal_the_sums_of_autograds_per_sample_gradients(target):
    from lander.learn.per_sample import per_sample_moments
    from lander.learn.qnet import body_activations

    gen = torch.Generator().manual_seed(7)
    net = QNetwork((12, 10, 12), generator=gen).double()  # float64: exact sums to compare
    obs = torch.randn(9, 7, generator=gen, dtype=torch.float64)
    y = torch.randn(9, generator=gen, dtype=torch.float64)
    action = torch.randint(0, 147, (9,), generator=gen)
    action[:3] = 4  # repeated actions share a head row
    vec = torch.randn(9, 147, generator=gen, dtype=torch.float64)
    vec[torch.arange(9), action] = y
    with torch.no_grad():
        q = net(obs)
    if target == "vector":
        dq = 2.0 * (q - vec)

        def loss(qrow, i):
            return torch.sum((qrow - vec[i]) ** 2)
    else:
        dq = torch.zeros_like(q)
        dq[torch.arange(9), action] = 2.0 * (q[torch.arange(9), action] - y)

        def loss(qrow, i):
            return (qrow[action[i]] - y[i]) ** 2

    grads = _autograd_per_sample_grads(net, obs, loss)
    moments = per_sample_moments(net, body_activations(net, obs), dq)
    for k, p in enumerate(net.parameters()):
        total, squares = moments[p]
        torch.testing.assert_close(total, sum(g[k] for g in grads), rtol=1e-10, atol=1e-12)
        torch.testing.assert_close(squares, sum(g[k] ** 2 for g in grads), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("tf1", [False, True])
def test_the_mean_field_step_is_the_loops_steps_with_the_mean_square_of_the_samples(tf1):
    """n tiny per-sample steps from a mean square already at m2 are, to first order, the
    stand-in's one step: checked against the loop written out with torch's own RMSprop
    (or TF1RMSprop) at a learning rate small enough that the weights barely move."""
    from lander.learn.per_sample import mean_field_step, per_sample_moments
    from lander.learn.qnet import body_activations

    gen = torch.Generator().manual_seed(8)
    net = QNetwork((6, 6, 6), generator=gen).double()  # float64: steps of 1e-7 resolved
    n, lr, eps = 40, 1e-10, 1e-7
    obs = torch.randn(n, 7, generator=gen, dtype=torch.float64)
    y = torch.randn(n, generator=gen, dtype=torch.float64)
    action = torch.randint(0, 147, (n,), generator=gen)

    def loss(qrow, i):
        return (qrow[action[i]] - y[i]) ** 2

    grads = _autograd_per_sample_grads(net, obs, loss)
    m2 = [sum(g[k] ** 2 for g in grads) / n for k in range(len(grads[0]))]
    # the loop, with its mean square held at m2 (rho = 1 keeps it there)
    loop = QNetwork((6, 6, 6)).double()
    loop.load_state_dict(net.state_dict())
    opt_cls = TF1RMSprop if tf1 else torch.optim.RMSprop
    opt = opt_cls(loop.parameters(), lr=lr, alpha=1.0 - 1e-12 if tf1 else 1.0, eps=eps)
    for p, v in zip(loop.parameters(), m2, strict=True):
        opt.state[p]["ms" if tf1 else "square_avg"] = v.clone()
        if not tf1:
            opt.state[p]["step"] = torch.zeros(())
    for i in range(n):
        opt.zero_grad()
        loss(loop(obs[i : i + 1])[0], i).backward()
        opt.step()
    field = QNetwork((6, 6, 6)).double()
    field.load_state_dict(net.state_dict())
    fopt = opt_cls(field.parameters(), lr=lr, alpha=0.9, eps=eps)
    with torch.no_grad():
        acts = body_activations(field, obs)
        q = acts[-1] @ field.head.weight.T
    dq = torch.zeros_like(q)
    dq[torch.arange(n), action] = 2.0 * (q[torch.arange(n), action] - y)
    mean_field_step(fopt, per_sample_moments(field, acts, dq), n)
    for a, b, p0 in zip(loop.parameters(), field.parameters(), net.parameters(), strict=True):
        # each sample moves a weight by about lr: agree to a thousandth of one step
        torch.testing.assert_close(b - p0, a.detach() - p0, rtol=1e-3, atol=1e-3 * lr)


def test_the_per_sample_update_in_one_chunk_per_sample_is_sign_steps_of_each_sample():
    """With as many chunks as samples each chunk's mean square is its own g^2: the update
    is the loop of steps lr sign(g_i) (Keras's eps aside), written out here by autograd."""
    cfg = load_config("smoke", {**SMALL, "dqn.per_sample": True, "dqn.per_sample_chunks": 4}).dqn
    learner = filled_learner(cfg)
    gen = torch.Generator().manual_seed(9)
    obs, y = torch.randn(4, 7, generator=gen), torch.randn(4, generator=gen)
    action = torch.randint(0, 147, (4,), generator=gen)
    ref = QNetwork(cfg.hidden)
    ref.load_state_dict(learner.online.state_dict())
    for i in range(4):
        ref.zero_grad()
        ((ref(obs[i : i + 1])[0, action[i]] - y[i]) ** 2).backward()
        with torch.no_grad():
            for p in ref.parameters():
                p -= cfg.learning_rate * p.grad / (p.grad.abs() + cfg.rmsprop_eps)
    from lander.learn.dqn import _per_sample_update

    _per_sample_update(learner, obs, action, y, cfg)
    for a, b in zip(learner.online.parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-9)


def test_the_stand_in_follows_the_loop_far_closer_than_one_large_step():
    from lander.learn.per_sample import stand_in_fidelity

    gen = torch.Generator().manual_seed(10)
    net = QNetwork((32, 32, 32), generator=gen)
    batches = [
        (
            torch.randn(50, 7, generator=gen),
            torch.randint(0, 147, (50,), generator=gen),
            torch.randn(50, generator=gen),
        )
        for _ in range(2)
    ]
    (wo, wa, wy), (o, a, y) = batches
    got = stand_in_fidelity(net, o, a, y, lr=1e-5, chunks=5, warm=(wo, wa, wy))
    assert got["chunks"]["cosine"] > 0.9
    assert abs(np.log(got["chunks"]["length_ratio"])) < np.log(1.5)
    assert got["lr_x_n"]["length_ratio"] > 3.0


def test_the_per_sample_stand_in_refuses_the_margin_loss_and_too_many_chunks():
    with pytest.raises(ConfigError, match="margin"):
        load_config("smoke", {**SMALL, "dqn.per_sample": True, "dqn.margin_loss": 1.0})
    with pytest.raises(ConfigError, match="per_sample_chunks"):
        load_config("smoke", {"dqn.per_sample_chunks": 201})
    # a config built around the loader is refused by the update itself
    cfg = load_config("smoke", {**SMALL, "dqn.per_sample": True}).dqn
    from dataclasses import replace

    with pytest.raises(ValueError, match="margin"):
        dqn_update(filled_learner(cfg), _demos(), replace(cfg, margin_loss=1.0))


# ----------------------------------------- double DQN ------------------------------------


def test_double_q_values_take_the_online_argmax_and_the_target_value():
    gen = torch.Generator().manual_seed(0)
    online = QNetwork((8, 8, 8), generator=gen)
    target = QNetwork((8, 8, 8), generator=gen)
    x = torch.randn(9, 7, generator=gen)
    got = double_q_values(online, target, x)
    for i in range(9):
        with torch.no_grad():
            a = int(torch.argmax(online(x[i : i + 1])[0]))
            assert float(got[i]) == pytest.approx(float(target(x[i : i + 1])[0, a]), rel=1e-6)
    # with the same network, double-DQN is eq 1's max
    same = double_q_values(online, online, x)
    torch.testing.assert_close(same, online(x).max(dim=1).values.detach())


@pytest.mark.parametrize(
    "overrides",
    [
        {"dqn.double_q": True},
        {"dqn.td_target": "vector"},
        {"dqn.optimizer": "tf1_rmsprop", "dqn.rmsprop_eps": 1e-10},
        {"dqn.per_sample": True},
        {"dqn.per_sample": True, "dqn.td_target": "vector", "dqn.optimizer": "tf1_rmsprop"},
    ],
)
def test_each_variant_update_is_finite_and_deterministic(overrides):
    cfg = load_config("smoke", {**SMALL, **overrides}).dqn
    losses, weights = [], []
    for _ in range(2):
        learner, demos = filled_learner(cfg), _demos()
        losses.append([dqn_update(learner, demos, cfg) for _ in range(5)])
        weights.append(learner.online.head.weight.detach().clone())
    assert np.all(np.isfinite(losses[0])) and losses[0] == losses[1]
    assert torch.equal(weights[0], weights[1])


# ----------------------------------------- initialisation --------------------------------


def test_authors_init_draws_weights_in_0_01_and_zero_biases():
    a = QNetwork((16, 16, 16), generator=torch.Generator().manual_seed(5), init="uniform_0_0.1")
    b = QNetwork((16, 16, 16), generator=torch.Generator().manual_seed(5), init="uniform_0_0.1")
    for (name, p), q in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(p, q)
        if name.endswith("bias"):
            assert torch.all(p == 0)
        else:
            assert float(p.min()) >= 0.0 and float(p.max()) <= 0.1 and float(p.std()) > 0.02
    with pytest.raises(ValueError, match="unknown init"):
        QNetwork((4, 4, 4), init="he")


# ----------------------------------------- the time limit as terminal --------------------


@pytest.mark.parametrize("timeout_terminal", [False, True])
def test_the_time_limit_is_stored_as_terminal_only_when_asked(
    tmp_path, monkeypatch, timeout_terminal
):
    cfg = load_config(
        "smoke",
        {
            **SMALL,
            "env.max_steps": 5,
            "dqn.episodes": 2,
            "dqn.timeout_terminal": timeout_terminal,
        },
    )
    flags = []
    orig = ReplayBuffer.add

    def spy(self, obs, action, reward, next_obs, terminal):
        flags.append(bool(terminal))
        return orig(self, obs, action, reward, next_obs, terminal)

    monkeypatch.setattr(ReplayBuffer, "add", spy)
    train_seed(cfg, 0, _demos(), tmp_path, progress=False)
    # 5-step episodes from Table 1's altitudes end by the time limit only
    assert len(flags) == 10
    assert flags[4] is timeout_terminal and flags[9] is timeout_terminal
    assert not any(flags[:4]) and not any(flags[5:9])


# ----------------------------------------- the config ------------------------------------


def test_the_shipped_runs_keep_their_hashes():
    """The new dqn choices sit at their defaults in the hash's legacy values: the shipped
    seeds' recorded hashes are what the presets compute."""
    for preset in ("book", "long"):
        cfg = load_config(preset)
        seed = cfg.dqn.seeds[0]
        rec = artifacts.load_json(
            artifacts.stage_dir(preset, "pretrain") / f"seed_{seed:03d}" / "seed.json"
        )
        # the book's seeds 0-3 carry the hash rule before #18 (legacy_seed_hash)
        assert rec["config_hash"] in (seed_config_hash(cfg), legacy_seed_hash(cfg))


def test_every_variant_validates_and_trains_under_its_own_hash():
    cfg = load_config("book")
    hashes = {seed_config_hash(cfg)}
    for name in VARIANTS:
        vcfg = variant_config(cfg, name)
        hashes.add(seed_config_hash(vcfg))
        assert config_hash(vcfg) != config_hash(cfg)
    assert len(hashes) == len(VARIANTS) + 1


def test_bad_sensitivity_settings_are_refused():
    with pytest.raises(ConfigError, match="unknown sensitivity variants"):
        planned_tasks(load_config("book", {"sensitivity.variants": ["authors_target", "nope"]}))
    with pytest.raises(ConfigError, match="must be seeds of dqn.seeds"):
        planned_tasks(load_config("book", {"sensitivity.seeds": [0, 9]}))
    with pytest.raises(ConfigError, match="must not repeat"):
        load_config("book", {"sensitivity.variants": ["double_dqn", "double_dqn"]})
    with pytest.raises(ConfigError, match="dqn.td_target"):
        load_config("book", {"dqn.td_target": "both"})
    with pytest.raises(ConfigError, match="unknown sensitivity variant"):
        variant_config(load_config("book"), "nope")


# ----------------------------------------- the ledger ------------------------------------


def test_the_ledger_names_at_least_12_choices_each_with_a_real_key_and_variant():
    assert len(LEDGER) >= 12
    rows = ledger_rows(load_config("book"))  # every key read from the config
    assert len(rows) == len(LEDGER) and all(r["evidence"] for r in rows)
    named = {v for c in LEDGER for v in c.variants}
    assert named <= set(VARIANTS)
    assert set(VARIANTS) <= named, "every measured variant has its ledger line"


# ----------------------------------------- the objective test's rule ---------------------


def test_the_objective_verdict_rule():
    assert ob.verdict(40, 40) == "Q-function fails"
    assert ob.verdict(0, 40) == "objective asks for it"
    assert ob.verdict(20, 40) == "undecided"
    assert ob.verdict(2, 2) == "undecided"  # too few to decide
    assert ob.verdict(0, 0) == "undecided"


def test_the_episode_table_takes_the_best_landing_continuation():
    base = {"variant": "v", "seed": 0, "episode": 3, "branch_step": 0, "q_max": -1.0}
    rows = pd.DataFrame(
        [
            {
                **base,
                "controller": "agent",
                "param": np.nan,
                "discounted_to_go": -5.0,
                "return_to_go": -100.0,
                "landed": False,
            },
            {
                **base,
                "controller": "brake",
                "param": 10.0,
                "discounted_to_go": -2.0,
                "return_to_go": -90.0,
                "landed": False,
            },
            {
                **base,
                "controller": "tracker",
                "param": 2.0,
                "discounted_to_go": -4.0,
                "return_to_go": -10.0,
                "landed": True,
            },
        ]
    )
    flights = pd.DataFrame(
        [{"variant": "v", "seed": 0, "episode": 3, **{f"x0_{i}": 0.0 for i in range(6)}}]
    )
    flights["x0_3"] = -70.0
    region = {"variable": "v_i", "low": -75.0, "high": -65.0, "closed": False}
    t = ob.episode_table(rows, flights, region)
    assert t.loc[0, "best_landing"] == -4.0 and t.loc[0, "best_other"] == -2.0
    assert t.loc[0, "best_landing_by"] == "tracker@2" and bool(t.loc[0, "in_region"])
    v = ob.agent_verdicts(t)
    row = v[v["part"] == "all"].iloc[0]
    assert row["beaten_k"] == 1 and row["q_bias"] == pytest.approx(4.0)


# ----------------------------------------- variants' verdicts and the best of 32 ---------


def _agent_row(variant, seed, k, n=1000, fuel=370.0):
    from lander.analysis.gap_stats import wilson_interval

    lo, hi = wilson_interval(k, n)
    return {
        "variant": variant, "seed": seed, "ff_all_k": k, "ff_all_n": n, "ff_all_rate": k / n,
        "ff_all_low": float(lo), "ff_all_high": float(hi), "bulk_fuel_used": fuel,
        "bulk_k_velocity": -2.0, "bulk_ij_position": 3.4,
    }  # fmt: skip


def test_a_variant_moves_a_measure_only_with_every_seed_outside_the_baselines_range():
    from lander.book.report.sensitivity_findings import variant_verdicts

    agents = pd.DataFrame(
        [_agent_row("baseline", s, k) for s, k in enumerate((30, 45, 50, 140))]
        + [_agent_row("good", 0, 2, fuel=440.0), _agent_row("good", 1, 4, fuel=438.0)]
        + [_agent_row("mixed", 0, 2), _agent_row("mixed", 1, 60)]
        + [_agent_row("inside", 0, 40), _agent_row("inside", 1, 60)]
    )
    v = variant_verdicts(agents).set_index("variant")
    assert v.loc["good", "verdict"] == "moves free fall down, fuel up"
    assert bool(v.loc["good", "qualifies"])
    # a free fall not moved says how large a change two seeds could have shown
    shown = v.loc["inside", "smallest shown change"]
    assert (
        v.loc["inside", "verdict"]
        == f"nothing measurable; free fall: no change as large as {shown}"
    )
    assert shown.startswith("+") and "per 1,000" in shown and not v.loc["inside", "qualifies"]
    # ... unless its seeds disagree: then it says which seed lies where
    assert v.loc["mixed", "verdict"] == (
        "nothing measurable; free fall: the seeds disagree (seed 0 below; seed 1 within the "
        "baseline seeds' range), so no change shows"
    )
    assert not v.loc["mixed", "qualifies"]


def test_a_variant_with_a_seed_still_to_finish_is_not_judged_on_the_seeds_it_has():
    from lander.book.report.sensitivity_findings import (
        LengthRecords,
        over_estimation_table,
        pending_by_length,
        variant_verdicts,
    )

    agents = pd.DataFrame(
        [_agent_row("baseline", s, k) for s, k in enumerate((30, 45, 50, 140))]
        + [_agent_row("partial", 0, 2, fuel=440.0)]
    )
    assert bool(variant_verdicts(agents).set_index("variant").loc["partial", "qualifies"])
    empty = pd.DataFrame()
    x = LengthRecords(
        preset="book", episodes=100, agents=agents, flights=empty, objective=empty,
        curves=empty, complete=False,
        summary={"missing": ["partial seed 1", "partial seed 3", "other seed 0"]},
    )  # fmt: skip
    pending = pending_by_length([x])
    assert pending == {100: {"partial": [1, 3], "other": [0]}}
    row = variant_verdicts(agents, pending[100]).set_index("variant").loc["partial"]
    assert row["verdict"] == "not yet judged (seed 1, 3 still to finish)"
    assert not row["qualifies"] and row["seeds"] == "0"
    obj = pd.DataFrame(
        [{"episodes": 100, "variant": v, "seed": s, "part": "all", "n": 10, "q_bias": b}
         for v, s, b in (("baseline", 0, 2.0), ("baseline", 1, 3.0), ("partial", 0, 0.5))]
    )  # fmt: skip
    assert over_estimation_table(obj).loc[0, "verdict"] == "moves it down"
    t = over_estimation_table(obj, pending)
    assert t.loc[0, "verdict"] == "not yet judged (seed 1, 3 still to finish)"


def test_the_over_estimation_is_judged_by_the_variants_rule_per_length():
    from lander.book.report.sensitivity_findings import over_estimation_table, remedy_sentences

    def row(episodes, variant, seed, bias, part="all"):
        return {"episodes": episodes, "variant": variant, "seed": seed, "part": part,
                "n": 10, "q_bias": bias}  # fmt: skip

    obj = pd.DataFrame(
        [row(100, "baseline", s, b) for s, b in enumerate((2.0, 3.0))]
        + [row(100, "double_dqn", 0, 1.0), row(100, "double_dqn", 1, 1.5)]
        + [row(100, "authors_init", 0, 2.5), row(100, "authors_init", 1, 4.0)]
        + [row(100, "double_dqn", 0, 9.0, part="region")]  # only "all" is judged
        # another length, with its own baseline range: the same 1.0 is inside it there
        + [row(400, "baseline", s, b) for s, b in ((4, 0.5), (5, 1.2))]
        + [row(400, "double_dqn", 4, 1.0), row(400, "double_dqn", 5, 0.7)]
    )
    t = over_estimation_table(obj).set_index(["episodes", "variant"])
    assert t.loc[(100, "double_dqn"), "verdict"] == "moves it down"
    assert t.loc[(100, "double_dqn"), "over-estimation per seed"] == "1.00, 1.50"
    assert t.loc[(100, "double_dqn"), "baseline seeds"] == "2.00-3.00"
    assert t.loc[(100, "authors_init"), "verdict"] == "nothing measurable"
    assert t.loc[(400, "double_dqn"), "verdict"] == "nothing measurable"
    verdicts = pd.DataFrame(
        [{"episodes": 100, "variant": "double_dqn", "verdict": "moves free fall down"}]
    )
    said = remedy_sentences(t.reset_index(), verdicts)
    # the remedy only (authors_init is not one), at each length, with its free-fall verdict
    assert "authors_init" not in said and said.count("the remedy double_dqn") == 2
    assert "**moves free fall down**" in said and "**not yet judged**" in said
    assert over_estimation_table(pd.DataFrame()).empty


def test_best_of_32_from_resampled_seeds_never_beats_our_best():
    from lander.analysis.sensitivity_stats import best_of_n

    a = best_of_n([30, 45, 50, 140], 1000, 32, 0.002, np.random.default_rng(0), draws=2000)
    b = best_of_n([30, 45, 50, 140], 1000, 32, 0.002, np.random.default_rng(0), draws=2000)
    assert a == b  # one explicit generator: the same numbers
    assert a["resampled"]["q05"] >= a["our_best"] == 0.03
    assert a["logit_normal"]["median"] < a["our_best"]  # 32 draws reach below our 4
    assert 0.0 <= a["logit_normal"]["p_at_or_below_bound"] <= 1.0
    with pytest.raises(ValueError, match="at least two seeds"):
        best_of_n([3], 1000, 32, 0.002, np.random.default_rng(0))


def test_best_of_32_draws_from_every_agent_after_the_baseline_rows_unchanged():
    from lander.book.report.sensitivity_findings import best_of_32_table
    from lander.book.report.variant_records import LengthRecords
    from lander.config import load_config

    def length(agents):
        empty = pd.DataFrame()
        return LengthRecords("book", 2500, {}, pd.DataFrame(agents), empty, empty, empty, True)

    base = [_agent_row("baseline", s, k) for s, k in enumerate((30, 45, 50, 140))]
    cfg = load_config("book")
    alone = best_of_32_table([length(base)], cfg, 0.002)
    both = best_of_32_table(
        [length(base + [_agent_row("v", 0, 2), _agent_row("v", 1, 90)])], cfg, 0.002
    )
    assert len(alone) == 2 and len(both) == 4
    pd.testing.assert_frame_equal(both.iloc[:2], alone)  # the baseline's own draws kept
    assert both["Seeds"].iloc[2] == "2,500 episodes, every variant's seeds too (6 seeds)"
    assert both["Our best / median seed"].iloc[2].startswith("0.2 %")  # the variant's best


def test_the_failure_profile_describes_only_the_counted_free_falls():
    from lander.analysis.sensitivity_stats import failure_profile

    k = [-1.0, -2.0, -11.0, -12.0, -13.0, -90.0] + [-0.5, -3.0]
    flights = pd.DataFrame(
        {
            "variant": ["a"] * 6 + ["b"] * 2,
            "seed": [0] * 6 + [1] * 2,
            "k_velocity": k,
            "steps": [300, 310, 320, 330, 340, 120, 300, 300],
            "fuel_used": [380.0, 390.0, 370.0, 360.0, 350.0, 90.0, 400.0, 400.0],
        }
    )
    p = failure_profile(flights, -10.0).set_index("variant")
    a, b = p.loc["a"], p.loc["b"]
    assert (a["n"], a["free_falls"]) == (6, 4) and b["free_falls"] == 0
    assert a["k_velocity_median"] == np.median([-11.0, -12.0, -13.0, -90.0])
    assert a["k_velocity_q10"] == np.quantile([-11.0, -12.0, -13.0, -90.0], 0.1)
    assert (a["steps_median"], a["fuel_median"]) == (325.0, 355.0)
    assert np.isnan(b["k_velocity_median"]) and np.isnan(b["steps_median"])


def test_table5_columns_take_every_episode_and_again_without_the_free_falls():
    import pandas as pd

    from lander.analysis.sensitivity_stats import table5_columns

    rng = np.random.default_rng(3)
    n = 9
    flights = pd.DataFrame(
        {
            "variant": ["v"] * n,
            "seed": [2] * n,
            "ij_position": rng.uniform(0, 10, n),
            "ij_velocity": rng.uniform(0, 2, n),
            "k_velocity": np.r_[rng.uniform(-2, 0, n - 2), -40.0, -60.0],
            "fuel_used": rng.uniform(300, 400, n),
        }
    )
    flights.loc[n - 2 :, "ij_position"] = [500.0, 900.0]  # the free falls land far away
    (row,) = table5_columns(flights, threshold=-10.0).to_dict("records")
    assert row["n"] == n and row["free_falls"] == 2
    kept = flights.iloc[: n - 2]
    for m in ("ij_position", "ij_velocity", "k_velocity", "fuel_used"):
        assert row[f"{m}_median"] == float(np.median(flights[m]))
        assert np.isclose(row[f"{m}_sd"], np.std(flights[m], ddof=1))
        assert np.isclose(row[f"{m}_sd_without"], np.std(kept[m], ddof=1))
    assert row["ij_position_sd"] > 50 * row["ij_position_sd_without"]


# ----------------------------------------- divergence ------------------------------------


def test_a_non_finite_loss_stops_pretraining_with_a_clear_error(tmp_path, monkeypatch):
    import lander.learn.dqn as dqn

    monkeypatch.setattr(dqn, "dqn_update", lambda *a, **k: float("nan"))
    cfg = load_config("smoke", {**SMALL, "dqn.episodes": 2})
    with pytest.raises(dqn.TrainingDiverged, match="seed 0 diverged"):
        train_seed(cfg, 0, _demos(), tmp_path, progress=False)


def test_a_diverged_variant_seed_is_recorded_not_rerun(tmp_path, monkeypatch):
    import lander.learn.dqn as dqn
    from lander.pipeline import sensitivity_stage as S

    cfg = load_config("smoke", {"sensitivity.variants": ["tf1_rmsprop"]})
    calls = []

    def diverge(*a, **k):
        calls.append(1)
        raise dqn.TrainingDiverged(0, 3, 120, float("inf"))

    monkeypatch.setattr(dqn, "train_seed", diverge)
    monkeypatch.setattr(S, "variant_demos", lambda c, v, root=None: tmp_path)
    _demos().save(tmp_path / "demonstrations.npz")
    sdir = tmp_path / "seed_000"
    out = S._variant_task(cfg, "tf1_rmsprop", 0, tmp_path, sdir, None, False)
    assert out["diverged"] and (sdir / S.DIVERGED).exists()
    again = S._variant_task(cfg, "tf1_rmsprop", 0, tmp_path, sdir, None, False)
    assert again["diverged"] and len(calls) == 1  # not trained again
    rec = artifacts.load_json(sdir / S.DIVERGED)
    assert rec["update"] == 120 and rec["seed_config_hash"] == seed_config_hash(
        variant_config(cfg, "tf1_rmsprop")
    )


def test_the_status_names_the_seeds_still_training_with_their_episodes():
    import pandas as pd

    from lander.book.report.sensitivity_findings import status_text
    from lander.book.report.variant_records import LengthRecords

    summary = {
        "finished": ["baseline seed 0"],
        "missing": ["double_dqn seed 0"],
        "training": {"double_dqn seed 0": 1050},
        "episodes_per_seed": 2500,
        "eval_episodes": 1000,
        "diverged": {},
    }
    empty = pd.DataFrame()
    x = LengthRecords("book", 2500, summary, empty, empty, empty, empty, complete=False)
    text = status_text([x])
    assert "STILL RUNNING: 1 of 2" in text and "double_dqn seed 0 at 1,050 of 2,500" in text
    done = LengthRecords("long", 10000, {**summary, "missing": [], "training": {}}, empty,
                         empty, empty, empty, complete=True)  # fmt: skip
    assert "complete" in status_text([done]) and "in training" not in status_text([done])


def test_the_headline_states_the_rates_the_test_the_variants_and_what_is_open():
    from lander.book.report.sensitivity_findings import headline_markdown, variant_verdicts

    agents = pd.DataFrame(
        [_agent_row("baseline", s, k) for s, k in enumerate((30, 45, 50, 140))]
        + [_agent_row("good", 0, 2), _agent_row("good", 1, 4)]
        + [_agent_row("mixed", 0, 2), _agent_row("mixed", 1, 60)]
        + [_agent_row("inside", 0, 40), _agent_row("inside", 1, 60)]
        + [_agent_row("late", 0, 60)]
    )
    v = variant_verdicts(agents, {"late": [1]})
    v.insert(0, "episodes", 2500)
    found = {
        "baseline_free_falls": [{"episodes": 2500, "seeds": 4, "n": 1000, "low": 30, "high": 140}],
        "objective": {"n": 200, "k": 198, "verdict": "Q-function fails", "q_bias": 2.9},
        "variants": v,
        "pending": {2500: {"late": [1]}},
    }
    text = headline_markdown(found)
    assert "30-140 per 1,000 evaluation flights over 4 seeds at 2,500" in text
    assert "at most 2 per 1,000" in text
    assert "a failure of the learnt Q-function" in text and "198 of 200" in text
    assert "Of 3 variants" in text and "good (2,500) lower the free-fall rate" in text
    assert "the seeds of mixed (2,500) disagree" in text
    assert "the other 1 move it by no change as large as +" in text
    assert "Still running: late at 2,500 episodes" in text
    assert "remains unexplained" in text
    assert "has not run" in headline_markdown(None)


def test_the_headline_gives_the_shown_change_of_the_lengths_its_other_variants_ran_at():
    from lander.book.report.sensitivity_findings import headline_markdown, variant_verdicts

    frames = []
    for episodes, base, variant in (
        (2500, (30, 45, 50, 140), ("inside", (40, 60))),
        (10000, (21, 30, 40, 51), ("worse", (300, 320))),
    ):
        agents = pd.DataFrame(
            [_agent_row("baseline", s, k) for s, k in enumerate(base)]
            + [_agent_row(variant[0], s, k) for s, k in enumerate(variant[1])]
        )
        v = variant_verdicts(agents)
        v.insert(0, "episodes", episodes)
        frames.append(v)
    v = pd.concat(frames, ignore_index=True)
    shown = dict(zip(v["episodes"], v["smallest shown change"], strict=True))
    assert shown[2500] != shown[10000]
    found = {
        "baseline_free_falls": [
            {"episodes": 2500, "seeds": 4, "n": 1000, "low": 30, "high": 140},
            {"episodes": 10000, "seeds": 4, "n": 1000, "low": 21, "high": 51},
        ],
        "variants": v,
        "pending": {},
    }
    text = headline_markdown(found)
    assert "worse (10,000) raise it" in text and "Of 2 variants" in text
    assert "variant-length runs" not in text
    # the one variant without a verdict ran at 2,500: only that length's shown change
    assert f"the other 1 move it by no change as large as {shown[2500]} at 2,500 episodes." in text
    assert shown[10000] not in text
    everything_moved = v[v["variant"] == "worse"]
    text = headline_markdown({**found, "variants": everything_moved})
    assert "the other" not in text and "worse (10,000) raise it." in text
    twice = pd.concat([v, v.assign(episodes=5000)], ignore_index=True)
    assert "Of 2 variants of the paper's silent choices judged so far (4 variant-length runs)" in (
        headline_markdown({**found, "variants": twice})
    )
