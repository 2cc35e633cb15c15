"""Tests of :mod:`swarmrt.runtime.monitor`: the supervisor's pure core, fed hand-built and executed traces.

Hand-built traces pin each verdict down (the flawed design's illegal episode, two
masters, foreign and unconfirmed paths, queue regression, rounds without master,
stalls, crashes, lost events, bad input, timing and delay statistics).  The
property tests run the real :class:`~swarmrt.core.executor.Executor` for 3 robots of
the corrected design under a random in-test scheduler, turn its ``Moved`` effects
into :class:`~swarmrt.runtime.monitor.Event` s, deliver them to the monitor out of order
within the reorder window, and require that it finds nothing wrong -- and that
it does find a tampered path in the same traces.
"""

from __future__ import annotations

import json
import random
from collections import deque
from collections.abc import Hashable
from dataclasses import replace
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from swarmrt.core.consensus import Decision, Msg, Role, Send, Variant
from swarmrt.core.executor import Executor, Moved, Robot
from swarmrt.core.spec import load_spec
from swarmrt.runtime.monitor import DISAGREEMENTS, HLC, KINDS, Event, Monitor, Verdict

ROOT = Path(__file__).resolve().parent.parent
FLAWED = load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml")
CORRECTED = load_spec(ROOT / "robots" / "specs" / "paper_corrected.yaml")

MS = 1_000_000
WINDOW = 5 * MS


class Trace:
    """Builds one swarm's events with per-robot step counters; times in ms."""

    def __init__(self, k: int = 3) -> None:
        self.k = k
        self.steps = [0] * k
        self.inc = [0] * k
        self.events: list[Event] = []

    def add(self, e: Event) -> Event:
        self.events.append(e)
        return e

    def boot(self, r: int, t: float, round_: int = 0, restarts: int | None = None) -> Event:
        if restarts is not None:
            self.inc[r] = restarts
        self.steps[r] = 0
        return self.add(Event(r, "idle", "idle", "boot", round_, (int(t * MS), 0), 0, self.inc[r]))

    def resync(self, r: int, t: float, round_: int) -> Event:
        self.steps[r] += 1
        return self.add(Event(r, "idle", "idle", "resync", round_, (int(t * MS), 0), self.steps[r], self.inc[r]))

    def move(
        self,
        r: int,
        src: str,
        dst: str,
        label: str,
        t: float,
        round_: int = -1,
        master: int = -1,
        path: Hashable = None,
        arrived: float = 0.0,
    ) -> Event:
        self.steps[r] += 1
        e = Event(r, src, dst, label, round_, (int(t * MS), 0), self.steps[r], self.inc[r], master, path)
        return self.add(replace(e, arrived_ns=int(arrived * MS)))

    def corrected_round(self, rnd: int, master: int, t0: float) -> None:
        """One clean round of the corrected design: ``master`` leads, the others follow it."""
        others = [r for r in range(self.k) if r != master]
        self.move(master, "idle", "detection", "locate", t0, rnd)
        self.move(master, "detection", "consensus", "detect", t0 + 1, rnd)
        self.move(master, "consensus", "path_finding", "sync!", t0 + 2, rnd)
        for r in others:
            self.move(r, "idle", "awaiting_path", "sync?", t0 + 3, rnd)
        self.move(master, "path_finding", "path_following", "path!", t0 + 4, rnd, master, ("p", rnd))
        for r in others:
            self.move(r, "awaiting_path", "path_following", "path?", t0 + 5, rnd, master, ("p", rnd))
        for r in range(self.k):
            self.move(r, "path_following", "idle", "transported", t0 + 6, rnd + 1)


def kinds(verdicts: list[Verdict]) -> list[str]:
    return [v.verdict for v in verdicts]


def feed_all(mon: Monitor, events: list[Event], up: bool = True) -> list[Verdict]:
    """Presence at t=0, every event in order, then finish."""
    out: list[Verdict] = []
    if up:
        for r in range(mon.k):
            mon.robot_up(r, 0)
    for e in events:
        mon.submit(e)
    end = max((e.hlc[0] for e in events), default=0)
    out += mon.finish(end + WINDOW)
    return out


def findings(verdicts: list[Verdict]) -> list[Verdict]:
    return [v for v in verdicts if v.verdict not in ("crash", "rejoin", "resynced")]


# --------------------------------------------------------------------------- the flawed design


def flawed_race() -> Trace:
    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    tr.move(0, "idle", "detection", "locate", 10)
    tr.move(1, "idle", "detection", "locate", 11)
    tr.move(0, "detection", "path_finding", "detect", 20)
    tr.move(1, "detection", "path_finding", "detect", 25)  # two path finders from here
    tr.move(0, "path_finding", "path_following", "path!", 60)  # ... to here
    tr.move(2, "idle", "path_following", "path?", 61)
    tr.move(1, "path_finding", "path_following", "path!", 70)
    for r in range(3):
        tr.move(r, "path_following", "idle", "transported", 100 + r)
    return tr


def test_flawed_two_path_finders_is_one_illegal_episode() -> None:
    mon = Monitor(FLAWED, 3)
    for r in range(3):
        mon.robot_up(r, 0)
    tr = flawed_race()
    for e in tr.events:
        mon.submit(e)
    early = mon.tick(25 * MS + WINDOW)  # releases up to robot 1's detect: the episode starts at once
    assert kinds(early) == ["illegal-meta-state"]
    v = early[0]
    assert v.robots == (0, 1)
    assert v.start == (25 * MS, 0)
    assert v.end is None
    assert "one-path-finder" in v.text
    assert "(path_finding, path_finding, idle)" in v.text
    assert "\n" not in v.text
    assert mon.meta_state() == ("path_finding", "path_finding", "idle")
    assert mon.summary()["illegal_meta_states"] == 1
    assert mon.summary()["illegal_intervals"] == []
    assert mon.tick(59 * MS + WINDOW) == []  # still the same episode
    rest = mon.finish(200 * MS)
    assert kinds(rest) == ["illegal-meta-state-end"]
    end = rest[0]
    assert end.start == (25 * MS, 0)
    assert end.end == (60 * MS, 0)
    assert "35.000 ms" in end.text
    s = mon.summary()
    assert s["illegal_meta_states"] == 1
    assert s["illegal_intervals"] == [
        {
            "invariant": "one-path-finder",
            "robots": [0, 1],
            "start": [25 * MS, 0],
            "end": [60 * MS, 0],
            "duration_ms": 35.0,
            "meta_state": ["path_finding", "path_finding", "idle"],
        }
    ]
    assert s["rounds_completed"] == 2  # two robots left path_finding: two path-finding episodes
    assert s["consensus_disagreements"] == 0
    assert s["events"] == len(tr.events)
    assert s["transitions_per_robot"] == [4, 4, 2]
    json.dumps(s)


def test_open_illegal_interval_is_closed_at_the_last_hlc_by_finish() -> None:
    tr = Trace()
    for r in range(2):
        tr.boot(r, 0)
        tr.move(r, "idle", "detection", "locate", 1 + r)
        tr.move(r, "detection", "path_finding", "detect", 3 + r)
    out = feed_all(Monitor(FLAWED, 3), tr.events)
    assert kinds(out) == ["illegal-meta-state", "illegal-meta-state-end"]
    assert out[1].start == (4 * MS, 0)
    assert out[1].end == (4 * MS, 0)


def test_out_of_order_within_window_gives_the_sorted_verdicts() -> None:
    def run(events: list[Event], seed: int | None) -> tuple[list[Verdict], dict[str, object]]:
        mon = Monitor(FLAWED, 3)
        for r in range(3):
            mon.robot_up(r, 0)
        order = list(events)
        # arrival = wall + jitter < window: shuffles neighbours, never beyond the window
        rng = random.Random(seed)
        jitter = {id(e): (rng.randrange(WINDOW) if seed is not None else 0) for e in order}
        order.sort(key=lambda e: e.hlc[0] + jitter[id(e)])
        out: list[Verdict] = []
        for e in order:
            now = e.hlc[0] + jitter[id(e)]
            out += mon.tick(now)
            mon.submit(e)
        out += mon.finish(10**12)
        summary = mon.summary()
        summary.pop("verdict_delay_ms")
        return out, summary

    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    # a dense race: every event 1 ms apart, so a 5 ms window reorders a lot
    t = 1.0
    for r in range(3):
        tr.move(r, "idle", "detection", "locate", t)
        t += 1
    for r in range(3):
        tr.move(r, "detection", "path_finding", "detect", t)
        t += 1
    for r in range(3):
        tr.move(r, "path_finding", "path_following", "path!", t)
        t += 1
    sorted_out, sorted_summary = run(tr.events, None)
    assert kinds(sorted_out).count("illegal-meta-state") == 1
    for seed in range(20):
        out, summary = run(tr.events, seed)
        assert out == sorted_out
        assert summary == sorted_summary


def test_ties_are_ordered_by_robot_then_step() -> None:
    tr = Trace(2)
    tr.boot(0, 0)
    tr.boot(1, 0)
    tr.move(1, "idle", "detection", "locate", 1)
    tr.move(1, "detection", "path_finding", "detect", 2)
    # robot 0 enters and robot 1 leaves path_finding at the same HLC: robot 0 first, so it is illegal
    tr.move(0, "idle", "detection", "locate", 2)
    tr.move(0, "detection", "path_finding", "detect", 3)
    tr.move(1, "path_finding", "path_following", "path!", 3)
    out = feed_all(Monitor(FLAWED, 2), list(reversed(tr.events)))
    assert kinds(out) == ["illegal-meta-state", "illegal-meta-state-end"]
    assert out[0].start == (3 * MS, 0)
    assert out[1].end == (3 * MS, 0)


# --------------------------------------------------------------------------- the corrected design


def clean_rounds(n: int) -> Trace:
    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    for rnd in range(n):
        tr.corrected_round(rnd, rnd % 3, 10 + 10 * rnd)
    return tr


def test_corrected_normal_rounds_have_no_findings() -> None:
    tr = clean_rounds(4)
    mon = Monitor(CORRECTED, 3)
    out = feed_all(mon, tr.events)
    assert out == []
    s = mon.summary()
    assert s["rounds_completed"] == 4
    assert s["masters"] == {0: 0, 1: 1, 2: 2, 3: 0}
    assert s["consensus_disagreements"] == 0
    assert s["illegal_meta_states"] == 0
    assert s["unconfirmed_paths"] == 0
    assert s["lost_events"] == 0
    assert s["bad_events"] == 0
    assert s["events"] == len(tr.events)
    assert mon.meta_state() == ("idle", "idle", "idle")
    assert mon.alive() == frozenset({0, 1, 2})
    json.dumps(s)


def test_two_masters_in_one_round() -> None:
    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    tr.move(0, "idle", "detection", "locate", 1, 0)
    tr.move(0, "detection", "consensus", "detect", 2, 0)
    tr.move(0, "consensus", "path_finding", "sync!", 3, 0)
    tr.move(0, "path_finding", "path_following", "path!", 4, 0, 0, "A")
    tr.move(1, "idle", "detection", "locate", 5, 0)
    tr.move(1, "detection", "consensus", "detect", 6, 0)
    tr.move(1, "consensus", "path_finding", "sync!", 7, 0)  # round 0 again: a second master
    tr.move(1, "path_finding", "path_following", "role:master", 8, 0)  # the same claim once more: one finding
    mon = Monitor(CORRECTED, 3)
    out = feed_all(mon, tr.events)
    assert kinds(out) == ["two-masters"]
    assert out[0].robots == (0, 1)
    assert out[0].round == 0
    assert out[0].start == (7 * MS, 0)
    assert "round 0" in out[0].text
    assert "robot 1" in out[0].text
    s = mon.summary()
    assert s["consensus_disagreements"] == 1
    assert s["masters"] == {0: 0}


def test_same_master_twice_is_not_a_finding() -> None:
    tr = Trace()
    tr.boot(0, 0)
    tr.move(0, "idle", "detection", "locate", 1, 0)
    tr.move(0, "detection", "consensus", "detect", 2, 0)
    tr.move(0, "consensus", "path_finding", "sync!", 3, 0)
    tr.boot(0, 4, 0, restarts=1)  # restarted as the decided master: it resumes
    tr.move(0, "idle", "path_finding", "role:master", 5, 0)
    assert feed_all(Monitor(CORRECTED, 3), tr.events, up=False) == []


def test_follower_taking_a_path_from_a_non_master() -> None:
    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    tr.move(0, "idle", "detection", "locate", 1, 0)
    tr.move(0, "detection", "consensus", "detect", 2, 0)
    tr.move(0, "consensus", "path_finding", "sync!", 3, 0)
    tr.move(1, "idle", "awaiting_path", "sync?", 4, 0)
    tr.move(2, "idle", "awaiting_path", "sync?", 4, 0)
    tr.move(0, "path_finding", "path_following", "path!", 5, 0, 0, "A")
    tr.move(1, "awaiting_path", "path_following", "path?", 6, 0, 2, "A")  # follows robot 2: not the master
    tr.move(2, "awaiting_path", "path_following", "path?", 6, 0, 0, "B")  # right master, another path
    mon = Monitor(CORRECTED, 3)
    out = feed_all(mon, tr.events)
    assert kinds(out) == ["foreign-path", "foreign-path"]
    assert out[0].robots == (0, 1, 2)
    assert "robot 1 follows robot 2" in out[0].text
    assert out[1].robots == (0, 2)
    assert "'B'" in out[1].text
    assert "'A'" in out[1].text
    assert mon.summary()["consensus_disagreements"] == 2


def path_before_master(path_at: float | None, path: str = "A") -> Trace:
    """Robot 1 takes robot 0's path in round 0 before (in HLC order) robot 0's path send, or without one."""
    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    tr.move(1, "idle", "awaiting_path", "sync?", 1, 0)
    tr.move(1, "awaiting_path", "path_following", "path?", 2, 0, 0, "A")
    if path_at is not None:
        tr.move(0, "idle", "path_finding", "role:master", path_at - 1, 0)
        tr.move(0, "path_finding", "path_following", "path!", path_at, 0, 0, path)
    return tr


def test_unconfirmed_path_after_grace() -> None:
    grace = 100 * MS
    mon = Monitor(CORRECTED, 3, grace_ns=grace)
    for e in path_before_master(None).events:
        mon.submit(e)
    assert mon.tick(50 * MS) == []  # deferred: nothing known about round 0's master yet
    assert mon.next_release_ns() == 2 * MS + grace
    assert mon.tick(2 * MS + grace + WINDOW - 1) == []
    out = mon.tick(2 * MS + grace + WINDOW)
    assert kinds(out) == ["unconfirmed-path"]
    assert out[0].robots == (1,)
    assert out[0].round == 0
    assert mon.finish(10**12) == []
    s = mon.summary()
    assert s["unconfirmed_paths"] == 1
    assert s["consensus_disagreements"] == 0


def test_deferred_path_check_resolved_when_the_master_path_arrives() -> None:
    grace = 100 * MS
    # the master's path shows up within the grace period: judged then
    assert feed_all(Monitor(CORRECTED, 3, grace_ns=grace), path_before_master(50).events) == []
    out = feed_all(Monitor(CORRECTED, 3, grace_ns=grace), path_before_master(50, path="Z").events)
    assert kinds(out) == ["foreign-path"]
    # ... or too late: unconfirmed, and not judged again later
    out = feed_all(Monitor(CORRECTED, 3, grace_ns=grace), path_before_master(150).events)
    assert kinds(out) == ["unconfirmed-path"]


def test_queue_regression_within_and_across_incarnations() -> None:
    tr = Trace()
    tr.boot(0, 0, 0)
    tr.move(0, "idle", "detection", "locate", 1, 3)
    tr.move(0, "detection", "idle", "reject", 2, 2)  # round 3 -> 2 in one life
    tr.move(0, "idle", "detection", "locate", 3, 2)  # no new finding: no new drop
    mon = Monitor(CORRECTED, 3, grace_ns=10**15)
    for e in tr.events:
        mon.submit(e)
    out = mon.tick(4 * MS + WINDOW)
    assert kinds(out) == ["queue-regression"]
    assert out[0].robots == (0,)
    assert out[0].round == 2
    assert "from 3" in out[0].text

    tr = Trace()
    tr.boot(1, 0, 0)
    tr.move(1, "idle", "detection", "locate", 1, 5)
    tr.boot(1, 2, 4, restarts=1)  # the durable round lags: fine
    tr.move(1, "idle", "detection", "locate", 3, 4)  # before resync, measured against the boot round: fine
    tr.resync(1, 4, 5)  # back where it was: fine
    tr.boot(1, 5, 4, restarts=2)
    tr.resync(1, 6, 4)  # the swarm's round it learned is below the one it had reached: regression
    mon = Monitor(CORRECTED, 3, grace_ns=10**15)
    for e in tr.events:
        mon.submit(e)
    out = mon.tick(6 * MS + WINDOW)
    assert kinds(out) == ["queue-regression"]
    assert out[0].start == (6 * MS, 0)
    assert "before it restarted" in out[0].text
    assert mon.summary()["consensus_disagreements"] == 1


def test_round_without_master_is_deferred_then_cleared_or_reported() -> None:
    grace = 100 * MS

    def trace(path_times: list[float]) -> list[Event]:
        tr = Trace()
        tr.boot(2, 0, 0)
        tr.move(2, "idle", "detection", "locate", 1, 2)  # round 2: rounds 0 and 1 must have a master's path
        for rnd, t in enumerate(path_times):
            tr.boot(rnd, t - 2)
            tr.move(rnd, "idle", "path_finding", "role:master", t - 1, rnd)
            tr.move(rnd, "path_finding", "path_following", "path!", t, rnd, rnd, ("p", rnd))
        return sorted(tr.events, key=lambda e: e.hlc)

    mon = Monitor(CORRECTED, 3, grace_ns=grace)
    for e in trace([40, 90]):
        mon.submit(e)
    assert mon.tick(1 * MS + WINDOW) == []  # deferred
    assert mon.finish(10**12) == []  # both rounds completed within the grace period
    assert mon.summary()["rounds_completed"] == 2

    mon = Monitor(CORRECTED, 3, grace_ns=grace)
    for e in trace([40]):
        mon.submit(e)
    assert mon.tick(1 * MS + grace + WINDOW - 1) == []
    out = mon.tick(1 * MS + grace + WINDOW)
    assert kinds(out) == ["round-without-master"]
    assert out[0].round == 1
    assert out[0].robots == (2,)
    assert "round 2" in out[0].text
    assert mon.finish(10**12) == []  # reported once
    assert mon.summary()["consensus_disagreements"] == 1

    mon = Monitor(CORRECTED, 3, grace_ns=grace)
    out = feed_all(mon, trace([40, 300]))  # round 1 completed, but too late
    assert kinds(out) == ["round-without-master"]


def test_stall_and_stall_end() -> None:
    stall = 1000 * MS
    mon = Monitor(FLAWED, 3, stall_ns=stall)
    assert mon.tick(5000 * MS) == []  # nobody alive: no stall
    mon.robot_up(0, 5000 * MS)
    assert mon.tick(5000 * MS + WINDOW) == []
    assert mon.tick(6000 * MS - 1) == []
    out = mon.tick(6000 * MS)
    assert kinds(out) == ["stall"]
    assert out[0].start == (5000 * MS, 0)
    assert out[0].robots == (0,)
    assert mon.tick(9000 * MS) == []  # once per stall
    tr = Trace()
    tr.boot(0, 9000)
    tr.move(0, "idle", "detection", "locate", 9001)
    tr.move(0, "detection", "path_finding", "detect", 9002)
    tr.move(0, "path_finding", "path_following", "path!", 9003)
    tr.move(0, "path_following", "idle", "transported", 9004)
    for e in tr.events:
        mon.submit(e)
    assert mon.tick(9003 * MS + WINDOW) == []  # no progress label yet
    out = mon.tick(9004 * MS + WINDOW)
    assert kinds(out) == ["stall-end"]
    assert out[0].start == (5000 * MS, 0)
    assert out[0].end == (9004 * MS, 0)
    assert "4004 ms" in out[0].text
    assert mon.tick(10003 * MS) == []  # re-armed from the progress event
    assert kinds(mon.tick(10004 * MS)) == ["stall"]
    assert mon.summary()["stalls"] == 2


def test_crash_rejoin_resynced() -> None:
    tr = clean_rounds(2)  # two rounds completed: the swarm is in round 2
    mon = Monitor(CORRECTED, 3)
    for r in range(3):
        mon.robot_up(r, 0)
    for e in tr.events:
        mon.submit(e)
    assert mon.tick(100 * MS) == []
    mon.robot_down(1, 100 * MS)
    out = mon.tick(100 * MS + WINDOW)
    assert kinds(out) == ["crash"]
    assert out[0].robots == (1,)
    assert mon.meta_state() == ("idle", None, "idle")
    assert mon.alive() == frozenset({0, 2})
    mon.robot_down(1, 101 * MS)  # not up: nothing
    mon.robot_up(1, 200 * MS)
    assert kinds(mon.tick(200 * MS + WINDOW)) == ["rejoin"]
    assert mon.meta_state()[1] is None  # not booted yet
    after = Trace()
    after.boot(1, 210, 1, restarts=1)  # its durable round lags: not resynced yet
    after.resync(1, 250, 2)
    for e in after.events:
        mon.submit(e)
    out = mon.tick(210 * MS + WINDOW)
    assert out == []
    assert mon.meta_state()[1] == "idle"
    out = mon.tick(250 * MS + WINDOW)
    assert kinds(out) == ["resynced"]
    assert out[0].round == 2
    assert "50.0 ms" in out[0].text
    mon.robot_up(1, 260 * MS)  # already up: nothing
    assert mon.finish(300 * MS) == []
    s = mon.summary()
    assert (s["crashes"], s["rejoins"], s["resyncs"]) == (1, 1, 1)
    assert s["consensus_disagreements"] == 0


def test_lost_events_late_events_and_duplicates() -> None:
    tr = Trace()
    e0 = tr.boot(0, 0)
    e1 = tr.move(0, "idle", "detection", "locate", 1)
    e2 = tr.move(0, "detection", "idle", "reject", 2)
    e3 = tr.move(0, "idle", "detection", "locate", 3)
    e4 = tr.move(0, "detection", "idle", "reject", 4)
    tr.boot(0, 10, restarts=1)
    mon = Monitor(FLAWED, 3)
    for e in (e0, e1, e1, e3):  # a duplicate, then a gap: step 2 lost
        mon.submit(e)
    out = mon.tick(3 * MS + WINDOW)
    assert kinds(out) == ["lost-event"]
    assert "1 event(s) lost before step 3" in out[0].text
    mon.submit(e2)  # it arrives late after all: not applied again, not a new finding
    mon.submit(e1)
    assert mon.tick(4 * MS + WINDOW) == []
    mon.submit(tr.events[-1])
    assert mon.tick(10 * MS + WINDOW) == []
    mon.submit(e4)  # an event of incarnation 0 after incarnation 1 started
    out = mon.tick(20 * MS)
    assert kinds(out) == ["lost-event"]
    assert "incarnation 0" in out[0].text
    s = mon.summary()
    assert s["lost_events"] == 2
    assert s["late_events"] == 1
    assert s["duplicates"] == 2
    assert s["events"] == 4  # boot, locate, locate, boot


def test_first_events_of_an_incarnation_missing() -> None:
    tr = Trace()
    tr.steps[2] = 4
    tr.move(2, "idle", "detection", "locate", 1)  # step 5, no boot seen
    mon = Monitor(FLAWED, 3)
    out = feed_all(mon, tr.events, up=False)
    assert kinds(out) == ["lost-event"]
    assert mon.summary()["lost_events"] == 5
    assert mon.meta_state() == (None, None, "detection")


def test_bad_events_are_counted_and_never_raise() -> None:
    mon = Monitor(FLAWED, 3)
    good = Event(0, "idle", "idle", "boot", -1, (1, 0), 0, 0)
    bad: list[object] = [
        replace(good, robot=7),
        replace(good, robot=-1),
        replace(good, dst="nowhere"),
        replace(good, src=["idle"]),  # type: ignore[arg-type]  # unhashable
        replace(good, hlc=(1,)),  # type: ignore[arg-type]
        replace(good, hlc=("a", 0)),  # type: ignore[arg-type]
        replace(good, step=-3),
        replace(good, step=True),
        replace(good, label=None),  # type: ignore[arg-type]
        "not an event",
        None,
    ]
    for b in bad:
        mon.submit(b)  # type: ignore[arg-type]
    mon.robot_up(9, 0)
    mon.robot_down(-2, 0)
    mon.submit(replace(good, hlc=[1, 0]))  # type: ignore[arg-type]  # a list decoded from the wire is fine
    out = mon.tick(10**9)
    assert kinds(out) == ["bad-event"] * 13
    s = mon.summary()
    assert s["bad_events"] == 13
    assert s["events"] == 1
    assert mon.meta_state() == ("idle", None, None)
    # odd paths do not break the comparison either
    tr = Trace()
    tr.boot(0, 0)
    tr.boot(1, 0)
    tr.move(0, "idle", "path_finding", "role:master", 1, 0)
    tr.move(0, "path_finding", "path_following", "path!", 2, 0, 0, [[1, 2], [3, 4]])  # type: ignore[arg-type]
    tr.move(1, "idle", "awaiting_path", "sync?", 3, 0)
    tr.move(1, "awaiting_path", "path_following", "path?", 4, 0, 0, [[1, 2], [3, 4]])  # type: ignore[arg-type]
    assert feed_all(Monitor(CORRECTED, 3), tr.events) == []


def test_timing_statistics() -> None:
    tr = Trace()
    dwell = {0: 2.0, 1: 4.0, 2: 6.0}  # detection -> path_finding per robot
    for r in range(3):
        t = 1000 * r
        tr.boot(r, t)
        tr.move(r, "idle", "detection", "locate", t + 10)
        tr.move(r, "detection", "path_finding", "detect", t + 10 + dwell[r])
        tr.move(r, "path_finding", "path_following", "path!", t + 40 + dwell[r])
        tr.move(r, "path_following", "idle", "transported", t + 100)
        tr.resync(r, t + 150, -1)  # a pseudo-transition: no timing, does not reset the dwell
        tr.move(r, "idle", "detection", "locate", t + 200)
    mon = Monitor(FLAWED, 3)
    feed_all(mon, tr.events)
    timing = mon.summary()["timing"]
    assert set(timing) == {
        "idle->detection",
        "detection->path_finding",
        "path_finding->path_following",
        "path_following->idle",
    }
    dp = timing["detection->path_finding"]
    assert dp["n"] == 3
    assert abs(dp["mean_ms"] - 4.0) < 1e-9
    assert abs(dp["std_ms"] - 2.0) < 1e-9
    pf = timing["path_finding->path_following"]
    assert pf["n"] == 3
    assert abs(pf["mean_ms"] - 30.0) < 1e-9
    assert pf["std_ms"] < 1e-9
    idet = timing["idle->detection"]
    assert idet["n"] == 6  # 10 ms after boot, and 100 ms after transported (the resync in between)
    assert abs(idet["mean_ms"] - 55.0) < 1e-9


def test_verdict_delay_percentiles() -> None:
    mon = Monitor(FLAWED, 1)
    tr = Trace(1)
    tr.boot(0, 0)
    tr.steps[0] = 0
    for i in range(1, 101):
        src, dst, label = ("idle", "detection", "locate") if i % 2 else ("detection", "idle", "reject")
        # arrives i microseconds after it was stamped; all released by one tick at 200 ms
        tr.move(0, src, dst, label, i, arrived=i + i / 1000)
    for e in tr.events[1:]:
        mon.submit(e)
    mon.tick(200 * MS)
    d = mon.summary()["verdict_delay_ms"]
    assert d["n"] == 100
    delays = sorted(200 - (i + i / 1000) for i in range(1, 101))
    assert abs(d["p50"] - delays[49]) < 1e-6
    assert abs(d["p99"] - delays[98]) < 1e-6
    assert abs(d["max"] - delays[-1]) < 1e-6


def test_kinds_and_disagreements_are_consistent() -> None:
    assert set(DISAGREEMENTS) <= set(KINDS)
    assert len(set(KINDS)) == len(KINDS)
    v = Verdict("stall", "x", (1,), 2, (3, 4), None)
    assert json.loads(json.dumps(v.as_dict()))["start"] == [3, 4]


# --------------------------------------------------------------------------- executed traces


def executor_trace(choices: list[int], k: int = 3, variant: Variant = Variant.CORRECT) -> list[Event]:
    """Run the real executor for k robots of the corrected design under the scheduler ``choices``.

    Each choice picks one of: fire a local event of some robot, deliver the oldest
    consensus message of some link (FIFO per link, no loss), or let a master send
    its path.  Every ``Moved`` becomes an :class:`Event`, 1 ms apart in HLC.
    """
    ex = Executor(CORRECTED, k, variant)
    robots: list[Robot] = [ex.start(i) for i in range(k)]
    links: dict[tuple[int, int], deque[Msg]] = {(s, d): deque() for s in range(k) for d in range(k) if s != d}
    steps = [0] * k
    events: list[Event] = []
    clock = [0]

    def stamp() -> int:
        clock[0] += MS
        return clock[0]

    for i in range(k):
        events.append(Event(i, "idle", "idle", "boot", 0, (stamp(), 0), 0, 0))

    def record(i: int, effects: tuple[object, ...], path: Hashable = None) -> None:
        follow: Decision | None = None
        for eff in effects:
            if isinstance(eff, Send):
                m = eff.msg
                for j in [j for j in range(k) if j != i] if m.dst == -1 else [m.dst]:
                    links[(i, j)].append(m)
            elif isinstance(eff, Decision) and eff.role is Role.FOLLOWER:
                follow = eff
            elif isinstance(eff, Moved):
                steps[i] += 1
                master, p = -1, None
                if eff.label == "path?":
                    assert follow is not None
                    master, p = follow.master, follow.path
                elif eff.label == "path!":
                    master, p = i, path
                events.append(Event(i, eff.src, eff.dst, eff.label, eff.round, (stamp(), 0), steps[i], 0, master, p))

    for c in choices:
        options: list[tuple[str, int, int]] = []
        for i, rb in enumerate(robots):
            options += [("fire", i, n) for n in range(len(ex.local_events(rb)))]
            if ex.can_send_path(rb):
                options.append(("path", i, 0))
        options += [("deliver", s, d) for (s, d), q in links.items() if q]
        if not options:
            break
        kind, a, b = options[c % len(options)]
        if kind == "fire":
            robots[a], eff = ex.fire(robots[a], ex.local_events(robots[a])[b])
            record(a, eff)
        elif kind == "path":
            core = robots[a].core
            assert core is not None
            path = ("path", a, core.round)
            robots[a], eff = ex.path_ready(robots[a], path)
            record(a, eff, path)
        else:
            msg = links[(a, b)].popleft()
            robots[b], eff = ex.deliver(robots[b], msg)
            record(b, eff)
    return events


def monitor_run(events: list[Event], jitters: list[int]) -> tuple[Monitor, list[Verdict]]:
    """Deliver ``events`` to a monitor in arrival order (wall + jitter < window), ticking as they come."""
    mon = Monitor(CORRECTED, 3, grace_ns=50 * MS)
    for r in range(3):
        mon.robot_up(r, 0)
    arrivals = [
        (e.hlc[0] + jitters[n % len(jitters)] % WINDOW if jitters else e.hlc[0], n) for n, e in enumerate(events)
    ]
    out: list[Verdict] = []
    for at, n in sorted(arrivals):
        out += mon.tick(at)
        mon.submit(replace(events[n], arrived_ns=at))
    out += mon.finish((events[-1].hlc[0] if events else 0) + 10**9)
    return mon, out


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.integers(0, 2**16), min_size=20, max_size=400),
    st.lists(st.integers(0, 2**32), max_size=16),
)
def test_executed_corrected_traces_have_no_findings(choices: list[int], jitters: list[int]) -> None:
    events = executor_trace(choices)
    mon, out = monitor_run(events, jitters)
    assert out == [], [v.text for v in out]
    s = mon.summary()
    assert s["consensus_disagreements"] == 0
    assert s["illegal_meta_states"] == 0
    assert s["unconfirmed_paths"] == 0
    assert s["lost_events"] == 0
    assert s["bad_events"] == 0
    assert s["events"] == len(events)
    assert s["rounds_completed"] == sum(1 for e in events if e.label == "path!")


def long_executed_trace(seed: int) -> list[Event]:
    rng = random.Random(seed)
    return executor_trace([rng.randrange(2**16) for _ in range(1500)])


def test_executed_traces_complete_rounds() -> None:
    # the scheduler really drives the protocol through rounds, so the property test is not vacuous
    events = long_executed_trace(1)
    mon, out = monitor_run(events, [1_234_567, 3_999_999, 17])
    assert out == []
    s = mon.summary()
    assert s["rounds_completed"] >= 3
    assert len(set(s["masters"].values())) >= 2  # master duty rotates with the queue
    assert s["timing"]["consensus->path_finding"]["n"] >= 1


def test_tampered_executed_trace_is_caught() -> None:
    events = long_executed_trace(2)
    n = next(i for i, e in enumerate(events) if e.label == "path?")
    tampered = [*events[:n], replace(events[n], path=("forged",)), *events[n + 1 :]]
    _, out = monitor_run(tampered, [])
    assert kinds(out) == ["foreign-path"]
    assert events[n].robot in out[0].robots
    m = next(i for i, e in enumerate(events) if e.label == "path!" and e.round >= 1)
    dropped = [e for i, e in enumerate(events) if i != m]  # the master's path of a round never arrives
    _, out = monitor_run(dropped, [])
    assert "lost-event" in kinds(out)
    assert "round-without-master" in kinds(out)


def test_broken_consensus_variants_are_caught_on_executed_traces() -> None:
    # a minority quorum elects a master per candidate: two masters, two path finders, foreign paths
    rng = random.Random(3)
    _, out = monitor_run(executor_trace([rng.randrange(2**16) for _ in range(400)], variant=Variant.MINORITY), [])
    assert {"two-masters", "foreign-path", "illegal-meta-state"} <= set(kinds(out))
    # acking every SYNC as the first one: some schedules elect two masters
    caught = 0
    for seed in range(20):
        rng = random.Random(seed)
        mon, _ = monitor_run(executor_trace([rng.randrange(2**16) for _ in range(400)], variant=Variant.ACK_TWICE), [])
        caught += mon.summary()["consensus_disagreements"] > 0
    assert caught >= 1


def test_a_restarted_robots_events_never_sort_before_its_previous_incarnations() -> None:
    # Robot 2 leads round 0 with timestamps taken from a peer whose clock runs 2 s ahead, crashes,
    # and boots again at once: its fresh clock stamps the boot *below* its own last transitions.
    # Program order wins: the old incarnation's path is judged (no lost events, no round without
    # a master), then the new incarnation's boot and resync.
    tr = Trace()
    ahead = 2000.0
    for r in range(3):
        tr.boot(r, 0)
    tr.move(2, "idle", "detection", "locate", 100, 0)
    tr.move(2, "detection", "consensus", "detect", 101 + ahead, 0)
    tr.move(2, "consensus", "path_finding", "sync!", 102 + ahead, 0)
    for r in (0, 1):
        tr.move(r, "idle", "awaiting_path", "sync?", 103 + ahead, 0)
    tr.move(2, "path_finding", "path_following", "path!", 104 + ahead, 0, 2, ("p", 0))
    for r in (0, 1):
        tr.move(r, "awaiting_path", "path_following", "path?", 105 + ahead, 0, 2, ("p", 0))
    tr.boot(2, 300, round_=1, restarts=1)  # 300 ms on its own clock: below 2104
    tr.resync(2, 106 + ahead, 1)
    mon = Monitor(CORRECTED, 3, window_ns=WINDOW, grace_ns=500 * MS)
    for r in range(3):
        mon.robot_up(r, 0)
    out: list[Verdict] = []
    for e in tr.events:
        mon.submit(e)
    out += mon.tick(int(3000 * MS))
    out += mon.finish(int(3000 * MS))
    assert [v for v in findings(out) if v.verdict in ("lost-event", *DISAGREEMENTS)] == [], findings(out)
    assert mon.summary()["rounds_completed"] == 1


# --------------------------------------------------------------------------- watermarks: held-up transitions


def _arrivals(
    mon: Monitor, items: list[tuple[float, str, object]], until: float, step: float = 1.0
) -> list[tuple[float, Verdict]]:
    """Feed (arrival ms, "event" | "pulse" | "down", payload) in arrival order, ticking every ``step`` ms.

    Returns each verdict with the time of the tick (or finish) that produced it.
    """
    out: list[tuple[float, Verdict]] = []
    todo = sorted(items, key=lambda it: it[0])
    t = 0.0
    i = 0
    while t <= until:
        while i < len(todo) and todo[i][0] <= t:
            _, what, x = todo[i]
            if what == "event":
                assert isinstance(x, Event)
                mon.submit(x)
            elif what == "pulse":
                assert isinstance(x, tuple)
                mon.clock(*x)
            else:
                assert isinstance(x, int)
                mon.robot_down(x, int(t * MS))
            i += 1
        out += [(t, v) for v in mon.tick(int(t * MS))]
        t += step
    out += [(until, v) for v in mon.finish(int(until * MS))]
    return out


def _pulses(robots: tuple[int, ...], until: float, every: float = 25.0) -> list[tuple[float, int, HLC]]:
    return [(n * every, r, (int(n * every * MS), 0)) for r in robots for n in range(1, int(until / every) + 1)]


def test_a_master_path_held_up_in_the_network_is_not_judged_after_the_next_masters_start() -> None:
    # What a run over a lossy kernel network showed: robot 2 leads round 0 and sends its path at 4 ms,
    # but TCP retransmits that frame and it (with all robot 2 sent after it) reaches the supervisor at
    # 300 ms.  Meanwhile robot 0 leads round 1 and enters path finding at 9 ms.  Judged at 9 ms with
    # only the window, robot 2 is still "finding": an illegal meta-state that never existed.
    tr = Trace()
    for r in range(3):
        tr.boot(r, 0)
    tr.corrected_round(0, 2, 0.0)  # robot 2's path at 4 ms, everyone's "transported" at 6 ms
    tr.move(0, "idle", "detection", "locate", 7, 1)
    tr.move(0, "detection", "consensus", "detect", 8, 1)
    tr.move(0, "consensus", "path_finding", "sync!", 9, 1)
    tr.move(1, "idle", "awaiting_path", "sync?", 10, 1)
    tr.move(0, "path_finding", "path_following", "path!", 40, 1, 0, ("p", 1))
    tr.move(1, "awaiting_path", "path_following", "path?", 41, 1, 0, ("p", 1))

    def late(robot: int, stamp: float) -> float:
        return 300.0 if robot == 2 and 4 <= stamp < 290 else stamp + 1.0  # one stream, in order

    items: list[tuple[float, str, object]] = [(late(e.robot, e.hlc[0] / MS), "event", e) for e in tr.events]
    items += [(late(r, t), "pulse", (r, 0, h)) for t, r, h in _pulses((0, 1, 2), 500)]

    def run(hold_ms: float) -> list[str]:
        mon = Monitor(CORRECTED, 3, window_ns=WINDOW, hold_ns=int(hold_ms * MS))
        for r in range(3):
            mon.robot_up(r, 0)
        out = [v.verdict for _, v in _arrivals(mon, items, 600)]
        assert mon.summary()["rounds_completed"] == 2
        return out

    assert "illegal-meta-state" in run(0)  # the window alone: the false verdict
    held = run(2000)
    assert [k for k in held if k in ("illegal-meta-state", "lost-event", *DISAGREEMENTS)] == [], held


def test_a_silent_robot_holds_the_verdicts_back_for_hold_ns_at_most_and_a_gone_one_not_at_all() -> None:
    tr = flawed_race()  # two path finders from 25 ms (robots 0 and 1); robot 2 takes a path at 61 ms
    events: list[tuple[float, str, object]] = [(e.hlc[0] / MS + 1, "event", e) for e in tr.events]
    events_no2 = [it for it in events if not (isinstance(it[2], Event) and it[2].robot == 2 and it[2].step > 0)]
    hold = 500.0

    def first_illegal(items: list[tuple[float, str, object]]) -> float:
        mon = Monitor(FLAWED, 3, window_ns=WINDOW, hold_ns=int(hold * MS))
        for r in range(3):
            mon.robot_up(r, 0)
        out = _arrivals(mon, items, 1000)
        return min(t for t, v in out if v.verdict == "illegal-meta-state")

    pulses01 = [(t + 1, "pulse", (r, 0, h)) for t, r, h in _pulses((0, 1), 1000)]
    pulses = [(t + 1, "pulse", (r, 0, h)) for t, r, h in _pulses((0, 1, 2), 1000)]
    # robot 2's next transition (61 ms) tells that its stream has passed 25 ms
    assert 61 + 1 <= first_illegal(events + pulses01) <= 61 + 2
    # robot 2 silent after its boot, alive: the episode starting at 25 ms waits for it, hold_ns at most ...
    assert 25 + hold <= first_illegal(events_no2 + pulses01) <= 25 + hold + 2
    # ... and not once its pulses show that it has passed 25 ms
    assert first_illegal(events_no2 + pulses) <= 25 + 25 + 2
    # a robot whose liveliness is gone is not waited for: the window rule alone
    assert first_illegal([*events_no2, (5.0, "down", 2), *pulses01]) <= 25 + 1 + 5 + 1


def test_clock_pulses_of_a_superseded_incarnation_say_nothing_and_bad_ones_are_counted() -> None:
    mon = Monitor(FLAWED, 3, window_ns=WINDOW, hold_ns=500 * MS)
    tr = Trace()
    tr.boot(0, 0)
    tr.boot(1, 0, restarts=1)
    for e in tr.events:
        mon.submit(e)
    mon.tick(10 * MS)  # the boots are applied
    mon.clock(1, 0, (100 * MS, 0))  # incarnation 0 of robot 1 is superseded: no watermark from it
    mon.clock(0, 0, (100 * MS, 0))
    tr2 = Trace()
    e = tr2.move(0, "idle", "detection", "locate", 50)
    mon.submit(replace(e, step=1))
    assert mon.next_release_ns() == 50 * MS + 500 * MS - WINDOW  # held for robot 1's stream
    mon.clock(1, 1, (60 * MS, 0))
    assert mon.next_release_ns() == 50 * MS  # robot 1's stream is past it now
    for bad in ((5, 0, (1, 0)), (0, -1, (1, 0)), ("0", 0, (1, 0)), (0, 0, (1,)), (True, 0, (1, 0)), (0, 0, [1, 0])):
        mon.clock(*bad)
    out = mon.finish(int(200 * MS))
    assert sum(v.verdict == "bad-event" for v in out) == 6
