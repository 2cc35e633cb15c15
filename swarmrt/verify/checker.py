"""Explicit-state search of the k-robot meta-state graph, and its verdicts.

The search is breadth-first, so every counterexample is a shortest one.  It runs
on either transition system of :mod:`swarmrt.verify.semantics`: the concrete one
(``symmetry=False``) or the counter abstraction (``symmetry=True``, the default).
Robots are homogeneous, so a meta-state and any permutation of it satisfy the
same invariants, have the same enabled labels and reach the same progress; the
verdicts on the quotient are therefore the verdicts of the full system, and the
quotient's counterexamples are turned back into concrete robot timelines.

Verdicts:

* **deadlock**: a reachable meta-state with no enabled step;
* **violation** of an invariant: a reachable meta-state where it fails;
* **livelock**: a reachable meta-state that is not a deadlock and from which no
  step labelled with a progress event is reachable any more.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from swarmrt.core.spec import Invariant, Spec
from swarmrt.verify.progress import EVERY, Progress
from swarmrt.verify.semantics import ConcreteSystem, CountingSystem, Meta, Step

__all__ = [
    "CheckResult",
    "Counterexample",
    "Graph",
    "System",
    "Witness",
    "cannot_progress",
    "check",
    "explore",
    "lasso",
    "path_to",
    "violates",
]


@dataclass(frozen=True)
class Counterexample:
    """A concrete run from the initial meta-state to the offending one."""

    verdict: str  # "deadlock", "violation" or "livelock"
    name: str  # invariant name, or the verdict again
    initial: Meta  # local state index per robot
    steps: tuple[tuple[Step, Meta], ...]  # each step with the meta-state it reaches
    states: tuple[str, ...]  # local state names, for rendering
    loop: tuple[tuple[Step, Meta], ...] = ()  # livelock: a run that keeps going without progress
    note: str = ""  # a sentence on why the final meta-state is the verdict's
    robots: int = 0  # the first ``robots`` entries of a meta-state are robots; a last one may be the queue head

    def final(self) -> Meta:
        """The offending meta-state (where the steps end, before any livelock loop)."""
        return self.steps[-1][1] if self.steps else self.initial

    def named(self, meta: Meta) -> tuple[str, ...]:
        """The robots' local state names in ``meta`` (without the queue head)."""
        return tuple(self.states[s] for s in meta[: self.robots])

    def to_json(self) -> dict[str, Any]:
        """The run for ``swarmrt check --json``: each step's moves and the meta-state it reaches, by name."""

        def rows(steps: Sequence[tuple[Step, Meta]]) -> list[dict[str, Any]]:
            return [
                {
                    "moves": [
                        {
                            "robot": m.robot,
                            "action": m.transition.action.value,
                            "label": m.transition.label,
                            "from": m.transition.src,
                            "to": m.transition.dst,
                        }
                        for m in step.moves
                    ],
                    "meta_state": list(self.named(meta)),
                }
                for step, meta in steps
            ]

        out: dict[str, Any] = {"initial": list(self.named(self.initial)), "steps": rows(self.steps)}
        if self.loop:
            out["loop"] = rows(self.loop)
        if self.note:
            out["note"] = self.note
        return out


class Witness(Protocol):
    """A counterexample of either semantics."""

    @property
    def verdict(self) -> str:
        """``deadlock``, ``violation`` or ``livelock``."""
        ...

    @property
    def name(self) -> str:
        """The invariant's name, or the verdict again."""
        ...

    @property
    def note(self) -> str:
        """A sentence on why the final state is the verdict's."""
        ...

    def to_json(self) -> dict[str, Any]:
        """The run, for ``swarmrt check --json``."""
        ...


@dataclass
class CheckResult:
    """The verdicts of one search, its size, and a counterexample for each verdict that fails."""

    spec: Spec  # the design searched
    robots: int  # the swarm size searched
    symmetry: bool  # searched up to a permutation (or renaming) of robots
    states: int  # meta-states stored (with symmetry: one per class)
    transitions: int  # steps followed
    deadlock: Witness | None  # None: no deadlock
    violations: dict[str, Witness | None]  # invariant name -> a counterexample, or None if it holds
    livelock: Witness | None  # None: no livelock
    seconds: float  # the search's wall time
    semantics: str = "csp"  # "csp" (robots synchronise on channels) or "async" (messages through lossy links)
    extra: dict[str, Any] = field(default_factory=dict)  # more keys for to_json (e.g. the cutoff)

    @property
    def clean(self) -> bool:
        """No deadlock, no livelock, and every invariant holds."""
        return self.deadlock is None and self.livelock is None and not any(self.violations.values())

    def verdicts(self) -> dict[str, bool]:
        """Verdict name -> True when it fails; identical with symmetry on and off."""
        out = {"deadlock": self.deadlock is not None, "livelock": self.livelock is not None}
        out.update({f"violation:{k}": v is not None for k, v in self.violations.items()})
        return out

    def to_json(self) -> dict[str, Any]:
        """The result for ``swarmrt check --json``: verdicts, sizes and counterexamples, plus ``extra``."""
        return {
            "spec": self.spec.name,
            "robots": self.robots,
            "semantics": self.semantics,
            "symmetry": self.symmetry,
            "states": self.states,
            "transitions": self.transitions,
            "deadlock": self.deadlock is not None,
            "violations": {k: v is not None for k, v in self.violations.items()},
            "livelock": self.livelock is not None,
            "clean": self.clean,
            "seconds": round(self.seconds, 6),
            "counterexamples": {
                **({"deadlock": self.deadlock.to_json()} if self.deadlock else {}),
                **({"livelock": self.livelock.to_json()} if self.livelock else {}),
                **{f"violation:{k}": v.to_json() for k, v in self.violations.items() if v},
            },
            **self.extra,
        }


def violates(inv: Invariant, counts: Meta, index: dict[str, int]) -> bool:
    """Does the meta-state with ``counts`` robots per local state (``index``: state -> position) break ``inv``?"""
    return sum(counts[index[s]] for s in inv.of) > inv.at_most


@dataclass
class Graph:
    """The reachable meta-state graph in breadth-first order (state 0 is initial)."""

    order: list[Any]
    parent: list[int]  # the index of the state order[i] was first reached from (-1 for the initial one)
    via: list[Any]  # the step from parent[i] to order[i]
    succ: list[list[int]]  # the indices of order[i]'s successors, one per step
    can_progress: list[bool]  # some step out of order[i] is a progress step
    transitions: int  # steps followed in all
    frontier: int = -1  # with a state budget: states from this index on were never expanded (-1: complete)


class System(Protocol):
    """What :func:`explore` needs of a transition system."""

    def initial_state(self) -> Any:
        """The meta-state the search starts from."""
        ...

    def successors(self, meta: Any) -> Iterable[tuple[Any, Any]]:
        """Each step enabled in ``meta``, with the meta-state it leads to."""
        ...

    def is_progress(self, step: Any) -> bool:
        """Does ``step`` carry a progress label (so a run taking it is not a livelock)?"""
        ...


def explore(system: System, *, max_states: int = 0, progress: Progress | None = None) -> Graph:
    """Breadth-first search of every meta-state reachable in ``system``.

    With ``max_states`` the search stops expanding once it has found that many
    states; the states found but not expanded are the frontier.  ``progress`` is
    called every :data:`~swarmrt.verify.progress.EVERY` transitions (states, transitions).
    """
    is_progress = system.is_progress
    init = system.initial_state()
    ids: dict[Meta, int] = {init: 0}
    order: list[Any] = [init]
    parent: list[int] = [-1]
    via: list[Any] = [None]
    succ: list[list[int]] = []
    can_progress: list[bool] = []
    transitions = 0
    queue = 0
    frontier = -1
    while queue < len(order):
        if max_states and len(order) >= max_states:
            frontier = queue
            for _ in range(queue, len(order)):
                succ.append([])
                can_progress.append(False)
            break
        meta = order[queue]
        queue += 1
        mine: list[int] = []
        prog = False
        for step, nxt in system.successors(meta):
            transitions += 1
            if progress is not None and not transitions & (EVERY - 1):
                progress(len(order), transitions)
            if not prog and is_progress(step):
                prog = True
            j = ids.get(nxt)
            if j is None:
                j = len(order)
                ids[nxt] = j
                order.append(nxt)
                parent.append(queue - 1)
                via.append(step)
            mine.append(j)
        succ.append(mine)
        can_progress.append(prog)
    return Graph(order, parent, via, succ, can_progress, transitions, frontier)


def check(
    spec: Spec, *, robots: int | None = None, symmetry: bool = True, progress: Progress | None = None
) -> CheckResult:
    """Explore every reachable meta-state of ``robots`` copies of ``spec``."""
    k = spec.robots if robots is None else robots
    start = time.perf_counter()
    system: ConcreteSystem | CountingSystem = CountingSystem(spec, k) if symmetry else ConcreteSystem(spec, k)
    graph = explore(system, progress=progress)
    order, succ = graph.order, graph.succ
    transitions = graph.transitions
    can_progress = graph.can_progress

    index = system.index
    deadlock_id = next((i for i, s in enumerate(succ) if not s), None)
    violation_ids: dict[str, int | None] = {}
    for inv in spec.invariants:
        violation_ids[inv.name] = next((i for i, m in enumerate(order) if violates(inv, system.counts(m), index)), None)
    stuck = cannot_progress(succ, can_progress)
    livelock_id = next((i for i in range(len(order)) if stuck[i] and succ[i]), None)

    def make(verdict: str, name: str, i: int, loop: list[Any] | None = None, note: str = "") -> Counterexample:
        path = path_to(graph, i)
        whole = path + (loop or [])
        if isinstance(system, CountingSystem):
            run = system.concretise(whole)
        else:
            run = _replay_concrete(system, order[0], whole)
        if loop:
            looped_from = run[len(path) - 1][1] if path else _concrete_initial(system)
            if run[-1][1] != looped_from:
                note += " (it returns to the same meta-state up to a renaming of robots)"
        return Counterexample(
            verdict=verdict,
            name=name,
            initial=_concrete_initial(system),
            steps=tuple(run[: len(path)]),
            loop=tuple(run[len(path) :]),
            states=spec.states,
            note=note,
            robots=k,
        )

    deadlock = None
    if deadlock_id is not None:
        deadlock = make("deadlock", "deadlock", deadlock_id, note="no robot can take any transition")
    violations: dict[str, Witness | None] = {}
    for inv in spec.invariants:
        i = violation_ids[inv.name]
        if i is None:
            violations[inv.name] = None
            continue
        n = sum(system.counts(order[i])[index[s]] for s in inv.of)
        note = f"{n} robots in {{{', '.join(inv.of)}}} where at most {inv.at_most} may be"
        violations[inv.name] = make("violation", inv.name, i, note=note)
    livelock = None
    if livelock_id is not None:
        loop = lasso(livelock_id, graph, stuck, system)
        labels = ", ".join(spec.progress) or "(none declared)"
        note = f"from this meta-state no progress event ({labels}) is reachable any more"
        if loop:
            note += "; the swarm can still keep moving, e.g. by the loop shown"
        livelock = make("livelock", "livelock", livelock_id, loop, note)

    return CheckResult(
        spec=spec,
        robots=k,
        symmetry=symmetry,
        states=len(order),
        transitions=transitions,
        deadlock=deadlock,
        violations=violations,
        livelock=livelock,
        seconds=time.perf_counter() - start,
    )


def path_to(graph: Graph, i: int) -> list[Any]:
    """The steps of the shortest path from the initial state to state ``i``."""
    out: list[Any] = []
    while graph.parent[i] >= 0:
        out.append(graph.via[i])
        i = graph.parent[i]
    return out[::-1]


def _concrete_initial(system: ConcreteSystem | CountingSystem) -> Meta:
    return (system.initial,) * system.robots + ((0,) if system.queued else ())


def _replay_concrete(system: ConcreteSystem, init: Meta, steps: Sequence[Step]) -> list[tuple[Step, Meta]]:
    meta = init
    out: list[tuple[Step, Meta]] = []
    for step in steps:
        meta = next(nxt for s, nxt in system.successors(meta) if s == step)
        out.append((step, meta))
    return out


def cannot_progress(succ: list[list[int]], can_progress: list[bool]) -> list[bool]:
    """True for each state from which no progress step is reachable."""
    n = len(succ)
    preds: list[list[int]] = [[] for _ in range(n)]
    for i, out in enumerate(succ):
        for j in out:
            preds[j].append(i)
    good = list(can_progress)
    stack = [i for i in range(n) if good[i]]
    while stack:
        j = stack.pop()
        for i in preds[j]:
            if not good[i]:
                good[i] = True
                stack.append(i)
    return [not g for g in good]


def lasso(start: int, graph: Graph, stuck: list[bool], system: System) -> list[Any]:
    """Steps from ``start`` that reach a cycle of stuck states and go round it once.

    Steps are found by re-running the successor function, so the loop is made of
    real steps; returns [] when every run from ``start`` ends in a deadlock.
    """
    # Breadth-first from start over stuck, non-deadlocked states; stop at the first
    # edge back to an already visited state that can reach it again (a cycle).
    succ, order = graph.succ, graph.order
    parent: dict[int, tuple[int, int]] = {start: (-1, -1)}
    frontier = deque([start])
    target_edge: tuple[int, int] | None = None
    while frontier and target_edge is None:
        u = frontier.popleft()
        for v in succ[u]:
            if not stuck[v] or not succ[v]:
                continue
            if v not in parent:
                parent[v] = (u, 0)
                frontier.append(v)
            elif _reaches(v, u, succ, stuck):
                target_edge = (u, v)
                break
    if target_edge is None:
        return []
    u, v = target_edge
    # path start -> v, then v -> u (inside the cycle), then the edge u -> v.
    head = _bfs_path(start, v, succ, stuck)
    cycle = [*_bfs_path(v, u, succ, stuck), (u, v)]
    return [_step_between(a, b, order, system) for a, b in head + cycle]


def _reaches(a: int, b: int, succ: list[list[int]], stuck: list[bool]) -> bool:
    seen = {a}
    stack = [a]
    while stack:
        x = stack.pop()
        if x == b:
            return True
        for y in succ[x]:
            if stuck[y] and y not in seen:
                seen.add(y)
                stack.append(y)
    return False


def _bfs_path(a: int, b: int, succ: list[list[int]], stuck: list[bool]) -> list[tuple[int, int]]:
    if a == b:
        return []
    prev: dict[int, int] = {a: -1}
    frontier = deque([a])
    while frontier:
        x = frontier.popleft()
        for y in succ[x]:
            if stuck[y] and y not in prev:
                prev[y] = x
                if y == b:
                    edges: list[tuple[int, int]] = []
                    while prev[y] != -1:
                        edges.append((prev[y], y))
                        y = prev[y]
                    return edges[::-1]
                frontier.append(y)
    raise AssertionError("no path inside the stuck region")


def _step_between(a: int, b: int, order: list[Any], system: System) -> Any:
    target = order[b]
    for step, nxt in system.successors(order[a]):
        if nxt == target:
            return step
    raise AssertionError("edge without a step")
