"""The emulation: when each message a robot receives becomes visible, and how long its own work takes.

One :class:`Substrate` per receiving robot, its randomness seeded from ``(seed, me)``
(see :mod:`swarmrt.runtime.substrate` for the streams and why they are separate).
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any

from swarmrt.runtime.substrate._profile import Geometry, IrLink, Profile, WifiLink

__all__ = ["LOSS_REASONS", "Substrate", "SubstrateStats"]

LOSS_REASONS = ("loss", "burst", "range", "cone", "occluded")


@dataclass
class SubstrateStats:
    """What a :class:`Substrate` did, for reports.

    ``delay_count``, ``delay_sum`` and ``delay_sumsq`` are the count, the sum and the sum of
    squares of the delivered messages' delays, in seconds.
    """

    delivered: int = 0  # messages that became visible
    held: int = 0  # delivered late because of a WiFi stall
    lost: dict[str, int] = field(default_factory=lambda: dict.fromkeys(LOSS_REASONS, 0))  # per reason
    delay_count: int = 0
    delay_sum: float = 0.0
    delay_sumsq: float = 0.0

    def note_delay(self, delay: float) -> None:
        """Count one delivered message, visible ``delay`` seconds after it was received."""
        self.delivered += 1
        self.delay_count += 1
        self.delay_sum += delay
        self.delay_sumsq += delay * delay

    def as_dict(self) -> dict[str, Any]:
        """The counters as JSON-ready values, with the delays' count, mean and standard deviation."""
        n = self.delay_count
        mean = self.delay_sum / n if n else 0.0
        var = max(0.0, self.delay_sumsq / n - mean * mean) if n else 0.0
        return {
            "delivered": self.delivered,
            "held": self.held,
            "lost": dict(self.lost),
            "lost_total": sum(self.lost.values()),
            "delay": {
                "count": n,
                "sum": self.delay_sum,
                "sumsq": self.delay_sumsq,
                "mean": mean,
                "std": math.sqrt(var),
            },
        }


_NORMAL = NormalDist()


def _z(rng: random.Random) -> float:
    """One standard normal variate from exactly one uniform (inverse CDF)."""
    return _NORMAL.inv_cdf(max(rng.random(), 1e-300))


class _Stalls:
    """One link's stall schedule: Poisson starts from ``origin``, merged windows [start, end)."""

    def __init__(self, rng: random.Random, rate_hz: float, length_s: float, origin: float) -> None:
        self._rng = rng
        self._rate = rate_hz
        self._len = length_s
        self._next = origin + rng.expovariate(rate_hz)
        self._windows: deque[list[float]] = deque()

    def _materialise(self, until: float) -> None:
        """Add every stall that starts at or before ``until``, merging overlaps."""
        while self._next <= until:
            start, end = self._next, self._next + self._len
            if self._windows and start <= self._windows[-1][1]:
                self._windows[-1][1] = max(self._windows[-1][1], end)
            else:
                self._windows.append([start, end])
            self._next += self._rng.expovariate(self._rate)

    def release(self, t: float, now: float) -> float | None:
        """The end of the stall covering ``t``, or None; windows ending before ``now`` are forgotten."""
        self._materialise(t)
        while self._windows and self._windows[0][1] < now:
            self._windows.popleft()
        if self._windows and self._windows[-1][0] <= t < self._windows[-1][1]:
            # the covering window is the last one (every known start is <= t); complete it first,
            # so that every message it holds is released at the same, final end
            window = self._windows[-1]
            while self._next <= window[1]:
                self._materialise(window[1])
            return window[1]
        return None


class _LinkState:
    __slots__ = ("bad", "last", "rng", "stalls")

    def __init__(self, rng: random.Random, stalls: _Stalls | None) -> None:
        self.rng = rng
        self.stalls = stalls
        self.bad = False  # the GE chain starts good
        self.last = -math.inf  # FIFO: the latest arrival handed out on this link


class Substrate:
    """The substrate as seen by robot ``me``: when each received message becomes visible, and dwell times.

    ``profile`` is the substrate's model; ``seed`` and ``me`` seed its random streams.
    """

    def __init__(self, profile: Profile, seed: int, me: int) -> None:
        self.profile = profile
        self.seed = seed
        self.me = me
        self.stats = SubstrateStats()
        self._links: dict[int, _LinkState] = {}
        self._timing_rng = random.Random(f"{seed}/{me}/timing")
        self._speed = profile.speed
        self._sigma = profile.link.sigma if isinstance(profile.link, WifiLink) else 0.0
        self._dwell: dict[str, tuple[float, float, float]] = {}  # key -> (mean_s, mu, sigma)
        for key, (mean_ms, delta_ms) in profile.timing.items():
            mean_s = mean_ms / 1000.0
            if mean_s > 0 and delta_ms > 0:
                sigma2 = math.log(1.0 + (delta_ms / mean_ms) ** 2)
                self._dwell[key] = (mean_s, math.log(mean_s) - sigma2 / 2.0, math.sqrt(sigma2))
            else:
                self._dwell[key] = (mean_s, 0.0, 0.0)

    # ----------------------------------------------------------------- links

    def _link(self, src: int, now: float) -> _LinkState:
        state = self._links.get(src)
        if state is None:
            link = self.profile.link
            stalls = None
            if isinstance(link, WifiLink) and link.stall_rate_hz > 0 and link.stall_s > 0:
                stall_rng = random.Random(f"{self.seed}/{self.me}/stall/{src}")
                stalls = _Stalls(stall_rng, link.stall_rate_hz * self._speed, link.stall_s / self._speed, now)
            state = _LinkState(random.Random(f"{self.seed}/{self.me}/link/{src}"), stalls)
            self._links[src] = state
        return state

    def arrival(self, src: int, nbytes: int, now: float, geometry: Geometry | None = None) -> float | None:
        """When a message of ``nbytes`` from ``src``, received at ``now``, becomes visible to ``me``; None if lost.

        ``geometry`` matters for IR only (range, cone, occlusion); None means in range and unoccluded.
        """
        if nbytes < 0:
            raise ValueError(f"nbytes must be >= 0, found {nbytes!r}")
        state = self._link(src, now)
        link = self.profile.link
        if isinstance(link, IrLink):
            reason = _geometry_drop(link, geometry)
            if reason is None:
                reason = self._ir_loss(link, state)
            if reason is not None:
                self.stats.lost[reason] += 1
                return None
            delay = (link.base_latency_s + nbytes * 10.0 / link.baud) / self._speed
            t = max(now + delay, state.last)
        else:
            rng = state.rng
            z, u_tail, u_pareto = _z(rng), rng.random(), rng.random()
            base = link.latency_s * math.exp(self._sigma * z) if self._sigma > 0 else link.latency_s
            tail = link.tail_scale_s * (1.0 - u_pareto) ** (-1.0 / link.tail_alpha) if u_tail < link.tail_prob else 0.0
            t = now + (base + tail) / self._speed
            if state.stalls is not None:
                end = state.stalls.release(t, now)
                if end is not None:
                    t = end
                    self.stats.held += 1
            t = max(t, state.last)  # a stall's end is never inside a stall, nor is an earlier arrival
        state.last = t
        self.stats.note_delay(t - now)
        return t

    @staticmethod
    def _ir_loss(link: IrLink, state: _LinkState) -> str | None:
        rng = state.rng
        u_step, u_burst, u_loss = rng.random(), rng.random(), rng.random()
        burst = u_burst < (link.ge_loss_bad if state.bad else link.ge_loss_good)
        state.bad = u_step >= link.ge_p_bad_good if state.bad else u_step < link.ge_p_good_bad
        if u_loss < link.loss:
            return "loss"
        return "burst" if burst else None

    # ----------------------------------------------------------------- timing

    def dwell(self, src_state: str, dst_state: str) -> float | None:
        """Seconds of the robot's own work for ``src_state -> dst_state`` (lognormal from T), None without a row."""
        row = self._dwell.get(f"{src_state}->{dst_state}")
        if row is None:
            return None
        mean_s, mu, sigma = row
        z = _z(self._timing_rng)  # drawn even when the row is exact, so rows never shift each other's samples
        value = math.exp(mu + sigma * z) if sigma > 0 else mean_s
        return value / self._speed


def _geometry_drop(link: IrLink, geometry: Geometry | None) -> str | None:
    if geometry is None:
        return None
    if geometry.occluded:
        return "occluded"
    sx, sy, heading = geometry.src_pose
    dx, dy = geometry.dst_pose[0] - sx, geometry.dst_pose[1] - sy
    dist = math.hypot(dx, dy)
    if dist > link.range_m:
        return "range"
    if link.cone_deg < 360.0 and dist > 0.0:
        off = (math.atan2(dy, dx) - heading + math.pi) % (2.0 * math.pi) - math.pi
        if abs(off) > math.radians(link.cone_deg) / 2.0:
            return "cone"
    return None
