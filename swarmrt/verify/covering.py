"""Covering search: exhaustive safety for systems whose message pools only ever help.

A *monotone* system splits each state into a rest (what the verdicts read, and
what every step depends on exactly) and its pools: a set of what only ever helps,
the messages on their way (and, for the robots' fault budgets, each fault a robot
may still perform), and has two properties:

* M1 (more messages, more runs): if two states have the same rest and the pools
  of ``s`` are subsets of those of ``t``, every step of ``s`` either is a step of
  ``t`` too, to a state with the same rest and pools that are again supersets of
  those it reaches from ``s``, or reaches a state that ``t`` already covers (a
  step that only adds messages ``t`` has);
* M2: the verdicts read only the rest.

Then ``t`` *covers* ``s``: by induction on the length of a run, every state a run
from ``s`` reaches is covered by a state some run from ``t`` reaches, with the same
rest.  So a search that never expands a covered state still reaches every rest,
every violation and every meta-state.  Two things follow, and
:func:`explore_covering` does both:

* **Closure.**  A step that changes nothing but adds messages (a timer that
  retransmits, a duplicate answered again) reaches a state that covers the one
  it leaves, and is reached from it.  So each state is replaced by its closure
  under every such step, before it is stored: the closure covers it and is
  reachable from it.
* **Covering.**  A state covered by one already stored is not stored: the one
  stored reaches everything it reaches.

The search is depth first and exhaustive; there is no partial-order reduction.
(An ample set made of one robot's steps is not enough here: a peer's send may
later enable a delivery to that robot that conflicts with the steps chosen,
which breaks the ample-set condition C1, and a violation behind it would be
missed.  ``tests/test_covering.py`` shows one.)  Each stored state is reached by
a run: its ``via`` is the step from its parent and the closure steps after it.
"""

from __future__ import annotations

import gc
from collections.abc import Hashable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol

from swarmrt.verify.checker import Graph, path_to
from swarmrt.verify.progress import EVERY, Progress

__all__ = ["Covering", "MonotoneSystem", "Pools", "covers", "explore_covering", "run_to"]

Pools = int
"""The messages in a state's pools, as a set of bits: bit n stands for the system's n-th message
(a link and what is on it).  An int keeps it small, and a subset test is two operations."""

MAX_CLOSURE = 10_000  # rounds of closure for one state; a system that needs more is not finite


class MonotoneSystem(Protocol):
    """What :func:`explore_covering` needs of a transition system that has M1 and M2 (see above)."""

    def initial_state(self) -> Any:
        """The state the search starts from."""
        ...

    def successors(self, state: Any) -> Iterable[tuple[Any, Any]]:
        """Each step enabled in ``state``, with the state it leads to."""
        ...

    def split(self, state: Any) -> tuple[Hashable, Pools]:
        """The state's rest and its pools; states are compared for covering by these."""
        ...

    def with_pools(self, state: Any, pools: Pools) -> Any:
        """``state`` with its pools replaced by ``pools`` (its rest unchanged): how a closure is built."""
        ...


@dataclass
class Covering:
    """How much the search saved."""

    closure_steps: int = 0  # steps that only added messages, taken into a state's closure
    covered: int = 0  # states found that a stored state covers (duplicates included)
    stored: int = 0  # states kept in the graph

    def to_json(self) -> dict[str, int]:
        """The three counts, named for a result's JSON."""
        return {"closure_steps": self.closure_steps, "covered_states": self.covered, "stored_states": self.stored}


def covers(big: Pools, small: Pools) -> bool:
    """Every message of ``small`` is in ``big``."""
    return small | big == big


Found = tuple[Any, Any, Hashable, Pools]  # a step, the state it reaches, and that state split


@contextmanager
def no_cyclic_gc() -> Iterator[None]:
    """Python's cyclic collector off for the block (and back on after, if it was on).

    A search holds millions of tuples that are never garbage, and each full collection
    walks them all: at 200,000 stored states of the k=3 partition search, 15% of the time.
    A cycle made meanwhile is collected once the collector is back on.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def explore_covering(
    system: MonotoneSystem, *, max_states: int = 0, progress: Progress | None = None
) -> tuple[Graph, Covering]:
    """Depth-first search of the closures of ``system``'s states, skipping covered ones.

    The same graph shape as :func:`~swarmrt.verify.checker.explore`: ``parent``/``via`` give
    a run to each state, where ``via[i]`` is ``(step, closure_steps)``; ``succ[i]``
    lists the stored states that reach or cover each successor.  With ``max_states``
    the search stops once it has stored that many, and ``frontier`` is 0.
    ``progress`` is called every :data:`~swarmrt.verify.progress.EVERY` transitions.
    """
    with no_cyclic_gc():
        return _explore(system, max_states, progress)


def _explore(system: MonotoneSystem, max_states: int, progress: Progress | None) -> tuple[Graph, Covering]:
    stats = Covering()
    index: dict[Hashable, list[tuple[Pools, int]]] = {}

    def covered(key: Hashable, pools: Pools) -> int | None:
        for big, j in index.get(key, ()):
            if pools | big == big:
                return j
        return None

    def close(state: Any, key: Hashable, pools: Pools) -> tuple[Any, Pools, tuple[Any, ...], list[Found]]:
        added: list[Any] = []
        for _ in range(MAX_CLOSURE):
            out: list[Found] = []
            grown: list[Any] = []
            union = pools
            for step, nxt in system.successors(state):
                if nxt == state:
                    continue
                k2, p2 = system.split(nxt)
                if p2 | pools == p2 and k2 == key:  # a step that only adds messages
                    grown.append(step)
                    union |= p2
                out.append((step, nxt, k2, p2))
            if not grown:
                return state, pools, tuple(added), out
            added.extend(grown)
            stats.closure_steps += len(grown)
            pools = union
            state = system.with_pools(state, pools)
        raise RuntimeError(f"the closure of a state did not end after {MAX_CLOSURE} rounds")

    first = system.initial_state()
    init, pools, added, out = close(first, *system.split(first))
    key = system.split(init)[0]
    order: list[Any] = [init]
    parent = [-1]
    via: list[Any] = [(None, added)]
    succ: list[list[int]] = [[]]
    index[key] = [(pools, 0)]
    transitions = 0
    frontier = -1
    stack: list[tuple[int, list[Found], int]] = [(0, out, 0)]
    while stack:
        here, todo, at = stack[-1]
        if at == len(todo):
            stack.pop()
            continue
        stack[-1] = (here, todo, at + 1)
        step, nxt, key, pools = todo[at]
        transitions += 1
        if progress is not None and not transitions & (EVERY - 1):
            progress(len(order), transitions)
        j = covered(key, pools)
        if j is None:
            nxt, pools, added, out = close(nxt, key, pools)
            j = covered(key, pools) if added else None
            if j is None:
                if max_states and len(order) >= max_states:
                    frontier = 0
                    break
                j = len(order)
                order.append(nxt)
                parent.append(here)
                via.append((step, added))
                succ.append([])
                # a stored state it covers need not be looked at again: it covers what that one covers
                index[key] = [(p, i) for p, i in index.get(key, ()) if p | pools != pools] + [(pools, j)]
                stack.append((j, out, 0))
            else:
                stats.covered += 1
        else:
            stats.covered += 1
        succ[here].append(j)
    stats.stored = len(order)
    return Graph(order, parent, via, succ, [False] * len(order), transitions, frontier), stats


def run_to(graph: Graph, i: int) -> tuple[list[Any], list[bool]]:
    """The run that reaches stored state ``i``: the root's closure, then each step and its closure.

    The second list marks the closure steps (a replay may find one of them a stutter,
    when an earlier step already sent what it adds).
    """
    steps: list[Any] = list(graph.via[0][1])
    closure = [True] * len(steps)
    for step, added in path_to(graph, i):
        steps += [step, *added]
        closure += [False] + [True] * len(added)
    return steps, closure
