"""Hybrid logical clocks: timestamps that respect causality and stay close to physical time.

A timestamp :class:`Hlc` is a pair ``(wall, logical)`` ordered lexicographically:
``wall`` is the largest physical time (ns since the Unix epoch) this process has
heard of, ``logical`` breaks ties between events with the same ``wall``.  Every
robot stamps what it sends with :meth:`HlcClock.now` and folds what it receives
into its clock with :meth:`HlcClock.observe` (Kulkarni et al., "Logical Physical
Clocks", 2014):

* send / local event: ``wall' = max(wall, pt)``; ``logical' = logical + 1`` if
  ``wall`` did not move, else 0;
* receive of ``m``: ``wall' = max(wall, m.wall, pt)``; ``logical'`` is one more
  than the largest logical part among the timestamps whose wall equals ``wall'``
  (0 if only ``pt`` reached it).

So if event e happened before f, ``hlc(e) < hlc(f)``; a process's timestamps
strictly increase even when its physical clock jumps backwards; and ``wall``
never runs ahead of the largest physical clock in the swarm.  To keep one bad
clock (or a forged message) from dragging everyone into the future, a remote
timestamp whose wall is more than ``max_skew_ns`` ahead of our physical clock
is refused: :meth:`HlcClock.observe` raises :class:`ValueError` and the clock is
left unchanged.

Pure: the physical clock is injected (``wall_ns``, e.g.
:meth:`swarmrt.core.clock.Clock.wall_ns`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

__all__ = ["Hlc", "HlcClock"]


class Hlc(NamedTuple):
    """A hybrid logical timestamp; tuples compare lexicographically, so ``<`` is the HLC order."""

    wall: int  # ns since the Unix epoch
    logical: int


class HlcClock:
    """One process's hybrid logical clock over the physical clock ``wall_ns``.

    ``max_skew_ns`` bounds how far ahead of ``wall_ns`` a received timestamp may be for the
    clock to take it in (see :meth:`observe`).
    """

    def __init__(self, wall_ns: Callable[[], int], max_skew_ns: int = 5_000_000_000) -> None:
        if max_skew_ns < 0:
            raise ValueError(f"max_skew_ns must be >= 0, got {max_skew_ns!r}")
        self._wall_ns = wall_ns
        self.max_skew_ns = max_skew_ns
        self._last = Hlc(0, 0)

    @property
    def last(self) -> Hlc:
        """The latest timestamp this clock issued (``Hlc(0, 0)`` before the first)."""
        return self._last

    def now(self) -> Hlc:
        """A timestamp for a local event or a send: strictly greater than every earlier one."""
        pt = self._wall_ns()
        wall, logical = self._last
        self._last = Hlc(pt, 0) if pt > wall else Hlc(wall, logical + 1)
        return self._last

    def observe(self, remote: Hlc) -> Hlc:
        """Fold a received timestamp in; returns the receive event's timestamp (> last, > remote).

        Raises :class:`ValueError` (and changes nothing) if ``remote.wall`` is more
        than ``max_skew_ns`` ahead of the physical clock.
        """
        pt = self._wall_ns()
        if remote.wall - pt > self.max_skew_ns:
            raise ValueError(
                f"remote timestamp {tuple(remote)!r} is {remote.wall - pt} ns ahead of the local clock "
                f"(more than max_skew_ns={self.max_skew_ns})"
            )
        wall, logical = self._last
        new_wall = max(wall, remote.wall, pt)
        if new_wall == wall and new_wall == remote.wall:
            new_logical = max(logical, remote.logical) + 1
        elif new_wall == wall:
            new_logical = logical + 1
        elif new_wall == remote.wall:
            new_logical = remote.logical + 1
        else:
            new_logical = 0
        self._last = Hlc(new_wall, new_logical)
        return self._last
