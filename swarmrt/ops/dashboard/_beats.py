"""The robots' heartbeats as the dashboard keeps them: per link a few seconds of counters, and the faults in force.

:class:`~swarmrt.ops.dashboard.Model` keeps one :class:`Beat` per robot (the newest
heartbeat of its incarnation, with each link's recent samples); :func:`links_of` and
:func:`faults_of` turn them into the snapshot's link matrix and faults (the module
docstring of ``_model`` tells how).
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from swarmrt.ops.dashboard._snapshot import FaultRow, LinkCell, RobotStats

__all__ = ["HISTORY_MAX", "Beat", "Fault", "Sample", "cell_of", "faults_of", "links_of", "natural"]

HISTORY_MAX = 64  # samples kept per link, whatever the heartbeat rate


@dataclass
class Sample:
    """One heartbeat's counters for one sender."""

    at: float  # ``now`` when the heartbeat arrived
    delivered: int  # messages from the sender delivered, this incarnation of the receiver
    lost: int  # lost by the substrate emulation
    faulted: int  # dropped by injected faults
    delay_ms: float  # the mean emulated delay of the delivered ones

    def above(self, later: Sample) -> bool:
        """Did a counter go down from this sample to ``later`` (a restart the body did not tell)?"""
        return later.delivered < self.delivered or later.lost < self.lost or later.faulted < self.faulted


Fault = tuple[str, str, float | None]


@dataclass
class Beat:
    """A robot's latest heartbeat and its links' recent history (this incarnation)."""

    epoch: int  # the envelope's epoch: the incarnation
    seq: int  # the envelope's sequence number in it
    stats: RobotStats  # the robot's own counters
    faults: tuple[Fault, ...]  # the faults in force it reports: (id, text, seconds left or None)
    links: dict[int, deque[Sample]]  # per sender, the recent samples, oldest first


def links_of(beats: Sequence[Beat | None], stale: Sequence[bool]) -> tuple[tuple[LinkCell, ...], ...]:
    """The link matrix, ``[src][dst]``, from each receiver's heartbeats (``stale``: per receiver)."""
    k = len(beats)
    cells = [[LinkCell() for _ in range(k)] for _ in range(k)]
    for dst, beat in enumerate(beats):
        if beat is None:
            continue
        for src, hist in beat.links.items():
            cells[src][dst] = cell_of(hist, stale[dst])
    return tuple(tuple(row) for row in cells)


def faults_of(beats: Sequence[Beat | None], stale: Sequence[bool], now: float) -> tuple[FaultRow, ...]:
    """The faults in force: each id once, with the robots whose fresh heartbeat reports it and the least time left."""
    seen: dict[str, tuple[str, list[float], list[int]]] = {}
    for robot, beat in enumerate(beats):
        if beat is None or stale[robot]:
            continue
        age = max(0.0, now - beat.stats.at)
        for fid, text, left in beat.faults:
            _, lefts, robots = seen.setdefault(fid, (text, [], []))
            if left is not None:
                lefts.append(max(0.0, left - age))
            if robot not in robots:
                robots.append(robot)
    return tuple(
        FaultRow(fid, text, min(lefts) if lefts else None, tuple(sorted(robots)))
        for fid, (text, lefts, robots) in sorted(seen.items(), key=lambda kv: natural(kv[0]))
    )


def cell_of(hist: Sequence[Sample], stale: bool) -> LinkCell:
    """The deltas from the oldest kept sample to the newest (from zero when there is only one)."""
    last = hist[-1]
    base = hist[0] if len(hist) > 1 else Sample(last.at, 0, 0, 0, 0.0)
    delivered = max(0, last.delivered - base.delivered)
    delay = None
    if delivered > 0:
        delay = max(0.0, (last.delay_ms * last.delivered - base.delay_ms * base.delivered) / delivered)
    return LinkCell(
        delivered=delivered,
        lost=max(0, last.lost - base.lost),
        faulted=max(0, last.faulted - base.faulted),
        delay_ms=delay,
        stale=stale,
    )


def natural(s: str) -> tuple[tuple[int, int, str], ...]:
    """A sort key putting ``f2`` before ``f10``."""
    return tuple((0, int(c), "") if c.isdigit() else (1, 0, c) for c in re.findall(r"\d+|\D+", s))
