"""Progress of a long search, told while it runs (``swarmrt check --progress``).

A search calls its ``progress`` hook every :data:`EVERY` transitions with the
states it has stored and the transitions it has taken; :class:`Reporter` turns
those calls into a line at most every ``every`` seconds of its injected clock,
and remembers the last figures, so that an interrupted search can say how far
it got.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TextIO

from swarmrt.core.errors import SwarmError
from swarmrt.core.heartbeat import peak_memory

__all__ = [
    "EVERY",
    "MemoryGuard",
    "Progress",
    "Reporter",
    "SearchTooLarge",
    "available_memory",
    "csp_bound",
    "peak_memory",
]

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


def available_memory() -> int | None:
    """The bytes of memory this machine can still give (Linux: ``MemAvailable``), or None where it cannot say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def csp_bound(states: int, robots: int, *, symmetry: bool) -> int:
    """The most meta-states ``robots`` copies of an FSM of ``states`` states can have under csp semantics.

    With symmetry (the counter abstraction) a meta-state is how many robots are in each state:
    ``C(robots + states - 1, states - 1)``; without it, a state per robot: ``states ** robots``.
    An upper bound: a design reaches only some of them.
    """
    if symmetry:
        return math.comb(robots + states - 1, states - 1)
    bound: int = states**robots
    return bound


class SearchTooLarge(SwarmError):
    """A search stopped because it held more memory than its budget: it has no verdict.

    Args:
        states: the meta-states it had stored.
        transitions: the transitions it had taken.
        held: the bytes the process held.
        budget: the bytes it might hold.
    """

    def __init__(self, states: int, transitions: int, held: int, budget: int) -> None:
        self.states, self.transitions, self.held, self.budget = states, transitions, held, budget
        super().__init__(
            f"stopped: the search held {states:,} meta-states and {transitions:,} transitions in "
            f"{held / 2**30:.1f} GB, past its memory budget of {budget / 2**30:.1f} GB (--max-memory); no verdict"
        )


class MemoryGuard:
    """A search's progress hook that stops it, with :class:`SearchTooLarge`, once it holds over ``budget`` bytes.

    Args:
        budget: the bytes the search may hold (> 0).
        memory: the bytes this process holds (injected, so that a test drives it).
        then: a progress hook to call first (a :class:`Reporter`), or None.

    A search calls its hook every :data:`EVERY` transitions, so it stops within that many of the budget.
    """

    def __init__(self, budget: int, memory: Callable[[], int], then: Progress | None = None) -> None:
        if budget <= 0:
            raise ValueError(f"a memory budget of {budget} bytes: expected a positive number")
        self.budget, self.memory, self.then = budget, memory, then

    def __call__(self, states: int, transitions: int) -> None:
        """The hook: pass the figures on, then stop the search if it holds more than the budget."""
        if self.then is not None:
            self.then(states, transitions)
        held = self.memory()
        if held > self.budget:
            raise SearchTooLarge(states, transitions, held, self.budget)
