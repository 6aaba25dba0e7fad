"""Notebook parameters are validated; the book build refuses what it cannot build."""

import numpy as np
import pytest

from lander.book import build as bookbuild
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
    from lander.config import load_config
    from lander.pipeline import stages

    monkeypatch.setattr(
        stages,
        "stage_status",
        lambda cfg, stage, root=None: {
            "stage": stage,
            "exists": False,
            "current": False,
            "reason": "missing",
        },
    )
    monkeypatch.setattr(stages, "STAGES", dict(stages.STAGES))
    ran = []
    for name in stages.STAGES:
        stages.STAGES[name] = stages.Stage(name, (), (), lambda *a, **k: ran.append(1), "stub")
    assert bookbuild.execute_notebooks(load_config("book")) == 4
    out = capsys.readouterr().out
    assert "pretrain" in out and "lander reproduce --preset book" in out
    assert "PRESET=smoke" in out and not ran


def test_executed_notebooks_keep_code_out_of_the_readers_way(tmp_path):
    import nbformat
    from IPython.display import Markdown

    from lander.book.build import tag_for_readers

    nb = nbformat.v4.new_notebook()
    empty = nbformat.v4.new_output(
        "display_data", {"text/markdown": Markdown("").data, "text/plain": "<Markdown object>"}
    )
    shown = nbformat.v4.new_output(
        "display_data", {"text/markdown": "**Preset `smoke`.**", "text/plain": "<Markdown>"}
    )
    cells = [
        nbformat.v4.new_markdown_cell("# A chapter"),
        nbformat.v4.new_code_cell('preset = "book"', metadata={"tags": ["parameters"]}),
        nbformat.v4.new_code_cell('preset = "smoke"', metadata={"tags": ["injected-parameters"]}),
        nbformat.v4.new_code_cell("cfg = notebook_setup(preset)", outputs=[shown]),
        nbformat.v4.new_code_cell("display(table)", outputs=[empty, shown]),
        nbformat.v4.new_code_cell("x = 1", metadata={"tags": ["remove-cell"]}),
    ]
    nb.cells = cells
    path = tmp_path / "nb.ipynb"
    nbformat.write(nb, str(path))
    counts = tag_for_readers(path)
    back = nbformat.read(str(path), as_version=4)
    tags = [c.metadata.get("tags", []) for c in back.cells if c.cell_type == "code"]
    assert tags == [
        ["parameters", "remove-cell"],
        ["injected-parameters", "remove-cell"],
        ["remove-input"],
        ["hide-input"],
        ["remove-cell"],
    ]
    assert counts == {"remove-cell": 3, "remove-input": 1, "hide-input": 1}
    assert back.cells[3].outputs == [shown]  # the banner stays; the empty display is gone
    assert back.cells[4].outputs == [shown]
