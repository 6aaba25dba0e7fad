"""The gap analysis (chapter 9): the free-fall rule, rates and intervals, which variables
matter, the bound a published SD puts on free falls, eqs 19-24 at touchdown, and the
stage's flights and its reading of the paper-length seeds."""

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from lander import artifacts
from lander.analysis import gap_stats as ga
from lander.config import EnvConfig, load_config
from lander.hashing import section_hash
from lander.sim import dynamics as dyn
from lander.sim.env import MarsLanderEnv, action_to_thrust, thrust_to_action

# ---------------------------------------------------------------------------------------
# The rule, rates and intervals
# ---------------------------------------------------------------------------------------


def test_free_fall_is_a_final_k_velocity_below_the_threshold():
    kv = np.array([-80.0, -10.0, -10.0001, -1.9, 3.0, np.nan])
    assert ga.free_fall(kv, -10.0).tolist() == [True, False, True, False, False, False]


def test_wilson_interval_matches_the_hand_computation():
    z2 = stats.norm.ppf(0.975) ** 2
    lo, hi = ga.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(z2 / (10 + z2))  # k = 0: [0, z^2 / (n + z^2)]
    lo, hi = ga.wilson_interval(5, 10)  # the textbook 5 / 10: (0.2366, 0.7634)
    assert (round(float(lo), 4), round(float(hi), 4)) == (0.2366, 0.7634)
    lo, hi = ga.wilson_interval(np.array([0, 3]), np.array([0, 3]))
    assert np.isnan(lo[0]) and hi[1] == 1.0
    with pytest.raises(ValueError):
        ga.wilson_interval(4, 3)


def test_rate_by_bins_counts_every_value_once_the_last_bin_closed():
    x = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.0])
    failed = np.array([True, False, True, True, False, True])
    t = ga.rate_by_bins(x, failed, ga.bin_edges(0.0, 2.0, 2))
    assert t["n"].tolist() == [2, 4] and t["k"].tolist() == [1, 3]
    assert t["rate"].tolist() == [0.5, 0.75] and (t["low"] <= t["rate"]).all()
    g = ga.rate_grid(x, x, failed, [0, 1, 2], [0, 1, 2])
    assert g["n"].tolist() == [2, 0, 0, 4] and g["k"].sum() == failed.sum()
    assert np.isnan(g["rate"].iloc[1])


def test_window_rates_and_their_means():
    failed = np.array([1, 0, 0, 1, 1, 1, 0], dtype=bool)
    eps = np.arange(7.0)
    w = ga.window_rates(failed, 3, means={"epsilon": eps})
    assert w["start"].tolist() == [0, 3, 6] and w["stop"].tolist() == [3, 6, 7]
    assert w["k"].tolist() == [1, 3, 0] and w["n"].tolist() == [3, 3, 1]
    assert w["epsilon"].tolist() == [1.0, 4.0, 6.0]


# ---------------------------------------------------------------------------------------
# Which variables matter
# ---------------------------------------------------------------------------------------


def test_auc_is_the_mann_whitney_probability():
    rng = np.random.default_rng(1)
    x = rng.normal(size=60)
    failed = rng.random(60) < 0.3
    u = stats.mannwhitneyu(x[failed], x[~failed]).statistic
    assert ga.auc(x, failed) == pytest.approx(u / (failed.sum() * (~failed).sum()))
    assert ga.auc([1, 2, 3, 4], [False, False, True, True]) == 1.0
    assert ga.auc([1, 2, 3, 4], [True, True, False, False]) == 0.0
    assert ga.auc([5, 5, 5, 5], [True, False, True, False]) == 0.5
    assert math.isnan(ga.auc([1, 2], [False, False]))


def test_the_variable_that_decides_the_free_fall_ranks_first():
    rng = np.random.default_rng(2)
    states = rng.uniform(size=(300, 6))
    failed = states[:, 3] < 0.15  # only v_i matters
    imp = ga.variable_importance(states, failed, np.random.default_rng(0), n_resamples=200)
    first = imp.iloc[0]
    assert first["variable"] == "v_i" and first["direction"] == "lower"
    assert first["separation"] == 1.0 and first["low"] <= first["auc"] <= first["high"]
    assert (imp["separation"].iloc[1:] < 0.3).all()
    out = ga.initial_state_rates(states, failed, [0] * 6, [1] * 6, 4, np.random.default_rng(0))
    assert out["top_variables"][0] == "v_i" and out["grid"]["x"] == "v_i"
    assert [r["k"] for r in out["bins"]["v_i"]][0] == failed.sum()


def test_the_failure_region_is_the_worst_bin_of_the_best_predictor():
    rng = np.random.default_rng(4)
    states = rng.uniform(size=(400, 6))
    failed = (states[:, 5] > 0.75) & (rng.random(400) < 0.6)  # v_k's top quarter
    rates = ga.initial_state_rates(states, failed, [0] * 6, [1] * 6, 4, rng)
    region = ga.failure_region(rates)
    assert region == {"variable": "v_k", "low": 0.75, "high": 1.0, "closed": True}
    inside = ga.in_region(states, region)
    assert inside.sum() == rates["bins"]["v_k"][-1]["n"] and (failed <= inside).all()
    open_bin = {"variable": "x_i", "low": 0.0, "high": 0.5, "closed": False}
    assert ga.in_region(np.array([[0.5] * 6, [0.0] * 6]), open_bin).tolist() == [False, True]


# ---------------------------------------------------------------------------------------
# The bound a published median and SD put on free falls
# ---------------------------------------------------------------------------------------


def test_sd_lower_bound_matches_the_hand_computation_and_its_sample():
    # 500 episodes, median -0.84 m/s, one at -10 m/s: SS = 1 x 250 / 251 x 9.16^2
    assert ga.sd_lower_bound(1, -10.0, -0.84, 500) == pytest.approx(
        9.16 * math.sqrt(250 / 251 / 499)
    )
    # the sample of the relaxation that attains it (1 at -10, 250 at the median, 249 at
    # the mean): half its values are >= the median, as in any sample with that median
    mean = (-10.0 + 250 * -0.84) / 251
    sample = np.array([-10.0] + [-0.84] * 250 + [mean] * 249)
    assert (sample >= -0.84).sum() == 250
    assert np.std(sample, ddof=1) == pytest.approx(ga.sd_lower_bound(1, -10.0, -0.84, 500))


def test_no_sample_beats_the_bound():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n, k = 40, int(rng.integers(1, 15))
        rest = rng.normal(-1.0, rng.uniform(0.01, 3.0), n - k)
        sample = np.concatenate([rng.uniform(-90, -10, k), rest])
        med = float(np.median(sample))
        if med <= -10:
            continue
        assert np.std(sample, ddof=1) >= ga.sd_lower_bound(k, -10.0, med, n) - 1e-12


def test_max_count_below_of_table_5():
    # Table 5's pretrained row (median -0.84, SD 0.56, 500 episodes): at most one episode
    # at or below -10 m/s (two need an SD of at least 0.578)
    assert ga.max_count_below(-10.0, -0.84, 0.56, 500) == 1
    assert ga.sd_lower_bound(2, -10.0, -0.84, 500) > 0.56
    assert ga.max_count_below(-10.0, -0.84, 0.40, 500) == 0
    bounds = ga.paper_free_fall_bounds(
        -10.0, {"T": {"row": {"k_velocity": (-0.84, 0.56)}, "low": {"k_velocity": (-20, 1)}}}, 500
    )
    assert bounds == {"T: row": 1}


# ---------------------------------------------------------------------------------------
# Eqs 19-24 at touchdown
# ---------------------------------------------------------------------------------------


def test_target_following_speed_is_its_own_target():
    env = EnvConfig()
    kw = dyn.target_velocity_args(env)
    for h in (0.01, 1.0, 5.0, 14.99, 15.01, 40.0, 300.0):
        u = ga.target_following_speed(h, env)
        vt = dyn.target_velocity((0.0, 0.0, h), (0.0, 0.0, -u), dyn.SCALAR_OPS, **kw)
        assert vt[0] == 0.0 and vt[1] == 0.0 and vt[2] == pytest.approx(-u, abs=1e-9)
        c = 2.0 if h > env.switch_altitude else 1.0
        assert u > c


def test_target_following_speed_matches_the_hand_computation():
    env = EnvConfig()
    # just below the switch altitude: u = 70 (1 - exp(-15 / (100 (u - 1)))), solved by
    # hand to 3.7353 m/s; near the ground u = 1 + h / (100 ln(70 / 69)) to first order
    u15 = ga.target_following_speed(15.0, env)
    assert u15 == pytest.approx(3.7353, abs=1e-4)
    assert u15 == pytest.approx(70 * (1 - math.exp(-15 / (100 * (u15 - 1)))), abs=1e-9)
    h = 1e-3
    assert ga.target_following_speed(h, env) == pytest.approx(
        1 + h / (100 * math.log(70 / 69)), abs=1e-6
    )
    assert ga.target_following_slope(env) == pytest.approx(1 / (100 * math.log(70 / 69)))


def test_the_target_lands_at_the_low_offset_of_eq_23():
    env = EnvConfig()
    assert ga.target_following_touchdown(env) == -1.0
    assert ga.target_following_speed(1e-8, env) == pytest.approx(1.0, abs=1e-7)
    slow = replace(env, v_hat_offset_low=-0.5)
    assert ga.target_following_touchdown(slow) == -0.5
    assert ga.target_following_speed(1e-8, slow) == pytest.approx(0.5, abs=1e-7)
    with pytest.raises(ValueError):
        ga.target_following_speed(0.0, env)


def test_crossing_values_interpolate_at_the_gate():
    h = np.array([30.0, 20.0, 10.0, 0.0])
    v = np.array([-6.0, -4.0, -2.0, -1.0])
    out = ga.crossing_values(h, v, (15.0, 10.0, 40.0, -1.0))
    assert out[0] == pytest.approx(-3.0) and out[1] == -2.0 and out[2] == -6.0
    assert np.isnan(out[3])


def test_lateral_fuel_integrates_the_lateral_mass_flow_of_eq_17():
    env_cfg = EnvConfig()
    isp_g0 = env_cfg.isp * env_cfg.g0
    env = MarsLanderEnv(config=env_cfg)
    _, info = env.reset(seed=3)
    mass, thrusts = [info["state"][6]], []
    rng = np.random.default_rng(0)
    done = False
    while not done:  # random actions, to the ground or the time limit
        a = int(rng.integers(0, 147))
        _, _, term, trunc, info = env.step(a)
        mass.append(info["state"][6])
        thrusts.append(action_to_thrust(a))
        done = term or trunc
    f = np.abs(np.array(thrusts))
    # every full step: (|F_i| + |F_j|) dt / (I_sp g_0), the last step's share of its drop
    full = (f[:-1, 0] + f[:-1, 1]).sum() * env_cfg.dt / isp_g0
    last = (mass[-2] - mass[-1]) * (f[-1, 0] + f[-1, 1]) / f[-1].sum()
    assert ga.lateral_fuel(mass, thrusts) == pytest.approx(full + last, rel=1e-9)
    assert 0 < ga.lateral_fuel(mass, thrusts) < mass[0] - mass[-1]
    assert ga.lateral_fuel([10.0, 10.0], [[0.0, 0.0, 0.0]]) == 0.0
    with pytest.raises(ValueError):
        ga.lateral_fuel(mass[:-1], thrusts)


def test_the_target_tracker_asks_for_the_target_within_one_step_at_gain_one_over_dt():
    from lander.demos.tracking import velocity_tracker
    from lander.sim.env import thrust_to_action

    env_cfg = EnvConfig()
    state = np.array([500.0, -200.0, 1500.0, -20.0, 5.0, -40.0, 1900.0])
    vt = np.array(dyn.target_velocity(state[:3], state[3:6], dyn.SCALAR_OPS))
    # the demand that brings v to v_targ in dt under gravity alone, per axis, by hand
    demand = state[6] * ((vt - state[3:6]) / env_cfg.dt - np.array([0, 0, env_cfg.gravity]))
    demand = np.clip(demand, [-1e4, -1e4, 0.0], [1e4, 1e4, 1.3e4])
    nearest = velocity_tracker(env_cfg, 1 / env_cfg.dt, carry=False)
    assert nearest(0.0, state) == thrust_to_action(demand)
    # with the carry, the mean thrust at a held state tends to an unsaturated demand
    soft = velocity_tracker(env_cfg, 0.05, carry=True)
    want = state[6] * (0.05 * (vt - state[3:6]) - np.array([0, 0, env_cfg.gravity]))
    assert np.all(np.abs(want) < [1e4, 1e4, 1.3e4]) and want[2] > 0
    mean = np.mean([action_to_thrust(soft(0.0, state)) for _ in range(4000)], axis=0)
    assert mean == pytest.approx(want, abs=5.0)


# ---------------------------------------------------------------------------------------
# Kinematics and actions
# ---------------------------------------------------------------------------------------


def test_stopping_margin_against_an_integration_of_eqs_15_17():
    env = EnvConfig()
    state = (0.0, 0.0, 900.0, 0.0, 0.0, -70.0, 1900.0)
    m = ga.stopping_margin(np.array([state]), env)[0]
    # integrate eqs 15-17 under full k thrust with the environment's RK4 until v_k = 0
    s, h = state, 1e-3
    while s[5] < 0:
        prev, s = s, dyn.rk4_step(s, (0, 0, 13_000.0), (0, 0, 0), (0, 0, 0), h, -3.72, 2060.1)
    w = -prev[5] / (s[5] - prev[5])
    assert m == pytest.approx(prev[2] + w * (s[2] - prev[2]), abs=1e-3)
    # without the mass loss it would be the constant-deceleration bound x_k - v^2 / 2a
    a = 13_000 / 1900 - 3.72
    assert 900 - 70**2 / (2 * a) < m < 900 - 70**2 / (2 * 1.2 * a)
    climbing = ga.stopping_margin(np.array([[0, 0, 100.0, 0, 0, 5.0, 2000.0]]), env)
    assert climbing[0] == 100.0
    assert ga.first_negative([3.0, 1.0, -0.5, -2.0]) == 2 and ga.first_negative([1.0]) == -1


def test_braking_action_brakes_every_axis_at_full_thrust():
    f = action_to_thrust(ga.braking_action([0, 0, 100, -30.0, 4.0, -50.0, 1800.0]))
    assert f.tolist() == [10_000.0, -10_000.0, 13_000.0]
    f = action_to_thrust(ga.braking_action([0, 0, 100, 0.0, 0.0, -5.0, 1800.0]))
    assert f.tolist() == [0.0, 0.0, 13_000.0]
    assert ga.k_levels([0, 1, 2, 73, 146]).tolist() == [0, 1, 2, 1, 2]


def test_with_k_level_changes_only_the_k_thrust():
    a = np.arange(147)
    for level, kn in [(0, 0.0), (1, 6_500.0), (ga.K_TOP, 13_000.0)]:
        f, g = action_to_thrust(a), action_to_thrust(ga.with_k_level(a, level))
        assert np.array_equal(g[:, :2], f[:, :2])  # i and j thrust kept
        assert np.all(g[:, 2] == kn)
    assert int(ga.with_k_level(73, ga.K_TOP)) == thrust_to_action((0.0, 0.0, 13_000.0))
    with pytest.raises(ValueError, match="k level"):
        ga.with_k_level(a, ga.K_TOP + 1)


def test_takeover_summary_counts_per_experiment_and_step():
    df = pd.DataFrame(
        {
            "experiment": ["takeover"] * 3 + ["k_brake"],
            "steps_before": [0, 0, 10, 0],
            "failed": [True, False, False, True],
            "landed": [False, True, True, False],
            "k_velocity": [-80.0, -1.0, -2.0, -70.0],
        }
    )
    t = ga.takeover_summary(df).set_index(["experiment", "steps_before"])
    assert t.loc[("takeover", 0), "n"] == 2 and t.loc[("takeover", 0), "free_falls"] == 1
    assert t.loc[("takeover", 10), "landed"] == 1 and t.loc[("k_brake", 0), "median_k"] == -70


# ---------------------------------------------------------------------------------------
# The stage: its place, its flights, the paper-length seeds
# ---------------------------------------------------------------------------------------


def test_the_stage_depends_on_its_section_and_nothing_depends_on_it():
    from lander.pipeline import stages

    assert "gap" in stages.STAGES
    order = list(stages.STAGES)
    assert order.index("gap") > order.index("evaluate")
    # only chapter 10's stages read it: the bellman stage (its flights) and the sensitivity
    # stage, outside the pipeline (its region)
    readers = ("bellman", "sensitivity")
    assert sorted(n for n, s in stages.ALL_STAGES.items() if "gap" in s.inputs) == list(readers)
    assert "sensitivity" not in stages.STAGES
    assert order.index("bellman") > order.index("gap")
    readers += ("gap",)
    assert all("gap" not in s.sections for n, s in stages.ALL_STAGES.items() if n not in readers)
    a = load_config("book")
    b = load_config("book", {"gap.freefall_k_velocity": -20.0})
    assert stages.stage_hash(a, "evaluate") == stages.stage_hash(b, "evaluate")
    assert stages.stage_hash(a, "gap") != stages.stage_hash(b, "gap")
    assert section_hash(a, ("env", "demos", "dqn")) == section_hash(b, ("env", "demos", "dqn"))


def test_fly_runs_its_phases_in_order_for_their_steps():
    from lander.pipeline.flights import fly

    env = MarsLanderEnv(config=EnvConfig())
    seen = []

    def const(a, tag):
        def make(state):
            return lambda obs, s, step: seen.append((tag, step)) or a

        return make

    rec = fly(env, 7, [(0, const(0, "never")), (3, const(146, "a")), (None, const(73, "b"))])
    assert rec["flown"] and [t for t, _ in seen[:4]] == ["a", "a", "a", "b"]
    assert [s for _, s in seen[:5]] == [0, 1, 2, 0, 1] and len(seen) == rec["steps"]
    again = fly(
        env, 7, [(3, lambda s: lambda *a: 146), (None, lambda s: lambda *a: 73)], trace=True
    )
    assert again["steps"] == rec["steps"] and again["k_velocity"] == rec["k_velocity"]
    assert again["states"].shape == (rec["steps"] + 1, 7) and again["actions"][:4].tolist() == [
        146,
        146,
        146,
        73,
    ]
    assert fly(env, 7, [(None, lambda s: None)]) == {"flown": False, "steps": 0}


def test_long_seeds_are_read_from_checkpoints_and_finished_seeds_unchanged(tmp_path):
    import torch

    from lander.learn.dqn import seed_config_hash
    from lander.learn.qnet import QNetwork
    from lander.pipeline.flights import GreedyAgent
    from lander.pipeline.gap_stage import long_seed_weights

    cfg = load_config("book")
    root = tmp_path
    net = QNetwork(cfg.dqn.hidden, generator=torch.Generator().manual_seed(0))
    running = root / "long" / "pretrain" / "seed_004"
    finished = root / "long" / "pretrain" / "seed_005"
    running.mkdir(parents=True)
    finished.mkdir(parents=True)
    (root / "long" / "pretrain" / "seed_006").mkdir()  # not started: skipped
    trained_under = seed_config_hash(load_config("long"))
    log = {"reward": torch.zeros(50, dtype=torch.float64), "epsilon": torch.ones(50)}
    checkpoint = {"online": net.state_dict(), "log": log, "config_hash": trained_under}
    artifacts.save_torch(running / "checkpoint.pt", checkpoint)
    before = {p: p.read_bytes() for p in (running / "checkpoint.pt",)}
    seeds, left_out = long_seed_weights(cfg, root)  # no seed finished: the running one is read
    assert sorted(seeds) == [4] and left_out == {}
    assert (seeds[4]["episode"], seeds[4]["partial"]) == (50, True)
    assert seeds[4]["planned_episodes"] == 10_000
    assert seeds[4]["sha256"] == artifacts.sha256_file(running / "checkpoint.pt")
    assert seeds[4]["file"] == "long/pretrain/seed_004/checkpoint.pt"
    artifacts.save_torch(finished / "qnet.pt", net.state_dict())
    artifacts.save_npz(finished / "log.npz", {"reward": np.zeros(80), "epsilon": np.zeros(80)})
    artifacts.save_json(finished / "seed.json", {"config_hash": trained_under})
    before[finished / "qnet.pt"] = (finished / "qnet.pt").read_bytes()
    # once one has finished, only finished seeds are compared; the running one is named
    finals, left_out = long_seed_weights(cfg, root)
    assert sorted(finals) == [5] and left_out == {4: 50}
    assert (finals[5]["episode"], finals[5]["partial"]) == (80, False)
    assert finals[5]["file"] == "long/pretrain/seed_005/qnet.pt"
    assert all(p.read_bytes() == b for p, b in before.items())  # read only
    obs = np.linspace(-1, 1, 7).astype(np.float32)
    q = GreedyAgent(seeds[4]["net"]).q(obs)
    with torch.no_grad():
        direct = net(torch.from_numpy(obs[None])).double().numpy()[0]
    assert q.shape == (147,) and np.allclose(q, direct, atol=1e-5)
    assert int(np.argmax(q)) == int(np.argmax(direct))
    # a seed trained under other settings than the long preset's is refused, not compared
    artifacts.save_torch(running / "checkpoint.pt", {**checkpoint, "config_hash": "0" * 16})
    with pytest.raises(artifacts.ArtifactError, match="other settings"):
        long_seed_weights(cfg, root)


@pytest.mark.usefixtures("smoke_data")
def test_the_smoke_stage_reproduces_the_evaluate_stage_and_says_what_it_read():
    from lander.pipeline import stages

    cfg = load_config("smoke")
    out = stages.stage_path(cfg, "gap")
    summary = artifacts.load_json(out / "summary.json")
    assert summary["reproduced"] == summary["episodes"] == cfg.evaluate.eval_episodes
    episodes = artifacts.load_records(out / "episodes.npz")
    ev = stages.load_records(cfg, "evaluate", include_diverged=True)
    pre = ev[ev["agent"] == "pretrained"].sort_values("episode")
    assert episodes["k_velocity"].tolist() == pre["k_velocity"].tolist()
    assert episodes["failed"].tolist() == ga.free_fall(pre["k_velocity"], -10.0).tolist()
    prov = artifacts.load_json(out / "provenance.json")
    assert prov["long_source"] == cfg.gap.long_source and "long_seeds" in prov
    assert sum((out / f).stat().st_size for f in prov["outputs"]) < 2_000_000


@pytest.mark.usefixtures("smoke_data")
def test_the_closing_table_sets_the_longer_seeds_against_the_shorter_either_way_round():
    """smoke (4 episodes) reads smoke-long's seeds (6) as the other length, and smoke-long
    reads smoke's: both name the 6-episode seeds the longer, as long and book will."""
    from lander.book.chapters.ch09_gap.closing import closing_rows
    from lander.pipeline import stages

    for preset in ("smoke", "smoke-long"):
        cfg = load_config(preset)
        summary = artifacts.load_json(stages.stage_path(cfg, "gap") / "summary.json")
        assert {r["length"] for r in summary["lengths"]} == {"preset", "other length"}
        row = closing_rows(summary, cfg.env.dt, 10_000).loc[
            "free falls against the training length"
        ]
        cause = row["measured cause"]
        inside = int(cause.split("per seed, ")[1].split(" of the 2 rates")[0])
        verb = "lies" if inside == 1 else "lie"
        assert f"{inside} of the 2 rates of the 6-episode seeds {verb} within" in cause
        assert "within the range of the 4-episode seeds; over its last snapshots" in cause
        assert row["status"] == "measured (comparison)"


def test_the_touchdown_row_sets_the_followers_return_beside_the_agents():
    from lander.book.chapters.ch09_gap.closing import _follower_touchdown

    fol = [
        {"median_k_velocity": -0.44, "median_reward": -13.1},
        {"median_k_velocity": -0.97, "median_reward": -14.7},
    ]
    agents = [{"median_reward_bulk": -18.6}, {"median_reward_bulk": -32.2}]
    text = _follower_touchdown({"followers": fol, "lengths": agents})
    assert "lands at -0.97 to -0.44 m/s" in text and "earns -14.7 to -13.1" in text
    assert "(the agents' flights without a free fall: -32.2 to -18.6)" in text
    assert text.endswith("above every agent's")
    better_agent = [{"median_reward_bulk": -10.0}]
    assert _follower_touchdown({"followers": fol, "lengths": better_agent}).endswith("-10.0)")
    assert _follower_touchdown({"followers": [], "lengths": agents}) == ""


def test_the_lateral_rows_grade_the_bulk_median_against_the_paper_and_compare_lengths():
    from lander.book.chapters.ch09_gap.closing import _lateral_row

    def seeds(planned, vals, partial=False):
        return [
            {
                "planned_episodes": planned,
                "partial": partial,
                "seed": i,
                "median_ij_position_bulk": v,
            }
            for i, v in enumerate(vals)
        ]

    def summary(median, low, high):
        return {
            "bulk": {
                "agent": {"ij_position": {"median": median, "low": low, "high": high, "n": 480}},
                "paper": {"ij_position": {"median": 7.39, "sd": 6.01}},
            },
            "followers": [{"median_ij_position": 0.37}, {"median_ij_position": 2.12}],
        }

    own, other = seeds(2500, [10.9, 12.0]), seeds(10_000, [3.1, 3.4])
    diff, ours, paper, cause, status = _lateral_row(
        summary(10.88, 10.04, 11.35), "ij_position", own, other, "m", running=False
    )
    assert (diff, paper, status) == ("ij-position of the bulk (median)", "7.39 m", "unexplained")
    assert ours == "10.88 m (95 % CI 10.04 to 11.35)"
    assert cause.startswith("the evaluated agent's flights end further from the site")
    assert "the 10,000-episode seeds give 3.10 m to 3.40 m" in cause
    assert (
        "the paper's 7.39 m lies within the range of our 4 seeds' medians (3.10 m to 12.00 m)"
        in cause
    )
    assert "following eqs 19-24 with the agent's actions ends at 0.37 m to 2.12 m" in cause
    closer = _lateral_row(summary(3.2, 3.0, 3.5), "ij_position", other, own, "m", running=True)
    assert closer[3].startswith("the evaluated agent's flights end closer to the site")
    assert closer[4] == "open"
    same = _lateral_row(summary(7.5, 6.9, 8.0), "ij_position", own, other, "m", running=False)
    assert same[3:] == ("none: the paper's median lies in our interval", "no difference")
    # a gap stage written before the per-seed medians were recorded: no per-seed part
    old = [{k: v for k, v in r.items() if k != "median_ij_position_bulk"} for r in own]
    text = _lateral_row(summary(10.88, 10.04, 11.35), "ij_position", old, [], "m", False)[3]
    assert "per seed" not in text and text.endswith("no experiment here tests why")


def test_ranges_apart_are_given_as_the_near_and_far_gaps_longer_against_shorter():
    from lander.book.chapters.ch09_gap.closing import _apart_text

    def rows(planned, vals):
        return [{"planned_episodes": planned, "partial": False, "f": v} for v in vals]

    short, long = rows(2500, [374.0, 394.0]), rows(10_000, [371.0, 373.0])
    text = ": the ranges do not overlap: the 10,000-episode seeds burn 1.0 to 23.0 kg less per seed"
    assert _apart_text(short, long, "f") == _apart_text(long, short, "f") == text
    more = _apart_text(rows(2500, [300.0]), rows(10_000, [310.0, 320.0]), "f")
    assert more.endswith("burn 10.0 to 20.0 kg more per seed")


def test_ranges_are_compared_per_seed_and_as_a_whole():
    rows = [{"x": 1.0}, {"x": 5.0}]
    ref = [{"x": 2.0}, {"x": 6.0}]
    assert ga.count_within_range(rows, ref, "x") == 1
    assert ga.ranges_overlap(rows, ref, "x") and ga.ranges_overlap(ref, rows, "x")
    assert not ga.ranges_overlap([{"x": 7.0}], ref, "x")
    assert ga.count_within_range([{"x": 2.0}, {"x": 6.0}], ref, "x") == 2  # ends included


def test_window_medians_take_the_kept_episodes_of_each_window_only():
    v = np.array([1.0, 9.0, 3.0, 5.0, 7.0, 2.0, 4.0])
    keep = np.array([True, False, True, False, False, True, True])
    out = ga.window_medians({"v": v}, keep, window=3)
    # windows [0,3), [3,6), [6,7): kept values {1, 3}, {2}, {4}
    assert out["v"].tolist() == [2.0, 2.0, 4.0]
    none = ga.window_medians({"v": v}, np.zeros(7, dtype=bool), window=3)
    assert none["v"].isna().all()
    assert len(ga.window_rates(keep, 3)) == len(out)  # the same windows
    with pytest.raises(ValueError):
        ga.window_medians({"v": v}, keep, window=0)


@pytest.mark.usefixtures("smoke_data")
def test_the_followers_fly_every_evaluation_episode_at_each_gain_and_quantiser():
    from lander.book.chapters.ch09_gap import followers as gfol
    from lander.pipeline import stages
    from lander.pipeline.flights import follower_rows

    cfg = load_config("smoke")
    out = stages.stage_path(cfg, "gap")
    summary = artifacts.load_json(out / "summary.json")
    rows = artifacts.load_records(out / "followers.npz")
    n = cfg.evaluate.eval_episodes
    assert len(rows) == 2 * len(cfg.gap.follower_gains) * n
    assert {(r["gain"], r["quantiser"]) for r in summary["followers"]} == {
        (g, q) for g in cfg.gap.follower_gains for q in ("carry", "nearest")
    }
    assert all(r["n"] == n for r in summary["followers"])
    assert (rows["fuel_ij"] >= 0).all() and (rows["fuel_ij"] < rows["fuel_used"]).all()
    agents = artifacts.load_records(out / "agents.npz")
    assert (agents["fuel_ij"] < agents["fuel_used"]).all()
    demos = artifacts.load_records(out / "demos.npz")
    landed = demos[demos["landed"]]
    assert len(landed) and (landed["fuel_ij"] > 0).all()
    assert (landed["fuel_ij"] < landed["fuel_used"]).all()
    assert summary["bulk"]["demos"]["fuel_ij"]["n"] == len(landed)
    # deterministic: flying them again gives the same records
    env = MarsLanderEnv(config=cfg.env)
    again = pd.DataFrame(follower_rows(env, cfg))
    assert again["fuel_used"].tolist() == rows["fuel_used"].tolist()
    table = gfol.followers_table(summary, 437.2, -0.84)
    assert len(table) == len(summary["followers"]) + len(summary["lengths"]) + 2  # demos, paper
    text = gfol.followers_text(summary, 437.2, -0.84)
    assert "kg" in text and ("within" in text or "outside" in text)
    assert gfol.follower_span({"followers": []}, 437.2) == ""


@pytest.mark.usefixtures("smoke_data")
def test_the_late_snapshots_are_flown_beside_the_final_weights():
    from lander.book.chapters.ch09_gap import figures as gf
    from lander.learn.dqn import seed_dir, snapshot_paths
    from lander.pipeline import stages

    cfg, other = load_config("smoke"), load_config("smoke-long")
    gap_dir = stages.stage_path(cfg, "gap")
    summary = artifacts.load_json(gap_dir / "summary.json")
    kept, finals = set(), set()
    for c in (cfg, other):  # this preset's seeds and the other length's (finished) ones
        for s in c.dqn.seeds:
            kept |= {(s, e) for e in snapshot_paths(seed_dir(stages.stage_path(c, "pretrain"), s))}
            finals.add((s, c.dqn.episodes))
    assert kept == {(s, c.dqn.episodes - 1) for c in (cfg, other) for s in c.dqn.seeds}
    rows = {(r["seed"], r["trained_episodes"]): r for r in summary["snapshots"]}
    assert set(rows) == kept | finals
    assert all(r["final"] == ((s, e) in finals) for (s, e), r in rows.items())
    assert {r["length"] for r in rows.values()} == {"preset", "other length"}
    assert all(r["n"] == cfg.evaluate.eval_episodes for r in rows.values())
    assert len(gf.snapshots_table(summary)) == len(rows)
    # the other length's snapshots are read only, their SHA-256 recorded
    prov = artifacts.load_json(gap_dir / "provenance.json")
    for s in other.dqn.seeds:
        shas = prov["long_seeds"][str(s)]["snapshots"]
        path = snapshot_paths(seed_dir(stages.stage_path(other, "pretrain"), s))
        assert shas == {str(e): artifacts.sha256_file(p) for e, p in path.items()}
    assert gf.snapshots_text({"snapshots": []}, -0.84, 437.2).startswith("This preset")


def test_the_bulk_figure_draws_no_density_of_nothing():
    """A smoke agent with no touchdown inside the bins gets a labelled empty entry, not a
    density of zero episodes (numpy's division warning printed into the book)."""
    import warnings

    import matplotlib.pyplot as plt

    from lander.book.chapters.ch09_gap import figures as gf

    gates = {"g15": 15.0}
    agent = pd.DataFrame({"k_velocity": [], "fuel_used": [], "vk_g15": []}, dtype=float)
    demos = pd.DataFrame({"k_velocity": [-0.8, -1.0], "fuel_used": [380.0, 390.0],
                          "vk_g15": [-2.0, -2.1]})  # fmt: skip
    target = {"speed": np.array([2.0, 0.5]), "altitude": np.array([15.0, 0.0])}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = gf.bulk_figure(
            agent,
            demos,
            target,
            gates=gates,
            paper_k=-0.9,
            paper_fuel=437.2,
            target_touchdown=-0.5,
            scale_note="test",
        )
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "agent (evaluation): none in range" in labels and "demonstrations" in labels
    plt.close(fig)
