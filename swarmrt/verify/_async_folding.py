"""Folding: each robot's invisible local cycles taken as one state of the pooled search.

:class:`LocalCycles` finds the cycles and folds a robot onto its class's
representative; :func:`_unfold` puts a run of representatives back into the robots'
own states, with the quiet events the search left out.
"""

from __future__ import annotations

from collections.abc import Mapping

from swarmrt.core.consensus import Phase
from swarmrt.core.executor import Executor, Moved, Robot
from swarmrt.core.spec import Action, Spec, Transition
from swarmrt.verify._async_state import AsyncStep, GState, _put

__all__ = ["LocalCycles"]


class LocalCycles:
    """Each robot's invisible local cycles: the FSM states a robot goes round alone, unseen.

    A *quiet* event is an internal event other than the consensus trigger: firing it
    moves the robot's FSM and nothing else -- no message, no core input.  The FSM
    states that quiet events join into a cycle (a strongly connected set: the paper's
    ``idle --locate--> detection --reject--> idle``) form a *class* when no invariant
    tells them apart (each invariant counts all of them or none) and the class holds
    no candidate state (landing there stands the robot again).  A robot whose FSM is
    in a class can then go from any of its states to any other at any time, alone,
    whatever the other robots and the network do, and changes nothing else on the way:
    unless its core waits in a round and the class holds a join state, where landing
    would follow the round (:meth:`Executor._settle`).  Such a robot is *folded*.

    So two global states that differ only in where folded robots are on their classes
    reach each other by steps that change no verdict: they reach the same verdicts.
    With ``fold`` the pooled search keeps one of them, every folded robot at its
    class's representative (the spec's initial state if the class holds it), and gives
    that robot the steps of every state of its class (:attr:`AsyncStep.start` names the
    state each step leaves from).  Every run of the robots is then matched by a run of
    representatives (a quiet step inside a class is no step; any other step of a robot
    at state y of a class is the representative's step from y), and each run of
    representatives is a run of the robots with the quiet steps put back
    (:meth:`AsyncSystem.replay` does).  The folded system is monotone as the robots
    are (each step of each state is), so the covering search applies to it.  Liveness
    is not judged with pools, so that going round a class for ever is no concern.

    The classes are those of ``spec``, with the states numbered as the executor ``ex``
    numbers them.
    """

    def __init__(self, spec: Spec, ex: Executor) -> None:
        cons = spec.consensus
        idx = ex.idx
        quiet = [t for t in spec.transitions if t.action is Action.EVENT and not (cons and t.label == cons.trigger)]
        nxt: dict[int, list[Transition]] = {}
        for t in quiet:
            nxt.setdefault(idx[t.src], []).append(t)

        def paths_from(a: int) -> dict[int, tuple[Transition, ...]]:
            out: dict[int, tuple[Transition, ...]] = {a: ()}
            todo = [a]
            while todo:  # breadth first: the shortest quiet path to each state
                here, todo = todo, []
                for s in here:
                    for t in nxt.get(s, ()):
                        if idx[t.dst] not in out:
                            out[idx[t.dst]] = (*out[s], t)
                            todo.append(idx[t.dst])
            return out

        reach = {a: paths_from(a) for a in range(len(spec.states))}
        self.members: dict[int, tuple[int, ...]] = {}  # state -> its class, the representative first
        self.paths: dict[tuple[int, int], tuple[Transition, ...]] = {}  # (a, b) in one class -> quiet events a to b
        self.waits: dict[int, bool] = {}  # state -> whether its class holds a join state
        invariants = [frozenset(idx[s] for s in inv.of) for inv in spec.invariants]
        candidate = idx[cons.state] if cons else -1
        joins = frozenset(idx[s] for s in cons.join_states(spec)) if cons else frozenset()
        inside: set[Transition] = set()  # the quiet events inside a class
        for a in range(len(spec.states)):
            if a in self.members:
                continue
            cls = sorted(b for b in reach[a] if a in reach[b])
            if len(cls) < 2 or candidate in cls or any(0 < len(inv & set(cls)) < len(cls) for inv in invariants):
                continue
            initial = idx[spec.initial]
            rep = initial if initial in cls else cls[0]
            ordered = (rep, *(b for b in cls if b != rep))
            for b in cls:
                self.members[b] = ordered
                self.waits[b] = bool(joins & set(cls))
                for c in cls:
                    self.paths[(b, c)] = reach[b][c]
            inside.update(t for t in quiet if idx[t.src] in cls and idx[t.dst] in cls)
        self.quiet = frozenset(inside)

    def describe(self, spec: Spec) -> list[str]:
        """Each class, as its states and the quiet events that join them."""
        out = []
        for cls in dict.fromkeys(self.members.values()):
            events = sorted({t.label for t in self.quiet if spec.states.index(t.src) in cls})
            out.append(f"{{{', '.join(spec.states[s] for s in cls)}}} ({', '.join(events)})")
        return out

    def folded(self, slot: Robot) -> bool:
        """The robot is on a class, and may go round it unseen now."""
        if slot.state not in self.members:
            return False
        return not (self.waits[slot.state] and slot.core is not None and slot.core.phase is Phase.WAITING)

    def fold(self, slot: Robot) -> Robot:
        """The robot at its class's representative, if it is folded."""
        if self.folded(slot):
            rep = self.members[slot.state][0]
            if rep != slot.state:
                return slot._replace(state=rep)
        return slot


def _unfold(
    cycles: LocalCycles, idx: Mapping[str, int], initial: GState, run: list[tuple[AsyncStep, GState]]
) -> list[tuple[AsyncStep, GState]]:
    """A run of representatives as a run of the robots: each where it really is, its quiet events put back.

    ``cycles`` folded the run, from the state ``initial``; ``idx`` numbers the spec's states.
    """
    k = len(initial.robots)
    prev = initial
    shown = [r.state if isinstance(r, Robot) else -1 for r in prev.robots]  # where each robot really is
    out: list[tuple[AsyncStep, GState]] = []
    for step, g in run:
        moves: dict[int, list[Moved]] = {}
        for r, m in step.moved:
            moves.setdefault(r, []).append(m)
        for r in range(k):
            start = step.start if step.robot == r and step.start >= 0 else None
            if start is None and r in moves:
                start = idx[moves[r][0].src]
            if start is None or shown[r] < 0 or start == shown[r]:
                continue
            for t in cycles.paths[(shown[r], start)]:  # the robot goes round its class to where it acts from
                slot = prev.robots[r]
                assert isinstance(slot, Robot)
                moved = Moved(t.src, t.dst, t.label, slot.core.round if slot.core else -1)
                prev = prev._replace(robots=_put(prev.robots, r, slot._replace(state=idx[t.dst])))
                out.append((AsyncStep("event", r, detail=t, moved=((r, moved),)), prev))
            shown[r] = start
        robots = list(g.robots)
        for r, slot in enumerate(g.robots):
            if not isinstance(slot, Robot):
                shown[r] = -1
                continue
            if r in moves:
                real = idx[moves[r][-1].dst]
            elif step.robot == r and step.start >= 0:
                real = step.start
            else:
                real = shown[r] if shown[r] >= 0 else slot.state
            if real != slot.state and (real, slot.state) in cycles.paths:
                robots[r] = slot._replace(state=real)  # folded in the search, not in the run
            shown[r] = robots[r].state  # type: ignore[union-attr]
        prev = g._replace(robots=tuple(robots))
        out.append((step, prev))
    return out
