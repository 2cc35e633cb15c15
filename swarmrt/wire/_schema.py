"""The reference checks of every field and body: each refusal worded, naming the key path.

They are the rules of :mod:`swarmrt.wire` (types, ranges and sizes, and who may send or receive
each kind); :mod:`swarmrt.wire._fast` takes a short cut through them for the common kinds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from typing import Any

from swarmrt.core.consensus import Kind
from swarmrt.core.errors import UsageError
from swarmrt.wire._envelope import (
    BROADCAST,
    CONSENSUS_KINDS,
    FAULT_ARGS_MAX,
    FAULT_STR_MAX,
    INT64_MAX,
    INT64_MIN,
    NAME_MAX,
    OPERATOR,
    PATH_DEPTH_MAX,
    PATH_LEAVES_MAX,
    PATH_STR_MAX,
    SUPERVISOR,
    TEXT_MAX,
    VERDICT_ROBOTS_MAX,
)

__all__ = [
    "CONSENSUS_SCHEMA",
    "SCHEMAS",
    "SchemaError",
    "check_body",
    "check_hlc_pair",
    "check_int",
    "check_ref",
    "check_swarm",
    "receiver_may",
    "sender_may",
    "short_repr",
]


_SWARM_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")


class SchemaError(Exception):
    """A value that does not fit its schema, at ``path`` (a key path, e.g. ``body.ballot[1]``); ``message`` says why."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}")


def short_repr(value: object, limit: int = 60) -> str:
    """The repr of ``value``, cut to ``limit`` characters: an untrusted value quoted in an error stays short."""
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


def check_ref(v: object, where: str) -> int:
    """``v`` as a robot, a round or a ballot part: an int >= 0, or -1 for none; else :class:`SchemaError`."""
    return check_int(v, where, -1)


def _count(v: object, where: str) -> int:
    return check_int(v, where, 0)


def check_hlc_pair(v: object, where: str) -> tuple[int, int]:
    """``v`` as an HLC ``(wall, logical)``: an array of two ints >= 0; else :class:`SchemaError` at ``where``."""
    return _pair(v, where, 0)


def _opt_hlc_pair(v: object, where: str) -> tuple[int, int] | None:
    return None if v is None else check_hlc_pair(v, where)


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


CONSENSUS_SCHEMA: dict[str, _Check] = {
    "ballot": _ballot,
    "master": check_ref,
    "path": _pathvalue,
    "extra_ballot": _ballot,
    "last_round": check_ref,
    "last_master": check_ref,
    "restarted": _bool,
}

SCHEMAS: dict[Kind, dict[str, _Check]] = {
    **{k: CONSENSUS_SCHEMA for k in CONSENSUS_KINDS},
    Kind.PLAIN: {"channel": _name, "data": _pathvalue},
    Kind.TRANSITION: {
        "src": _name,
        "dst": _name,
        "label": _name,
        "master": check_ref,
        "path": _pathvalue,
        "restarts": _count,
        "step": _count,
    },
    Kind.CLOCK: {"restarts": _count, "step": _count},
    Kind.VERDICT: {
        "verdict": _name,
        "text": lambda v, w: _str(v, w, 0, TEXT_MAX),
        "robots": _robots,
        "round": check_ref,
        "start": check_hlc_pair,
        "end": _opt_hlc_pair,
    },
    Kind.FAULT: {"action": _name, "args": _fault_args},
    Kind.STATS: {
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


def check_body(kind: Kind, body: object) -> dict[str, Any]:
    """The normalised body (arrays as tuples, plain dicts), or :class:`SchemaError` naming the key path."""
    if not isinstance(body, Mapping):
        raise SchemaError("body", f"expected a map, got {type(body).__name__}")
    schema = SCHEMAS[kind]
    for key in body:
        if key not in schema:
            raise SchemaError("body", f"unknown key {short_repr(key)} for {kind.name}")
    out: dict[str, Any] = {}
    for key, check in schema.items():
        if key not in body:
            raise SchemaError("body", f"missing key {key!r} for {kind.name}")
        out[key] = check(body[key], f"body.{key}")
    return out


def _robot_kind(kind: Kind) -> bool:
    return kind in CONSENSUS_KINDS or kind in (Kind.PLAIN, Kind.TRANSITION, Kind.CLOCK, Kind.STATS)


def sender_may(kind: Kind, sender: int) -> bool:
    """Whether ``sender`` may send ``kind``: robots the robot kinds, the supervisor VERDICT, either FAULT."""
    if _robot_kind(kind):
        return sender >= 0
    if kind is Kind.VERDICT:
        return sender == SUPERVISOR
    return sender in (OPERATOR, SUPERVISOR)  # FAULT


def receiver_may(kind: Kind, receiver: int) -> bool:
    """Whether ``receiver`` may receive ``kind``: TRANSITION, CLOCK and STATS go to the supervisor or to all,
    the other robot kinds to a robot or to all, VERDICT and FAULT to anyone."""
    if kind in (Kind.TRANSITION, Kind.CLOCK, Kind.STATS):
        return receiver in (SUPERVISOR, BROADCAST)
    if _robot_kind(kind):
        return receiver >= 0 or receiver == BROADCAST
    return True


def check_swarm(swarm: object) -> str:
    """``swarm`` as a swarm id (1..64 characters of ``[A-Za-z0-9_-]``), else :class:`UsageError`."""
    if not isinstance(swarm, str) or not _SWARM_RE.fullmatch(swarm):
        raise UsageError(f"swarm id {short_repr(swarm)}: expected 1..64 characters of A-Z, a-z, 0-9, '_' and '-'")
    return swarm
