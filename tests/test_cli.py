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
    # the sensitivity stage, outside the pipeline, on its own line with its tasks
    assert "beyond the pipeline" in out and "tasks finished (variant, seed)" in out


def test_stage_with_missing_inputs_exits_3(tmp_path, monkeypatch, capsys):
    from lander import artifacts

    monkeypatch.setattr(artifacts, "DATA_ROOT", tmp_path)
    assert main(["run", "select", "--preset", "smoke", "--quiet"]) == 3
    assert "lander run pretrain" in capsys.readouterr().err


def test_status_names_a_corrupt_checkpoint_instead_of_counting_it_as_not_started(
    tmp_path, monkeypatch, capsys
):
    import pytest

    from lander import artifacts
    from lander.book.build import episodes_done
    from lander.config import load_config

    monkeypatch.setattr(artifacts, "DATA_ROOT", tmp_path)
    seed_dir = tmp_path / "smoke" / "pretrain" / "seed_000"
    seed_dir.mkdir(parents=True)
    (seed_dir / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(artifacts.ArtifactError):
        episodes_done(load_config("smoke"), 0)
    assert main(["status", "--preset", "smoke"]) == 0
    assert "seed 0: UNREADABLE" in capsys.readouterr().out
    artifacts.save_torch(seed_dir / "checkpoint.pt", {"no": "episode"})
    with pytest.raises(artifacts.ArtifactError, match="not a pretraining checkpoint"):
        episodes_done(load_config("smoke"), 0)
