"""The in-memory bus: who gets a publication, in which order, and whether anyone would (``heard``).

The bus indexes its subscriptions (exact keys apart from wildcards, routes cached per key); a
reference that scans every subscription in order, as the bus did before, says what each publish
must deliver, over seeded random runs of subscribes, publishes and closes.
"""

from __future__ import annotations

import random

from swarmrt.core.transport import MemoryBus, MemoryTransport, keyexpr_matches

SWARM = "s"
EXPRS = ["msg/0", "msg/1", "bcast", "robot/*/state", "robot/*/stats", "robot/1/state", "**", "fault/net"]
KEYS = ["msg/0", "msg/1", "msg/2", "bcast", "robot/0/state", "robot/1/state", "robot/1/stats", "fault/net"]


class Reference:
    """Every subscription in subscription order, scanned at each publish."""

    def __init__(self) -> None:
        self.subs: list[tuple[int, str, bool]] = []  # (endpoint, expression, remote_only)
        self.closed: set[int] = set()

    def deliveries(self, origin: int, key: str) -> list[tuple[int, str]]:
        return [
            (e, expr)
            for e, expr, remote in self.subs
            if e not in self.closed and not (remote and e == origin) and keyexpr_matches(expr, key)
        ]


def test_deliveries_match_a_scan_of_every_subscription_in_order() -> None:
    for seed in range(40):
        rng = random.Random(seed)
        bus, ref = MemoryBus(), Reference()
        ends = [MemoryTransport(bus, SWARM) for _ in range(5)]
        got: list[tuple[int, str, str]] = []
        for _ in range(200):
            op = rng.random()
            e = rng.randrange(len(ends))
            if op < 0.3:
                expr, remote = rng.choice(EXPRS), rng.random() < 0.5
                ends[e].subscribe(
                    expr, lambda k, p, e=e, expr=expr, got=got: got.append((e, expr, k)), remote_only=remote
                )
                if not ends[e].closed:
                    ref.subs.append((e, expr, remote))
            elif op < 0.35:
                ends[e].close()
                ref.closed.add(e)
            else:
                key = rng.choice(KEYS)
                got.clear()
                want = [(r, x, key) for r, x in ref.deliveries(e, key)] if not ends[e].closed else []
                heard = ends[e].heard(key)
                ends[e].publish(key, b"x")
                assert got == want, (seed, key)
                assert heard == bool(want), (seed, key)


def test_a_subscription_made_during_a_delivery_gets_the_next_sample_only() -> None:
    bus = MemoryBus()
    a, b = MemoryTransport(bus, SWARM), MemoryTransport(bus, SWARM)
    got: list[str] = []

    def first(key: str, payload: bytes) -> None:
        got.append("first")
        if len(got) == 1:
            b.subscribe("msg/0", lambda k, p: got.append("late"))

    a.subscribe("msg/0", first)
    b.publish("msg/0", b"1")
    assert got == ["first"]
    b.publish("msg/0", b"2")
    assert got == ["first", "first", "late"]


def test_heard_says_whether_a_publication_would_reach_a_handler() -> None:
    bus = MemoryBus()
    robot, supervisor = MemoryTransport(bus, SWARM), MemoryTransport(bus, SWARM)
    assert not robot.heard("robot/0/stats")  # no subscriber: a heartbeat no one receives
    robot.subscribe("robot/*/stats", lambda k, p: None, remote_only=True)
    assert not robot.heard("robot/0/stats")  # only its own, which leaves out what it publishes
    supervisor.subscribe("robot/*/stats", lambda k, p: None)
    assert robot.heard("robot/0/stats")
    assert not robot.heard("robot/0/state")
    supervisor.close()
    assert not robot.heard("robot/0/stats")
    robot.close()
    assert not robot.heard("bcast")
