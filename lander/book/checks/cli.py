"""Checks that the built Jupyter Book works offline.

Two checks, both run against a built HTML folder (normally ``book/_build/html``)::

    python -m lander.book.checks offline BUILD_HTML_DIR
    python -m lander.book.checks browser BUILD_HTML_DIR

and one that is not a check but serves comparisons of two builds::

    python -m lander.book.checks text BUILD_HTML_DIR OUT_DIR   # then: diff -r OUT_A OUT_B

``offline`` is a static scan; it needs nothing beyond the standard library.

``browser`` serves the folder on 127.0.0.1 and opens every page in headless Chromium, driven
by Playwright for Python, which launches the system's browser (``executable_path``) and so
downloads none. It needs ``/usr/bin/chromium`` (Debian: ``apt-get install chromium``) and the
``playwright`` package (the ``dev`` extra).

Exit status: 0 when the check passes, 1 when it finds problems (each one is listed), 2 when
it cannot run (missing folder, browser or Python package).

The offline rule
================

A *resource* is something a browser fetches by itself while showing a page, without the
reader clicking anything. Every resource URL must stay inside the book: it must be a relative
URL (``_static/x.css``, ``../_images/y.png``), a root-relative path (``/x.css``), a fragment,
or use one of the schemes ``data:``, ``blob:`` or ``about:``. Any other URL is *external*:
one with a scheme such as ``http:``, ``https:``, ``ws:``, ``ftp:`` or ``file:``, or a
protocol-relative one (``//host/...``). An external resource URL is an error.

Where resource URLs are looked for:

* HTML (``.html``, ``.htm``, ``.xhtml``, ``.svg``), parsed as markup:

  - ``src`` of ``script``, ``img``, ``iframe``, ``frame``, ``embed``, ``audio``, ``video``,
    ``source``, ``track`` and ``input``; ``srcset`` of ``img`` and ``source`` (every
    candidate); ``poster`` of ``video``; ``data`` of ``object``;
  - ``href`` of ``link``, whatever its ``rel`` (stylesheets, icons, preload, prefetch,
    preconnect, dns-prefetch, manifests all make the browser connect), except when every
    ``rel`` token is purely navigational: ``canonical``, ``next``, ``prev``, ``previous``,
    ``index``, ``author``, ``license``, ``help``, ``up``, ``first``, ``last``, ``contents``,
    ``start``, ``bookmark``;
  - ``href`` / ``xlink:href`` of SVG ``image``, ``use`` and ``feImage``;
  - the target of ``<meta http-equiv="refresh" content="N; url=...">`` (an automatic load);
  - CSS in ``<style>`` elements and ``style`` attributes, and JavaScript in inline
    ``<script>`` elements, with the CSS and JavaScript rules below.

  Hyperlinks are *not* resources: ``<a href>``, ``<area href>`` and ``<form action>`` load
  nothing until a reader follows them, so prose may link to papers and websites.

* CSS (``.css`` files and the CSS inside HTML, comments removed): every ``url(...)``, quoted
  or not, and every ``@import "..."`` / ``@import url(...)``.

* JavaScript (``.js``, ``.mjs`` files and inline scripts): a static scan can only see URLs
  that are written out, so it looks for

  - HTML tags written inside strings (``'<script src="https://...">'``), judged by the HTML
    rule above (so an ``<a href>`` in a template stays allowed);
  - CSS ``url(...)`` and ``@import`` inside strings;
  - ``.src = "..."`` / ``.srcset = "..."`` assignments and ``setAttribute("src", "...")``
    with a literal URL;
  - ``import("...")``, ``import ... from "..."``, ``importScripts("...")`` and
    ``new Worker("...")`` / ``new SharedWorker("...")`` with a literal URL.

  Other URL strings in scripts (XML namespaces such as ``http://www.w3.org/2000/svg``,
  licence links, fallback locations that are never used in a browser) are not resources and
  are ignored. URLs built at run time cannot be seen statically; the ``browser`` check
  catches those, because it records every request that a page really makes.

The browser check
=================

For every page (every ``.html`` file outside ``_static/`` and ``_sources/``, which hold theme
template fragments and downloadable sources), in a fresh tab with the cache disabled (every
request is routed through the check, which turns Playwright's cache off), after the page has
loaded and gone quiet (Playwright's ``networkidle``: no request in flight for half a second):

* no console error: ``console.error`` / ``console.assert`` calls, uncaught exceptions, and
  the browser's own log entries of level ``error`` (failed loads, blocked content, ...),
  which Playwright hands over as console messages;
* no HTTP error (status 400 or above) and no failed load for any request;
* every ``<img>`` has decoded with ``naturalWidth > 0`` (lazy images are switched to eager
  loading first);
* if the page has math (elements with the class ``math``, which Sphinx and myst-nb put
  around every equation), MathJax has finished its first typeset, every math element holds
  an ``mjx-container``, and none shows a TeX error (``data-mjx-error`` / ``mjx-merror``);
* every request (including WebSockets) goes to 127.0.0.1, localhost or [::1], or uses
  ``data:`` / ``blob:`` / ``about:``. Any other request is recorded and then aborted by the
  check's route; as a second guard, Chromium is also pointed at a proxy address on 127.0.0.1
  where nothing listens, so a request for another host can never leave the machine.

The browser's own request for ``/favicon.ico`` (made when a page names no icon) is answered
with "204 No Content" when the book has no such file, since it is not the book's request.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lander.book.checks.browser_check import DEFAULT_CHROMIUM, run_browser
from lander.book.checks.offline_check import run_offline
from lander.book.checks.page_text import run_text

# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m lander.book.checks``."""
    parser = argparse.ArgumentParser(
        prog="python -m lander.book.checks",
        description="Check that the built book loads nothing from outside and renders offline.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    offline = commands.add_parser("offline", help="static scan for external resource URLs")
    offline.add_argument("html_dir", type=Path, help="built HTML folder (book/_build/html)")
    browser = commands.add_parser("browser", help="open every page in headless Chromium")
    browser.add_argument("html_dir", type=Path, help="built HTML folder (book/_build/html)")
    browser.add_argument(
        "--chromium", default=None, help=f"Chromium executable (default {DEFAULT_CHROMIUM})"
    )
    browser.add_argument(
        "--timeout", type=float, default=30.0, help="seconds allowed per page (default 30)"
    )
    text = commands.add_parser("text", help="write every page's rendered text, for diff -r")
    text.add_argument("html_dir", type=Path, help="built HTML folder (book/_build/html)")
    text.add_argument("out_dir", type=Path, help="folder for one .txt per page")
    args = parser.parse_args(argv)
    root: Path = args.html_dir
    if not root.is_dir():
        print(f"{args.command}: {root} is not a folder (build the book first)", file=sys.stderr)
        return 2
    if args.command == "offline":
        return run_offline(root)
    if args.command == "text":
        return run_text(root, args.out_dir)
    return run_browser(root, args.chromium, args.timeout)


if __name__ == "__main__":
    raise SystemExit(main())
