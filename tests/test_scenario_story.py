"""What a scenario run tells as it goes (:mod:`swarmrt.sim.scenario_story`): times, the heal, the recovery."""

from __future__ import annotations

from swarmrt.sim.scenario import Timeline, parse_scenario
from swarmrt.sim.scenario_story import Story, at, swarm_times

START = 1_797_919_425_000_000_000  # the swarm's start, in HLC wall nanoseconds


def test_times_are_seconds_since_the_start_of_the_run() -> None:
    assert at(12.44) == "t=+12.4s"
    assert at(0.0) == "t=+0.0s"
    assert at(-0.3) == "t=-0.3s"  # an event stamped before the start


def test_verdict_texts_tell_hlc_values_as_swarm_times() -> None:
    assert swarm_times("robot 2 rejoined at (1797919437054335301, 0)", START) == "robot 2 rejoined at t=+12.1s"
    assert (
        swarm_times("meta-state (a, b) since hlc (1797919426000000000, 3)", START) == "meta-state (a, b) since t=+1.0s"
    )
    both = "(robots 0, 1, hlc (1797919426000000000, 0) .. (1797919428500000000, 7))"
    assert swarm_times(both, START) == "(robots 0, 1, t=+1.0s .. t=+3.5s)"
    assert swarm_times("round 3: robot 1 (hlc (1797919430000000000, 2))", START) == "round 3: robot 1 (t=+5.0s)"
    # pairs of small numbers are no HLC: a meta-state's counts, a round's pair are left as they are
    assert swarm_times("counts (1, 2) and (10, 0)", START) == "counts (1, 2) and (10, 0)"


def _played(doc: dict[str, object], ticks: list[float], progress: dict[float, str]) -> list[str]:
    """The lines a Story says over a run whose timeline is ``doc``, ticked at ``ticks``, with progress at times."""
    tl, story, said = Timeline(parse_scenario(doc), 3), Story(), []
    for t in ticks:
        said.append(story.tick(t, tl.last_fault_end, tl.settled()))
        if t in progress:
            said.append(story.progressed(t, 1, progress[t]))
        for a in tl.due(t):
            story.fired(a)
        said.append(story.tick(t, tl.last_fault_end, tl.settled()))
    return [line for line in said if line is not None]


def test_a_timed_fault_heals_and_the_first_progress_after_it_is_the_recovery() -> None:
    doc = {"steps": [{"id": "cut", "at": 2, "do": "partition", "groups": "0|1,2", "for": 8}]}
    ticks = [i / 2 for i in range(0, 41)]  # 0 .. 20 s
    lines = _played(doc, ticks, {1.0: "transported", 9.5: "transported", 13.0: "transported", 15.0: "transported"})
    assert lines == [
        "== t=+10.0s healed: the last fault ended; liveness counts from here",
        "== t=+13.0s recovered: robot 1 transported, 3.0 s after the heal",
    ]


def test_a_kill_heals_with_its_restart_and_a_later_fault_is_healed_again() -> None:
    doc = {
        "steps": [
            {"id": "k", "at": 1, "do": "kill", "robot": 2, "for": 3},
            {"id": "loss", "at": 10, "do": "loss", "p": 0.5, "for": 2},
        ]
    }
    lines = _played(doc, [float(t) for t in range(0, 20)], {5.0: "transported", 15.0: "transported"})
    assert lines == [
        "== t=+4.0s healed: the last fault ended; liveness counts from here",
        "== t=+5.0s recovered: robot 1 transported, 1.0 s after the heal",
        "== t=+12.0s healed: the last fault ended; liveness counts from here",
        "== t=+15.0s recovered: robot 1 transported, 3.0 s after the heal",
    ]


def test_a_fault_for_good_is_not_called_healed_until_a_heal_ends_it() -> None:
    doc = {"steps": [{"id": "kill1", "at": 1, "do": "kill", "robot": 1}]}
    assert _played(doc, [0.0, 1.0, 2.0], {}) == [
        "== t=+1.0s no fault left to end (robot 1 for good); liveness counts from here"
    ]
    doc = {
        "steps": [
            {"id": "lossy", "at": 1, "do": "loss", "p": 0.3},
            {"id": "h", "at": 5, "do": "heal", "fault": "lossy"},
        ]
    }
    assert _played(doc, [float(t) for t in range(0, 8)], {}) == [
        "== t=+1.0s no fault left to end (lossy for good); liveness counts from here",
        "== t=+5.0s healed: the last fault ended; liveness counts from here",
    ]


def test_nothing_is_told_before_a_fault_fires() -> None:
    doc = {"steps": [{"id": "late", "at": 30, "do": "loss", "p": 0.3, "for": 2}]}
    assert _played(doc, [float(t) for t in range(0, 10)], {3.0: "transported"}) == []


def test_a_heal_told_on_a_later_tick_says_when_the_fault_was_due_to_end() -> None:
    doc = {"steps": [{"id": "k", "at": 1, "do": "kill", "robot": 2, "for": 3}]}
    assert _played(doc, [0.0, 1.0, 4.3], {}) == [
        "== t=+4.3s healed: the last fault ended; liveness counts from t=+4.0s, when it was due"
    ]
