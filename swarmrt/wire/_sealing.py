"""Sealing: the HMAC template, and the :class:`Sealer` of one sender's frames."""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Mapping
from typing import Any

import msgpack

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.wire._envelope import (
    BROADCAST,
    DOMAIN,
    INT64_MAX,
    KIND_VALUES,
    MAX_FRAME,
    OPERATOR,
    SUPERVISOR,
    U64_MAX,
    VERSION,
)
from swarmrt.wire._fast import FAST
from swarmrt.wire._keys import check_key
from swarmrt.wire._schema import (
    SchemaError,
    check_body,
    check_hlc_pair,
    check_int,
    check_ref,
    check_swarm,
    receiver_may,
    sender_may,
    short_repr,
)

__all__ = [
    "Sealer",
    "mac_template",
]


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
    """Seals one sender's messages in one incarnation (``epoch``), numbering them 1, 2, 3, ...

    ``key`` is the swarm key, ``swarm`` the swarm id and ``sender`` a robot id, ``SUPERVISOR`` or ``OPERATOR``.
    """

    def __init__(self, key: bytes, swarm: str, sender: int, epoch: int) -> None:
        self._mac = mac_template(check_key(key), DOMAIN)
        self.swarm = check_swarm(swarm)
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
        self._fast = {k: v for k, v in FAST.items() if sender_may(v[0], self.sender)}

    @property
    def seq(self) -> int:
        """The seq of the last frame sealed (0 before the first)."""
        return self._seq

    def skip(self) -> None:
        """Use up the next seq without sealing: for a frame that no one would receive, so that the frames after
        it carry the seqs they would carry had it been sealed (receivers accept gaps in a sender's seqs)."""
        if self._seq >= U64_MAX:
            raise ValueError(f"seq exhausted for epoch {self.epoch}: start a new epoch")
        self._seq += 1

    def seal(self, receiver: int, kind: Kind, round: int, hlc: Hlc, body: Mapping[str, Any]) -> bytes:
        """One frame with the next seq; :class:`ValueError` (naming the field / key path) for bad input."""
        fast = self._fast.get(kind) if type(kind) is Kind else None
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

    def _seal(self, receiver: int, kind: Kind, round: int, hlc: Hlc, body: Mapping[str, Any]) -> bytes:
        """The reference: every check of the module docstring, in order, each refusal worded."""
        if isinstance(kind, bool) or not isinstance(kind, int) or int(kind) not in KIND_VALUES:
            raise ValueError(f"kind: {short_repr(kind)} is not a Kind")
        kind = Kind(int(kind))
        if not sender_may(kind, self.sender):
            raise ValueError(f"sender {self.sender} may not send {kind.name}")
        try:
            receiver = check_int(receiver, "receiver", OPERATOR, INT64_MAX)
            if not receiver_may(kind, receiver):
                raise SchemaError("receiver", f"{receiver} may not receive {kind.name}")
            round = check_ref(round, "round")
            if not isinstance(hlc, tuple):
                raise SchemaError("hlc", f"expected an Hlc, got {type(hlc).__name__}")
            wall, logical = check_hlc_pair(hlc, "hlc")
            norm = check_body(kind, body)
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
