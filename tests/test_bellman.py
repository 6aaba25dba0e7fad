"""Eq 1's residual along a flight (chapter 10): the telescoping identity against the
discounted return computed on its own, a steady residual against its closed form, and the
bellman stage on the smoke artifacts."""

import numpy as np
import pandas as pd
import pytest

from lander import artifacts
from lander.analysis import bellman as bl
from lander.analysis.touchdown import discounted_return
from lander.learn.dqn import seed_dir
from lander.pipeline import bellman as B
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
        for s, f in flights.items()
        for t in range(4)
    ]
    pooled = bl.step_profile(pd.DataFrame(rows))
    every = np.vstack(list(flights.values()))
    np.testing.assert_allclose(pooled["delta"], every.mean(axis=0))
    np.testing.assert_allclose(pooled["vk"], -every.mean(axis=0))
    assert list(pooled["n"]) == [8] * 4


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


def test_a_flight_that_ends_otherwise_than_the_gap_stage_recorded_is_refused(smoke_data):
    cfg = smoke_data
    gap = artifacts.load_records(stages.stage_path(cfg, "gap") / "agents.npz")
    seed = cfg.dqn.seeds[0]
    row = gap[(gap["length"] == "preset") & (gap["seed"] == seed)].iloc[0]
    want = {k: row[k] for k in ("episode", "failed", "reward", "steps", "k_velocity")}
    path = str(seed_dir(stages.stage_path(cfg, "pretrain"), seed) / "qnet.pt")
    labels = {"length": "preset", "seed": seed}
    rows, profile = B.bellman_task(cfg, labels, [want], path=path)
    assert len(rows) == 1 and len(profile) >= 1
    with pytest.raises(artifacts.ArtifactError, match="another end"):
        B.bellman_task(cfg, labels, [{**want, "reward": want["reward"] + 1.0}], path=path)


def _flights(ff_delta: float, other_delta: float, end_weight: float = 1e-4) -> pd.DataFrame:
    """Two agents' flight rows with a steady residual of ``ff_delta`` on their free falls
    and ``other_delta`` on the other flights (150 and 330 steps)."""
    gamma, rows = 0.926, []
    for seed in (0, 1):
        for failed, d, n in ((True, ff_delta, 150), (False, other_delta, 330)):
            over = d * (1 - gamma**n) / (1 - gamma)
            rows.append(
                {"length": "preset", "seed": seed, "failed": failed, "over": over}
                | {"over_horizon": 0.6 * over, "delta_mean": d, "delta_abs": abs(d)}
                | {"steady": over, "end_weight": end_weight if failed else 0.0, "q0": -8.0}
                | {"earned": -8.0 - over, "vk_start": -88.0, "vk_window": -85.0, "steps": n}
            )
    return pd.DataFrame(rows)


def test_the_reading_follows_its_rules():
    from lander.book.report import sensitivity as S

    assert "**By the rules, the learnt Q-function does not misjudge" in S.bellman_sentence(
        _flights(0.25, 0.02), 0.926
    )
    # the same residual on the other flights, or a ground within the horizon: no reading
    for flights in (_flights(0.25, 0.3), _flights(0.25, 0.02, end_weight=0.5)):
        text = S.bellman_sentence(flights, 0.926)
        assert "do not single out the descent itself" in text
        assert "do not single out" in S.bellman_short(flights)


def test_verify_re_flies_shipped_flights_and_catches_a_changed_value(smoke_data, monkeypatch):
    from lander.pipeline import verify

    ok, msg = verify.verify_bellman(smoke_data)
    assert ok is True, msg
    real = artifacts.load_records

    def nudged(path):
        df = real(path)
        if path.parent.name == "bellman" and path.name == "flights.npz":
            df["over"] = np.nextafter(df["over"].to_numpy(), np.inf)
        return df

    monkeypatch.setattr(verify.artifacts, "load_records", nudged)
    ok, msg = verify.verify_bellman(smoke_data)
    assert ok is False and "over" in msg
