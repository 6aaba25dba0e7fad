"""The offline check of the built book: a static scan for external resource URLs (the
rule is in :mod:`lander.book.checks`)."""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path

# ---------------------------------------------------------------------------------------------
# Offline scan
# ---------------------------------------------------------------------------------------------

HTML_SUFFIXES = frozenset({".html", ".htm", ".xhtml", ".svg"})
CSS_SUFFIXES = frozenset({".css"})
JS_SUFFIXES = frozenset({".js", ".mjs"})
SCANNED_SUFFIXES = HTML_SUFFIXES | CSS_SUFFIXES | JS_SUFFIXES

LOCAL_SCHEMES = frozenset({"data", "blob", "about"})
"""URL schemes whose content never comes from the network."""

SRC_TAGS = frozenset(
    {"script", "img", "iframe", "frame", "embed", "audio", "video", "source", "track", "input"}
)
SRCSET_TAGS = frozenset({"img", "source"})
SVG_HREF_TAGS = frozenset({"image", "use", "feimage"})
NAVIGATION_RELS = frozenset(
    {
        "canonical",
        "next",
        "prev",
        "previous",
        "index",
        "author",
        "license",
        "help",
        "up",
        "first",
        "last",
        "contents",
        "start",
        "bookmark",
    }
)

_SCHEME_RE = re.compile(r"^([a-zA-Z][a-zA-Z0-9+.\-]*):")
_CSS_COMMENT_RE = re.compile(r"/\*.*?\*/", re.DOTALL)
_CSS_URL_RE = re.compile(r"""url\(\s*(?:"([^"]*)"|'([^']*)'|([^)'"\s]*))\s*\)""", re.IGNORECASE)
_CSS_IMPORT_RE = re.compile(r"""@import\s+(?:"([^"]*)"|'([^']*)')""", re.IGNORECASE)
_META_REFRESH_URL_RE = re.compile(r"""url\s*=\s*['"]?([^'"\s;]+)""", re.IGNORECASE)
_JS_TAG_RE = re.compile(
    r"<(?:script|link|img|iframe|frame|embed|audio|video|source|track|input|object|image|use)"
    r"\b[^<>]*>",
    re.IGNORECASE,
)
_JS_STRING = r"""(?:"([^"\\\n]*)"|'([^'\\\n]*)'|`([^`\\$]*)`)"""
_JS_LOADER_RES = (
    re.compile(r"\.(?:src|srcset)\s*=\s*" + _JS_STRING),
    re.compile(r"""setAttribute\(\s*["'](?:src|srcset)["']\s*,\s*""" + _JS_STRING),
    re.compile(r"\bimport\s*\(\s*" + _JS_STRING),
    re.compile(r"\bimport\b[^;()\"'`]*?\bfrom\s*" + _JS_STRING),
    re.compile(r"\bimportScripts\s*\(\s*" + _JS_STRING),
    re.compile(r"\bnew\s+(?:Shared)?Worker\s*\(\s*" + _JS_STRING),
)


@dataclass(frozen=True, order=True)
class ExternalResource:
    """One external resource URL found by the offline scan."""

    path: str
    """File it was found in, relative to the scanned folder."""
    line: int
    """1-based line number in that file."""
    context: str
    """Where it was found, e.g. ``<script src>`` or ``css url()``."""
    url: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.context}: {self.url}"


def is_external_url(url: str) -> bool:
    """Tell whether ``url``, used as a resource, would be fetched from outside the book.

    Relative and root-relative URLs, fragments and the ``data:``, ``blob:`` and ``about:``
    schemes are local; a protocol-relative URL (``//host/x``) or any other scheme is external.
    """
    url = url.strip()
    if url.startswith(("//", "\\\\", "/\\", "\\/")):
        return True
    match = _SCHEME_RE.match(url)
    if match is None:
        return False
    return match.group(1).lower() not in LOCAL_SCHEMES


def _line_of(text: str, offset: int) -> int:
    """1-based line number of character ``offset`` in ``text``."""
    return text.count("\n", 0, offset) + 1


def _first_group(match: re.Match[str]) -> str:
    """The first non-None capture group of ``match`` (the URL in the alternation regexes)."""
    return next((g for g in match.groups() if g is not None), "")


def scan_css(text: str) -> Iterator[tuple[int, str, str]]:
    """Yield ``(line, context, url)`` for each external URL that CSS ``text`` would load."""
    # Blank out comments but keep their newlines, so line numbers stay right.
    text = _CSS_COMMENT_RE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)
    for regex, context in ((_CSS_URL_RE, "css url()"), (_CSS_IMPORT_RE, "css @import")):
        for match in regex.finditer(text):
            url = _first_group(match)
            if is_external_url(url):
                yield _line_of(text, match.start()), context, url


def _srcset_urls(value: str) -> list[str]:
    """The URLs of the candidates in a ``srcset`` attribute value."""
    return [part.split()[0] for part in value.split(",") if part.strip()]


def resource_urls_of_tag(tag: str, attrs: dict[str, str]) -> Iterator[tuple[str, str]]:
    """Yield ``(context, url)`` for every URL that the tag ``tag`` makes the browser load.

    ``attrs`` maps lower-case attribute names to values. Hyperlinks (``a``, ``area``,
    ``form``) yield nothing.
    """
    tag = tag.lower()
    if tag in SRC_TAGS and attrs.get("src"):
        yield f"<{tag} src>", attrs["src"]
    if tag in SRCSET_TAGS and attrs.get("srcset"):
        for url in _srcset_urls(attrs["srcset"]):
            yield f"<{tag} srcset>", url
    if tag == "video" and attrs.get("poster"):
        yield "<video poster>", attrs["poster"]
    if tag == "object" and attrs.get("data"):
        yield "<object data>", attrs["data"]
    if tag == "link" and attrs.get("href"):
        rels = set(attrs.get("rel", "").lower().split())
        if not rels or not rels <= NAVIGATION_RELS:
            yield f"<link rel={attrs.get('rel', '')!r} href>", attrs["href"]
    if tag in SVG_HREF_TAGS:
        for name in ("href", "xlink:href"):
            if attrs.get(name):
                yield f"<{tag} {name}>", attrs[name]
    if tag == "meta" and attrs.get("http-equiv", "").lower() == "refresh":
        match = _META_REFRESH_URL_RE.search(attrs.get("content", ""))
        if match:
            yield "<meta refresh>", match.group(1)


def scan_js(text: str) -> Iterator[tuple[int, str, str]]:
    """Yield ``(line, context, url)`` for each external resource URL written out in JS ``text``.

    See the module docstring for the patterns that are recognised.
    """
    for match in _JS_TAG_RE.finditer(text):
        for context, url, _ in _scan_html_fragment(match.group(0)):
            if is_external_url(url):
                yield _line_of(text, match.start()), f"js string {context}", url
    for line, context, url in scan_css(text):
        yield line, f"js string {context}", url
    for regex in _JS_LOADER_RES:
        for match in regex.finditer(text):
            url = _first_group(match)
            if is_external_url(url):
                context = "js " + re.sub(r"\s+", " ", match.group(0).split("(")[0].split("=")[0])
                yield _line_of(text, match.start()), context.strip(), url


def _scan_html_fragment(fragment: str) -> list[tuple[str, str, int]]:
    """Parse a small piece of markup; return ``(context, url, line)`` for its resource URLs."""
    parser = _ResourceParser()
    parser.feed(fragment)
    parser.close()
    return [(context, url, line) for line, context, url in parser.found]


class _ResourceParser(HTMLParser):
    """Collects resource URLs (external or not) from markup, plus inline CSS and scripts."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.found: list[tuple[int, str, str]] = []
        self._raw_tag: str | None = None
        self._raw_line = 0
        self._raw_parts: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        line = self.getpos()[0]
        values = {name.lower(): value or "" for name, value in attrs}
        for context, url in resource_urls_of_tag(tag, values):
            self.found.append((line, context, url))
        if values.get("style"):
            for offset, context, url in scan_css(values["style"]):
                self.found.append((line + offset - 1, f"style attribute {context}", url))
        if tag in ("style", "script"):
            self._raw_tag = tag
            self._raw_line = line
            self._raw_parts = []

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.handle_starttag(tag, attrs)
        if tag in ("style", "script"):
            self._raw_tag = None

    def handle_data(self, data: str) -> None:
        if self._raw_tag is not None:
            self._raw_parts.append(data)

    def handle_endtag(self, tag: str) -> None:
        if tag != self._raw_tag:
            return
        body = "".join(self._raw_parts)
        scanner = scan_css if tag == "style" else scan_js
        for offset, context, url in scanner(body):
            self.found.append((self._raw_line + offset - 1, f"inline <{tag}> {context}", url))
        self._raw_tag = None


def scan_html(text: str) -> Iterator[tuple[int, str, str]]:
    """Yield ``(line, context, url)`` for each external resource URL in HTML ``text``."""
    parser = _ResourceParser()
    parser.feed(text)
    parser.close()
    for line, context, url in parser.found:
        if is_external_url(url):
            yield line, context, url


def scan_file(path: Path, root: Path) -> list[ExternalResource]:
    """Scan one file (chosen by suffix) and return its external resources."""
    text = path.read_text(encoding="utf-8", errors="replace")
    suffix = path.suffix.lower()
    if suffix in HTML_SUFFIXES:
        hits: Iterable[tuple[int, str, str]] = scan_html(text)
    elif suffix in CSS_SUFFIXES:
        hits = scan_css(text)
    elif suffix in JS_SUFFIXES:
        hits = scan_js(text)
    else:
        return []
    rel = path.relative_to(root).as_posix()
    return sorted({ExternalResource(rel, line, context, url) for line, context, url in hits})


def scanned_files(root: Path) -> list[Path]:
    """All files under ``root`` that the offline scan reads, in a stable order."""
    return sorted(
        p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in SCANNED_SUFFIXES
    )


def scan_tree(root: Path) -> tuple[int, list[ExternalResource]]:
    """Scan every HTML, CSS and JS file under ``root``.

    Returns the number of files scanned and the external resources found.
    """
    files = scanned_files(root)
    found: list[ExternalResource] = []
    for path in files:
        found.extend(scan_file(path, root))
    return len(files), found


def run_offline(root: Path) -> int:
    """The ``offline`` command: print the findings and return the exit status."""
    count, found = scan_tree(root)
    if count == 0:
        print(f"offline: no HTML, CSS or JS files under {root}", file=sys.stderr)
        return 1
    if found:
        print(f"offline: {len(found)} external resource URL(s) in {root}:")
        for item in found:
            print(f"  {item}")
        return 1
    print(f"offline: OK, {count} HTML/CSS/JS files under {root} load nothing from outside")
    return 0
