"""A finished run played back into the dashboard's :class:`Model`, from its MCAP recordings, at any speed.

:func:`load_run` reads a run directory of ``swarmrt up``: ``run.json`` (the design, the
swarm's size and id, the run's start), every robot's recordings (``robot-N.mcap`` and a
restarted robot's ``robot-N.I.mcap``: its transitions, stamped with its wall clock) and the
supervisor's (``supervisor.mcap``: its verdicts, its presence decisions, and the transitions
as it received them, which fill in what a killed robot's file lost).  A file whose writer
was killed is read up to its last complete record (:func:`swarmrt.runtime.recording.read_records`),
so a run need not be recovered first.  The result is a :class:`Recording`: every input in
time order, on the recorders' clock.

:class:`Replay` feeds a model the inputs up to a position on that clock; :class:`Player`
moves the position with an injected monotonic clock, ``speed`` seconds of the run per
second, pausable.  The model cannot tell a replay from a live swarm, so the same view plays.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmrt.core.argtypes import lookup, quote
from swarmrt.core.errors import UsageError
from swarmrt.ops.dashboard._model import Model
from swarmrt.runtime.monitor import Event
from swarmrt.runtime.recording import EVENT_TOPIC, TRANSITION_TOPIC, VERDICT_TOPIC, read_records
from swarmrt.runtime.run_info import RunInfo

__all__ = ["Item", "Player", "Recording", "Replay", "load_run"]

_ROBOT_FILE = re.compile(r"robot-(\d+)(?:\.(\d+))?\.mcap")


@dataclass(frozen=True)
class Item:
    """One recorded input: at ``at`` (seconds on the recorders' clock), a ``what`` with its ``body``.

    ``what`` is ``transition`` (``body`` an :class:`Event`), ``verdict`` (the verdict's record)
    or ``presence`` (``(robot, alive)``).
    """

    at: float
    what: str
    body: Any


@dataclass(frozen=True)
class Recording:
    """A finished run: its design, size, swarm id and start, and every input in time order."""

    spec_path: str  # the design, as run.json names it
    robots: int | None  # the swarm's size (None: the spec's)
    swarm: str  # the swarm id
    origin: float | None  # the run's start (run.json's start_at_ns), in seconds
    items: tuple[Item, ...]  # in time order (ties: in the order read)

    @property
    def start(self) -> float:
        """The first input's time (the run's start if there is none)."""
        return self.items[0].at if self.items else (self.origin or 0.0)

    @property
    def end(self) -> float:
        """The last input's time: where the recordings end."""
        return self.items[-1].at if self.items else self.start


def _event(rec: dict[str, Any]) -> Event:
    hlc = rec["hlc"]
    return Event(
        robot=int(rec["robot"]),
        src=str(rec["src"]),
        dst=str(rec["dst"]),
        label=str(rec["label"]),
        round=int(rec["round"]),
        hlc=(int(hlc[0]), int(hlc[1])),
        step=int(rec["step"]),
        restarts=int(rec["restarts"]),
        master=int(rec["master"]),
        arrived_ns=int(rec["wall_ns"]),
    )


def _items(path: Path, out: list[Item]) -> None:
    """The inputs recorded in ``path``; a record that is not what its topic says names the file and exits 2."""
    for n, (topic, rec, log_ns) in enumerate(read_records(path)):
        at = log_ns / 1e9
        try:
            if topic == TRANSITION_TOPIC:
                out.append(Item(at, "transition", _event(rec)))
            elif topic == VERDICT_TOPIC:
                out.append(Item(at, "verdict", rec))
            elif topic == EVENT_TOPIC and rec.get("kind") == "presence":
                out.append(Item(at, "presence", (int(rec["robot"]), bool(rec["alive"]))))
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise UsageError(f"{path}: record {n} on {topic}: not a {topic} record ({e!r})") from None


def read_run_json(run_dir: str | Path, flag: str) -> RunInfo:
    """``run_dir``'s run.json, typed; a missing, unreadable or malformed one is a :class:`UsageError`.

    ``flag`` (``--run-dir``, ``--replay``) names where the directory came from when it has no
    run.json at all.
    """
    path = Path(run_dir) / "run.json"
    if not lookup(path.is_file, f"{flag} {quote(str(run_dir))}: cannot be read"):
        raise UsageError(f"{flag} {quote(str(run_dir))}: no run.json there (is it a run of `swarmrt up`?)")
    return RunInfo.from_json(path)


def load_run(run_dir: str | Path) -> Recording:
    """The run recorded in ``run_dir`` (see the module docstring); a bad directory is a :class:`UsageError`."""
    d = Path(run_dir)
    run = read_run_json(run_dir, "--replay")
    files = sorted(p for p in d.glob("robot-*.mcap") if _ROBOT_FILE.fullmatch(p.name))
    if (d / "supervisor.mcap").exists():
        files.append(d / "supervisor.mcap")
    if not files:
        raise UsageError(f"--replay {str(run_dir)!r}: no recordings there (robot-N.mcap, supervisor.mcap)")
    items: list[Item] = []
    for f in files:
        _items(f, items)
    items.sort(key=lambda it: it.at)
    return Recording(
        spec_path=run.spec,
        robots=run.robots if run.robots >= 1 else None,
        swarm=run.swarm,
        origin=run.start_at_ns / 1e9 if run.start_at_ns > 0 else None,
        items=tuple(items),
    )


class Replay:
    """Feeds ``model`` the inputs of ``recording`` up to a position; at the recordings' end the run ends."""

    def __init__(self, recording: Recording, model: Model) -> None:
        self.recording = recording
        self.model = model
        self._next = 0  # the first item not fed yet

    @property
    def done(self) -> bool:
        """Has every input been fed?"""
        return self._next >= len(self.recording.items)

    def feed(self, until: float) -> int:
        """Feed every input at or before ``until``; how many were fed.  Past the end, the run ends there."""
        items = self.recording.items
        fed = 0
        while self._next < len(items) and items[self._next].at <= until:
            it = items[self._next]
            self._next += 1
            fed += 1
            try:
                if it.what == "transition":
                    self.model.on_event(it.body, it.at)
                elif it.what == "verdict":
                    self.model.on_verdict(it.body, it.at)
                else:
                    self.model.on_presence(it.body[0], it.body[1], it.at)
            except (KeyError, TypeError, ValueError):
                self.model.errors += 1
        if self.done and until >= self.recording.end:
            self.model.on_run_end(self.recording.end)
        return fed


class Player:
    """A replay's position: ``speed`` seconds of the run per second of ``clock`` (monotonic), from the run's start.

    ``recording`` gives the start and the end.  Paused, the position stays; :meth:`position`
    never passes the recordings' end.
    """

    def __init__(self, recording: Recording, speed: float, clock: Callable[[], float]) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed!r}")
        self.start = recording.start
        self.end = recording.end
        self.clock = clock
        self.speed = speed
        self.paused = False
        self._base = self.start  # the position when the clock read _since
        self._since = clock()

    def position(self) -> float:
        """Where the replay is now, on the recorders' clock."""
        if self.paused:
            return self._base
        return min(self.end, self._base + (self.clock() - self._since) * self.speed)

    def _rebase(self) -> None:
        self._base = self.position()
        self._since = self.clock()

    def set_speed(self, speed: float) -> None:
        """Play at ``speed`` from here on."""
        self._rebase()
        self.speed = speed

    def set_paused(self, paused: bool) -> None:
        """Pause (the position stays) or play on from where it stands."""
        if paused != self.paused:
            self._rebase()
            self.paused = paused
