"""The trace checker (swarmrt.runtime.conform) on traces made by hand and by the simulator's real nodes.

The simulator runs the same RobotNode the robot processes run, and records the same trace
(LocalSwarm(traces=True)); these tests take such traces, check that they conform, then break one
event at a time and check that the checker names that event.  The same checks on a real run's
recordings, over Zenoh, are in test_e2e_conform.py.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.consensus import Durable, Variant
from swarmrt.core.errors import UsageError
from swarmrt.core.spec import load_spec
from swarmrt.runtime.conform import Conformance, check, incarnations, load_run
from swarmrt.runtime.durable import MemoryStore, Saved
from swarmrt.runtime.recording import TRANSITION_TOPIC
from swarmrt.runtime.substrate import load_profile
from swarmrt.runtime.trace import TRACE_TOPIC, durable_to_obj
from swarmrt.sim import localswarm
from swarmrt.sim.fuzz import FuzzConfig, run_seed
from swarmrt.sim.localswarm import LocalSwarm

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
FLAWED = load_spec(SPECS / "paper_flawed.yaml")
CORRECTED = load_spec(SPECS / "paper_corrected.yaml")

Traces = dict[int, list[list[tuple[str, dict[str, Any]]]]]


def conform(traces: Traces, spec=CORRECTED, k=2, variant=Variant.CORRECT) -> Conformance:
    return check(spec, k, variant, incarnations(traces))


@pytest.fixture(scope="module")
def sim_traces() -> Traces:
    """Two robots of the corrected design for 12 s of virtual time; robot 1 crashes at 4 s, boots again at 5 s."""
    s = LocalSwarm(CORRECTED, load_profile("physical", CORRECTED), robots=2, seed=3, traces=True)
    s.start()
    s.at(4.0, lambda: s.crash(1))
    s.at(5.0, lambda: s.boot(1))
    s.run_for(12)
    assert len(s.traces[1]) == 2
    return s.traces


def traces(sim_traces: Traces) -> Traces:
    return copy.deepcopy(sim_traces)


def where(traces: Traces, robot: int, inc: int, pred) -> int:
    """The index of the first record of robot's incarnation that ``pred(topic, record)`` holds for."""
    return next(i for i, (t, r) in enumerate(traces[robot][inc]) if pred(t, r))


def test_the_simulators_traces_conform_and_every_event_is_counted(sim_traces: Traces) -> None:
    r = conform(traces(sim_traces))
    assert r.failure is None, r.failure
    assert (r.robots, r.incarnations) == (2, 3)
    assert r.events == sum(len(i) for incs in sim_traces.values() for i in incs)
    assert r.sent > 10
    assert r.accepted > 10
    assert r.transitions > 10


def test_a_durable_record_rolled_back_across_the_restart_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    i = where(t, 1, 1, lambda topic, r: r.get("kind") == "start")
    assert t[1][1][i][1]["durable"] != durable_to_obj(Durable())  # robot 1 had promised or led before its crash
    t[1][1][i][1]["durable"] = durable_to_obj(Durable())
    f = conform(t).failure
    assert f is not None
    assert (f.robot, f.incarnation, f.event) == (1, 1, i)
    assert "a restart from the durable record" in f.what
    assert "what the crash model keeps" in f.expected


def test_a_message_accepted_twice_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    recs = t[0][0]
    i = where(t, 0, 0, lambda topic, r: r.get("kind") == "deliver")
    nxt = next(j for j in range(i + 1, len(recs)) if recs[j][0] == TRACE_TOPIC and recs[j][1]["kind"] != "send")
    recs.insert(nxt, copy.deepcopy(recs[i]))
    f = conform(t).failure
    assert f is not None
    assert (f.robot, f.event) == (0, nxt)
    assert f"accepted twice (first as event {i})" in f.what


def test_an_injected_duplicate_is_another_copy_and_conforms_but_not_a_copy_beyond_those_made(
    sim_traces: Traces,
) -> None:
    t = traces(sim_traces)
    recs = t[0][0]
    i = where(t, 0, 0, lambda topic, r: r.get("kind") == "deliver" and r["msg"]["kind"] == "ACK")
    nxt = next(j for j in range(i + 1, len(recs)) if recs[j][0] == TRACE_TOPIC and recs[j][1]["kind"] != "send")
    dup = copy.deepcopy(recs[i])
    dup[1].update(copy=1, copies=2)
    recs[i][1]["copies"] = 2
    recs.insert(nxt, dup)
    assert conform(t).failure is None  # a late ACK of a ballot already accepted changes nothing: the model agrees
    dup[1].update(copy=2)
    f = conform(t).failure
    assert f is not None
    assert "as copy 2 of 2" in f.what


def test_a_transition_the_fsm_does_not_allow_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    i = where(t, 0, 0, lambda topic, r: r.get("kind") == "fire" and r["label"] == "locate")
    t[0][0][i][1].update(label="detect", dst="consensus")  # detect from idle: the FSM detects only in detection
    f = conform(t).failure
    assert f is not None
    assert (f.robot, f.event) == (0, i)
    assert f.what == "event detect (idle -> consensus) in state idle"
    assert f.expected == "one the FSM allows there: locate (idle -> detection)"


def test_a_recorded_transition_other_than_the_models_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    i = where(t, 0, 0, lambda topic, r: topic == TRANSITION_TOPIC and r["label"] == "locate")
    t[0][0][i][1]["dst"] = "path_following"
    f = conform(t).failure
    assert f is not None
    assert (f.robot, f.event) == (0, i)
    assert "recorded transition idle -> path_following (locate" in f.what
    assert "transition idle -> detection (locate" in f.expected


def test_a_message_its_sender_never_sent_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    sender = where(t, 0, 0, lambda topic, r: r.get("kind") == "send")
    seq = t[0][0][sender][1]["seq"]
    del t[0][0][sender]
    f = conform(t).failure
    assert f is not None  # robot 0's own replay misses the send, and robot 1 accepted a frame never sent
    t2 = traces(sim_traces)
    at = where(t2, 1, 0, lambda topic, r: r.get("kind") == "deliver" and r["seq"] == seq)
    t2[1][0][at][1]["seq"] = 10**9
    f2 = conform(t2).failure
    assert f2 is not None
    assert (f2.robot, f2.event) == (1, at)
    assert "was never sent" in f2.what


def test_a_timer_the_core_had_not_set_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    i = where(t, 0, 0, lambda topic, r: r.get("kind") == "peer")
    t[0][0].insert(i, (TRACE_TOPIC, {"kind": "timer", "timer": "WAIT", "wall_ns": t[0][0][i][1]["wall_ns"]}))
    f = conform(t).failure
    assert f is not None
    assert f.what == "timer WAIT fired"
    assert f.expected == "one the core had set: none"


def _hand(records: list[dict[str, Any]]) -> Traces:
    """One robot's trace, written out by hand: a boot into idle, then ``records``."""
    head: list[tuple[str, dict[str, Any]]] = [
        (TRACE_TOPIC, {"kind": "run", "wall_ns": 0}),
        (TRACE_TOPIC, {"kind": "start", "durable": None, "restarts": 0, "epoch": 1, "wall_ns": 1}),
        (TRANSITION_TOPIC, {"src": "idle", "dst": "idle", "label": "boot", "round": -1, "wall_ns": 1}),
    ]
    body = [(TRANSITION_TOPIC if "kind" not in r else TRACE_TOPIC, {"wall_ns": 2, **r}) for r in records]
    return {0: [head + body]}


def test_hand_built_traces_of_a_design_without_consensus() -> None:
    locate = [
        {"kind": "fire", "label": "locate", "src": "idle", "dst": "detection"},
        {"src": "idle", "dst": "detection", "label": "locate", "round": -1},
    ]
    ok = conform(_hand(locate), FLAWED, k=2)
    assert ok.failure is None
    assert (ok.events, ok.transitions) == (5, 2)
    missing = conform(_hand(locate[:1] + locate[:1]), FLAWED, k=2).failure
    assert missing is not None
    assert missing.what == "input fire while the last input's effects were not all recorded"
    stop = {"src": "detection", "dst": "detection", "label": "stop", "round": -1}
    after = conform(_hand([*locate, stop, locate[0]]), FLAWED, k=2).failure
    assert after is not None
    assert after.what == "a record after the stop: fire"
    assert after.event == 6
    twice = conform(_hand([{"kind": "start", "durable": None, "restarts": 0, "epoch": 2}]), FLAWED, k=2).failure
    assert twice is not None
    assert twice.what == "a second start in one incarnation"
    assert twice.event == 3
    early = conform({0: [[(TRACE_TOPIC, {"kind": "run", "wall_ns": 0}), *_hand(locate)[0][0][3:]]]}, FLAWED, k=2)
    assert early.failure is not None
    assert early.failure.what == "input fire before the incarnation started"


def test_the_first_failure_across_robots_is_the_earliest_in_swarm_time(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    late = where(t, 0, 0, lambda topic, r: topic == TRANSITION_TOPIC and r["label"] == "transported")
    early = where(t, 1, 0, lambda topic, r: topic == TRANSITION_TOPIC and r["label"] == "locate")
    t[0][0][late][1]["dst"] = "nowhere"
    t[1][0][early][1]["dst"] = "nowhere"
    assert t[1][0][early][1]["wall_ns"] < t[0][0][late][1]["wall_ns"]
    f = conform(t).failure
    assert f is not None
    assert (f.robot, f.event) == (1, early)
    assert "t=1.000 s" in f.text(t[1][0][early][1]["wall_ns"] - 1_000_000_000)


class _ForgetfulStore(MemoryStore):
    """A durable store that keeps only the first record saved: a disk that drops every later write."""

    def save(self, saved: Saved) -> None:
        if self.saved is None:
            self.saved = saved


def test_fuzz_replays_each_seed_and_fails_a_node_whose_durable_record_was_rolled_back(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cfg = FuzzConfig(duration=12, fair_at=8, live_s=4, faults=("kill",))
    profile = load_profile("physical", CORRECTED)
    honest = [run_seed(CORRECTED, profile, seed, cfg) for seed in range(1, 4)]
    assert [(o.ok, o.why) for o in honest] == [(True, "")] * 3
    assert all(any(e["kind"] == "crash" for e in o.result.events) for o in honest)  # each seed killed a robot
    monkeypatch.setattr(localswarm, "MemoryStore", _ForgetfulStore)
    broken = [run_seed(CORRECTED, profile, seed, cfg) for seed in range(1, 4)]
    caught = [o for o in broken if o.why == "conform"]
    assert caught, [(o.why, o.detail) for o in broken]
    assert all("a restart from the durable record" in o.detail for o in caught)
    assert all("(what the crash model keeps)" in o.detail for o in caught)


def test_a_message_whose_content_differs_from_what_its_sender_sent_is_caught(sim_traces: Traces) -> None:
    t = traces(sim_traces)
    at = where(t, 1, 0, lambda topic, r: r.get("kind") == "deliver" and r["msg"]["kind"] == "PATH")
    t[1][0][at][1]["msg"]["path"] = [[9.0, 9.0]]
    f = conform(t).failure
    assert f is not None
    assert (f.robot, f.event) == (1, at)
    assert "is not what robot 0 sent" in f.what
    assert '"path": [[9.0, 9.0]]' in f.what


def test_an_empty_run_directory_name_is_refused_not_read_as_the_working_directory() -> None:
    with pytest.raises(UsageError, match=r"^'' is not a run directory \(an empty name\)$"):
        load_run("")
