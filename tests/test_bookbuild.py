"""Notebook parameters are validated; the book build refuses what it cannot build."""

import numpy as np
import pytest

from lander import bookbuild
from lander.config import ConfigError


def test_unknown_or_mistyped_parameters_are_refused():
    bookbuild.validate_parameters({"preset": "smoke", "recompute": True})
    with pytest.raises(ConfigError, match="valid parameters"):
        bookbuild.validate_parameters({"presett": "smoke"})
    with pytest.raises(ConfigError, match="must be bool"):
        bookbuild.validate_parameters({"recompute": "yes"})


def test_injected_names_are_read_from_the_executed_cells():
    injected = '# Parameters\npreset = "smoke"\npresett = "smoke"\n'
    namespace = {
        "preset": "smoke",
        "recompute": False,
        "np": np,
        "N_ACTIONS": 147,  # an imported constant is not a parameter
        "In": ["", 'preset = "book"\nrecompute = False', injected],
    }
    assert bookbuild.unknown_parameters(namespace) == ["presett"]
    with pytest.raises(ConfigError, match="presett"):
        bookbuild.notebook_setup("smoke", False, namespace=namespace)
    namespace["In"][2] = '# Parameters\npreset = "smoke"\n'
    assert bookbuild.unknown_parameters(namespace) == []


def test_unknown_preset_stops_the_setup():
    with pytest.raises(ConfigError, match="valid presets"):
        bookbuild.notebook_setup("nope")


def test_every_notebook_declares_the_parameters():
    import jupytext

    sources = bookbuild.notebook_sources()
    assert len(sources) == 10
    for src in sources:
        nb = jupytext.read(src)
        assert bookbuild._declared_parameters(nb) == set(bookbuild.PARAMETERS), src.name
        assert "namespace=globals()" in src.read_text(), src.name


def test_overrides_are_refused_for_the_book():
    from lander.config import load_config

    with pytest.raises(ConfigError, match="named preset"):
        bookbuild.execute_notebooks(load_config("smoke"), overrides=["dqn.episodes=3"])


def test_heavy_presets_are_never_recomputed_silently(monkeypatch, capsys):
    from lander import experiments
    from lander.config import load_config

    monkeypatch.setattr(
        experiments,
        "stage_status",
        lambda cfg, stage, root=None: {
            "stage": stage,
            "exists": False,
            "current": False,
            "reason": "missing",
        },
    )
    monkeypatch.setattr(experiments, "STAGES", dict(experiments.STAGES))
    ran = []
    for name in experiments.STAGES:
        experiments.STAGES[name] = experiments.Stage(
            name, (), (), lambda *a, **k: ran.append(1), "stub"
        )
    assert bookbuild.execute_notebooks(load_config("book")) == 4
    out = capsys.readouterr().out
    assert "pretrain" in out and "lander reproduce --preset book" in out
    assert "PRESET=smoke" in out and not ran
