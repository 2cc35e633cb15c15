"""The csp-semantics checker: the paper's verdicts, concrete shortest counterexamples, symmetry."""

from __future__ import annotations

from pathlib import Path

import pytest
from harness.runs import assert_valid_run

from swarmrt.core.spec import load_spec, parse_spec
from swarmrt.verify.checker import CheckResult, Counterexample, check
from swarmrt.verify.cutoff import cutoff
from swarmrt.verify.timeline import render_counterexample, render_result

ROOT = Path(__file__).resolve().parent.parent
FLAWED = load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml")


def test_flawed_k3_full_space_is_64_with_all_three_failures() -> None:
    r = check(FLAWED, robots=3, symmetry=False)
    assert r.states == 64
    assert r.deadlock is not None
    assert r.violations["one-path-finder"] is not None
    assert r.livelock is not None
    assert not r.clean


def test_symmetry_gives_the_same_verdicts_on_fewer_states() -> None:
    for k in range(1, 7):
        full = check(FLAWED, robots=k, symmetry=False)
        red = check(FLAWED, robots=k, symmetry=True)
        assert full.verdicts() == red.verdicts(), k
        assert red.states <= full.states
    assert check(FLAWED, robots=3).states == 20  # multisets of 3 robots over 4 states


def test_k1_is_clean() -> None:
    # one robot: it finds the path, "broadcasts" to nobody, follows and transports.
    r = check(FLAWED, robots=1, symmetry=False)
    assert r.clean
    assert r.states == 4


@pytest.mark.parametrize("symmetry", [False, True])
def test_counterexamples_are_concrete_shortest_runs(symmetry: bool) -> None:
    r = check(FLAWED, robots=3, symmetry=symmetry)
    for cx in (r.deadlock, r.violations["one-path-finder"], r.livelock):
        assert cx is not None
        assert_valid_run(FLAWED, 3, cx)
    viol = r.violations["one-path-finder"]
    assert viol is not None
    assert len(viol.steps) == 4  # two robots each locate and detect
    assert cx_states(viol).count("path_finding") == 2
    assert r.deadlock is not None
    assert cx_states(r.deadlock) == ("path_finding",) * 3
    assert r.livelock is not None
    assert r.livelock.loop, "a livelock comes with a loop that shows the swarm still moving"


def cx_states(cx: Counterexample) -> tuple[str, ...]:
    return cx.named(cx.final())


def test_violation_at_k100_names_two_robots_and_folds_the_rest() -> None:
    r = check(FLAWED, robots=100, symmetry=True)
    assert r.states == 176851  # C(103, 3): multisets of 100 robots over 4 states
    viol = r.violations["one-path-finder"]
    assert viol is not None
    assert_valid_run(FLAWED, 100, viol)
    text = render_counterexample(viol)
    assert "robot 0" in text
    assert "robot 1" in text
    assert "robots 2..99 stay in idle throughout" in text


def test_a_counterexample_where_many_robots_move_is_a_list_and_the_table_on_request() -> None:
    """k=40: the deadlock needs every robot; 40 columns would be wider than any screen."""
    r = check(FLAWED, robots=40, symmetry=True)
    dead = r.deadlock
    assert isinstance(dead, Counterexample)
    listed = render_counterexample(dead).splitlines()
    table = render_counterexample(dead, wide=True).splitlines()
    assert listed[0] == "   0  40 in idle"
    assert listed[1] == "   1  robot 0: locate → detection"
    assert len(listed) == len(dead.steps) + 4  # start, steps, the reached meta-state, the key, the note
    assert listed[-3].startswith("   =  the meta-state reached: 40 in ")
    assert "`swarmrt check --wide` prints it" in listed[-2]
    assert max(len(line) for line in listed) < 120
    assert table[0].split("│")[40].strip() == "robot 39"  # the table, one column per robot
    assert sum(len(line) for line in listed) * 10 < sum(len(line) for line in table)
    assert "robots 0..39" not in "\n".join(listed)  # a step moves one robot here


def test_robots_that_take_the_same_transition_in_one_step_are_one_group() -> None:
    spec = parse_spec(BROADCAST_CALL)
    r = check(spec, robots=10, symmetry=True)
    cx = r.violations["few-coming"]
    assert isinstance(cx, Counterexample)
    lines = render_counterexample(cx).splitlines()
    assert lines[0] == "   0  10 in idle"
    assert lines[1] == "   1  robot 0: decide → calling"
    assert lines[2] == "   2  robot 0: call! → coming; robots 1..9: call? → coming", lines
    assert lines[3] == "   =  the meta-state reached: 10 in coming"


def test_timeline_shows_each_move() -> None:
    r = check(FLAWED, robots=3, symmetry=False)
    viol = r.violations["one-path-finder"]
    assert viol is not None
    lines = render_counterexample(viol).splitlines()
    assert lines[0].split("│")[1].strip() == "robot 0"
    body = "\n".join(lines)
    assert "locate → detection" in body
    assert "detect → path_finding" in body
    assert "2 robots in {path_finding} where at most 1 may be" in body


BROADCAST_CALL = """\
name: callers
robots: 10
initial: idle
states: [idle, calling, coming]
channels: {call: broadcast}
transitions:
  - {from: idle, event: decide, to: calling}
  - {from: calling, send: call, to: coming}
  - {from: idle, receive: call, to: coming}
  - {from: coming, event: done, to: idle}
  - {from: calling, receive: call, to: calling}
  - {from: coming, receive: call, to: coming}
invariants:
  - {name: few-coming, at_most: 8, of: [coming]}
"""

UNICAST = """\
name: token
robots: 3
initial: waiting
states: [waiting, holding, working]
channels: {token: unicast}
transitions:
  - {from: holding, event: work, to: working}
  - {from: working, send: token, to: waiting}
  - {from: waiting, receive: token, to: holding}
invariants:
  - {name: one-worker, at_most: 1, of: [holding, working]}
progress: [work]
"""


def test_unicast_needs_a_partner_and_deadlocks_without_a_holder() -> None:
    spec = parse_spec(UNICAST)
    r = check(spec, symmetry=False)
    # nobody holds the token initially: nothing can move.
    assert r.states == 1
    assert r.deadlock is not None
    assert r.deadlock.steps == ()
    assert r.violations["one-worker"] is None


def test_unicast_grab_race_is_caught_with_and_without_symmetry() -> None:
    spec = parse_spec(
        UNICAST.replace("initial: waiting", "initial: waiting").replace(
            "  - {from: holding, event: work, to: working}",
            "  - {from: holding, event: work, to: working}\n  - {from: waiting, event: grab, to: holding}",
        )
    )
    r = check(spec, symmetry=False)
    assert r.violations["one-worker"] is not None  # two robots grab
    full = check(spec, symmetry=True)
    assert full.verdicts() == r.verdicts()


def test_render_result_lists_every_verdict() -> None:
    text = render_result(check(FLAWED))
    assert "FAIL  deadlock" in text
    assert "FAIL  invariant one-path-finder" in text
    assert "FAIL  livelock" in text


def test_json_fields() -> None:
    r: CheckResult = check(FLAWED, robots=3, symmetry=False)
    j = r.to_json()
    for key in (
        "robots",
        "semantics",
        "symmetry",
        "states",
        "transitions",
        "deadlock",
        "violations",
        "livelock",
        "seconds",
    ):
        assert key in j
    assert j["states"] == 64
    assert j["violations"] == {"one-path-finder": True}
    assert j["counterexamples"]["violation:one-path-finder"]["steps"][0]["moves"][0]["label"] == "locate"


def test_cutoff_settles_the_flawed_violation_for_every_k() -> None:
    cut = cutoff(FLAWED)
    by = {v.verdict: v for v in cut.verdicts}
    assert by["violation:one-path-finder"].all_k
    assert by["violation:one-path-finder"].statement == "fails for every k >= 2"
    assert by["deadlock"].all_k
    assert by["deadlock"].statement == "fails for every k >= 2"
    assert not by["livelock"].all_k


CLEAN = """\
name: lonely
robots: 3
initial: a
states: [a, b]
transitions:
  - {from: a, event: go, to: b}
  - {from: b, event: back, to: a}
invariants:
  - {name: some-a, at_most: 5, of: [b]}
progress: [back]
"""


def test_cutoff_proves_holds_for_every_k() -> None:
    spec = parse_spec(CLEAN)
    by = {v.verdict: v for v in cutoff(spec).verdicts}
    assert by["deadlock"].all_k
    assert by["deadlock"].statement.startswith("holds")
    # at most 5 of any k robots in b: fails from k = 6 on, which the no-broadcast argument settles
    assert by["violation:some-a"].statement == "fails for every k >= 6"


ELECTION = """\
name: election
robots: 4
initial: ready
states: [ready, leader, follower]
channels: {elect: broadcast, done: broadcast}
transitions:
  - {from: ready, send: elect, to: leader}
  - {from: ready, receive: elect, to: follower}
  - {from: leader, send: done, to: ready}
  - {from: follower, receive: done, to: ready}
invariants:
  - {name: one-leader, at_most: 1, of: [leader]}
progress: [done]
"""


def test_cutoff_proves_a_broadcast_election_safe_for_every_k() -> None:
    spec = parse_spec(ELECTION)
    for k in range(1, 6):
        assert check(spec, robots=k).clean, k
    by = {v.verdict: v for v in cutoff(spec).verdicts}
    assert by["violation:one-leader"].all_k
    assert by["violation:one-leader"].statement == "holds for every k"
    assert by["deadlock"].all_k
