"""Progress of a long search, told while it runs (``swarmrt check --progress``).

A search calls its ``progress`` hook every :data:`EVERY` transitions with the
states it has stored and the transitions it has taken; :class:`Reporter` turns
those calls into a line at most every ``every`` seconds of its injected clock,
and remembers the last figures, so that an interrupted search can say how far
it got.
"""

from __future__ import annotations

import resource
from collections.abc import Callable
from typing import TextIO

__all__ = ["EVERY", "Progress", "Reporter", "peak_memory"]

EVERY = 1 << 12  # transitions between two calls of a search's progress hook (a power of two)

Progress = Callable[[int, int], None]  # (states stored, transitions taken)


class Reporter:
    """A search's progress hook that writes ``searching: ... states ...`` lines to ``out``.

    Args:
        out: where the lines go.
        every: the least number of seconds between two lines (> 0).
        clock: the seconds now (injected, so that a test drives it).
        label: which search, when several run at once: it starts each line ("" for none).
        memory: the bytes this process holds at most so far, told on each line (None: not told).

    Raises:
        ValueError: ``every`` is not a positive number of seconds.
    """

    def __init__(
        self,
        out: TextIO,
        every: float,
        clock: Callable[[], float],
        label: str = "",
        memory: Callable[[], int] | None = None,
    ) -> None:
        if every <= 0:
            raise ValueError(f"a progress line every {every} s: expected a positive number of seconds")
        self.out, self.every, self.clock = out, every, clock
        self.memory = memory  # bytes this process holds at most so far (None: not told)
        self.prefix = f"{label}: " if label else ""  # which search, when several run at once
        self.start = self.last = clock()
        self.states = self.transitions = 0

    def __call__(self, states: int, transitions: int) -> None:
        """The hook: keep the figures, and write a line if ``every`` seconds passed since the last."""
        self.states, self.transitions = states, transitions
        now = self.clock()
        if now - self.last >= self.every:
            self.last = now
            print(f"{self.prefix}searching: {self.line(now)}", file=self.out, flush=True)

    def line(self, now: float | None = None) -> str:
        """The figures so far: states, transitions, seconds, states a second (and the memory held, if told)."""
        spent = (self.clock() if now is None else now) - self.start
        rate = self.states / spent if spent > 0 else 0.0
        text = f"{self.states:,} states, {self.transitions:,} transitions, {spent:.0f} s ({rate:,.0f} states/s)"
        if self.memory is not None:
            text += f", {self.memory() / 2**30:.1f} GB"
        return text


def peak_memory() -> int:
    """The most memory (resident) this process has held so far, in bytes (Linux counts it in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
