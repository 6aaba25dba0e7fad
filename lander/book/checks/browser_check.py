"""The browser check of the built book: every page in the system's headless Chromium, driven
by Playwright (no browser download), its requests, console, images, MathJax and layout (see
:mod:`lander.book.checks`)."""

from __future__ import annotations

import contextlib
import functools
import http.server
import shutil
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urljoin, urlsplit

from lander.book.checks.browser_rules import INSPECT_PAGE_JS, PageReport, judge_layout
from lander.book.checks.offline_check import LOCAL_SCHEMES

# ---------------------------------------------------------------------------------------------
# Browser check
# ---------------------------------------------------------------------------------------------

DEFAULT_CHROMIUM = "/usr/bin/chromium"
LOCAL_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})
CHROMIUM_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-dev-shm-usage",
)
#: The reader's window of the layout checks: tables and equations must fit the column.
VIEWPORT = {"width": 1280, "height": 1000}
#: A page has settled when no request has been in flight for this long (Playwright's
#: ``networkidle``: 500 ms).
SETTLE = "networkidle"
#: Failures that are not the book's: a request the check itself blocked (already reported as
#: leaving localhost) or one the page cancelled by navigating on.
IGNORED_FAILURES = ("net::ERR_BLOCKED_BY_CLIENT", "net::ERR_ABORTED")


class BrowserCheckError(RuntimeError):
    """The browser check could not run (as opposed to finding problems in the book)."""


def is_local_request(url: str) -> bool:
    """Tell whether a request for ``url`` stays on this machine (or needs no network)."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme in LOCAL_SCHEMES:
        return True
    if scheme in ("http", "https", "ws", "wss"):
        return (parts.hostname or "").lower() in LOCAL_HOSTS
    return False


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    """Static file handler that does not log every request to stderr.

    Browsers ask for ``/favicon.ico`` on their own when a page names no icon; if the book has
    none, that request is answered with "204 No Content" instead of a 404 that would show up
    as a console error the book did not cause.
    """

    def do_GET(self) -> None:
        """Serve a file, or an empty answer for the browser's own favicon request."""
        if (
            urlsplit(self.path).path == "/favicon.ico"
            and not Path(self.translate_path(self.path)).exists()
        ):
            self.send_response(204)
            self.end_headers()
            return
        super().do_GET()

    def log_message(self, format: str, *args: Any) -> None:
        """Drop the access log."""


@contextlib.contextmanager
def serve_directory(root: Path) -> Iterator[str]:
    """Serve ``root`` over HTTP on 127.0.0.1 (a free port) in a thread; yield its base URL."""
    handler = functools.partial(_QuietHandler, directory=str(root))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, name="book-server", daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


@contextlib.contextmanager
def _dead_port() -> Iterator[int]:
    """Reserve a port on 127.0.0.1 with nothing listening on it (connections are refused)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind(("127.0.0.1", 0))
        yield sock.getsockname()[1]
    finally:
        sock.close()


@contextlib.contextmanager
def launch_chromium(executable: str, timeout: float) -> Iterator[Any]:
    """Start headless Chromium (the system's, through Playwright) and yield a browser context
    whose every request is routed through :func:`is_local_request`."""
    from playwright.sync_api import sync_playwright

    with _dead_port() as port, sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=executable,
            # Everything not on loopback goes to a proxy that refuses connections, so no
            # request can leave the machine even if the route below let one through. (Given
            # as a flag: Playwright's ``proxy`` option would send loopback through it too.)
            args=[*CHROMIUM_FLAGS, f"--proxy-server=http://127.0.0.1:{port}"],
            timeout=timeout * 1000,
        )
        try:
            context = browser.new_context(viewport=VIEWPORT, service_workers="block")
            context.set_default_timeout(timeout * 1000)
            # Routing every request also turns off the HTTP cache: each page fetches all
            # its resources, so each page's report sees them.
            context.route("**/*", _local_only)
            yield context
        finally:
            browser.close()


def _local_only(route: Any) -> None:
    """Let a request through when it stays on this machine; block it otherwise (the page's
    ``request`` handler has recorded it as a problem)."""
    if is_local_request(route.request.url):
        route.continue_()
    else:
        route.abort("blockedbyclient")


def check_page(context: Any, url: str, page: str, timeout: float) -> PageReport:
    """Open ``url`` in a new tab of ``context`` and check it (see :mod:`lander.book.checks`)."""
    from playwright.sync_api import Error as PlaywrightError

    report = PageReport(page)
    problems = report.problems
    tab = context.new_page()

    def on_request(request: Any) -> None:
        report.requests += 1
        if not is_local_request(request.url):
            problems.append(f"request leaves localhost: {request.url}")

    def on_failed(request: Any) -> None:
        failure = request.failure or ""
        if not failure.startswith(IGNORED_FAILURES):
            problems.append(f"load failed ({failure}): {request.url}")

    def on_console(message: Any) -> None:
        # Chromium's own log entries (a failed load, blocked content) arrive here too.
        if message.type in ("error", "assert"):
            where = message.location.get("url", "")
            problems.append(f"console error: {message.text}" + (f" {where}" if where else ""))

    def on_websocket(socket: Any) -> None:
        if not is_local_request(socket.url):
            problems.append(f"WebSocket leaves localhost: {socket.url}")

    tab.on("request", on_request)
    tab.on("requestfailed", on_failed)
    tab.on("websocket", on_websocket)
    tab.on("console", on_console)
    tab.on("pageerror", lambda error: problems.append(f"uncaught exception: {error.message}"))
    tab.on(
        "response",
        lambda r: problems.append(f"HTTP {r.status} for {r.url}") if r.status >= 400 else None,
    )
    try:
        try:
            tab.goto(url, wait_until=SETTLE, timeout=timeout * 1000)
        except PlaywrightError as error:
            first = str(error).splitlines()[0]
            problems.append(f"page did not settle in {timeout:.0f} s ({first})")
            return report
        _judge(report, _inspect(tab, report, timeout))
    finally:
        tab.close()
    return report


def _inspect(tab: Any, report: PageReport, timeout: float) -> dict[str, Any] | None:
    """Run the in-page inspection script; None (with a problem recorded) if it fails."""
    from playwright.sync_api import Error as PlaywrightError

    # Two waits inside the script, each capped, so the reply comes well within the timeout.
    expression = INSPECT_PAGE_JS % {"timeout_ms": int(timeout * 1000 / 3)}
    last_error = ""
    for _ in range(3):  # a late navigation (e.g. a redirect page) destroys the context
        try:
            return tab.evaluate(expression)
        except PlaywrightError as error:
            last_error = str(error).splitlines()[0]
            with contextlib.suppress(PlaywrightError):
                tab.wait_for_load_state(SETTLE, timeout=timeout * 1000)
    report.problems.append(f"could not inspect the page: {last_error}")
    return None


def _judge(report: PageReport, inspection: dict[str, Any] | None) -> None:
    """Add the problems that the in-page inspection shows to ``report``."""
    if inspection is None:
        return
    judge_layout(report, inspection)
    if not is_local_request(inspection["url"]):
        report.problems.append(f"page ended up outside the book: {inspection['url']}")
    report.images = len(inspection["images"])
    report.tables = len(inspection.get("tables", []))
    report.split_words = sum(int(t.get("splitWords", 0)) for t in inspection.get("tables", []))
    for image in inspection["images"]:
        if not image["width"]:
            report.problems.append(f"image did not decode (naturalWidth 0): {image['src']}")
    report.math = inspection["math"]
    if inspection["math"]:
        if inspection["mathjax"] != "done":
            report.problems.append(f"MathJax did not finish typesetting: {inspection['mathjax']}")
        missing = inspection["math"] - inspection["mathRendered"]
        if missing:
            report.problems.append(
                f"{missing} of {inspection['math']} math elements have no mjx-container"
            )
        if inspection["mathErrors"]:
            report.problems.append(f"{inspection['mathErrors']} math element(s) show TeX errors")


def find_chromium(executable: str | None) -> str:
    """Path of the Chromium executable, or raise :class:`BrowserCheckError` saying how to get it."""
    candidate = executable or DEFAULT_CHROMIUM
    found = shutil.which(candidate)
    if found is None:
        raise BrowserCheckError(
            f"chromium not found at {candidate}; install it with: apt-get install chromium"
        )
    return found


NOT_PAGES = ("_static/", "_sources/")
"""Folders whose ``.html`` files are not pages: themes copy Jinja template fragments into
``_static/``, and ``_sources/`` holds the page sources offered for download."""


def html_pages(root: Path) -> list[str]:
    """The pages under ``root``: its ``.html`` files outside :data:`NOT_PAGES`, relative."""
    pages = (p.relative_to(root).as_posix() for p in root.rglob("*.html") if p.is_file())
    return sorted(page for page in pages if not page.startswith(NOT_PAGES))


def run_browser(root: Path, executable: str | None = None, timeout: float = 30.0) -> int:
    """The ``browser`` command: check every page, print a line per page, return the status."""
    pages = html_pages(root)
    if not pages:
        print(f"browser: no .html files under {root}", file=sys.stderr)
        return 1
    try:
        chromium = find_chromium(executable)
        import playwright.sync_api  # noqa: F401 - fail early with a clear message
    except ImportError:
        print(
            "browser: the playwright package is missing; install it with: "
            "pip install 'playwright>=1.66,<2' (no browser download: the system's Chromium "
            "is used)",
            file=sys.stderr,
        )
        return 2
    except BrowserCheckError as error:
        print(f"browser: {error}", file=sys.stderr)
        return 2
    from playwright.sync_api import Error as PlaywrightError

    start = time.monotonic()
    reports: list[PageReport] = []
    try:
        with serve_directory(root) as base, launch_chromium(chromium, timeout) as context:
            for page in pages:
                report = check_page(context, urljoin(base, page), page, timeout)
                reports.append(report)
                status = "ok  " if report.ok else "FAIL"
                print(
                    f"{status} {page} ({report.requests} requests, {report.images} images, "
                    f"{report.math} math, {report.tables} tables, {report.split_words} split "
                    "words)"
                )
                for problem in report.problems:
                    print(f"       {problem}")
    except (BrowserCheckError, PlaywrightError, OSError) as error:
        print(f"browser: could not run the check: {error}", file=sys.stderr)
        return 2
    failed = [r for r in reports if not r.ok]
    elapsed = time.monotonic() - start
    split = sum(r.split_words for r in reports)
    tables = sum(r.tables for r in reports)
    split_pages = sum(1 for r in reports if r.split_words)
    totals = f"{tables} tables, {split} split words on {split_pages} pages"
    if failed:
        print(f"browser: {len(failed)} of {len(reports)} pages failed; {totals} ({elapsed:.1f} s)")
        return 1
    print(f"browser: OK, {len(reports)} pages checked; {totals} ({elapsed:.1f} s)")
    return 0
