"""The monitor's records: what goes in (:class:`Event`), what comes out (:class:`Verdict`), and the outbox.

Shared by the parts of :class:`swarmrt.runtime.monitor.Monitor` (the reorder buffer and the
judges of the meta-state, the steps, the rounds and liveness), which is where they are
documented; the public names are imported from :mod:`swarmrt.runtime.monitor`.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, TypeGuard

__all__ = [
    "AFTER_ALL",
    "BOOT",
    "DISAGREEMENTS",
    "HLC",
    "KINDS",
    "PSEUDO",
    "RESYNC",
    "STOP",
    "Event",
    "Findings",
    "Verdict",
    "fmt_hlc",
    "fmt_meta",
    "fmt_robots",
    "is_int",
    "ms",
    "same",
    "short",
]

HLC = tuple[int, int]  # (wall ns, logical)

KINDS: tuple[str, ...] = (
    "illegal-meta-state",
    "illegal-meta-state-end",
    "two-masters",
    "foreign-path",
    "unconfirmed-path",
    "queue-regression",
    "round-without-master",
    "stall",
    "stall-end",
    "crash",
    "rejoin",
    "resynced",
    "lost-event",
    "bad-event",
)

DISAGREEMENTS: tuple[str, ...] = ("two-masters", "foreign-path", "queue-regression", "round-without-master")

BOOT = "boot"
RESYNC = "resync"
STOP = "stop"  # a clean shutdown: the liveliness loss that follows is not a crash
PSEUDO = frozenset({BOOT, RESYNC, STOP})
AFTER_ALL = 2**63  # a logical counter no real HLC reaches: deadlines sort after every event of their wall time


@dataclass(frozen=True)
class Event:
    """One robot transition, as the robot published it (see :mod:`swarmrt.runtime.monitor` for the pseudo ones).

    ``robot`` published it, moving from state ``src`` to ``dst`` on ``label`` in round ``round``,
    stamped ``hlc``.
    """

    robot: int
    src: str
    dst: str
    label: str
    round: int
    hlc: HLC
    step: int  # transitions of this incarnation so far (boot is step 0)
    restarts: int  # the incarnation number (0 first)
    master: int = -1  # path receive: the master followed; path send: the sender itself
    path: Hashable = None  # path receive: the path taken; path send: the path sent
    arrived_ns: int = 0  # when the supervisor decoded it (0: not set)


@dataclass(frozen=True)
class Verdict:
    """One finding; ``end`` is None while the condition lasts (or for point findings).

    ``verdict`` is its kind (one of :data:`KINDS`), ``text`` says it in words, ``robots`` are
    the robots concerned, ``round`` the swarm's or the robot's round (-1: none), and ``start``
    the HLC at which the condition began.
    """

    verdict: str
    text: str
    robots: tuple[int, ...]
    round: int
    start: HLC
    end: HLC | None

    def as_dict(self) -> dict[str, Any]:
        """A JSON-serialisable form, for publishing."""
        return {
            "verdict": self.verdict,
            "text": self.text,
            "robots": list(self.robots),
            "round": self.round,
            "start": list(self.start),
            "end": None if self.end is None else list(self.end),
        }


class Findings:
    """The verdicts found since the last look, their counts by kind, and the latest HLC applied.

    Every part of the monitor reports through one of these, so the verdicts come out in the order
    they were found.
    """

    def __init__(self) -> None:
        self.counts: dict[str, int] = dict.fromkeys(KINDS, 0)
        self.last_hlc: HLC | None = None
        self.bad = 0  # malformed inputs ignored
        self._out: list[Verdict] = []

    def emit(
        self, kind: str, text: str, robots: tuple[int, ...], round_: int, start: HLC, end: HLC | None = None
    ) -> None:
        """Report a finding of kind ``kind`` (see :class:`Verdict` for the other arguments)."""
        self.counts[kind] += 1
        self._out.append(Verdict(kind, text, robots, round_, start, end))

    def bad_input(self, what: str) -> None:
        """Count and report an input ignored as malformed; ``what`` says which."""
        self.bad += 1
        self.emit("bad-event", f"bad event ignored: {what}", (), -1, self.last_hlc or (0, 0))

    def see(self, at: HLC) -> None:
        """An input stamped ``at`` was applied: the latest HLC moves on to it if it is later."""
        if self.last_hlc is None or at > self.last_hlc:
            self.last_hlc = at

    def take(self) -> list[Verdict]:
        """The verdicts found since the last call, in order."""
        out, self._out = self._out, []
        return out


def is_int(x: object) -> TypeGuard[int]:
    """Whether ``x`` is an int proper (not a bool)."""
    return isinstance(x, int) and not isinstance(x, bool)


def fmt_hlc(h: HLC) -> str:
    """An HLC as verdict texts show it."""
    return f"({h[0]}, {h[1]})"


def fmt_meta(meta: tuple[str | None, ...]) -> str:
    """A meta-state as verdict texts show it (``-`` for a robot out of it)."""
    return "(" + ", ".join(s if s is not None else "-" for s in meta) + ")"


def fmt_robots(robots: tuple[int, ...] | list[int]) -> str:
    """A list of robots as verdict texts show it."""
    return ", ".join(str(r) for r in robots)


def same(a: object, b: object) -> bool:
    """``a == b``, False when comparing them raises."""
    try:
        return bool(a == b)
    except Exception:  # an odd decoded value must not stop the monitor
        return False


def short(value: object, limit: int = 60) -> str:
    """The repr of ``value``, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def ms(ns: int) -> float:
    """Nanoseconds in milliseconds."""
    return ns / 1_000_000
