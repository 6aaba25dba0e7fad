"""The browser check of the built book: every page in headless Chromium over the DevTools
Protocol, its requests, console, images, MathJax and layout (see :mod:`lander.book.checks`)."""

from __future__ import annotations

import contextlib
import functools
import http.server
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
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
    "--headless",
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
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
    # the reader's window of the layout checks: tables and equations must fit the column
    "--window-size=1280,1000",
)
SETTLE_SECONDS = 0.5


class BrowserCheckError(RuntimeError):
    """The browser check could not run (as opposed to finding problems in the book)."""


class CDPError(RuntimeError):
    """A DevTools Protocol command returned an error."""


class CDPConnection:
    """A minimal synchronous Chrome DevTools Protocol client over one WebSocket.

    Uses flattened sessions: commands for a page carry its ``sessionId``. Events that arrive
    while waiting for a command's reply are queued and handed out by :meth:`next_event`.
    """

    def __init__(self, ws_url: str, timeout: float) -> None:
        import websocket  # the websocket-client package

        self._websocket = websocket
        self._ws = websocket.create_connection(ws_url, timeout=timeout, suppress_origin=True)
        self._timeout = timeout
        self._next_id = 0
        self._events: deque[dict[str, Any]] = deque()

    def close(self) -> None:
        """Close the WebSocket."""
        with contextlib.suppress(Exception):
            self._ws.close()

    def _receive(self, deadline: float) -> dict[str, Any] | None:
        """One message, or None if none arrives before ``deadline`` (a ``time.monotonic``)."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return None
        self._ws.settimeout(remaining)
        try:
            raw = self._ws.recv()
        except self._websocket.WebSocketTimeoutException:
            return None
        return json.loads(raw)

    def send(
        self, method: str, params: dict[str, Any] | None = None, session_id: str | None = None
    ) -> dict[str, Any]:
        """Send a command and wait for its result."""
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session_id is not None:
            message["sessionId"] = session_id
        self._ws.send(json.dumps(message))
        deadline = time.monotonic() + self._timeout
        while True:
            reply = self._receive(deadline)
            if reply is None:
                raise CDPError(f"{method}: no reply within {self._timeout:.0f} s")
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise CDPError(f"{method}: {reply['error'].get('message', reply['error'])}")
                return reply.get("result", {})
            if "method" in reply:
                self._events.append(reply)

    def next_event(self, timeout: float) -> dict[str, Any] | None:
        """The next queued or incoming event, or None after ``timeout`` seconds."""
        if self._events:
            return self._events.popleft()
        message = self._receive(time.monotonic() + timeout)
        while message is not None and "method" not in message:
            message = self._receive(time.monotonic() + timeout)
        return message


def is_local_request(url: str) -> bool:
    """Tell whether a request for ``url`` stays on this machine (or needs no network)."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme in LOCAL_SCHEMES:
        return True
    if scheme in ("http", "https", "ws", "wss"):
        return (parts.hostname or "").lower() in LOCAL_HOSTS
    return False


class _PageRecorder:
    """Turns the CDP events of one page's session into problems and counts."""

    def __init__(self, session_id: str, report: PageReport) -> None:
        self.session_id = session_id
        self.report = report
        self.pending: set[str] = set()
        self.request_urls: dict[str, str] = {}
        self.request_loaders: dict[str, str] = {}
        self.loaded = False
        self.main_frame: str | None = None
        self.last_activity = time.monotonic()

    def handle(self, event: dict[str, Any]) -> None:
        """Record one event (events of other sessions are ignored)."""
        if event.get("sessionId") != self.session_id:
            return
        method = event["method"]
        params = event.get("params", {})
        problems = self.report.problems
        self.last_activity = time.monotonic()
        if method == "Network.requestWillBeSent":
            url = params["request"]["url"]
            self.report.requests += 1
            self.request_urls[params["requestId"]] = url
            self.request_loaders[params["requestId"]] = params.get("loaderId", "")
            # The browser's own favicon request may never report that it finished.
            if not url.startswith(("data:", "blob:")) and not url.endswith("/favicon.ico"):
                self.pending.add(params["requestId"])
            if not is_local_request(url):
                problems.append(f"request leaves localhost: {url}")
        elif method == "Network.webSocketCreated":
            if not is_local_request(params["url"]):
                problems.append(f"WebSocket leaves localhost: {params['url']}")
        elif method == "Network.responseReceived":
            status = params["response"].get("status", 0)
            if status >= 400:
                problems.append(f"HTTP {status} for {params['response']['url']}")
        elif method == "Network.loadingFinished":
            self.pending.discard(params["requestId"])
        elif method == "Network.loadingFailed":
            self.pending.discard(params["requestId"])
            url = self.request_urls.get(params["requestId"], "?")
            if not params.get("canceled"):
                problems.append(f"load failed ({params.get('errorText', '')}): {url}")
        elif method == "Runtime.consoleAPICalled":
            if params.get("type") in ("error", "assert"):
                problems.append("console error: " + _console_text(params.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            text = details.get("exception", {}).get("description") or details.get("text", "")
            problems.append(f"uncaught exception: {text.splitlines()[0] if text else details}")
        elif method == "Log.entryAdded":
            entry = params.get("entry", {})
            if entry.get("level") == "error":
                problems.append(f"browser error: {entry.get('text', '')} {entry.get('url', '')}")
        elif method == "Page.loadEventFired":
            self.loaded = True
        elif method == "Page.frameNavigated":
            frame = params.get("frame", {})
            if frame.get("id") == self.main_frame:
                # Requests of the document that was replaced (a redirect) no longer count.
                loader = frame.get("loaderId")
                self.pending = {r for r in self.pending if self.request_loaders.get(r) == loader}
        elif method == "Page.frameStartedLoading":
            if params.get("frameId") == self.main_frame:
                self.loaded = False

    def settled(self) -> bool:
        """Loaded, nothing in flight, and quiet for :data:`SETTLE_SECONDS`."""
        quiet = time.monotonic() - self.last_activity >= SETTLE_SECONDS
        return self.loaded and not self.pending and quiet


def _console_text(args: Sequence[dict[str, Any]]) -> str:
    """Readable text of the arguments of a console call."""
    parts = []
    for arg in args:
        if "value" in arg:
            parts.append(str(arg["value"]))
        else:
            parts.append(arg.get("description", arg.get("type", "?")))
    return " ".join(parts)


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
def launch_chromium(executable: str, timeout: float) -> Iterator[CDPConnection]:
    """Start headless Chromium with a fresh profile; yield a CDP connection to the browser."""
    with tempfile.TemporaryDirectory(prefix="lander-chromium-") as tmp, _dead_port() as port:
        profile = Path(tmp) / "profile"
        log_path = Path(tmp) / "chromium.log"
        command = [
            executable,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            # Everything not on loopback goes to a proxy that refuses connections, so no
            # request can leave the machine even if a page asks for one.
            f"--proxy-server=http://127.0.0.1:{port}",
            "about:blank",
        ]
        with log_path.open("wb") as log:
            process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        connection: CDPConnection | None = None
        try:
            ws_url = _wait_for_devtools(profile, process, timeout, log_path)
            connection = CDPConnection(ws_url, timeout)
            yield connection
        finally:
            if connection is not None:
                with contextlib.suppress(Exception):
                    connection.send("Browser.close")
                connection.close()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=10)


def _wait_for_devtools(
    profile: Path, process: subprocess.Popen[bytes], timeout: float, log_path: Path
) -> str:
    """Wait for Chromium's ``DevToolsActivePort`` file; return the browser's WebSocket URL."""
    marker = profile / "DevToolsActivePort"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            log = log_path.read_text(errors="replace")[-2000:]
            raise BrowserCheckError(f"chromium exited with status {process.returncode}:\n{log}")
        if marker.is_file():
            lines = marker.read_text().split()
            if len(lines) >= 2:
                return f"ws://127.0.0.1:{lines[0]}{lines[1]}"
        time.sleep(0.05)
    raise BrowserCheckError(f"chromium did not open its DevTools port within {timeout:.0f} s")


def check_page(cdp: CDPConnection, url: str, page: str, timeout: float) -> PageReport:
    """Open ``url`` in a fresh tab and check it (see the module docstring)."""
    report = PageReport(page)
    target = cdp.send("Target.createTarget", {"url": "about:blank"})["targetId"]
    try:
        session = cdp.send("Target.attachToTarget", {"targetId": target, "flatten": True})
        session_id = session["sessionId"]
        recorder = _PageRecorder(session_id, report)
        for domain in ("Page", "Runtime", "Log", "Network"):
            cdp.send(f"{domain}.enable", session_id=session_id)
        cdp.send("Network.setCacheDisabled", {"cacheDisabled": True}, session_id=session_id)
        tree = cdp.send("Page.getFrameTree", session_id=session_id)
        recorder.main_frame = tree["frameTree"]["frame"]["id"]
        recorder.loaded = False
        result = cdp.send("Page.navigate", {"url": url}, session_id=session_id)
        if result.get("errorText"):
            report.problems.append(f"navigation failed: {result['errorText']}")
            return report
        _wait_until_settled(cdp, recorder, timeout)
        inspection = _inspect(cdp, recorder, session_id, timeout)
        while (event := cdp.next_event(0)) is not None:
            recorder.handle(event)
        _judge(report, inspection)
    finally:
        with contextlib.suppress(CDPError):
            cdp.send("Target.closeTarget", {"targetId": target})
    return report


def _wait_until_settled(cdp: CDPConnection, recorder: _PageRecorder, timeout: float) -> None:
    """Feed events to ``recorder`` until the page has settled or ``timeout`` has passed."""
    deadline = time.monotonic() + timeout
    while not recorder.settled():
        if time.monotonic() > deadline:
            state = "loading" if not recorder.loaded else f"{len(recorder.pending)} requests open"
            recorder.report.problems.append(f"page did not settle in {timeout:.0f} s ({state})")
            return
        event = cdp.next_event(0.1)
        if event is not None:
            recorder.handle(event)


def _inspect(
    cdp: CDPConnection, recorder: _PageRecorder, session_id: str, timeout: float
) -> dict[str, Any] | None:
    """Run the in-page inspection script; None (with a problem recorded) if it fails."""
    # Two waits inside the script, each capped, so the reply comes well within the CDP timeout.
    expression = INSPECT_PAGE_JS % {"timeout_ms": int(timeout * 1000 / 3)}
    params = {"expression": expression, "awaitPromise": True, "returnByValue": True}
    last_error = ""
    for _ in range(3):  # a late navigation (e.g. a redirect page) destroys the context
        try:
            result = cdp.send("Runtime.evaluate", params, session_id=session_id)
        except CDPError as error:
            last_error = str(error)
            _wait_until_settled(cdp, recorder, timeout)
            continue
        if "exceptionDetails" in result:
            last_error = result["exceptionDetails"].get("text", "exception")
            _wait_until_settled(cdp, recorder, timeout)
            continue
        return result["result"]["value"]
    recorder.report.problems.append(f"could not inspect the page: {last_error}")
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
        import websocket  # noqa: F401 - fail early with a clear message
    except ImportError:
        print(
            "browser: the websocket-client package is missing; "
            "install it with: pip install 'websocket-client>=1.7,<2'",
            file=sys.stderr,
        )
        return 2
    except BrowserCheckError as error:
        print(f"browser: {error}", file=sys.stderr)
        return 2
    start = time.monotonic()
    reports: list[PageReport] = []
    try:
        with serve_directory(root) as base, launch_chromium(chromium, timeout) as cdp:
            for page in pages:
                report = check_page(cdp, urljoin(base, page), page, timeout)
                reports.append(report)
                status = "ok  " if report.ok else "FAIL"
                print(
                    f"{status} {page} ({report.requests} requests, {report.images} images, "
                    f"{report.math} math, {report.tables} tables, {report.split_words} split "
                    "words)"
                )
                for problem in report.problems:
                    print(f"       {problem}")
    except (BrowserCheckError, CDPError, OSError) as error:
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
