"""The clock port: ``now()`` and ``call_later()``, with a wall-clock and a virtual adapter.

Every engine that needs time takes a :class:`Clock`.  Code that must be
replayable (the robot controller, the supervisor core, the simulator) reads
time only from here, never from :mod:`time`.

* :class:`WallClock` is a single-threaded event loop on the monotonic clock.
  Other threads (Zenoh callbacks, signal handlers) hand work to it with
  :meth:`WallClock.post`, which is thread-safe and never blocks; the loop runs
  posted work and due timers in order, on its own thread.
* :class:`VirtualClock` runs the same interface on simulated time: nothing
  happens until :meth:`VirtualClock.advance` or :meth:`VirtualClock.run` moves
  time on, and timers due at the same instant fire in the order they were set.
"""

from __future__ import annotations

import heapq
import itertools
import queue
import time
from collections.abc import Callable
from typing import Protocol

__all__ = ["Clock", "Handle", "VirtualClock", "WallClock"]


class Handle:
    """A pending :meth:`Clock.call_later`; :meth:`cancel` makes it a no-op.

    ``when`` is the clock time it is due at, ``fn`` what it will call then.
    """

    __slots__ = ("cancelled", "fn", "when")

    def __init__(self, when: float, fn: Callable[[], None]) -> None:
        self.when = when
        self.fn = fn
        self.cancelled = False

    def cancel(self) -> None:
        """Keep ``fn`` from running; harmless if it has run or was cancelled already."""
        self.cancelled = True


class Clock(Protocol):
    """What an engine needs of time: a monotonic now, the wall time for stamps, and timers."""

    def now(self) -> float:
        """Seconds on a monotonic time line (its origin is arbitrary)."""
        ...

    def wall_ns(self) -> int:
        """Nanoseconds since the Unix epoch (the physical part of HLC timestamps)."""
        ...

    def call_later(self, delay: float, fn: Callable[[], None]) -> Handle:
        """Call ``fn`` once, ``delay`` seconds from now (a negative delay counts as 0)."""
        ...


class _Timers:
    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Handle]] = []
        self._order = itertools.count()

    def push(self, when: float, fn: Callable[[], None]) -> Handle:
        h = Handle(when, fn)
        heapq.heappush(self._heap, (when, next(self._order), h))
        return h

    def next_due(self) -> float | None:
        while self._heap and self._heap[0][2].cancelled:
            heapq.heappop(self._heap)
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now: float) -> Handle | None:
        due = self.next_due()
        if due is None or due > now:
            return None
        return heapq.heappop(self._heap)[2]

    def __len__(self) -> int:
        return sum(1 for _, _, h in self._heap if not h.cancelled)


class VirtualClock:
    """Simulated time: deterministic, and as fast as the code it drives.

    Time starts at ``start`` seconds; :meth:`wall_ns` reads ``epoch_ns`` at time 0 and moves
    with it, so the HLC stamps of a replayed run are the same every time.
    """

    def __init__(self, start: float = 0.0, epoch_ns: int = 1_700_000_000_000_000_000) -> None:
        self._now = start
        self._epoch_ns = epoch_ns
        self._timers = _Timers()

    def now(self) -> float:
        """The simulated time, in seconds."""
        return self._now

    def wall_ns(self) -> int:
        """A simulated Unix time that moves with :meth:`now`."""
        return self._epoch_ns + round(self._now * 1e9)

    def call_later(self, delay: float, fn: Callable[[], None]) -> Handle:
        """Set a timer; it fires when :meth:`advance` or :meth:`run` reaches its time."""
        return self._timers.push(self._now + max(0.0, delay), fn)

    def pending(self) -> int:
        """How many timers are set and not cancelled."""
        return len(self._timers)

    def advance(self, dt: float, max_events: int = 10_000_000) -> int:
        """Move time on by ``dt``, firing every timer due on the way; returns how many fired."""
        return self.run(until=self._now + dt, max_events=max_events)

    def run(self, until: float | None = None, max_events: int = 10_000_000) -> int:
        """Fire timers in time order until none is left (or ``until``); bounded by ``max_events``."""
        fired = 0
        while fired < max_events:
            due = self._timers.next_due()
            if due is None or (until is not None and due > until):
                break
            h = self._timers.pop_due(due)
            assert h is not None
            self._now = max(self._now, h.when)
            h.fn()
            fired += 1
        if until is not None and self._now < until:
            self._now = until
        return fired


class WallClock:
    """The monotonic wall clock with a one-thread event loop."""

    def __init__(self) -> None:
        self._timers = _Timers()
        self._inbox: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._stopped = False

    def now(self) -> float:
        """The monotonic clock, in seconds."""
        return time.monotonic()

    def wall_ns(self) -> int:
        """The system's Unix time in nanoseconds."""
        return time.time_ns()

    def call_later(self, delay: float, fn: Callable[[], None]) -> Handle:
        """Only from the loop's thread (use :meth:`post` from any other)."""
        return self._timers.push(self.now() + max(0.0, delay), fn)

    def post(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the loop's thread as soon as possible.  Thread-safe, never blocks."""
        self._inbox.put(fn)

    def stop(self) -> None:
        """Make :meth:`run` return (thread-safe)."""
        self._stopped = True
        self._inbox.put(lambda: None)

    @property
    def stopped(self) -> bool:
        """Whether :meth:`stop` was called."""
        return self._stopped

    def run(self, until: float | None = None) -> None:
        """Run posted work and due timers until :meth:`stop` or the monotonic time ``until``."""
        while not self._stopped:
            now = self.now()
            if until is not None and now >= until:
                return
            h = self._timers.pop_due(now)
            if h is not None:
                h.fn()
                continue
            due = self._timers.next_due()
            wait = 0.5 if due is None else max(0.0, due - now)
            if until is not None:
                wait = min(wait, max(0.0, until - now))
            try:
                fn = self._inbox.get(timeout=wait)
            except queue.Empty:
                continue
            fn()
            # drain what else is already there without sleeping between items, but never past a due timer
            for _ in range(10_000):
                due = self._timers.next_due()
                if due is not None and due <= self.now():
                    break
                try:
                    fn = self._inbox.get_nowait()
                except queue.Empty:
                    break
                fn()
