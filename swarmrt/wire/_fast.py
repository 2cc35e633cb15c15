"""The fast checks of the kinds on a consensus round's path, a short cut through :mod:`swarmrt.wire._schema`.

The checks of :mod:`swarmrt.wire._schema` are the reference: they word every refusal.  The kinds on
a consensus round's path (the consensus kinds, PLAIN and TRANSITION) also have a fast check, written
as flat type and range tests.  It accepts a body only when every part of it is already of its exact
normal type (``type(v) is int``, not a subclass; a float where the reference wants a float; an ASCII
str), so that the reference would accept it and return it unchanged (arrays as tuples, which msgpack
packs as it packs lists), in the schema's key order.  On anything else it answers None and the
reference decides: fast accepted => reference accepted, and every refusal keeps its reason and its
words.  ``tests/test_perf_messages.py`` checks the two against each other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from swarmrt.core.consensus import Kind
from swarmrt.wire._envelope import (
    CONSENSUS_KINDS,
    INT64_MAX,
    INT64_MIN,
    NAME_MAX,
    PATH_DEPTH_MAX,
    PATH_LEAVES_MAX,
    PATH_STR_MAX,
)
from swarmrt.wire._schema import CONSENSUS_SCHEMA, SCHEMAS

__all__ = [
    "FAST",
]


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


_CONSENSUS_KEYS = tuple(CONSENSUS_SCHEMA)
_TRANSITION_KEYS = tuple(SCHEMAS[Kind.TRANSITION])
_PLAIN_KEYS = tuple(SCHEMAS[Kind.PLAIN])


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
FAST: dict[int, tuple[Kind, _FastBody, bool]] = {
    **{int(k): (k, _fast_consensus, False) for k in CONSENSUS_KINDS},
    int(Kind.PLAIN): (Kind.PLAIN, _fast_plain, False),
    int(Kind.TRANSITION): (Kind.TRANSITION, _fast_transition, True),
}
