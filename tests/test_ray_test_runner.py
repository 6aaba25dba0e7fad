"""lander.ray_test_runner on pytest files that end abruptly, fail, or pass: only an abrupt
end (the process gone before its session ended) is retried, and Ray's logs are shown."""

import pytest

from lander import ray_test_runner
from lander.ray_test_runner import ray_log_tails, run_test_file

#: A test file whose test counts its runs in ``runs.txt`` and then does ``BODY``.
TEMPLATE = """
import os
from pathlib import Path

RUNS = Path(__file__).with_name("runs.txt")


def test_body():
    with RUNS.open("a") as f:
        f.write("run\\n")
    runs = len(RUNS.read_text().splitlines())
    {body}
"""


def _test_file(tmp_path, body):
    path = tmp_path / "test_case.py"
    path.write_text(TEMPLATE.format(body=body))
    return str(path), tmp_path / "runs.txt"


@pytest.fixture
def no_ray_logs(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "no-ray"))


def test_an_abrupt_end_is_rerun_once_and_reported(tmp_path, capfd, no_ray_logs):
    path, runs = _test_file(tmp_path, "if runs == 1: os._exit(1)")
    assert run_test_file(path, ["-q", "-p", "no:cacheprovider"]) == 0
    assert len(runs.read_text().splitlines()) == 2
    out = capfd.readouterr().out
    assert "ended (status 1) before its session did" in out and "once more" in out
    assert "no Ray logs under" in out


def test_two_abrupt_ends_fail(tmp_path, capfd, no_ray_logs):
    path, runs = _test_file(tmp_path, "os._exit(1)")
    assert run_test_file(path, ["-q", "-p", "no:cacheprovider"]) == 1
    assert len(runs.read_text().splitlines()) == 2
    assert "every attempt ended abruptly" in capfd.readouterr().out


def test_a_killed_process_fails_with_a_positive_status(tmp_path, no_ray_logs):
    path, _ = _test_file(tmp_path, "import signal; os.kill(os.getpid(), signal.SIGKILL)")
    assert run_test_file(path, ["-q", "-p", "no:cacheprovider"], reruns=0) == 1


def test_a_failing_test_is_never_rerun(tmp_path, no_ray_logs):
    path, runs = _test_file(tmp_path, "assert runs == 2")  # a rerun would pass
    assert run_test_file(path, ["-q", "-p", "no:cacheprovider"]) == 1
    assert len(runs.read_text().splitlines()) == 1


def test_a_passing_file_runs_once(tmp_path, no_ray_logs):
    path, runs = _test_file(tmp_path, "assert runs == 1")
    assert run_test_file(path, ["-q", "-p", "no:cacheprovider"]) == 0
    assert len(runs.read_text().splitlines()) == 1


def test_a_missing_file_is_an_error_not_a_rerun(tmp_path):
    with pytest.raises(FileNotFoundError, match="no test file"):
        run_test_file(str(tmp_path / "absent.py"))


def test_log_tails_show_the_last_lines_of_each_ray_log(tmp_path):
    logs = tmp_path / "ray" / "session_latest" / "logs"
    logs.mkdir(parents=True)
    (logs / "raylet.out").write_text("\n".join(f"line {i}" for i in range(40)))
    (logs / "python-core-driver-01_7.log").write_text("Exiting because the local Raylet is dead")
    (logs / "worker-1.out").write_text("not shown")
    text = ray_log_tails(logs, lines=3)
    assert "line 37\nline 38\nline 39" in text and "line 36" not in text
    assert "the local Raylet is dead" in text and "not shown" not in text


def test_ray_logs_folder_follows_ray_tmpdir(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    assert ray_test_runner.ray_logs_folder() == tmp_path / "ray" / "session_latest" / "logs"


def test_usage_without_a_file(capsys):
    assert ray_test_runner.main([]) == 2
    assert "usage" in capsys.readouterr().out
