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
    import yaml

    sources = bookbuild.notebook_sources()
    # every notebook is a chapter of the book, and every chapter a notebook
    toc = yaml.safe_load((bookbuild.BOOK_DIR / "_toc.yml").read_text())
    chapters = {c["file"].removeprefix("notebooks/") for c in toc["chapters"]}
    assert {s.stem for s in sources} == chapters and len(sources) >= 10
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


def _shown(src) -> list[tuple[str, object]]:
    """(function, name) of every table and figure a notebook shows, from its source."""
    import ast

    calls = []
    for node in ast.walk(ast.parse(src.read_text())):
        if isinstance(node, ast.Call):
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if fname in ("show", "show_beside", "show_report"):
                kw = {k.arg: k.value for k in node.keywords}
                assert "name" in kw, f"{src.name}: a {fname} call has no data file name"
                calls.append((fname, getattr(kw["name"], "value", "<computed>")))
    return calls


def test_every_table_and_figure_names_its_data_file_once():
    """Each show / show_beside / show_report / plots.show of every notebook names its CSV
    with a literal (so the file name is the same in every build), each name once per
    chapter; only a method schematic has none (name=None)."""
    for src in bookbuild.notebook_sources():
        names = [n for _, n in _shown(src) if n is not None]
        assert all(isinstance(n, str) for n in names), src.name
        assert len(names) == len(set(names)), f"{src.name}: a data file name used twice"


def test_the_report_and_provenance_chapters_share_one_setup(monkeypatch):
    """Chapters 9 and 10 read every stage through build.report_setup, not a stage list of
    their own."""
    import IPython.display

    from lander.config import load_config
    from lander.pipeline import stages

    for stem in ("11_report", "12_provenance"):
        text = (bookbuild.NOTEBOOK_DIR / f"{stem}.py").read_text()
        assert "report_setup(preset, recompute, namespace=globals())" in text, stem
        assert "notebook_setup" not in text and '"trajectory",' not in text, stem
    seen, shown = [], []
    monkeypatch.setattr(
        bookbuild, "notebook_setup", lambda p, r, st, ns: seen.append(st) or load_config(p)
    )
    monkeypatch.setattr(IPython.display, "display", shown.append)
    cfg = bookbuild.report_setup("smoke", namespace={})
    assert seen == [tuple(stages.STAGES)] and cfg.preset == "smoke"
    assert "Preset `smoke`" in shown[0].data


def test_every_chapter_opens_with_one_setup_call(monkeypatch):
    """Chapters 1-10 open with build.chapter_setup: the stages they read, the banner shown,
    and their caption function with the preset and scale note filled in."""
    import IPython.display

    from lander.book.kit import figure_base
    from lander.config import load_config

    for path in sorted(bookbuild.NOTEBOOK_DIR.glob("[01][0-9]_*.py")):
        if path.stem[:2] in ("11", "12", "13"):
            continue
        text = path.read_text()
        assert text.count("chapter_setup(") == 1 and "notebook_setup" not in text, path.stem
        assert "scale_banner" not in text and "partial(" not in text, path.stem
    seen, shown = [], []
    monkeypatch.setattr(
        bookbuild, "notebook_setup", lambda p, r, st, ns: seen.append(st) or load_config(p)
    )
    monkeypatch.setattr(IPython.display, "display", shown.append)
    cfg, cap = bookbuild.chapter_setup(
        "smoke", namespace={}, stages=("demos",), caption=figure_base.caption
    )
    assert seen == [("demos",)] and "Preset `smoke`" in shown[0].data
    text = cap("Figure 1", "Thrust.", artifact="a.npz", function="f", module="m")
    assert f"*Preset `smoke`: {cfg.scale_note}.*" in text and "Drawn by `m.f`" in text
    assert bookbuild.chapter_setup("smoke", namespace={}, stages=())[1] is None


def test_make_book_builds_the_paper_length_run_once_it_is_complete(monkeypatch):
    """`--preset auto` (make book's default): `long` when every stage of it is current, the
    shipped `book` until then."""
    from lander.pipeline import stages

    def status(done):
        return lambda cfg, stage, root=None: {"current": cfg.preset in done, "reason": "x"}

    monkeypatch.setattr(stages, "stage_status", status({"long", "book"}))
    assert bookbuild.default_book_preset() == "long"
    monkeypatch.setattr(stages, "stage_status", status({"book"}))
    assert bookbuild.default_book_preset() == "book"
    monkeypatch.setattr(stages, "stage_status", status(set()))
    assert bookbuild.default_book_preset() == "book"


def test_a_chapter_opened_as_a_notebook_runs_under_the_smoke_preset(smoke_data, tmp_path):
    """As `make lab` opens it: the chapter's .py read by jupytext as a notebook, the reader
    sets `preset` in its parameters cell, and every cell runs in a plain kernel."""
    import jupytext
    from nbclient import NotebookClient

    nb = jupytext.read(bookbuild.NOTEBOOK_DIR / "01_environment.py")
    params = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    assert 'preset = "book"' in params.source
    params.source = params.source.replace('preset = "book"', 'preset = "smoke"')
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    shown = "".join(
        str(o.get("data", {}).get("text/markdown", ""))
        for c in nb.cells
        for o in c.get("outputs", [])
    )
    assert "Preset `smoke`" in shown
