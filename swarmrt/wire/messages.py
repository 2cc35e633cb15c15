"""The one versioned message envelope of swarmrt, sealed with HMAC-SHA256 and strictly decoded.

Every byte string a swarm process puts on the bus is a *frame*::

    frame   = mac (32 bytes) + payload                       at most MAX_FRAME = 65536 bytes
    mac     = HMAC-SHA256(key, b"swarmrt/1" + payload)
    payload = msgpack [VERSION, swarm, sender, receiver, kind, round, epoch, seq, hlc.wall, hlc.logical, body]

========  ====================================================================================
field     meaning
========  ====================================================================================
VERSION   1 (this format)
swarm     the swarm id: 1..64 characters of ``[A-Za-z0-9_-]``
sender    a robot ``0..robots-1``, :data:`SUPERVISOR` (-2) or :data:`OPERATOR` (-3)
receiver  a robot, :data:`BROADCAST` (-1), :data:`SUPERVISOR` or :data:`OPERATOR`
kind      a :class:`MsgKind`
round     the sender's consensus round; -1 when there is none
epoch     the sender's incarnation (u64, grows across restarts, e.g. its boot time in ns)
seq       a per-(sender, epoch) counter: 1, 2, 3, ...
hlc       the sender's hybrid logical timestamp (:class:`swarmrt.core.hlc.Hlc`), two non-negative int64
body      a map whose schema depends on ``kind`` (below)
========  ====================================================================================

Who may send what (anything else is ``bad-sender`` / ``bad-receiver``):

* consensus kinds and ``PLAIN``: robot -> robot or ``BROADCAST``;
* ``TRANSITION``, ``CLOCK`` and ``STATS``: robot -> ``SUPERVISOR`` or ``BROADCAST``;
* ``VERDICT``: ``SUPERVISOR`` -> anyone;
* ``FAULT``: ``OPERATOR`` or ``SUPERVISOR`` -> anyone.

Bodies are strict: exactly the listed keys, each of exactly the listed type
(a bool is not an int, a float is not an int), sizes bounded.  ``PATHVALUE`` is
nil, bool, int64, finite float, str (<= 256 chars) or an array of PATHVALUE, at
most 4 arrays deep and at most 4096 scalars in all.  Ints are int64; the ones
below that name a robot, a round or a ballot part may use -1 for "none".

* consensus kinds (SYNC .. STATUS, values as :class:`swarmrt.core.consensus.Kind`):
  ``ballot: [int, int]``, ``master: int``, ``path: PATHVALUE``, ``extra_ballot: [int, int]``,
  ``last_round: int``, ``last_master: int``, ``restarted: bool``;
* ``PLAIN``: ``channel: str (1..64)``, ``data: PATHVALUE``;
* ``TRANSITION``: ``src, dst, label: str (1..64)``, ``master: int``, ``path: PATHVALUE``,
  ``restarts: int >= 0``, ``step: int >= 0``;
* ``CLOCK`` (on the robot's state key, while it has no transition to publish): ``restarts: int >= 0``,
  ``step: int >= 0``: the robot's incarnation and its transitions so far.  Its HLC is a watermark:
  every transition stamped before it has been published, so the supervisor need wait no longer for them;
* ``VERDICT``: ``verdict: str (1..64)``, ``text: str (<= 2048)``, ``robots: [int >= 0] (<= 256)``,
  ``round: int``, ``start: [wall, logical]``, ``end: [wall, logical] | nil``;
* ``FAULT``: ``action: str (1..64)``, ``args: {str (1..64): nil|bool|int|float|str (<= 1024)}`` (<= 32);
* ``STATS`` (a robot's heartbeat, about once a second): ``state: str (1..64)``, ``restarts: int >= 0``,
  ``step: int >= 0``, ``sent, received, rejected: int >= 0``, ``skew_ms: float``,
  ``links: [[src: int >= 0, delivered: int >= 0, lost: int >= 0, faulted: int >= 0, delay_ms: float >= 0]]``
  (<= 256; per sender, counted since the robot started; ``delay_ms`` is the mean emulated delay),
  ``faults: [[id: str (1..64), text: str (<= 1024), left_s: float >= 0 | nil]]`` (<= 32; the faults in force).

Every array decodes as a tuple, so decoded paths are hashable.

:class:`Opener` checks a frame in this order and raises :class:`Rejected` with
the first reason that applies (:data:`REASONS`):

``oversize``          longer than MAX_FRAME
``short``             no payload after the 32-byte MAC
``bad-mac``           the MAC does not match (checked before any parsing of the payload)
``malformed``         not bounded msgpack, not an 11-element array, a field of the wrong type or range
``bad-version``       the first element is an int other than VERSION
``wrong-swarm``       another swarm's message
``bad-sender``        not a known sender, or not one that may send this kind
``bad-receiver``      not a known receiver, or not one that may receive this kind
``unknown-kind``      not a :class:`MsgKind`
``bad-body``          the body does not fit the kind's schema
``stale-epoch``       an epoch below the highest seen from that sender (a previous incarnation)
``replay``            a seq already seen in the sender's epoch, or older than the replay window, or an
                      HLC wall below the receiver's floor (the frame may predate its incarnation)
``future-timestamp``  the HLC wall is more than ``max_skew_ns`` ahead of the receiver's clock

Only a frame that passed every check is recorded in the replay window, so a
rejected frame never changes what is accepted later.  A higher epoch starts a
fresh window for that sender (it restarted).  :class:`Sealer` validates its own
input with the same rules and raises :class:`ValueError` naming the key path,
so it never emits a frame that a peer rejects as malformed.

**Across the receiver's own restart.**  The windows live in memory: a restarted
receiver knows no seq it accepted before.  Persisting them would cost a durable
write per frame; instead a receiver keeps one number durable, its *horizon*
``H``, and :meth:`Opener.resume` gives a new incarnation the rule:

* invariant: every frame any earlier incarnation accepted had an HLC wall ``< H``.
  It holds because a frame whose wall is ``>= H`` is accepted only after the
  ``reserve`` callback has made ``H' = wall + lease`` durable (it returns only
  then); so one durable write per ``lease`` of HLC time, not one per frame;
* rule: a new incarnation rejects (``replay``) every frame whose wall is
  ``< floor``, with ``floor >= H`` as loaded from the durable record.

So no frame accepted before a crash is accepted again after it, whatever the
clocks did: the wall is under the MAC, and the invariant is about the walls
themselves, not about time.  What the rule cannot refuse is a frame that no
earlier incarnation accepted (lost to it, or sent while it was down), with a
wall ``>= floor``: to the receiver that is a message delayed in the network, a
run the checker explores with pools (see :mod:`swarmrt.verify.asyncsem`).  The robot
also raises the floor to its boot time minus ``max_skew_ns``, which refuses such
delayed frames when they are older than any honest peer's clock can be, under
the same skew bound that ``future-timestamp`` assumes the other way.  The cost
is liveness, not safety: an honest frame stamped ``< floor`` is lost, as the
network may lose it, and the peer retransmits.  The floor is at most ``lease``
past the latest stamp accepted before the crash, so honest clocks pass it that
long after the crash (longer only if that stamp was ahead of time, by at most
``max_skew_ns``), and the time a new robot process takes to start counts
towards it.
"""

from __future__ import annotations

import collections
import enum
import hashlib
import hmac
import math
import os
import random
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import msgpack

from swarmrt.core.consensus import Kind, Msg
from swarmrt.core.errors import UsageError
from swarmrt.core.hlc import Hlc

__all__ = [
    "BROADCAST",
    "CONSENSUS_KINDS",
    "KEY_BYTES",
    "KEY_ENV",
    "MAC_BYTES",
    "MAX_FRAME",
    "OPERATOR",
    "REASONS",
    "SUPERVISOR",
    "VERSION",
    "Envelope",
    "MsgKind",
    "Opener",
    "Rejected",
    "Sealer",
    "consensus_body",
    "generate_key",
    "load_key",
    "to_consensus",
    "write_key",
]

VERSION = 1
DOMAIN = b"swarmrt/1"
MAC_BYTES = 32
MAX_FRAME = 65536
KEY_BYTES = 32
KEY_ENV = "SWARMRT_KEY"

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
VERDICT_ROBOTS_MAX = 256
FAULT_ARGS_MAX = 32
FAULT_STR_MAX = 1024

_SWARM_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_FIELDS = 11


class MsgKind(enum.IntEnum):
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


CONSENSUS_KINDS: frozenset[MsgKind] = frozenset(MsgKind(k.value) for k in Kind)
_KIND_VALUES: frozenset[int] = frozenset(int(k) for k in MsgKind)


@dataclass(frozen=True)
class Envelope:
    """A decoded (or to-be-sealed) message; ``body`` is already validated for ``kind``."""

    swarm: str
    sender: int
    receiver: int
    kind: MsgKind
    round: int
    epoch: int
    seq: int
    hlc: Hlc
    body: Mapping[str, Any]


class Rejected(Exception):
    """A frame an opener refuses; ``reason`` is one of the opener's reasons (:class:`Opener`: :data:`REASONS`).

    The one rejection type of every sealed protocol: the world's (``world.protocol``) subclasses it
    with its own reasons, so whoever counts refusals catches one type.
    """

    reasons: ClassVar[tuple[str, ...]] = REASONS

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in self.reasons:
            raise ValueError(f"unknown rejection reason {reason!r}")
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


# --------------------------------------------------------------------------- validation


class SchemaError(Exception):
    """A value that does not fit its schema, at ``path``."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}")


def short_repr(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_int(v: object, where: str, lo: int = INT64_MIN, hi: int = INT64_MAX) -> int:
    """``v`` as an int in ``lo..hi`` (a bool is not an int), else :class:`SchemaError` at ``where``."""
    if not isinstance(v, int) or isinstance(v, bool):
        raise SchemaError(where, f"expected an int, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise SchemaError(where, f"{short_repr(v)} is out of range {lo}..{hi}")
    return int(v)


def _str(v: object, where: str, lo: int, hi: int) -> str:
    if not isinstance(v, str):
        raise SchemaError(where, f"expected a str, got {type(v).__name__}")
    if not lo <= len(v) <= hi:
        raise SchemaError(where, f"a str of {len(v)} chars, expected {lo}..{hi}")
    try:
        v.encode("utf-8")
    except UnicodeEncodeError:
        raise SchemaError(where, "the str is not encodable as UTF-8") from None
    return str(v)


def _bool(v: object, where: str) -> bool:
    if not isinstance(v, bool):
        raise SchemaError(where, f"expected a bool, got {type(v).__name__}")
    return bool(v)


def _pair(v: object, where: str, lo: int) -> tuple[int, int]:
    if not isinstance(v, list | tuple):
        raise SchemaError(where, f"expected an array of 2 ints, got {type(v).__name__}")
    if len(v) != 2:
        raise SchemaError(where, f"expected an array of 2 ints, got {len(v)} elements")
    return (check_int(v[0], f"{where}[0]", lo), check_int(v[1], f"{where}[1]", lo))


def _path_value(v: object, where: str, depth: int, budget: list[int]) -> Any:
    if v is None or isinstance(v, bool):
        value: Any = v
    elif isinstance(v, int):
        value = check_int(v, where)
    elif isinstance(v, float):
        if not math.isfinite(v):
            raise SchemaError(where, f"the float {v!r} is not finite")
        value = float(v)
    elif isinstance(v, str):
        value = _str(v, where, 0, PATH_STR_MAX)
    elif isinstance(v, list | tuple):
        if depth >= PATH_DEPTH_MAX:
            raise SchemaError(where, f"arrays nested deeper than {PATH_DEPTH_MAX}")
        return tuple(_path_value(x, f"{where}[{i}]", depth + 1, budget) for i, x in enumerate(v))
    else:
        raise SchemaError(where, f"expected nil, bool, int, float, str or an array of them, got {type(v).__name__}")
    budget[0] -= 1
    if budget[0] < 0:
        raise SchemaError(where, f"more than {PATH_LEAVES_MAX} scalars in one value")
    return value


def _pathvalue(v: object, where: str) -> Any:
    return _path_value(v, where, 0, [PATH_LEAVES_MAX])


def _name(v: object, where: str) -> str:
    return _str(v, where, 1, NAME_MAX)


def _ref(v: object, where: str) -> int:  # a robot / round / ballot part, or -1 for none
    return check_int(v, where, -1)


def _count(v: object, where: str) -> int:
    return check_int(v, where, 0)


def _hlc_pair(v: object, where: str) -> tuple[int, int]:
    return _pair(v, where, 0)


def _opt_hlc_pair(v: object, where: str) -> tuple[int, int] | None:
    return None if v is None else _hlc_pair(v, where)


def _ballot(v: object, where: str) -> tuple[int, int]:
    return _pair(v, where, -1)


def _robots(v: object, where: str) -> tuple[int, ...]:
    if not isinstance(v, list | tuple):
        raise SchemaError(where, f"expected an array of robot ids, got {type(v).__name__}")
    if len(v) > VERDICT_ROBOTS_MAX:
        raise SchemaError(where, f"{len(v)} robots, at most {VERDICT_ROBOTS_MAX}")
    return tuple(check_int(x, f"{where}[{i}]", 0) for i, x in enumerate(v))


_Check = Callable[[object, str], Any]


def _real(v: object, where: str, lo: float = -math.inf) -> float:
    """A finite float (an int is accepted and converted) >= ``lo``."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise SchemaError(where, f"expected a number, got {type(v).__name__}")
    x = float(v)
    if not math.isfinite(x) or x < lo:
        raise SchemaError(where, f"{short_repr(v)} is not a finite number >= {lo:g}")
    return x


def _rows(v: object, where: str, cols: tuple[_Check, ...], most: int) -> tuple[tuple[Any, ...], ...]:
    """An array of at most ``most`` fixed-width arrays, column i checked by ``cols[i]``."""
    if not isinstance(v, list | tuple):
        raise SchemaError(where, f"expected an array, got {type(v).__name__}")
    if len(v) > most:
        raise SchemaError(where, f"{len(v)} entries, at most {most}")
    out = []
    for i, row in enumerate(v):
        at = f"{where}[{i}]"
        if not isinstance(row, list | tuple) or len(row) != len(cols):
            raise SchemaError(at, f"expected an array of {len(cols)} values")
        out.append(tuple(check(x, f"{at}[{j}]") for j, (check, x) in enumerate(zip(cols, row, strict=True))))
    return tuple(out)


_LINK_COLS: tuple[_Check, ...] = (
    lambda v, w: check_int(v, w, 0),
    lambda v, w: check_int(v, w, 0),
    lambda v, w: check_int(v, w, 0),
    lambda v, w: check_int(v, w, 0),
    lambda v, w: _real(v, w, 0.0),
)
_FAULT_COLS: tuple[_Check, ...] = (
    lambda v, w: _str(v, w, 1, NAME_MAX),
    lambda v, w: _str(v, w, 0, FAULT_STR_MAX),
    lambda v, w: None if v is None else _real(v, w, 0.0),
)


def _fault_args(v: object, where: str) -> dict[str, Any]:
    if not isinstance(v, Mapping):
        raise SchemaError(where, f"expected a map, got {type(v).__name__}")
    if len(v) > FAULT_ARGS_MAX:
        raise SchemaError(where, f"{len(v)} entries, at most {FAULT_ARGS_MAX}")
    out: dict[str, Any] = {}
    for k, x in v.items():
        name = _name(k, f"{where} key {short_repr(k)}")
        at = f"{where}.{name}"
        if x is None or isinstance(x, bool):
            out[name] = x
        elif isinstance(x, int):
            out[name] = check_int(x, at)
        elif isinstance(x, float):
            if not math.isfinite(x):
                raise SchemaError(at, f"the float {x!r} is not finite")
            out[name] = float(x)
        elif isinstance(x, str):
            out[name] = _str(x, at, 0, FAULT_STR_MAX)
        else:
            raise SchemaError(at, f"expected nil, bool, int, float or str, got {type(x).__name__}")
    return out


_CONSENSUS_SCHEMA: dict[str, _Check] = {
    "ballot": _ballot,
    "master": _ref,
    "path": _pathvalue,
    "extra_ballot": _ballot,
    "last_round": _ref,
    "last_master": _ref,
    "restarted": _bool,
}

_SCHEMAS: dict[MsgKind, dict[str, _Check]] = {
    **{k: _CONSENSUS_SCHEMA for k in CONSENSUS_KINDS},
    MsgKind.PLAIN: {"channel": _name, "data": _pathvalue},
    MsgKind.TRANSITION: {
        "src": _name,
        "dst": _name,
        "label": _name,
        "master": _ref,
        "path": _pathvalue,
        "restarts": _count,
        "step": _count,
    },
    MsgKind.CLOCK: {"restarts": _count, "step": _count},
    MsgKind.VERDICT: {
        "verdict": _name,
        "text": lambda v, w: _str(v, w, 0, TEXT_MAX),
        "robots": _robots,
        "round": _ref,
        "start": _hlc_pair,
        "end": _opt_hlc_pair,
    },
    MsgKind.FAULT: {"action": _name, "args": _fault_args},
    MsgKind.STATS: {
        "state": _name,
        "restarts": _count,
        "step": _count,
        "sent": _count,
        "received": _count,
        "rejected": _count,
        "skew_ms": _real,
        "links": lambda v, w: _rows(v, w, _LINK_COLS, VERDICT_ROBOTS_MAX),
        "faults": lambda v, w: _rows(v, w, _FAULT_COLS, FAULT_ARGS_MAX),
    },
}


def _check_body(kind: MsgKind, body: object) -> dict[str, Any]:
    """The normalised body (arrays as tuples, plain dicts), or :class:`SchemaError` naming the key path."""
    if not isinstance(body, Mapping):
        raise SchemaError("body", f"expected a map, got {type(body).__name__}")
    schema = _SCHEMAS[kind]
    for key in body:
        if key not in schema:
            raise SchemaError("body", f"unknown key {short_repr(key)} for {kind.name}")
    out: dict[str, Any] = {}
    for key, check in schema.items():
        if key not in body:
            raise SchemaError("body", f"missing key {key!r} for {kind.name}")
        out[key] = check(body[key], f"body.{key}")
    return out


def _robot_kind(kind: MsgKind) -> bool:
    return kind in CONSENSUS_KINDS or kind in (MsgKind.PLAIN, MsgKind.TRANSITION, MsgKind.CLOCK, MsgKind.STATS)


def _sender_may(kind: MsgKind, sender: int) -> bool:
    if _robot_kind(kind):
        return sender >= 0
    if kind is MsgKind.VERDICT:
        return sender == SUPERVISOR
    return sender in (OPERATOR, SUPERVISOR)  # FAULT


def _receiver_may(kind: MsgKind, receiver: int) -> bool:
    if kind in (MsgKind.TRANSITION, MsgKind.CLOCK, MsgKind.STATS):
        return receiver in (SUPERVISOR, BROADCAST)
    if _robot_kind(kind):
        return receiver >= 0 or receiver == BROADCAST
    return True


def _check_swarm(swarm: object) -> str:
    if not isinstance(swarm, str) or not _SWARM_RE.fullmatch(swarm):
        raise UsageError(f"swarm id {short_repr(swarm)}: expected 1..64 characters of A-Z, a-z, 0-9, '_' and '-'")
    return swarm


def _check_key(key: object) -> bytes:
    if not isinstance(key, bytes | bytearray) or len(key) != KEY_BYTES:
        raise ValueError(f"the key must be {KEY_BYTES} bytes")
    return bytes(key)


# --------------------------------------------------------------------------- fast checks
#
# The checks above are the reference: they word every refusal.  The kinds on a consensus round's
# path (the consensus kinds, PLAIN and TRANSITION) also have a fast check, written as flat type and
# range tests.  It accepts a body only when every part of it is already of its exact normal type
# (``type(v) is int``, not a subclass; a float where the reference wants a float; an ASCII str), so
# that the reference would accept it and return it unchanged (arrays as tuples, which msgpack packs
# as it packs lists), in the schema's key order.  On anything else it answers None and the
# reference decides: fast accepted => reference accepted, and every refusal keeps its reason and
# its words.  ``tests/test_perf_messages.py`` checks the two against each other.


def _fast_leaves(v: tuple[Any, ...] | list[Any], depth: int) -> int:
    """Scalars in the PATHVALUE array ``v`` (at nesting ``depth``), or -1: ask the reference."""
    n = 0
    for x in v:
        t = type(x)
        if t is float:
            if x - x != 0.0:  # inf or nan
                return -1
            n += 1
        elif t is int:
            if not INT64_MIN <= x <= INT64_MAX:
                return -1
            n += 1
        elif x is None or t is bool:
            n += 1
        elif t is str:
            if len(x) > PATH_STR_MAX or not x.isascii():
                return -1
            n += 1
        elif t is tuple or t is list:
            if depth + 1 >= PATH_DEPTH_MAX:
                return -1
            m = _fast_leaves(x, depth + 1)
            if m < 0:
                return -1
            n += m
        else:
            return -1
    return n if n <= PATH_LEAVES_MAX else -1


def _fast_pathvalue(v: Any) -> bool:
    t = type(v)
    if v is None or t is bool:
        return True
    if t is tuple or t is list:
        return _fast_leaves(v, 0) >= 0
    if t is int:
        return bool(INT64_MIN <= v <= INT64_MAX)
    if t is float:
        return bool(v - v == 0.0)
    if t is str:
        return len(v) <= PATH_STR_MAX and v.isascii()
    return False


def _fast_name(v: object) -> bool:
    return type(v) is str and 0 < len(v) <= NAME_MAX and v.isascii()


def _fast_ballot(v: Any) -> bool:
    t = type(v)
    if (t is not tuple and t is not list) or len(v) != 2:
        return False
    a, b = v
    return type(a) is int and type(b) is int and -1 <= a <= INT64_MAX and -1 <= b <= INT64_MAX


_CONSENSUS_KEYS = tuple(_CONSENSUS_SCHEMA)
_TRANSITION_KEYS = tuple(_SCHEMAS[MsgKind.TRANSITION])
_PLAIN_KEYS = tuple(_SCHEMAS[MsgKind.PLAIN])


def _in_order(b: dict[str, Any], order: tuple[str, ...]) -> dict[str, Any]:
    return b if tuple(b) == order else {k: b[k] for k in order}


def _fast_consensus(b: dict[str, Any]) -> dict[str, Any] | None:
    if len(b) != 7:
        return None
    try:
        master = b["master"]
        last_round = b["last_round"]
        last_master = b["last_master"]
        ok = (
            _fast_ballot(b["ballot"])
            and _fast_ballot(b["extra_ballot"])
            and type(master) is int
            and type(last_round) is int
            and type(last_master) is int
            and -1 <= master <= INT64_MAX
            and -1 <= last_round <= INT64_MAX
            and -1 <= last_master <= INT64_MAX
            and type(b["restarted"]) is bool
            and _fast_pathvalue(b["path"])
        )
    except KeyError:
        return None
    return _in_order(b, _CONSENSUS_KEYS) if ok else None


def _fast_transition(b: dict[str, Any]) -> dict[str, Any] | None:
    if len(b) != 7:
        return None
    try:
        master = b["master"]
        restarts = b["restarts"]
        step = b["step"]
        ok = (
            _fast_name(b["src"])
            and _fast_name(b["dst"])
            and _fast_name(b["label"])
            and type(master) is int
            and type(restarts) is int
            and type(step) is int
            and -1 <= master <= INT64_MAX
            and 0 <= restarts <= INT64_MAX
            and 0 <= step <= INT64_MAX
            and _fast_pathvalue(b["path"])
        )
    except KeyError:
        return None
    return _in_order(b, _TRANSITION_KEYS) if ok else None


def _fast_plain(b: dict[str, Any]) -> dict[str, Any] | None:
    if len(b) != 2:
        return None
    try:
        ok = _fast_name(b["channel"]) and _fast_pathvalue(b["data"])
    except KeyError:
        return None
    return _in_order(b, _PLAIN_KEYS) if ok else None


_FastBody = Callable[[dict[str, Any]], "dict[str, Any] | None"]

# kind value -> (the kind, its fast body check, whether it goes to the supervisor): the robot kinds
# with a fast path; any other kind is checked by the reference alone
_FAST: dict[int, tuple[MsgKind, _FastBody, bool]] = {
    **{int(k): (k, _fast_consensus, False) for k in CONSENSUS_KINDS},
    int(MsgKind.PLAIN): (MsgKind.PLAIN, _fast_plain, False),
    int(MsgKind.TRANSITION): (MsgKind.TRANSITION, _fast_transition, True),
}


# --------------------------------------------------------------------------- consensus helpers


def consensus_body(msg: Msg) -> dict[str, Any]:
    """The body of a consensus message (its kind, round and ids go in the envelope)."""
    return {
        "ballot": tuple(msg.ballot),
        "master": msg.master,
        "path": msg.path,
        "extra_ballot": tuple(msg.extra_ballot),
        "last_round": msg.last_round,
        "last_master": msg.last_master,
        "restarted": msg.restarted,
    }


_TO_KIND: dict[MsgKind, Kind] = {MsgKind(k.value): k for k in Kind}


def to_consensus(env: Envelope) -> Msg:
    """The :class:`swarmrt.core.consensus.Msg` an envelope of a consensus kind carries."""
    kind = _TO_KIND.get(env.kind)
    if kind is None:
        raise ValueError(f"a {env.kind.name} envelope carries no consensus message")
    b = env.body
    ballot, extra = b["ballot"], b["extra_ballot"]
    return Msg(
        kind,
        env.sender,
        env.receiver,
        env.round,
        (ballot[0], ballot[1]),
        b["master"],
        b["path"],
        (extra[0], extra[1]),
        b["last_round"],
        b["last_master"],
        b["restarted"],
    )


# --------------------------------------------------------------------------- sealing


def mac_template(key: bytes, domain: bytes) -> Any:
    """HMAC-SHA256 under ``key``, fed ``domain``: a template to ``copy()``, ``update()`` and ``digest()``.

    The OpenSSL object behind :func:`hmac.new` where there is one (a copy, update and digest of it
    cost about a quarter less than through the wrapper), else the wrapper itself; the digests are
    the same.
    """
    mac = hmac.new(key, domain, hashlib.sha256)
    inner = getattr(mac, "_hmac", None)
    return inner if inner is not None and hasattr(inner, "copy") else mac


class Sealer:
    """Seals one sender's messages in one incarnation (``epoch``), numbering them 1, 2, 3, ..."""

    def __init__(self, key: bytes, swarm: str, sender: int, epoch: int) -> None:
        self._mac = mac_template(_check_key(key), DOMAIN)
        self.swarm = _check_swarm(swarm)
        if (
            not isinstance(sender, int)
            or isinstance(sender, bool)
            or not (sender >= 0 or sender in (SUPERVISOR, OPERATOR))
        ):
            raise ValueError(f"sender {short_repr(sender)}: expected a robot id >= 0, SUPERVISOR or OPERATOR")
        self.sender = int(sender)
        try:
            self.epoch = check_int(epoch, "epoch", 0, U64_MAX)
        except SchemaError as e:
            raise ValueError(str(e)) from None
        self._seq = 0
        self._packer = msgpack.Packer(use_bin_type=True)  # one per sealer: a Packer is not thread-safe
        # the kinds this sender may send that have a fast path (robots only)
        self._fast = {k: v for k, v in _FAST.items() if _sender_may(v[0], self.sender)}

    @property
    def seq(self) -> int:
        """The seq of the last frame sealed (0 before the first)."""
        return self._seq

    def seal(self, receiver: int, kind: MsgKind, round: int, hlc: Hlc, body: Mapping[str, Any]) -> bytes:
        """One frame with the next seq; :class:`ValueError` (naming the field / key path) for bad input."""
        fast = self._fast.get(kind) if type(kind) is MsgKind else None
        if (
            fast is not None
            and type(receiver) is int
            and (receiver in (SUPERVISOR, BROADCAST) if fast[2] else BROADCAST <= receiver <= INT64_MAX)
            and type(round) is int
            and -1 <= round <= INT64_MAX
            and type(hlc) is Hlc
            and type(body) is dict
            and self._seq < U64_MAX
        ):
            wall, logical = hlc
            norm = (
                fast[1](body)
                if type(wall) is int and type(logical) is int and 0 <= wall <= INT64_MAX and 0 <= logical <= INT64_MAX
                else None
            )
            if norm is not None:
                seq = self._seq + 1
                payload = self._packer.pack(
                    [VERSION, self.swarm, self.sender, receiver, int(kind), round, self.epoch, seq, wall, logical, norm]
                )
                mac = self._mac.copy()
                mac.update(payload)
                frame: bytes = mac.digest() + payload
                if len(frame) <= MAX_FRAME:
                    self._seq = seq
                    return frame
        return self._seal(receiver, kind, round, hlc, body)

    def _seal(self, receiver: int, kind: MsgKind, round: int, hlc: Hlc, body: Mapping[str, Any]) -> bytes:
        """The reference: every check of the module docstring, in order, each refusal worded."""
        if isinstance(kind, bool) or not isinstance(kind, int) or int(kind) not in _KIND_VALUES:
            raise ValueError(f"kind: {short_repr(kind)} is not a MsgKind")
        kind = MsgKind(int(kind))
        if not _sender_may(kind, self.sender):
            raise ValueError(f"sender {self.sender} may not send {kind.name}")
        try:
            receiver = check_int(receiver, "receiver", OPERATOR, INT64_MAX)
            if not _receiver_may(kind, receiver):
                raise SchemaError("receiver", f"{receiver} may not receive {kind.name}")
            round = _ref(round, "round")
            if not isinstance(hlc, tuple):
                raise SchemaError("hlc", f"expected an Hlc, got {type(hlc).__name__}")
            wall, logical = _hlc_pair(hlc, "hlc")
            norm = _check_body(kind, body)
        except SchemaError as e:
            raise ValueError(str(e)) from None
        if self._seq >= U64_MAX:
            raise ValueError(f"seq exhausted for epoch {self.epoch}: start a new epoch")
        seq = self._seq + 1
        payload: bytes = msgpack.packb(
            [VERSION, self.swarm, self.sender, receiver, int(kind), round, self.epoch, seq, wall, logical, norm],
            use_bin_type=True,
        )
        mac = self._mac.copy()
        mac.update(payload)
        sealed: bytes = mac.digest() + payload
        if len(sealed) > MAX_FRAME:
            raise ValueError(f"body: the frame would be {len(sealed)} bytes, more than MAX_FRAME={MAX_FRAME}")
        self._seq = seq
        return sealed


# --------------------------------------------------------------------------- opening


def strict_pairs(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
    """msgpack ``object_pairs_hook``: a map with a repeated key is malformed."""
    d = dict(pairs)
    if len(d) != len(pairs):
        raise ValueError("duplicate map key")
    return d


def no_ext(code: int, data: bytes) -> Any:
    """msgpack ``ext_hook``: no extension types on the wire."""
    raise ValueError(f"ext type {code} is not allowed")


_UNPACK_LIMITS: dict[str, Any] = {
    "use_list": False,
    "raw": False,
    "strict_map_key": True,
    "object_pairs_hook": strict_pairs,
    "ext_hook": no_ext,
    "max_str_len": 4 * TEXT_MAX,  # the longest str (a verdict's text) in UTF-8
    "max_bin_len": 0,  # no field is binary
    "max_array_len": PATH_LEAVES_MAX,
    "max_map_len": 2 * FAULT_ARGS_MAX,
    "max_ext_len": 0,
}


class _Window:
    """The replay window of one sender's current epoch: ``bits`` bit i is seq ``highest - i``."""

    __slots__ = ("bits", "epoch", "highest")

    def __init__(self, epoch: int, highest: int) -> None:
        self.epoch = epoch
        self.highest = highest
        self.bits = 1


def unseal(
    frame: object,
    mac: Any,
    *,
    max_frame: int,
    limits: Mapping[str, Any],
    reject: Callable[[str, str], Exception],
) -> object:
    """Check a ``mac + payload`` frame's size and MAC (under the keyed ``mac`` template), then unpack
    its payload with bounded msgpack ``limits``; anything wrong raises ``reject(reason, detail)``.

    Shared by the protocol envelope and the world's messages: the MAC is checked before any
    untrusted byte is parsed.
    """
    if isinstance(frame, memoryview):
        if frame.nbytes > max_frame:
            raise reject("oversize", f"{frame.nbytes} bytes, at most {max_frame}")
        frame = frame.tobytes()
    if not isinstance(frame, bytes | bytearray):
        raise reject("malformed", f"a frame is bytes, got {type(frame).__name__}")
    if len(frame) > max_frame:
        raise reject("oversize", f"{len(frame)} bytes, at most {max_frame}")
    if len(frame) <= MAC_BYTES:
        raise reject("short", f"{len(frame)} bytes, no payload after the {MAC_BYTES}-byte MAC")
    view = memoryview(frame)
    payload = view[MAC_BYTES:]
    check = mac.copy()
    check.update(payload)
    if not hmac.compare_digest(check.digest(), view[:MAC_BYTES]):
        raise reject("bad-mac", "the MAC does not match the payload (wrong key or altered frame)")
    try:
        return msgpack.unpackb(payload, **limits)
    except Exception as e:  # msgpack raises ValueError subclasses, UnicodeDecodeError, TypeError, ...
        raise reject("malformed", f"not bounded msgpack ({type(e).__name__})") from None


class Opener:
    """Authenticates, decodes and de-duplicates the frames of one swarm; see the module docstring."""

    def __init__(
        self,
        key: bytes,
        swarm: str,
        robots: int,
        *,
        window: int = 4096,
        now_ns: Callable[[], int] | None = None,
        max_skew_ns: int = 5_000_000_000,
    ) -> None:
        self._mac = mac_template(_check_key(key), DOMAIN)
        self.swarm = _check_swarm(swarm)
        if isinstance(robots, bool) or not isinstance(robots, int) or robots < 1:
            raise ValueError(f"robots must be an int >= 1, got {robots!r}")
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        if max_skew_ns < 0:
            raise ValueError(f"max_skew_ns must be >= 0, got {max_skew_ns!r}")
        self.robots = robots
        self.window = window
        self._mask = (1 << window) - 1
        self._now_ns = now_ns
        self.max_skew_ns = max_skew_ns
        self._senders: dict[int, _Window] = {}
        self.rejected: collections.Counter[str] = collections.Counter()
        self.accepted = 0
        self.floor_ns = 0  # frames stamped below it may predate this incarnation: replays (see resume)
        self.horizon_ns = 0  # every frame accepted so far, by any incarnation, was stamped below it
        self.lease_ns = 1
        self._reserve: Callable[[int], None] | None = None

    def resume(self, floor_ns: int, horizon_ns: int, lease_ns: int, reserve: Callable[[int], None]) -> None:
        """Refuse what may predate this incarnation, and keep durable what a later one must refuse.

        ``horizon_ns`` is the horizon the durable record holds (0: none); ``floor_ns`` must be at
        least that.  Before a frame stamped at or above the horizon is accepted, ``reserve(h)`` is
        called with the new horizon ``h = wall + lease_ns`` and must have made it durable when it
        returns (if it raises, the frame is not accepted and the exception propagates).  See the
        module docstring for why this is sound.
        """
        if floor_ns < horizon_ns:
            raise ValueError(f"floor_ns {floor_ns} is below the durable horizon {horizon_ns}: replays would pass")
        if lease_ns < 1:
            raise ValueError(f"lease_ns must be >= 1, got {lease_ns!r}")
        self.floor_ns = floor_ns
        self.horizon_ns = horizon_ns
        self.lease_ns = lease_ns
        self._reserve = reserve

    def open(self, frame: bytes) -> Envelope:
        """The envelope in ``frame``; raises :class:`Rejected` (and nothing else) for any input.

        (Except what the ``reserve`` callback of :meth:`resume` raises: the durable store failing.)
        """
        try:
            env = self._open(frame)
        except Rejected as r:
            self.rejected[r.reason] += 1
            raise
        self.accepted += 1
        return env

    def _known(self, who: int) -> bool:
        return 0 <= who < self.robots or who in (SUPERVISOR, OPERATOR)

    def _open(self, frame: object) -> Envelope:
        obj = unseal(frame, self._mac, max_frame=MAX_FRAME, limits=_UNPACK_LIMITS, reject=Rejected)
        return self._envelope(obj)

    def _envelope(self, obj: object) -> Envelope:
        if type(obj) is tuple and len(obj) == _FIELDS:  # the fast path (see "fast checks"), else the reference
            version, swarm, sender, receiver, kind, rnd, epoch, seq, wall, logical, body = obj
            fast = _FAST.get(kind) if type(kind) is int else None
            if (
                fast is not None
                and type(version) is int
                and version == VERSION
                and type(swarm) is str
                and swarm == self.swarm
                and type(sender) is int
                and type(receiver) is int
                and type(rnd) is int
                and type(epoch) is int
                and type(seq) is int
                and type(wall) is int
                and type(logical) is int
                and type(body) is dict
                and 0 <= sender < self.robots
                and (receiver in (SUPERVISOR, BROADCAST) if fast[2] else BROADCAST <= receiver < self.robots)
                and -1 <= rnd <= INT64_MAX
                and 0 <= epoch <= U64_MAX
                and 1 <= seq <= U64_MAX
                and 0 <= wall <= INT64_MAX
                and 0 <= logical <= INT64_MAX
            ):
                norm = fast[1](body)
                if norm is not None:
                    self._fresh(sender, epoch, seq, wall)
                    return Envelope(self.swarm, sender, receiver, fast[0], rnd, epoch, seq, Hlc(wall, logical), norm)
        return self._reference_envelope(obj)

    def _reference_envelope(self, obj: object) -> Envelope:
        if type(obj) is not tuple or not obj:
            raise Rejected("malformed", f"the payload is not a non-empty array but {type(obj).__name__}")
        if type(obj[0]) is not int:
            raise Rejected("malformed", f"the version is not an int but {type(obj[0]).__name__}")
        if obj[0] != VERSION:
            raise Rejected("bad-version", f"version {short_repr(obj[0])}, expected {VERSION}")
        if len(obj) != _FIELDS:
            raise Rejected("malformed", f"{len(obj)} fields, expected {_FIELDS}")
        _, swarm, sender, receiver, kind, rnd, epoch, seq, wall, logical, body = obj
        if type(swarm) is not str:
            raise Rejected("malformed", f"swarm is not a str but {type(swarm).__name__}")
        for name, v in (
            ("sender", sender),
            ("receiver", receiver),
            ("kind", kind),
            ("round", rnd),
            ("epoch", epoch),
            ("seq", seq),
            ("hlc.wall", wall),
            ("hlc.logical", logical),
        ):
            if type(v) is not int:
                raise Rejected("malformed", f"{name} is not an int but {type(v).__name__}")
        if type(body) is not dict:
            raise Rejected("malformed", f"body is not a map but {type(body).__name__}")
        if swarm != self.swarm:
            raise Rejected("wrong-swarm", f"swarm {short_repr(swarm)}, expected {self.swarm!r}")
        if not self._known(sender):
            raise Rejected(
                "bad-sender", f"sender {short_repr(sender)} is no robot of {self.robots}, supervisor or operator"
            )
        if not (self._known(receiver) or receiver == BROADCAST):
            raise Rejected("bad-receiver", f"receiver {short_repr(receiver)} is unknown")
        if kind not in _KIND_VALUES:
            raise Rejected("unknown-kind", f"kind {short_repr(kind)}")
        mkind = MsgKind(kind)
        if not _sender_may(mkind, sender):
            raise Rejected("bad-sender", f"sender {sender} may not send {mkind.name}")
        if not _receiver_may(mkind, receiver):
            raise Rejected("bad-receiver", f"receiver {receiver} may not receive {mkind.name}")
        for name, v, lo, hi in (
            ("round", rnd, -1, INT64_MAX),
            ("epoch", epoch, 0, U64_MAX),
            ("seq", seq, 1, U64_MAX),
            ("hlc.wall", wall, 0, INT64_MAX),
            ("hlc.logical", logical, 0, INT64_MAX),
        ):
            if not lo <= v <= hi:
                raise Rejected("malformed", f"{name} {short_repr(v)} is out of range {lo}..{hi}")
        try:
            norm = _check_body(mkind, body)
        except SchemaError as e:
            raise Rejected("bad-body", f"{mkind.name} {e}") from None
        self._fresh(sender, epoch, seq, wall)
        return Envelope(self.swarm, sender, receiver, mkind, rnd, epoch, seq, Hlc(wall, logical), norm)

    def _fresh(self, sender: int, epoch: int, seq: int, wall: int) -> None:
        """Check epoch, replay window and clock; record the frame only if all pass."""
        w = self._senders.get(sender)
        if w is not None and epoch < w.epoch:
            raise Rejected("stale-epoch", f"sender {sender} epoch {epoch} is below its epoch {w.epoch}")
        same_epoch = w is not None and epoch == w.epoch
        if w is not None and same_epoch and seq <= w.highest:
            offset = w.highest - seq
            if offset >= self.window:
                raise Rejected("replay", f"sender {sender} seq {seq} is older than the window ({self.window})")
            if (w.bits >> offset) & 1:
                raise Rejected("replay", f"sender {sender} seq {seq} was seen before")
        if wall < self.floor_ns:
            raise Rejected(
                "replay",
                f"sender {sender} seq {seq} is stamped {self.floor_ns - wall} ns before this incarnation's floor: "
                "it may have been accepted before the restart",
            )
        if self._now_ns is not None:
            ahead = wall - self._now_ns()
            if ahead > self.max_skew_ns:
                raise Rejected("future-timestamp", f"hlc wall is {ahead} ns ahead (max {self.max_skew_ns})")
        if wall >= self.horizon_ns and self._reserve is not None:
            horizon = wall + self.lease_ns
            self._reserve(horizon)  # durable before the frame counts as accepted
            self.horizon_ns = horizon
        if w is None or not same_epoch:
            self._senders[sender] = _Window(epoch, seq)
        elif seq > w.highest:
            shift = seq - w.highest
            w.bits = 1 if shift >= self.window else ((w.bits << shift) | 1) & self._mask
            w.highest = seq
        else:
            w.bits |= 1 << (w.highest - seq)


# --------------------------------------------------------------------------- keys


_KEY_FILE_MAX = 4096


def generate_key(rng: random.Random | None = None) -> bytes:
    """A fresh key: from ``rng`` (seeded, for tests and simulations) or from :func:`os.urandom`."""
    return rng.randbytes(KEY_BYTES) if rng is not None else os.urandom(KEY_BYTES)


def _parse_key(text: str, where: str) -> bytes:
    hex_text = "".join(text.split())
    if not hex_text:
        raise UsageError(f"{where}: the key is empty; expected {2 * KEY_BYTES} hex digits")
    try:
        key = bytes.fromhex(hex_text)
    except ValueError:
        raise UsageError(f"{where}: the key is not hex text; expected {2 * KEY_BYTES} hex digits") from None
    if len(key) != KEY_BYTES:
        raise UsageError(f"{where}: the key is {len(key)} bytes, expected {KEY_BYTES} ({2 * KEY_BYTES} hex digits)")
    return key


def load_key(path: str | os.PathLike[str] | None, env: Mapping[str, str]) -> bytes:
    """The swarm key: hex text in the file ``path`` if given, else in ``env[SWARMRT_KEY]``.

    Raises :class:`UsageError` naming the file or variable and what is wrong; the key is never echoed.
    """
    if path is not None:
        where = f"key file {os.fspath(path)!r}"
        try:
            with open(path, encoding="ascii", errors="strict") as f:
                text = f.read(_KEY_FILE_MAX + 1)
        except FileNotFoundError:
            raise UsageError(f"{where}: no such file") from None
        except IsADirectoryError:
            raise UsageError(f"{where}: is a directory") from None
        except PermissionError:
            raise UsageError(f"{where}: permission denied") from None
        except UnicodeDecodeError:
            raise UsageError(f"{where}: the key is not hex text; expected {2 * KEY_BYTES} hex digits") from None
        except OSError as e:
            raise UsageError(f"{where}: cannot read it ({e.strerror})") from None
        if len(text) > _KEY_FILE_MAX:
            raise UsageError(f"{where}: more than {_KEY_FILE_MAX} characters; expected {2 * KEY_BYTES} hex digits")
        return _parse_key(text, where)
    value = env.get(KEY_ENV)
    if value is None:
        raise UsageError(f"no swarm key: give a key file or set the environment variable {KEY_ENV}")
    return _parse_key(value, f"environment variable {KEY_ENV}")


def write_key(path: str | os.PathLike[str], key: bytes) -> None:
    """Write ``key`` as hex text to ``path``, readable by its owner only (mode 0600)."""
    _check_key(key)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.fchmod(fd, 0o600)
            os.write(fd, (key.hex() + "\n").encode("ascii"))
        finally:
            os.close(fd)
    except OSError as e:
        raise UsageError(f"key file {os.fspath(path)!r}: cannot write it ({e.strerror})") from None
