"""The dashboard's memory of the recent past: the event log, each robot's states over time, the illegal intervals.

:class:`History` is kept by :class:`~swarmrt.ops.dashboard.Model`; everything it holds is
bounded (the log and every robot's lane keep their newest entries), so a dashboard left
open for days uses no more memory than one open for a minute.
"""

from __future__ import annotations

from collections import deque

from swarmrt.ops.dashboard._snapshot import LogRow

__all__ = ["History"]


class History:
    """The event log (``log`` rows at most), ``k`` lanes of state changes (``lane`` each) and illegal intervals.

    A lane holds ``(since, state)`` pairs, oldest first; ``state`` None means the robot's state
    was unknown from then on (it went down without announcing a stop).  Raises
    :exc:`ValueError` on a ``k``, ``log`` or ``lane`` below 1.
    """

    def __init__(self, k: int, *, log: int = 500, lane: int = 256, intervals: int = 64) -> None:
        if k < 1 or log < 1 or lane < 1 or intervals < 1:
            raise ValueError("k, log, lane and intervals must be >= 1")
        self.log: deque[LogRow] = deque(maxlen=log)
        self.lanes: list[deque[tuple[float, str | None]]] = [deque(maxlen=lane) for _ in range(k)]
        self.illegal: deque[tuple[float, float | None]] = deque(maxlen=intervals)

    def note(self, row: LogRow) -> None:
        """Append ``row`` to the event log (the oldest row goes when it is full)."""
        self.log.append(row)

    def enter(self, robot: int, state: str | None, at: float) -> None:
        """Robot ``robot`` is in ``state`` (None: unknown) from ``at`` on; a repeat of its last state is not kept."""
        lane = self.lanes[robot]
        if lane and lane[-1][1] == state:
            return
        lane.append((at, state))

    def judge(self, illegal: bool, at: float) -> bool:
        """The meta-state is ``illegal`` (or not) from ``at`` on; True when that opened or closed an interval."""
        open_ = bool(self.illegal) and self.illegal[-1][1] is None
        if illegal and not open_:
            self.illegal.append((at, None))
            return True
        if not illegal and open_:
            start, _ = self.illegal[-1]
            self.illegal[-1] = (start, max(start, at))
            return True
        return False
