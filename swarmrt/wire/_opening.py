"""Opening: the MAC-first :func:`unseal` shared by every sealed protocol, and the :class:`Opener` of one swarm.

The order of the checks, the rejection reasons and the rule across the receiver's own restart are in
:mod:`swarmrt.wire`.
"""

from __future__ import annotations

import collections
import hmac
from collections.abc import Callable, Mapping
from typing import Any

import msgpack

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.wire._envelope import (
    BROADCAST,
    DOMAIN,
    FAULT_ARGS_MAX,
    INT64_MAX,
    KIND_VALUES,
    MAC_BYTES,
    MAX_FRAME,
    OPERATOR,
    PATH_LEAVES_MAX,
    SUPERVISOR,
    TEXT_MAX,
    U64_MAX,
    VERSION,
    Envelope,
    Rejected,
)
from swarmrt.wire._fast import FAST
from swarmrt.wire._keys import check_key
from swarmrt.wire._schema import SchemaError, check_body, check_swarm, receiver_may, sender_may, short_repr
from swarmrt.wire._sealing import mac_template

__all__ = [
    "Decoded",
    "Opener",
    "no_ext",
    "strict_pairs",
    "unseal",
]


_FIELDS = 11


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


class Decoded:
    """The frames of one swarm already authenticated and decoded, for the :class:`Opener` objects that share it.

    What an opener checks first -- size, MAC, msgpack, fields and body -- is a function of the frame and
    of ``key``, ``swarm`` and ``robots`` alone, so every opener of those gives one frame the same
    envelope.  A process that holds many receivers of one swarm (the simulator: all its robots) opens
    a frame once for all of them; what is each receiver's own (replay window, floor, horizon, clock) each
    still checks.  Only envelopes that some opener accepted are kept, the last ``size`` of them.
    """

    def __init__(self, key: bytes, swarm: str, robots: int, *, size: int = 4096) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"size must be an int >= 1, got {size!r}")
        self.key = bytes(check_key(key))
        self.swarm = check_swarm(swarm)
        self.robots = robots
        self.size = size
        self._envelopes: dict[bytes, Envelope] = {}
        self.hits = 0

    def get(self, frame: bytes) -> Envelope | None:
        """The envelope an opener made of ``frame``, or None."""
        env = self._envelopes.get(frame)
        if env is not None:
            self.hits += 1
        return env

    def put(self, frame: bytes, env: Envelope) -> None:
        """Keep ``env``, the envelope an opener sharing this made of ``frame`` (the oldest goes past ``size``)."""
        if len(self._envelopes) >= self.size:
            del self._envelopes[next(iter(self._envelopes))]
        self._envelopes[frame] = env


class Opener:
    """Authenticates, decodes and de-duplicates the frames of one swarm; see :mod:`swarmrt.wire`.

    ``key`` is the swarm key and ``swarm`` the swarm id; ``robots`` is the swarm's size (senders
    ``0..robots-1``, besides the supervisor and the operator).  ``window`` is how many seqs back per
    sender the replay window reaches; with ``now_ns`` (the receiver's clock, in ns) a frame stamped
    more than ``max_skew_ns`` ahead of it is refused (``future-timestamp``).  ``shared``, made for
    the same key, swarm and size, holds the frames other openers have opened already.
    """

    def __init__(
        self,
        key: bytes,
        swarm: str,
        robots: int,
        *,
        window: int = 4096,
        now_ns: Callable[[], int] | None = None,
        max_skew_ns: int = 5_000_000_000,
        shared: Decoded | None = None,
    ) -> None:
        self._mac = mac_template(check_key(key), DOMAIN)
        self.swarm = check_swarm(swarm)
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
        if shared is not None and (shared.key != bytes(key) or shared.swarm != swarm or shared.robots != robots):
            raise ValueError("shared: made for another key, swarm or swarm size: its envelopes would not be ours")
        self._shared = shared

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
        if self._shared is not None and type(frame) is bytes:
            return self._open_shared(frame, self._shared)
        obj = unseal(frame, self._mac, max_frame=MAX_FRAME, limits=_UNPACK_LIMITS, reject=Rejected)
        return self._envelope(obj)

    def _open_shared(self, frame: bytes, shared: Decoded) -> Envelope:
        """As :meth:`_open`, with what another opener of ``shared`` decoded: only this receiver's checks rerun."""
        env = shared.get(frame)
        if env is not None:
            self._fresh(env.sender, env.epoch, env.seq, env.hlc.wall)
            return env
        env = self._envelope(unseal(frame, self._mac, max_frame=MAX_FRAME, limits=_UNPACK_LIMITS, reject=Rejected))
        shared.put(frame, env)
        return env

    def _envelope(self, obj: object) -> Envelope:
        if type(obj) is tuple and len(obj) == _FIELDS:  # the fast path (see "fast checks"), else the reference
            version, swarm, sender, receiver, kind, rnd, epoch, seq, wall, logical, body = obj
            fast = FAST.get(kind) if type(kind) is int else None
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
        if kind not in KIND_VALUES:
            raise Rejected("unknown-kind", f"kind {short_repr(kind)}")
        mkind = Kind(kind)
        if not sender_may(mkind, sender):
            raise Rejected("bad-sender", f"sender {sender} may not send {mkind.name}")
        if not receiver_may(mkind, receiver):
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
            norm = check_body(mkind, body)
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
