"""The csp semantics of k composed robots, as two interchangeable transition systems.

Rules (one place for all of them):

* an ``event`` transition moves one robot alone;
* ``send: c`` on a broadcast channel is enabled for robot i only when every other
  robot has a ``receive: c`` enabled; all move together, and every combination of
  the receivers' enabled receive transitions is a separate successor (CSP
  multi-way synchronisation);
* ``send: c`` on a unicast channel moves i and exactly one robot with an enabled
  ``receive: c``; each choice of receiver and receive transition is a successor;
* ``receive`` never fires alone.

:class:`ConcreteSystem` applies them to tuples of local states (robot i is entry
i).  :class:`CountingSystem` applies the same rules to the quotient under robot
permutation: a meta-state is the vector of how many robots are in each local
state (counter abstraction).  Both are pure; the checker explores either, and
:meth:`CountingSystem.concretise` turns a path of the quotient back into a path
of concrete robots so that counterexamples always name robots.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from swarmrt.core.spec import Action, ChannelKind, Spec, Transition

Meta = tuple[int, ...]  # concrete: local state index per robot; counting: robots per local state


@dataclass(frozen=True)
class Move:
    """One robot's part in a step: the ``robot`` and the ``transition`` it takes."""

    robot: int
    transition: Transition


@dataclass(frozen=True)
class Step:
    """One step of the concrete swarm: the robot that acted, and its partners."""

    moves: tuple[Move, ...]  # moves[0] is the actor

    @property
    def actor(self) -> Move:
        """The move of the robot that acted (the sender, or the robot of an event)."""
        return self.moves[0]

    @property
    def label(self) -> str:
        """The actor's event or channel label."""
        return self.moves[0].transition.label


@dataclass(frozen=True)
class CountStep:
    """One step of the quotient: which local transitions fired, and how often."""

    actor: Transition  # the transition of the robot that acted
    partners: tuple[tuple[Transition, int], ...] = ()  # each receive transition and how many robots took it

    @property
    def label(self) -> str:
        """The actor's event or channel label."""
        return self.actor.label


class _Tables:
    def __init__(self, spec: Spec, robots: int) -> None:
        self.spec = spec
        self.robots = robots
        self.n = len(spec.states)
        idx = {s: i for i, s in enumerate(spec.states)}
        self.index = idx
        self.dst: dict[Transition, int] = {t: idx[t.dst] for t in spec.transitions}
        self.events: list[list[Transition]] = [[] for _ in spec.states]
        self.sends: list[list[Transition]] = [[] for _ in spec.states]
        self.receives: list[dict[str, list[Transition]]] = [{} for _ in spec.states]
        for t in spec.transitions:
            s = idx[t.src]
            if t.action is Action.EVENT:
                self.events[s].append(t)
            elif t.action is Action.SEND:
                self.sends[s].append(t)
            else:
                self.receives[s].setdefault(t.label, []).append(t)
        self.kind = dict(spec.channels)
        self.initial = idx[spec.initial]
        self.progress = frozenset(t for t in spec.transitions if spec.is_progress(t))
        # Under csp semantics a consensus block makes the queue a global ring: only the
        # highest-priority candidate may send the sync, and the head moves on with each path.
        cons = spec.consensus
        self.queued = cons is not None
        self.candidate = idx[cons.state] if cons else -1
        self.rotates = frozenset(t for t in spec.transitions if cons and cons.rotates(t))

    def is_progress(self, step: Step | CountStep) -> bool:
        t = step.moves[0].transition if isinstance(step, Step) else step.actor
        return t in self.progress

    def top_candidate(self, meta: Sequence[int], head: int) -> int:
        """The robot nearest the head of the queue among those in the candidate state."""
        k = self.robots
        return next((r for r in ((head + j) % k for j in range(k)) if meta[r] == self.candidate), -1)

    def is_queued_sync(self, t: Transition) -> bool:
        return self.spec.consensus is not None and self.spec.consensus.is_queued_sync(t)


class ConcreteSystem(_Tables):
    """The k robots as they are: a meta-state is a tuple of local state indices.

    With a consensus block the tuple carries one more entry, the queue's head.
    """

    def initial_state(self) -> Meta:
        """Every robot in the initial state (and, with a consensus block, the queue's head at robot 0)."""
        return (self.initial,) * self.robots + ((0,) if self.queued else ())

    def counts(self, meta: Meta) -> Meta:
        """How many robots are in each local state: what invariants are stated over."""
        out = [0] * self.n
        for s in meta[: self.robots]:
            out[s] += 1
        return tuple(out)

    def successors(self, meta: Meta) -> Iterator[tuple[Step, Meta]]:
        """Every step the module's rules enable in ``meta``, with the meta-state it reaches."""
        dst = self.dst
        k = self.robots
        for i in range(k):
            s = meta[i]
            for t in self.events[s]:
                nxt = list(meta)
                nxt[i] = dst[t]
                yield Step((Move(i, t),)), tuple(nxt)
            for t in self.sends[s]:
                if self.is_queued_sync(t) and self.top_candidate(meta, meta[k]) != i:
                    continue
                if self.kind[t.label] is ChannelKind.BROADCAST:
                    others = [j for j in range(k) if j != i]
                    options = [self.receives[meta[j]].get(t.label, []) for j in others]
                    if any(not o for o in options):
                        continue
                    for combo in itertools.product(*options):
                        nxt = list(meta)
                        nxt[i] = dst[t]
                        for j, r in zip(others, combo, strict=True):
                            nxt[j] = dst[r]
                        if t in self.rotates:
                            nxt[k] = (nxt[k] + 1) % k
                        moves = (Move(i, t), *(Move(j, r) for j, r in zip(others, combo, strict=True)))
                        yield Step(moves), tuple(nxt)
                else:
                    for j in range(k):
                        if j == i:
                            continue
                        for r in self.receives[meta[j]].get(t.label, []):
                            nxt = list(meta)
                            nxt[i] = dst[t]
                            nxt[j] = dst[r]
                            yield Step((Move(i, t), Move(j, r))), tuple(nxt)


def _compositions(total: int, parts: int) -> Iterator[tuple[int, ...]]:
    """Every way to split ``total`` robots over ``parts`` transitions, in a fixed order."""
    if parts == 1:
        yield (total,)
        return
    for first in range(total, -1, -1):
        for rest in _compositions(total - first, parts - 1):
            yield (first, *rest)


class CountingSystem(_Tables):
    """The quotient under robot permutation: a meta-state counts robots per local state.

    ``robots`` copies of ``spec``.  With ``saturate=c`` the counts are abstracted to ``0..c`` and ``c+1`` meaning
    "more than c" (the parametric counter abstraction used by
    :mod:`swarmrt.verify.cutoff`); the rules stay the same, only the arithmetic changes:
    taking a robot out of "more than c" leaves "more than c" or exactly c, and
    additions saturate.
    """

    def __init__(self, spec: Spec, robots: int, *, saturate: int | None = None) -> None:
        super().__init__(spec, robots)
        self.top = None if saturate is None else saturate + 1

    def initial_state(self) -> Meta:
        """All robots in the initial state (with ``saturate``: "more than c" of them)."""
        out = [0] * self.n
        out[self.initial] = self.robots if self.top is None else self.top
        return tuple(out)

    def counts(self, meta: Meta) -> Meta:
        """The meta-state itself: it is already a count per local state."""
        return meta

    def _dec(self, v: int) -> tuple[int, ...]:
        top = self.top
        return (v - 1,) if top is None or v < top else (top, top - 1)

    def _add(self, v: int, m: int) -> int:
        return v + m if self.top is None else min(v + m, self.top)

    def _splits(self, v: int, parts: int) -> list[tuple[int, ...]]:
        top = self.top
        if top is None or v < top:
            return list(_compositions(v, parts))
        return [p for p in itertools.product(range(top + 1), repeat=parts) if top in p or sum(p) >= top]

    def successors(self, meta: Meta) -> Iterator[tuple[CountStep, Meta]]:
        """Every step the module's rules enable in ``meta``, by how many robots take each part."""
        dst = self.dst
        for s, c in enumerate(meta):
            if c == 0:
                continue
            for rest_s in self._dec(c):
                rest = list(meta)
                rest[s] = rest_s
                for t in self.events[s]:
                    nxt = list(rest)
                    nxt[dst[t]] = self._add(nxt[dst[t]], 1)
                    yield CountStep(t), tuple(nxt)
                for t in self.sends[s]:
                    if self.kind[t.label] is ChannelKind.BROADCAST:
                        yield from self._broadcast(t, rest)
                        continue
                    for u, cu in enumerate(rest):
                        if cu == 0 or not self.receives[u].get(t.label):
                            continue
                        for rest_u in self._dec(cu):
                            for r in self.receives[u][t.label]:
                                nxt = list(rest)
                                nxt[u] = rest_u
                                nxt[dst[t]] = self._add(nxt[dst[t]], 1)
                                nxt[dst[r]] = self._add(nxt[dst[r]], 1)
                                yield CountStep(t, ((r, 1),)), tuple(nxt)

    def _broadcast(self, t: Transition, rest: list[int]) -> Iterator[tuple[CountStep, Meta]]:
        groups: list[tuple[int, list[Transition]]] = []
        for u, cu in enumerate(rest):
            if cu == 0:
                continue
            options = self.receives[u].get(t.label, [])
            if not options:
                return
            groups.append((u, options))
        splits = [self._splits(rest[u], len(options)) for u, options in groups]
        for choice in itertools.product(*splits):
            nxt = [0] * self.n
            nxt[self.dst[t]] = 1
            partners: list[tuple[Transition, int]] = []
            for (_u, options), split in zip(groups, choice, strict=True):
                for r, m in zip(options, split, strict=True):
                    if m:
                        nxt[self.dst[r]] = self._add(nxt[self.dst[r]], m)
                        partners.append((r, m))
            yield CountStep(t, tuple(partners)), tuple(nxt)

    def concretise(self, path: Sequence[CountStep]) -> list[tuple[Step, Meta]]:
        """A concrete run of the unreduced swarm whose counts follow ``path``.

        Each quotient step is played by the lowest-numbered robots in the right
        local states, so the run is a valid trace of :class:`ConcreteSystem`.
        """
        k = self.robots
        meta = [self.initial] * k + ([0] if self.queued else [])
        out: list[tuple[Step, Meta]] = []
        for cstep in path:
            src = self.index[cstep.actor.src]
            if self.is_queued_sync(cstep.actor):
                actor = self.top_candidate(meta, meta[k])
            else:
                actor = next(i for i in range(k) if meta[i] == src)
            moves = [Move(actor, cstep.actor)]
            taken = {actor}
            for r, m in cstep.partners:
                rsrc = self.index[r.src]
                chosen = [j for j in range(k) if meta[j] == rsrc and j not in taken][:m]
                if len(chosen) != m:
                    raise AssertionError(f"quotient step {cstep} does not concretise from {meta}")
                taken.update(chosen)
                moves.extend(Move(j, r) for j in chosen)
            for mv in moves:
                meta[mv.robot] = self.dst[mv.transition]
            if cstep.actor in self.rotates:
                meta[k] = (meta[k] + 1) % k
            out.append((Step(tuple(moves)), tuple(meta)))
        return out
