"""The rendered text of the built book, page by page: what a reader sees, without the code
cells, so that two builds can be compared with ``diff -r`` after a change that should not
move a word (a refactoring of the book layer, a dependency upgrade)."""

from __future__ import annotations

import re
import sys
from html.parser import HTMLParser
from pathlib import Path

from lander.book.checks.browser_check import html_pages

#: Elements whose content is not read as text.
SKIPPED_TAGS = frozenset({"script", "style", "noscript", "template", "svg", "math"})
#: Classes of elements a reader of the rendered book does not read as prose: the code of a
#: cell (the book hides most of it; its output stays) and MathJax's assistive copies.
SKIPPED_CLASSES = frozenset({"cell_input", "MathJax_Preview", "headerlink"})
#: Elements that end a line of the text.
BLOCK_TAGS = frozenset(
    {"p", "div", "li", "tr", "h1", "h2", "h3", "h4", "h5", "h6", "pre", "caption", "br",
     "table", "section", "figure", "figcaption", "dt", "dd", "blockquote"}
)  # fmt: skip
#: Void elements: they never close, so they do not open a skipped region.
VOID_TAGS = frozenset({"br", "img", "hr", "meta", "link", "input", "source", "wbr"})


class _TextParser(HTMLParser):
    """Collects the text inside the page's ``<article>`` (its ``<main>`` when it has none)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.lines: list[str] = []
        self._line: list[str] = []
        self._stack: list[tuple[str, bool]] = []  # (tag, skipped)
        self._content_depth: int | None = None

    def _skipping(self) -> bool:
        return any(skipped for _, skipped in self._stack)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag in VOID_TAGS:
            if tag == "br":
                self._end_line()
            return
        classes = set((dict(attrs).get("class") or "").split())
        skipped = tag in SKIPPED_TAGS or bool(classes & SKIPPED_CLASSES)
        self._stack.append((tag, skipped))
        if self._content_depth is None and tag in ("article", "main"):
            self._content_depth = len(self._stack)
        if tag in BLOCK_TAGS:
            self._end_line()

    def handle_endtag(self, tag: str) -> None:
        if tag in VOID_TAGS:
            return
        # close up to the matching tag (HTML lets some end tags be left out)
        for depth in range(len(self._stack) - 1, -1, -1):
            if self._stack[depth][0] == tag:
                del self._stack[depth:]
                break
        if self._content_depth is not None and len(self._stack) < self._content_depth:
            self._end_line()
            self._content_depth = -1  # done: only the first article counts
        if tag in ("td", "th"):
            self._line.append(" | ")
        elif tag in BLOCK_TAGS:
            self._end_line()

    def handle_data(self, data: str) -> None:
        if self._content_depth is None or self._content_depth < 0 or self._skipping():
            return
        self._line.append(data)

    def _end_line(self) -> None:
        line = re.sub(r"\s+", " ", "".join(self._line)).strip(" |")
        if line:
            self.lines.append(line)
        self._line = []


def page_text(html: str) -> str:
    """The reader's text of one built page: one line per block, whitespace collapsed, table
    cells joined by `` | ``, code cells, scripts and styles left out."""
    parser = _TextParser()
    parser.feed(html)
    parser.close()
    parser._end_line()
    return "\n".join(parser.lines) + "\n"


def write_page_texts(root: Path, out: Path) -> int:
    """Write the text of every page under ``root`` to ``out/<page>.txt``; return the number
    of pages."""
    pages = html_pages(root)
    for page in pages:
        target = out / (page + ".txt")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(page_text((root / page).read_text(encoding="utf-8")), encoding="utf-8")
    return len(pages)


def run_text(root: Path, out: Path) -> int:
    """The ``text`` command: write every page's text, print where, return the status."""
    n = write_page_texts(root, out)
    if not n:
        print(f"text: no .html files under {root}", file=sys.stderr)
        return 1
    print(f"text: {n} pages written under {out} (compare two builds with diff -r)")
    return 0
