"""Automatic repair (Alg. 1 and Alg. 2): the trigger, the corrected spec, its file and its CSP."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import pytest
from harness.strategies import dump_spec, specs
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.spec import Action, ChannelKind, ConsensusBlock, Spec, SpecWarning, load_spec, parse_spec
from swarmrt.verify.checker import Counterexample, check
from swarmrt.verify.repair import RepairError, Row, corrected_equations, find_trigger, repair, to_yaml

SPECS = Path(__file__).resolve().parents[1] / "robots" / "specs"
FLAWED = SPECS / "paper_flawed.yaml"
CORRECTED = SPECS / "paper_corrected.yaml"


def spec_of(text: str) -> Spec:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SpecWarning)
        return parse_spec(text)


def edges(spec: Spec) -> set[tuple[str, str, str, str]]:
    return {(t.src, t.action.value, t.label, t.dst) for t in spec.transitions}


# Two internal events in a row (spot, then claim) are needed before two robots lead.
SEQUENCE = """
name: spot-and-claim
robots: 2
initial: idle
states: [idle, seen, leading, following]
channels: {plan: broadcast}
transitions:
  - {from: idle, event: spot, to: seen}
  - {from: seen, event: lose, to: idle}
  - {from: seen, event: claim, to: leading}
  - {from: leading, send: plan, to: following}
  - {from: idle, receive: plan, to: following}
  - {from: seen, receive: plan, to: following}
  - {from: following, event: done, to: idle}
invariants:
  - {name: one-leader, at_most: 1, of: [leading]}
progress: [done]
"""

# The claimer hands the job to one helper over a unicast channel.
UNICAST = """
name: job-shop
robots: 2
initial: idle
states: [idle, claimed, working, helping]
channels: {job: unicast}
transitions:
  - {from: idle, event: spot, to: claimed}
  - {from: claimed, send: job, to: working}
  - {from: idle, receive: job, to: helping}
  - {from: working, event: done, to: idle}
  - {from: helping, event: done, to: idle}
invariants:
  - {name: one-claimer, at_most: 1, of: [claimed]}
progress: [done]
"""

# Deadlocks at once (nobody holds the token), but no invariant ever fails.
RELAY = """
name: relay
robots: 2
initial: idle
states: [idle, working, handing_over]
channels: {token: unicast}
transitions:
  - {from: idle, receive: token, to: working}
  - {from: working, event: finish, to: handing_over}
  - {from: handing_over, send: token, to: idle}
invariants:
  - {name: one token, at_most: 1, of: [working, handing_over]}
"""


# --------------------------------------------------------------------------- Alg. 1


def test_the_papers_trigger_is_detect_at_k2() -> None:
    report = find_trigger(load_spec(FLAWED), 6)
    assert report is not None
    assert report.event == "detect"
    assert report.k == 2
    assert report.invariant == "one-path-finder"
    assert [(t.src, t.dst) for t in report.transitions] == [("detection", "path_finding")]
    assert report.describe() == "detection -> path_finding"
    assert report.robots == (0, 1)
    assert report.chain == ("locate", "detect")
    assert report.same_cause == ("deadlock",)
    assert "detect fired concurrently is the trigger" in report.reason
    assert "robots 0 and 1 in {path_finding}" in report.reason
    cx = report.counterexample
    assert isinstance(cx, Counterexample)
    assert cx.named(cx.final()) == ("path_finding", "path_finding")


def test_a_violation_needing_two_events_in_a_row_puts_consensus_on_the_last() -> None:
    report = find_trigger(spec_of(SEQUENCE), 3)
    assert report is not None
    assert (report.event, report.chain, report.k) == ("claim", ("spot", "claim"), 2)
    assert report.describe() == "seen -> leading"
    assert "the sequence spot → claim" in report.reason
    assert "consensus on its last event, claim, the one that enters the illegal states" in report.reason
    assert "(spot) lead only into legal states" in report.reason
    result = repair(spec_of(SEQUENCE), max_robots=4)
    assert result.changed
    assert result.clean
    # the robot that saw something but did not claim yet joins the round too
    assert ("seen", "receive", "sync", "awaiting_plan") in edges(result.spec)


def test_a_clean_spec_has_no_trigger() -> None:
    assert find_trigger(load_spec(CORRECTED), 4) is None


# --------------------------------------------------------------------------- Alg. 2


def test_repair_of_the_paper_builds_the_corrected_design() -> None:
    flawed = load_spec(FLAWED)
    result = repair(flawed, max_robots=6)
    spec = result.spec
    assert result.changed
    assert result.original is flawed
    assert result.trigger is not None
    assert result.trigger.event == "detect"
    assert spec.name == "paper-corrected"
    assert spec.states == ("idle", "detection", "consensus", "path_finding", "awaiting_path", "path_following")
    assert dict(spec.channels) == {"path": ChannelKind.BROADCAST, "sync": ChannelKind.BROADCAST}
    assert edges(spec) == {
        ("idle", "event", "locate", "detection"),
        ("detection", "event", "detect", "consensus"),
        ("detection", "event", "reject", "idle"),
        ("path_finding", "send", "path", "path_following"),
        ("path_following", "event", "transported", "idle"),
        ("consensus", "send", "sync", "path_finding"),
        ("consensus", "receive", "sync", "awaiting_path"),
        ("idle", "receive", "sync", "awaiting_path"),
        ("awaiting_path", "receive", "path", "path_following"),  # the follower follows, it does not find paths
    }
    assert spec.consensus == ConsensusBlock(
        trigger="detect",
        state="consensus",
        sync="sync",
        winner="path_finding",
        follower="awaiting_path",
        path="path",
    )
    assert (spec.invariants, spec.progress, spec.robots) == (flawed.invariants, flawed.progress, flawed.robots)
    assert "paper-corrected is clean for k=2..6" in result.message


def test_timing_follows_the_trigger_and_drops_what_cannot_be_carried() -> None:
    result = repair(load_spec(FLAWED), max_robots=2)
    assert {p: dict(t) for p, t in result.spec.timing.items()} == {
        "simulation": {
            "detection->consensus": (0.07, 0.02),
            "path_finding->path_following": (31.16, 1.66),
            "detection->idle": (129.04, 2.99),
        },
        "physical": {
            "detection->consensus": (1588.6, 1390.8),
            "path_finding->path_following": (116.1, 56.5),
            "detection->idle": (1698.1, 1414.0),
        },
    }
    assert "timing simulation 'detection->path_finding' is now 'detection->consensus'" in "\n".join(result.notes)
    assert any("'idle->path_following' dropped" in n for n in result.notes)


def test_the_committed_corrected_file_is_what_repair_writes() -> None:
    written = to_yaml(repair(load_spec(FLAWED), max_robots=6).spec)
    assert CORRECTED.read_bytes() == written.encode("utf-8")


def test_corrected_is_clean_for_k2_to_6_and_flawed_is_not() -> None:
    flawed, corrected = load_spec(FLAWED), load_spec(CORRECTED)
    result = repair(flawed, max_robots=6)
    assert [r.k for r in result.before] == [2, 3, 4, 5, 6]
    for k, before, after in zip(range(2, 7), result.before, result.after, strict=True):
        bad, good = check(flawed, robots=k), check(corrected, robots=k)
        assert bad.violations["one-path-finder"] is not None
        assert bad.deadlock is not None
        assert good.clean, f"corrected fails at k={k}: {good.verdicts()}"
        assert before == Row.of(bad)
        assert after == Row.of(good)
        assert not before.clean
        assert after.clean
    assert result.clean
    for k in (2, 3, 4):  # the counter abstraction agrees with the concrete swarm (queue head included)
        assert check(corrected, robots=k, symmetry=False).clean


def test_the_table_shows_states_and_verdicts_per_k() -> None:
    table = repair(load_spec(FLAWED), max_robots=3).table().splitlines()
    assert table[0].split() == ["k", "states", "before", "verdicts", "before", "states", "after", "verdicts", "after"]
    assert table[1].split() == ["2", "10", "deadlock,", "violation:one-path-finder", "11", "clean"]
    assert table[2].split() == ["3", "20", "deadlock,", "livelock,", "violation:one-path-finder", "21", "clean"]
    assert len(table) == 3


def test_a_clean_spec_comes_back_unchanged() -> None:
    spec = load_spec(CORRECTED)
    result = repair(spec, max_robots=4)
    assert not result.changed
    assert result.spec is spec
    assert result.trigger is None
    assert (
        result.message
        == "paper-corrected passes every check for k=2..4: nothing to repair, the spec is returned unchanged"
    )
    assert result.before == result.after
    assert result.clean
    assert result.notes == ()


def test_new_names_do_not_clash_with_the_specs_own() -> None:
    text = FLAWED.read_text(encoding="utf-8").replace("detection", "consensus").replace("reject", "sync")
    text = text.replace("name: paper-flawed", "name: taken")
    result = repair(spec_of(text), max_robots=3)
    spec = result.spec
    assert spec.name == "taken-corrected"
    assert spec.consensus is not None
    assert (spec.consensus.state, spec.consensus.sync) == ("consensus_2", "sync_2")
    assert ("consensus", "event", "sync", "idle") in edges(spec)
    assert result.clean


def test_a_unicast_path_cannot_carry_consensus() -> None:
    spec = spec_of(UNICAST)
    report = find_trigger(spec, 3)
    assert report is not None
    assert report.event == "spot"
    assert report.k == 2
    with pytest.raises(RepairError, match=r"unicast channel 'job'.*'job' must be broadcast"):
        repair(spec, max_robots=3)


def test_a_failure_that_breaks_no_invariant_is_not_repaired() -> None:
    spec = spec_of(RELAY)
    assert check(spec, robots=2).deadlock is not None
    assert find_trigger(spec, 3) is None
    with pytest.raises(RepairError, match=r"fails at k=2 \(deadlock.*breaks no invariant"):
        repair(spec, max_robots=3)


def test_a_spec_with_consensus_that_still_fails_is_not_repaired_again() -> None:
    text = CORRECTED.read_text(encoding="utf-8").replace(
        "invariants:\n", "invariants:\n  - {name: nobody-waits, at_most: 0, of: [awaiting_path]}\n"
    )
    with pytest.raises(RepairError, match="already has a consensus block"):
        repair(spec_of(text), max_robots=2)


@pytest.mark.parametrize("k", [1, 0, -3, True])
def test_fewer_than_two_robots_is_a_usage_error(k: int) -> None:
    spec = load_spec(FLAWED)
    with pytest.raises(UsageError, match=r"K >= 2"):
        repair(spec, max_robots=k)
    with pytest.raises(UsageError, match=r"K >= 2"):
        find_trigger(spec, k)


# --------------------------------------------------------------------------- to_yaml


def test_both_paper_specs_round_trip() -> None:
    for path in (FLAWED, CORRECTED):
        spec = load_spec(path)
        assert parse_spec(to_yaml(spec), file=str(path)) == spec


def test_the_writer_keeps_the_flawed_files_layout() -> None:
    lines = to_yaml(load_spec(FLAWED)).splitlines()
    assert lines[:6] == [
        "name: paper-flawed",
        "robots: 3",
        "initial: idle",
        "states: [idle, detection, path_finding, path_following]",
        "channels: {path: broadcast}",
        "transitions:",
    ]
    assert lines[6] == "  - {from: idle, event: locate, to: detection}            # l : internal"
    assert lines[9] == "  - {from: path_finding, send: path, to: path_following}  # c!p : every other robot receives"
    assert '    "detection->path_finding": [0.07, 0.02]' in lines


def test_the_corrected_file_names_each_transitions_csp_reading() -> None:
    text = CORRECTED.read_text(encoding="utf-8")
    assert "to: path_finding}           # s!s : the head of the queue syncs and leads\n" in text
    assert "to: awaiting_path}       # s?s : a lower candidate yields and follows\n" in text
    assert "to: path_following}  # c?p : the leader's path arrives\n" in text


@st.composite
def decorated_specs(draw: st.DrawFn) -> Spec:
    """Random specs with free-text names and descriptions, and timing profiles."""
    spec = draw(specs())
    names = draw(
        st.lists(st.text(max_size=12), min_size=len(spec.invariants), max_size=len(spec.invariants), unique=True)
    )
    pairs = list(dict.fromkeys(f"{t.src}->{t.dst}" for t in spec.transitions))
    number = st.floats(min_value=0, max_value=1e300, allow_nan=False, allow_infinity=False)
    profiles = draw(st.lists(st.sampled_from(["simulation", "true", "_p", "null"]), max_size=2, unique=True))
    timing = {
        p: {key: (draw(number), draw(number)) for key in draw(st.lists(st.sampled_from(pairs), unique=True))}
        for p in profiles
    }
    return dataclasses.replace(
        spec,
        name=draw(st.text(max_size=20)),
        description=draw(st.text(max_size=40)),
        invariants=tuple(dataclasses.replace(i, name=n) for i, n in zip(spec.invariants, names, strict=True)),
        timing=timing,
    )


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(decorated_specs())
def test_to_yaml_round_trips_random_specs(spec: Spec) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SpecWarning)
        back = parse_spec(to_yaml(spec), file=spec.source)
    assert back == spec, dump_spec(spec)
    assert to_yaml(back) == to_yaml(spec)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs(max_robots=3, min_channels=1, min_transitions=3))
def test_repair_of_random_specs_is_valid_or_refused(spec: Spec) -> None:
    try:
        result = repair(spec, max_robots=3)
    except RepairError:
        return
    assert isinstance(result.spec, Spec)
    if not result.changed:
        assert result.spec is spec
        assert all(r.clean for r in result.before)
        return
    cons = result.spec.consensus
    assert cons is not None
    assert result.trigger is not None
    assert cons.trigger == result.trigger.event
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SpecWarning)
        assert parse_spec(to_yaml(result.spec), file=result.spec.source) == result.spec
    # no receive of the path is left outside the follower state
    assert all(
        t.src == cons.follower for t in result.spec.transitions if t.action is Action.RECEIVE and t.label == cons.path
    )


@st.composite
def race_specs(draw: st.DrawFn) -> tuple[Spec, tuple[str, ...]]:
    """The paper's shape with random names: a chain of events into a leader state, the leader broadcasts.

    Some states on the chain may give up (back to the initial state) or hear the leader too.
    """
    pool = ["idle", "true", "do", "seen", "near", "lead", "follow", "consensus", "awaiting_msg", "S_x"]
    names = draw(st.permutations(pool))
    length = draw(st.integers(1, 3))
    chain_states = [names[0], *names[1:length], names[length]]  # initial, intermediates, leader
    follow = names[length + 1]
    events = draw(
        st.lists(
            st.sampled_from(["go", "stop", "tick", "sync", "step", "aim"]),
            min_size=length + 2,
            max_size=length + 2,
            unique=True,
        )
    )
    channel = draw(st.sampled_from(["msg", "path", "plan"]))
    rows = [
        f"  - {{from: {a!r}, event: {e}, to: {b!r}}}"
        for a, b, e in zip(chain_states, chain_states[1:], events, strict=False)
    ]
    rows.append(f"  - {{from: {chain_states[-1]!r}, send: {channel}, to: {follow!r}}}")
    rows.append(f"  - {{from: {names[0]!r}, receive: {channel}, to: {follow!r}}}")
    rows.append(f"  - {{from: {follow!r}, event: {events[-1]}, to: {names[0]!r}}}")
    for mid in chain_states[1:-1]:
        if draw(st.booleans()):
            rows.append(f"  - {{from: {mid!r}, event: {events[-2]}, to: {names[0]!r}}}")
        if draw(st.booleans()):
            rows.append(f"  - {{from: {mid!r}, receive: {channel}, to: {follow!r}}}")
    text = "\n".join(
        [
            "name: race",
            "robots: 2",
            f"initial: {names[0]!r}",
            f"states: [{', '.join(repr(n) for n in names[: length + 2])}]",
            f"channels: {{{channel}: broadcast}}",
            "transitions:",
            *rows,
            "invariants:",
            f"  - {{name: one-leader, at_most: 1, of: [{chain_states[-1]!r}]}}",
            f"progress: [{events[-1]}]",
        ]
    )
    return spec_of(text), tuple(events[:length])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(race_specs())
def test_races_in_the_papers_shape_are_repaired(case: tuple[Spec, tuple[str, ...]]) -> None:
    spec, chain = case
    result = repair(spec, max_robots=3)
    assert result.trigger is not None
    assert (result.trigger.event, result.trigger.chain, result.trigger.k) == (chain[-1], chain, 2)
    assert result.changed, result.table()
    assert result.clean, result.table()
    assert not any(r.clean for r in result.before)
    assert parse_spec(to_yaml(result.spec), file=result.spec.source) == result.spec


# --------------------------------------------------------------------------- CSP


def test_corrected_equations_are_eq_3_made_correct() -> None:
    text = corrected_equations(load_spec(CORRECTED))
    lines = text.splitlines()
    assert lines[0] == "R = (l → (d → C ⊓ ¬d → R)) □ (s?s → C_s)"
    assert lines[1].startswith("C = ")
    assert "s!s → P" in lines[1]
    assert "(s?s → C_s)" in lines[1]
    assert lines[2:5] == ["P = (c!p → F)", "C_s = (c?p → F)", "F = (t → R)"]
    assert "C: consensus" in text
    assert "C_s: awaiting_path" in text


def test_corrected_equations_never_give_an_event_a_channels_name() -> None:
    result = repair(spec_of(SEQUENCE), max_robots=2)
    text = corrected_equations(result.spec)
    assert "sp: spot" in text
    assert "cl: claim" in text  # not s or c: those are the channels


def test_repair_errors_are_swarm_errors() -> None:
    assert issubclass(RepairError, SwarmError)
