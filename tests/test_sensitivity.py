"""The sensitivity stage (chapter 10) on the smoke artifacts: complete, cached, paired with
the baseline's episodes, and its summary-only run."""

import numpy as np
import pytest

from lander import artifacts
from lander.config import load_config
from lander.pipeline import sensitivity_stage as S
from lander.pipeline import stages


def test_the_smoke_stage_is_complete_and_pairs_every_agent_with_the_same_episodes(smoke_data):
    cfg = smoke_data
    st = stages.stage_status(cfg, "sensitivity")
    assert st["current"], st["reason"]
    summary = artifacts.load_json(stages.stage_path(cfg, "sensitivity") / "summary.json")
    assert summary["missing"] == []
    agents = S.summary_rows(cfg)
    assert len(agents) == len(S.planned_tasks(cfg))
    flights = S.load_flights(cfg)
    # every agent flew the same initial states: the evaluate stage's episodes 0..N-1
    x0 = flights.pivot_table(index="episode", columns=["variant", "seed"], values="x0_3")
    assert x0.shape[0] == cfg.sensitivity.eval_episodes
    assert np.all(x0.to_numpy() == x0.to_numpy()[:, :1])


def test_the_chapter_reads_the_seeds_the_summary_lists_from_their_own_files(smoke_data):
    """No stage-wide copy of the flights or the objective test: the chapter reads the seeds
    ``summary.json`` lists, from each seed's files, and ``agents.npz`` has one row for each;
    a copy an older version left is removed by the next summary."""
    from lander.book.report.variant_records import load_length

    cfg = smoke_data
    out = stages.stage_path(cfg, "sensitivity")
    tasks = S.summary_tasks(artifacts.load_json(out / "summary.json"))
    assert sorted(tasks) == sorted(S.finished_tasks(cfg))
    x = load_length(cfg)
    agents = S.summary_rows(cfg)
    assert list(zip(agents["variant"], agents["seed"], strict=True)) == tasks
    seen = x.flights.drop_duplicates(["variant", "seed"])
    assert list(zip(seen["variant"], seen["seed"], strict=True)) == tasks
    assert len(x.flights) == len(tasks) * cfg.sensitivity.eval_episodes
    assert set(x.objective["variant"]) <= {v for v, _ in tasks}
    stale = out / "objective.npz"
    artifacts.save_records(stale, x.objective.head(1))
    S.write_summary(cfg)
    assert not stale.exists() and not (out / "flights.npz").exists()
    with pytest.raises(ValueError, match="not '<variant> seed <n>'"):
        S.summary_tasks({"finished": ["baseline 0"]})


def test_the_baseline_flights_are_the_gap_stages_flights(smoke_data):
    """Flown from the shipped weights on the same episodes, the baseline's flights equal the
    gap stage's own flights of the same seed (as chapter 9 flies them), episode by episode."""
    cfg = smoke_data
    gap = artifacts.load_records(stages.stage_path(cfg, "gap") / "agents.npz")
    mine = S.load_flights(cfg)
    seed = cfg.dqn.seeds[0]
    g = gap[(gap["seed"] == seed) & (gap["length"] == "preset")].set_index("episode")
    m = mine[(mine["variant"] == S.BASELINE) & (mine["seed"] == seed)].set_index("episode")
    common = g.index.intersection(m.index)
    assert len(common) > 0
    for col in ("reward", "k_velocity", "fuel_used", "steps"):
        np.testing.assert_array_equal(g.loc[common, col].to_numpy(), m.loc[common, col].to_numpy())


def test_a_format_bump_makes_the_finished_stage_stale(smoke_data, monkeypatch):
    """A cache format bump changes no config hash, so the provenance still matches; the
    stage asks its tasks (``finished_tasks``) and is not current, nor is what reads it."""
    from lander.pipeline.framework import status_once

    cfg = smoke_data
    monkeypatch.setattr(S, "OBJECTIVE_FORMAT", S.OBJECTIVE_FORMAT + 1)
    with status_once():
        st = stages.stage_status(cfg, "sensitivity")
        assert not st["current"]
        n = len(S.planned_tasks(cfg))
        assert st["reason"].startswith(f"{n} of {n} tasks' caches are not current")
        longer = load_config("smoke-long")  # the smoke preset whose protocol stage runs
        assert not stages.stage_status(longer, "sensitivity")["current"]
        down = stages.stage_status(longer, "protocol")
        assert not down["current"] and "input 'sensitivity' is stale" in down["reason"]
    monkeypatch.undo()
    assert stages.stage_status(cfg, "sensitivity")["current"]
    assert stages.stage_status(load_config("smoke-long"), "protocol")["current"]


def test_a_second_run_finds_everything_cached(smoke_data):
    out = S.run_sensitivity(smoke_data)
    assert out["ran"] == [] and out["summary"]["missing"] == []


def test_stop_after_zero_only_writes_the_summary(smoke_data, monkeypatch):
    cfg = load_config("smoke", {"sensitivity.variants": ["tf1_rmsprop"]})
    ran, summaries = [], []
    monkeypatch.setattr("lander.pipeline.parallel.run_tasks", lambda *a, **k: ran.append(a))
    monkeypatch.setattr(
        S,
        "write_summary",
        lambda c, root=None: (
            summaries.append(c) or {"missing": [f"{v} seed {s}" for v, s in S.planned_tasks(c)]}
        ),
    )
    out = S.run_sensitivity(cfg, stop_after=0)
    assert ran == [] and len(summaries) == 2
    assert "tf1_rmsprop seed 0" in out["summary"]["missing"] and "provenance" not in out


def test_the_findings_give_the_sd_with_and_without_the_free_falls(smoke_data):
    from lander.book.report.sensitivity_findings import findings, findings_markdown
    from lander.book.report.variant_records import load_chapter

    found = findings(smoke_data)
    lengths = load_chapter(smoke_data)
    assert [d["episodes"] for d in found["sd"]] == [x.episodes for x in lengths]
    for d in found["sd"]:
        assert d["with"][0] <= d["with"][1] and 0 <= d["away"] <= d["other"]
        if d["without"] is not None:
            assert d["without"][0] <= d["with"][1]
    text = findings_markdown(found, smoke_data.dqn.gamma)
    has_without = any(d["without"] is not None for d in found["sd"])
    assert ("Without the free falls" in text) == has_without


def test_the_findings_table_has_one_row_per_variant_with_its_own_free_falls(smoke_data):
    """Chapter 11's table: each length's baseline row, then one row per judged variant, its
    free falls per seed (from the objective test) equal to the agents' own count."""
    from lander.book.chapters.ch10_leaves_open import all_agents
    from lander.book.report.sensitivity_findings import findings, findings_table
    from lander.book.report.variant_records import load_chapter

    found = findings(smoke_data)
    table = findings_table(found)
    verdicts = found["variants"]
    assert len(table) == len(verdicts) + verdicts["episodes"].nunique()
    agents = all_agents(load_chapter(smoke_data))
    for _, r in table.iterrows():
        episodes = int(r["Length (episodes)"].replace(",", ""))
        variant = r["Variant"].split(" (")[0]
        mine = agents[(agents["episodes"] == episodes) & (agents["variant"] == variant)]
        counts = [int(k) for k in mine["ff_all_k"]]
        if variant == S.BASELINE:
            assert r["Free falls, per seed"].startswith(f"{min(counts)}-{max(counts)} of ")
        elif r["Free falls, per seed"] != "-":
            assert r["Free falls, per seed"] == ", ".join(str(k) for k in counts)
    assert findings_table(None).empty


def test_a_variants_own_demonstrations_are_made_before_its_seeds_start(smoke_data, monkeypatch):
    """Made inside the first seed's task, they held the demos stage's lock and the
    variant's other seed, finding it busy, was skipped: they are made first, once."""
    cfg = load_config(
        "smoke", {"sensitivity.variants": ["open_loop_demos"], "sensitivity.seeds": [0, 1]}
    )
    events = []
    monkeypatch.setattr(S, "variant_demos", lambda c, v, root=None: events.append(("demos", v)))
    monkeypatch.setattr(
        "lander.pipeline.parallel.run_tasks",
        lambda fn, tasks, **k: (
            events.append(("tasks", [(t["variant"], t["seed"]) for t in tasks])) or []
        ),
    )
    monkeypatch.setattr(S, "write_summary", lambda c, root=None: {"missing": ["x"]})
    S.run_sensitivity(cfg)
    assert events[0] == ("demos", "open_loop_demos") and len(events) == 2
    assert ("open_loop_demos", 0) in events[1][1] and ("open_loop_demos", 1) in events[1][1]


def test_smallest_shown_change_against_the_wilson_interval_directly():
    """The smallest count whose whole Wilson interval clears the baseline range, found by
    walking the counts one by one, independently of the function's vectorised search."""
    from lander.analysis.gap_stats import wilson_interval
    from lander.analysis.sensitivity_stats import smallest_shown_change

    rates, n = [0.144, 0.049, 0.031, 0.043], 1000
    up, down = smallest_shown_change(rates, n)
    mean = sum(rates) / 4
    k = 0
    while float(wilson_interval(k, n)[0]) <= 0.144:
        k += 1
    assert up == pytest.approx(1000 * (k / n - mean))
    j = n
    while float(wilson_interval(j, n)[1]) >= 0.031:
        j -= 1
    assert down == pytest.approx(1000 * (mean - j / n))
    assert 0 < down < 1000 * mean and up > 1000 * (0.144 - mean)
    # a baseline seed at zero free falls: no fall can clear it
    assert smallest_shown_change([0.0, 0.01], n)[1] is None
    with pytest.raises(ValueError):
        smallest_shown_change([], n)


def test_the_first_decision_map_holds_the_agents_own_flight(smoke_data):
    """Every finished agent maps its first free falls and other flights (as
    ``mapped_episodes`` picks them) with all 147 first actions; the agent's own first action
    (the argmax of the map's Q-values) earns exactly the discounted return of the agent's own
    flight, flown again here without the map's code; and on the kernels the smoke data was
    made on, the shipped map is the one flown here, bit for bit."""
    from lander.analysis.touchdown_stats import discounted_return
    from lander.learn.dqn import load_qnet, seed_dir
    from lander.pipeline import kernels
    from lander.pipeline.bellman_stage import first_decision_map
    from lander.pipeline.flights import GreedyAgent, fly_episode
    from lander.pipeline.verify import stage_kernels
    from lander.sim.env import MarsLanderEnv

    cfg = smoke_data
    first_map, flights = S.load_first_map(cfg), S.load_flights(cfg)
    assert len(first_map)
    for (variant, seed), m in first_map.groupby(["variant", "seed"]):
        own = flights[(flights["variant"] == variant) & (flights["seed"] == seed)]
        picked = S.mapped_episodes(cfg, own)
        flown = zip(m["episode"], m["failed"], strict=True)
        assert sorted({(int(e), bool(f)) for e, f in flown}) == picked
        assert (m.groupby("episode")["action"].nunique() == 147).all()
    variant, seed = S.finished_tasks(cfg)[0]
    qnet = seed_dir(stages.stage_path(cfg, "pretrain"), seed) / "qnet.pt"
    assert variant == S.BASELINE
    agent, env = GreedyAgent(load_qnet(qnet, cfg.dqn.hidden)), MarsLanderEnv(config=cfg.env)
    m = first_map[(first_map["variant"] == variant) & (first_map["seed"] == seed)]
    ep = int(m["episode"].iloc[0])
    q, earned = first_decision_map(env, cfg, agent, ep)
    _, rewards = fly_episode(env, cfg, ep, lambda s: agent)
    assert earned[int(np.argmax(q))] == discounted_return(rewards, cfg.dqn.gamma)
    if kernels.is_exact(stage_kernels(cfg, "sensitivity"), kernels.this_machine()):
        one = m[m["episode"] == ep].sort_values("action")
        np.testing.assert_array_equal(one["q"].to_numpy(), q)
        np.testing.assert_array_equal(one["earned"].to_numpy(), [earned[a] for a in range(147)])


def _mapped(variant, seed, better):
    """A synthetic first-decision map of one free fall: the agent's own first action is
    action 0 (the largest Q), and ``better`` actions (1 .. better) earn more than it."""
    import pandas as pd

    a = np.arange(147)
    earned = np.where(a == 0, 0.0, np.where(a <= better, 1.0, -1.0))
    return pd.DataFrame(
        {"variant": variant, "seed": seed, "episode": 0, "failed": True, "action": a}
        | {"q": -a.astype(float), "earned": earned}
    )


def _length(first_map, missing=()):
    import pandas as pd

    from lander.analysis.bellman_stats import first_map_summary
    from lander.book.report.variant_records import LengthRecords

    empty = pd.DataFrame()
    return LengthRecords(
        preset="book",
        episodes=2500,
        summary={"missing": list(missing)},
        agents=empty,
        flights=empty,
        objective=empty,
        curves=empty,
        complete=not missing,
        first_map=first_map_summary(pd.concat(first_map, ignore_index=True)),
    )


def test_each_variants_first_decision_is_judged_against_the_baseline_seeds():
    import pandas as pd

    from lander.book.report.first_decision import first_decision_sentence, first_decision_table

    maps = [_mapped("baseline", 0, 10), _mapped("baseline", 1, 20)]
    maps += [_mapped("worse", 0, 50), _mapped("worse", 1, 60)]  # both seeds beyond the range
    maps += [_mapped("same", 0, 10), _mapped("same", 1, 20)]  # the baseline's own numbers
    maps += [_mapped("split", 0, 5), _mapped("split", 1, 60)]  # one seed on each side
    maps += [_mapped("running", 0, 90)]
    t = first_decision_table([_length(maps, missing=["running seed 1"])]).set_index("variant")
    assert t.loc["worse", "own first action's rank of 147 (median)"] == "51, 61"
    assert t.loc["baseline", "own first action's rank of 147 (median)"] == "11, 21"
    assert t.index[0] == "baseline" and t.loc["baseline", "seeds"] == "0, 1"
    assert "its own first action ranks worse" in t.loc["worse", "verdict"]
    assert t.loc["same", "verdict"] == "nothing measurable"
    assert "rank" not in t.loc["split", "verdict"]
    assert t.loc["running", "verdict"].startswith("not yet judged (seed 1")
    said = first_decision_sentence(t.reset_index())
    assert "Of 3 variants judged" in said and "worse (2,500): its own first action" in said
    assert "the other 2 move none" in said and "ranks better than every" not in said
    # a variant ranking better, with and without a lower free-fall rate of its own
    maps += [_mapped("better", 0, 1), _mapped("better", 1, 2)]
    t = first_decision_table([_length(maps, missing=["running seed 1"])])
    verdicts = pd.DataFrame(
        {"episodes": [2500], "variant": ["better"], "verdict": ["moves free fall down"]}
    )
    assert "better (2,500) also lower the free-fall rate" in first_decision_sentence(t, verdicts)
    verdicts["verdict"] = "nothing measurable"
    assert "none lowers the free-fall rate" in first_decision_sentence(t, verdicts)
    # the headline of the intro and chapter 11 says the same in one sentence
    from lander.book.report.sensitivity_findings import headline_markdown

    base = [{"episodes": 2500, "seeds": 2, "n": 1000, "low": 30, "high": 60}]
    verdicts["smallest shown change"] = "+99 or -47 per 1,000"
    found = {"baseline_free_falls": base, "variants": verdicts, "first_decision": t}
    assert (
        "the agents of better (2,500) rank their own first action better than every "
        "baseline seed's; none of them lowers the free-fall rate." in headline_markdown(found)
    )
    assert "147 first actions" not in headline_markdown({**found, "first_decision": t[:0]})
    assert first_decision_table([]).empty


def test_the_stand_in_stage_ships_what_the_stand_in_measures(smoke_data):
    """The stand-in stage's rows: every network, loop order and stand-in on each minibatch,
    and its first minibatch equal to a fresh measurement (the stage computes nothing the
    chapter does not read)."""
    from lander.pipeline.stand_in_stage import (
        FIDELITY_BATCHES,
        load_fidelity,
        stand_in_fidelity_rows,
    )

    rows = load_fidelity(smoke_data)
    assert sorted(rows["minibatch"].unique()) == list(range(FIDELITY_BATCHES))
    assert rows.groupby(["network", "loop order", "stand-in"]).size().eq(FIDELITY_BATCHES).all()
    again = stand_in_fidelity_rows(smoke_data, batches=1)
    first = rows[rows["minibatch"] == 0].reset_index(drop=True)
    np.testing.assert_allclose(first["cosine"], again["cosine"], rtol=1e-12)
    assert (rows["cosine"].abs() <= 1 + 1e-12).all() and (rows["length_ratio"] > 0).all()


def test_the_baselines_first_decision_map_is_the_bellman_stages(smoke_data):
    """The sensitivity stage maps the preset's own seeds on the same episodes as the bellman
    stage maps them (one code path, two stages): every flight both map holds the same 147
    Q-values and returns, bit for bit."""
    import pandas as pd

    cfg = smoke_data
    bell = artifacts.load_records(stages.stage_path(cfg, "bellman") / "first_map.npz")
    bell = bell[bell["length"] == "preset"].drop(columns="length")
    mine = S.load_first_map(cfg)
    mine = mine[mine["variant"] == S.BASELINE].drop(columns="variant")
    keys = ["seed", "episode", "action"]
    both = pd.merge(mine, bell, on=keys, suffixes=("", "_bellman"))
    assert both["episode"].nunique() >= 1 and len(both) % 147 == 0
    for col in ("failed", "q", "earned"):
        np.testing.assert_array_equal(both[col].to_numpy(), both[f"{col}_bellman"].to_numpy())
