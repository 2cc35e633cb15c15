"""The hybrid logical clock: send and receive rules, monotonicity, skew rejection."""

from __future__ import annotations

import itertools
import random

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmrt.core.hlc import Hlc, HlcClock


class FakeWall:
    def __init__(self, t: int) -> None:
        self.t = t

    def __call__(self) -> int:
        return self.t


def test_hlc_orders_lexicographically() -> None:
    assert Hlc(1, 5) < Hlc(2, 0) < Hlc(2, 1)
    assert max(Hlc(3, 0), Hlc(2, 9)) == Hlc(3, 0)


def test_send_rule_follows_the_wall_clock_and_counts_ties() -> None:
    wall = FakeWall(100)
    c = HlcClock(wall)
    assert c.last == Hlc(0, 0)
    assert c.now() == Hlc(100, 0)
    assert c.now() == Hlc(100, 1)  # the wall did not move: the logical part breaks the tie
    assert c.now() == Hlc(100, 2)
    wall.t = 150
    assert c.now() == Hlc(150, 0)
    assert c.last == Hlc(150, 0)


def test_send_rule_is_monotonic_when_the_wall_clock_goes_backwards() -> None:
    wall = FakeWall(1_000)
    c = HlcClock(wall)
    assert c.now() == Hlc(1_000, 0)
    wall.t = 10  # the physical clock jumps back
    assert c.now() == Hlc(1_000, 1)
    assert c.now() == Hlc(1_000, 2)
    wall.t = 1_001
    assert c.now() == Hlc(1_001, 0)


def test_receive_rule_cases() -> None:
    wall = FakeWall(100)
    c = HlcClock(wall)
    c.now()  # (100, 0)
    # the remote is ahead (within the skew bound): take its wall, one more than its logical
    assert c.observe(Hlc(200, 7)) == Hlc(200, 8)
    # the remote is behind: keep our wall, bump our logical
    assert c.observe(Hlc(150, 30)) == Hlc(200, 9)
    # the same wall as ours: one more than the larger logical
    assert c.observe(Hlc(200, 40)) == Hlc(200, 41)
    assert c.observe(Hlc(200, 3)) == Hlc(200, 42)
    # the physical clock passed both: logical restarts at 0
    wall.t = 500
    assert c.observe(Hlc(300, 99)) == Hlc(500, 0)


def test_receive_is_greater_than_both_the_previous_local_and_the_remote_timestamp() -> None:
    rng = random.Random(7)
    wall = FakeWall(10_000)
    c = HlcClock(wall, max_skew_ns=1_000)
    for _ in range(5_000):
        wall.t += rng.randint(-300, 300)  # jitters backwards as well as forwards
        if rng.random() < 0.5:
            before = c.last
            assert c.now() > before
        else:
            remote = Hlc(wall.t + rng.randint(-2_000, 1_000), rng.randint(0, 5))
            before = c.last
            got = c.observe(remote)
            assert got > before
            assert got > remote
            assert got.wall <= max(before.wall, remote.wall, wall.t)


def test_causality_between_two_clocks() -> None:
    a_wall, b_wall = FakeWall(1_000), FakeWall(500)  # b's clock is behind
    a, b = HlcClock(a_wall), HlcClock(b_wall)
    sent = a.now()
    received = b.observe(sent)
    reply = b.now()
    assert sent < received < reply
    assert a.observe(reply) > reply


def test_observe_rejects_a_remote_too_far_in_the_future_and_changes_nothing() -> None:
    wall = FakeWall(1_000_000)
    c = HlcClock(wall, max_skew_ns=1_000)
    c.now()
    assert c.observe(Hlc(1_001_000, 0)) == Hlc(1_001_000, 1)  # exactly at the bound: accepted
    before = c.last
    with pytest.raises(ValueError, match="ahead"):
        c.observe(Hlc(1_001_001 + 10, 0))
    assert c.last == before
    assert c.now() > before


def test_default_skew_is_five_seconds() -> None:
    wall = FakeWall(10**18)
    c = HlcClock(wall)
    c.observe(Hlc(10**18 + 5_000_000_000, 0))
    with pytest.raises(ValueError):
        c.observe(Hlc(10**18 + 5_000_000_001 + 1_000, 0))


def test_negative_skew_is_refused() -> None:
    with pytest.raises(ValueError, match="max_skew_ns"):
        HlcClock(FakeWall(0), max_skew_ns=-1)


@given(st.lists(st.tuples(st.booleans(), st.integers(-(10**6), 10**6), st.integers(0, 100)), max_size=60))
def test_every_issued_timestamp_is_strictly_greater_than_the_last(ops: list[tuple[bool, int, int]]) -> None:
    wall = FakeWall(10**9)
    c = HlcClock(wall, max_skew_ns=10**6)
    issued = [c.last]
    for send, dt, logical in ops:
        wall.t += dt
        if send:
            issued.append(c.now())
        else:
            remote = Hlc(max(0, wall.t + 2 * dt), logical)
            try:
                got = c.observe(remote)
            except ValueError:
                assert remote.wall - wall.t > 10**6
                continue
            assert got > remote
            issued.append(got)
    assert all(x < y for x, y in itertools.pairwise(issued))
