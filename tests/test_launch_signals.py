"""End to end: however a real ``swarmrt up`` ends, no process it started outlives it and its summary is written.

Each test starts ``python -m swarmrt up`` as a real process (a supervisor and two robots over Zenoh on
loopback), ends it one way -- SIGTERM, SIGINT, SIGHUP to the launcher, or an error (its supervisor
killed) -- and checks, by the pids ``run.json`` names, that every child is gone and that
``summary.json`` and ``run.json`` say how the run ended.  Bounded in time; whatever is left is
killed by pid when a test ends.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = str(ROOT / "robots" / "specs" / "paper_corrected.yaml")


def _alive(pid: int, cmd: list[str]) -> bool:
    """Whether ``pid`` is still the process started with ``cmd`` (not gone, not a zombie, not reused)."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z" and argv[: len(cmd)] == [c.encode() for c in cmd]


def _up(run_dir: Path, duration: float = 120) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "swarmrt", "up", "--spec", CORRECTED, "--robots", "2", "--substrate", "simulation"]
    cmd += ["--duration", str(duration), "--run-dir", str(run_dir), "--seed", "3"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # a session of its own, so that only the signal the test sends reaches it
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=str(ROOT), start_new_session=True
    )


def _running(run_dir: Path, launcher: subprocess.Popen[bytes], timeout: float = 90) -> dict[str, Any]:
    """run.json, once the swarm has run for a second and a half past its start."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert launcher.poll() is None, launcher.communicate(timeout=30)
        try:
            run = json.loads((run_dir / "run.json").read_text())
        except (OSError, ValueError):
            run = None
        if run is not None and time.time_ns() > run["start_at_ns"] + 1_500_000_000:
            return dict(run)
        time.sleep(0.1)
    raise AssertionError(f"the swarm did not start within {timeout} s")


def _cleanup(launcher: subprocess.Popen[bytes], run: dict[str, Any] | None) -> None:
    if launcher.poll() is None:
        launcher.kill()
    launcher.communicate(timeout=30)
    for name, pid in (run or {}).get("pids", {}).items():
        if _alive(pid, run["commands"][name]):  # type: ignore[index]
            os.kill(pid, signal.SIGKILL)


def _ended(run_dir: Path, launcher: subprocess.Popen[bytes], run: dict[str, Any], timeout: float = 120) -> str:
    _out, err = launcher.communicate(timeout=timeout)
    left = [name for name, pid in run["pids"].items() if _alive(pid, run["commands"][name])]
    assert left == [], f"still running after the launcher ended: {left}"
    return err.decode()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_to_the_launcher_stops_every_child_and_writes_the_report(tmp_path: Path, sig: signal.Signals) -> None:
    run_dir = tmp_path / "run"
    launcher = _up(run_dir)
    run = None
    try:
        run = _running(run_dir, launcher)
        assert set(run["pids"]) == {"supervisor", "robot-0", "robot-1"}
        os.kill(launcher.pid, sig)
        err = _ended(run_dir, launcher, run)
    finally:
        _cleanup(launcher, run)
    assert launcher.returncode == 128 + sig, (launcher.returncode, err)
    assert "Traceback" not in err, err
    assert f"interrupted by {sig.name}: the swarm was stopped early; its summary is in" in err, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["ended_by"] == sig.name
    assert set(summary["stopped_by"]) == {"supervisor", "robot-0", "robot-1"}
    for robot in ("robot-0", "robot-1"):  # one SIGINT each, and each stopped cleanly by it
        assert summary["stopped_by"][robot] == "SIGINT", summary["stopped_by"]
        assert "while stopping" not in (run_dir / f"{robot}.log").read_text()
    assert (run_dir / "report.json").exists()  # the supervisor was stopped, not orphaned: it wrote its report
    assert summary["rounds_completed"] >= 0
    assert "report_error" not in summary
    after = json.loads((run_dir / "run.json").read_text())
    assert after["ended_by"] == sig.name
    assert after["interrupted"] is True
    assert after["pids"] == run["pids"]
    assert set(after["stopped_by"]) == set(run["pids"])


def test_an_error_in_the_launcher_stops_the_robots_and_writes_the_report(tmp_path: Path) -> None:
    """The supervisor killed under the launcher: the launcher fails with one line, and stops the robots first."""
    run_dir = tmp_path / "run"
    launcher = _up(run_dir)
    run = None
    try:
        run = _running(run_dir, launcher)
        os.kill(run["pids"]["supervisor"], signal.SIGKILL)
        err = _ended(run_dir, launcher, run)
    finally:
        _cleanup(launcher, run)
    assert launcher.returncode == 2, (launcher.returncode, err)
    lines = err.strip().splitlines()
    assert lines == ["swarmrt: error: supervisor exited with code -9; its log says: " + lines[0].split("says: ", 1)[1]]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["ended_by"].startswith("error: supervisor exited with code -9")
    assert summary["stopped_by"]["robot-0"] != ""
    assert summary["stopped_by"]["robot-1"] != ""
    assert "report_error" in summary  # a killed supervisor writes no report: said, not hidden


def test_a_run_that_ends_by_its_duration_writes_the_same_report_not_interrupted(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    launcher = _up(run_dir, duration=3)
    run = None
    try:
        run = _running(run_dir, launcher)
        err = _ended(run_dir, launcher, run)
    finally:
        _cleanup(launcher, run)
    assert launcher.returncode == 0, (launcher.returncode, err)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] is False
    assert summary["ended_by"] == "duration"
    after = json.loads((run_dir / "run.json").read_text())
    assert after["ended_by"] == "duration"
    assert after["summary"] == str(run_dir / "summary.json")
