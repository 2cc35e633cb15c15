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

from dataclasses import dataclass, replace
from typing import Any

from swarmrt.core.spec import Spec
from swarmrt.runtime._monitor_liveness import Liveness
from swarmrt.runtime._monitor_meta import MetaState
from swarmrt.runtime._monitor_records import (
    AFTER_ALL,
    BOOT,
    DISAGREEMENTS,
    HLC,
    KINDS,
    PSEUDO,
    STOP,
    Event,
    Findings,
    Verdict,
    fmt_hlc,
    is_int,
    ms,
)
from swarmrt.runtime._monitor_reorder import ReorderBuffer
from swarmrt.runtime._monitor_rounds import PathCheck, RoundCheck, Rounds
from swarmrt.runtime._monitor_stats import Statistics
from swarmrt.runtime._monitor_steps import Steps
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


@dataclass(frozen=True)
class _Presence:
    robot: int
    up: bool
    now_ns: int
    why: str = "liveliness lost"  # of a down: how it was seen (the crash verdict says it)


_Item = Event | _Presence | PathCheck | RoundCheck


class Monitor:
    """Judge a swarm's transitions against its spec; deterministic, time passed in.

    It judges the transitions of ``robots`` robots running ``spec``.  ``window_ns`` is the
    reorder window, ``hold_ns`` the longest an item waits for the robots' watermarks (0: the
    window alone; see the module docstring, "Ordering"), ``stall_ns`` how long without
    progress is a stall, and ``grace_ns`` how long a round's master's path may take to show up.

    It composes one part per idea: the reorder buffer, the meta-state and presence, the
    incarnations and their steps, the rounds and consensus, liveness, and the statistics; all
    report their findings to one outbox, in the order they are found.
    """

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
        self._states = frozenset(spec.states)
        self._findings = Findings()
        self._buffer: ReorderBuffer[_Item] = ReorderBuffer(robots, window_ns, hold_ns)
        self._meta = MetaState(spec, robots, self._findings)
        self._steps = Steps(robots, self._findings)
        self._rounds = Rounds(spec, robots, self._findings, grace_ns, self._schedule)
        self._liveness = Liveness(spec, stall_ns, self._findings)
        self._stats = Statistics(robots)

    # ------------------------------------------------------------------ inputs

    def submit(self, event: Event) -> None:
        """Buffer one transition; it is applied by a later :meth:`tick` or :meth:`finish`."""
        norm = self._validate(event)
        if norm is None:
            return
        wall, logical = self._buffer.program_order(norm.robot, norm.restarts, norm.hlc)
        self._buffer.heard_to(norm.robot, (wall, logical))
        self._buffer.push(wall, logical, norm.robot, norm.step, norm)

    def clock(self, robot: object, restarts: object, hlc: object) -> None:
        """Robot ``robot`` (incarnation ``restarts``) has published every transition stamped before ``hlc``.

        A watermark (a robot's ``CLOCK`` pulse): with ``hold_ns``, an item is applied only once every
        robot heard from and not gone has a watermark at or past its key.  A pulse of an incarnation
        already superseded says nothing of the current one and is ignored.
        """
        if not (
            is_int(robot)
            and 0 <= robot < self.k
            and is_int(restarts)
            and restarts >= 0
            and isinstance(hlc, tuple)
            and len(hlc) == 2
            and all(is_int(x) for x in hlc)
        ):
            self._findings.bad_input(f"clock pulse of robot {robot!r} (incarnation {restarts!r}) at {hlc!r}")
            return
        cur = self._buffer.incarnation(robot)
        if cur is not None and restarts < cur:
            return
        self._buffer.heard_to(robot, (hlc[0], hlc[1]))

    def robot_up(self, robot: int, now_ns: int) -> None:
        """Robot ``robot`` is up: its liveliness token appeared (with sealed frames from it, over Zenoh)."""
        if is_int(robot) and 0 <= robot < self.k:
            self._buffer.up(robot)
        self._presence(robot, True, now_ns)

    def robot_down(self, robot: int, now_ns: int, why: str = "liveliness lost") -> None:
        """Robot ``robot`` is down: its liveliness token disappeared, or ``why`` (e.g. its sealed frames stopped).

        ``why`` goes into the crash verdict's text, so it must say how the loss was seen.
        """
        if is_int(robot) and 0 <= robot < self.k:
            self._buffer.gone(robot)
        self._presence(robot, False, now_ns, why if isinstance(why, str) and why else "liveliness lost")

    def tick(self, now_ns: int) -> list[Verdict]:
        """Apply every buffered item older than the reorder window; run the time-based checks."""
        self._release(now_ns, everything=False)
        self._check_stall(now_ns)
        return self._findings.take()

    def finish(self, now_ns: int) -> list[Verdict]:
        """Apply everything still buffered, close open illegal intervals at the last HLC seen."""
        self._release(now_ns, everything=True)
        self._check_stall(now_ns)
        last = self._findings.last_hlc
        self._meta.close_all(last if last is not None else (now_ns, 0), self._rounds.swarm_round())
        return self._findings.take()

    # ------------------------------------------------------------------ queries

    def next_release_ns(self) -> int | None:
        """The wall time of the earliest buffered item (it is released at that + ``window_ns``), or None.

        An item held for a robot's stream (see ``hold_ns``) counts as stamped ``hold_ns - window_ns``
        later: new input may release it sooner, and that input says so itself.
        """
        return self._buffer.next_release_ns()

    def meta_state(self) -> tuple[str | None, ...]:
        """Each robot's current state, as applied so far (None: not alive, or out of the meta-state)."""
        return self._meta.meta_state()

    def alive(self) -> frozenset[int]:
        """The robots alive, as applied so far."""
        return frozenset(self._meta.alive)

    def summary(self) -> dict[str, Any]:
        """The run so far in numbers: rounds, illegal episodes, disagreements, faults, events, timing."""
        c = self._findings.counts
        steps = self._steps
        return {
            "rounds_completed": self._rounds.completed(),
            "illegal_meta_states": sum(self._meta.episodes.values()),
            "illegal_by_invariant": dict(self._meta.episodes),
            "illegal_intervals": [dict(iv) for iv in self._meta.intervals],
            "consensus_disagreements": sum(c[k] for k in DISAGREEMENTS),
            "disagreements_by_kind": {k: c[k] for k in DISAGREEMENTS},
            "unconfirmed_paths": c["unconfirmed-path"],
            "stalls": c["stall"],
            "crashes": c["crash"],
            "rejoins": c["rejoin"],
            "resyncs": c["resynced"],
            "lost_events": steps.lost,
            "late_events": steps.late,
            "duplicates": steps.duplicates,
            "bad_events": self._findings.bad,
            "events": steps.events,
            "transitions_per_robot": list(steps.transitions),
            "masters": self._rounds.masters(),
            "timing": self._stats.timing(),
            "verdict_delay_ms": self._stats.verdict_delay_ms(),
        }

    # ------------------------------------------------------------------ buffering

    def _schedule(self, deadline: int, check: PathCheck | RoundCheck) -> None:
        # a deferred check is an item of the stream at (deadline, +inf): after every event stamped up to it
        self._buffer.push(deadline, AFTER_ALL, self.k, 0, check)

    def _presence(self, robot: object, up: bool, now_ns: object, why: str = "liveliness lost") -> None:
        if not (isinstance(robot, int) and is_int(robot) and is_int(now_ns) and 0 <= robot < self.k):
            self._findings.bad_input(f"presence {'up' if up else 'down'} of robot {robot!r} at {now_ns!r}")
            return
        assert isinstance(now_ns, int)
        self._buffer.push(now_ns, 0, robot, -1, _Presence(robot, up, now_ns, why[:200]))

    def _release(self, now_ns: int, *, everything: bool) -> None:
        while (item := self._buffer.pop(now_ns, everything=everything)) is not None:
            if isinstance(item, Event):
                self._apply_event(item, now_ns)
            elif isinstance(item, _Presence):
                self._apply_presence(item)
            elif isinstance(item, PathCheck):
                self._rounds.expire_path_check(item)
            else:
                self._rounds.run_round_check(item)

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
        bad = self._findings.bad_input
        if not isinstance(event, Event):
            bad(f"not an event: {type(event).__name__}")
            return None
        e = event
        hlc: object = e.hlc
        ok_hlc = isinstance(hlc, (tuple, list)) and len(hlc) == 2 and all(is_int(x) for x in hlc)
        ints = all(is_int(x) for x in (e.robot, e.round, e.step, e.restarts, e.master, e.arrived_ns))
        strs = all(isinstance(x, str) for x in (e.src, e.dst, e.label))
        if not (ok_hlc and ints and strs):
            bad(f"malformed fields in {e!r}")
            return None
        if not 0 <= e.robot < self.k:
            bad(f"robot {e.robot} is not one of robots 0..{self.k - 1}")
            return None
        if e.src not in self._states or e.dst not in self._states:
            bad(f"robot {e.robot}: unknown state in {e.src!r} -> {e.dst!r} ({e.label})")
            return None
        if e.step < 0 or e.restarts < 0:
            bad(f"robot {e.robot}: negative step or incarnation in {e!r}")
            return None
        assert isinstance(hlc, (tuple, list))
        return e if isinstance(hlc, tuple) else replace(e, hlc=(hlc[0], hlc[1]))

    # ------------------------------------------------------------------ applying, in HLC order

    def _apply_presence(self, p: _Presence) -> None:
        at = (p.now_ns, 0)
        self._findings.see(at)
        r = p.robot
        meta = self._meta
        if p.up:
            if r in meta.alive:
                return
            if not meta.alive:
                self._liveness.came_alive(at)  # the swarm came alive: the stall clock starts now
            if meta.came_up(r, p.now_ns):
                self._findings.emit(
                    "rejoin", f"robot {r} rejoined at {fmt_hlc(at)}", (r,), self._rounds.round_or(r), at
                )
            return
        if r not in meta.alive:
            return
        if meta.went_down(r):
            self._findings.emit(
                "crash", f"robot {r} crashed ({p.why}) in state {meta.state[r]}", (r,), self._rounds.round_or(r), at
            )
            meta.out_of_meta_state(r, self._steps.latest[r])
        meta.set_state(r, None)
        meta.check_invariants(at, self._rounds.swarm_round())

    def _apply_event(self, e: Event, now_ns: int) -> None:
        steps, rounds, meta = self._steps, self._rounds, self._meta
        if not steps.fresh(e):
            return
        self._findings.see(e.hlc)
        r = e.robot
        if steps.supersedes(e):
            rounds.new_incarnation(r)
            self._stats.new_incarnation(r)
        after_gap = steps.record(e)
        if e.arrived_ns > 0:
            self._stats.delay(ms(now_ns - e.arrived_ns))

        pseudo = e.label in PSEUDO
        if not pseudo:
            steps.transitions[r] += 1
            self._stats.measure(e, after_gap)
        elif e.label == BOOT:
            self._stats.boot(e)
            meta.stopping.discard(r)
        elif e.label == STOP:
            meta.stopping.add(r)

        meta.moved(r, e.restarts, e.dst)
        if not pseudo:
            rounds.episode(e)

        if self.cons is not None and e.round >= 0:
            rounds.check_round(e)
            rounds.check_consensus(e)
        meta.check_resynced(e, rounds.swarm_round())
        if not pseudo and self._liveness.is_progress(e.label):
            self._liveness.progress_made(e.hlc, meta.alive, rounds.swarm_round())
        meta.check_invariants(e.hlc, rounds.swarm_round())

    def _check_stall(self, now_ns: int) -> None:
        self._liveness.check_stall(now_ns, self._meta.alive, self._rounds.swarm_round())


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
