"""End to end: the shipped fault scenarios and ``swarmrt inject`` against real processes over real Zenoh.

Each scenario runs as a user runs it, ``python -m swarmrt scenario FILE`` in a subprocess: a
supervisor and three robot processes on loopback (peer mode, no router), the faults carried out
by signals on the launcher's pids and by sealed commands the robots confirm.  Every process is
stopped by pid when the run ends (the scenario runner's launcher does it; the test kills the
runner's whole process group if it overruns).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parent.parent
FAULTS = ROOT / "swarmrt" / "ops" / "scenarios"
CORRECT_SCENARIOS = sorted(p.stem for p in FAULTS.glob("*.yaml") if p.stem != "flawed-race")


def swarmrt(*args: str, timeout: float = 150.0) -> subprocess.CompletedProcess[str]:
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmrt", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate(timeout=10)
        pytest.fail(f"swarmrt {' '.join(args)} overran {timeout} s:\n{out[-3000:]}")
    return subprocess.CompletedProcess(p.args, p.returncode, out, "")


def test_shipped_scenarios_are_the_classic_ones() -> None:
    assert set(CORRECT_SCENARIOS) >= {
        "robot-killed-during-consensus",
        "master-killed-after-sync",
        "partition-isolates-master",
        "loss-bursts",
        "frozen-robot",
        "hlc-skew",
        "nemesis",
    }


@pytest.mark.parametrize("name", CORRECT_SCENARIOS)
def test_corrected_design_survives_every_shipped_scenario(tmp_path: Path, name: str) -> None:
    run = swarmrt("scenario", str(FAULTS / f"{name}.yaml"), "--run-dir", str(tmp_path / "run"))
    report = json.loads((tmp_path / "run" / "scenario.json").read_text())
    assert run.returncode == 0, run.stdout[-4000:]
    assert not report["safety_violated"]
    assert report["illegal_meta_states"] == 0
    assert report["consensus_disagreements"] == 0
    assert report["failures"] == [], report["failures"]
    # liveness came back after the last fault, within the scenario's bound
    live = report["liveness"]
    assert live["first_progress_after_s"] is not None
    assert live["first_progress_after_s"] - live["last_fault_end_s"] <= live["within_s"]
    done = [a for a in report["played"] if "outcome" in a]
    assert done, "no fault was carried out"
    assert not [a for a in done if str(a["outcome"]).startswith("failed")], done
    # every network fault was confirmed by the robots it was meant for
    assert not [a for a in report["played"] if "unconfirmed" in a], report["played"]
    sent = [a for a in done if a["outcome"] == "sent" and a["do"] != "pause-world"]
    confirmed = [a for a in report["played"] if "confirmed" in a]
    assert len(confirmed) == len(sent)
    assert "== safe, live, every check passed (exit 0)" in run.stdout
    # told as it went, in seconds since the run's start: each step, the heal and the recovery; no raw HLC
    assert re.search(r"^>> t=\+\d+\.\ds ", run.stdout, re.M), run.stdout[-3000:]
    assert re.search(r"^== t=\+\d+\.\ds (healed|no fault left to end)", run.stdout, re.M), run.stdout[-3000:]
    assert re.search(r"^== t=\+\d+\.\ds recovered: robot \d ", run.stdout, re.M), run.stdout[-3000:]
    assert not re.search(r"\(\d{12,}, \d+\)", run.stdout), run.stdout[-3000:]


def test_a_killed_master_is_a_crash_and_a_rejoin_and_the_partition_is_seen_by_the_robots(tmp_path: Path) -> None:
    run = swarmrt("scenario", str(FAULTS / "partition-isolates-master.yaml"), "--run-dir", str(tmp_path / "run"))
    assert run.returncode == 0, run.stdout[-3000:]
    report = json.loads((tmp_path / "run" / "scenario.json").read_text())
    isolated = report["played"][0]["matched_robot"]
    stats = {int(p.stem.split("-")[1]): json.loads(p.read_text()) for p in (tmp_path / "run").glob("robot-*.json")}
    # the isolated master dropped what the others sent while cut off, and they dropped what it sent
    assert stats[isolated]["stats"].get("faulted-partition", 0) > 0
    others = [r for r in stats if r != isolated]
    assert all(stats[r]["links"][str(isolated)]["faulted"] > 0 for r in others), {r: stats[r]["links"] for r in others}
    assert "partition" in run.stdout


def test_flawed_design_is_caught_under_the_scenario_that_provokes_it(tmp_path: Path) -> None:
    run = swarmrt("scenario", str(FAULTS / "flawed-race.yaml"), "--run-dir", str(tmp_path / "run"))
    report = json.loads((tmp_path / "run" / "scenario.json").read_text())
    assert run.returncode == 1, run.stdout[-3000:]
    assert report["safety_violated"]
    assert report["illegal_meta_states"] >= 1
    assert "!! " in run.stdout
    assert "illegal-meta-state" in run.stdout
    assert "SAFETY VIOLATED (exit 1)" in run.stdout


def _wait_for(path: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert path.exists(), f"{path} did not appear within {timeout} s"


def test_inject_cli_against_a_running_swarm(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    spec = str(ROOT / "robots" / "specs" / "paper_corrected.yaml")
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarmrt",
            "up",
            "--spec",
            spec,
            "--duration",
            "22",
            "--seed",
            "3",
            "--run-dir",
            str(run_dir),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        _wait_for(run_dir / "run.json", 20)
        time.sleep(4.0)  # the FSMs start about 2.4 s after launch
        d = ["--run-dir", str(run_dir)]
        # long enough that robot 1's restart below (and its RESYNC) falls inside it even on a busy machine
        loss = swarmrt("inject", *d, "loss", "100%", "--for", "6", "--id", "blackout", timeout=40)
        assert loss.returncode == 0, loss.stdout
        assert "loss 100% on all links for 6 s [blackout]: confirmed by robot(s) 0, 1, 2" in loss.stdout
        bad = swarmrt("inject", *d, "partition", "0,5|1", timeout=40)
        assert bad.returncode == 2, bad.stdout
        assert "robot 5" in bad.stdout, bad.stdout
        assert "ids 0..2" in bad.stdout, bad.stdout
        pid_before = json.loads((run_dir / "run.json").read_text())["pids"]["robot-1"]
        kill = swarmrt("inject", *d, "kill", "1", timeout=40)
        assert kill.returncode == 0, kill.stdout
        assert "robot-1" in kill.stdout, kill.stdout
        assert "SIGKILL" in kill.stdout, kill.stdout
        time.sleep(1.0)
        again = swarmrt("inject", *d, "restart", "1", timeout=40)
        assert again.returncode == 0, again.stdout
        assert "restarted" in again.stdout, again.stdout
        out, _ = up.communicate(timeout=90)
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.communicate(timeout=10)
    assert up.returncode == 0, out[-3000:]
    report = json.loads((run_dir / "report.json").read_text())
    assert report["crashes"] >= 1
    assert report["rejoins"] >= 1
    assert report["illegal_meta_states"] == 0
    assert report["consensus_disagreements"] == 0
    robot0 = json.loads((run_dir / "robot-0.json").read_text())
    robot2 = json.loads((run_dir / "robot-2.json").read_text())
    # the blackout dropped what reached the robots that lived through it (the restarted robot's RESYNC at least)
    assert robot0["stats"].get("faulted-loss", 0) + robot2["stats"].get("faulted-loss", 0) > 0
    assert [c["command"] for c in robot0["faults"]["commands"]] == ["loss 100% on all links for 6 s"]
    # the launcher keeps run.json's pids current: the restarted robot's pid is the new process's
    assert json.loads((run_dir / "run.json").read_text())["pids"]["robot-1"] != pid_before
