"""``swarmrt dash --replay``: a finished run's MCAP recordings played into the dashboard's model.

The end-to-end test records a real run (real processes over Zenoh on loopback) and checks the
replay's last frame against the run's ``report.json``; the others use recordings written with
the project's recorder, one of them cut short as a killed robot leaves it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from harness.run_json import write_run_json
from rich.console import Console

from swarmrt.ops import dash
from swarmrt.ops.dashboard._replay import Player, load_run
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.recording import (
    EVENT_TOPIC,
    VERDICT_TOPIC,
    open_supervisor_log,
    open_transition_log,
)

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = ROOT / "robots" / "specs" / "paper_corrected.yaml"
FLAWED = ROOT / "robots" / "specs" / "paper_flawed.yaml"
S = 1_000_000_000  # ns per second
START = 1_700_000_000 * S  # the run's start_at_ns


class Clock:
    """A monotonic clock a test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _transition(robot: int, src: str, dst: str, label: str, step: int, at_s: float) -> dict[str, Any]:
    ns = START + int(at_s * S)
    return {
        "robot": robot,
        "src": src,
        "dst": dst,
        "label": label,
        "round": -1,
        "hlc": [ns, 0],
        "seq": step + 1,
        "step": step,
        "master": -1,
        "restarts": 0,
        "wall_ns": ns,
    }


def _write_run(d: Path, *, cut_robot_1: bool = False) -> Path:
    """A flawed-design run of 10 s: robots 0 and 1 path finding at once from 4.5 s to 5.001 s, all stop at 10 s."""
    d.mkdir(parents=True)
    write_run_json(d, spec=str(FLAWED), robots=3, swarm="replay-test", start_at_ns=START)
    boot, stop = ("idle", "idle", "boot", 0.0), ("path_following", "path_following", "stop", 10.0)
    moves = {
        0: [boot, ("idle", "detection", "locate", 2.0), ("detection", "path_finding", "detect", 4.0),
            ("path_finding", "path_following", "f", 6.0), stop],
        1: [boot, ("idle", "detection", "locate", 3.0), ("detection", "path_finding", "detect", 4.5),
            ("path_finding", "path_following", "f", 5.0 + 1e-3), stop],
        2: [boot, ("idle", "idle", "stop", 10.0)],
    }  # fmt: skip
    for robot, steps in moves.items():
        with open_transition_log(d / f"robot-{robot}.mcap", fsync=False) as rec:
            for step, (src, dst, label, at) in enumerate(steps):
                body = _transition(robot, src, dst, label, step, at)
                rec.write("/robot/transition", body, body["wall_ns"])
    if cut_robot_1:  # killed while writing its last record: no footer, a partial record
        path = d / "robot-1.mcap"
        data = path.read_bytes()
        cut = data.rfind(b"stop")
        path.write_bytes(data[: cut + 2])
    with open_supervisor_log(d / "supervisor.mcap", fsync=False) as sup:
        for robot in range(3):
            sup.write(EVENT_TOPIC, {"kind": "presence", "robot": robot, "alive": True, "why": "proven"}, START)
        verdict = {"verdict": "illegal-meta-state", "text": "one-path-finder violated by robots 0, 1", "robots": [0, 1]}
        sup.write(VERDICT_TOPIC, {**verdict, "round": -1, "start": [START, 0], "end": None}, START + int(4.52 * S))
        for robot in range(3):
            alive = {"kind": "presence", "robot": robot, "alive": False, "why": "token-lost"}
            sup.write(EVENT_TOPIC, alive, START + int(10.2 * S))
    return d


def test_the_player_moves_at_its_speed_pauses_and_stops_at_the_end(tmp_path: Path) -> None:
    rec = load_run(_write_run(tmp_path / "run"))
    clock = Clock()
    p = Player(rec, 4.0, clock)
    assert p.position() == rec.start
    clock.t += 1.0
    assert p.position() == pytest.approx(rec.start + 4.0)
    p.set_paused(True)
    clock.t += 5.0
    assert p.position() == pytest.approx(rec.start + 4.0)
    p.set_paused(False)
    p.set_speed(0.5)
    clock.t += 2.0
    assert p.position() == pytest.approx(rec.start + 5.0)
    clock.t += 1000.0
    assert p.position() == rec.end
    with pytest.raises(ValueError):
        Player(rec, 0.0, clock)


def test_a_replay_plays_the_same_view_on_a_virtual_clock(tmp_path: Path) -> None:
    clock = Clock()
    d = dash.ReplayDash(load_run(_write_run(tmp_path / "run")), 1.0, clock)
    assert d.replay.recording.start == pytest.approx(START / S)
    clock.t += 4.7  # 4.7 s into the run: both robots path finding
    d.frame()
    snap = d.model.snapshot(d.player.position())
    assert snap.meta == ("path_finding", "path_finding", "idle")
    assert snap.verdict == "ILLEGAL"
    assert snap.ended is None
    assert [v.verdict for v in snap.verdicts] == ["illegal-meta-state"]
    d.on_key("+")
    assert d.player.speed == 2.0
    assert d.view.speed == 2.0
    d.on_key("p")
    assert d.player.paused
    assert "REPLAY 4.7s of 10.2s ×2" in d.mode()
    d.on_key("p")
    clock.t += 100.0
    console = Console(record=True, width=140)
    console.print(d.frame())
    text = console.export_text()
    assert "REPLAY ended of 10.2s ×2" in text
    assert "RUN ENDED at 10.2s: the meta-state was seen illegal 1 time, 501.0 ms in all" in text
    assert d.model.snapshot(d.player.position()).illegal == ((START / S + 4.5, START / S + 5.001),)
    d.on_key("q")
    assert d.quit.is_set()


def test_a_killed_robots_cut_recording_is_replayed_up_to_its_last_whole_record(tmp_path: Path) -> None:
    rec = load_run(_write_run(tmp_path / "run", cut_robot_1=True))
    steps = [it.body.step for it in rec.items if it.what == "transition" and it.body.robot == 1]
    assert steps == [0, 1, 2, 3]  # its stop was cut off
    d = dash.ReplayDash(rec, 1.0, Clock())
    d.replay.feed(rec.end)
    snap = d.model.snapshot(rec.end)
    assert snap.robots[1].status == "crashed"  # its token went without its stop: not known to be a clean stop
    assert snap.ended == pytest.approx(rec.end)  # the recordings end: the run did


def test_bad_replay_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert dash.main(["--replay", str(tmp_path / "nowhere"), "--once"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dash: error: --replay")
    assert "no run.json" in err
    assert "\n" not in err
    (tmp_path / "empty").mkdir()
    write_run_json(tmp_path / "empty", spec=str(CORRECTED))
    assert dash.main(["--replay", str(tmp_path / "empty"), "--once"]) == 2
    assert "no recordings there" in capsys.readouterr().err
    (tmp_path / "empty" / "robot-0.mcap").write_text("not mcap")
    assert dash.main(["--replay", str(tmp_path / "empty"), "--once"]) == 2
    assert "not an MCAP recording" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        dash.main(["--replay", str(tmp_path / "empty"), "--speed", "0"])
    assert exc.value.code == 2
    assert "--speed" in capsys.readouterr().err


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_a_real_recorded_run_replays_to_its_reports_verdicts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    Swarm(UpOptions(spec=str(FLAWED), substrate="simulation", duration=6, seed=3, run_dir=str(run_dir))).run()
    report = json.loads((run_dir / "report.json").read_text())
    d = dash.ReplayDash(load_run(run_dir), 1.0, Clock())
    d.replay.feed(d.replay.recording.end)
    snap = d.model.snapshot(d.replay.recording.end)
    assert [(v.verdict, v.text) for v in snap.verdicts] == [(v["verdict"], v["text"]) for v in report["verdicts"]][-8:]
    assert len(snap.illegal) == len(report["illegal_intervals"])
    assert d.model.transitions == report["events"]
    assert snap.verdict == "ENDED"
    assert all(r.status == "stopped" for r in snap.robots)
    assert dash.main(["--replay", str(run_dir), "--once", "--width", "200"]) == 0
    out = capsys.readouterr().out
    assert "REPLAY ended of" in out.splitlines()[0]
    seen = (
        "never seen illegal"
        if not report["illegal_intervals"]
        else f"seen illegal {len(report['illegal_intervals'])} time"
    )
    assert "RUN ENDED at" in out
    assert seen in out
    for v in report["verdicts"][-8:]:
        assert f"{v['verdict']}: {v['text']}"[:60] in out


@pytest.mark.parametrize("text", ["[1, 2]", "{not json", '"a string"'])
def test_a_run_json_that_is_not_an_object_is_one_line_for_inject_and_dash(tmp_path: Path, text: str) -> None:
    """`swarmrt inject restart N --run-dir` read run.json as a dict: a JSON array there ended in an AttributeError."""
    from swarmrt.core.errors import UsageError
    from swarmrt.ops.inject import request_process_fault

    (tmp_path / "run.json").write_text(text)
    with pytest.raises(UsageError, match=r"run\.json"):
        request_process_fault(tmp_path, "restart", 1, timeout=1.0)
    with pytest.raises(UsageError, match=r"run\.json"):
        load_run(tmp_path)
