"""The monitor's statistics: the time robots spend in each transition, and how long verdicts take.

Part of :class:`swarmrt.runtime.monitor.Monitor`; it judges nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from swarmrt.runtime._monitor_records import Event, ms

__all__ = ["Statistics"]


@dataclass
class _Stat:
    """Running mean and variance (Welford)."""

    n: int = 0
    mean: float = 0.0
    m2: float = 0.0

    def add(self, x: float) -> None:
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self.m2 += d * (x - self.mean)

    def std(self) -> float:
        return math.sqrt(self.m2 / (self.n - 1)) if self.n > 1 else 0.0


def _percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile of sorted ``values`` (0.0 for none)."""
    if not values:
        return 0.0
    rank = max(1, math.ceil(q * len(values)))
    return values[rank - 1]


class Statistics:
    """Per-transition timing of ``robots`` robots (HLC wall time from entering a state to leaving it) and delays."""

    def __init__(self, robots: int) -> None:
        self._timing: dict[str, _Stat] = {}
        self._arrival: list[tuple[int, str, int] | None] = [None] * robots  # (incarnation, state, wall ns)
        self._delays: list[float] = []

    def delay(self, ms_: float) -> None:
        """An event was applied ``ms_`` milliseconds after the supervisor decoded it."""
        self._delays.append(ms_)

    def boot(self, e: Event) -> None:
        """Boot event ``e``: its robot entered its state then."""
        self._arrival[e.robot] = (e.restarts, e.dst, e.hlc[0])

    def new_incarnation(self, r: int) -> None:
        """Robot ``r`` restarted: the state it entered before is forgotten."""
        self._arrival[r] = None

    def measure(self, e: Event, after_gap: bool) -> None:
        """Time transition ``e`` from its robot's entry into its source state (not ``after_gap``: steps lost)."""
        arr = self._arrival[e.robot]
        if arr is not None and not after_gap and arr[0] == e.restarts and arr[1] == e.src:
            key = f"{e.src}->{e.dst}"
            self._timing.setdefault(key, _Stat()).add(ms(e.hlc[0] - arr[2]))
        self._arrival[e.robot] = (e.restarts, e.dst, e.hlc[0])

    def timing(self) -> dict[str, dict[str, float]]:
        """Per transition (``src->dst``): how many were timed, the mean and standard deviation in ms."""
        return {key: {"n": s.n, "mean_ms": s.mean, "std_ms": s.std()} for key, s in sorted(self._timing.items())}

    def verdict_delay_ms(self) -> dict[str, Any]:
        """The delay from decoding an event to applying it: median, 99th percentile, maximum, count."""
        delays = sorted(self._delays)
        return {
            "p50": _percentile(delays, 0.50),
            "p99": _percentile(delays, 0.99),
            "max": delays[-1] if delays else 0.0,
            "n": len(delays),
        }
