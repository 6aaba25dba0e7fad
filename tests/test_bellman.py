"""Eq 1's residual along a flight (chapter 10): the telescoping identity against the
discounted return computed on its own, a steady residual against its closed form, and the
bellman stage on the smoke artifacts."""

import numpy as np
import pandas as pd
import pytest

from lander import artifacts
from lander.analysis import bellman_stats as bl
from lander.analysis.touchdown_stats import discounted_return
from lander.learn.dqn import seed_dir
from lander.pipeline import bellman_stage as B
from lander.pipeline import stages


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.926, 1.0])
def test_the_residuals_sum_to_the_over_estimate_of_the_discounted_return(gamma):
    rng = np.random.default_rng(3)
    q, r = rng.normal(size=40), rng.normal(size=40)
    delta = bl.residuals(q, r, gamma)
    # sum_t gamma^t delta_t = q_0 - sum_t gamma^t r_t, the return computed on its own
    assert np.sum(gamma ** np.arange(40) * delta) == pytest.approx(
        q[0] - discounted_return(r, gamma), abs=1e-12
    )
    assert delta[-1] == pytest.approx(q[-1] - r[-1])  # the end is not bootstrapped


def test_a_steady_residual_gives_its_closed_form():
    """q_t = V_t + d (1 - gamma^(T-t)) / (1 - gamma), with V_t the true return from t, has
    the residual d at every step and the over-estimate d (1 - gamma^T) / (1 - gamma)."""
    gamma, d, n = 0.926, 0.25, 150
    r = np.full(n, -0.8) + np.linspace(0.0, 0.1, n)
    v = np.array([discounted_return(r[t:], gamma) for t in range(n)])
    q = v + d * (1.0 - gamma ** (n - np.arange(n))) / (1.0 - gamma)
    np.testing.assert_allclose(bl.residuals(q, r, gamma), d, atol=1e-12)
    s = bl.flight_summary(q, r, gamma, window=60)
    assert s["over"] == pytest.approx(d * (1 - gamma**n) / (1 - gamma), abs=1e-10)
    assert s["steady"] == pytest.approx(s["over"], abs=1e-10)
    assert s["delta_mean"] == pytest.approx(d) and s["delta_abs"] == pytest.approx(d)
    assert s["over_horizon"] == pytest.approx(d * (1 - gamma**bl.HORIZON_STEPS) / (1 - gamma))
    assert s["end_weight"] == pytest.approx(gamma ** (n - 1))
    assert s["earned"] == pytest.approx(v[0]) and s["q0"] == q[0]


@pytest.mark.parametrize(
    "q, r, gamma",
    [
        (np.ones(3), np.ones(4), 0.9),
        (np.array([1.0, np.nan]), np.ones(2), 0.9),
        (np.ones(2), np.ones(2), 1.5),
        (np.ones(0), np.ones(0), 0.9),
    ],
)
def test_bad_flights_are_refused(q, r, gamma):
    with pytest.raises(ValueError):
        bl.residuals(q, r, gamma)


def test_the_pooled_profile_is_the_mean_over_every_flight():
    """Two agents' per-step means pooled by their flight counts equal the mean over all
    their flights taken at once."""
    rng = np.random.default_rng(5)
    flights = {0: rng.normal(size=(3, 4)), 1: rng.normal(size=(5, 4))}
    rows = [
        {"length": "preset", "seed": s, "failed": True, "step": t, "n": len(f)}
        | {"delta": f[:, t].mean(), "reward": 2 * f[:, t].mean(), "vk": -f[:, t].mean()}
        | {"k_gap": f[:, t].mean() ** 2}
        for s, f in flights.items()
        for t in range(4)
    ]
    pooled = bl.step_profile(pd.DataFrame(rows))
    every = np.vstack(list(flights.values()))
    np.testing.assert_allclose(pooled["delta"], every.mean(axis=0))
    np.testing.assert_allclose(pooled["vk"], -every.mean(axis=0))
    weights = np.array([[len(f)] for f in flights.values()], dtype=float)
    per_agent = np.array([f.mean(axis=0) ** 2 for f in flights.values()])
    np.testing.assert_allclose(pooled["k_gap"], (weights * per_agent).sum(0) / weights.sum())
    assert list(pooled["n"]) == [8] * 4


def test_action_gaps_against_the_thrust_table():
    """The braking actions are found through the environment's own thrust table
    (``action_to_thrust``): full braking has F_k at 13 kN and F_i, F_j at 10 kN against the
    lateral velocity; the k-braking twin keeps the greedy action's F_i, F_j."""
    from lander.sim.env import action_to_thrust, thrust_to_action

    rng = np.random.default_rng(11)
    values = rng.normal(size=(5, 147))
    states = np.zeros((6, 7))
    states[:, 3] = [-3.0, 4.0, 0.0, -1.0, 2.0, 9.0]  # v_i (m/s), the last state unused
    states[:, 4] = [5.0, -2.0, 0.0, 1.0, -7.0, 9.0]  # v_j (m/s)
    # step 2: the agent k-brakes with F_i = -10 kN, F_j = 0; step 4: it brakes fully
    values[2, thrust_to_action((-10e3, 0.0, 13e3))] = 10.0
    values[4, thrust_to_action((-10e3, 10e3, 13e3))] = 10.0
    brake, k_brake = bl.action_gaps(values, states)
    for t in range(5):
        v, greedy = values[t], int(np.argmax(values[t]))
        fi = -10e3 * np.sign(states[t, 3]) if states[t, 3] else 0.0
        fj = -10e3 * np.sign(states[t, 4]) if states[t, 4] else 0.0
        full = thrust_to_action((fi, fj, 13e3))
        twin = thrust_to_action((*action_to_thrust(greedy)[:2], 13e3))
        assert brake[t] == pytest.approx(v.max() - v[full])
        assert k_brake[t] == pytest.approx(v.max() - v[twin])
    assert k_brake[2] == 0.0 and k_brake[4] == 0.0 and brake[4] == 0.0 and brake[2] > 0
    assert (brake >= 0).all() and (k_brake >= 0).all()
    s = bl.gap_summary(k_brake)
    assert s["k_gap_horizon"] == pytest.approx(k_brake.mean())
    k_thrust = action_to_thrust(np.argmax(values, axis=1))[:, 2]
    assert s["k_top_horizon"] == pytest.approx(np.mean(k_thrust == 13e3))
    # the first decision's alternatives, through the same table
    for t in range(5):
        first = bl.first_actions(values[t], states[t])
        greedy = int(np.argmax(values[t]))
        fi, fj, _ = action_to_thrust(greedy)
        assert first["brake1"] == thrust_to_action(
            (-10e3 * np.sign(states[t, 3]), -10e3 * np.sign(states[t, 4]), 13e3)
        )
        assert first["k_brake1"] == thrust_to_action((fi, fj, 13e3))
        assert first["coast1"] == thrust_to_action((fi, fj, 0.0))
        order = sorted(range(147), key=lambda a: values[t, a])
        assert first["second1"] == order[-2] != greedy


@pytest.mark.parametrize(
    "values, states",
    [
        (np.zeros((3, 146)), np.zeros((3, 7))),  # not the 147 actions
        (np.zeros((3, 147)), np.zeros((2, 7))),  # fewer states than Q-value rows
        (np.full((1, 147), np.nan), np.zeros((1, 7))),
        (np.zeros((0, 147)), np.zeros((0, 7))),
    ],
)
def test_bad_action_gap_input_is_refused(values, states):
    with pytest.raises(ValueError):
        bl.action_gaps(values, states)


def test_the_smoke_stage_flies_every_free_fall_of_every_gap_agent(smoke_data):
    cfg = smoke_data
    st = stages.stage_status(cfg, "bellman")
    assert st["current"], st["reason"]
    gap = artifacts.load_records(stages.stage_path(cfg, "gap") / "agents.npz")
    mine = artifacts.load_records(stages.stage_path(cfg, "bellman") / "flights.npz")
    key = ["length", "seed", "episode"]
    falls = gap[gap["failed"]].set_index(key).index
    assert falls.isin(mine[mine["failed"]].set_index(key).index).all()
    assert set(map(tuple, gap[["length", "seed"]].drop_duplicates().to_numpy())) == set(
        map(tuple, mine[["length", "seed"]].drop_duplicates().to_numpy())
    )
    joined = mine.merge(gap, on=key, suffixes=("", "_gap"))
    np.testing.assert_array_equal(joined["k_velocity"], joined["k_velocity_gap"])
    np.testing.assert_allclose(mine["over"], mine["q0"] - mine["earned"], atol=1e-9)
    gaps = [f"{b}_gap" for b in bl.FIRST_ACTIONS] + ["k_gap_horizon"]
    assert (mine[gaps] >= 0).all().all() and (mine["second1_gap"] > 0).all()
    # the k-braking share is a fraction of the first steps
    assert ((mine["k_top_horizon"] >= 0) & (mine["k_top_horizon"] <= 1)).all()


def test_a_flight_that_ends_otherwise_than_the_gap_stage_recorded_is_refused(smoke_data):
    cfg = smoke_data
    gap = artifacts.load_records(stages.stage_path(cfg, "gap") / "agents.npz")
    seed = cfg.dqn.seeds[0]
    row = gap[(gap["length"] == "preset") & (gap["seed"] == seed)].iloc[0]
    want = {k: row[k] for k in ("episode", "failed", "reward", "steps", "k_velocity")}
    path = str(seed_dir(stages.stage_path(cfg, "pretrain"), seed) / "qnet.pt")
    labels = {"length": "preset", "seed": seed}
    rows, profile, first_map = B.bellman_task(cfg, labels, [want], path=path)
    assert len(rows) == 1 and len(profile) >= 1
    # a free fall, or the first other flight at map_others >= 1: every first action mapped
    assert cfg.bellman.map_others >= 1 and [r["action"] for r in first_map] == list(range(147))
    with pytest.raises(artifacts.ArtifactError, match="another end"):
        B.bellman_task(cfg, labels, [{**want, "reward": want["reward"] + 1.0}], path=path)


def test_the_first_decision_branches_meet_the_flight_s_own_disturbances(smoke_data):
    """Continued from the copy taken at the first state, the agent's own policy earns what
    the flight earned (the same disturbances), and a branch that brakes differs from it."""
    import copy

    from lander.learn.dqn import load_qnet
    from lander.pipeline.flights import GreedyAgent, continue_flight
    from lander.pipeline.objective_flights import brake_then_agent
    from lander.pipeline.stages import eval_episode_seed
    from lander.sim.env import MarsLanderEnv

    cfg = smoke_data
    seed = cfg.dqn.seeds[0]
    mine = artifacts.load_records(stages.stage_path(cfg, "bellman") / "flights.npz")
    row = mine[(mine["length"] == "preset") & (mine["seed"] == seed)].iloc[0]
    net = load_qnet(seed_dir(stages.stage_path(cfg, "pretrain"), seed) / "qnet.pt", cfg.dqn.hidden)
    env, agent = MarsLanderEnv(config=cfg.env), GreedyAgent(net)
    obs, info = env.reset(seed=eval_episode_seed(cfg, "evaluate", int(row["episode"])))
    alternatives = bl.first_actions(agent.q(obs), info["state"]).values()
    earned = B.first_step_earned(env, cfg, agent, int(row["episode"]), alternatives)
    branches = B.first_step_branches(info["state"], agent.q(obs), earned)
    assert branches == {k: row[k] for k in branches} and len(branches) == 8
    # the map of the same flight holds the same numbers (each branch flown from its copy)
    maps = artifacts.load_records(stages.stage_path(cfg, "bellman") / "first_map.npz")
    flight = maps[(maps["length"] == "preset") & (maps["seed"] == seed)]
    flight = flight[flight["episode"] == row["episode"]].set_index("action")
    assert len(flight) == 147
    assert all(flight.loc[a, "earned"] == e for a, e in earned.items())
    np.testing.assert_array_equal(flight["q"].to_numpy(), agent.q(obs))
    obs, info = env.reset(seed=eval_episode_seed(cfg, "evaluate", int(row["episode"])))
    point = (0, obs, info["state"], copy.deepcopy(env))
    own = continue_flight(point, brake_then_agent(agent, 0, k_only=False))
    assert discounted_return(own["rewards"], cfg.dqn.gamma) == pytest.approx(row["earned"])
    # the second-best action is never the agent's own: its branch flies another flight
    assert branches["second1_earned"] != row["earned"]


def _map(q: np.ndarray, earned: np.ndarray, episode: int = 0) -> pd.DataFrame:
    """One flight's first-decision map rows, actions in reverse order (the summary sorts)."""
    a = np.arange(147)[::-1]
    return pd.DataFrame(
        {"length": "preset", "seed": 0, "episode": episode, "failed": True}
        | {"action": a, "q": np.asarray(q, dtype=float)[a], "earned": np.asarray(earned)[a]}
    )


def test_the_first_decision_map_summary_against_its_definitions():
    from scipy import stats

    rng = np.random.default_rng(3)
    q, earned = rng.normal(size=147), rng.normal(size=147)
    own = int(np.argmax(q))
    earned[own] = np.sort(earned)[-5]  # four actions earn more than the agent's own
    earned[146] = earned.max() + 1.0  # and the best is full k thrust (level 2)
    perfect = 2.0 * q + 1.0  # what earns more is valued higher: a perfect order
    maps = pd.concat([_map(q, earned, 0), _map(q, perfect, 1)])
    got = bl.first_map_summary(maps).set_index("episode")
    assert got.loc[0, "map_rank"] == 6 and got.loc[0, "map_better"] == pytest.approx(5 / 146)
    assert got.loc[0, "map_gain"] == pytest.approx(earned[146] - earned[own])
    assert got.loc[0, "map_best_k"] == 2 and got.loc[1, "map_best_k"] == own % 3
    assert got.loc[0, "map_rho"] == pytest.approx(stats.spearmanr(q, earned).statistic)
    assert got.loc[1, "map_rank"] == 1 and got.loc[1, "map_gain"] == 0.0
    # the five that earn more, by k level (49 actions at each level, the agent's excluded)
    level, more = np.arange(147) % 3, earned > earned[own]
    for k in range(3):
        mine = level == k
        mine[own] = False
        assert got.loc[0, f"map_better_k{k}"] == pytest.approx(more[mine].sum() / mine.sum())
    assert got.loc[1, ["map_better_k0", "map_better_k1", "map_better_k2"]].sum() == 0.0
    assert got.loc[1, "map_rho"] == pytest.approx(1.0)


def test_a_broken_first_decision_map_is_refused():
    q = np.linspace(0.0, 1.0, 147)
    with pytest.raises(ValueError, match="each of the 147 actions once"):
        bl.first_map_summary(_map(q, q).iloc[1:])
    with pytest.raises(ValueError, match="finite"):
        bl.first_map_summary(_map(q, np.where(q > 0.5, np.nan, q)))


def test_the_smoke_stage_maps_every_free_fall_and_the_first_other_flights(smoke_data):
    cfg = smoke_data
    out = stages.stage_path(cfg, "bellman")
    flights = artifacts.load_records(out / "flights.npz")
    maps = bl.first_map_summary(artifacts.load_records(out / "first_map.npz"))
    key = ["length", "seed", "episode"]
    for (length, seed), grp in flights.groupby(["length", "seed"]):
        want = pd.concat([grp[grp["failed"]], grp[~grp["failed"]].head(cfg.bellman.map_others)])
        mine = maps[(maps["length"] == length) & (maps["seed"] == seed)]
        assert sorted(mine["episode"]) == sorted(want["episode"])
    # the agent's own action earns its flight's return: a rank from 1 to 147
    joined = maps.merge(flights, on=key)
    assert joined["map_rank"].between(1, 147).all() and (joined["map_gain"] >= 0).all()
    assert ((joined["map_rank"] == 1) == (joined["map_gain"] == 0)).all()
    assert (joined["map_gain"] >= joined["brake1_earned"] - joined["earned"] - 1e-9).all()


def _flights(
    ff_delta: float,
    other_delta: float,
    end_weight: float = 1e-4,
    gap: float = 0.15,
    brake_gain: float = 0.1,
    coast_gain: float = -0.1,
) -> pd.DataFrame:
    """Two agents' flight rows, ten free falls and one other flight each, with a steady
    residual of ``ff_delta`` on the free falls and ``other_delta`` on the other flights
    (150 and 330 steps); on the free falls an action gap ``gap`` to braking at the first
    state, braking there earning ``brake_gain`` more than the agent's own action and
    coasting ``coast_gain`` more."""
    gamma, rows = 0.926, []
    for seed in (0, 1):
        for failed, d, n, copies in ((True, ff_delta, 150, 10), (False, other_delta, 330, 1)):
            over = d * (1 - gamma**n) / (1 - gamma)
            earned = -8.0 - over
            row = (
                {"length": "preset", "seed": seed, "failed": failed, "over": over}
                | {"over_horizon": 0.6 * over, "delta_mean": d, "delta_abs": abs(d)}
                | {"steady": over, "end_weight": end_weight if failed else 0.0, "q0": -8.0}
                | {"earned": earned, "vk_start": -88.0, "vk_window": -85.0, "steps": n}
                | {"k_gap_horizon": gap if failed else 0.01, "k_top_horizon": 0.1}
                | {"brake1_gap": gap if failed else 0.05, "k_brake1_gap": gap}
                | {"brake1_earned": earned + (brake_gain if failed else -0.2)}
                | {"k_brake1_earned": earned + (brake_gain if failed else 0.0)}
                | {"coast1_gap": 0.3, "coast1_earned": earned + coast_gain}
                | {"second1_gap": 0.01, "second1_earned": earned + 0.001}
            )
            rows += [row] * copies
    return pd.DataFrame(rows)


def test_the_first_decision_flown_each_way():
    f = bl.first_decision(_flights(0.25, 0.02))
    falls = f[f["failed"]]
    np.testing.assert_allclose(falls["brake1_gain"], 0.1)
    # Q(s_0, braking) = q0 - gap; its over-estimate is the agent's less gap and gain
    np.testing.assert_allclose(falls["brake1_over"], falls["over"] - 0.15 - 0.1)
    assert falls["brake1_wins"].all() and falls["k_brake1_wins"].all()
    assert not falls["coast1_wins"].any() and falls["second1_wins"].all()
    # valued equal (gap 0: the agent brakes itself) or earning less: not a wrong ranking
    same = bl.first_decision(_flights(0.25, 0.02, gap=0.0))
    assert not same["brake1_wins"].any() and not same.loc[same["failed"], "brake1_differs"].any()
    assert not bl.first_decision(_flights(0.25, 0.02, brake_gain=-0.1))["brake1_wins"].any()


def test_the_reading_follows_its_rules():
    from lander.book.report import bellman_reading as S

    assert "**By the rules, the learnt Q-function does not misjudge" in S.bellman_sentence(
        _flights(0.25, 0.02), 0.926
    )
    # the same residual on the other flights, or a ground within the horizon: no reading
    for flights in (_flights(0.25, 0.3), _flights(0.25, 0.02, end_weight=0.5)):
        text = S.bellman_sentence(flights, 0.926)
        assert "do not single out the descent itself" in text
        assert "do not single out" in S.bellman_short(flights)
    # braking at the first state earns more in 20 of 20 free falls: ranked wrongly
    wrong = "**By the rules, the Q-function ranks the first decision of a free fall wrongly"
    assert wrong in S.bellman_sentence(_flights(0.25, 0.02), 0.926)
    assert "on 20 of 20 (100 %; 95 %" in S.bellman_sentence(_flights(0.25, 0.02), 0.926)
    assert "ranks the first decision wrongly" in S.bellman_short(_flights(0.25, 0.02))
    # braking wins, but so does the opposite change: a perturbation, not a wrong ranking
    perturbed = _flights(0.25, 0.02, coast_gain=0.1)
    for right in (_flights(0.25, 0.02, brake_gain=-0.1), _flights(0.25, 0.02, gap=0.0), perturbed):
        assert "not shown to be ranked wrongly" in S.bellman_sentence(right, 0.926)
        assert "ranks the first decision wrongly" not in S.bellman_short(right)


def test_verify_re_flies_shipped_flights_and_catches_a_changed_value(smoke_data, monkeypatch):
    from lander.pipeline import kernels as kn
    from lander.pipeline import verify

    real = artifacts.load_records
    made_on = verify.stage_kernels(smoke_data, "bellman")  # the kind the smoke data ran on
    assert made_on is not None
    other = kn.Kernels("OTHER", "OTHER", ("OTHER",), "another CPU")
    ok, msg = verify.verify_bellman(smoke_data, here=made_on)  # compared exactly
    assert ok is True and "values identical" in msg, msg

    # one value nudged by one ulp, in the flights or in the first-decision map: caught on
    # the record's own kernels, reported (and passed) on other kernels; nudged by a
    # relative 1e-9: caught on any
    for name, column in (("flights.npz", "over"), ("first_map.npz", "earned")):
        said = column if name == "flights.npz" else f"map {column}"

        def nudged(path, name=name, column=column, how=None):
            df = real(path)
            if path.parent.name == "bellman" and path.name == name:
                df[column] = how(df[column].to_numpy())
            return df

        def one_ulp(x):
            return np.nextafter(x, np.inf)

        def relative(x):
            return x * (1 + 1e-9) + 1e-300

        monkeypatch.setattr(verify.artifacts, "load_records", lambda p: nudged(p, how=one_ulp))
        ok, msg = verify.verify_bellman(smoke_data, here=made_on)
        assert ok is False and said in msg, msg
        ok, msg = verify.verify_bellman(smoke_data, here=other)
        assert ok is True and "values differ" in msg and "here another CPU" in msg, msg
        monkeypatch.setattr(verify.artifacts, "load_records", lambda p: nudged(p, how=relative))
        for here in (made_on, other):
            ok, msg = verify.verify_bellman(smoke_data, here=here)
            assert ok is False and said in msg, msg
        monkeypatch.setattr(verify.artifacts, "load_records", real)


def test_chapter_9_s_closing_row_states_the_first_decision_only_when_ranked_wrongly():
    from lander.book.report import sensitivity_findings as S

    objective = {"k": 9, "n": 10, "agents": 2, "q_bias": 2.5, "verdict": "Q-function fails"}
    wrong = S.closing_row({"objective": objective, "bellman": _flights(0.25, 0.02)})
    assert "earns more in 20 of 20" in wrong["ours"]
    assert "ranks the first decision wrongly" in wrong["cause"]
    right = S.closing_row({"objective": objective, "bellman": _flights(0.25, 0.02, coast_gain=0.1)})
    assert "first decision" not in right["ours"] + right["cause"]
    assert "learnt Q-function" in right["cause"]


def test_the_first_decision_map_reading():
    from lander.book.report import bellman_reading as S

    rng = np.random.default_rng(5)
    rows = []
    for failed, episodes in ((True, range(4)), (False, range(4, 6))):
        for ep in episodes:
            q = rng.normal(size=147)
            # on a free fall k-braking (level 2) earns most; elsewhere the agent's own action
            earned = q.copy() if not failed else np.where(np.arange(147) % 3 == 2, 5.0, 0.0)
            rows.append(_map(q, earned + 1e-3 * np.arange(147), ep).assign(failed=failed))
    summary = bl.first_map_summary(pd.concat(rows))
    f = S.first_map_facts(summary)
    assert f["ff"]["n"] == 4 and f["other"]["n"] == 2 and f["other"]["own_best"] == "100 %"
    assert f["ff"]["best_brakes"] == "100 %" and f["other"]["rho"] == "1.00"
    text = S.first_map_sentence(summary, 10)
    assert "is the best on 100 %" in text and "up to 10 other flights" in text
    assert S.first_map_facts(summary[summary["failed"]]) is None
    short = S.first_map_short(summary)
    assert f"ranks {f['ff']['rank']} of 147" in short and "(the best on 100 %)" in short
    assert S.first_map_short(summary[summary["failed"]]) == ""
    assert "needs both" in S.first_map_sentence(summary[~summary["failed"]], 10)
