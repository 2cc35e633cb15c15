"""The frame's constants, the decoded :class:`Envelope` and the one rejection type, :class:`Rejected`.

The format itself is documented in :mod:`swarmrt.wire`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.core.spec import MAX_ROBOTS

__all__ = [
    "BROADCAST",
    "CONSENSUS_KINDS",
    "DOMAIN",
    "FAULT_ARGS_MAX",
    "FAULT_STR_MAX",
    "INT64_MAX",
    "INT64_MIN",
    "KIND_VALUES",
    "MAC_BYTES",
    "MAX_FRAME",
    "NAME_MAX",
    "OPERATOR",
    "PATH_DEPTH_MAX",
    "PATH_LEAVES_MAX",
    "PATH_STR_MAX",
    "REASONS",
    "SUPERVISOR",
    "TEXT_MAX",
    "U64_MAX",
    "VERDICT_ROBOTS_MAX",
    "VERSION",
    "Envelope",
    "Rejected",
]

VERSION = 1
DOMAIN = b"swarmrt/1"
MAC_BYTES = 32
MAX_FRAME = 65536

BROADCAST = -1
SUPERVISOR = -2
OPERATOR = -3

REASONS: tuple[str, ...] = (
    "oversize",
    "short",
    "bad-mac",
    "malformed",
    "bad-version",
    "wrong-swarm",
    "bad-sender",
    "bad-receiver",
    "unknown-kind",
    "bad-body",
    "stale-epoch",
    "replay",
    "future-timestamp",
)

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
U64_MAX = 2**64 - 1

NAME_MAX = 64
PATH_STR_MAX = 256
PATH_DEPTH_MAX = 4
PATH_LEAVES_MAX = 4096
TEXT_MAX = 2048
VERDICT_ROBOTS_MAX = MAX_ROBOTS  # a verdict's robots, a heartbeat's links: every robot a swarm may have
FAULT_ARGS_MAX = 32
FAULT_STR_MAX = 1024


CONSENSUS_KINDS: frozenset[Kind] = frozenset(
    {
        Kind.SYNC,
        Kind.ACK,
        Kind.NACK,
        Kind.ACCEPT,
        Kind.ACCEPTED,
        Kind.DECIDE,
        Kind.PATH,
        Kind.RESYNC,
        Kind.STATUS,
    }
)
KIND_VALUES: frozenset[int] = frozenset(int(k) for k in Kind)


@dataclass(frozen=True)
class Envelope:
    """A decoded (or to-be-sealed) message; ``body`` is already validated for ``kind``.

    The fields are the frame's, in its order (see :mod:`swarmrt.wire`): ``swarm``, ``sender``,
    ``receiver``, ``kind``, ``round``, ``epoch``, ``seq``, ``hlc`` and ``body``.
    """

    swarm: str  # the swarm id
    sender: int  # a robot, SUPERVISOR or OPERATOR
    receiver: int  # a robot, BROADCAST, SUPERVISOR or OPERATOR
    kind: Kind
    round: int  # the sender's consensus round; -1 when there is none
    epoch: int  # the sender's incarnation
    seq: int  # the per-(sender, epoch) counter: 1, 2, 3, ...
    hlc: Hlc  # the sender's hybrid logical timestamp
    body: Mapping[str, Any]  # the kind's body, normalised (arrays as tuples)


class Rejected(Exception):
    """A frame an opener refuses; ``reason`` is one of the opener's reasons (:class:`Opener`: :data:`REASONS`).

    The one rejection type of every sealed protocol: the world's (``world.protocol``) subclasses it
    with its own reasons, so whoever counts refusals catches one type.  ``detail`` says, in words,
    what was wrong with the frame.
    """

    reasons: ClassVar[tuple[str, ...]] = REASONS

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in self.reasons:
            raise ValueError(f"unknown rejection reason {reason!r}")
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")
