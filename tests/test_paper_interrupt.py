"""End to end: Ctrl-C during a real ``swarmrt paper`` stops its swarms, says how far it got in one line, exits 130.

The paper's command runs in a process of its own (in a scratch directory, where its runs go);
the test sends it SIGINT, as a terminal's Ctrl-C does, once it is in the stage under test.
Bounded in time; every process named in the runs' ``run.json`` is checked gone, and killed by
pid if not, when the test ends.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(400)]

ROOT = Path(__file__).resolve().parent.parent


def _alive(pid: int, cmd: list[str]) -> bool:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z" and argv[: len(cmd)] == [c.encode() for c in cmd]


class _Paper:
    """``python -m swarmrt paper ...`` with its stdout collected by a thread (so the pipe never fills)."""

    def __init__(self, cwd: Path, *flags: str) -> None:
        cmd = [sys.executable, "-m", "swarmrt", "paper", "--robots", "2", "--campaign", "1", *flags]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.p = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=str(cwd), start_new_session=True
        )
        self.out: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.out.append(line.decode(errors="replace"))

    def wait_for(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.out):
                return
            assert self.p.poll() is None, "".join(self.out)
            time.sleep(0.05)
        raise AssertionError(f"{text!r} not printed within {timeout} s: {''.join(self.out)[-2000:]}")

    def end(self, timeout: float) -> str:
        assert self.p.stderr is not None
        err = self.p.stderr.read().decode()  # returns once the process (and what it started) closed it
        self.p.wait(timeout=timeout)
        self._reader.join(timeout=10)
        return err

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
        self.p.wait(timeout=30)


def _runs(cwd: Path) -> list[dict[str, Any]]:
    runs = []
    for path in sorted((cwd / "runs").glob("*/run.json")):
        try:
            runs.append(json.loads(path.read_text()))
        except ValueError:
            continue
    return runs


def _left(runs: list[dict[str, Any]], kill: bool = False) -> list[str]:
    left = []
    for run in runs:
        for name, pid in run["pids"].items():
            if _alive(pid, run["commands"][name]):
                left.append(f"{run['swarm']}/{name}")
                if kill:
                    os.kill(pid, signal.SIGKILL)
    return left


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_while_the_swarms_run_stops_them_all_and_says_so_in_one_line(tmp_path: Path, sig: int) -> None:
    paper = _Paper(tmp_path, "--skip-verify", "--duration", "120", "--world-duration", "0")
    try:
        paper.wait_for("the four swarms run side by side", timeout=60)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # every swarm's processes started, and the swarms under way
            runs = _runs(tmp_path)
            if len(runs) == 4 and all(time.time_ns() > r["start_at_ns"] + 10**9 for r in runs):
                break
            assert paper.p.poll() is None, "".join(paper.out)
            time.sleep(0.1)
        else:
            raise AssertionError("the four swarms did not start within 120 s")
        os.kill(paper.p.pid, sig)
        err = paper.end(timeout=180)
        runs = _runs(tmp_path)
    finally:
        paper.kill()
        _left(_runs(tmp_path), kill=True)
    name = signal.Signals(sig).name
    assert paper.p.returncode == 128 + sig, (paper.p.returncode, err)
    assert "Traceback" not in err, err
    assert err.strip().splitlines() == [
        f"interrupted by {name}: swarmrt paper stopped during the experiment (four swarms over Zenoh); no result"
    ], err
    assert _left(runs) == []
    for run in runs:
        assert "summary" in run, f"{run['swarm']}: its launcher thread never finished"
        summary = json.loads(Path(run["summary"]).read_text())
        assert summary["interrupted"] is True, summary["ended_by"]
        assert summary["ended_by"] == name, summary["ended_by"]
    assert not any("result:" in line for line in paper.out), paper.out[-5:]


def test_ctrl_c_during_the_model_checks_prints_one_line_and_no_traceback(tmp_path: Path) -> None:
    paper = _Paper(tmp_path, "--duration", "5", "--world-duration", "0")
    try:
        paper.wait_for("== verification of", timeout=120)
        os.kill(paper.p.pid, signal.SIGINT)
        err = paper.end(timeout=60)
    finally:
        paper.kill()
        _left(_runs(tmp_path), kill=True)
    assert paper.p.returncode == 130, (paper.p.returncode, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("interrupted by SIGINT: swarmrt paper stopped during "), lines
    assert lines[0].endswith("; no result")
    assert _runs(tmp_path) == [] or "the model checks" not in lines[0]  # no swarm was started during the checks
