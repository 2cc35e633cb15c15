"""End to end: ``swarmrt conform`` on the recordings of a real run, and on copies of them with one fault put in.

One scenario over real Zenoh on loopback: two robots of the corrected design, the first to enter
path_finding killed (SIGKILL) there and restarted 2 s later, so that it resumes from a durable
record that holds its promise and its round.  The run's recordings conform.  Then a copy of the run
directory is edited, one fault at a time, as a faulty robot would have recorded it: (a) the
restarted robot resumes from a durable record rolled back to a first boot's, (b) a robot accepts
a message twice, (c) a robot takes a transition its FSM does not allow.  Each is exit 1 naming the
event.  Bad input (no directory, no recordings, a file that is not MCAP, a recording made before
traces were kept) is one line and exit 2.  The scenario's launcher stops every process by its pid.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarmrt.core.consensus import Durable
from swarmrt.runtime.recording import EVENT_SCHEMA, TRANSITION_SCHEMA, TRANSITION_TOPIC, Recorder, read_records
from swarmrt.runtime.trace import TRACE_SCHEMA, TRACE_TOPIC, durable_to_obj

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240), pytest.mark.recordings_edited]

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "robots" / "specs" / "paper_corrected.yaml"
SCHEMAS = {TRANSITION_TOPIC: TRANSITION_SCHEMA, TRACE_TOPIC: TRACE_SCHEMA}


def swarmrt(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmrt", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate(timeout=10)
        pytest.fail(f"swarmrt {' '.join(args)} overran {timeout} s:\n{out[-3000:]}{err[-3000:]}")
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("conform")
    scenario = {
        "name": "conform-kill-master",
        "about": "the first robot to enter path_finding is killed there and restarted 2 s later",
        "swarm": {"spec": str(SPEC), "robots": 2, "substrate": "physical", "duration": 12, "seed": 3},
        "steps": [
            {"id": "kill", "at": 1, "when": {"enters": "path_finding"}, "do": "kill", "robot": "$robot", "for": 2}
        ],
        "checks": {"live_within_s": 10, "min_rounds": 1},
    }
    (tmp / "scenario.yaml").write_text(yaml.safe_dump(scenario, sort_keys=False), encoding="utf-8")
    r = swarmrt("scenario", str(tmp / "scenario.yaml"), "--run-dir", str(tmp / "run"), "--quiet")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    restarted(tmp / "run")  # the kill was carried out, and the robot came back
    return tmp / "run"


def restarted(run_dir: Path) -> int:
    files = sorted(run_dir.glob("robot-*.1.mcap"))
    assert len(files) == 1, sorted(p.name for p in run_dir.iterdir())
    return int(files[0].name.split("-")[1].split(".")[0])


def edited(run: Path, tmp_path: Path, name: str, edit: Any) -> Path:
    """A copy of the run directory whose recording ``name`` went through ``edit(records) -> records``."""
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    path = copy / name
    records = [(t, r) for t, r, _ in read_records(path)]
    records = edit(records)
    with Recorder(path, fsync=False) as out:
        for topic in dict.fromkeys(t for t, _ in records):
            schema = SCHEMAS.get(topic, EVENT_SCHEMA)
            out.channel(topic, schema["title"], schema)
        for topic, rec in records:
            out.write(topic, rec, int(rec.get("wall_ns", 0)))
    return copy


def conform(run_dir: Path) -> subprocess.CompletedProcess[str]:
    return swarmrt("conform", str(run_dir), timeout=60)


def test_the_real_run_conforms(run: Path) -> None:
    r = conform(run)
    assert r.returncode == 0, r.stdout + r.stderr
    line = r.stdout.strip()
    assert line.startswith("conform: 2 robots (3 incarnations), ")
    assert "\n" not in line
    assert "every trace is a run of the model (paper-corrected, k=2, correct)" in line


def test_a_durable_record_rolled_back_across_the_restart_is_caught(run: Path, tmp_path: Path) -> None:
    me = restarted(run)

    def roll_back(records: list[tuple[str, dict[str, Any]]]) -> list[tuple[str, dict[str, Any]]]:
        start = next(r for t, r in records if t == TRACE_TOPIC and r["kind"] == "start")
        assert start["durable"] not in (None, durable_to_obj(Durable()))  # it had promised before it was killed
        start["durable"] = durable_to_obj(Durable())
        return records

    r = conform(edited(run, tmp_path, f"robot-{me}.1.mcap", roll_back))
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stdout.startswith(f"conform: robot {me}, incarnation 1, event 1 (t=")
    assert "a restart from the durable record" in r.stdout
    assert "(what the crash model keeps)" in r.stdout


def test_a_message_accepted_twice_is_caught(run: Path, tmp_path: Path) -> None:
    def twice(records: list[tuple[str, dict[str, Any]]]) -> list[tuple[str, dict[str, Any]]]:
        i = next(i for i, (t, r) in enumerate(records) if t == TRACE_TOPIC and r["kind"] == "deliver")
        nxt = next(
            j for j in range(i + 1, len(records)) if records[j][0] == TRACE_TOPIC and records[j][1]["kind"] != "send"
        )
        return [*records[:nxt], (TRACE_TOPIC, {**records[i][1], "wall_ns": records[nxt][1]["wall_ns"]}), *records[nxt:]]

    r = conform(edited(run, tmp_path, "robot-0.mcap", twice))
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stdout.startswith("conform: robot 0, incarnation 0, event ")
    assert "accepted twice (first as event " in r.stdout


def test_a_transition_the_fsm_does_not_allow_is_caught(run: Path, tmp_path: Path) -> None:
    def skip_detection(records: list[tuple[str, dict[str, Any]]]) -> list[tuple[str, dict[str, Any]]]:
        i = next(i for i, (t, r) in enumerate(records) if t == TRACE_TOPIC and r.get("label") == "locate")
        records[i][1].update(label="detect", dst="consensus")
        records[i + 1][1].update(label="detect", dst="consensus")
        return records

    r = conform(edited(run, tmp_path, "robot-0.mcap", skip_detection))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "event detect (idle -> consensus) in state idle; the model expected one the FSM allows there: " in r.stdout
    assert r.stdout.rstrip().endswith("locate (idle -> detection)")


def test_bad_input_is_one_line_and_exit_2(run: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    garbage = tmp_path / "garbage"
    shutil.copytree(run, garbage)
    (garbage / "robot-0.mcap").write_bytes(b"this is no recording\n" * 4)
    old = edited(run, tmp_path, "robot-0.mcap", lambda recs: [(t, r) for t, r in recs if t != TRACE_TOPIC])
    cases = {
        tmp_path / "nowhere": "is not a run directory (no such directory)",
        empty: "holds no robot recordings",
        garbage: "is not an MCAP recording",
        old: "has no /robot/trace channel: recorded before traces were kept",
    }
    for where, said in cases.items():
        r = conform(where)
        assert r.returncode == 2, (where, r.stdout, r.stderr)
        assert r.stdout == "", r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert said in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
