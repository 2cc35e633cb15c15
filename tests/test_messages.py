"""The sealed envelope: round trips, every rejection reason, freshness, keys, and a 100k-frame fuzz."""

from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import random
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmrt.core.consensus import Kind, Msg
from swarmrt.core.errors import UsageError
from swarmrt.core.hlc import Hlc
from swarmrt.wire import (
    BROADCAST,
    CONSENSUS_KINDS,
    KEY_BYTES,
    MAX_FRAME,
    OPERATOR,
    REASONS,
    SUPERVISOR,
    VERSION,
    Envelope,
    Opener,
    Rejected,
    Sealer,
    consensus_body,
    generate_key,
    load_key,
    to_consensus,
    write_key,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
SWARM = "test-swarm"
ROBOTS = 5
EPOCH = 1_700_000_000_000_000_000
NOW = 1_800_000_000_000_000_000
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def raw_frame(fields: Any, key: bytes = KEY) -> bytes:
    """A frame built by hand from the documented wire format (no validation)."""
    payload = msgpack.packb(fields, use_bin_type=True)
    return hmac.new(key, b"swarmrt/1" + payload, hashlib.sha256).digest() + payload


def raw_payload(payload: bytes, key: bytes = KEY) -> bytes:
    return hmac.new(key, b"swarmrt/1" + payload, hashlib.sha256).digest() + payload


def opener(**kw: Any) -> Opener:
    return Opener(KEY, SWARM, ROBOTS, **kw)


def reason(o: Opener, frame: bytes) -> str:
    with pytest.raises(Rejected) as info:
        o.open(frame)
    assert info.value.reason in REASONS
    return info.value.reason


def tuplify(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return tuple(tuplify(x) for x in v)
    if isinstance(v, dict):
        return {k: tuplify(x) for k, x in v.items()}
    return v


# --------------------------------------------------------------------------- valid bodies

CONSENSUS_BODY: dict[str, Any] = {
    "ballot": [1, 2],
    "master": 3,
    "path": ["path", 3, [1.5, None, True]],
    "extra_ballot": [-1, -1],
    "last_round": -1,
    "last_master": -1,
    "restarted": False,
}
VALID_BODIES: dict[Kind, dict[str, Any]] = {
    **{k: CONSENSUS_BODY for k in CONSENSUS_KINDS},
    Kind.PLAIN: {"channel": "c", "data": [1, 2, 3]},
    Kind.TRANSITION: {
        "src": "idle",
        "dst": "moving",
        "label": "go",
        "master": -1,
        "path": None,
        "restarts": 0,
        "step": 4,
    },
    Kind.CLOCK: {"restarts": 2, "step": 9},
    Kind.VERDICT: {
        "verdict": "ok",
        "text": "all good",
        "robots": [0, 1],
        "round": 2,
        "start": [NOW, 0],
        "end": None,
    },
    Kind.FAULT: {"action": "crash", "args": {"robot": 2, "after": 0.5, "why": "test", "hard": True, "x": None}},
    Kind.STATS: {
        "state": "idle",
        "restarts": 1,
        "step": 7,
        "sent": 10,
        "received": 9,
        "rejected": 0,
        "skew_ms": -250.0,
        "links": [[1, 5, 1, 2, 3.5], [2, 4, 0, 0, 4.0]],
        "faults": [["f1", "loss 0.5", 2.5], ["f2", "partition 0|1,2", None]],
    },
}
# (sender, receiver) that may carry each kind
ROUTE: dict[Kind, tuple[int, int]] = {
    **{k: (1, BROADCAST) for k in CONSENSUS_KINDS},
    Kind.PLAIN: (0, 2),
    Kind.TRANSITION: (3, SUPERVISOR),
    Kind.CLOCK: (1, SUPERVISOR),
    Kind.VERDICT: (SUPERVISOR, BROADCAST),
    Kind.FAULT: (OPERATOR, 4),
    Kind.STATS: (2, BROADCAST),
}


def fields(of: Kind, /, **over: Any) -> list[Any]:
    """The wire fields of a valid frame of kind ``of``, with ``over`` replacing some."""
    sender, receiver = ROUTE[of]
    f: dict[str, Any] = {
        "version": VERSION,
        "swarm": SWARM,
        "sender": sender,
        "receiver": receiver,
        "kind": int(of),
        "round": 3,
        "epoch": EPOCH,
        "seq": 1,
        "wall": NOW,
        "logical": 0,
        "body": VALID_BODIES[of],
    }
    f.update(over)
    return list(f.values())


# --------------------------------------------------------------------------- hypothesis strategies

_scalars = (
    st.none()
    | st.booleans()
    | st.integers(INT64_MIN, INT64_MAX)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20)
)


def _pathvalues() -> st.SearchStrategy[Any]:
    level: st.SearchStrategy[Any] = _scalars
    for _ in range(4):  # at most 4 arrays deep
        level = _scalars | st.lists(level, max_size=4)
    return level


PATHVALUES = _pathvalues()
NAMES = st.text(min_size=1, max_size=64)
REF = st.integers(-1, INT64_MAX)
COUNT = st.integers(0, INT64_MAX)
PAIR = st.tuples(REF, REF)
HLC_PAIR = st.tuples(COUNT, COUNT)

BODIES: dict[Kind, st.SearchStrategy[dict[str, Any]]] = {
    **{
        k: st.fixed_dictionaries(
            {
                "ballot": PAIR,
                "master": REF,
                "path": PATHVALUES,
                "extra_ballot": PAIR,
                "last_round": REF,
                "last_master": REF,
                "restarted": st.booleans(),
            }
        )
        for k in CONSENSUS_KINDS
    },
    Kind.PLAIN: st.fixed_dictionaries({"channel": NAMES, "data": PATHVALUES}),
    Kind.TRANSITION: st.fixed_dictionaries(
        {
            "src": NAMES,
            "dst": NAMES,
            "label": NAMES,
            "master": REF,
            "path": PATHVALUES,
            "restarts": COUNT,
            "step": COUNT,
        }
    ),
    Kind.CLOCK: st.fixed_dictionaries({"restarts": COUNT, "step": COUNT}),
    Kind.VERDICT: st.fixed_dictionaries(
        {
            "verdict": NAMES,
            "text": st.text(max_size=300),
            "robots": st.lists(st.integers(0, 10**6), max_size=256),
            "round": REF,
            "start": HLC_PAIR,
            "end": st.none() | HLC_PAIR,
        }
    ),
    Kind.FAULT: st.fixed_dictionaries(
        {
            "action": NAMES,
            "args": st.dictionaries(
                NAMES,
                st.none()
                | st.booleans()
                | st.integers(INT64_MIN, INT64_MAX)
                | st.floats(allow_nan=False, allow_infinity=False)
                | st.text(max_size=100),
                max_size=32,
            ),
        }
    ),
    Kind.STATS: st.fixed_dictionaries(
        {
            "state": NAMES,
            "restarts": COUNT,
            "step": COUNT,
            "sent": COUNT,
            "received": COUNT,
            "rejected": COUNT,
            "skew_ms": st.floats(-1e6, 1e6),
            "links": st.lists(st.tuples(COUNT, COUNT, COUNT, COUNT, st.floats(0, 1e6)).map(list), max_size=16),
            "faults": st.lists(
                st.tuples(NAMES, st.text(max_size=100), st.none() | st.floats(0, 1e6)).map(list), max_size=32
            ),
        }
    ),
}


@st.composite
def envelopes(draw: st.DrawFn) -> tuple[Kind, int, int, int, Hlc, dict[str, Any]]:
    kind = draw(st.sampled_from(list(Kind)))
    if kind in CONSENSUS_KINDS or kind is Kind.PLAIN:
        sender = draw(st.integers(0, ROBOTS - 1))
        receiver = draw(st.integers(-1, ROBOTS - 1))
    elif kind in (Kind.TRANSITION, Kind.CLOCK, Kind.STATS):
        sender = draw(st.integers(0, ROBOTS - 1))
        receiver = draw(st.sampled_from([SUPERVISOR, BROADCAST]))
    elif kind is Kind.VERDICT:
        sender = SUPERVISOR
        receiver = draw(st.integers(OPERATOR, ROBOTS - 1))
    else:
        sender = draw(st.sampled_from([SUPERVISOR, OPERATOR]))
        receiver = draw(st.integers(OPERATOR, ROBOTS - 1))
    rnd = draw(REF)
    hlc = Hlc(draw(COUNT), draw(COUNT))
    return kind, sender, receiver, rnd, hlc, draw(BODIES[kind])


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(envelopes(), st.integers(0, 2**64 - 1))
def test_every_kind_round_trips(case: tuple[Kind, int, int, int, Hlc, dict[str, Any]], epoch: int) -> None:
    kind, sender, receiver, rnd, hlc, body = case
    sealer = Sealer(KEY, SWARM, sender, epoch)
    frame = sealer.seal(receiver, kind, rnd, hlc, body)
    assert len(frame) <= MAX_FRAME
    env = opener().open(frame)
    assert env == Envelope(SWARM, sender, receiver, kind, rnd, epoch, 1, hlc, tuplify(body))
    assert env.kind is kind
    assert isinstance(env.hlc, Hlc)


@st.composite
def consensus_msgs(draw: st.DrawFn) -> Msg:
    src = draw(st.integers(0, ROBOTS - 1))
    return Msg(
        kind=draw(st.sampled_from(sorted(CONSENSUS_KINDS))),
        src=src,
        dst=draw(st.sampled_from([-1, *range(ROBOTS)])),
        round=draw(st.integers(0, 10**9)),
        ballot=draw(PAIR),
        master=draw(st.integers(-1, ROBOTS - 1)),
        path=tuplify(draw(PATHVALUES)),
        extra_ballot=draw(PAIR),
        last_round=draw(st.integers(-1, 10**9)),
        last_master=draw(st.integers(-1, ROBOTS - 1)),
        restarted=draw(st.booleans()),
    )


@settings(max_examples=500, deadline=None)
@given(st.lists(consensus_msgs(), min_size=1, max_size=5))
def test_consensus_msgs_round_trip(msgs: list[Msg]) -> None:
    sealers: dict[int, Sealer] = {}
    o = opener()
    for m in msgs:
        s = sealers.setdefault(m.src, Sealer(KEY, SWARM, m.src, EPOCH))
        frame = s.seal(m.dst, m.kind, m.round, Hlc(NOW, 0), consensus_body(m))
        back = to_consensus(o.open(frame))
        assert back == m
        assert type(back.kind) is Kind
        assert type(back.ballot) is tuple
        assert type(back.extra_ballot) is tuple
        hash(back)  # decoded paths are tuples: the message is hashable


def test_the_consensus_kinds_are_sync_to_status() -> None:
    assert sorted(CONSENSUS_KINDS) == [Kind(v) for v in range(1, 10)]
    assert [k.name for k in sorted(CONSENSUS_KINDS)] == [
        "SYNC",
        "ACK",
        "NACK",
        "ACCEPT",
        "ACCEPTED",
        "DECIDE",
        "PATH",
        "RESYNC",
        "STATUS",
    ]
    assert set(Kind) - CONSENSUS_KINDS == {
        Kind.PLAIN,
        Kind.TRANSITION,
        Kind.CLOCK,
        Kind.STATS,
        Kind.VERDICT,
        Kind.FAULT,
    }
    assert (Kind.CLOCK, Kind.STATS) == (31, 35)
    assert (Kind.PLAIN, Kind.TRANSITION, Kind.VERDICT, Kind.FAULT) == (20, 30, 40, 50)


def test_a_swarm_of_1000_fits_a_heartbeat_and_a_verdict() -> None:
    # a robot of 1,000 hears 999 peers; at 258 robots the heartbeat's links failed to seal ("at most 256")
    links = [[i, 5, 1, 2, 3.5] for i in range(1, 1000)]
    stats = {**VALID_BODIES[Kind.STATS], "links": links}
    big = Opener(KEY, SWARM, 1000)
    env = big.open(Sealer(KEY, SWARM, 0, EPOCH).seal(BROADCAST, Kind.STATS, 0, Hlc(NOW, 0), stats))
    assert len(env.body["links"]) == 999
    verdict = {**VALID_BODIES[Kind.VERDICT], "robots": list(range(1000))}
    env = big.open(Sealer(KEY, SWARM, SUPERVISOR, EPOCH).seal(BROADCAST, Kind.VERDICT, 0, Hlc(NOW, 0), verdict))
    assert env.body["robots"] == tuple(range(1000))
    with pytest.raises(ValueError, match="1001 robots, at most 1000"):
        Sealer(KEY, SWARM, SUPERVISOR, EPOCH).seal(
            BROADCAST, Kind.VERDICT, 0, Hlc(NOW, 0), {**verdict, "robots": list(range(1001))}
        )


def test_to_consensus_refuses_other_kinds() -> None:
    env = opener().open(Sealer(KEY, SWARM, 0, EPOCH).seal(1, Kind.PLAIN, 0, Hlc(NOW, 0), VALID_BODIES[Kind.PLAIN]))
    with pytest.raises(ValueError, match="PLAIN"):
        to_consensus(env)


def test_the_wire_format_is_the_documented_one() -> None:
    frame = Sealer(KEY, SWARM, 1, EPOCH).seal(BROADCAST, Kind.SYNC, 3, Hlc(NOW, 0), CONSENSUS_BODY)
    assert frame == raw_frame(fields(Kind.SYNC))
    assert frame[:32] == hmac.new(KEY, b"swarmrt/1" + frame[32:], hashlib.sha256).digest()
    assert msgpack.unpackb(frame[32:])[0] == VERSION == 1


def test_seq_counts_from_one_and_a_refused_seal_does_not_use_one() -> None:
    s = Sealer(KEY, SWARM, 0, EPOCH)
    assert s.seq == 0
    o = opener()
    assert o.open(s.seal(1, Kind.PLAIN, 0, Hlc(NOW, 0), VALID_BODIES[Kind.PLAIN])).seq == 1
    with pytest.raises(ValueError):
        s.seal(1, Kind.PLAIN, 0, Hlc(NOW, 1), {"channel": ""})
    assert o.open(s.seal(1, Kind.PLAIN, 0, Hlc(NOW, 2), VALID_BODIES[Kind.PLAIN])).seq == 2
    assert s.seq == 2


# --------------------------------------------------------------------------- sealer input validation


@pytest.mark.parametrize(
    ("kind", "body", "where"),
    [
        (Kind.SYNC, {**CONSENSUS_BODY, "ballot": [0, True]}, "body.ballot[1]"),
        (Kind.SYNC, {**CONSENSUS_BODY, "ballot": [0]}, "body.ballot"),
        (Kind.ACK, {**CONSENSUS_BODY, "master": 1.0}, "body.master"),
        (Kind.ACK, {**CONSENSUS_BODY, "master": -2}, "body.master"),
        (Kind.PATH, {**CONSENSUS_BODY, "path": [[[[["deep"]]]]]}, "body.path[0][0][0][0]"),
        (Kind.PATH, {**CONSENSUS_BODY, "path": [1, float("nan")]}, "body.path[1]"),
        (Kind.PATH, {**CONSENSUS_BODY, "path": [1, {"a": 1}]}, "body.path[1]"),
        (Kind.PATH, {**CONSENSUS_BODY, "path": "x" * 257}, "body.path"),
        (Kind.PATH, {**CONSENSUS_BODY, "path": [2**63]}, "body.path[0]"),
        (Kind.PATH, {**CONSENSUS_BODY, "path": [[0] * 100] * 41}, "body.path[40]"),
        (Kind.STATUS, {**CONSENSUS_BODY, "restarted": 0}, "body.restarted"),
        (Kind.STATUS, {k: v for k, v in CONSENSUS_BODY.items() if k != "master"}, "missing key 'master'"),
        (Kind.STATUS, {**CONSENSUS_BODY, "extra": 1}, "unknown key 'extra'"),
        (Kind.PLAIN, {"channel": "c" * 65, "data": None}, "body.channel"),
        (Kind.TRANSITION, {**VALID_BODIES[Kind.TRANSITION], "step": -1}, "body.step"),
        (Kind.TRANSITION, {**VALID_BODIES[Kind.TRANSITION], "src": ""}, "body.src"),
        (Kind.VERDICT, {**VALID_BODIES[Kind.VERDICT], "text": "t" * 2049}, "body.text"),
        (Kind.VERDICT, {**VALID_BODIES[Kind.VERDICT], "robots": [0, -1]}, "body.robots[1]"),
        (Kind.VERDICT, {**VALID_BODIES[Kind.VERDICT], "robots": list(range(1001))}, "body.robots"),
        (Kind.VERDICT, {**VALID_BODIES[Kind.VERDICT], "end": [1, 2, 3]}, "body.end"),
        (Kind.FAULT, {"action": "a", "args": {"k": [1]}}, "body.args.k"),
        (Kind.FAULT, {"action": "a", "args": {f"k{i}": i for i in range(33)}}, "body.args"),
        (Kind.FAULT, {"action": "a", "args": {"k": "\ud800"}}, "body.args.k"),
        (Kind.FAULT, {"action": "a", "args": {1: 1}}, "body.args key 1"),
        (Kind.FAULT, ["action", "a"], "body"),
    ],
)
def test_sealer_refuses_a_bad_body_naming_the_key_path(kind: Kind, body: Any, where: str) -> None:
    sender = ROUTE[kind][0]
    receiver = ROUTE[kind][1]
    with pytest.raises(ValueError) as info:
        Sealer(KEY, SWARM, sender, EPOCH).seal(receiver, kind, 0, Hlc(NOW, 0), body)
    assert where in str(info.value)


def test_sealer_refuses_bad_routes_ids_and_sizes() -> None:
    robot, sup = Sealer(KEY, SWARM, 0, EPOCH), Sealer(KEY, SWARM, SUPERVISOR, EPOCH)
    hlc = Hlc(NOW, 0)
    with pytest.raises(ValueError, match="may not send VERDICT"):
        robot.seal(BROADCAST, Kind.VERDICT, 0, hlc, VALID_BODIES[Kind.VERDICT])
    with pytest.raises(ValueError, match="may not send SYNC"):
        sup.seal(BROADCAST, Kind.SYNC, 0, hlc, CONSENSUS_BODY)
    with pytest.raises(ValueError, match="receiver"):
        robot.seal(1, Kind.TRANSITION, 0, hlc, VALID_BODIES[Kind.TRANSITION])
    with pytest.raises(ValueError, match="receiver"):
        robot.seal(-4, Kind.PLAIN, 0, hlc, VALID_BODIES[Kind.PLAIN])
    with pytest.raises(ValueError, match="kind"):
        robot.seal(1, 10, 0, hlc, CONSENSUS_BODY)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="round"):
        robot.seal(1, Kind.SYNC, -2, hlc, CONSENSUS_BODY)
    with pytest.raises(ValueError, match="hlc"):
        robot.seal(1, Kind.SYNC, 0, Hlc(-1, 0), CONSENSUS_BODY)
    big = {"channel": "c", "data": [["x" * 256] * 64] * 4}  # 256 strings of 256 chars: more than MAX_FRAME
    with pytest.raises(ValueError, match="MAX_FRAME"):
        robot.seal(1, Kind.PLAIN, 0, hlc, big)
    with pytest.raises(ValueError, match="sender"):
        Sealer(KEY, SWARM, BROADCAST, EPOCH)
    with pytest.raises(ValueError, match="epoch"):
        Sealer(KEY, SWARM, 0, -1)
    with pytest.raises(ValueError, match="32 bytes"):
        Sealer(b"short", SWARM, 0, EPOCH)
    for bad in ("", "a" * 65, "has space", "slash/x", "new\n"):
        with pytest.raises(UsageError, match="swarm id"):
            Sealer(KEY, bad, 0, EPOCH)
        with pytest.raises(UsageError, match="swarm id"):
            Opener(KEY, bad, ROBOTS)


# --------------------------------------------------------------------------- every rejection reason


def test_oversize_and_short() -> None:
    o = opener()
    assert reason(o, b"\0" * (MAX_FRAME + 1)) == "oversize"
    assert reason(o, memoryview(b"\0" * (MAX_FRAME + 1))) == "oversize"  # type: ignore[arg-type]
    assert reason(o, b"") == "short"
    assert reason(o, b"\0" * 32) == "short"
    assert o.rejected == {"oversize": 2, "short": 2}
    assert o.accepted == 0


def test_bad_mac_for_another_key_and_for_any_altered_byte() -> None:
    o = opener()
    good = raw_frame(fields(Kind.SYNC))
    assert reason(o, raw_frame(fields(Kind.SYNC), key=OTHER_KEY)) == "bad-mac"
    other_sealer = Sealer(OTHER_KEY, SWARM, 1, EPOCH)
    assert reason(o, other_sealer.seal(BROADCAST, Kind.SYNC, 3, Hlc(NOW, 0), CONSENSUS_BODY)) == "bad-mac"
    for i in range(len(good)):
        altered = bytearray(good)
        altered[i] ^= 0x40
        assert reason(o, bytes(altered)) == "bad-mac"
    assert reason(o, good[:-1]) == "bad-mac"
    assert reason(o, good + b"\0") == "bad-mac"
    assert o.accepted == 0
    assert o.open(good).seq == 1  # nothing above spoiled the window


@pytest.mark.parametrize(
    "payload",
    [
        b"\xc1",  # never-used msgpack byte
        b"\x9b\x01",  # an 11-array cut short
        b"\x91" * 3000 + b"\x01",  # nested deeper than msgpack's stack
        b"\xdd\xff\xff\xff\xff",  # an array header claiming 4 billion elements
        b"\xdf\xff\xff\xff\xff",  # the same for a map
        b"\xdb\xff\xff\xff\xff",  # and a str
        b"\xa2\xff\xfe",  # invalid UTF-8
        msgpack.packb(fields(Kind.SYNC)) + b"\x00",  # trailing data
        msgpack.packb({"version": 1}),
        msgpack.packb(7),
        msgpack.packb([]),
        msgpack.packb(fields(Kind.SYNC)[:-1]),
        msgpack.packb([*fields(Kind.SYNC), None]),
        msgpack.packb(fields(Kind.SYNC, version=True)),
        msgpack.packb(fields(Kind.SYNC, sender=True)),
        msgpack.packb(fields(Kind.SYNC, kind=1.0)),
        msgpack.packb(fields(Kind.SYNC, swarm=SWARM.encode()), use_bin_type=True),
        msgpack.packb(fields(Kind.SYNC, body=[["ballot", [0, 0]]])),
        msgpack.packb(fields(Kind.SYNC, seq=0)),
        msgpack.packb(fields(Kind.SYNC, epoch=-1)),
        msgpack.packb(fields(Kind.SYNC, round=-2)),
        msgpack.packb(fields(Kind.SYNC, wall=2**63)),
        msgpack.packb(fields(Kind.SYNC, receiver=msgpack.Timestamp(0, 0))),
        msgpack.packb(fields(Kind.SYNC, body={"ballot": msgpack.ExtType(3, b"x")})),
        b"\x9b" + b"".join(msgpack.packb(x) for x in fields(Kind.SYNC)[:10]) + b"\x82\xa1a\x01\xa1a\x02",  # dup key
        b"\x9b" + b"".join(msgpack.packb(x) for x in fields(Kind.SYNC)[:10]) + b"\x81\x01\x02",  # an int map key
    ],
)
def test_malformed(payload: bytes) -> None:
    o = opener()
    assert reason(o, raw_payload(payload)) == "malformed"


def test_bad_version_wrong_swarm_and_unknown_kind() -> None:
    o = opener()
    assert reason(o, raw_frame(fields(Kind.SYNC, version=2))) == "bad-version"
    assert reason(o, raw_frame([0, "anything"])) == "bad-version"  # another version may have other fields
    assert reason(o, raw_frame(fields(Kind.SYNC, swarm="other-swarm"))) == "wrong-swarm"
    for kind in (0, 10, 21, 255, 2**64 - 1, -7):
        assert reason(o, raw_frame(fields(Kind.SYNC, kind=kind))) == "unknown-kind"


def test_bad_sender_and_bad_receiver() -> None:
    o = opener()
    for sender in (ROBOTS, 99, BROADCAST, -4, INT64_MIN):
        assert reason(o, raw_frame(fields(Kind.SYNC, sender=sender))) == "bad-sender"
    assert reason(o, raw_frame(fields(Kind.VERDICT, sender=0))) == "bad-sender"
    assert reason(o, raw_frame(fields(Kind.FAULT, sender=2))) == "bad-sender"
    assert reason(o, raw_frame(fields(Kind.SYNC, sender=SUPERVISOR))) == "bad-sender"
    for receiver in (ROBOTS, 1000, -4, 2**64 - 1):
        assert reason(o, raw_frame(fields(Kind.SYNC, receiver=receiver))) == "bad-receiver"
    assert reason(o, raw_frame(fields(Kind.TRANSITION, receiver=0))) == "bad-receiver"
    assert reason(o, raw_frame(fields(Kind.CLOCK, receiver=0))) == "bad-receiver"
    assert reason(o, raw_frame(fields(Kind.CLOCK, sender=SUPERVISOR))) == "bad-sender"
    assert reason(o, raw_frame(fields(Kind.SYNC, receiver=SUPERVISOR))) == "bad-receiver"
    assert o.accepted == 0


BAD_BODIES: list[tuple[Kind, dict[str, Any]]] = [
    (Kind.SYNC, {**CONSENSUS_BODY, "ballot": [0, True]}),
    (Kind.SYNC, {**CONSENSUS_BODY, "ballot": [0, 0, 0]}),
    (Kind.ACK, {**CONSENSUS_BODY, "restarted": 1}),
    (Kind.PATH, {**CONSENSUS_BODY, "path": [[[[[1]]]]]}),
    (Kind.PATH, {**CONSENSUS_BODY, "path": float("inf")}),
    (Kind.PATH, {**CONSENSUS_BODY, "path": [2**64 - 1]}),
    (Kind.PATH, {**CONSENSUS_BODY, "path": [[0] * 100] * 41}),
    (Kind.PATH, {**CONSENSUS_BODY, "path": {"a": 1}}),
    (Kind.STATUS, {k: v for k, v in CONSENSUS_BODY.items() if k != "last_round"}),
    (Kind.STATUS, {**CONSENSUS_BODY, "more": None}),
    (Kind.PLAIN, {"channel": 3, "data": None}),
    (Kind.TRANSITION, {**VALID_BODIES[Kind.TRANSITION], "restarts": -1}),
    (Kind.VERDICT, {**VALID_BODIES[Kind.VERDICT], "start": [-1, 0]}),
    (Kind.FAULT, {"action": "a", "args": {"k": float("nan")}}),
    (Kind.FAULT, {"action": "x" * 65, "args": {}}),
]


@pytest.mark.parametrize(("kind", "body"), BAD_BODIES)
def test_bad_body(kind: Kind, body: dict[str, Any]) -> None:
    o = opener()
    with pytest.raises(Rejected) as info:
        o.open(raw_frame(fields(kind, body=body)))
    assert info.value.reason == "bad-body"
    assert kind.name in info.value.detail
    assert "body" in info.value.detail


def test_replay_of_the_same_frame() -> None:
    o = opener()
    frame = raw_frame(fields(Kind.SYNC))
    assert o.open(frame).seq == 1
    assert reason(o, frame) == "replay"
    assert reason(o, frame) == "replay"
    assert o.accepted == 1
    assert o.rejected == {"replay": 2}


def test_sliding_window_accepts_out_of_order_and_rejects_old_seqs() -> None:
    o = opener(window=8)

    def seq(n: int) -> bytes:
        return raw_frame(fields(Kind.SYNC, seq=n))

    o.open(seq(10))
    o.open(seq(5))  # late but inside the window (10-5 < 8)
    assert reason(o, seq(5)) == "replay"
    assert reason(o, seq(2)) == "replay"  # 10-2 >= 8: older than the window
    o.open(seq(3))  # 10-3 = 7: the oldest seq the window still holds
    o.open(seq(11))
    assert reason(o, seq(3)) == "replay"  # 11-3 = 8: has slid out
    o.open(seq(10**12))  # a huge jump forward
    o.open(seq(10**12 - 7))
    assert reason(o, seq(10**12 - 8)) == "replay"
    assert reason(o, seq(11)) == "replay"
    assert o.accepted == 6


def test_window_is_per_sender() -> None:
    o = opener()
    o.open(raw_frame(fields(Kind.SYNC, sender=1, seq=1)))
    o.open(raw_frame(fields(Kind.SYNC, sender=2, seq=1)))
    assert reason(o, raw_frame(fields(Kind.SYNC, sender=2, seq=1, round=9))) == "replay"


def test_a_restarted_sender_is_accepted_and_its_old_incarnation_is_stale() -> None:
    o = opener()
    old = Sealer(KEY, SWARM, 1, EPOCH)
    frames = [old.seal(BROADCAST, Kind.SYNC, 0, Hlc(NOW, i), CONSENSUS_BODY) for i in range(3)]
    o.open(frames[0])
    o.open(frames[1])
    new = Sealer(KEY, SWARM, 1, EPOCH + 10**9)  # restarted: a higher epoch, seq from 1 again
    assert o.open(new.seal(BROADCAST, Kind.RESYNC, 0, Hlc(NOW, 5), {**CONSENSUS_BODY, "restarted": True})).seq == 1
    assert o.open(new.seal(BROADCAST, Kind.SYNC, 0, Hlc(NOW, 6), CONSENSUS_BODY)).seq == 2
    assert reason(o, frames[2]) == "stale-epoch"  # a late frame of the previous incarnation
    assert reason(o, frames[0]) == "stale-epoch"
    assert o.accepted == 4


def test_future_timestamp_and_that_a_rejected_frame_is_not_recorded() -> None:
    skew = 1_000_000
    o = opener(now_ns=lambda: NOW, max_skew_ns=skew)
    assert o.open(raw_frame(fields(Kind.SYNC, seq=1, wall=NOW + skew))).seq == 1  # at the bound
    assert reason(o, raw_frame(fields(Kind.SYNC, seq=2, wall=NOW + skew + 1))) == "future-timestamp"
    assert o.open(raw_frame(fields(Kind.SYNC, seq=2, wall=NOW))).seq == 2  # seq 2 was not used up
    # a future frame of a higher epoch does not reset the sender's window either
    assert reason(o, raw_frame(fields(Kind.SYNC, epoch=EPOCH + 1, wall=NOW + 2 * skew))) == "future-timestamp"
    assert reason(o, raw_frame(fields(Kind.SYNC, seq=2, wall=NOW))) == "replay"
    # a malformed frame never reaches the window
    assert reason(o, raw_frame(fields(Kind.SYNC, seq=3, body={}))) == "bad-body"
    assert o.open(raw_frame(fields(Kind.SYNC, seq=3))).seq == 3
    # without now_ns there is no clock check
    assert opener().open(raw_frame(fields(Kind.SYNC, wall=INT64_MAX))).hlc == Hlc(INT64_MAX, 0)


def test_every_reason_is_documented_and_a_bad_reason_is_a_bug() -> None:
    import swarmrt.wire as m

    assert m.__doc__ is not None
    for r in REASONS:
        assert f"``{r}``" in m.__doc__
    with pytest.raises(ValueError):
        Rejected("no-such-reason", "")


def test_opener_accepts_bytearray_and_memoryview_and_refuses_other_types() -> None:
    o = opener()
    assert o.open(bytearray(raw_frame(fields(Kind.SYNC, seq=1)))).seq == 1  # type: ignore[arg-type]
    assert o.open(memoryview(raw_frame(fields(Kind.SYNC, seq=2)))).seq == 2  # type: ignore[arg-type]
    assert reason(o, "text") == "malformed"  # type: ignore[arg-type]


# --------------------------------------------------------------------------- keys


def test_generate_key() -> None:
    assert generate_key(random.Random(1)) == generate_key(random.Random(1))
    assert generate_key(random.Random(1)) != generate_key(random.Random(2))
    a, b = generate_key(), generate_key()
    assert len(a) == len(b) == KEY_BYTES
    assert a != b


def test_write_and_load_key(tmp_path: Path) -> None:
    key = generate_key(random.Random(3))
    path = tmp_path / "swarm.key"
    write_key(str(path), key)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert load_key(str(path), {}) == key
    assert load_key(None, {"SWARMRT_KEY": key.hex()}) == key
    assert load_key(None, {"SWARMRT_KEY": key.hex().upper() + "\n"}) == key
    # the file wins over the environment
    assert load_key(str(path), {"SWARMRT_KEY": generate_key(random.Random(4)).hex()}) == key
    # an existing file keeps mode 0600 when rewritten
    os.chmod(path, 0o644)
    write_key(str(path), key)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("zz" * 32, "not hex"),
        ("ab" * 31, "31 bytes"),
        ("ab" * 33, "33 bytes"),
        ("", "empty"),
        ("abc", "not hex"),  # an odd number of digits
    ],
)
def test_load_key_errors_name_the_source_and_never_echo_the_key(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "k"
    path.write_text(content)
    for source, env in ((str(path), {}), (None, {"SWARMRT_KEY": content})):
        with pytest.raises(UsageError) as info:
            load_key(source, env)
        text = str(info.value)
        assert message in text
        assert (str(path) if source else "SWARMRT_KEY") in text
        if content:
            assert content not in text
            assert content[:16] not in text


def test_load_key_missing_sources(tmp_path: Path) -> None:
    missing = tmp_path / "nope.key"
    with pytest.raises(UsageError, match="no such file") as info:
        load_key(str(missing), {"SWARMRT_KEY": KEY.hex()})  # a named file that is missing is an error
    assert str(missing) in str(info.value)
    with pytest.raises(UsageError, match="is a directory"):
        load_key(str(tmp_path), {})
    with pytest.raises(UsageError, match="SWARMRT_KEY"):
        load_key(None, {})
    big = tmp_path / "big"
    big.write_text("ab" * 5000)
    with pytest.raises(UsageError, match="more than"):
        load_key(str(big), {})
    binary = tmp_path / "bin"
    binary.write_bytes(b"\xff\xfe" * 40)
    with pytest.raises(UsageError, match="not hex"):
        load_key(str(binary), {})
    with pytest.raises(UsageError, match="cannot write"):
        write_key(str(tmp_path / "no-dir" / "k"), KEY)


# --------------------------------------------------------------------------- fuzz

BAD_BY_CHECK: dict[str, list[Any]] = {
    "ref": [-2, INT64_MIN, 2**63, 2**64 - 1, True, False, 1.5, "0", None, [1], b"\x01"],
    "count": [-1, INT64_MIN, 2**63, True, 0.0, "1", None, {}],
    "name": ["", "x" * 65, 5, None, True, ["a"], b"a", 1.0],
    "text": ["t" * 2049, 5, None, ["t"], b"t"],
    "bool": [0, 1, None, "true", 1.0, []],
    "pair": [[0], [0, 0, 0], [-2, 0], [0, -2], [0, True], [0.5, 0], "00", None, 7, {"a": 0}, [2**63, 0]],
    "hlc": [[1], [1, 2, 3], [-1, 0], [0, -1], [True, 0], "1,2", [2**63, 0], [0, 1.0]],
    "robots": [[-1], [True], list(range(1001)), "0,1", [1.0], None, [[0]], {"0": 0}],
    "path": [
        [[[[[1]]]]],
        [1, [2, [3, [4, [5]]]]],
        [[0] * 100] * 41,
        float("nan"),
        [float("inf")],
        -float("inf"),
        "x" * 257,
        ["ok", "y" * 300],
        {"a": 1},
        [{"a": 1}],
        2**63,
        [2**64 - 1],
        b"bytes",
        [b""],
        msgpack.Timestamp(1, 0),
        msgpack.ExtType(7, b"junk"),
    ],
    "args": [
        {"": 1},
        {"x" * 65: 1},
        {"a": [1]},
        {"a": {"b": 1}},
        {"a": float("nan")},
        {"a": "x" * 1025},
        {f"k{i}": i for i in range(33)},
        [("a", 1)],
        None,
        {"a": b"x"},
        {"a": 2**63},
        "a=1",
    ],
}
BAD_BY_CHECK["opt_hlc"] = BAD_BY_CHECK["hlc"]
BAD_BY_CHECK["real"] = [float("nan"), float("inf"), -float("inf"), "1.0", None, True, [1.0], b"1"]
BAD_BY_CHECK["links"] = [
    [[0, 1, 2, 3]],
    [[0, 1, 2, 3, 4.0, 5]],
    [[-1, 0, 0, 0, 0.0]],
    [[0, 0, 0, 0, -1.0]],
    [[0, 0, 0, 0, float("nan")]],
    [[0, 0, True, 0, 0.0]],
    [[0, 0, 0, 0, 0.0]] * 1001,
    "0,1,2,3,4",
    None,
    [None],
]
BAD_BY_CHECK["faults"] = [
    [["", "t", 1.0]],
    [["f", "t" * 1025, 1.0]],
    [["f", "t", -1.0]],
    [["f", "t"]],
    [["f", 5, 1.0]],
    [["f", "t", "1"]],
    [["f", "t", None]] * 33,
    {"f": "t"},
    None,
]
CHECK_OF: dict[Kind, dict[str, str]] = {
    **{
        k: {
            "ballot": "pair",
            "master": "ref",
            "path": "path",
            "extra_ballot": "pair",
            "last_round": "ref",
            "last_master": "ref",
            "restarted": "bool",
        }
        for k in CONSENSUS_KINDS
    },
    Kind.PLAIN: {"channel": "name", "data": "path"},
    Kind.TRANSITION: {
        "src": "name",
        "dst": "name",
        "label": "name",
        "master": "ref",
        "path": "path",
        "restarts": "count",
        "step": "count",
    },
    Kind.CLOCK: {"restarts": "count", "step": "count"},
    Kind.VERDICT: {
        "verdict": "name",
        "text": "text",
        "robots": "robots",
        "round": "ref",
        "start": "hlc",
        "end": "opt_hlc",
    },
    Kind.FAULT: {"action": "name", "args": "args"},
    Kind.STATS: {
        "state": "name",
        "restarts": "count",
        "step": "count",
        "sent": "count",
        "received": "count",
        "rejected": "count",
        "skew_ms": "real",
        "links": "links",
        "faults": "faults",
    },
}
# envelope fields: index -> values that are always wrong there
BAD_FIELD: dict[int, list[Any]] = {
    0: [0, 2, 255, -1, 2**32, 2**64 - 1, "1", 1.0, True, None, [1]],
    1: ["other", "", SWARM + "x", SWARM.upper(), SWARM.encode(), 7, None, "x" * 100, [SWARM]],
    2: [ROBOTS, ROBOTS + 1, 1000, BROADCAST, -4, -(2**40), 2**64 - 1, INT64_MIN, True, False, 1.5, "0", None],
    3: [ROBOTS, ROBOTS + 7, -4, INT64_MIN, 2**64 - 1, True, "1", None, [1], 0.0],
    4: [0, 10, 19, 21, 29, 32, 39, 41, 49, 51, 255, -1, 2**64 - 1, True, 1.0, "SYNC", None],
    5: [-2, INT64_MIN, 2**63, 2**64 - 1, True, 0.5, "3", None],
    6: [-1, INT64_MIN, 1.0, True, None, "e", [EPOCH]],
    7: [0, -1, INT64_MIN, True, 1.0, None, "1"],
    8: [-1, 2**63, 2**64 - 1, True, 0.0, None],
    9: [-1, 2**63, True, 1.5, None],
    10: [None, [], 5, "body", [["ballot", [0, 0]]], True, b"body", msgpack.Timestamp(0, 0)],
}
WRONG_SENDER: dict[str, list[int]] = {"robot": [SUPERVISOR, OPERATOR], "verdict": [0, 4, OPERATOR], "fault": [0, 3]}
HOSTILE = [
    b"\xdd\xff\xff\xff\xff",
    b"\xdf\xff\xff\xff\xff",
    b"\xdb\xff\xff\xff\xff",
    b"\xc6\xff\xff\xff\xff",
    b"\xc9\xff\xff\xff\xff\x01",
    b"\xdc\xff\xff",
    b"\xde\xff\xff",
    b"\xc1",
    b"\xd6\xff\x00\x00\x00\x01",
    b"\xa3\xed\xa0\x80",  # an encoded surrogate: not UTF-8
]


JUNK_WORDS = ["", "ballot", "master", "path", "channel", "data", SWARM, "é∂✓", "x" * 70, "\x00"]


def _junk(rng: random.Random, depth: int = 0) -> Any:
    """A random msgpack-able value: nested arrays and maps of every scalar type."""
    r = rng.random()
    if depth < 3 and r < 0.2:
        return [_junk(rng, depth + 1) for _ in range(rng.randrange(6))]
    if depth < 3 and r < 0.3:
        return {_junk_str(rng): _junk(rng, depth + 1) for _ in range(rng.randrange(4))}
    r = rng.random()
    if r < 0.15:
        return rng.randint(INT64_MIN, 2**64 - 1)
    if r < 0.35:
        return rng.randint(-3, 60)
    if r < 0.45:
        return rng.choice([float("nan"), float("inf"), rng.uniform(-1e300, 1e300)])
    if r < 0.7:
        return _junk_str(rng)
    if r < 0.8:
        return rng.randbytes(rng.randrange(20))
    if r < 0.95:
        return rng.choice([True, False, None])
    return msgpack.ExtType(rng.randrange(128), rng.randbytes(rng.randrange(8)))


def _junk_str(rng: random.Random) -> str:
    if rng.random() < 0.5:
        return rng.choice(JUNK_WORDS)
    return rng.randbytes(rng.randrange(12)).decode("latin-1")


class Fuzzer:
    """Malformed or forged frames, none of which may be accepted by an opener that saw ``valid``."""

    def __init__(self, rng: random.Random, valid: list[bytes], stale: list[bytes]) -> None:
        self.rng = rng
        self.valid = valid
        self.stale = stale
        self.makers: list[tuple[float, Callable[[], bytes]]] = [
            (0.12, self.random_bytes),
            (0.10, self.bit_flip),
            (0.05, self.truncate),
            (0.05, self.extend),
            (0.06, self.sealed_random_bytes),
            (0.28, self.sealed_mutation),
            (0.08, self.sealed_junk),
            (0.08, self.sealed_hostile),
            (0.06, self.replay),
            (0.06, self.stale_epoch),
            (0.06, self.future),
        ]
        self.cum_weights = list(itertools.accumulate(w for w, _ in self.makers))

    def __call__(self) -> bytes:
        _, make = self.rng.choices(self.makers, cum_weights=self.cum_weights)[0]
        return make()

    def random_bytes(self) -> bytes:
        r = self.rng.random()
        n = self.rng.randint(0, 40) if r < 0.3 else self.rng.randint(33, 400) if r < 0.995 else MAX_FRAME + 1
        return self.rng.randbytes(n)

    def bit_flip(self) -> bytes:
        b = bytearray(self.rng.choice(self.valid))
        for _ in range(self.rng.randint(1, 8)):
            b[self.rng.randrange(len(b))] ^= 1 << self.rng.randrange(8)
        return bytes(b)

    def truncate(self) -> bytes:
        f = self.rng.choice(self.valid)
        return f[: self.rng.randrange(len(f))]

    def extend(self) -> bytes:
        return self.rng.choice(self.valid) + self.rng.randbytes(self.rng.randint(1, 64))

    def sealed_random_bytes(self) -> bytes:
        return raw_payload(self.rng.randbytes(self.rng.randint(1, 200)))

    def _base(self) -> tuple[Kind, list[Any]]:
        kind = self.rng.choice(list(Kind))
        # the current epoch and a fresh seq: only the mutation may make these frames fail
        f = fields(kind, epoch=EPOCH + 1, seq=self.rng.randint(10**6, 10**9), round=self.rng.randint(-1, 50))
        f[10] = dict(f[10])
        return kind, f

    def sealed_mutation(self) -> bytes:
        rng = self.rng
        kind, f = self._base()
        resize = False
        for _ in range(rng.randint(1, 3)):
            r = rng.random()
            if r < 0.35:  # one envelope field always wrong
                i = rng.randrange(11)
                f[i] = rng.choice(BAD_FIELD[i])
            elif r < 0.75 and isinstance(f[10], dict):  # one body value wrong for its schema
                key = rng.choice(list(CHECK_OF[kind]))
                f[10][key] = rng.choice(BAD_BY_CHECK[CHECK_OF[kind][key]])
            elif r < 0.82 and isinstance(f[10], dict) and set(f[10]) & set(CHECK_OF[kind]):  # a key missing
                # (only a schema key: deleting an unknown key added before would heal the body)
                del f[10][rng.choice(sorted(set(f[10]) & set(CHECK_OF[kind])))]
            elif r < 0.88 and isinstance(f[10], dict):  # an unknown key
                f[10][rng.choice(["extra", "Ballot", "", "master ", "x" * 64])] = rng.choice([0, None, "v"])
            elif r < 0.94:  # a route that kind may not take
                group = "robot" if kind not in (Kind.VERDICT, Kind.FAULT) else kind.name.lower()
                to_supervisor = kind in (Kind.TRANSITION, Kind.CLOCK, Kind.STATS)
                if to_supervisor or (group == "robot" and rng.random() < 0.5):
                    f[3] = rng.choice([0, 4, OPERATOR] if to_supervisor else [SUPERVISOR, OPERATOR])
                else:
                    f[2] = rng.choice(WRONG_SENDER[group])
            else:
                resize = True
        if resize:  # the wrong number of fields
            f = f[: rng.randrange(11)] if rng.random() < 0.5 else f + [_junk(rng)] * rng.randint(1, 3)
            if not f:
                f = [rng.choice([{}, 0, "x", None])]
        return raw_frame(f)

    def sealed_junk(self) -> bytes:
        rng = self.rng
        if rng.random() < 0.5:
            return raw_frame(_junk(rng))
        f = [_junk(rng) for _ in range(11)]
        f[0] = VERSION if rng.random() < 0.7 else f[0]
        f[1] = SWARM if rng.random() < 0.7 else f[1]
        return raw_frame(f)

    def sealed_hostile(self) -> bytes:
        rng = self.rng
        r = rng.random()
        if r < 0.3:
            return raw_payload(rng.choice(HOSTILE) + rng.randbytes(rng.randint(0, 30)))
        if r < 0.5:
            return raw_payload(b"\x91" * rng.choice([10, 100, 1000, 5000]) + b"\x01")
        good = msgpack.packb(self._base()[1])
        if r < 0.75:  # a valid payload cut short, with a good MAC
            return raw_payload(good[: rng.randrange(1, len(good))])
        if r < 0.9:  # trailing bytes after a valid payload
            return raw_payload(good + rng.randbytes(rng.randint(1, 10)))
        i = rng.randrange(1, len(good))  # a hostile header spliced in
        return raw_payload(good[:i] + rng.choice(HOSTILE) + good[i:])

    def replay(self) -> bytes:
        return self.rng.choice(self.valid)

    def stale_epoch(self) -> bytes:
        return self.rng.choice(self.stale)

    def future(self) -> bytes:
        kind = self.rng.choice(list(Kind))
        wall = NOW + 5_000_000_000 + self.rng.randint(1, 10**15)
        return raw_frame(fields(kind, epoch=EPOCH + 1, seq=self.rng.randint(10**6, 10**9), wall=wall))


def test_fuzz_100k_malformed_or_forged_frames_never_crash_and_never_pass() -> None:
    o = opener(now_ns=lambda: NOW)
    valid: list[bytes] = []
    stale: list[bytes] = []
    for kind in Kind:  # every sender is seen at EPOCH + 1; frames of EPOCH are stale
        for _ in range(2):
            valid.append(raw_frame(fields(kind, epoch=EPOCH + 1, seq=len(valid) + 1)))
            stale.append(raw_frame(fields(kind, epoch=EPOCH, seq=len(valid))))
    for robot in range(ROBOTS):
        valid.append(raw_frame(fields(Kind.PLAIN, sender=robot, epoch=EPOCH + 1, seq=len(valid) + 1)))
        stale.append(raw_frame(fields(Kind.PLAIN, sender=robot, epoch=EPOCH, seq=1)))
    for f in valid:
        o.open(f)
    accepted = o.accepted
    assert accepted == len(valid)

    fuzz = Fuzzer(random.Random(20240601), valid, stale)
    n = 100_000
    for _ in range(n):
        frame = fuzz()
        try:
            o.open(frame)
        except Rejected:
            continue
        pytest.fail(f"accepted a fuzzed frame: {frame[32:80]!r}")
    assert o.accepted == accepted
    assert sum(o.rejected.values()) == n
    assert set(o.rejected) == set(REASONS), o.rejected  # every check was exercised
    # the opener still works and remembers what it accepted
    assert o.open(raw_frame(fields(Kind.SYNC, epoch=EPOCH + 1, seq=10**10))).seq == 10**10
    assert reason(o, valid[0]) == "replay"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_are_rejected(data: bytes) -> None:
    o = opener()
    with pytest.raises(Rejected):
        o.open(data)
    with pytest.raises(Rejected):
        o.open(raw_payload(data))  # the same bytes with a valid MAC reach the decoder
    assert o.accepted == 0
