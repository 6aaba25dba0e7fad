"""Run a test file that starts Ray in a pytest process of its own, as ``make test`` does.

A Ray driver whose local raylet dies does not raise: Ray's core worker ends the process
(``_exit(1)``, "the local Raylet is dead"), so pytest stops mid-line with no failure, no
summary and exit status 1, and nothing says why (Ray's reason is in its log folder). This
runner tells that apart from a session that finished with failing tests: pytest writes its
JUnit report when the session ends, failing or not, so a non-zero exit without the report
is a process ended from outside the tests. Then it prints the tail of Ray's logs of the
newest session and runs the file once more; a test that fails, or a second abrupt end, is
a failure. Usage: ``python -m lander.ray_test_runner tests/test_ray.py [pytest args...]``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

#: How many times a test file whose pytest process ended abruptly is run again.
RERUNS_AFTER_ABRUPT_END = 1
#: Lines of each Ray log shown after an abrupt end.
LOG_TAIL_LINES = 25
#: Ray's logs that say why a node or driver ended (under ``session_latest/logs``).
RAY_LOGS = ("raylet.out", "raylet.err", "gcs_server.out", "python-core-driver-*.log")


def ray_logs_folder() -> Path:
    """Where Ray's newest session keeps its logs: ``$RAY_TMPDIR`` (else the system's temp
    folder), then ``ray/session_latest/logs``, as Ray itself chooses."""
    root = os.environ.get("RAY_TMPDIR") or tempfile.gettempdir()
    return Path(root, "ray", "session_latest", "logs")


def ray_log_tails(folder: Path | None = None, lines: int = LOG_TAIL_LINES) -> str:
    """The last ``lines`` lines of each of :data:`RAY_LOGS` in ``folder`` (default: the
    newest session's), or a sentence saying there are none."""
    folder = ray_logs_folder() if folder is None else folder
    files = sorted({p for pattern in RAY_LOGS for p in folder.glob(pattern)})
    if not files:
        return f"(no Ray logs under {folder})"
    parts = []
    for path in files:
        text = path.read_text(errors="replace").splitlines()[-lines:]
        parts.append(f"== {path} (last {len(text)} lines)\n" + "\n".join(text))
    return "\n".join(parts)


def run_test_file(
    path: str, pytest_args: Sequence[str] = (), reruns: int = RERUNS_AFTER_ABRUPT_END
) -> int:
    """Run pytest on ``path`` in a process of its own; return its exit status.

    An abrupt end (non-zero status and no JUnit report) prints Ray's log tails and is
    retried up to ``reruns`` times; a finished session is never retried, whatever its
    result. The status returned is the last attempt's (an abrupt end is never 0).
    """
    if not Path(path).is_file():
        raise FileNotFoundError(f"no test file {path!r}")
    for attempt in range(reruns + 1):
        with tempfile.TemporaryDirectory(prefix="lander-pytest-") as tmp:
            report = Path(tmp, "junit.xml")
            cmd = [sys.executable, "-m", "pytest", path, f"--junitxml={report}", *pytest_args]
            status = subprocess.run(cmd, check=False).returncode
            finished = report.exists()
        if status == 0 or finished:
            return status
        print(
            f"\n{path}: the pytest process ended (status {status}) before its session did; "
            f"no test reported a failure. Ray's logs of its newest session:\n{ray_log_tails()}",
            flush=True,
        )
        if attempt < reruns:
            print(f"{path}: running it once more (attempt {attempt + 2})", flush=True)
    print(f"{path}: every attempt ended abruptly", flush=True)
    return status if status > 0 else 1  # a signal's negative status, as a shell's failure


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lander.ray_test_runner FILE [pytest args...]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0].startswith("-"):
        print("usage: python -m lander.ray_test_runner TEST_FILE [pytest args...]")
        return 2
    return run_test_file(args[0], args[1:])


if __name__ == "__main__":
    raise SystemExit(main())
