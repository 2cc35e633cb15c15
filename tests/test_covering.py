"""The covering search on small monotone systems whose every state is known."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

import pytest

from swarmrt.verify import covering
from swarmrt.verify.checker import explore
from swarmrt.verify.covering import explore_covering


class S(NamedTuple):
    a: str  # robot 0
    b: str  # robot 1
    pool: frozenset[str]  # messages from robot 1 to robot 0, each may arrive any number of times


class Race:
    """Robot 0 may give up (``a`` -> ``b``) or get robot 1's message ``m`` first (``a`` -> ``c``), and only
    from ``c`` it goes wrong.  Robot 1 sends ``m`` when it likes, and retransmits it on a timer."""

    def initial_state(self) -> S:
        return S("a", "idle", frozenset())

    def successors(self, s: S) -> Iterator[tuple[str, S]]:
        if s.a == "a":
            yield "0 gives up", s._replace(a="b")
            if "m" in s.pool:
                yield "0 gets m", s._replace(a="c")
        if s.a == "c":
            yield "0 goes wrong", s._replace(a="bad")
        if s.b == "idle":
            yield "1 sends m", s._replace(b="sent", pool=s.pool | {"m"})
        if s.b == "sent":
            yield "1 resends m", s._replace(pool=s.pool | {"m"})
            yield "1 says hello", s._replace(pool=s.pool | {"hello"})

    def is_progress(self, step: str) -> bool:
        return False

    def __init__(self) -> None:
        self.names: list[str] = []  # message n is pool bit n

    def split(self, s: S) -> tuple[tuple[str, str], int]:
        self.names += sorted(m for m in s.pool if m not in self.names)
        return (s.a, s.b), sum(1 << self.names.index(m) for m in s.pool)

    def with_pools(self, s: S, pools: int) -> S:
        return s._replace(pool=frozenset(m for n, m in enumerate(self.names) if pools >> n & 1))


def _one_robot_at_a_time(system: Race) -> set[S]:
    """An ample set of one robot's steps (smallest first, none visible but ``goes wrong``), as a
    partial-order reduction would take it: it ignores that robot 1's send enables a step of robot 0."""
    seen, todo = {system.initial_state()}, [system.initial_state()]
    while todo:
        s = todo.pop()
        steps = list(system.successors(s))
        mine = [(n, t) for n, t in steps if n.startswith("0") and "wrong" not in n]
        theirs = [(n, t) for n, t in steps if n.startswith("1")]
        chosen = mine if mine and theirs else steps
        for _, t in chosen:
            if t not in seen:
                seen.add(t)
                todo.append(t)
    return seen


def test_expanding_one_robot_at_a_time_misses_a_state_the_covering_search_reaches() -> None:
    system = Race()
    full = {s.a for s in explore(system).order}
    assert "bad" in full
    assert "bad" not in {s.a for s in _one_robot_at_a_time(system)}  # why swarmrt has no such reduction
    graph, _ = explore_covering(system)
    assert {s.a for s in graph.order} == full


def test_closures_take_the_steps_that_only_add_messages_and_covered_states_are_not_stored() -> None:
    system = Race()
    graph, stats = explore_covering(system)
    full = explore(system)
    assert len(graph.order) < len(full.order)
    for s in graph.order:  # every stored state is closed: robot 1, once it sent, has said hello too
        assert s.b != "sent" or s.pool == {"m", "hello"}
    assert stats.closure_steps > 0
    assert stats.covered > 0
    assert stats.stored == len(graph.order)
    # each state's run: its step from its parent, then the closure steps, all real steps
    for i, s in enumerate(graph.order):
        run, state = [], system.initial_state()
        j = i
        while j > 0:
            run.append(graph.via[j])
            j = graph.parent[j]
        for step, added in [graph.via[0], *reversed(run)]:
            for name in ([] if step is None else [step]) + list(added):
                state = dict(system.successors(state))[name]
        assert state == s


def test_every_covered_meta_state_has_the_rest_of_a_stored_one() -> None:
    system = Race()
    stored = {system.split(s)[0] for s in explore_covering(system)[0].order}
    assert stored == {system.split(s)[0] for s in explore(system).order}


class Chatter(Race):
    """Robot 1 numbers its greetings: a closure that never ends."""

    def successors(self, s: S) -> Iterator[tuple[str, Any]]:
        yield "1 says hello again", s._replace(pool=s.pool | {f"hello {len(s.pool)}"})


def test_a_closure_that_never_ends_is_an_error_that_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(covering, "MAX_CLOSURE", 50)
    with pytest.raises(RuntimeError, match="closure of a state did not end after 50 rounds"):
        explore_covering(Chatter())


def test_a_state_budget_stops_the_search_and_says_it_is_incomplete() -> None:
    graph, stats = explore_covering(Race(), max_states=2)
    assert len(graph.order) == 2
    assert graph.frontier == 0
    assert stats.stored == 2
    assert explore_covering(Race())[0].frontier == -1


def test_the_search_runs_without_the_cyclic_collector_and_leaves_it_as_it_found_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import gc

    monkeypatch.setattr(covering, "MAX_CLOSURE", 50)

    seen: list[bool] = []

    class Watched(Race):
        def successors(self, s: S) -> Iterator[tuple[str, Any]]:
            seen.append(gc.isenabled())
            yield from super().successors(s)

    was = gc.isenabled()
    try:
        for before in (True, False):
            (gc.enable if before else gc.disable)()
            seen.clear()
            explore_covering(Watched())
            assert seen
            assert not any(seen)
            assert gc.isenabled() is before
        gc.enable()
        with pytest.raises(RuntimeError):  # back on after an error too
            explore_covering(Chatter())
        assert gc.isenabled()
    finally:
        (gc.enable if was else gc.disable)()
