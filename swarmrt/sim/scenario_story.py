"""What a scenario run tells as it goes: swarm-relative times, the heal, and the recovery.

Pure: the runner (``swarmrt scenario``) feeds it the seconds since the swarm's
start and what it saw, and prints the lines it returns.

* :func:`at` writes a time as an operator reads it, ``t=+12.4s`` (seconds since the
  run's start), and :func:`swarm_times` rewrites the HLC values of the supervisor's
  verdict texts (``rejoined at (1797919437054335301, 0)``) the same way.
* :class:`Story` says, once every fault fired so far has ended, that the swarm is
  healed (the moment the liveness check counts from), then when the first progress
  came after it: the recovery.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from swarmrt.sim.scenario import PROCESS_ACTIONS, Action

__all__ = ["UNDOING", "Story", "at", "swarm_times"]

UNDOING = frozenset({"heal", "restart", "cont"})  # actions that end a fault rather than start one

# an HLC as the monitor's verdict texts print it, with the "hlc " before it when there is one;
# its wall part has at least 12 digits (nanoseconds since 1970), so that no other pair of numbers matches
_HLC = re.compile(r"(?:hlc )?\((\d{12,}), (\d+)\)")


def at(t: float) -> str:
    """``t`` seconds since the run's start as the runner prints it: ``t=+12.4s`` (``t=-0.3s`` before it)."""
    return f"t={t:+.1f}s"


def swarm_times(text: str, start_ns: int) -> str:
    """``text`` with each HLC value ``(wall_ns, logical)`` written as :func:`at` its wall since ``start_ns``.

    ``"robot 2 rejoined at (1797919437054335301, 0)"`` becomes ``"robot 2 rejoined at t=+12.4s"``;
    ``"(hlc (…), …)"`` becomes ``"(t=+3.0s)"``.  The logical counter only orders events of one
    nanosecond and is left out.
    """
    return _HLC.sub(lambda m: at((int(m.group(1)) - start_ns) / 1e9), text)


@dataclass
class Story:
    """The heal and the recovery of a scenario run, told once each (again after a later fault).

    Feed it each fired action (:meth:`fired`), each tick (:meth:`tick`) and each progress
    transition (:meth:`progressed`); each returns the line to print, or None.
    """

    healed_at: float | None = None  # the end of the last fault, once told
    recovered: bool = False  # the first progress after ``healed_at`` was told
    lasting: dict[str, str] = field(default_factory=dict)  # faults fired for good, not undone: name -> action

    def fired(self, action: Action) -> None:
        """Keep track of the faults that last for good (no ``for``) until an action ends them."""
        step = action.step
        if action.do == "heal":  # ends network faults: the one named, else those of a kind, else all
            named, kind = step.args.get("fault"), step.args.get("kind")
            self.lasting = {n: do for n, do in self.lasting.items() if not _heals(named, kind, n, do)}
        elif action.do in UNDOING:  # restart, cont: the robot's own fault ends
            self.lasting.pop(f"robot {action.robot}", None)
        elif step.for_s is None:
            name = step.id if action.item is not None or action.robot is None else f"robot {action.robot}"
            self.lasting[name] = action.do

    def tick(self, t: float, last_fault_end: float, settled: bool) -> str | None:
        """The heal, once ``t`` has passed the end of every fault fired so far and none waits to be undone.

        Args:
            t: seconds since the run's start.
            last_fault_end: when the last of the faults fired so far ends (the timeline's).
            settled: some fault was fired, and no fault waits for its undoing (a restart, a cont).
        """
        if not settled or t < last_fault_end:
            return None
        if self.healed_at is not None and last_fault_end <= self.healed_at:
            return None
        self.healed_at, self.recovered = last_fault_end, False
        # the tick comes a little after the end (a restart is carried out on the tick after its time)
        since = "here" if at(t) == at(last_fault_end) else f"{at(last_fault_end)}, when it was due"
        if self.lasting:
            return f"== {at(t)} no fault left to end ({', '.join(self.lasting)} for good); liveness counts from {since}"
        return f"== {at(t)} healed: the last fault ended; liveness counts from {since}"

    def progressed(self, t: float, robot: int, label: str) -> str | None:
        """The recovery: the first progress transition at or after the heal (None before the heal, or after)."""
        if self.healed_at is None or self.recovered or t < self.healed_at:
            return None
        self.recovered = True
        return f"== {at(t)} recovered: robot {robot} {label}, {t - self.healed_at:.1f} s after the heal"


def _heals(named: object, kind: object, name: str, do: str) -> bool:
    """Whether a heal of the fault ``named`` and of ``kind`` (None: any) ends the fault ``name`` of action ``do``."""
    if do in PROCESS_ACTIONS or do == "pause-world":  # not a network fault: a heal leaves it
        return False
    if named is not None:  # as Heal.matches: an id names one fault, else a kind, else every one
        return name == named
    return kind in (None, do)
