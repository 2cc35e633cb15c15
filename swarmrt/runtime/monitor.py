"""The supervisor's pure core: watch a running swarm's FSM transitions and judge them.

The supervisor process subscribes to every robot's transitions and liveliness
tokens, decodes them into :class:`Event` values and presence calls, and feeds
them to a :class:`Monitor`; it publishes the :class:`Verdict` s the monitor
returns.  The monitor does no I/O and reads no clock: every input carries its
time and :meth:`Monitor.tick` is told what time it is, so a recorded run replays
to the same verdicts.

Ordering
--------
Robots publish concurrently, so transitions reach the supervisor out of order.
Every item is buffered and released in hybrid-logical-clock order, ties broken
by (robot, step), once it is older than the reorder window
(``now_ns - hlc.wall >= window_ns``).  Presence changes carry no HLC; they are
ordered at ``(now_ns, 0)``.  Deferred checks are items of the same stream, at
``(deadline, +inf)``: they run after every transition stamped up to their
deadline, so the verdicts depend on the HLC order of the inputs only, not on how
they were batched or when :meth:`Monitor.tick` ran.

A window alone is not enough on a real network: a transition that TCP has to
retransmit arrives hundreds of milliseconds late, after later transitions of
other robots were applied, and the meta-state judged at those would be one that
never existed (a master still "finding" after it sent its path).  So, with
``hold_ns`` > 0, an item is also held until every robot that could still send
something stamped before it has gone past it: each robot's stream arrives in
order (one reliable publisher), so the highest key heard from a robot -- a
transition, or a ``CLOCK`` pulse it sends while it has nothing to publish
(:meth:`Monitor.clock`) -- is a watermark for all it has yet to send.  Robots
whose liveliness is lost are not waited for, and no item waits longer than
``hold_ns`` past its stamp (a silent robot delays the verdicts by that much at
most, then the window rule applies).  ``hold_ns`` = 0 (the default, for the
simulator's in-order bus) keeps the window rule alone.

What is checked
---------------
* the meta-state (each live robot's current state) against the spec's
  invariants: an illegal episode is reported when it starts and when it ends;
* for specs with a consensus block, the consensus: one robot enters the winner
  state per round (``two-masters``); a follower takes the path its round's
  master sent (``foreign-path``; ``unconfirmed-path`` when that path never shows
  up within the grace period); a robot's round never decreases
  (``queue-regression``) -- the round *is* the robot's view of the circular
  queue (:func:`swarmrt.core.consensus.queue`), so this and ``round-without-master``
  (every round below one a robot reports had a master that sent its path, within
  the grace period) check that every robot's view of the queue is consistent;
* liveness and faults: ``stall`` when no progress label occurs for ``stall_ns``
  while robots are alive (the tick's ``now_ns`` against the HLC wall of the last
  progress, or the moment the first robot came alive), ``crash`` / ``rejoin`` from liveliness, ``resynced``
  when a rejoined robot is back in the swarm's round, ``lost-event`` for gaps in
  a robot's step counter or events of an incarnation already superseded.

Rounds across a restart: a robot's durable round may lag the rounds it completed
as a follower (it writes its record only as an acceptor or candidate), so the
``boot`` pseudo-transition may report a lower round; that is harmless and not a
regression.  Within an incarnation every decrease is one, and across
incarnations the ``resync`` pseudo-transition must not report a round below the
one the robot had reached before it went down.

Odd input never raises: malformed events and unknown robots are counted as
``bad-event`` (reported by the next tick); exact duplicates (same robot,
incarnation and step) are ignored, and a step counted lost that turns up late is
counted as late, not applied.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Hashable
from dataclasses import dataclass, field, replace
from typing import Any, TypeGuard

from swarmrt.core.spec import Invariant, Spec
from swarmrt.wire import Envelope

__all__ = [
    "DISAGREEMENTS",
    "HLC",
    "KINDS",
    "Event",
    "Monitor",
    "Verdict",
    "event_of",
    "pulse_of",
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
_PSEUDO = frozenset({BOOT, RESYNC, STOP})
_AFTER_ALL = 2**63  # a logical counter no real HLC reaches: deadlines sort after every event of their wall time
_MAX_TRACKED_GAP = 1024  # a larger gap is counted but its steps are not remembered for late arrivals


@dataclass(frozen=True)
class Event:
    """One robot transition, as the robot published it (see the module docstring for the pseudo ones)."""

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
    """One finding; ``end`` is None while the condition lasts (or for point findings)."""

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


# --------------------------------------------------------------------------- internal records


@dataclass(frozen=True)
class _Presence:
    robot: int
    up: bool
    now_ns: int
    why: str = "liveliness lost"  # of a down: how it was seen (the crash verdict says it)


@dataclass
class _PathCheck:
    """A path receive whose round's master or path was not known when it was applied."""

    event: Event
    done: bool = False


@dataclass
class _RoundCheck:
    """A robot reported ``round`` while an earlier round had no master's path yet."""

    round: int
    event: Event


_Item = Event | _Presence | _PathCheck | _RoundCheck


@dataclass
class _Incarnation:
    last: int = -1  # highest step applied
    missing: set[int] = field(default_factory=set)  # steps counted lost, in case they arrive late


@dataclass
class _Episode:
    invariant: Invariant
    start: HLC
    robots: set[int]
    meta: tuple[str | None, ...]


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


def _is_int(x: object) -> TypeGuard[int]:
    return isinstance(x, int) and not isinstance(x, bool)


def _fmt_hlc(h: HLC) -> str:
    return f"({h[0]}, {h[1]})"


def _fmt_meta(meta: tuple[str | None, ...]) -> str:
    return "(" + ", ".join(s if s is not None else "-" for s in meta) + ")"


def _fmt_robots(robots: tuple[int, ...] | list[int]) -> str:
    return ", ".join(str(r) for r in robots)


def _same(a: object, b: object) -> bool:
    try:
        return bool(a == b)
    except Exception:  # an odd decoded value must not stop the monitor
        return False


def _short(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _ms(ns: int) -> float:
    return ns / 1_000_000


def _percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile of sorted ``values`` (0.0 for none)."""
    if not values:
        return 0.0
    rank = max(1, math.ceil(q * len(values)))
    return values[rank - 1]


# --------------------------------------------------------------------------- the monitor


class Monitor:
    """Judge a swarm's transitions against its spec; deterministic, time passed in."""

    def __init__(
        self,
        spec: Spec,
        robots: int,
        *,
        window_ns: int = 5_000_000,
        stall_ns: int = 10_000_000_000,
        grace_ns: int = 2_000_000_000,
        hold_ns: int = 0,
    ) -> None:
        self.spec = spec
        self.k = robots
        self.window_ns = window_ns
        self.hold_ns = hold_ns
        self.stall_ns = stall_ns
        self.grace_ns = grace_ns
        self.cons = spec.consensus
        self._channel = spec.consensus.path if spec.consensus else "path"  # the spec's word, in verdict texts
        self._states = frozenset(spec.states)
        self._progress = frozenset(spec.progress)
        self._of = [frozenset(inv.of) for inv in spec.invariants]
        self._finding_states = frozenset(s for inv in spec.invariants for s in inv.of)

        self._heap: list[tuple[int, int, int, int, int, _Item]] = []
        self._inc_top: dict[int, tuple[int, HLC | None]] = {}  # robot -> (incarnation, highest key pushed in it)
        self._inc_floor: dict[int, tuple[int, HLC | None]] = {}  # robot -> (incarnation, highest key before it)
        self._seq = 0
        self._stream: list[HLC | None] = [None] * robots  # per robot: the highest key heard (event or pulse)
        self._heard: set[int] = set()  # robots heard from (an event, a pulse or liveliness)
        self._gone: set[int] = set()  # robots whose liveliness is lost, as told (not yet applied)
        self._out: list[Verdict] = []
        self._counts: dict[str, int] = dict.fromkeys(KINDS, 0)
        self._last_hlc: HLC | None = None

        # meta-state and presence
        self._state: list[str | None] = [None] * robots
        self._in_of: list[set[int]] = [set() for _ in spec.invariants]
        self._open: dict[int, _Episode] = {}  # invariant index -> the open illegal episode
        self._intervals: list[dict[str, Any]] = []
        self._episodes: dict[str, int] = {inv.name: 0 for inv in spec.invariants}
        self._alive: set[int] = set()
        self._ever_up: set[int] = set()
        self._crashed: set[int] = set()  # went down, not back up yet
        self._stopping: set[int] = set()  # said "stop": its liveliness loss is a clean shutdown
        self._down_inc: dict[int, int] = {}  # robot out of the meta-state -> the incarnation that went down
        self._upped: set[int] = set()  # out of the meta-state, but its liveliness came back
        self._awaiting_resync: dict[int, int] = {}  # rejoined robot -> rejoin time (ns)

        # incarnations and steps
        self._incs: dict[tuple[int, int], _Incarnation] = {}
        self._latest: list[int] = [-1] * robots  # newest incarnation seen per robot
        self._lost = 0
        self._late = 0
        self._duplicates = 0
        self._bad = 0
        self._events = 0
        self._transitions = [0] * robots

        # rounds and consensus
        self._round: list[int | None] = [None] * robots  # last round of the current incarnation
        self._before: list[int | None] = [None] * robots  # last round reached by earlier incarnations
        self._winners: dict[int, int] = {}  # round -> first robot to enter the winner state
        self._flagged_masters: set[tuple[int, int]] = set()
        self._paths: dict[int, tuple[int, Hashable]] = {}  # round -> (master, path) of the first path send
        self._max_completed = -1
        self._pending_paths: dict[int, list[_PathCheck]] = {}
        self._round_checks: set[int] = set()  # rounds already under a round-without-master check
        self._excused_below = 0  # rounds below this one were reported missing already
        self._episodes_done = 0  # completed path-finding episodes (specs without consensus)

        # liveness
        self._mark: HLC | None = None  # the last progress (or when the swarm came alive)
        self._stalled: HLC | None = None  # the stall's start, while stalled

        # statistics
        self._timing: dict[str, _Stat] = {}
        self._arrival: list[tuple[int, str, int] | None] = [None] * robots  # (incarnation, state, wall ns)
        self._delays: list[float] = []

    # ------------------------------------------------------------------ inputs

    def submit(self, event: Event) -> None:
        """Buffer one transition; it is applied by a later :meth:`tick` or :meth:`finish`."""
        norm = self._validate(event)
        if norm is None:
            return
        wall, logical = self._program_order(norm)
        self._heard_to(norm.robot, (wall, logical))
        self._push(wall, logical, norm.robot, norm.step, norm)

    def clock(self, robot: object, restarts: object, hlc: object) -> None:
        """Robot ``robot`` (incarnation ``restarts``) has published every transition stamped before ``hlc``.

        A watermark (a robot's ``CLOCK`` pulse): with ``hold_ns``, an item is applied only once every
        robot heard from and not gone has a watermark at or past its key.  A pulse of an incarnation
        already superseded says nothing of the current one and is ignored.
        """
        if not (
            _is_int(robot)
            and 0 <= robot < self.k
            and _is_int(restarts)
            and restarts >= 0
            and isinstance(hlc, tuple)
            and len(hlc) == 2
            and all(_is_int(x) for x in hlc)
        ):
            self._bad_input(f"clock pulse of robot {robot!r} (incarnation {restarts!r}) at {hlc!r}")
            return
        cur = self._inc_top.get(robot)
        if cur is not None and restarts < cur[0]:
            return
        self._heard_to(robot, (hlc[0], hlc[1]))

    def _heard_to(self, robot: int, key: HLC) -> None:
        self._heard.add(robot)
        top = self._stream[robot]
        if top is None or key > top:
            self._stream[robot] = key

    def _held(self, entry: tuple[int, int, int, int, int, _Item]) -> bool:
        """Whether the heap entry waits for a robot's stream: one that could still send something stamped
        before it (heard from, not gone, not the entry's own robot) has not gone past it."""
        if not self.hold_ns:
            return False
        key, own = (entry[0], entry[1]), entry[2]
        for r in self._heard:
            if r == own or r in self._gone:
                continue
            top = self._stream[r]
            if top is None or top < key:
                return True
        return False

    def _program_order(self, e: Event) -> HLC:
        """The key ``e`` is ordered by: its HLC, but never before its robot's earlier incarnations' events.

        A restarted robot's clock starts afresh from its physical clock, which may lie below the
        timestamps its previous incarnation had taken from a peer whose clock runs ahead; its boot would
        then sort before its own last transitions of the incarnation before.  Those are released first:
        the new incarnation's events are keyed no lower than just after the older ones.
        """
        r, n = e.robot, e.restarts
        cur = self._inc_top.get(r)
        if cur is not None and n < cur[0]:
            return e.hlc  # a late event of a superseded incarnation: ordered as stamped (and judged late)
        if cur is not None and n > cur[0]:
            older = [k for k in (cur[1], self._inc_floor.get(r, (0, None))[1]) if k is not None]
            if older:
                self._inc_floor[r] = (n, max(older))
            cur = None
        key = e.hlc
        floor = self._inc_floor.get(r)
        if floor is not None and floor[0] == n and floor[1] is not None and key <= floor[1]:
            key = (floor[1][0], floor[1][1] + 1)
        best = cur[1] if cur is not None and cur[1] is not None and cur[1] > key else key
        self._inc_top[r] = (n, best)
        return key

    def robot_up(self, robot: int, now_ns: int) -> None:
        """Robot ``robot`` is up: its liveliness token appeared (with sealed frames from it, over Zenoh)."""
        if _is_int(robot) and 0 <= robot < self.k:
            self._heard.add(robot)
            self._gone.discard(robot)
        self._presence(robot, True, now_ns)

    def robot_down(self, robot: int, now_ns: int, why: str = "liveliness lost") -> None:
        """Robot ``robot`` is down: its liveliness token disappeared, or ``why`` (e.g. its sealed frames stopped).

        ``why`` goes into the crash verdict's text, so it must say how the loss was seen.
        """
        if _is_int(robot) and 0 <= robot < self.k:
            self._gone.add(robot)
        self._presence(robot, False, now_ns, why if isinstance(why, str) and why else "liveliness lost")

    def tick(self, now_ns: int) -> list[Verdict]:
        """Apply every buffered item older than the reorder window; run the time-based checks."""
        self._release(now_ns, everything=False)
        self._check_stall(now_ns)
        return self._take()

    def finish(self, now_ns: int) -> list[Verdict]:
        """Apply everything still buffered, close open illegal intervals at the last HLC seen."""
        self._release(now_ns, everything=True)
        self._check_stall(now_ns)
        end = self._last_hlc if self._last_hlc is not None else (now_ns, 0)
        for idx in sorted(self._open):
            self._close(idx, end)
        return self._take()

    # ------------------------------------------------------------------ queries

    def next_release_ns(self) -> int | None:
        """The wall time of the earliest buffered item (it is released at that + ``window_ns``), or None.

        An item held for a robot's stream (see ``hold_ns``) counts as stamped ``hold_ns - window_ns``
        later: new input may release it sooner, and that input says so itself.
        """
        if not self._heap:
            return None
        wall = self._heap[0][0]
        return wall + max(0, self.hold_ns - self.window_ns) if self._held(self._heap[0]) else wall

    def meta_state(self) -> tuple[str | None, ...]:
        return tuple(self._state)

    def alive(self) -> frozenset[int]:
        return frozenset(self._alive)

    def summary(self) -> dict[str, Any]:
        c = self._counts
        rounds_completed = len(self._paths) if self.cons is not None else self._episodes_done
        masters = dict(self._winners)
        for r, (m, _p) in self._paths.items():
            masters.setdefault(r, m)
        delays = sorted(self._delays)
        return {
            "rounds_completed": rounds_completed,
            "illegal_meta_states": sum(self._episodes.values()),
            "illegal_by_invariant": dict(self._episodes),
            "illegal_intervals": [dict(iv) for iv in self._intervals],
            "consensus_disagreements": sum(c[k] for k in DISAGREEMENTS),
            "disagreements_by_kind": {k: c[k] for k in DISAGREEMENTS},
            "unconfirmed_paths": c["unconfirmed-path"],
            "stalls": c["stall"],
            "crashes": c["crash"],
            "rejoins": c["rejoin"],
            "resyncs": c["resynced"],
            "lost_events": self._lost,
            "late_events": self._late,
            "duplicates": self._duplicates,
            "bad_events": self._bad,
            "events": self._events,
            "transitions_per_robot": list(self._transitions),
            "masters": {r: masters[r] for r in sorted(masters)},
            "timing": {
                key: {"n": s.n, "mean_ms": s.mean, "std_ms": s.std()} for key, s in sorted(self._timing.items())
            },
            "verdict_delay_ms": {
                "p50": _percentile(delays, 0.50),
                "p99": _percentile(delays, 0.99),
                "max": delays[-1] if delays else 0.0,
                "n": len(delays),
            },
        }

    # ------------------------------------------------------------------ buffering

    def _push(self, wall: int, logical: int, robot: int, step: int, item: _Item) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (wall, logical, robot, step, self._seq, item))

    def _presence(self, robot: object, up: bool, now_ns: object, why: str = "liveliness lost") -> None:
        if not (isinstance(robot, int) and _is_int(robot) and _is_int(now_ns) and 0 <= robot < self.k):
            self._bad_input(f"presence {'up' if up else 'down'} of robot {robot!r} at {now_ns!r}")
            return
        assert isinstance(now_ns, int)
        self._push(now_ns, 0, robot, -1, _Presence(robot, up, now_ns, why[:200]))

    def _release(self, now_ns: int, *, everything: bool) -> None:
        heap = self._heap
        while heap and (everything or now_ns - heap[0][0] >= self.window_ns):
            if not everything and now_ns - heap[0][0] < self.hold_ns and self._held(heap[0]):
                break
            *_, item = heapq.heappop(heap)
            if isinstance(item, Event):
                self._apply_event(item, now_ns)
            elif isinstance(item, _Presence):
                self._apply_presence(item)
            elif isinstance(item, _PathCheck):
                self._expire_path_check(item)
            else:
                self._run_round_check(item)

    def _take(self) -> list[Verdict]:
        out, self._out = self._out, []
        return out

    def _emit(
        self, kind: str, text: str, robots: tuple[int, ...], round_: int, start: HLC, end: HLC | None = None
    ) -> None:
        self._counts[kind] += 1
        self._out.append(Verdict(kind, text, robots, round_, start, end))

    def _bad_input(self, what: str) -> None:
        self._bad += 1
        self._emit("bad-event", f"bad event ignored: {what}", (), -1, self._last_hlc or (0, 0))

    def _validate(self, event: object) -> Event | None:
        if type(event) is Event:  # the usual event, checked flat: exact types only, else the checks below decide
            stamp = event.hlc
            if (
                type(stamp) is tuple
                and len(stamp) == 2
                and type(stamp[0]) is int
                and type(stamp[1]) is int
                and type(event.robot) is int
                and type(event.round) is int
                and type(event.step) is int
                and type(event.restarts) is int
                and type(event.master) is int
                and type(event.arrived_ns) is int
                and type(event.src) is str
                and type(event.dst) is str
                and type(event.label) is str
                and 0 <= event.robot < self.k
                and event.src in self._states
                and event.dst in self._states
                and event.step >= 0
                and event.restarts >= 0
            ):
                return event
        if not isinstance(event, Event):
            self._bad_input(f"not an event: {type(event).__name__}")
            return None
        e = event
        hlc: object = e.hlc
        ok_hlc = isinstance(hlc, (tuple, list)) and len(hlc) == 2 and all(_is_int(x) for x in hlc)
        ints = all(_is_int(x) for x in (e.robot, e.round, e.step, e.restarts, e.master, e.arrived_ns))
        strs = all(isinstance(x, str) for x in (e.src, e.dst, e.label))
        if not (ok_hlc and ints and strs):
            self._bad_input(f"malformed fields in {e!r}")
            return None
        if not 0 <= e.robot < self.k:
            self._bad_input(f"robot {e.robot} is not one of robots 0..{self.k - 1}")
            return None
        if e.src not in self._states or e.dst not in self._states:
            self._bad_input(f"robot {e.robot}: unknown state in {e.src!r} -> {e.dst!r} ({e.label})")
            return None
        if e.step < 0 or e.restarts < 0:
            self._bad_input(f"robot {e.robot}: negative step or incarnation in {e!r}")
            return None
        assert isinstance(hlc, (tuple, list))
        return e if isinstance(hlc, tuple) else replace(e, hlc=(hlc[0], hlc[1]))

    # ------------------------------------------------------------------ presence

    def _apply_presence(self, p: _Presence) -> None:
        at = (p.now_ns, 0)
        self._see(at)
        r = p.robot
        if p.up:
            if r in self._alive:
                return
            if not self._alive and (self._mark is None or self._mark < at):
                self._mark = at  # the swarm came alive: the stall clock starts now
            self._alive.add(r)
            self._ever_up.add(r)
            if r in self._down_inc:
                self._upped.add(r)
            if r in self._crashed:
                self._crashed.discard(r)
                self._awaiting_resync[r] = p.now_ns
                self._emit("rejoin", f"robot {r} rejoined at {_fmt_hlc(at)}", (r,), self._round_or(r), at)
            return
        if r not in self._alive:
            return
        self._alive.discard(r)
        if r in self._stopping:
            self._stopping.discard(r)
            self._set_state(r, None)
            self._check_invariants(at)
            return
        self._crashed.add(r)
        self._awaiting_resync.pop(r, None)
        self._emit("crash", f"robot {r} crashed ({p.why}) in state {self._state[r]}", (r,), self._round_or(r), at)
        self._down_inc[r] = self._latest[r]
        self._upped.discard(r)
        self._set_state(r, None)
        self._check_invariants(at)

    def _round_or(self, robot: int) -> int:
        r = self._round[robot]
        return r if r is not None else -1

    # ------------------------------------------------------------------ events

    def _see(self, at: HLC) -> None:
        if self._last_hlc is None or at > self._last_hlc:
            self._last_hlc = at

    def _apply_event(self, e: Event, now_ns: int) -> None:
        r = e.robot
        key = (r, e.restarts)
        inc = self._incs.get(key)
        if inc is not None and e.step <= inc.last:
            if e.step in inc.missing:
                inc.missing.discard(e.step)
                self._late += 1
            else:
                self._duplicates += 1
            return
        if e.restarts < self._latest[r]:
            self._lost += 1
            self._emit(
                "lost-event",
                f"robot {r}: event {e.label} (step {e.step}) of incarnation {e.restarts} arrived after "
                f"incarnation {self._latest[r]} started; dropped",
                (r,),
                e.round,
                e.hlc,
            )
            return
        self._see(e.hlc)
        if e.restarts > self._latest[r]:
            self._new_incarnation(r)
            self._latest[r] = e.restarts
        if inc is None:
            inc = self._incs[key] = _Incarnation()
        gap = e.step - inc.last - 1
        if gap > 0:
            if gap <= _MAX_TRACKED_GAP:
                inc.missing.update(range(inc.last + 1, e.step))
            self._lost += gap
            self._emit(
                "lost-event",
                f"robot {r} (incarnation {e.restarts}): {gap} event(s) lost before step {e.step} ({e.label})",
                (r,),
                e.round,
                e.hlc,
            )
        inc.last = e.step
        self._events += 1
        if e.arrived_ns > 0:
            self._delays.append(_ms(now_ns - e.arrived_ns))

        pseudo = e.label in _PSEUDO
        if not pseudo:
            self._transitions[r] += 1
            self._measure(e, gap > 0)
        elif e.label == BOOT:
            self._arrival[r] = (e.restarts, e.dst, e.hlc[0])
            self._stopping.discard(r)
        elif e.label == STOP:
            self._stopping.add(r)

        # back in the meta-state after going down: a newer incarnation, or liveliness came back
        if r in self._down_inc and (e.restarts > self._down_inc[r] or r in self._upped):
            del self._down_inc[r]
            self._upped.discard(r)
        if r not in self._down_inc:
            self._set_state(r, e.dst)
        if not pseudo and e.src in self._finding_states and e.dst != e.src:
            self._episodes_done += 1

        if self.cons is not None and e.round >= 0:
            self._check_round(e)
            self._check_consensus(e)
        self._check_resynced(e)
        if not pseudo and self._is_progress(e.label):
            self._progress_made(e.hlc)
        self._check_invariants(e.hlc)

    def _new_incarnation(self, r: int) -> None:
        last = self._round[r]
        if last is not None:
            before = self._before[r]
            self._before[r] = last if before is None else max(before, last)
        self._round[r] = None
        self._arrival[r] = None

    def _measure(self, e: Event, after_gap: bool) -> None:
        arr = self._arrival[e.robot]
        if arr is not None and not after_gap and arr[0] == e.restarts and arr[1] == e.src:
            key = f"{e.src}->{e.dst}"
            self._timing.setdefault(key, _Stat()).add(_ms(e.hlc[0] - arr[2]))
        self._arrival[e.robot] = (e.restarts, e.dst, e.hlc[0])

    def _is_progress(self, label: str) -> bool:
        return label in self._progress or (label.endswith("!") and label[:-1] in self._progress)

    # ------------------------------------------------------------------ meta-state and invariants

    def _set_state(self, r: int, state: str | None) -> None:
        self._state[r] = state
        for i, of in enumerate(self._of):
            if state is not None and state in of:
                self._in_of[i].add(r)
            else:
                self._in_of[i].discard(r)

    def _check_invariants(self, at: HLC) -> None:
        for i, inv in enumerate(self.spec.invariants):
            inside = self._in_of[i]
            illegal = len(inside) > inv.at_most
            episode = self._open.get(i)
            if illegal and episode is None:
                meta = self.meta_state()
                robots = tuple(sorted(inside))
                self._open[i] = _Episode(inv, at, set(inside), meta)
                self._episodes[inv.name] += 1  # counted once, when it starts
                self._emit(
                    "illegal-meta-state",
                    f"invariant {inv.name} ({inv.describe()}) violated by robots {_fmt_robots(robots)}: "
                    f"meta-state {_fmt_meta(meta)} since hlc {_fmt_hlc(at)}",
                    robots,
                    self._swarm_round(),
                    at,
                )
            elif illegal and episode is not None:
                episode.robots |= inside
            elif episode is not None:
                self._close(i, at)

    def _close(self, i: int, end: HLC) -> None:
        ep = self._open.pop(i)
        robots = tuple(sorted(ep.robots))
        duration = _ms(end[0] - ep.start[0])
        self._intervals.append(
            {
                "invariant": ep.invariant.name,
                "robots": list(robots),
                "start": list(ep.start),
                "end": list(end),
                "duration_ms": duration,
                "meta_state": list(ep.meta),
            }
        )
        self._emit(
            "illegal-meta-state-end",
            f"invariant {ep.invariant.name} holds again after {duration:.3f} ms "
            f"(robots {_fmt_robots(robots)}, hlc {_fmt_hlc(ep.start)} .. {_fmt_hlc(end)})",
            robots,
            self._swarm_round(),
            ep.start,
            end,
        )

    def _swarm_round(self) -> int:
        return self._max_completed + 1 if self.cons is not None else -1

    # ------------------------------------------------------------------ rounds: the queue's view

    def _check_round(self, e: Event) -> None:
        r = e.robot
        if e.label == BOOT:  # the durable round may lag the rounds completed as a follower
            self._round[r] = e.round
            return
        base = self._round[r]
        what = "in this incarnation"
        if e.label == RESYNC:
            before = self._before[r]
            if before is not None and (base is None or before > base):
                base, what = before, "before it restarted"
            self._before[r] = None
        if base is not None and e.round < base:
            self._emit(
                "queue-regression",
                f"robot {r}: round went back from {base} ({what}) to {e.round} at {e.label} (hlc {_fmt_hlc(e.hlc)})",
                (r,),
                e.round,
                e.hlc,
            )
        self._round[r] = e.round

    def _check_consensus(self, e: Event) -> None:
        cons = self.cons
        assert cons is not None
        r, rnd = e.robot, e.round
        if e.label not in _PSEUDO and e.dst == cons.winner and e.src != cons.winner:
            self._master_claim(r, rnd, e.hlc, f"entered {cons.winner}")
        if e.label == f"{cons.path}!":
            self._path_sent(e)
        elif e.label == f"{cons.path}?":
            self._path_taken(e)
        # not on boot: a restarted robot's clock starts afresh, so its boot may be stamped before the very path
        # it learnt its round from (a peer's clock may run ahead); its resync, after hearing peers, is checked
        if e.label != BOOT and rnd > self._complete_prefix() and rnd not in self._round_checks:
            self._round_checks.add(rnd)
            check = _RoundCheck(rnd, e)
            self._push(e.hlc[0] + self.grace_ns, _AFTER_ALL, self.k, 0, check)

    def _master_claim(self, r: int, rnd: int, at: HLC, how: str) -> None:
        first = self._winners.setdefault(rnd, r)
        if first == r or (rnd, r) in self._flagged_masters:
            return
        self._flagged_masters.add((rnd, r))
        self._emit(
            "two-masters",
            f"round {rnd}: robot {r} {how} while robot {first} is already its master (hlc {_fmt_hlc(at)})",
            (first, r),
            rnd,
            at,
        )

    def _path_sent(self, e: Event) -> None:
        rnd = e.round
        self._master_claim(e.robot, rnd, e.hlc, f"sent a {self._channel}")
        if rnd in self._paths:
            return
        self._paths[rnd] = (e.robot, e.path)
        self._max_completed = max(self._max_completed, rnd)
        for check in self._pending_paths.pop(rnd, []):
            check.done = True
            self._judge_path(check.event)

    def _path_taken(self, e: Event) -> None:
        rnd = e.round
        known = self._paths.get(rnd)
        master = known[0] if known is not None else self._winners.get(rnd)
        if known is not None or (master is not None and e.master != master):
            self._judge_path(e)
            return
        check = _PathCheck(e)
        self._pending_paths.setdefault(rnd, []).append(check)
        self._push(e.hlc[0] + self.grace_ns, _AFTER_ALL, self.k, 0, check)

    def _judge_path(self, e: Event) -> None:
        rnd = e.round
        known = self._paths.get(rnd)
        master = known[0] if known is not None else self._winners.get(rnd)
        if master is not None and e.master != master:
            why = f"follows robot {e.master}, but round {rnd}'s master is robot {master}"
        elif known is not None and not _same(e.path, known[1]):
            why = f"took {self._channel} {_short(e.path)}, but master {known[0]} sent {_short(known[1])}"
        else:
            return
        robots = tuple(sorted({e.robot, e.master} | ({master} if master is not None and master >= 0 else set())))
        self._emit("foreign-path", f"round {rnd}: robot {e.robot} {why} (hlc {_fmt_hlc(e.hlc)})", robots, rnd, e.hlc)

    def _expire_path_check(self, check: _PathCheck) -> None:
        if check.done:
            return
        check.done = True
        e = check.event
        pending = self._pending_paths.get(e.round, [])
        if check in pending:
            pending.remove(check)
        self._emit(
            "unconfirmed-path",
            f"round {e.round}: robot {e.robot} follows robot {e.master}'s {self._channel}, but no master's "
            f"{self._channel} of that round "
            f"was seen within {_ms(self.grace_ns):.0f} ms (hlc {_fmt_hlc(e.hlc)})",
            (e.robot,),
            e.round,
            e.hlc,
        )

    def _complete_prefix(self) -> int:
        """The lowest round that has no master's path yet (or was not reported missing already)."""
        q = self._excused_below
        while q in self._paths:
            q += 1
        self._excused_below = q  # rounds below are complete: nothing to recheck there
        return q

    def _run_round_check(self, check: _RoundCheck) -> None:
        self._round_checks.discard(check.round)
        lo = self._complete_prefix()
        hi = check.round
        if hi <= lo:
            return
        missing = [q for q in range(lo, min(hi, lo + 6)) if q not in self._paths]
        n_missing = (hi - lo) - sum(1 for q in self._paths if lo <= q < hi)
        self._excused_below = hi
        if n_missing <= 0:
            return
        e = check.event
        shown = ", ".join(str(q) for q in missing[:5]) + (", ..." if n_missing > 5 else "")
        self._emit(
            "round-without-master",
            f"robot {e.robot} reports round {hi}, but round(s) {shown} had no master's {self._channel} within "
            f"{_ms(self.grace_ns):.0f} ms (hlc {_fmt_hlc(e.hlc)})",
            (e.robot,),
            missing[0] if missing else lo,
            e.hlc,
        )

    # ------------------------------------------------------------------ faults and liveness

    def _check_resynced(self, e: Event) -> None:
        r = e.robot
        since = self._awaiting_resync.get(r)
        if since is None:
            return
        if self.cons is not None and (e.label == BOOT or e.round < self._max_completed + 1):
            return
        del self._awaiting_resync[r]
        took = _ms(e.hlc[0] - since)
        where = f" in round {e.round}" if self.cons is not None else ""
        self._emit(
            "resynced",
            f"robot {r} is back in step with the swarm{where}, {took:.1f} ms after it rejoined ({e.label})",
            (r,),
            e.round,
            e.hlc,
        )

    def _progress_made(self, at: HLC) -> None:
        if self._stalled is not None:
            start = self._stalled
            self._stalled = None
            self._emit(
                "stall-end",
                f"progress again after {_ms(at[0] - start[0]):.0f} ms without any (hlc {_fmt_hlc(at)})",
                tuple(sorted(self._alive)),
                self._swarm_round(),
                start,
                at,
            )
        if self._mark is None or at > self._mark:
            self._mark = at

    def _check_stall(self, now_ns: int) -> None:
        if self._stalled is not None or not self._alive or self._mark is None:
            return
        if now_ns - self._mark[0] < self.stall_ns:
            return
        self._stalled = self._mark
        labels = ", ".join(self.spec.progress) or "none declared"
        self._emit(
            "stall",
            f"no progress ({labels}) for {_ms(now_ns - self._mark[0]):.0f} ms while robots "
            f"{_fmt_robots(sorted(self._alive))} are alive (since hlc {_fmt_hlc(self._mark)})",
            tuple(sorted(self._alive)),
            self._swarm_round(),
            self._mark,
        )


def pulse_of(env: Envelope) -> tuple[int, int, HLC]:
    """The arguments of :meth:`Monitor.clock` for a robot's CLOCK envelope (already opened and checked)."""
    return env.sender, int(env.body["restarts"]), (env.hlc.wall, env.hlc.logical)


def event_of(env: Envelope, arrived_ns: int) -> Event:
    """The monitor's view of a robot's TRANSITION envelope (already opened and checked)."""
    b = env.body
    return Event(
        robot=env.sender,
        src=str(b["src"]),
        dst=str(b["dst"]),
        label=str(b["label"]),
        round=env.round,
        hlc=(env.hlc.wall, env.hlc.logical),
        step=int(b["step"]),
        restarts=int(b["restarts"]),
        master=int(b["master"]),
        path=b["path"],
        arrived_ns=arrived_ns,
    )
