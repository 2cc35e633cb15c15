"""The spec's values: a robot FSM's transitions, invariants and consensus block, frozen.

:func:`~swarmrt.core.spec.parse_spec` builds them from a document, having checked it first.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from swarmrt.core.errors import SpecError

__all__ = [
    "Action",
    "ChannelKind",
    "ConsensusBlock",
    "Invariant",
    "Spec",
    "SpecWarning",
    "Transition",
    "unreachable_states",
]


class ChannelKind(enum.Enum):
    """How a channel delivers a send: to every other robot at once, or to exactly one."""

    BROADCAST = "broadcast"
    UNICAST = "unicast"


class Action(enum.Enum):
    """What a transition does: an internal event, a send on a channel, or a receive from one."""

    EVENT = "event"
    SEND = "send"
    RECEIVE = "receive"


class SpecWarning(UserWarning):
    """Something legal but probably unintended, such as an unreachable state."""


@dataclass(frozen=True)
class Transition:
    """One row of the robot's transition table."""

    src: str  # the state it leaves
    action: Action  # what it does
    label: str  # the event name, or the channel name for send/receive
    dst: str  # the state it enters
    index: int  # position in the document's ``transitions`` list

    def describe(self) -> str:
        """The transition's label as CSP writes it: ``detect``, ``sync!`` or ``sync?``."""
        if self.action is Action.EVENT:
            return self.label
        mark = "!" if self.action is Action.SEND else "?"
        return f"{self.label}{mark}"


@dataclass(frozen=True)
class Invariant:
    """Illegal when more than ``at_most`` robots are in the states ``of``."""

    name: str  # the invariant's name, as the document gives it
    at_most: int
    of: tuple[str, ...]

    def describe(self) -> str:
        """``at most 1 robot(s) in {leader}``: what the invariant allows, in words."""
        return f"at most {self.at_most} robot(s) in {{{', '.join(self.of)}}}"


@dataclass(frozen=True)
class ConsensusBlock:
    """Consensus on the circular priority queue, inserted where robots raced (Alg. 2).

    A robot that fires ``trigger`` becomes a candidate in ``state``.  Under csp
    semantics the highest-priority candidate of the queue sends on ``sync`` and
    goes to ``winner``; every other robot receives ``sync`` (from ``state`` or a
    join state such as idle) and waits in ``follower`` for the winner's message on
    ``path``; the queue's head moves on when the path is sent.  Under async
    semantics (and at run time) :mod:`swarmrt.core.consensus` decides instead, and its
    decisions assign the roles: master -> ``winner``, everyone else ->
    ``follower``, then along ``follower``'s receive of ``path``.

    ``release`` (optional) makes the rounds *held*: the winner's message on ``path``
    does not end the round, its send on ``release`` does, and every other robot
    leaves where the path led it by its receive of ``release`` (a critical section:
    the states after the decision are still ones the invariant counts).  Empty: the
    round ends with the path (a one-shot role, the paper's design).
    """

    trigger: str
    state: str
    sync: str
    winner: str
    follower: str
    path: str
    release: str = ""

    def is_queued_sync(self, t: Transition) -> bool:
        """A send of the sync from the candidate state: only the queue's top candidate may (csp)."""
        return t.action is Action.SEND and t.label == self.sync and t.src == self.state

    def rotates(self, t: Transition) -> bool:
        """The winner's send on the path channel: the queue's head moves on (csp)."""
        return t.action is Action.SEND and t.label == self.path and t.src == self.winner

    def join_states(self, spec: Spec) -> tuple[str, ...]:
        """States from which a robot joins a round as a follower when the sync arrives."""
        return tuple(
            t.src
            for t in spec.transitions
            if t.action is Action.RECEIVE and t.label == self.sync and t.dst == self.follower and t.src != self.state
        )

    def follows_to(self, spec: Spec) -> str:
        """Where a follower goes when the path arrives."""
        return next(
            t.dst
            for t in spec.transitions
            if t.src == self.follower and t.action is Action.RECEIVE and t.label == self.path
        )

    def leads_to(self, spec: Spec) -> str:
        """Where the master goes when it sends its path."""
        return next(
            t.dst for t in spec.transitions if t.src == self.winner and t.action is Action.SEND and t.label == self.path
        )


@dataclass(frozen=True)
class Spec:
    """One robot FSM, as a document describes it, and how many robots of it the swarm has.

    ``timing`` maps each substrate profile to its rows ``"from->to" -> (mean_ms, delta_ms)``
    (Table I of the paper).
    """

    name: str  # the design's name
    robots: int  # the swarm's size
    initial: str  # the state every robot starts in
    states: tuple[str, ...]  # in the document's order
    channels: Mapping[str, ChannelKind]  # channel name -> how it delivers
    transitions: tuple[Transition, ...]  # in the document's order
    invariants: tuple[Invariant, ...] = ()  # the illegal meta-states
    progress: tuple[str, ...] = ()  # the labels whose occurrence means the swarm got something done
    timing: Mapping[str, Mapping[str, tuple[float, float]]] = field(default_factory=dict)
    description: str = ""  # free text from the document
    source: str = "<spec>"  # the file it was read from, for error messages
    consensus: ConsensusBlock | None = None  # None: the design has no consensus block

    def state_index(self, name: str) -> int:
        """The position of state ``name`` in :attr:`states` (ValueError if it is none of them)."""
        return self.states.index(name)

    @property
    def events(self) -> tuple[str, ...]:
        """The internal events' names, each once, in the order of their first transition."""
        seen: dict[str, None] = {}
        for t in self.transitions:
            if t.action is Action.EVENT:
                seen.setdefault(t.label, None)
        return tuple(seen)

    def outgoing(self, state: str) -> tuple[Transition, ...]:
        """The transitions that leave ``state``, in the document's order."""
        return tuple(t for t in self.transitions if t.src == state)

    def is_progress(self, t: Transition) -> bool:
        """Does ``t`` count as progress (its label is in :attr:`progress` and it is no receive)?"""
        return t.label in self.progress and t.action is not Action.RECEIVE

    def with_robots(self, robots: int) -> Spec:
        """The same spec for a swarm of ``robots`` (at least one, else :class:`SpecError`)."""
        if robots < 1:
            raise SpecError(f"expected a robot count >= 1, found {robots!r}", file=self.source, path="robots")
        return _replace(self, robots=robots)


def _replace(spec: Spec, **changes: Any) -> Spec:
    import dataclasses

    return dataclasses.replace(spec, **changes)


def unreachable_states(spec: Spec) -> list[str]:
    """States no local path of the robot reaches from the initial state."""
    succ: dict[str, list[str]] = {}
    for t in spec.transitions:  # one pass: Spec.outgoing per state would be quadratic
        succ.setdefault(t.src, []).append(t.dst)
    seen = {spec.initial}
    frontier = [spec.initial]
    while frontier:
        s = frontier.pop()
        for dst in succ.get(s, ()):
            if dst not in seen:
                seen.add(dst)
                frontier.append(dst)
    return [s for s in spec.states if s not in seen]
