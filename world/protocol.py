"""The world server's messages over Zenoh: sealed with HMAC-SHA256 like swarmrt's, strictly decoded.

Keys, relative to ``swarm/<id>/`` (see :mod:`swarmrt.core.transport`):

=======================  =====================================================================
``world/state``          every pose, the target, the episode and the sim time (RELIABLE), at camera_hz
``world/frame/<n>``      robot n's camera frame, JPEG (BEST_EFFORT), at camera_hz
``world/topdown``        the arena from above, JPEG (BEST_EFFORT), about 5 Hz
``world/cmd/<n>``        robot n's actuator command, from robot n
``world/alive``          the world server's liveliness token
=======================  =====================================================================

A *frame* (at most :data:`MAX_FRAME` bytes)::

    frame   = mac (32 bytes) + payload
    mac     = HMAC-SHA256(key, b"swarmrt-world/1" + payload)
    payload = msgpack [1, swarm, kind, sender, seq, t_ns, body]

``kind`` is ``"state"``, ``"frame"`` or ``"topdown"`` (sender :data:`WORLD`, -4) or
``"cmd"`` (sender a robot ``0..k-1``); ``seq`` is the sender's counter (int64, > 0);
``t_ns`` the sender's wall clock in ns since the epoch.  Bodies are exactly:

* ``state``: ``{"time": float >= 0, "step": int >= 0, "episode": int >= 0,
  "robots": [[x, y, th]] * k, "target": [x, y, th], "decoys": [[x, y, th]] (<= 32), "in_goal": bool}``
* ``cmd``: ``{"kind": "diff" | "omni", "a": float, "b": float, "c": float}`` (each finite, ``|v| <= 1000``)
* ``frame``: ``{"robot": int 0..k-1, "step": int >= 0, "jpeg": bytes}`` (a JPEG, <= 60000 bytes)
* ``topdown``: ``{"step": int >= 0, "jpeg": bytes}`` (a JPEG, <= 60000 bytes)

Floats are floats (an int is no float, a bool no int), all finite, poses within
:data:`COORD_MAX` metres.  Arrays decode as tuples.

Freshness: a sender's ``seq`` must grow within each *stream* -- one per kind, and one
per robot for frames -- so a replayed or reordered frame is refused, while frames of
one sender on different keys (reliable state, best-effort pictures) may overtake
each other on the wire.  A process that may restart should start its counter high
(:class:`WorldSealer` does by default: its first seq is its wall clock's reading in
ns), so a restarted server's or robot's frames are fresh to long-lived receivers.

:meth:`WorldOpener.open` raises :class:`WorldRejected` (and nothing else) with the
first reason that applies (:data:`REASONS`): ``oversize``, ``short``, ``bad-mac``
(checked before any parsing), ``malformed``, ``bad-version``, ``wrong-swarm``,
``unknown-kind``, ``bad-sender`` (unknown, or not allowed that kind), ``bad-body``,
``wrong-key`` (the frame arrived on a key that is not its own: a command of robot 1 on
``world/cmd/0``), ``replay``, and -- when the opener has a clock (``now_ns``) --
``stale`` (``t_ns`` more than ``max_skew_ns`` old: a replay a fresh opener, e.g.
a restarted server, would otherwise take) and ``future-timestamp`` (that far ahead).  A rejected frame changes
nothing that is accepted later.  :class:`WorldSealer` checks its input with the same
rules and raises :class:`~swarmrt.core.errors.UsageError` (a ``ValueError``) naming the field.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack

from swarmrt.core.errors import UsageError
from swarmrt.core.transport import parse_robot_id
from swarmrt.wire import Rejected, SchemaError, check_int, no_ext, short_repr, strict_pairs, unseal
from world.scene import Command, Pose

__all__ = [
    "DOMAIN",
    "KINDS",
    "MAX_DECOYS",
    "MAX_FRAME",
    "MAX_JPEG",
    "REASONS",
    "VERSION",
    "WORLD",
    "WorldMsg",
    "WorldOpener",
    "WorldRejected",
    "WorldSealer",
    "command_body",
    "command_of",
    "wkeys",
]

VERSION = 1
DOMAIN = b"swarmrt-world/1"
MAX_FRAME = 65536
MAX_JPEG = 60000
MAX_DECOYS = 32
MAX_ROBOTS = 1024
COORD_MAX = 1e4  # m; no pose is further out than this
CMD_MAX = 1e3  # |a|, |b|, |c| of a command (the world clamps them far lower)
INT64_MAX = 2**63 - 1
WORLD = -4  # the world server's sender id

KINDS: tuple[str, ...] = ("state", "frame", "topdown", "cmd")
REASONS: tuple[str, ...] = (
    "oversize",
    "short",
    "bad-mac",
    "malformed",
    "bad-version",
    "wrong-swarm",
    "unknown-kind",
    "bad-sender",
    "bad-body",
    "wrong-key",
    "replay",
    "stale",
    "future-timestamp",
)

_SWARM_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_FIELDS = 7
_JPEG_SOI = b"\xff\xd8"


class wkeys:  # a namespace of key builders, relative to swarm/<id>/
    """The world's keys (see the module docstring), relative to ``swarm/<id>/``: constants and builders."""

    STATE = "world/state"
    TOPDOWN = "world/topdown"
    ALIVE = "world/alive"
    ALL_CMD = "world/cmd/*"
    ALL_FRAMES = "world/frame/*"

    @staticmethod
    def frame(robot: int) -> str:
        """Where robot ``robot``'s camera frames go."""
        return f"world/frame/{robot}"

    @staticmethod
    def cmd(robot: int) -> str:
        """Where robot ``robot`` sends its actuator commands."""
        return f"world/cmd/{robot}"

    @staticmethod
    def robot_of(key: str) -> int | None:
        """n in ``world/cmd/<n>`` or ``world/frame/<n>``, else None (strictly, as every key anyone may choose)."""
        parts = key.split("/")
        if len(parts) == 3 and parts[0] == "world" and parts[1] in ("cmd", "frame"):
            return parse_robot_id(parts[2])
        return None


@dataclass(frozen=True)
class WorldMsg:
    """A decoded world message; ``body`` is validated and normalised for ``kind``."""

    kind: str
    sender: int  # WORLD (-4) or a robot id
    seq: int  # the sender's counter, growing in each stream
    t_ns: int  # the sender's wall clock when it sealed the message, ns since the epoch
    body: Mapping[str, Any]

    def key(self) -> str:
        """The key this message belongs on."""
        return _key_of(self.kind, self.sender, self.body)


class WorldRejected(Rejected):
    """A frame :class:`WorldOpener` refuses; ``reason`` is one of :data:`REASONS` (the world's)."""

    reasons = REASONS


# ------------------------------------------------------------------------------------------ validation


def _float(v: object, where: str, bound: float) -> float:
    if type(v) is float and -bound <= v <= bound:  # the common case, first (NaN fails the comparison)
        return v
    if type(v) is not float:
        raise SchemaError(where, f"expected a float, got {type(v).__name__}")
    if not math.isfinite(v) or abs(v) > bound:
        raise SchemaError(where, f"{v!r} is not a finite float within +-{bound:g}")
    return v


def _pose_ok(v: object) -> bool:
    """Whether ``v`` is a valid pose: the test of :func:`_pose`, without naming what fails (it runs on every pose)."""
    if type(v) is not tuple or len(v) != 3:
        return False
    x, y, th = v
    return (
        type(x) is float
        and type(y) is float
        and type(th) is float
        and -COORD_MAX <= x <= COORD_MAX
        and -COORD_MAX <= y <= COORD_MAX
        and -10.0 <= th <= 10.0
    )


def _pose(v: object, where: str) -> Pose:
    if _pose_ok(v):
        return v  # type: ignore[return-value]  # a tuple of three floats, checked
    if type(v) is not tuple or len(v) != 3:
        raise SchemaError(where, f"expected [x, y, theta], got {short_repr(v)}")
    return (
        _float(v[0], f"{where}[0]", COORD_MAX),
        _float(v[1], f"{where}[1]", COORD_MAX),
        _float(v[2], f"{where}[2]", 10.0),
    )


def _poses(v: object, where: str, lo: int, hi: int) -> tuple[Pose, ...]:
    if type(v) is not tuple:
        raise SchemaError(where, f"expected an array of poses, got {type(v).__name__}")
    if not lo <= len(v) <= hi:
        raise SchemaError(
            where, f"{len(v)} poses, expected {lo}..{hi}" if lo != hi else f"{len(v)} poses, expected {lo}"
        )
    return tuple(p if _pose_ok(p) else _pose(p, f"{where}[{i}]") for i, p in enumerate(v))


def _jpeg(v: object, where: str) -> bytes:
    if type(v) is not bytes:
        raise SchemaError(where, f"expected bytes, got {type(v).__name__}")
    if not 2 < len(v) <= MAX_JPEG:
        raise SchemaError(where, f"{len(v)} bytes, expected 3..{MAX_JPEG}")
    if not v.startswith(_JPEG_SOI):
        raise SchemaError(where, "not a JPEG (no start-of-image marker)")
    return v


def _fields(body: object, kind: str, names: tuple[str, ...]) -> Mapping[Any, Any]:
    if not isinstance(body, Mapping):
        raise SchemaError("body", f"expected a map, got {type(body).__name__}")
    for key in body:
        if key not in names:
            raise SchemaError("body", f"unknown key {short_repr(key)} for {kind}")
    for key in names:
        if key not in body:
            raise SchemaError("body", f"missing key {key!r} for {kind}")
    return body


def _check_body(kind: str, body: object, robots: int) -> dict[str, Any]:
    if kind == "state":
        b = _fields(body, kind, ("time", "step", "episode", "robots", "target", "decoys", "in_goal"))
        if type(b["in_goal"]) is not bool:
            raise SchemaError("body.in_goal", f"expected a bool, got {type(b['in_goal']).__name__}")
        t = _float(b["time"], "body.time", 1e12)
        if t < 0:
            raise SchemaError("body.time", f"{t!r} is negative")
        return {
            "time": t,
            "step": check_int(b["step"], "body.step", 0),
            "episode": check_int(b["episode"], "body.episode", 0),
            "robots": _poses(b["robots"], "body.robots", robots, robots),
            "target": _pose(b["target"], "body.target"),
            "decoys": _poses(b["decoys"], "body.decoys", 0, MAX_DECOYS),
            "in_goal": b["in_goal"],
        }
    if kind == "cmd":
        b = _fields(body, kind, ("kind", "a", "b", "c"))
        if type(b["kind"]) is not str or b["kind"] not in ("diff", "omni"):
            raise SchemaError("body.kind", f"expected 'diff' or 'omni', got {short_repr(b['kind'])}")
        return {"kind": b["kind"], **{n: _float(b[n], f"body.{n}", CMD_MAX) for n in ("a", "b", "c")}}
    if kind == "frame":
        b = _fields(body, kind, ("robot", "step", "jpeg"))
        return {
            "robot": check_int(b["robot"], "body.robot", 0, robots - 1),
            "step": check_int(b["step"], "body.step", 0),
            "jpeg": _jpeg(b["jpeg"], "body.jpeg"),
        }
    b = _fields(body, kind, ("step", "jpeg"))  # topdown
    return {"step": check_int(b["step"], "body.step", 0), "jpeg": _jpeg(b["jpeg"], "body.jpeg")}


def _key_of(kind: str, sender: int, body: Mapping[str, Any]) -> str:
    if kind == "state":
        return wkeys.STATE
    if kind == "topdown":
        return wkeys.TOPDOWN
    if kind == "frame":
        return wkeys.frame(int(body["robot"]))
    return wkeys.cmd(sender)


def _stream(kind: str, body: Mapping[str, Any]) -> str:
    return f"frame/{body['robot']}" if kind == "frame" else kind


def _sender_may(kind: str, sender: int, robots: int) -> bool:
    return 0 <= sender < robots if kind == "cmd" else sender == WORLD


def _check_swarm(swarm: object) -> str:
    if not isinstance(swarm, str) or not _SWARM_RE.fullmatch(swarm):
        raise UsageError(f"swarm id {short_repr(swarm)}: expected 1..64 characters of A-Z, a-z, 0-9, '_' and '-'")
    return swarm


def _check_key(key: object, where: str) -> bytes:
    if not isinstance(key, bytes | bytearray) or len(key) != 32:
        raise UsageError(f"{where}: the key must be 32 bytes")
    return bytes(key)


def _as_float(v: object, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise UsageError(f"{where}: expected a number, found {short_repr(v)}")
    return float(v)


def command_body(cmd: Command) -> dict[str, Any]:
    """The body of a ``cmd`` message for ``cmd``."""
    if not isinstance(cmd, Command):
        raise UsageError(f"command_body: expected a Command, found {type(cmd).__name__}")
    return {"kind": cmd.kind, **{n: _as_float(getattr(cmd, n), f"Command.{n}") for n in ("a", "b", "c")}}


def command_of(msg: WorldMsg) -> Command:
    """The :class:`Command` a decoded ``cmd`` message carries."""
    if msg.kind != "cmd":
        raise UsageError(f"command_of: a {msg.kind!r} message carries no command")
    b = msg.body
    return Command(b["kind"], b["a"], b["b"], b["c"])


_FLOAT_KEYS = frozenset({"time", "a", "b", "c"})


def _coerce(kind: str, body: Mapping[str, Any]) -> dict[str, Any]:
    """Accept ints for float fields and lists for arrays on the sealing side (never bools)."""
    if not isinstance(body, Mapping):
        raise UsageError(f"{kind} body: expected a map, found {type(body).__name__}")
    out: dict[str, Any] = {}
    for key, v in body.items():
        if key in _FLOAT_KEYS and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        elif key in ("robots", "decoys") and isinstance(v, list | tuple):
            v = tuple(
                tuple(x if type(x) is float else _num(x) for x in p) if isinstance(p, list | tuple) else p for p in v
            )
        elif key == "target" and isinstance(v, list | tuple):
            v = tuple(x if type(x) is float else _num(x) for x in v)
        elif key == "jpeg" and isinstance(v, bytearray | memoryview):
            v = bytes(v)
        out[key] = v
    return out


def _num(x: Any) -> Any:
    return float(x) if isinstance(x, int) and not isinstance(x, bool) else x


# ------------------------------------------------------------------------------------------ sealing


class WorldSealer:
    """Seals one sender's world messages, numbering them ``first_seq``, ``first_seq + 1``, ...

    ``key`` is the swarm's shared secret, ``swarm`` its id, ``sender`` WORLD or a robot id.
    ``now_ns`` is the sender's wall clock (ns since the epoch): the default ``t_ns`` of
    :meth:`seal`, and the default ``first_seq`` (its reading now), so a restarted
    sender's frames are fresh to receivers that saw its previous life.  Tests pass a
    fake clock or an explicit ``first_seq``.
    """

    def __init__(
        self,
        key: bytes,
        swarm: str,
        sender: int,
        *,
        first_seq: int | None = None,
        now_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self._mac = hmac.new(_check_key(key, "WorldSealer"), DOMAIN, hashlib.sha256)
        self.swarm = _check_swarm(swarm)
        if isinstance(sender, bool) or not isinstance(sender, int) or not (sender == WORLD or 0 <= sender < MAX_ROBOTS):
            raise UsageError(
                f"WorldSealer sender {short_repr(sender)}: expected a robot id 0..{MAX_ROBOTS - 1} or WORLD (-4)"
            )
        self._now_ns = now_ns
        if first_seq is None:
            first_seq = max(1, now_ns())
        if isinstance(first_seq, bool) or not isinstance(first_seq, int) or not 1 <= first_seq < INT64_MAX // 2:
            raise UsageError(f"WorldSealer first_seq {short_repr(first_seq)}: expected an int in 1..2**62")
        self.sender = sender
        self._seq = first_seq - 1

    @property
    def seq(self) -> int:
        """The seq of the last frame sealed (``first_seq - 1`` before the first)."""
        return self._seq

    def seal(self, kind: str, body: Mapping[str, Any], t_ns: int | None = None) -> bytes:
        """One frame with the next seq, stamped ``t_ns`` (default: ``now_ns()``).

        Raises :class:`UsageError` naming the field for input a receiver would refuse.
        """
        if t_ns is None:
            t_ns = self._now_ns()
        if kind not in KINDS:
            raise UsageError(f"WorldSealer.seal: kind {short_repr(kind)} is not one of {', '.join(KINDS)}")
        robots = self.sender + 1 if kind == "cmd" else MAX_ROBOTS
        if not _sender_may(kind, self.sender, robots):
            raise UsageError(f"WorldSealer.seal: sender {self.sender} may not send {kind!r}")
        if isinstance(t_ns, bool) or not isinstance(t_ns, int) or not 0 <= t_ns <= INT64_MAX:
            raise UsageError(f"WorldSealer.seal: t_ns {short_repr(t_ns)} is not an int64 >= 0")
        body = _coerce(kind, body)
        try:
            if kind == "state":
                n = body.get("robots")
                robots = len(n) if isinstance(n, tuple) and 1 <= len(n) <= MAX_ROBOTS else 1
            norm = _check_body(kind, body, robots)
        except SchemaError as e:
            raise UsageError(f"WorldSealer.seal {kind}: {e}") from None
        seq = self._seq + 1
        payload: bytes = msgpack.packb([VERSION, self.swarm, kind, self.sender, seq, t_ns, norm], use_bin_type=True)
        mac = self._mac.copy()
        mac.update(payload)
        frame = mac.digest() + payload
        if len(frame) > MAX_FRAME:
            raise UsageError(f"WorldSealer.seal {kind}: the frame would be {len(frame)} bytes, more than {MAX_FRAME}")
        self._seq = seq
        return frame


# ------------------------------------------------------------------------------------------ opening


class WorldOpener:
    """Authenticates, decodes and de-duplicates the world messages of one swarm of ``robots`` robots.

    ``key`` is the swarm's shared secret and ``swarm`` its id.  With a clock ``now_ns`` (ns since
    the epoch) a message stamped more than ``max_skew_ns`` away from it is refused as ``stale`` or
    ``future-timestamp``; without one, only the seq guards freshness.  ``rejected`` counts the
    refusals by reason, ``accepted`` the rest.
    """

    def __init__(
        self,
        key: bytes,
        swarm: str,
        robots: int,
        *,
        now_ns: Callable[[], int] | None = None,
        max_skew_ns: int = 5_000_000_000,
    ) -> None:
        self._mac = hmac.new(_check_key(key, "WorldOpener"), DOMAIN, hashlib.sha256)
        self.swarm = _check_swarm(swarm)
        if isinstance(robots, bool) or not isinstance(robots, int) or not 1 <= robots <= MAX_ROBOTS:
            raise UsageError(f"WorldOpener robots {short_repr(robots)}: expected an int in 1..{MAX_ROBOTS}")
        if isinstance(max_skew_ns, bool) or not isinstance(max_skew_ns, int) or max_skew_ns < 0:
            raise UsageError(f"WorldOpener max_skew_ns {short_repr(max_skew_ns)}: expected an int >= 0")
        self.robots = robots
        self._now_ns = now_ns
        self.max_skew_ns = max_skew_ns
        self._highest: dict[tuple[int, str], int] = {}  # (sender, stream) -> highest seq accepted
        self.rejected: collections.Counter[str] = collections.Counter()
        self.accepted = 0
        self._limits: dict[str, Any] = {
            "use_list": False,
            "raw": False,
            "strict_map_key": True,
            "object_pairs_hook": strict_pairs,
            "ext_hook": no_ext,
            "max_str_len": 64,
            "max_bin_len": MAX_JPEG,
            "max_array_len": max(_FIELDS, robots, MAX_DECOYS),
            "max_map_len": 7,
            "max_ext_len": 0,
        }

    def open(self, frame: bytes, key: str | None = None) -> WorldMsg:
        """The message in ``frame`` (received on relative ``key``, if given); raises only :class:`WorldRejected`."""
        try:
            msg = self._open(frame, key)
        except WorldRejected as r:
            self.rejected[r.reason] += 1
            raise
        self.accepted += 1
        return msg

    def _open(self, frame: object, key: object) -> WorldMsg:
        obj = unseal(frame, self._mac, max_frame=MAX_FRAME, limits=self._limits, reject=WorldRejected)
        return self._message(obj, key)

    def _message(self, obj: object, key: object) -> WorldMsg:
        if type(obj) is not tuple or not obj:
            raise WorldRejected("malformed", f"the payload is not a non-empty array but {type(obj).__name__}")
        if type(obj[0]) is not int:
            raise WorldRejected("malformed", f"the version is not an int but {type(obj[0]).__name__}")
        if obj[0] != VERSION:
            raise WorldRejected("bad-version", f"version {short_repr(obj[0])}, expected {VERSION}")
        if len(obj) != _FIELDS:
            raise WorldRejected("malformed", f"{len(obj)} fields, expected {_FIELDS}")
        _, swarm, kind, sender, seq, t_ns, body = obj
        if type(swarm) is not str or type(kind) is not str:
            raise WorldRejected("malformed", "swarm and kind must be strs")
        for name, v in (("sender", sender), ("seq", seq), ("t_ns", t_ns)):
            if type(v) is not int:
                raise WorldRejected("malformed", f"{name} is not an int but {type(v).__name__}")
        if not 1 <= seq <= INT64_MAX or not 0 <= t_ns <= INT64_MAX:
            raise WorldRejected("malformed", f"seq {short_repr(seq)} or t_ns {short_repr(t_ns)} out of range")
        if type(body) is not dict:
            raise WorldRejected("malformed", f"body is not a map but {type(body).__name__}")
        if swarm != self.swarm:
            raise WorldRejected("wrong-swarm", f"swarm {short_repr(swarm)}, expected {self.swarm!r}")
        if kind not in KINDS:
            raise WorldRejected("unknown-kind", f"kind {short_repr(kind)}")
        if not _sender_may(kind, sender, self.robots):
            raise WorldRejected("bad-sender", f"sender {short_repr(sender)} may not send {kind!r}")
        try:
            norm = _check_body(kind, body, self.robots)
        except SchemaError as e:
            raise WorldRejected("bad-body", f"{kind} {e}") from None
        if key is not None and key != _key_of(kind, sender, norm):
            raise WorldRejected("wrong-key", f"a {kind} of sender {sender} on {short_repr(key)}")
        stream = (sender, _stream(kind, norm))
        highest = self._highest.get(stream, 0)
        if seq <= highest:
            raise WorldRejected("replay", f"sender {sender} {stream[1]} seq {seq} is not above {highest}")
        if self._now_ns is not None:
            ahead = t_ns - self._now_ns()
            if ahead > self.max_skew_ns:
                raise WorldRejected("future-timestamp", f"t_ns is {ahead} ns ahead (max {self.max_skew_ns})")
            if -ahead > self.max_skew_ns:
                raise WorldRejected("stale", f"t_ns is {-ahead} ns old (max {self.max_skew_ns})")
        self._highest[stream] = seq
        return WorldMsg(kind, sender, seq, t_ns, norm)
