"""Tests of the built-book checks in :mod:`lander.book.checks` (no browser needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from lander.book.checks import cli as book_checks
from lander.book.checks.browser_check import html_pages, is_local_request
from lander.book.checks.offline_check import ExternalResource, is_external_url, scan_tree

CLEAN_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
  <link rel="stylesheet" href="_static/styles/theme.css?digest=abc" />
  <link rel="icon" href="data:image/png;base64,iVBORw0KGgo=" />
  <link rel="next" title="Next" href="https://example.org/next-page.html" />
  <link rel="canonical" href="https://example.org/book/intro.html" />
  <script src="_static/doctools.js"></script>
  <script defer src="mathjax/tex-svg-full.js?v=1"></script>
  <script>window.MathJax = {"options": {"processHtmlClass": "math"}};</script>
  <style>body { background: url("_static/bg.png"); }</style>
</head>
<body>
  <p>See the <a href="https://arxiv.org/abs/0000.00000">paper</a> and
     <a href="//example.org/protocol-relative-link">this</a>.</p>
  <img src="_images/figure.png" srcset="_images/figure@2x.png 2x" alt="figure" />
  <svg xmlns="http://www.w3.org/2000/svg"><image href="_images/inline.png" /></svg>
  <div style="background-image: url(data:image/gif;base64,R0lGODlhAQABAAAAACw=)"></div>
  <form action="https://example.org/search"><input type="text" /></form>
</body>
</html>
"""


def write(root: Path, name: str, text: str) -> Path:
    """Write ``text`` to ``root / name`` (creating folders) and return the path."""
    path = root / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def urls(found: list[ExternalResource]) -> list[str]:
    """The URLs of the findings, in order."""
    return [item.url for item in found]


def test_clean_page_passes(tmp_path: Path) -> None:
    """A page that loads only relative and data: resources has no findings."""
    write(tmp_path, "intro.html", CLEAN_PAGE)
    count, found = scan_tree(tmp_path)
    assert count == 1
    assert found == []


def test_prose_hyperlink_is_allowed(tmp_path: Path) -> None:
    """Plain hyperlinks to other sites load nothing, so they are not findings."""
    write(
        tmp_path,
        "notebooks/01_environment.html",
        '<p>Read <a href="https://example.org/paper.pdf">the paper</a> or '
        '<a href="http://example.org/">the site</a>.</p>'
        '<map><area href="https://example.org/area" /></map>',
    )
    assert scan_tree(tmp_path)[1] == []


def test_external_script_is_flagged(tmp_path: Path) -> None:
    """An external ``<script src>`` is reported with its file, line and URL."""
    page = CLEAN_PAGE.replace(
        "</head>", '<script src="https://cdn.example.invalid/lib.js"></script>\n</head>'
    )
    write(tmp_path, "notebooks/02_demonstrations.html", page)
    _, found = scan_tree(tmp_path)
    assert found == [
        ExternalResource(
            "notebooks/02_demonstrations.html",
            page[: page.index("cdn.example.invalid")].count("\n") + 1,
            "<script src>",
            "https://cdn.example.invalid/lib.js",
        )
    ]
    assert "notebooks/02_demonstrations.html:" in str(found[0])


def test_css_url_is_flagged(tmp_path: Path) -> None:
    """``url(https://...)`` in a CSS file is reported, quoted or not; comments are ignored."""
    write(
        tmp_path,
        "_static/custom.css",
        "/* fonts from url(https://fonts.example.invalid/ignored.css) */\n"
        "body { background: url(https://img.example.invalid/bg.png); }\n"
        "h1 { background: url( 'https://img.example.invalid/h1.png' ); }\n"
        'p { background: url("data:image/svg+xml;utf8,'
        "<svg xmlns='http://www.w3.org/2000/svg'/>\"); }\n",
    )
    _, found = scan_tree(tmp_path)
    assert urls(found) == [
        "https://img.example.invalid/bg.png",
        "https://img.example.invalid/h1.png",
    ]
    assert [item.line for item in found] == [2, 3]
    assert all(item.context == "css url()" for item in found)


def test_css_import_and_protocol_relative_are_flagged(tmp_path: Path) -> None:
    """``@import`` of another site and ``//host`` URLs count as external."""
    write(
        tmp_path,
        "_static/fonts.css",
        '@import "https://fonts.example.invalid/css?family=X";\n'
        "@import url(//fonts.example.invalid/other.css);\n"
        '@import "basic.css";\n',
    )
    _, found = scan_tree(tmp_path)
    assert sorted(urls(found)) == [
        "//fonts.example.invalid/other.css",
        "https://fonts.example.invalid/css?family=X",
    ]


@pytest.mark.parametrize(
    ("markup", "url"),
    [
        (
            '<link rel="stylesheet" href="https://cdn.example.invalid/a.css">',
            "https://cdn.example.invalid/a.css",
        ),
        (
            '<link rel="preconnect" href="https://fonts.example.invalid">',
            "https://fonts.example.invalid",
        ),
        ('<img src="http://img.example.invalid/a.png">', "http://img.example.invalid/a.png"),
        (
            '<img srcset="a.png 1x, https://img.example.invalid/b.png 2x">',
            "https://img.example.invalid/b.png",
        ),
        (
            '<iframe src="https://www.example.invalid/embed"></iframe>',
            "https://www.example.invalid/embed",
        ),
        (
            '<meta http-equiv="refresh" content="0; url=https://example.invalid/">',
            "https://example.invalid/",
        ),
        (
            '<div style="background:url(https://img.example.invalid/c.png)"></div>',
            "https://img.example.invalid/c.png",
        ),
        (
            '<svg><use xlink:href="https://example.invalid/s.svg#i"/></svg>',
            "https://example.invalid/s.svg#i",
        ),
        (
            '<script>var s = document.createElement("script"); s.src = "https://x.example.invalid/y.js";</script>',
            "https://x.example.invalid/y.js",
        ),
        (
            "<script>document.write("
            "'<script src=\"https://x.example.invalid/z.js\"></scr' + 'ipt>');</script>",
            "https://x.example.invalid/z.js",
        ),
    ],
)
def test_html_resources_are_flagged(tmp_path: Path, markup: str, url: str) -> None:
    """Each kind of resource-loading markup is reported."""
    write(tmp_path, "page.html", f"<html><body>{markup}</body></html>")
    assert urls(scan_tree(tmp_path)[1]) == [url]


def test_js_file_rules(tmp_path: Path) -> None:
    """In a script, written-out loads are flagged; namespaces and anchors are not."""
    write(
        tmp_path,
        "_static/app.js",
        'const NS = "http://www.w3.org/2000/svg";\n'
        'const home = "https://www.mathjax.org";\n'
        "el.innerHTML = '<a href=\"https://example.org/\">link</a>';\n"
        'import("https://esm.example.invalid/mod.js");\n'
        'img.setAttribute("src", "https://img.example.invalid/p.png");\n'
        'const css = "body{background:url(https://img.example.invalid/q.png)}";\n',
    )
    _, found = scan_tree(tmp_path)
    assert urls(found) == [
        "https://esm.example.invalid/mod.js",
        "https://img.example.invalid/p.png",
        "https://img.example.invalid/q.png",
    ]
    assert [item.line for item in found] == [4, 5, 6]


def test_other_files_are_not_scanned(tmp_path: Path) -> None:
    """Only HTML, CSS and JS files are read (e.g. not objects.inv or text files)."""
    write(tmp_path, "notes.txt", '<script src="https://cdn.example.invalid/x.js"></script>')
    assert scan_tree(tmp_path) == (0, [])


@pytest.mark.parametrize(
    ("url", "external"),
    [
        ("_static/a.js", False),
        ("../_images/b.png", False),
        ("/root-relative.css", False),
        ("#fragment", False),
        ("data:image/png;base64,AAAA", False),
        ("blob:http://127.0.0.1/uuid", False),
        ("about:blank", False),
        ("https://example.org/a.js", True),
        ("HTTP://EXAMPLE.ORG/A.JS", True),
        ("//example.org/a.js", True),
        ("ws://example.org/socket", True),
        ("file:///etc/passwd", True),
        ("  https://example.org/padded.js  ", True),
    ],
)
def test_is_external_url(url: str, external: bool) -> None:
    """The URL rule of the module docstring."""
    assert is_external_url(url) is external


@pytest.mark.parametrize(
    ("url", "local"),
    [
        ("http://127.0.0.1:8000/intro.html", True),
        ("http://localhost:8000/intro.html", True),
        ("http://[::1]:8000/intro.html", True),
        ("data:text/plain,hi", True),
        ("https://cdn.example.invalid/x.js", False),
        ("chrome-extension://abc/x.js", False),
    ],
)
def test_is_local_request(url: str, local: bool) -> None:
    """Requests the browser check accepts."""
    assert is_local_request(url) is local


def test_offline_command_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``offline`` exits 0 on a clean tree and 1 (listing file and URL) on a bad one."""
    write(tmp_path, "intro.html", CLEAN_PAGE)
    assert book_checks.main(["offline", str(tmp_path)]) == 0
    assert "OK" in capsys.readouterr().out

    write(tmp_path, "_static/x.css", "@import url(https://fonts.example.invalid/x.css);")
    assert book_checks.main(["offline", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "_static/x.css:1: css url(): https://fonts.example.invalid/x.css" in out


def test_missing_folder_exit_status(tmp_path: Path) -> None:
    """A folder that does not exist is a usage error (exit 2)."""
    assert book_checks.main(["offline", str(tmp_path / "nope")]) == 2


def test_browser_without_chromium(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without Chromium the browser check exits 2 and says how to install it."""
    write(tmp_path, "intro.html", CLEAN_PAGE)
    status = book_checks.main(
        ["browser", str(tmp_path), "--chromium", str(tmp_path / "no-chromium")]
    )
    assert status == 2
    assert "apt-get install chromium" in capsys.readouterr().err


def test_pages_skip_theme_fragments(tmp_path: Path) -> None:
    """The browser check opens pages, not the template fragments in ``_static``."""
    for name in ("intro.html", "notebooks/01_environment.html", "_static/webpack-macros.html"):
        write(tmp_path, name, CLEAN_PAGE)
    assert html_pages(tmp_path) == ["intro.html", "notebooks/01_environment.html"]


def _table(**kw):
    """A table as the in-page inspection reports it, clean unless ``kw`` says otherwise."""
    base = {
        "width": 600.0,
        "box": 600.0,
        "scrolls": False,
        "stickyFirst": True,
        "caption": True,
        "head": "fits",
        "navigation": False,
        "dataLink": "../data/p/t.csv",
        "indexNameRows": [],
        "splitWords": 0,
        "splitExamples": [],
        "fontPx": 12.5,
    }
    return base | kw


def test_layout_problems_are_reported() -> None:
    from lander.book.checks.browser_rules import PageReport, judge_layout

    report = PageReport("ch.html")
    judge_layout(
        report,
        {
            "column": 740.0,
            "tables": [
                _table(),
                _table(box=900.0, head="too wide"),
                _table(caption=False, head="bare"),
                _table(splitWords=2, splitExamples=["reproduce / d", "ij- / position"], head="s"),
                _table(indexNameRows=["seed"], head="index row"),
                _table(dataLink=None, head="no data"),
                _table(dataLink=None, navigation=True, head="chapter map"),
                _table(width=1200.0, scrolls=True, stickyFirst=False, head="lost labels"),
                _table(width=1200.0, scrolls=True, head="scrolls, labels kept"),
                _table(fontPx=9.0, head="tiny"),
            ],
            "figures": [
                {"images": 1, "links": 1, "noData": 0, "head": "Figure 4"},
                {"images": 1, "links": 0, "noData": 1, "head": "Figure 1 (schematic)"},
                {"images": 2, "links": 1, "noData": 0, "head": "two figures, one link"},
            ],
            "dataFiles": [
                {"href": "../data/p/t.csv", "status": 200, "lines": 3},
                {"href": "../data/p/gone.csv", "status": 404, "lines": 0},
                {"href": "../data/p/empty.csv", "status": 200, "lines": 1},
            ],
            "equations": [
                {"width": 740.0, "content": 800.0},
                {"width": 500.0, "content": 400},
                {"width": 700.0, "content": 700.0, "clipped": True},
            ],
            "reprs": ["<IPython.core.display.Markdown object>"],
            "parameterCells": 2,
        },
    )
    text = "\n".join(report.problems)
    assert len(report.problems) == 14, text
    assert "too wide" in text and "'bare'" in text and "800 > 740" in text
    assert "2 word(s) split over two lines ('reproduce / d', 'ij- / position')" in text
    assert "header row with only an index name ('seed')" in text
    assert "table without a data link: 'no data'" in text and "chapter map" not in text
    assert "does not keep its first column: 'lost labels'" in text
    assert "scrolls, labels kept" not in text and "'tiny'" in text
    assert "1 figure(s) without a data link: 'two figures, one link'" in text
    assert "HTTP 404: ../data/p/gone.csv" in text and "no rows: ../data/p/empty.csv" in text
    assert "clipped by its box" in text
    assert "Markdown object" in text and "2 parameter cell(s)" in text
    clean = PageReport("ok.html")
    judge_layout(clean, {"column": 740.0, "tables": [_table()], "equations": [], "reprs": []})
    assert clean.ok


# ---------------------------------------------------------------------------------------
# The rules in a real browser (what the in-page script measures)
# ---------------------------------------------------------------------------------------

_PAGE = """<!DOCTYPE html><html><head><meta charset="utf-8">
<link rel="stylesheet" href="lander.css"><style>main {{ width: 700px; }}</style></head>
<body><main>{body}</main></body></html>"""

#: A table as pandas writes it, in a narrow column where cells may break anywhere: the
#: split words and the index-name row the issue found.
_BROKEN = """<div style="width: 260px"><table style="font-size: 16px">
<caption>Table 2: hyperparameters</caption>
<thead><tr><th></th><th>difference</th><th>reproduced</th></tr>
<tr><th>parameter</th><th></th><th></th></tr></thead>
<tbody><tr><th>hidden_units</th><td style="overflow-wrap: anywhere">(300, 200, 300)</td>
<td style="overflow-wrap: anywhere; width: 30px">learning_rate_of_the_run</td></tr></tbody>
</table></div>
<div class="cell_output"><img src="data:image/png;base64,{png}" alt="a figure"></div>"""


def _png() -> str:
    import base64
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1], [0, 1])
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def test_the_browser_finds_split_words_index_rows_and_missing_data_links(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The in-page script, in headless Chromium: the pandas-style table in a narrow column
    fails every table rule; the same numbers through lander.book.kit.layout pass them all,
    even in a column too narrow for them (the table scrolls, its labels kept)."""
    import shutil

    import pandas as pd

    from lander.book.checks.browser_check import run_browser
    from lander.book.kit import datafiles
    from lander.book.kit.layout import table_html

    if shutil.which("chromium") is None:
        pytest.skip("chromium is not installed (make browser-deps)")
    css = Path(__file__).resolve().parents[1] / "book" / "_static" / "lander.css"
    shutil.copy(css, tmp_path / "lander.css")
    png = _png()
    write(tmp_path, "broken.html", _PAGE.format(body=_BROKEN.format(png=png)))
    frame = pd.DataFrame(
        {"difference": ["same"], "learning_rate_of_the_run and other words": ["1.00e-05"]},
        index=pd.Index(["hidden units"], name="parameter"),
    )
    href = datafiles.write_csv(frame, "table-2", what="t", page="p", root=tmp_path / "data")
    good = table_html(frame, "Table 2: hyperparameters", href.removeprefix("../"))
    figure = (
        f'<div class="cell_output"><img src="data:image/png;base64,{png}" alt="a figure">'
        + datafiles.link_html(href.removeprefix("../"), figure=True)
        + "</div>"
    )
    narrow = f'<div style="width: 120px">{good}</div>'
    write(tmp_path, "good.html", _PAGE.format(body=good + figure + narrow))
    assert run_browser(tmp_path) == 1
    out = capsys.readouterr().out
    broken = out[out.index("broken.html") : out.index("good.html")]
    assert "word(s) split over two lines" in broken and "learning" in broken
    assert "header row with only an index name ('parameter')" in broken
    assert "table without a data link" in broken and "figure(s) without a data link" in broken
    assert "ok   good.html" in out, out


#: A page that breaks every rule the browser itself sees: a script from another host, a
#: WebSocket to another host, a console error, an uncaught exception, a missing image and a
#: missing stylesheet (HTTP 404), an image that does not decode, and math MathJax never typeset.
_MISBEHAVING = """<!DOCTYPE html><html><head><meta charset="utf-8">
<script src="https://cdn.example.invalid/lib.js"></script>
<link rel="stylesheet" href="missing.css"></head>
<body><main><p>text</p><img src="gone.png" alt="gone"><img src="not-an-image.png" alt="bad">
<span class="math">x^2</span>
<script>
console.error("boom from the page");
try { new WebSocket("ws://socket.example.invalid/feed"); } catch (e) {}
setTimeout(() => { throw new Error("late failure"); }, 10);
</script></main></body></html>"""


def test_the_browser_sees_requests_console_errors_and_broken_images(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each browser-side rule fires on a page made to break it, and a clean page passes."""
    import shutil

    from lander.book.checks.browser_check import run_browser

    if shutil.which("chromium") is None:
        pytest.skip("chromium is not installed (make browser-deps)")
    write(tmp_path, "bad.html", _MISBEHAVING)
    write(tmp_path, "not-an-image.png", "this is text, not a PNG")
    write(tmp_path, "zz_clean.html", _PAGE.format(body="<p>Nothing here breaks a rule.</p>"))
    shutil.copy(Path(__file__).resolve().parents[1] / "book/_static/lander.css", tmp_path)
    assert run_browser(tmp_path, timeout=20) == 1
    out = capsys.readouterr().out
    bad = out[out.index("bad.html") : out.index("zz_clean.html")]
    assert "request leaves localhost: https://cdn.example.invalid/lib.js" in bad, bad
    assert "WebSocket leaves localhost: ws://socket.example.invalid/feed" in bad, bad
    assert "console error: boom from the page" in bad, bad
    assert "uncaught exception: late failure" in bad, bad
    assert "HTTP 404 for" in bad and "missing.css" in bad and "gone.png" in bad, bad
    assert "image did not decode (naturalWidth 0)" in bad and "not-an-image.png" in bad, bad
    assert "MathJax did not finish typesetting" in bad, bad
    assert "ok   zz_clean.html" in out, out


def test_page_text_keeps_what_a_reader_sees(tmp_path: Path) -> None:
    """The text of a page: prose, headings, table cells and cell outputs in order; code
    cells, scripts, styles and header links left out; the navigation outside the article
    too."""
    from lander.book.checks.page_text import page_text

    html = """<html><head><style>p { color: red }</style></head><body>
    <nav><p>Chapter list</p></nav>
    <article class="bd-article"><h1>Pareto<a class="headerlink" href="#x">#</a></h1>
    <p>The front   has
    <em>42</em> points.</p>
    <div class="cell docutils"><div class="cell_input"><pre>print(42)</pre></div>
    <div class="cell_output"><table><tr><th>pair</th><td>(80, 4)</td></tr></table></div></div>
    <script>var hidden = 1;</script><p>Last<br>line</p></article>
    <footer><p>By the project</p></footer></body></html>"""
    assert page_text(html) == "Pareto\nThe front has 42 points.\npair | (80, 4)\nLast\nline\n"
    write(tmp_path, "html/a.html", html)
    write(tmp_path, "html/sub/b.html", html.replace("42", "43"))
    assert book_checks.main(["text", str(tmp_path / "html"), str(tmp_path / "out")]) == 0
    assert (tmp_path / "out/sub/b.html.txt").read_text().count("43") == 1
