"""The monitor's liveness check: ``stall`` when no progress label occurs for too long while robots are alive.

Measured from the HLC wall of the last progress, or from the moment the first robot came
alive, to the time the monitor is told at each tick.  Part of :class:`swarmrt.runtime.monitor.Monitor`.
"""

from __future__ import annotations

from collections.abc import Set

from swarmrt.core.spec import Spec
from swarmrt.runtime._monitor_records import HLC, Findings, fmt_hlc, fmt_robots, ms

__all__ = ["Liveness"]


class Liveness:
    """Progress of ``spec``'s swarm, stalled after ``stall_ns`` without any; findings go to ``findings``."""

    def __init__(self, spec: Spec, stall_ns: int, findings: Findings) -> None:
        self._spec = spec
        self._progress = frozenset(spec.progress)
        self._stall_ns = stall_ns
        self._findings = findings
        self._mark: HLC | None = None  # the last progress (or when the swarm came alive)
        self._stalled: HLC | None = None  # the stall's start, while stalled

    def is_progress(self, label: str) -> bool:
        """Whether a transition on ``label`` is progress (a progress label, or its send)."""
        return label in self._progress or (label.endswith("!") and label[:-1] in self._progress)

    def came_alive(self, at: HLC) -> None:
        """The swarm came alive at ``at`` (its first robot is up): the stall clock starts then."""
        if self._mark is None or self._mark < at:
            self._mark = at

    def progress_made(self, at: HLC, alive: Set[int], swarm_round: int) -> None:
        """Progress at ``at``: a stall ends (robots ``alive``, round ``swarm_round``)."""
        if self._stalled is not None:
            start = self._stalled
            self._stalled = None
            self._findings.emit(
                "stall-end",
                f"progress again after {ms(at[0] - start[0]):.0f} ms without any (hlc {fmt_hlc(at)})",
                tuple(sorted(alive)),
                swarm_round,
                start,
                at,
            )
        if self._mark is None or at > self._mark:
            self._mark = at

    def check_stall(self, now_ns: int, alive: Set[int], swarm_round: int) -> None:
        """Report a stall as of ``now_ns`` while robots ``alive`` are (round ``swarm_round``)."""
        if self._stalled is not None or not alive or self._mark is None:
            return
        if now_ns - self._mark[0] < self._stall_ns:
            return
        self._stalled = self._mark
        labels = ", ".join(self._spec.progress) or "none declared"
        self._findings.emit(
            "stall",
            f"no progress ({labels}) for {ms(now_ns - self._mark[0]):.0f} ms while robots "
            f"{fmt_robots(sorted(alive))} are alive (since hlc {fmt_hlc(self._mark)})",
            tuple(sorted(alive)),
            swarm_round,
            self._mark,
        )
