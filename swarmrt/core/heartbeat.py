"""A heartbeat of a long run of units (seeds, trials), told on stderr while it runs.

A run that works through many units calls its :class:`Heartbeat` after each one;
the heartbeat writes one line at most every ``every`` seconds of its injected
clock: the units done (of how many), their rate, the memory held and the seconds
spent.  A run that ends in under ``every`` seconds prints nothing.  It is for runs
off a terminal (a CI log, a pipe), where a live progress bar draws nothing.
"""

from __future__ import annotations

import resource
from collections.abc import Callable
from typing import TextIO

__all__ = ["HEARTBEAT_S", "Heartbeat", "heartbeat_every", "peak_memory"]

HEARTBEAT_S = 10.0  # seconds between two heartbeat lines unless told otherwise


def peak_memory() -> int:
    """The most memory (resident) this process has held so far, in bytes (Linux counts it in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def heartbeat_every(told: float | None, *, bar: bool = False) -> float:
    """The seconds between two heartbeat lines: ``told`` (a ``--progress`` flag; 0 for none), else the default.

    The default is :data:`HEARTBEAT_S` on a terminal and off one alike (a search in a CI
    log says it is alive too), except while a live progress bar (``bar``) already shows
    the run, where it is 0: none.
    """
    if told is not None:
        return told
    return 0.0 if bar else HEARTBEAT_S


class Heartbeat:
    """A hook called after each unit of a run that writes ``LABEL: done/total UNIT, rate, memory, seconds`` lines.

    Args:
        out: where the lines go.
        every: the least number of seconds between two lines (> 0).
        clock: the seconds now (injected, so that a test drives it).
        label: what runs: it starts each line (``fuzz``, ``campaign``).
        unit: what a unit is called, in the plural (``seeds``, ``trials``).
        total: how many units the run has (None: not known, not told).
        memory: the bytes this process holds at most so far (None: not told).

    Raises:
        ValueError: ``every`` is not a positive number of seconds.
    """

    def __init__(
        self,
        out: TextIO,
        every: float,
        clock: Callable[[], float],
        label: str,
        unit: str,
        total: int | None = None,
        memory: Callable[[], int] | None = peak_memory,
    ) -> None:
        if every <= 0:
            raise ValueError(f"a heartbeat every {every} s: expected a positive number of seconds")
        self.out, self.every, self.clock = out, every, clock
        self.label, self.unit, self.total, self.memory = label, unit, total, memory
        self.start = self.last = clock()
        self.done = 0

    def __call__(self, done: int) -> None:
        """The hook: keep the count of units done, and write a line if ``every`` seconds passed since the last."""
        self.done = done
        now = self.clock()
        if now - self.last >= self.every:
            self.last = now
            print(f"{self.label}: {self.line(now)}", file=self.out, flush=True)

    def line(self, now: float | None = None) -> str:
        """The figures so far: units done (of the total), units a second, memory held, seconds spent."""
        spent = (self.clock() if now is None else now) - self.start
        rate = self.done / spent if spent > 0 else 0.0
        of = f"/{self.total:,}" if self.total is not None else ""
        text = f"{self.done:,}{of} {self.unit}, {rate:,.1f} {self.unit}/s"
        if self.memory is not None:
            text += f", {self.memory() / 2**30:.1f} GB"
        return text + f", {spent:.0f} s"
