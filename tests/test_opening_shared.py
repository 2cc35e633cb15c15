"""Openers that share what they decoded (:class:`swarmrt.wire.Decoded`), and a sealer's skipped seq.

Sharing must change nothing but the cost: each opener accepts and refuses exactly what an opener of
its own would, its replay window, floor and horizon being its own.
"""

from __future__ import annotations

import random

import pytest

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.wire import BROADCAST, Decoded, Opener, Rejected, Sealer

KEY = bytes(range(32))
SWARM = "shared"
ROBOTS = 4
EPOCH = 1_700_000_000_000_000_000
NOW = 1_800_000_000_000_000_000
SYNC = {"ballot": [1, 0], "master": 0, "path": [[1.0, 2.0]], "extra_ballot": [-1, -1]}
SYNC |= {"last_round": -1, "last_master": -1, "restarted": False}


def outcome(o: Opener, frame: bytes) -> object:
    try:
        return o.open(frame)
    except Rejected as r:
        return r.reason


def test_shared_openers_accept_and_refuse_what_their_own_would() -> None:
    rng = random.Random(7)
    sealers = [Sealer(KEY, SWARM, i, EPOCH) for i in range(ROBOTS)]
    frames = [s.seal(BROADCAST, Kind.SYNC, 1, Hlc(NOW + n, 0), SYNC) for n in range(20) for s in sealers]
    frames.append(bytes(32) + frames[0][32:])  # a forged MAC
    frames.append(frames[0][:-1])  # cut short: the MAC no longer matches
    decoded = Decoded(KEY, SWARM, ROBOTS)
    shared = [Opener(KEY, SWARM, ROBOTS, shared=decoded) for _ in range(3)]
    alone = [Opener(KEY, SWARM, ROBOTS) for _ in range(3)]
    shared[2].resume(NOW + 10, 0, 1, lambda h: None)  # one receiver restarted: a floor of its own
    alone[2].resume(NOW + 10, 0, 1, lambda h: None)
    for _ in range(400):  # each receiver sees frames in its own order, with repeats (replays)
        f = rng.choice(frames)
        for s, a in zip(shared, alone, strict=True):
            assert outcome(s, f) == outcome(a, f)
    assert decoded.hits > 0
    for s, a in zip(shared, alone, strict=True):
        assert s.rejected == a.rejected
        assert s.accepted == a.accepted


def test_a_frame_refused_by_one_receiver_is_still_opened_by_another() -> None:
    frame = Sealer(KEY, SWARM, 1, EPOCH).seal(BROADCAST, Kind.SYNC, 1, Hlc(NOW, 0), SYNC)
    decoded = Decoded(KEY, SWARM, ROBOTS)
    late, fresh = Opener(KEY, SWARM, ROBOTS, shared=decoded), Opener(KEY, SWARM, ROBOTS, shared=decoded)
    late.resume(NOW + 1, 0, 1, lambda h: None)
    assert outcome(late, frame) == "replay"
    env = fresh.open(frame)
    assert env.sender == 1
    assert env.body["path"] == ((1.0, 2.0),)
    assert outcome(fresh, frame) == "replay"  # the cache never lets a receiver's own replay through
    assert outcome(Opener(KEY, SWARM, ROBOTS, shared=decoded), frame) is env  # decoded once, shared after


def test_a_shared_cache_is_bounded_and_for_one_key_swarm_and_size() -> None:
    decoded = Decoded(KEY, SWARM, ROBOTS, size=2)
    o = Opener(KEY, SWARM, ROBOTS, shared=decoded)
    s = Sealer(KEY, SWARM, 0, EPOCH)
    for n in range(5):
        o.open(s.seal(BROADCAST, Kind.SYNC, 1, Hlc(NOW + n, 0), SYNC))
    assert len(decoded._envelopes) == 2
    for other in ((bytes(32), SWARM, ROBOTS), (KEY, "other", ROBOTS), (KEY, SWARM, ROBOTS + 1)):
        with pytest.raises(ValueError, match="another key, swarm or swarm size"):
            Opener(*other, shared=decoded)
    with pytest.raises(ValueError, match="size"):
        Decoded(KEY, SWARM, ROBOTS, size=0)


def test_a_skipped_seq_is_used_up_and_the_gap_is_accepted() -> None:
    s = Sealer(KEY, SWARM, 0, EPOCH)
    o = Opener(KEY, SWARM, ROBOTS)
    assert o.open(s.seal(BROADCAST, Kind.SYNC, 1, Hlc(NOW, 0), SYNC)).seq == 1
    s.skip()
    assert s.seq == 2
    assert o.open(s.seal(BROADCAST, Kind.SYNC, 1, Hlc(NOW + 1, 0), SYNC)).seq == 3
