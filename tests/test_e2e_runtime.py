"""End to end: real robot and supervisor processes over real Zenoh on loopback (peer mode, no router).

Each test starts a whole swarm with :class:`swarmrt.runtime.launch.Swarm` (the code behind ``swarmrt up``),
bounded in time; every process is stopped by pid when the test ends, pass or fail.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.core.transport import keys
from swarmrt.runtime.judge import safety_violated
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.recording import TRANSITION_TOPIC, read_records
from swarmrt.runtime.summary import RunSummary
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport
from swarmrt.wire import BROADCAST, Sealer, generate_key

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
FLAWED = str(SPECS / "paper_flawed.yaml")
CORRECTED = str(SPECS / "paper_corrected.yaml")


def launch(tmp_path: Path, spec: str, **kw) -> Swarm:
    opts = UpOptions(spec=spec, run_dir=str(tmp_path / "run"), **kw)
    return Swarm(opts)


def observer(s: Swarm) -> ZenohTransport:
    """A session of our own in the swarm's mesh (it connects to every process's endpoint)."""
    assert s.ports is not None
    return ZenohTransport(s.swarm, ZenohOptions(connect=tuple(f"tcp/127.0.0.1:{p}" for p in s.ports)))


def test_flawed_design_on_the_physical_substrate_reaches_an_illegal_meta_state(tmp_path):
    # seed 15: two robots identify the object within one path-finding time of each other, 0.87 s in
    s = launch(tmp_path, FLAWED, substrate="physical", seed=15, duration=6)
    summary = s.run()
    written = s.run_dir / "summary.json"  # a real run's file reads back as it was written
    assert RunSummary.from_json(written).to_dict() == json.loads(written.read_text()) == summary
    assert safety_violated(RunSummary.from_json(written))
    assert summary["illegal_meta_states"] >= 1, summary
    iv = summary["illegal_intervals"][0]
    assert iv["invariant"] == "one-path-finder"
    assert len(iv["robots"]) == 2
    assert iv["end"] is not None
    assert iv["duration_ms"] > 0
    assert summary["stopped_by"]["supervisor"] in ("SIGINT", "exited")
    assert all(by in ("SIGINT", "exited") for by in summary["stopped_by"].values()), summary["stopped_by"]
    # the robots' own logs hold the same transitions the supervisor judged
    logs = [p for p in summary["recordings"] if Path(p).name.startswith("robot-")]
    assert len(logs) == 3
    moves = [r for p in logs for topic, r, _ in read_records(p) if topic == TRANSITION_TOPIC]
    entered = [r for r in moves if r["dst"] == "path_finding"]
    assert len(entered) >= 2


@pytest.mark.parametrize("substrate", ["physical", "simulation"])
def test_corrected_design_is_clean_and_completes_rounds(tmp_path, substrate):
    s = launch(tmp_path, CORRECTED, substrate=substrate, seed=15, duration=14)
    summary = s.run()
    assert summary["illegal_meta_states"] == 0, summary["illegal_intervals"]
    assert summary["consensus_disagreements"] == 0, summary
    assert summary["rounds_completed"] >= 2
    assert summary["crashes"] == 0
    assert summary["messages_rejected"] == 0
    assert summary["messages_sent"] > 0


def _last_state(path: Path) -> str | None:
    try:
        recs = [r for r in read_records(path) if r[0] == TRANSITION_TOPIC]
    except Exception:
        return None
    return recs[-1][1]["dst"] if recs else None


def test_master_killed_mid_round_rejoins_and_resyncs_without_a_safety_violation(tmp_path):
    s = launch(tmp_path, CORRECTED, substrate="physical", seed=15, duration=0)
    killed = None
    try:
        s.start()
        s.wait_started()
        deadline = time.monotonic() + 30
        while killed is None and time.monotonic() < deadline:
            for i in range(s.k):
                if _last_state(s.run_dir / f"robot-{i}.mcap") == "path_finding":
                    s.kill(i, signal.SIGKILL)  # while it computes the round's path
                    killed = i
                    break
            time.sleep(0.01)
        assert killed is not None, "no robot became master within 30 s"
        time.sleep(1.0)
        s.restart(killed)
        time.sleep(14)
    finally:
        s.stop()
    summary = s.finish()
    # the killed incarnation's recording is finished after the run: the stock MCAP reader opens it, every record kept
    killed_log = s.run_dir / f"robot-{killed}.mcap"
    assert any(line.startswith(str(killed_log)) for line in summary["recovered_recordings"]), summary
    with open(killed_log, "rb") as f:
        stock = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert len(stock) == len(read_records(killed_log))
    assert stock
    assert summary["crashes"] >= 1, summary
    assert summary["rejoins"] >= 1, summary
    assert summary["resyncs"] >= 1, summary
    assert summary["illegal_meta_states"] == 0
    assert summary["consensus_disagreements"] == 0, summary
    # the restarted robot took part in rounds after its restart
    relog = s.run_dir / f"robot-{killed}.1.mcap"
    rounds = [r["round"] for topic, r, _ in read_records(relog) if topic == TRANSITION_TOPIC]
    assert rounds
    assert max(rounds) >= 1
    assert summary["rounds_completed"] >= 2


def test_forged_and_replayed_messages_are_rejected_and_the_run_is_unaffected(tmp_path):
    s = launch(tmp_path, CORRECTED, substrate="physical", seed=15, duration=0)
    try:
        s.start()
        s.wait_started()
        with observer(s) as bus:
            genuine: list[bytes] = []
            bus.subscribe(keys.BCAST, lambda key, payload: genuine.append(payload))
            deadline = time.monotonic() + 20
            while len(genuine) < 3 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert len(genuine) >= 3, "no consensus traffic seen"
            forger = Sealer(generate_key(), s.swarm, 1, time.time_ns())
            body = {
                "ballot": [99, 2],
                "master": 1,
                "path": None,
                "extra_ballot": [-1, -1],
                "last_round": -1,
                "last_master": -1,
                "restarted": False,
            }
            transition = {
                "src": "idle",
                "dst": "path_finding",
                "label": "detect",
                "master": -1,
                "path": None,
                "restarts": 0,
                "step": 1,
            }
            now = Hlc(time.time_ns(), 0)
            for _ in range(10):
                bus.publish(keys.BCAST, forger.seal(BROADCAST, Kind.DECIDE, 0, now, body))
                bus.publish(keys.state(1), forger.seal(BROADCAST, Kind.TRANSITION, 0, now, transition))
            for frame in genuine[:3]:
                bus.publish(keys.BCAST, frame)  # replays, with a valid MAC
            bus.publish(keys.msg(0), b"not an envelope")
            time.sleep(12)
    finally:
        s.stop()
    summary = s.summary()
    # every robot rejects the 10 forged broadcasts and the 3 replays (the sender of a replay sees it too)
    assert summary["messages_rejected"] >= 3 * 10 + 3 * 3 + 1 + 10, summary["messages_rejected"]
    assert summary["illegal_meta_states"] == 0
    assert summary["consensus_disagreements"] == 0
    assert summary["rounds_completed"] >= 2
    by_reason: dict[str, int] = {}
    for st in summary["robot_stats"]:
        for reason, n in st["rejected"].items():
            by_reason[reason] = by_reason.get(reason, 0) + n
    assert by_reason.get("bad-mac", 0) >= 30
    assert by_reason.get("replay", 0) >= 9
    assert by_reason.get("short", 0) >= 1
