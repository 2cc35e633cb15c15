"""Folding each robot's invisible local cycles (``AsyncOptions.fold``): fewer states, the same verdicts, real runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from harness.strategies import specs
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from swarmrt.core.consensus import Kind, Msg, Send, Variant
from swarmrt.core.executor import Executor, Robot
from swarmrt.core.spec import Spec, load_spec, parse_spec
from swarmrt.verify.asynccheck import AsyncCounterexample, check_async
from swarmrt.verify.asyncsem import ONE_MASTER, AsyncOptions, AsyncSystem, GState, LocalCycles
from swarmrt.verify.checker import explore

ROOT = Path(__file__).resolve().parent.parent
FLAWED = load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml")
CORRECTED = load_spec(ROOT / "robots" / "specs" / "paper_corrected.yaml")


def _variant_of(spec: Spec, **changes: Any) -> Spec:
    doc = yaml.safe_load((ROOT / "robots" / "specs" / "paper_corrected.yaml").read_text())
    doc.update(changes)
    return parse_spec(yaml.safe_dump(doc), file="<variant>")


def test_the_paper_designs_fold_idle_and_detection_and_nothing_an_invariant_or_the_trigger_tells_apart() -> None:
    for spec in (CORRECTED, FLAWED):
        cycles = LocalCycles(spec, Executor(spec, 2))
        idle, detection = spec.states.index("idle"), spec.states.index("detection")
        assert cycles.members == {idle: (idle, detection), detection: (idle, detection)}  # the initial state leads
        assert {t.label for t in cycles.quiet} == {"locate", "reject"}
        assert [t.label for t in cycles.paths[(idle, detection)]] == ["locate"]
        assert [t.label for t in cycles.paths[(detection, idle)]] == ["reject"]
    # an invariant that counts robots in detection tells the two apart: nothing folds
    counted = _variant_of(
        CORRECTED, invariants=[{"name": "one-looks", "at_most": 1, "of": ["detection"]}, *CORRECTED_INVARIANTS]
    )
    assert LocalCycles(counted, Executor(counted, 2)).members == {}
    # one that counts both does not
    both = _variant_of(CORRECTED, invariants=[{"name": "busy", "at_most": 2, "of": ["idle", "detection"]}])
    assert set(LocalCycles(both, Executor(both, 2)).members) == {0, 1}
    # the trigger is no quiet event: a cycle through it is not folded
    assert all(t.label != "detect" for t in LocalCycles(CORRECTED, Executor(CORRECTED, 2)).quiet)


CORRECTED_INVARIANTS = [{"name": "one-path-finder", "at_most": 1, "of": ["path_finding"]}]


def test_a_robot_folds_unless_its_core_waits_in_a_round_and_landing_would_follow_it() -> None:
    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True))
    cycles = system.cycles
    assert cycles is not None
    idle, detection = CORRECTED.states.index("idle"), CORRECTED.states.index("detection")
    robot = system.ex.start(0)
    assert cycles.fold(robot._replace(state=detection)) == robot
    assert robot.core is not None
    waiting, _ = robot.core.receive(_sync_from(1))
    assert waiting.phase.name == "WAITING"
    held = Robot(detection, waiting)
    assert not cycles.folded(held)
    assert cycles.fold(held) == held  # reject would take it to awaiting_path
    assert AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, fold=False)).cycles is None
    assert AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1)).cycles is None  # explicit links: liveness is judged
    assert idle == cycles.members[detection][0]


def _sync_from(src: int) -> Msg:
    """A SYNC of round 0 from ``src``, as its core sends it when it stands."""
    core = Executor(CORRECTED, 2).start(src).core
    assert core is not None
    _, out = core.trigger()
    return next(e.msg for e in out if isinstance(e, Send) and e.msg.kind is Kind.SYNC)._replace(dst=1 - src)


def _reachable(spec: Spec, k: int, fold: bool, **faults: Any) -> tuple[AsyncSystem, list[GState]]:
    system = AsyncSystem(spec, k, AsyncOptions(rounds=1, pool=True, reduce=False, fold=fold, **faults))
    graph = explore(system)
    assert graph.frontier < 0
    return system, graph.order


@pytest.mark.parametrize(
    ("spec", "k", "faults"),
    [
        (CORRECTED, 2, {}),
        (CORRECTED, 2, {"partition": 1}),
        (CORRECTED, 2, {"variant": Variant.ACK_TWICE}),
        (FLAWED, 3, {}),
        (FLAWED, 2, {"crash": 1}),
    ],
    ids=["corrected", "corrected-partition", "ack-twice", "flawed-k3", "flawed-crash"],
)
def test_the_folded_graph_is_the_fold_of_the_full_graph(spec: Spec, k: int, faults: dict[str, Any]) -> None:
    """Every state the robots reach, folded, is a state of the folded search, and nothing else is."""
    folded, mine = _reachable(spec, k, True, **faults)
    _, every = _reachable(spec, k, False, **faults)
    assert {folded.folded(g) for g in every} == set(mine)
    assert len(mine) < len(every)


def _moves_hold_together(cx: AsyncCounterexample, spec: Spec) -> int:
    """Each robot's FSM transitions in a timeline chain up, and each row shows where the robots are.

    Returns the number of quiet events the timeline put back.
    """
    names = spec.states
    at = [names[r.state] if isinstance(r, Robot) else None for r in cx.initial.robots]
    quiet = 0
    for step, g in cx.steps:
        for i, m in step.moved:
            assert at[i] is None or m.src == at[i], (step, at)
            at[i] = m.dst
        if step.kind == "restart":
            at[step.robot] = names[g.robots[step.robot].state]  # type: ignore[union-attr]
        quiet += step.kind == "event" and step.start < 0 and step.detail.label in ("locate", "reject")  # type: ignore[union-attr]
        for i, r in enumerate(g.robots):
            if isinstance(r, Robot):
                assert at[i] == names[r.state], (step, at, g)
            else:
                at[i] = None
    return quiet


def test_a_folded_counterexample_is_a_run_of_the_robots_with_their_quiet_events_put_back() -> None:
    folded = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=Variant.ACK_TWICE))
    plain = check_async(
        CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=Variant.ACK_TWICE, fold=False)
    )
    assert folded.verdicts() == plain.verdicts()
    assert folded.states < plain.states
    assert "local cycles folded" in folded.extra["network"]
    assert "folded" not in plain.extra["network"]
    cx = folded.violations[ONE_MASTER]
    assert isinstance(cx, AsyncCounterexample)
    assert _moves_hold_together(cx, CORRECTED) >= 2  # each robot's locate, before it can detect
    stands = [s for s, _ in cx.steps if s.kind == "event" and s.detail.label == "detect"]  # type: ignore[union-attr]
    assert stands
    assert all(s.start == CORRECTED.states.index("detection") for s in stands)
    assert ONE_MASTER in cx.final().bad


def test_the_folded_search_keeps_every_verdict_of_the_broken_protocols() -> None:
    for variant in (Variant.ACK_TWICE, Variant.IGNORE_ACCEPTED, Variant.MINORITY):
        on = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant))
        off = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant, fold=False))
        assert on.verdicts() == off.verdicts(), variant
        for name, cx in on.violations.items():
            if cx is not None:
                assert isinstance(cx, AsyncCounterexample)
                _moves_hold_together(cx, CORRECTED)
                assert name in cx.final().bad or name in AsyncSystem(CORRECTED, 2).violated(cx.final())


SETTINGS = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)


@SETTINGS
@given(specs(max_states=4, max_channels=1, max_transitions=7), st.integers(2, 3))
def test_folding_random_designs_keeps_every_meta_state_up_to_the_fold_and_every_verdict(spec: Spec, k: int) -> None:
    assume(AsyncSystem(spec, k, AsyncOptions(pool=True)).cycles is not None)  # a design with a cycle to fold
    folded, mine = _reachable(spec, k, True)
    _, every = _reachable(spec, k, False)
    assert {folded.folded(g) for g in every} == set(mine)
    on = check_async(spec, robots=k, options=AsyncOptions(rounds=1, pool=True))
    off = check_async(spec, robots=k, options=AsyncOptions(rounds=1, pool=True, fold=False))
    assert on.verdicts() == off.verdicts()
    for cx in on.violations.values():
        if cx is not None:
            assert isinstance(cx, AsyncCounterexample)
            _moves_hold_together(cx, spec)


@pytest.mark.parametrize("detector", ["perfect", "late"])
def test_every_step_of_a_folded_state_is_a_step_from_a_state_of_its_class(detector: str) -> None:
    """The steps the fold gives a robot are exactly those of the states of its class (after folding).

    With the perfect detector a crash and a restart are steps that every robot sees: from
    wherever on its class a robot sees one, the folded state after it is the same.
    """
    faults: dict[str, Any] = {"rounds": 1, "pool": True, "partition": 1, "crash": 1, "detector": detector}
    system = AsyncSystem(CORRECTED, 3, AsyncOptions(**faults))
    plain = AsyncSystem(CORRECTED, 3, AsyncOptions(**faults, fold=False))
    cycles = system.cycles
    assert cycles is not None
    from swarmrt.verify.covering import explore_covering

    graph, _ = explore_covering(system, max_states=1500)
    checked, kinds = 0, set()
    for g in graph.order[1::3]:
        for i, slot in enumerate(g.robots):
            if not (isinstance(slot, Robot) and cycles.folded(slot)):
                continue
            steps = [(s, n) for s, n in system._local_steps(g, i) if n is not None and n != g]
            kinds |= {s.kind for s, _ in steps}
            mine = {system.folded(n) for _, n in steps}
            seen = {(s._replace(moved=()), system.folded(n)) for s, n in system._seen_faults(g) if n is not None}
            kinds |= {s.kind for s, _ in seen}
            theirs: set[GState] = set()
            for state in cycles.members[slot.state]:
                h = g._replace(robots=(*g.robots[:i], slot._replace(state=state), *g.robots[i + 1 :]))
                theirs |= {system.folded(n) for _, n in plain._local_steps(h, i) if n is not None}
                mapped = {(s._replace(moved=()), system.folded(n)) for s, n in plain._seen_faults(h) if n is not None}
                assert mapped == seen, (g, i, state)  # a crash or restart seen from anywhere on the class
            assert mine == theirs - {g}, (g, i)
            checked += 1
    local = {"suspect", "trust"} if detector == "late" else set()
    assert checked > 300, kinds
    assert {"event", "dup", "crash", *local} <= kinds, kinds
    assert detector == "late" or not {"suspect", "trust"} & kinds
