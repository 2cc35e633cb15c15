"""Partial-order reduction: breadth-first search that expands one robot at a time where that is enough.

When every step of a system belongs to one robot (its own events, timers and
crashes, the messages delivered to it, what it suspects of its peers) and the
steps of different robots are *independent* -- neither disables the other and
in either order they reach the same state -- the interleavings of independent
steps need not all be explored.  In each state :func:`explore_reduced` expands
only the steps of one robot (an *ample set*, Peled; Clarke, Grumberg and Peled,
"Model Checking", ch. 10) when the textbook conditions hold, and every enabled
step otherwise:

* C0/C1: the set is all the enabled steps of one robot, and no step of another
  robot depends on them (the system guarantees this: see
  :class:`~swarmrt.asyncsem.AsyncSystem`'s pooled semantics);
* C2 (visibility): none of those steps is visible, i.e. changes what a safety
  verdict reads (a robot's FSM state or its being down, or a recorded consensus
  violation);
* C3 (no ignoring): the search is depth first, and none of those steps leads to
  a state on the search stack (the condition SPIN uses).  A cycle of the
  reduced graph is closed by a step to a state on the stack, so the state it
  leaves was expanded fully: no step is deferred for ever.

Under these conditions every sequence of visible changes of the full graph is
one of the reduced graph (stutter equivalence), so every reachable meta-state
and every reachable violation is still reached: the safety verdicts are the
same.  Deadlock and livelock are not preserved in this form and are not judged
on a reduced graph.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from swarmrt.checker import Graph

__all__ = ["Group", "ReducedSystem", "Reduction", "explore_reduced"]


@dataclass(frozen=True)
class Group:
    """The enabled steps of one actor in one state: ``(step, successor, visible)`` each."""

    actor: int  # a robot, or -1 for steps of no robot (these are never an ample set)
    steps: Sequence[tuple[Any, Hashable, bool]]


class ReducedSystem(Protocol):
    def initial_state(self) -> Any: ...
    def groups(self, state: Any) -> Iterable[Group]: ...


@dataclass
class Reduction:
    """How much the search saved."""

    reduced: int = 0  # states expanded with one robot's steps
    full: int = 0  # states expanded with every enabled step
    skipped: int = 0  # enabled steps not explored

    def to_json(self) -> dict[str, int]:
        return {"reduced_states": self.reduced, "fully_expanded_states": self.full, "steps_skipped": self.skipped}


def explore_reduced(system: ReducedSystem, *, max_states: int = 0) -> tuple[Graph, Reduction]:
    """Depth-first search of ``system`` with ample sets; the same graph shape as :func:`~swarmrt.checker.explore`.

    States are numbered in the order found; ``parent``/``via`` give a path to each
    (not a shortest one).  With ``max_states`` the search stops once it has found
    that many states, and ``frontier`` is 0: the graph is then not complete.
    """
    init = system.initial_state()
    ids: dict[Any, int] = {init: 0}
    order: list[Any] = [init]
    parent: list[int] = [-1]
    via: list[Any] = [None]
    succ: list[list[int]] = [[]]
    on_stack = bytearray(1)
    stats = Reduction()
    transitions = 0
    frontier = -1

    def expand(here: int) -> list[tuple[Any, Any]]:
        state = order[here]
        groups = []
        for g in system.groups(state):
            steps = [s for s in g.steps if s[1] != state]  # a step that changes nothing is no step
            if steps:
                groups.append(Group(g.actor, steps))
        chosen = _ample(groups, ids, on_stack)
        if chosen is None:
            stats.full += 1
            return [(step, nxt) for g in groups for step, nxt, _ in g.steps]
        stats.reduced += 1
        stats.skipped += sum(len(g.steps) for g in groups) - len(chosen.steps)
        return [(step, nxt) for step, nxt, _ in chosen.steps]

    on_stack[0] = 1
    stack: list[tuple[int, list[tuple[Any, Any]], int]] = [(0, expand(0), 0)]
    while stack:
        here, todo, at = stack[-1]
        if at == len(todo):
            stack.pop()
            on_stack[here] = 0
            continue
        stack[-1] = (here, todo, at + 1)
        step, nxt = todo[at]
        transitions += 1
        j = ids.get(nxt)
        if j is None:
            if max_states and len(order) >= max_states:
                frontier = 0
                break
            j = len(order)
            ids[nxt] = j
            order.append(nxt)
            parent.append(here)
            via.append(step)
            succ.append([])
            on_stack.append(1)
            stack.append((j, expand(j), 0))
        succ[here].append(j)
    graph = Graph(order, parent, via, succ, [False] * len(order), transitions, frontier)
    return graph, stats


def _ample(groups: list[Group], ids: dict[Any, int], on_stack: bytearray) -> Group | None:
    """The smallest robot group that meets C2 and C3, or None (expand everything)."""
    if len(groups) < 2:
        return None  # nothing to save
    for g in sorted((g for g in groups if g.actor >= 0), key=lambda g: len(g.steps)):
        if any(visible for _, _, visible in g.steps):
            continue  # C2
        if not any((j := ids.get(nxt)) is not None and on_stack[j] for _, nxt, _ in g.steps):  # C3
            return g
    return None
