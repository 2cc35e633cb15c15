"""The values of the consensus protocol: message kinds, phases, messages, the durable record, the effects.

What :class:`swarmrt.core.consensus.Core` reads and returns, and what the rest of the swarm
speaks (:class:`Kind` is the wire's too).  The protocol itself, and why it is safe and live,
is in :mod:`swarmrt.core.consensus`, which names these as its public API; import them from there.

Each type that carries robot ids or rounds renames itself (``renamed``) and has its table
of what each field holds beside it (:data:`MSG_FIELDS`, :data:`DURABLE_FIELDS`;
:mod:`swarmrt.core.renaming`).
"""

from __future__ import annotations

import enum
from collections.abc import Hashable
from dataclasses import dataclass
from typing import NamedTuple

from swarmrt.core.renaming import Renaming

__all__ = [
    "DURABLE_FIELDS",
    "MSG_FIELDS",
    "NO_BALLOT",
    "Ballot",
    "Decision",
    "Durable",
    "Effect",
    "Kind",
    "Msg",
    "Persist",
    "Phase",
    "Role",
    "Send",
    "SetTimer",
    "Timer",
    "Variant",
    "majority",
    "priority",
    "queue",
]


class Kind(enum.IntEnum):
    """What a message is: the consensus kinds (SYNC .. STATUS) and the swarm's other kinds.

    One enum for the whole swarm, so that a consensus message and the envelope that carries it
    have the same kind; the values are the wire's (:mod:`swarmrt.wire`), so they never change.
    The consensus core sends and handles SYNC .. STATUS only.
    """

    SYNC = 1
    ACK = 2
    NACK = 3
    ACCEPT = 4
    ACCEPTED = 5
    DECIDE = 6
    PATH = 7
    RESYNC = 8
    STATUS = 9
    PLAIN = 20  # a message on a spec channel that no consensus block owns
    TRANSITION = 30  # a robot FSM transition, for the supervisor
    CLOCK = 31  # a robot's watermark on its state key: no transition stamped before its HLC is still to come
    STATS = 35  # a robot's heartbeat: its counters, links and the faults in force
    VERDICT = 40  # from the supervisor
    FAULT = 50  # from an operator's fault-injection tool


class Phase(enum.IntEnum):
    """Where one robot is in its current round (the state diagram in :mod:`swarmrt.core.consensus`)."""

    IDLE = 0  # not in a round yet (no traffic of the current round seen)
    WAITING = 1  # in the round as a follower: waiting for the master's path
    PREPARING = 2  # candidate, phase 1
    PROPOSING = 3  # candidate, phase 2
    MASTER = 4  # decided master: computing the path
    RESYNCING = 5  # restarted: asking the swarm where it is
    HOLDING = 6  # held rounds: the master sent its path and still holds the round, until it releases it
    FOLLOWING = 7  # held rounds: a follower has the master's path and waits for the release


class Role(enum.IntEnum):
    """What a :class:`Decision` tells the robot's FSM about its part in a round."""

    MASTER = 1  # this robot finds the path of the round
    FOLLOWER = 2  # this robot follows ``master``'s path (``path`` set)
    LOST = 3  # this candidate will not be master: wait for the path
    JOINED = 4  # a round is running: a robot that is free should wait for its path
    RELEASED = 5  # held rounds: the master released the round (it is complete here)


class Timer(enum.IntEnum):
    """The timers a core sets and cancels (:class:`SetTimer`); their expiry is the core's ``timeout``."""

    RETRY = 1  # a candidate retransmits SYNC / ACCEPT to who has not answered
    WAIT = 2  # a follower asks for the path it has not received
    RESYNC = 3  # a restarted robot asks again where the swarm is


class Variant(enum.Enum):
    """The protocol a core runs: the correct one, or a deliberately broken one, to show that the checker catches it.

    Where each broken one deviates is in :mod:`swarmrt.core.variants`.
    """

    CORRECT = "correct"
    ACK_TWICE = "ack-twice"  # ack every SYNC as if it were the first of the round: two masters get acks
    AMNESIA = "amnesia"  # forget promises and accepts on restart
    IGNORE_ACCEPTED = "ignore-accepted"  # always propose yourself, ignoring accepted values
    MINORITY = "minority"  # decide on half the swarm instead of a majority


Ballot = tuple[int, int]  # (attempt, priority)
NO_BALLOT: Ballot = (-1, -1)


class Msg(NamedTuple):
    """One consensus message, as it travels between robots; the fields a kind does not use are at their defaults."""

    kind: Kind  # what the message is
    src: int  # the sender
    dst: int  # -1: every other robot
    round: int  # the round it belongs to (every message carries its round)
    ballot: Ballot = (0, 0)  # SYNC/ACK/NACK/ACCEPT/ACCEPTED/DECIDE: the ballot it is about
    master: int = -1  # ACK: accepted master; ACCEPT/ACCEPTED/DECIDE/PATH: the master; STATUS: decided master
    path: Hashable = None  # PATH: the path; STATUS: the last completed round's path
    extra_ballot: Ballot = (-1, -1)  # ACK: the ballot of the accepted value (or none); NACK: the promise
    last_round: int = -1  # STATUS: the sender's last completed round
    last_master: int = -1  # STATUS: that round's master
    restarted: bool = False  # RESYNC: from a robot that restarted (always answered), not a lookup

    def renamed(self, rn: Renaming) -> Msg:
        """This message in a state renamed by ``rn`` (:mod:`swarmrt.core.renaming`; fields: :data:`MSG_FIELDS`)."""
        return self._replace(
            src=rn.robot(self.src),
            dst=rn.robot(self.dst),
            round=rn.round(self.round),
            master=rn.robot(self.master),
            path=rn.path(self.path),
            last_round=rn.record(self.last_round),
            last_master=rn.robot(self.last_master),
        )


# What each field of Msg holds under renaming (roles: swarmrt.core.renaming.ROLES).  Ballots are kept: their
# priority is relative to the round, which the renaming shifts together with the ids.
MSG_FIELDS = {
    "kind": "kept",
    "src": "robot",
    "dst": "robot",
    "round": "round",
    "ballot": "kept",
    "master": "robot",
    "path": "path",
    "extra_ballot": "kept",
    "last_round": "record",
    "last_master": "robot",
    "restarted": "kept",
}


@dataclass(frozen=True)
class Durable:
    """What a robot keeps across a crash (written before the sends that rely on it)."""

    round: int = 0  # the round the acceptor record below is of
    promised: Ballot | None = None  # the highest ballot promised in that round
    accepted: tuple[Ballot, int] | None = None  # (ballot, master) accepted last in that round
    led: int = -1  # the last round whose path this robot sent as master
    path: Hashable = None  # that round's path: a restarted master still has it to relay

    def renamed(self, rn: Renaming) -> Durable:
        """This record in a state renamed by ``rn`` (fields: :data:`DURABLE_FIELDS`)."""
        acc = self.accepted
        return Durable(
            round=rn.record(self.round),
            promised=self.promised,
            accepted=None if acc is None else (acc[0], rn.robot(acc[1])),
            led=rn.record(self.led),
            path=rn.path(self.path),
        )


# accepted: (ballot, master), the master renamed.
DURABLE_FIELDS = {"round": "record", "promised": "kept", "accepted": "composite", "led": "record", "path": "path"}


@dataclass(frozen=True)
class Send:
    """Effect: send ``msg`` (to ``msg.dst``, or to every other robot)."""

    msg: Msg


@dataclass(frozen=True)
class Persist:
    """Effect: write ``durable`` to stable storage, before any send that follows it."""

    durable: Durable


@dataclass(frozen=True)
class SetTimer:
    """Effect: (re)start ``timer``, or cancel it."""

    timer: Timer
    on: bool = True  # False: cancel


@dataclass(frozen=True)
class Decision:
    """Effect: tell the robot's FSM its ``role`` in ``round``, with the round's ``master`` and ``path`` when known."""

    role: Role
    round: int
    master: int = -1  # -1: not known yet
    path: Hashable = None  # FOLLOWER and RELEASED: the master's path


Effect = Send | Persist | SetTimer | Decision


def majority(k: int) -> int:
    """The smallest number of robots out of ``k`` that any two such sets share one of."""
    return k // 2 + 1


def priority(robot: int, round_: int, k: int) -> int:
    """The priority of ``robot`` in round ``round_`` of a ring of ``k``: ``k - 1`` at the head of the queue."""
    return k - 1 - ((robot - round_) % k)


def queue(round_: int, k: int) -> tuple[int, ...]:
    """The priority queue of a round: head first."""
    return tuple((round_ + i) % k for i in range(k))


def _owner(ballot: Ballot, round_: int, k: int) -> int:
    """The robot whose priority in ``round_`` is ``ballot[1]``."""
    return (round_ + (k - 1 - ballot[1])) % k
