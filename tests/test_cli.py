"""The command line: clear errors and exit codes, status output."""

from lander.cli import main


def test_unknown_preset_and_key_exit_2_with_the_valid_choices(capsys):
    assert main(["status", "--preset", "nope"]) == 2
    assert "valid presets" in capsys.readouterr().err
    assert main(["status", "--preset", "smoke", "--set", "dqn.episodez=3"]) == 2
    assert "dqn.episodes" in capsys.readouterr().err
    assert main(["status", "--preset", "smoke", "--backend", "ray", "--set", "run.workers=0"]) == 2


def test_status_lists_every_stage(capsys):
    assert main(["status", "--preset", "smoke"]) == 0
    out = capsys.readouterr().out
    for stage in (
        "demos",
        "pretrain",
        "select",
        "pareto",
        "offline",
        "evaluate",
        "trajectory",
        "timing",
    ):
        assert stage in out
    assert "SMOKE" in out


def test_stage_with_missing_inputs_exits_3(tmp_path, monkeypatch, capsys):
    from lander import artifacts

    monkeypatch.setattr(artifacts, "DATA_ROOT", tmp_path)
    assert main(["run", "select", "--preset", "smoke", "--quiet"]) == 3
    assert "lander run pretrain" in capsys.readouterr().err
