"""`swarmrt up` refuses bad input before it starts any process: one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmrt.cli.commands import main

FLAWED = str(Path(__file__).resolve().parent.parent / "robots" / "specs" / "paper_flawed.yaml")


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--spec", "nope.yaml"], "nope.yaml: no such file"),
        (["--spec", FLAWED, "--substrate", "moon"], "unknown profile 'moon'"),
        (["--spec", FLAWED, "--substrate", "simulation", "--sub", "loss=2"], "loss"),
        (["--spec", FLAWED, "--sub", "latency_s=-1"], "latency_s"),
        (["--spec", FLAWED, "--env", "locate=abc"], "--env 'locate=abc'"),
        (["--spec", FLAWED, "--env", "weight.detect=-1"], "weight.detect"),
        (["--spec", FLAWED, "--robots", "1"], "at least 2 robots"),
        (["--spec", FLAWED, "--variant", "x"], "--variant 'x'"),
        (["--spec", FLAWED, "--duration", "-3"], "--duration -3"),
    ],
)
def test_up_rejects_bad_input_with_one_line(argv, says, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["up", *argv]) == 2
    err = capsys.readouterr().err
    assert says in err
    assert err.count("\n") == 1
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists()  # nothing was started


def test_supervise_and_robot_processes_report_bad_input(capsys, tmp_path):
    from robots.process import main as robot

    assert main(["supervise", "--spec", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err
    assert robot(["--id", "5", "--spec", FLAWED, "--run-dir", str(tmp_path)]) == 2
    assert "--id 5" in capsys.readouterr().err
    key = tmp_path / "k"
    key.write_text("zz")
    assert robot(["--id", "0", "--spec", FLAWED, "--key-file", str(key), "--run-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(key) in err
    assert "zz" not in err.replace(str(key), "")
