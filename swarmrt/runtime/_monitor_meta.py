"""The monitor's meta-state: each live robot's current state, the spec's invariants over it, and presence.

An illegal episode (an invariant violated) is reported when it starts and when it ends; a robot
is in the meta-state while it is alive, or out of it after a crash until a newer incarnation
or its liveliness comes back.  Part of :class:`swarmrt.runtime.monitor.Monitor`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from swarmrt.core.spec import Invariant, Spec
from swarmrt.runtime._monitor_records import (
    BOOT,
    HLC,
    Event,
    Findings,
    fmt_hlc,
    fmt_meta,
    fmt_robots,
    ms,
)

__all__ = ["MetaState"]


@dataclass
class _Episode:
    invariant: Invariant
    start: HLC
    robots: set[int]
    meta: tuple[str | None, ...]


class MetaState:
    """The meta-state of ``robots`` robots judged against ``spec``'s invariants; findings go to ``findings``."""

    def __init__(self, spec: Spec, robots: int, findings: Findings) -> None:
        self._spec = spec
        self._findings = findings
        self._of = [frozenset(inv.of) for inv in spec.invariants]
        self.state: list[str | None] = [None] * robots
        self._in_of: list[set[int]] = [set() for _ in spec.invariants]
        self._open: dict[int, _Episode] = {}  # invariant index -> the open illegal episode
        self.intervals: list[dict[str, Any]] = []
        self.episodes: dict[str, int] = {inv.name: 0 for inv in spec.invariants}
        self.alive: set[int] = set()
        self._ever_up: set[int] = set()
        self._crashed: set[int] = set()  # went down, not back up yet
        self.stopping: set[int] = set()  # said "stop": its liveliness loss is a clean shutdown
        self._down_inc: dict[int, int] = {}  # robot out of the meta-state -> the incarnation that went down
        self._upped: set[int] = set()  # out of the meta-state, but its liveliness came back
        self._awaiting_resync: dict[int, int] = {}  # rejoined robot -> rejoin time (ns)

    # ------------------------------------------------------------------ presence

    def came_up(self, r: int, now_ns: int) -> bool:
        """Robot ``r``, not alive, is up at ``now_ns``; True when that is a rejoin after a crash."""
        self.alive.add(r)
        self._ever_up.add(r)
        if r in self._down_inc:
            self._upped.add(r)
        if r in self._crashed:
            self._crashed.discard(r)
            self._awaiting_resync[r] = now_ns
            return True
        return False

    def went_down(self, r: int) -> bool:
        """Robot ``r``, alive, is down; True when it crashed, False for the clean shutdown it announced."""
        self.alive.discard(r)
        if r in self.stopping:
            self.stopping.discard(r)
            return False
        self._crashed.add(r)
        self._awaiting_resync.pop(r, None)
        return True

    def out_of_meta_state(self, r: int, incarnation: int) -> None:
        """Robot ``r`` crashed in incarnation ``incarnation``: out of the meta-state until it is back."""
        self._down_inc[r] = incarnation
        self._upped.discard(r)

    def moved(self, r: int, restarts: int, dst: str) -> None:
        """Robot ``r`` (incarnation ``restarts``) is now in state ``dst``, if it is in the meta-state.

        Back in it after going down: a newer incarnation, or its liveliness came back.
        """
        if r in self._down_inc and (restarts > self._down_inc[r] or r in self._upped):
            del self._down_inc[r]
            self._upped.discard(r)
        if r not in self._down_inc:
            self.set_state(r, dst)

    def check_resynced(self, e: Event, swarm_round: int) -> None:
        """Report a rejoined robot back in step with the swarm (in round ``swarm_round``) at event ``e``."""
        r = e.robot
        since = self._awaiting_resync.get(r)
        if since is None:
            return
        consensus = self._spec.consensus is not None
        if consensus and (e.label == BOOT or e.round < swarm_round):
            return
        del self._awaiting_resync[r]
        took = ms(e.hlc[0] - since)
        where = f" in round {e.round}" if consensus else ""
        self._findings.emit(
            "resynced",
            f"robot {r} is back in step with the swarm{where}, {took:.1f} ms after it rejoined ({e.label})",
            (r,),
            e.round,
            e.hlc,
        )

    # ------------------------------------------------------------------ meta-state and invariants

    def meta_state(self) -> tuple[str | None, ...]:
        """Each robot's current state (None: out of the meta-state)."""
        return tuple(self.state)

    def set_state(self, r: int, state: str | None) -> None:
        """Robot ``r`` is now in ``state`` (None: out of the meta-state)."""
        self.state[r] = state
        for i, of in enumerate(self._of):
            if state is not None and state in of:
                self._in_of[i].add(r)
            else:
                self._in_of[i].discard(r)

    def check_invariants(self, at: HLC, swarm_round: int) -> None:
        """Open or close illegal episodes as of ``at``; the verdicts carry round ``swarm_round``."""
        for i, inv in enumerate(self._spec.invariants):
            inside = self._in_of[i]
            illegal = len(inside) > inv.at_most
            episode = self._open.get(i)
            if illegal and episode is None:
                meta = self.meta_state()
                robots = tuple(sorted(inside))
                self._open[i] = _Episode(inv, at, set(inside), meta)
                self.episodes[inv.name] += 1  # counted once, when it starts
                self._findings.emit(
                    "illegal-meta-state",
                    f"invariant {inv.name} ({inv.describe()}) violated by robots {fmt_robots(robots)}: "
                    f"meta-state {fmt_meta(meta)} since hlc {fmt_hlc(at)}",
                    robots,
                    swarm_round,
                    at,
                )
            elif illegal and episode is not None:
                episode.robots |= inside
            elif episode is not None:
                self._close(i, at, swarm_round)

    def close_all(self, end: HLC, swarm_round: int) -> None:
        """Close every open illegal episode at ``end`` (the run is over); round ``swarm_round``."""
        for idx in sorted(self._open):
            self._close(idx, end, swarm_round)

    def _close(self, i: int, end: HLC, swarm_round: int) -> None:
        ep = self._open.pop(i)
        robots = tuple(sorted(ep.robots))
        duration = ms(end[0] - ep.start[0])
        self.intervals.append(
            {
                "invariant": ep.invariant.name,
                "robots": list(robots),
                "start": list(ep.start),
                "end": list(end),
                "duration_ms": duration,
                "meta_state": list(ep.meta),
            }
        )
        self._findings.emit(
            "illegal-meta-state-end",
            f"invariant {ep.invariant.name} holds again after {duration:.3f} ms "
            f"(robots {fmt_robots(robots)}, hlc {fmt_hlc(ep.start)} .. {fmt_hlc(end)})",
            robots,
            swarm_round,
            ep.start,
            end,
        )
