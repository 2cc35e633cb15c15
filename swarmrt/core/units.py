"""The units port: a list of independent units of work, run somewhere, their results as they come.

A check split by shares, a fuzzing run and a campaign each run many units (a share's
search, a seed, a trial) that share nothing.  Where they run is an adapter's business:
:class:`InProcess` here runs them one after another in this process; the Dask adapter
(:mod:`swarmrt.runtime.cluster`) on a local cluster of worker processes or on a running
scheduler's workers.  What a caller gets is the same either way: ``(index, result)`` of
every unit, each once, so the results are those of one process whatever ran them.

A unit's function and its arguments must be picklable (a module-level function, values):
an adapter may send them to another process or machine.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator, Sequence
from typing import Protocol, TypeVar

from swarmrt.core.errors import SwarmError

__all__ = ["InProcess", "Runner", "UnitLost", "in_order"]

A = TypeVar("A")
R = TypeVar("R")


class UnitLost(SwarmError):
    """A unit that never came back: every worker that ran it died (killed, or out of memory)."""


class Runner(Protocol):
    """Runs units of work and hands back their results as they complete."""

    @property
    def workers(self) -> int:
        """How many units it runs at once."""
        ...

    @property
    def where(self) -> str:
        """Where the units run, as words for a report (``in this process``, ``on 2 local workers``)."""
        ...

    def run(
        self, fn: Callable[[A], R], units: Sequence[A], name: Callable[[int], str], chunk: int = 1
    ) -> Generator[tuple[int, R], None, None]:
        """``(i, fn(units[i]))`` for every unit, in the order they complete.

        ``name(i)`` names unit ``i`` in the error of a unit lost (:class:`UnitLost`);
        ``chunk`` units go to a worker together (fewer round trips for short units).
        An exception a unit raises is raised here.  Closing the iterator early
        cancels the units not yet done.
        """
        ...


class InProcess:
    """The units one after another in this process, in their order: the baseline every other runner matches."""

    workers = 1
    where = "in this process"

    def run(
        self, fn: Callable[[A], R], units: Sequence[A], name: Callable[[int], str], chunk: int = 1
    ) -> Generator[tuple[int, R], None, None]:
        """``(i, fn(units[i]))`` for each unit in turn (``name`` and ``chunk`` change nothing here)."""
        for i, unit in enumerate(units):
            yield i, fn(unit)


def in_order(results: Iterator[tuple[int, R]]) -> Iterator[R]:
    """The results of :meth:`Runner.run` in unit order: each held until those before it came.

    For a caller whose reading depends on order (fuzzing stops at the first failing
    seed, as one process would); the units still run as they can.
    """
    held: dict[int, R] = {}
    want = 0
    for i, r in results:
        held[i] = r
        while want in held:
            yield held.pop(want)
            want += 1
