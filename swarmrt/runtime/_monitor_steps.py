"""The monitor's incarnations and steps: which transitions of which incarnation were applied, and what was lost.

Each robot numbers the transitions of an incarnation (boot is step 0); a gap is counted lost
(``lost-event``), an exact duplicate is ignored, a step counted lost that turns up late is
counted late and not applied, and an event of an incarnation already superseded is dropped.
Part of :class:`swarmrt.runtime.monitor.Monitor`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarmrt.runtime._monitor_records import Event, Findings

__all__ = ["Steps"]

_MAX_TRACKED_GAP = 1024  # a larger gap is counted but its steps are not remembered for late arrivals


@dataclass
class _Incarnation:
    last: int = -1  # highest step applied
    missing: set[int] = field(default_factory=set)  # steps counted lost, in case they arrive late


class Steps:
    """The step counters of ``robots`` robots' incarnations; findings go to ``findings``."""

    def __init__(self, robots: int, findings: Findings) -> None:
        self._findings = findings
        self._incs: dict[tuple[int, int], _Incarnation] = {}
        self.latest: list[int] = [-1] * robots  # newest incarnation seen per robot
        self.lost = 0
        self.late = 0
        self.duplicates = 0
        self.events = 0
        self.transitions = [0] * robots  # real transitions applied (not the pseudo ones), per robot

    def fresh(self, e: Event) -> bool:
        """Whether ``e`` is to be applied: not a duplicate, a late arrival or of a superseded incarnation.

        Those are counted (and the last reported) here.
        """
        r = e.robot
        inc = self._incs.get((r, e.restarts))
        if inc is not None and e.step <= inc.last:
            if e.step in inc.missing:
                inc.missing.discard(e.step)
                self.late += 1
            else:
                self.duplicates += 1
            return False
        if e.restarts < self.latest[r]:
            self.lost += 1
            self._findings.emit(
                "lost-event",
                f"robot {r}: event {e.label} (step {e.step}) of incarnation {e.restarts} arrived after "
                f"incarnation {self.latest[r]} started; dropped",
                (r,),
                e.round,
                e.hlc,
            )
            return False
        return True

    def supersedes(self, e: Event) -> bool:
        """Whether fresh ``e`` starts a newer incarnation of its robot (it becomes the latest)."""
        if e.restarts > self.latest[e.robot]:
            self.latest[e.robot] = e.restarts
            return True
        return False

    def record(self, e: Event) -> bool:
        """Apply fresh ``e``'s step; True when steps before it were lost (counted and reported)."""
        r = e.robot
        key = (r, e.restarts)
        inc = self._incs.get(key)
        if inc is None:
            inc = self._incs[key] = _Incarnation()
        gap = e.step - inc.last - 1
        if gap > 0:
            if gap <= _MAX_TRACKED_GAP:
                inc.missing.update(range(inc.last + 1, e.step))
            self.lost += gap
            self._findings.emit(
                "lost-event",
                f"robot {r} (incarnation {e.restarts}): {gap} event(s) lost before step {e.step} ({e.label})",
                (r,),
                e.round,
                e.hlc,
            )
        inc.last = e.step
        self.events += 1
        return gap > 0
