"""A run's typed summaries (:mod:`swarmrt.runtime.summary`) and the rules that judge it (:mod:`swarmrt.runtime.judge`).

``summary.json`` and ``run.json`` are read back by the campaign, the scenario runner and the
tests, so their layout must not move: a file the launcher writes reads back and writes out
again byte for byte, and a malformed one is refused with one line naming the file and the
key path.  The launcher's files here are written by :meth:`Swarm.finish` itself, over the
report a simulated supervisor would write, so no process needs to start.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import load_spec
from swarmrt.runtime.judge import (
    SAFETY_VERDICTS,
    first_safety_violation,
    judge_sim_run,
    safety_violated,
    scenario_exit_code,
    scenario_failures,
    scenario_verdict,
)
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.monitor import DISAGREEMENTS
from swarmrt.runtime.run_info import RunInfo, RunNetwork
from swarmrt.runtime.substrate import load_profile
from swarmrt.runtime.summary import RunCounts, RunSummary
from swarmrt.sim.engine import Sim

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
FLAWED = str(SPECS / "paper_flawed.yaml")


def _finished_run(tmp_path: Path, seed: int = 15) -> Swarm:
    """A launcher's run directory, finished: the supervisor's report is a simulated run's (seed 15: unsafe)."""
    spec = load_spec(FLAWED)
    sim = Sim(spec, load_profile("physical", spec), seed=seed)
    result = sim.play(None, 6.0)
    swarm = Swarm(UpOptions(spec=FLAWED, duration=6, seed=seed, run_dir=str(tmp_path / "run")))
    report = {**result.summary, "rejected": {"bad-mac": 2}, "verdicts": result.verdicts}
    (swarm.run_dir / "report.json").write_text(json.dumps(report))
    (swarm.run_dir / "robot-0.json").write_text(json.dumps({"stats": {"sent": 7}, "rejected": {"stale": 1}}))
    swarm.finish()
    return swarm


def test_a_summary_written_by_the_launcher_reads_back_and_writes_out_byte_for_byte(tmp_path: Path) -> None:
    swarm = _finished_run(tmp_path)
    path = swarm.run_dir / "summary.json"
    text = path.read_text()
    s = RunSummary.from_json(path)
    assert swarm.result is not None
    assert s.to_dict() == swarm.result.to_dict()
    assert s.to_dict() == json.loads(text)
    assert list(s.to_dict()) == list(json.loads(text))  # the keys in the file's order
    s.to_json(tmp_path / "again.json")
    assert (tmp_path / "again.json").read_text() == text
    assert (s.messages_sent, s.messages_rejected) == (7, 3)
    assert s.counts.illegal_meta_states >= 1
    assert safety_violated(s)
    assert safety_violated(s.counts)
    assert s.ended_by == "duration"
    assert not s.interrupted


def test_run_json_reads_back_and_writes_out_byte_for_byte(tmp_path: Path) -> None:
    swarm = _finished_run(tmp_path)
    path = swarm.run_dir / "run.json"
    text = path.read_text()
    info = RunInfo.from_json(path)
    assert info.end is not None
    assert info.end.ended_by == "duration"
    assert info.end.summary == str(swarm.run_dir / "summary.json")
    assert (info.swarm, info.robots, info.launcher_pid) == (swarm.swarm, swarm.k, info.launcher_pid)
    info.to_json(tmp_path / "run.json")
    assert (tmp_path / "run.json").read_text() == text


def test_a_run_without_the_supervisors_report_says_so_in_its_summary(tmp_path: Path) -> None:
    swarm = Swarm(UpOptions(spec=FLAWED, duration=0, run_dir=str(tmp_path / "run")))
    swarm.cancel()
    swarm.finish()
    s = RunSummary.from_json(swarm.run_dir / "summary.json")
    assert s.report_error is not None
    assert "the supervisor wrote no report" in s.report_error
    assert s.interrupted
    assert s.ended_by == "cancelled"
    assert not safety_violated(s)
    assert json.loads((swarm.run_dir / "summary.json").read_text())["report_error"] == s.report_error


def _summary(tmp_path: Path) -> dict[str, Any]:
    return json.loads((_finished_run(tmp_path).run_dir / "summary.json").read_text())


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.pop("rounds_completed"), "rounds_completed: missing"),
        (lambda d: d.update(crashes="3"), "crashes: expected an integer, found '3'"),
        (lambda d: d.update(robots=True), "robots: expected an integer, found True"),
        (lambda d: d.update(recordings=["a.mcap", 5]), "recordings[1]: expected a string, found 5"),
        (lambda d: d.update(stopped_by={"robot-0": 9}), "stopped_by.robot-0: expected a string, found 9"),
        (lambda d: d.update(exits=[{"name": "robot-1"}, 7]), "exits[1]: expected an object, found 7"),
        (lambda d: d.update(video=3), "video: expected a string or null, found 3"),
        (lambda d: d.update(surprise=1), "surprise: not a key of a run's summary"),
    ],
)
def test_a_malformed_summary_is_refused_with_its_file_and_key_path(tmp_path: Path, change: Any, message: str) -> None:
    d = _summary(tmp_path)
    change(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(UsageError) as e:
        RunSummary.from_json(path)
    assert str(e.value) == f"{path}: {message}"


def test_a_file_that_is_no_summary_at_all_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    with pytest.raises(UsageError, match=r"summary.json: cannot read it"):
        RunSummary.from_json(path)
    path.write_text("{not json")
    with pytest.raises(UsageError, match=r"summary.json: not JSON"):
        RunSummary.from_json(path)
    path.write_text("[]")
    with pytest.raises(UsageError, match=r"summary.json: expected a JSON object, found \[\]"):
        RunSummary.from_json(path)
    with pytest.raises(UsageError, match=r"^run.json: spec: missing$"):
        RunInfo.from_dict({"design": "x"}, "run.json")
    with pytest.raises(UsageError, match=r"^run.json: interrupted: missing$"):  # an end is all its keys or none
        RunInfo.from_dict({"design": "x", "ended_by": "duration"}, "run.json")


def test_the_simulators_summary_has_the_counts_of_a_run() -> None:
    spec = load_spec(FLAWED)
    r = Sim(spec, load_profile("physical", spec), seed=15).play(None, 6.0)
    counts = RunCounts.from_mapping(r.summary, "the simulator's summary")
    assert counts.illegal_meta_states == r.summary["illegal_meta_states"] >= 1
    assert safety_violated(counts)
    bad = first_safety_violation(r.verdicts)
    assert bad is not None
    assert bad["verdict"] in SAFETY_VERDICTS
    with pytest.raises(UsageError, match="the simulator's summary: stalls: missing"):
        RunCounts.from_mapping({k: v for k, v in r.summary.items() if k != "stalls"}, "the simulator's summary")


def test_the_rules() -> None:
    assert {"illegal-meta-state", *DISAGREEMENTS} == SAFETY_VERDICTS
    assert "stall" not in SAFETY_VERDICTS
    assert "crash" not in SAFETY_VERDICTS
    counts = RunCounts(0, 0, 0, stalls=4, crashes=2, rejoins=1, resyncs=1)
    assert not safety_violated(counts)
    assert safety_violated(RunCounts(3, 0, 1, 0, 0, 0, 0))
    assert (scenario_exit_code(True, ["x"]), scenario_exit_code(False, ["x"]), scenario_exit_code(False, [])) == (
        1,
        3,
        0,
    )
    assert scenario_verdict(False, []) == "safe, live, every check passed"
    assert scenario_verdict(True, []) == "SAFETY VIOLATED"
    failures, live = scenario_failures(
        unfired=["f2 (kill robot 1)"],
        last_fault_end=5.0,
        progress_t=[1.0, 9.5],
        live_within_s=2.0,
        rounds=1,
        min_rounds=2,
        duration=20.0,
    )
    assert failures == [
        "step f2 (kill robot 1) never fired",
        "progress came 4.5 s after the last fault, more than 2 s",
        "1 rounds completed, fewer than 2",
    ]
    assert live == {"last_fault_end_s": 5.0, "within_s": 2.0, "first_progress_after_s": 9.5}
    asked: list[str] = []

    def late() -> list[str]:
        asked.append("late")
        return []

    two = [{"verdict": "stall", "text": "s"}, {"verdict": "two-masters", "text": "t"}]
    j = judge_sim_run(two, consensus=True, fair=1.0, live_s=2.0, late_rounds=late, progressed=lambda: True)
    assert (j.ok, j.why, j.detail, asked) == (False, "two-masters", "t", [])  # liveness not asked once unsafe
    j = judge_sim_run([], consensus=False, fair=1.0, live_s=2.0, late_rounds=late, progressed=lambda: False)
    assert (j.ok, j.why) == (False, "liveness")
    assert j.detail == "no progress within 2 s after the last fault ended at 1.00 s"
    assert judge_sim_run([], consensus=True, fair=0, live_s=2, late_rounds=late, progressed=lambda: False).ok


@pytest.mark.parametrize("connect", [[], ["tcp/127.0.0.1:7447"]])
def test_run_jsons_network_is_what_each_process_was_told(tmp_path: Path, connect: list[str]) -> None:
    """The network record is what dash and inject join by: each process's endpoints as its command line has them."""
    swarm = Swarm(UpOptions(spec=FLAWED, robots=3, run_dir=str(tmp_path / "run"), zenoh_connect=connect), [1, 2, 3, 4])
    commands = [swarm.supervisor_cmd(), *(swarm.robot_cmd(r) for r in range(3))]
    for index, cmd in enumerate(commands):
        links = swarm.links(index)
        assert cmd[cmd.index("--zenoh-mode") + 1] == swarm.zenoh_mode == ("client" if connect else "peer")
        given = {f: cmd[cmd.index(f) + 1].split(",") if f in cmd else [] for f in ("--zenoh-listen", "--zenoh-connect")}
        assert given == {"--zenoh-listen": list(links.listen), "--zenoh-connect": list(links.connect)}, index
    mesh = tuple(f"tcp/127.0.0.1:{p}" for p in (1, 2, 3, 4))
    network = RunNetwork(swarm.zenoh_mode, {str(i): swarm.links(i) for i in range(4)})
    assert network.join() == (("client", tuple(connect)) if connect else ("peer", mesh))
    assert swarm.network().links == {}  # nothing started: no process to record
