"""The envelope's fast checks against its reference checks: same frames, same envelopes, same refusals.

:class:`swarmrt.wire.Sealer` and :class:`swarmrt.wire.Opener` take a fast path for the kinds on
a consensus round's path and fall back to the reference checks for anything the fast path is not sure
of.  These tests drive both with near-valid input (boundary values, wrong types that look right, int and
str subclasses, lists for tuples, non-ASCII text, reordered, missing and extra keys, deep and long paths)
and require the same bytes, the same envelope (down to the key order of its body and the type of every
value) and the same error or rejection, word for word.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import random
import types
from typing import Any

import msgpack
import pytest

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.wire import (
    BROADCAST,
    CONSENSUS_KINDS,
    OPERATOR,
    SUPERVISOR,
    Envelope,
    Opener,
    Rejected,
    Sealer,
    mac_template,
)

KEY = bytes(range(32))
SWARM = "perf-swarm"
ROBOTS = 4
EPOCH = 1_700_000_000_000_000_000
NOW = 1_800_000_000_000_000_000
INT64_MIN, INT64_MAX, U64_MAX = -(2**63), 2**63 - 1, 2**64 - 1


class RefSealer(Sealer):
    def seal(self, receiver: int, kind: Kind, round: int, hlc: Hlc, body: Any) -> bytes:
        return self._seal(receiver, kind, round, hlc, body)


class RefOpener(Opener):
    def _envelope(self, obj: object) -> Envelope:
        return self._reference_envelope(obj)


class Small(enum.IntEnum):
    ONE = 1


class MyInt(int):
    pass


class MyStr(str):
    pass


class MyFloat(float):
    pass


def shape(v: Any) -> Any:
    """``v`` with the type of every part, dict key order included."""
    if isinstance(v, tuple | list):
        return (type(v).__name__, tuple(shape(x) for x in v))
    if isinstance(v, dict):
        return ("dict", tuple((k, shape(x)) for k, x in v.items()))
    return (type(v).__name__, repr(v))


def env_shape(e: Envelope) -> Any:
    kind, hlc = (type(e.kind), e.kind), (type(e.hlc), e.hlc)
    return (e.swarm, e.sender, e.receiver, kind, e.round, e.epoch, e.seq, hlc, shape(e.body))


# --------------------------------------------------------------------------- random near-valid input

INTS_REF = [-2, -1, 0, 1, 3, INT64_MAX, INT64_MAX + 1, INT64_MIN, True, False, 1.0, MyInt(2), Small.ONE, None, "1"]
INTS_COUNT = [-1, 0, 1, 7, INT64_MAX, INT64_MAX + 1, True, 0.0, MyInt(3), Small.ONE]
NAMES = ["idle", "x", "", "n" * 64, "n" * 65, "é", "\udc80", MyStr("idle"), 5, None, b"idle", ["idle"]]
FLOATS = [0.0, -1.5, 1e300, float("nan"), float("inf"), -float("inf"), MyFloat(1.0), 2]


ODD: list[Any] = [INT64_MAX + 1, INT64_MIN - 1, float("nan"), float("inf"), "s" * 257, "\udc80", b"b", MyInt(1)]
ODD += [Small.ONE, MyStr("m"), MyFloat(0.5), {"a": 1}, bytearray(b"x"), frozenset()]


def scalar(rng: random.Random) -> Any:
    r = rng.random()
    if r < 0.3:
        return rng.choice([None, True, False, 0, -1, 5, INT64_MAX, INT64_MIN])
    if r < 0.5:
        return rng.choice([0.25, -3.5, 1e-9, rng.uniform(-10, 10)])
    if r < 0.65:
        return rng.choice(["p", "", "s" * 256, "path", "ü"])
    if r < 0.995:
        return round(rng.uniform(-1, 1), 3)
    return rng.choice(ODD)


def pathvalue(rng: random.Random, depth: int = 0) -> Any:
    r = rng.random()
    if r < 0.15:
        return None
    if r < 0.3 or depth > 3 + (rng.random() < 0.05):
        return scalar(rng)
    if r < 0.305:  # long: around the 4096-scalar bound
        return tuple([0.5] * rng.choice([4095, 4096, 4097]))
    n = rng.randrange(5)
    items = [pathvalue(rng, depth + 1) for _ in range(n)]
    return tuple(items) if rng.random() < 0.7 else items


def deep(levels: int) -> Any:
    v: Any = 1.0
    for _ in range(levels):
        v = (v,)
    return v


def pair(rng: random.Random, lo: int) -> Any:
    r = rng.random()
    if r < 0.95:
        a, b = rng.randint(lo, 10), rng.randint(lo, 10)
        return (a, b) if rng.random() < 0.7 else [a, b]
    return rng.choice([(lo - 1, 0), (0, lo - 1), (0,), (0, 0, 0), (True, 0), (0, 1.0), (INT64_MAX + 1, 0), "00", None])


def body_of(kind: Kind, rng: random.Random) -> Any:
    if kind in CONSENSUS_KINDS:
        body: dict[str, Any] = {
            "ballot": pair(rng, -1),
            "master": rng.randint(-1, 3),
            "path": pathvalue(rng) if rng.random() < 0.6 else rng.choice([deep(4), deep(5), None]),
            "extra_ballot": pair(rng, -1),
            "last_round": rng.randint(-1, 9),
            "last_master": rng.randint(-1, 3),
            "restarted": rng.random() < 0.5,
        }
        refs, counts, names = ["master", "last_round", "last_master"], [], []
    elif kind is Kind.TRANSITION:
        body = {
            "src": rng.choice(["idle", "consensus"]),
            "dst": rng.choice(["path_finding", "idle"]),
            "label": rng.choice(["sync!", "detect", "boot"]),
            "master": rng.randint(-1, 3),
            "path": pathvalue(rng),
            "restarts": rng.randint(0, 3),
            "step": rng.randint(0, 10**6),
        }
        refs, counts, names = ["master"], ["restarts", "step"], ["src", "dst", "label"]
    elif kind is Kind.PLAIN:
        body = {"channel": rng.choice(["path", "c"]), "data": pathvalue(rng)}
        refs, counts, names = [], [], ["channel"]
    elif kind is Kind.STATS:
        body = {
            "state": "idle",
            "restarts": 0,
            "step": 3,
            "sent": 1,
            "received": 2,
            "rejected": 0,
            "skew_ms": rng.choice(FLOATS),
            "links": [[1, 2, 0, 0, rng.choice(FLOATS)]],
            "faults": [],
        }
        refs, counts, names = [], ["step"], ["state"]
    elif kind is Kind.VERDICT:
        body = {"verdict": "ok", "text": "t", "robots": [0], "round": 1, "start": [1, 0], "end": None}
        refs, counts, names = ["round"], [], ["verdict"]
    else:
        body = {"action": "loss", "args": {"p": 0.5}}
        refs, counts, names = [], [], ["action"]
    for _ in range(rng.choice([0, 0, 0, 0, 0, 1, 1, 2])):  # break something
        r = rng.random()
        if r < 0.25 and refs:
            body[rng.choice(refs)] = rng.choice(INTS_REF)
        elif r < 0.4 and counts:
            body[rng.choice(counts)] = rng.choice(INTS_COUNT)
        elif r < 0.6 and names:
            body[rng.choice(names)] = rng.choice(NAMES)
        elif r < 0.7:
            body.pop(rng.choice(list(body)), None)
        elif r < 0.8:
            body[rng.choice(["extra", "Ballot", 1])] = 0
        elif r < 0.9:  # the same keys in another order
            keys = list(body)
            rng.shuffle(keys)
            body = {k: body[k] for k in keys}
        elif "restarted" in body:
            body["restarted"] = rng.choice([0, 1, None, "true"])
    r = rng.random()
    if r < 0.03:
        return types.MappingProxyType(body)
    if r < 0.05:
        return list(body.items())
    return body


ROBOT_KINDS = [*CONSENSUS_KINDS, Kind.PLAIN, Kind.TRANSITION]


def case(rng: random.Random) -> tuple[int, Any, Any, Any, Any, Any]:
    kind: Any = rng.choice(ROBOT_KINDS) if rng.random() < 0.85 else rng.choice(list(Kind))
    sender = rng.randint(0, ROBOTS - 1) if rng.random() < 0.9 else rng.choice([SUPERVISOR, OPERATOR, ROBOTS])
    if kind is Kind.TRANSITION or kind is Kind.STATS:
        receiver: Any = rng.choice([SUPERVISOR, BROADCAST])
    else:
        receiver = rng.randint(-1, ROBOTS - 1)
    rnd: Any = rng.randint(-1, 50)
    hlc: Any = Hlc(NOW + rng.randint(0, 10**9), rng.randint(0, 3))
    r = rng.random()
    if r < 0.03:
        receiver = rng.choice([SUPERVISOR, OPERATOR, -4, ROBOTS, INT64_MAX, INT64_MAX + 1, True, 1.0, MyInt(1)])
    elif r < 0.06:
        rnd = rng.choice([-2, INT64_MAX, INT64_MAX + 1, True, 1.5, MyInt(1), None])
    elif r < 0.09:
        hlc = rng.choice([(NOW, 0), [NOW, 0], Hlc(-1, 0), Hlc(NOW, -1), Hlc(INT64_MAX + 1, 0), Hlc(True, 0)])
        hlc = rng.choice([hlc, Hlc(NOW, 1.0), Hlc(MyInt(NOW), 0), Hlc(INT64_MAX, INT64_MAX), "hlc"])
    elif r < 0.12:
        kind = rng.choice([int(kind), Small.ONE, 99, True, "SYNC", None])
    return sender, receiver, kind, rnd, hlc, body_of(kind if isinstance(kind, Kind) else Kind.SYNC, rng)


# --------------------------------------------------------------------------- sealing


def outcome_seal(s: Sealer, receiver: Any, kind: Any, rnd: Any, hlc: Any, body: Any) -> tuple[str, Any]:
    try:
        return ("frame", s.seal(receiver, kind, rnd, hlc, body))
    except ValueError as e:
        return ("error", str(e))


def test_fast_sealing_is_the_reference_byte_for_byte() -> None:
    rng = random.Random(4242)
    sealers: dict[int, tuple[Sealer, Sealer]] = {}
    framed = errors = 0
    for _ in range(30_000):
        sender, receiver, kind, rnd, hlc, body = case(rng)
        if sender not in sealers:
            try:
                sealers[sender] = (Sealer(KEY, SWARM, sender, EPOCH), RefSealer(KEY, SWARM, sender, EPOCH))
            except ValueError:
                continue
        fast, ref = sealers[sender]
        got = outcome_seal(fast, receiver, kind, rnd, hlc, body)
        want = outcome_seal(ref, receiver, kind, rnd, hlc, body)
        assert got == want, (kind, receiver, rnd, hlc, body)
        assert fast.seq == ref.seq
        framed += got[0] == "frame"
        errors += got[0] == "error"
    assert framed > 10_000
    assert errors > 3_000  # both sides of every check were exercised


def test_a_sealed_frame_is_the_documented_bytes() -> None:
    s = Sealer(KEY, SWARM, 1, EPOCH)
    body = {
        "ballot": [2, 1],
        "master": 1,
        "path": [(0.1, 0.2)],
        "extra_ballot": (-1, -1),
        "last_round": -1,
        "last_master": -1,
        "restarted": False,
    }
    frame = s.seal(BROADCAST, Kind.ACCEPT, 2, Hlc(NOW, 3), body)
    payload = msgpack.packb([1, SWARM, 1, BROADCAST, 4, 2, EPOCH, 1, NOW, 3, body], use_bin_type=True)
    assert frame == hmac.new(KEY, b"swarmrt/1" + payload, hashlib.sha256).digest() + payload


def test_the_mac_template_is_hmac_sha256() -> None:
    m = mac_template(KEY, b"swarmrt/1")
    c = m.copy()
    c.update(b"payload")
    assert c.digest() == hmac.new(KEY, b"swarmrt/1payload", hashlib.sha256).digest()


# --------------------------------------------------------------------------- opening


def raw(fields: list[Any]) -> bytes:
    payload = msgpack.packb(fields, use_bin_type=True)
    return hmac.new(KEY, b"swarmrt/1" + payload, hashlib.sha256).digest() + payload


def outcome_open(o: Opener, frame: bytes) -> tuple[str, Any]:
    try:
        return ("env", env_shape(o.open(frame)))
    except Rejected as r:
        return ("rejected", (r.reason, r.detail))


def wire_body(body: Any) -> Any:
    """What a peer might put on the wire for ``body``: plain msgpack types only."""
    if isinstance(body, types.MappingProxyType):
        return dict(body)
    return body


def test_fast_opening_is_the_reference_envelope_for_envelope() -> None:
    rng = random.Random(777)
    fast, ref = Opener(KEY, SWARM, ROBOTS, now_ns=lambda: NOW), RefOpener(KEY, SWARM, ROBOTS, now_ns=lambda: NOW)
    accepted = rejected = 0
    seqs: dict[int, int] = {}
    epochs: dict[int, int] = {}
    for _ in range(30_000):
        sender, receiver, kind, rnd, hlc, body = case(rng)
        if not isinstance(kind, int | str) or isinstance(kind, str):
            kind = 1
        seq = seqs[sender] = seqs.get(sender, 0) + rng.choice([1] * 20 + [0, -3, 5000])  # replays and gaps too
        if rng.random() < 0.002:  # the sender restarted
            epochs[sender] = epochs.get(sender, EPOCH) + 1
        epoch = epochs.get(sender, EPOCH) - (rng.random() < 0.02)  # now and then its previous incarnation
        fields = [1, SWARM, sender, receiver, int(kind), rnd, epoch, seq, *tuple(hlc)[:2], wire_body(body)]
        r = rng.random()
        if r < 0.03:
            fields[0] = rng.choice([0, 2, True, 1.0])
        elif r < 0.06:
            fields[1] = rng.choice(["other", SWARM + "x", 7])
        elif r < 0.09:
            fields[2] = rng.choice([ROBOTS, -1, SUPERVISOR, OPERATOR, INT64_MAX, True])
        elif r < 0.12:
            fields[7] = rng.choice([0, -1, 1.0, seq - 4097])
        elif r < 0.15:
            fields[8] = rng.choice([NOW + 6 * 10**9, -1, INT64_MAX])
        elif r < 0.18:
            fields[6] = rng.choice([-1, 1.0, 0, EPOCH - 5])
        elif r < 0.2:
            fields = fields[: rng.randrange(11)] + ([] if rng.random() < 0.5 else [None, None])
        try:
            frame = raw(fields)
        except (TypeError, ValueError, OverflowError):
            continue  # not packable (a value msgpack refuses): nothing for the opener to see
        got, want = outcome_open(fast, frame), outcome_open(ref, frame)
        assert got == want, fields
        accepted += got[0] == "env"
        rejected += got[0] == "rejected"
    assert fast.accepted == ref.accepted == accepted
    assert fast.rejected == ref.rejected
    assert accepted > 8_000
    assert rejected > 8_000
    assert {"replay", "stale-epoch", "bad-body", "bad-sender", "bad-receiver", "future-timestamp"} <= set(fast.rejected)


@pytest.mark.parametrize(
    "path",
    [deep(3), deep(4), deep(5), (0.5,) * 4096, (0.5,) * 4097, ((1,) * 2048, (2,) * 2048), ((1,) * 2048, (2,) * 2049)],
)
def test_the_path_bounds_are_the_same(path: Any) -> None:
    body = {
        "ballot": (0, 1),
        "master": 1,
        "path": path,
        "extra_ballot": (-1, -1),
        "last_round": -1,
        "last_master": -1,
        "restarted": False,
    }
    a, b = Sealer(KEY, SWARM, 1, EPOCH), RefSealer(KEY, SWARM, 1, EPOCH)
    hlc = Hlc(NOW, 0)
    assert outcome_seal(a, 0, Kind.SYNC, 0, hlc, body) == outcome_seal(b, 0, Kind.SYNC, 0, hlc, body)
    frame = raw([1, SWARM, 1, 0, 1, 0, EPOCH, 1, NOW, 0, body])
    assert outcome_open(Opener(KEY, SWARM, ROBOTS), frame) == outcome_open(RefOpener(KEY, SWARM, ROBOTS), frame)


@pytest.mark.parametrize(
    ("epoch", "seq", "wall", "logical", "rnd"),
    [
        (U64_MAX, U64_MAX, INT64_MAX, INT64_MAX, INT64_MAX),
        (0, 1, 0, 0, -1),
        # (epoch or seq past U64_MAX cannot be packed at all: msgpack stops at 2**64 - 1)
        (0, 1, INT64_MAX + 1, 0, 0),
        (0, 1, 0, INT64_MAX + 1, 0),
        (0, 1, 0, 0, INT64_MAX + 1),
        (0, 1, 0, 0, -2),
    ],
)
def test_the_envelope_bounds_are_the_same(epoch: int, seq: int, wall: int, logical: int, rnd: int) -> None:
    body = {"channel": "c", "data": None}
    frame = raw([1, SWARM, 1, 2, int(Kind.PLAIN), rnd, epoch, seq, wall, logical, body])
    assert outcome_open(Opener(KEY, SWARM, ROBOTS), frame) == outcome_open(RefOpener(KEY, SWARM, ROBOTS), frame)
