"""The monitor's reorder buffer: inputs held in a heap and released in HLC order.

Robots publish concurrently, so their transitions reach the supervisor out of order; the
buffer holds every item until it is older than the reorder window and, with ``hold_ns``,
until every robot that could still send something stamped before it has gone past it (its
watermark).  :mod:`swarmrt.runtime.monitor` says why, under "Ordering".  The buffer knows
nothing of what the items mean: it orders them.
"""

from __future__ import annotations

import heapq
from typing import Generic, TypeVar

from swarmrt.runtime._monitor_records import HLC

__all__ = ["ReorderBuffer"]

T = TypeVar("T")


class ReorderBuffer(Generic[T]):
    """Items of type ``T`` keyed by (HLC wall, logical, robot, step), released once old enough.

    ``robots`` is the swarm's size, ``window_ns`` the reorder window (an item is released once
    ``now_ns - wall >= window_ns``), and ``hold_ns`` the longest an item waits past its stamp for
    the robots' watermarks (0: not at all, the window rule alone).
    """

    def __init__(self, robots: int, window_ns: int, hold_ns: int) -> None:
        self.window_ns = window_ns
        self.hold_ns = hold_ns
        self._heap: list[tuple[int, int, int, int, int, T]] = []
        self._seq = 0
        self._inc_top: dict[int, tuple[int, HLC | None]] = {}  # robot -> (incarnation, highest key pushed in it)
        self._inc_floor: dict[int, tuple[int, HLC | None]] = {}  # robot -> (incarnation, highest key before it)
        self._stream: list[HLC | None] = [None] * robots  # per robot: the highest key heard (event or pulse)
        self._heard: set[int] = set()  # robots heard from (an event, a pulse or liveliness)
        self._gone: set[int] = set()  # robots whose liveliness is lost, as told (not yet applied)

    def push(self, wall: int, logical: int, robot: int, step: int, item: T) -> None:
        """Buffer ``item`` under the key (``wall``, ``logical``, ``robot``, ``step``); ties keep push order."""
        self._seq += 1
        heapq.heappush(self._heap, (wall, logical, robot, step, self._seq, item))

    def heard_to(self, robot: int, key: HLC) -> None:
        """Robot ``robot`` sent something keyed ``key``: its watermark moves on to it if it is later."""
        self._heard.add(robot)
        top = self._stream[robot]
        if top is None or key > top:
            self._stream[robot] = key

    def up(self, robot: int) -> None:
        """Robot ``robot``'s liveliness is back: it is heard from, and waited for again."""
        self._heard.add(robot)
        self._gone.discard(robot)

    def gone(self, robot: int) -> None:
        """Robot ``robot``'s liveliness is lost: items no longer wait for its watermark."""
        self._gone.add(robot)

    def incarnation(self, robot: int) -> int | None:
        """The newest incarnation of ``robot`` an event was pushed for, or None."""
        cur = self._inc_top.get(robot)
        return None if cur is None else cur[0]

    def program_order(self, robot: int, restarts: int, hlc: HLC) -> HLC:
        """The key an event is ordered by: its HLC, but never before its robot's earlier incarnations' events.

        The event is ``robot``'s, of incarnation ``restarts``, stamped ``hlc``.  A restarted
        robot's clock starts afresh from its physical clock, which may lie below the timestamps
        its previous incarnation had taken from a peer whose clock runs ahead; its boot would then
        sort before its own last transitions of the incarnation before.  Those are released first:
        the new incarnation's events are keyed no lower than just after the older ones.
        """
        r, n = robot, restarts
        cur = self._inc_top.get(r)
        if cur is not None and n < cur[0]:
            return hlc  # a late event of a superseded incarnation: ordered as stamped (and judged late)
        if cur is not None and n > cur[0]:
            older = [k for k in (cur[1], self._inc_floor.get(r, (0, None))[1]) if k is not None]
            if older:
                self._inc_floor[r] = (n, max(older))
            cur = None
        key = hlc
        floor = self._inc_floor.get(r)
        if floor is not None and floor[0] == n and floor[1] is not None and key <= floor[1]:
            key = (floor[1][0], floor[1][1] + 1)
        best = cur[1] if cur is not None and cur[1] is not None and cur[1] > key else key
        self._inc_top[r] = (n, best)
        return key

    def _held(self, entry: tuple[int, int, int, int, int, T]) -> bool:
        """Whether the heap entry waits for a robot's stream: one that could still send something stamped
        before it (heard from, not gone, not the entry's own robot) has not gone past it."""
        if not self.hold_ns:
            return False
        key, own = (entry[0], entry[1]), entry[2]
        for r in self._heard:
            if r == own or r in self._gone:
                continue
            top = self._stream[r]
            if top is None or top < key:
                return True
        return False

    def pop(self, now_ns: int, *, everything: bool) -> T | None:
        """The next item due at ``now_ns`` (with ``everything``: the next item at all), or None."""
        heap = self._heap
        if not heap or not (everything or now_ns - heap[0][0] >= self.window_ns):
            return None
        if not everything and now_ns - heap[0][0] < self.hold_ns and self._held(heap[0]):
            return None
        return heapq.heappop(heap)[-1]

    def next_release_ns(self) -> int | None:
        """The wall time of the earliest buffered item (it is released at that + ``window_ns``), or None.

        An item held for a robot's stream (see ``hold_ns``) counts as stamped ``hold_ns - window_ns``
        later: new input may release it sooner, and that input says so itself.
        """
        if not self._heap:
            return None
        wall = self._heap[0][0]
        return wall + max(0, self.hold_ns - self.window_ns) if self._held(self._heap[0]) else wall
