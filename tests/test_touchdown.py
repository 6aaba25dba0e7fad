"""The last metres (chapter 9): discounted returns, flights continued from a copy of the
environment (the same episode, the same disturbances), the controllers that continue them
and the summary of the comparison."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from lander.analysis import touchdown_stats as td
from lander.config import load_config
from lander.demos.tracking import velocity_tracker
from lander.learn.qnet import QNetwork
from lander.pipeline import flights as fl
from lander.sim.env import THRUST_TABLE, MarsLanderEnv


def test_discounted_return_of_constant_rewards_is_the_geometric_sum():
    g, r, n = 0.926, -0.7, 40
    assert td.discounted_return(np.full(n, r), g) == pytest.approx(r * (1 - g**n) / (1 - g))
    assert td.discounted_return([1.0, 2.0, 4.0], 0.5) == 1.0 + 1.0 + 1.0  # first undiscounted
    assert td.discounted_return([3.0, 4.0], 1.0) == 7.0 and td.discounted_return([], 0.9) == 0.0
    with pytest.raises(ValueError):
        td.discounted_return([1.0], 1.5)
    with pytest.raises(ValueError):
        td.discounted_return(np.ones((2, 2)), 0.9)


def _tracker(cfg, gain=2.0):
    control = velocity_tracker(cfg.env, gain, carry=False)  # stateless: nearest action
    return lambda obs, state, step: control(0.0, state)


def test_a_flight_continued_from_its_copy_is_the_same_episode():
    cfg = load_config("smoke")
    env = MarsLanderEnv(config=cfg.env)
    policy = _tracker(cfg)
    points = fl.BranchPoints((50.0, 15.0))
    rec = fl.fly(env, 11, [(None, lambda s: policy)], trace=True, watch=points)
    assert set(points.at) == {50.0, 15.0} and rec["flown"]
    for h, (t, obs, state, _) in points.at.items():
        assert state[2] < h <= rec["states"][t - 1][2]  # the first state below h
        assert np.array_equal(state, rec["states"][t])
        assert np.array_equal(obs, rec["observations"][t])  # what the next action sees
        cont = fl.continue_flight(points.at[h], policy)
        # bit for bit: the same disturbances from the copy's generator
        assert np.array_equal(cont["rewards"], rec["rewards"][t:])
        assert cont["info"]["k_velocity"] == rec["k_velocity"]
    # another controller from the copy equals flying the two as phases of one episode
    t = points.at[15.0][0]
    full = fl.fly(env, 11, [(t, lambda s: policy), (None, lambda s: lambda *a: 73)])
    cont = fl.continue_flight(points.at[15.0], lambda *a: 73)
    assert cont["info"]["k_velocity"] == full["k_velocity"]
    assert np.sum(rec["rewards"][:t]) + np.sum(cont["rewards"]) == pytest.approx(full["reward"])


def _agent(cfg):
    net = QNetwork(cfg.dqn.hidden, generator=torch.Generator().manual_seed(5))
    net.eval()
    return fl.GreedyAgent(net)


def test_the_k_tracker_keeps_the_agents_lateral_thrust_and_takes_the_trackers_vertical():
    cfg = load_config("smoke")
    agent = _agent(cfg)
    env = MarsLanderEnv(config=cfg.env)
    obs, info = env.reset(seed=3)
    ctrl = fl.branch_controllers(cfg, agent)
    assert set(ctrl) == {(n, g) for n in ("tracker", "k_tracker") for g in cfg.gap.follower_gains}
    for gain in cfg.gap.follower_gains:
        a = agent(obs, info["state"], 0)
        t = _tracker(cfg, gain)(obs, info["state"], 0)
        k = ctrl[("k_tracker", gain)](obs, info["state"], 0)
        assert ctrl[("tracker", gain)](obs, info["state"], 0) == t
        assert THRUST_TABLE[k][:2].tolist() == THRUST_TABLE[a][:2].tolist()
        assert THRUST_TABLE[k][2] == THRUST_TABLE[t][2]


def test_branch_rows_sum_the_agents_own_rewards_and_each_continuation():
    cfg = load_config("smoke")
    agent = _agent(cfg)
    env = MarsLanderEnv(config=cfg.env)
    points = fl.BranchPoints(cfg.gap.branch_altitudes)
    row, rewards = fl.fly_episode(env, cfg, 0, lambda s: agent, watch=points)
    rows = pd.DataFrame(fl.branch_rows(cfg, agent, row, rewards, points))
    n_ctrl = 1 + 2 * len(cfg.gap.follower_gains)
    assert len(rows) == n_ctrl * len(points.at) and set(rows["altitude"]) == set(points.at)
    for h, grp in rows.groupby("altitude"):
        t, obs = points.at[h][0], points.at[h][1]
        own = grp[grp["controller"] == "agent"].iloc[0]
        assert own["discounted_to_go"] == td.discounted_return(rewards[t:], cfg.dqn.gamma)
        assert own["steps_to_go"] == len(rewards) - t and own["k_velocity"] == row["k_velocity"]
        assert (grp["q_max"] == float(np.max(agent.q(obs)))).all()
        for _, r in grp[grp["controller"] == "tracker"].iterrows():
            cont = fl.continue_flight(points.at[h], _tracker(cfg, r["gain"]))
            assert r["return_to_go"] == pytest.approx(float(np.sum(cont["rewards"])))
            assert r["steps_to_go"] == len(cont["rewards"])


def test_branch_summary_compares_each_continuation_with_the_agents_own():
    base = {"length": "preset", "seed": 1, "trained": 10, "altitude": 15.0, "q_max": 1.0}
    rows = []
    for ep, (own, other, own_ret, other_ret) in enumerate(
        [(0.0, 1.0, 5.0, 4.0), (2.0, 1.0, 1.0, 3.0)]
    ):
        common = {**base, "episode": ep, "landed": ep == 0, "k_velocity": -1.0 - ep}
        rows.append(
            {
                **common,
                "controller": "agent",
                "gain": math.nan,
                "discounted_to_go": own,
                "return_to_go": own_ret,
                "steps_to_go": 10,
            }
        )
        rows.append(
            {
                **common,
                "controller": "tracker",
                "gain": 2.0,
                "discounted_to_go": other,
                "return_to_go": other_ret,
                "steps_to_go": 20,
                "landed": True,
                "k_velocity": -0.5,
            }
        )
    (s,) = td.branch_summary(pd.DataFrame(rows), dt=0.2)
    assert (s["controller"], s["gain"], s["n"]) == ("tracker", 2.0, 2)
    assert s["better"]["k"] == 1 and s["better_return"]["k"] == 1
    assert s["better"]["low"] < 0.5 < s["better"]["high"]
    assert s["mean_discounted_gain"] == 0.0 and s["mean_return_gain"] == 0.5
    assert (s["landed_agent"], s["landed"]) == (0.5, 1.0)
    assert (s["k_velocity_agent"], s["k_velocity"]) == (-1.5, -0.5)
    assert (s["time_to_go_agent"], s["time_to_go"]) == (2.0, 4.0)
    assert (s["q_max_mean"], s["discounted_agent_mean"]) == (1.0, 1.0)
    assert td.branch_summary(pd.DataFrame(), dt=0.2) == []


def _rate(x):
    return {"k": int(100 * x), "rate": x, "low": x - 0.04, "high": x + 0.04}


def _record(length, seed, trained, controller, gain, better, better_return, altitude=15.0):
    return {
        "length": length,
        "seed": seed,
        "trained": trained,
        "altitude": altitude,
        "controller": controller,
        "gain": gain,
        "n": 100,
        "better": _rate(better),
        "better_return": _rate(better_return),
        "mean_discounted_gain": 0.1,
        "mean_return_gain": 0.2,
        "landed_agent": 0.75,
        "landed": 0.8,
        "k_velocity_agent": -0.9,
        "k_velocity": -0.4,
        "time_to_go_agent": 3.0,
        "time_to_go": 6.0,
        "q_max_mean": 1.9,
        "discounted_agent_mean": 1.2,
    }


def _summary(short_better, long_better):
    recs = []
    for gain in (2.0, 5.0):
        for ctrl in ("tracker", "k_tracker"):
            recs.append(_record("preset", 3, 2500, ctrl, gain, short_better, 0.9))
            for s, b in ((4, long_better), (5, long_better + 0.05)):
                recs.append(_record("other length", s, 10000, ctrl, gain, b, 0.7))
                recs.append({**recs[-1], "altitude": 50.0})
    lengths = [
        {"length": "preset", "seed": 3, "planned_episodes": 2500, "trained_episodes": 2500},
        *(
            {
                "length": "other length",
                "seed": s,
                "planned_episodes": 10000,
                "trained_episodes": 10000,
            }
            for s in (4, 5)
        ),
    ]
    return {"branches": recs, "lengths": lengths, "gamma": 0.926}


def test_the_book_names_a_shortfall_and_a_discounted_preference_from_the_records():
    from lander.book.chapters.ch09_gap import touchdown as gtd

    s = _summary(0.96, 0.23)
    table = gtd.branches_table(s)
    assert len(table) == 1 + 2 * 2  # seed 3 from 15 m; seeds 4 and 5 from 15 and 50 m
    assert (
        table.loc["seed 3 (2,500 episodes), 15 m", "tracker, K = 2/s"] == "96 % / 90 %, -0.40 m/s"
    )
    assert table.loc["seed 4 (10,000 episodes), 50 m", "max Q - earned"] == "0.70"
    text = gtd.branches_text(s)
    assert "fall short of their own objective" in text  # 2,500: 96 % at both gains
    assert "braking as the tracker at K = 2/s does would earn more" in text
    assert "none of these softer touchdowns pays by the discounted objective" in text
    assert "in 23 to 28 % (K = 2/s) and 23 to 28 % (K = 5/s) of the flights" in text
    assert "max_a Q exceeds the discounted return they then earn by +0.70" in text
    assert (  # from the highest altitude, the whole tracker; only the long seeds branch there
        "From 50 m the whole tracker lands by eq 18 in 80 % (K = 2/s) and 80 % (K = 5/s) of "
        "the 10,000-episode agents' flights, against their own 75 %, and earns more eq 18 "
        "return in 70 % (K = 2/s) and 70 % (K = 5/s) of them but more discounted return in "
        "23 to 28 %"
    ) in text
    assert text.count("From 50 m") == 1
    clause, status = gtd.touchdown_cause(s, 2500)
    assert "96 % (K = 2/s) and 96 % (K = 5/s) of the 2,500-episode agents' flights; in 23" in clause
    assert clause.endswith("a learning shortfall (K = 2/s pays)")
    assert status == "measured (experiment)"
    clause, status = gtd.touchdown_cause(s, 10000)
    assert clause.endswith("no softer touchdown tried pays") and status == "measured (experiment)"
    # a better policy at one gain is enough for a shortfall; a preference needs every gain
    by_gain = {2.0: [_record("p", 1, 1, "k_tracker", 2.0, x, 0.5) for x in (0.4, 0.6)]}
    by_gain[5.0] = [_record("p", 1, 1, "k_tracker", 5.0, x, 0.5) for x in (0.7, 0.8)]
    assert gtd.verdict(by_gain) == ("short", 5.0)
    by_gain[5.0] = [_record("p", 1, 1, "k_tracker", 5.0, x, 0.5) for x in (0.1, 0.2)]
    assert gtd.verdict(by_gain) == ("mixed", None)
    # a majority whose interval still reaches one half decides nothing
    assert gtd.verdict({2.0: [_record("p", 1, 1, "k_tracker", 2.0, 0.52, 0.5)]}) == ("mixed", None)
    mixed = _summary(0.96, 0.44)  # seeds 4, 5: 44 and 49 %, intervals reaching 0.5
    assert gtd.touchdown_cause(mixed, 10000)[1] is None
    assert "do not agree" in gtd.branches_text(mixed)
    empty = {"branches": [], "lengths": [], "gamma": 0.926}
    assert gtd.touchdown_cause(empty, 2500) == ("", None) and gtd.branches_table(empty).empty
    assert gtd.branches_text(empty).startswith("No flight was continued")


def test_agent_flights_are_agent_rows_with_the_branches_of_the_flights_kept():
    from dataclasses import replace

    cfg = load_config("smoke")
    # a threshold no flight ends below: every flight that passes an altitude is branched
    cfg = replace(cfg, gap=replace(cfg.gap, freefall_k_velocity=-1e6))
    agent = _agent(cfg)
    env = MarsLanderEnv(config=cfg.env)
    labels = {"length": "preset", "seed": 9, "trained": 1}
    rows, branches = fl.agent_flights(env, cfg, agent, labels)
    same = pd.DataFrame(fl.agent_rows(env, cfg, agent, labels))
    assert pd.DataFrame(rows).equals(same)  # watching changes no flight (NaN where NaN)
    df = pd.DataFrame(branches)
    n_ctrl = 1 + 2 * len(cfg.gap.follower_gains)
    assert len(df) and len(df) % n_ctrl == 0
    assert set(df["episode"]) <= {r["episode"] for r in rows}
    assert (df[["length", "seed", "trained"]] == ["preset", 9, 1]).all().all()
    # with the usual threshold the free falls are not branched
    strict = replace(cfg, gap=replace(cfg.gap, freefall_k_velocity=-10.0))
    _, kept = fl.agent_flights(env, strict, agent, labels)
    falls = {r["episode"] for r in rows if r["k_velocity"] < -10.0}
    assert {b["episode"] for b in kept} == {b["episode"] for b in branches} - falls


def test_reductions_are_exact_and_independent_of_order():
    """exact_sum is the correctly rounded sum (math.fsum), so any order gives it; the
    discount weights are repeated products; discounted_return uses both."""
    import math

    from lander.analysis.reductions import (
        discount_weights,
        discounted_sum,
        exact_mean,
        exact_sum,
    )
    from lander.analysis.touchdown_stats import discounted_return

    rng = np.random.default_rng(4)
    x = rng.normal(size=1001) * 10.0 ** rng.integers(-8, 8, size=1001)
    assert (
        exact_sum(x) == math.fsum(x.tolist()) == exact_sum(x[::-1]) == exact_sum(rng.permutation(x))
    )
    assert exact_mean(x) == math.fsum(x.tolist()) / x.size
    w = discount_weights(0.926, 600)
    g = 1.0
    for i in range(600):  # the recurrence written out, independently
        assert w[i] == g
        g = g * 0.926
    np.testing.assert_allclose(w, 0.926 ** np.arange(600), rtol=1e-12)
    r = rng.normal(size=600)
    assert discounted_return(r, 0.926) == discounted_sum(r, 0.926) == math.fsum((r * w).tolist())
    np.testing.assert_allclose(
        discounted_return(r, 0.926), np.sum(r * 0.926 ** np.arange(600)), rtol=1e-12
    )
    with pytest.raises(ValueError, match="no values"):
        exact_mean([])
    with pytest.raises(ValueError, match="gamma"):
        discount_weights(1.5, 3)
