"""The dashboard's model: the state it folds from a running swarm's messages.

:class:`Model` takes what the adapter (:mod:`swarmrt.ops.dash`) receives, each input
with its time ``now``, and :meth:`Model.snapshot` freezes it into a
:class:`~swarmrt.ops.dashboard.Snapshot`.

What the model derives
----------------------
* per robot: its state and how long it has been in it (pseudo-transitions such as
  ``boot`` keep the state and so the time), its round and its position in that
  round's circular queue (:func:`swarmrt.core.consensus.queue`), its role from the
  spec's consensus block (``master`` in the winner state, ``follower`` in the
  follower state, ``candidate`` in the consensus state, ``-`` otherwise), its pose
  when the world publishes one, the protocol messages seen on the bus from and to
  it, whether it is alive, crashed or stopped, and when it was last heard of;
* the meta-state (every live robot's state) and, for each of the spec's
  invariants, whether it holds there -- the supervisor's verdicts are the
  authority; this is the picture of the moment.  A robot that went down without
  announcing its stop may be crashed or only cut off by a partition, and one
  never heard of is not known either: while any robot's state is unknown the
  meta-state is UNKNOWN, never LEGAL (it is ILLEGAL when the robots that are
  known already break an invariant, which the others cannot mend);
* the end of the run: when every robot has stopped after announcing it (or the
  replay's recordings end, :meth:`Model.on_run_end`), the run has ENDED and the
  times in state stop counting;
* swarm time: the newest HLC stamp on any robot's frame, from ``origin`` (the
  run's start when the adapter knows it, else the first stamp seen);
* the event log, each robot's state over time and the intervals in which the
  meta-state was illegal (:class:`~swarmrt.ops.dashboard._history.History`);
* the consensus rounds: when the first robot became a candidate (or follower),
  when the master entered the winner state (decided), when it sent the path;
* the world: robot poses, the target, the decoys, the goal zone, the episode;
* from the heartbeats (:meth:`Model.on_stats`, one a second per robot): the
  robot's own counters and clock skew (:class:`RobotStats`), the link matrix
  and the faults in force (below);
* the operator's last fault commands seen on ``fault/net``, with their age: what
  was asked, not what is in force.

The robots' message counters are theirs, from their heartbeats: ``sent`` (every
protocol message the robot published) and ``received`` (every one its substrate
delivered to it), since that incarnation started.  The dashboard's own counts of
frames on the bus only feed the network panel's rates ("seen on the bus": a
frame addressed to a robot counts as in for it before its substrate drops any).

The link matrix and the faults
------------------------------
Each heartbeat of robot ``dst`` carries, per sender ``src``, counters since that
incarnation of ``dst`` started: messages delivered to it, lost by the substrate
emulation (range, cone, loss) and dropped by injected faults, and the mean
emulated delay of the delivered ones.  The model keeps a few seconds of these
samples per ordered pair; a :class:`LinkCell` holds the deltas between the newest
sample and the one ``link_window_s`` before it (or the oldest kept), so its
:attr:`~LinkCell.loss` is ``(lost + faulted) / (delivered + lost + faulted)``
over the recent past and its ``delay_ms`` the mean delay of the messages
delivered then.  With one sample only the totals count.  A robot that restarted
(its ``restarts`` grew, a new epoch, or a counter went down) starts its history
afresh, so no delta is ever negative.  The network panel draws the matrix next
to the message-rate sparklines: rows are senders, columns receivers, a cell
reads ``4ms 0%`` (``·``: no traffic; red from 20 % loss, yellow from 5 %; dim when
the receiver's heartbeat is older than ``stale_s`` or it is down).

The faults in force are the union of what the live robots with a fresh
heartbeat report (:class:`FaultRow`): each id once, with the robots reporting it
and the least time left among them (counted down since each report; None: until
healed).  The faults panel lists them ("none" when there are none), the robots
whose clock is skewed (``robot 2 clock +300 ms``) and the last commands seen.
Heartbeats from robots outside ``0..k-1`` are ignored and counted.

Presence
--------
Whether a robot is alive comes from :meth:`Model.on_presence`, which the adapter
calls with what its :class:`swarmrt.runtime.presence.PresenceTracker` decided: a
liveliness token counts only while sealed frames from that robot keep arriving,
so a forged token cannot show a killed robot alive for longer than the
tracker's timeout.  Tokens on malformed keys are counted (``bad keys`` in the
header, :attr:`Model.bad_keys`), and inputs whose handling raised are counted
(``errors``, :attr:`Model.errors`) instead of ending the dashboard.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from swarmrt.core.consensus import Kind, queue
from swarmrt.core.spec import Spec
from swarmrt.ops.dashboard._beats import HISTORY_MAX, Beat, Sample, faults_of, links_of
from swarmrt.ops.dashboard._history import History
from swarmrt.ops.dashboard._snapshot import (
    CommandRow,
    InvariantStatus,
    LogRow,
    Pose,
    RobotRow,
    RobotStats,
    RoundRow,
    Snapshot,
    VerdictRow,
    WorldView,
)
from swarmrt.runtime.monitor import Event, event_of
from swarmrt.wire import Envelope

__all__ = ["DEFAULT_GOAL", "DEFAULT_HALF", "Model"]

DEFAULT_HALF = 2.0  # the world's arena spans [-2, 2] m in x and y
DEFAULT_GOAL = (1.1, 1.1, 1.9, 1.9)  # x0, y0, x1, y1 of the world's goal zone
_PSEUDO = frozenset({"boot", "resync", "stop"})
_BAD_VERDICTS = frozenset({"illegal-meta-state", "two-masters", "foreign-path", "queue-regression", "crash"})


@dataclass
class _Robot:
    state: str | None = None
    entered: float | None = None
    round: int | None = None
    label: str = ""
    restarts: int = -1
    step: int = -1
    status: str = "unknown"
    last_seen: float | None = None
    stopping: bool = False
    down_at: float | None = None  # when it went down (None: up, or never heard of)
    out_buckets: dict[int, int] = field(default_factory=dict)
    in_buckets: dict[int, int] = field(default_factory=dict)


@dataclass
class _Round:
    master: int | None = None
    started: float | None = None
    decided: float | None = None
    path_sent: float | None = None


class Model:
    """The dashboard's state, fed by the adapter; :meth:`snapshot` is what to draw.

    ``spec`` is the design the swarm runs and ``k`` its number of robots; ``swarm`` is
    the swarm id shown in the header.  The model keeps the last ``verdicts`` verdicts,
    the last ``rounds`` consensus rounds and the last ``commands`` fault commands.
    Message rates are counted in buckets of ``bucket_s`` seconds, ``buckets`` of them
    drawn.  ``half`` and ``goal`` are the arena's half-width and goal zone (the world
    does not publish them).  Link cells count over the last ``link_window_s`` seconds,
    and a heartbeat older than ``stale_s`` seconds is stale.  ``origin`` is the run's start
    on the swarm's clock, in seconds (None: the first HLC stamp seen); times are shown from it.
    The event log keeps ``log`` rows.  Raises :exc:`ValueError`
    on a ``k`` below 1 or a non-positive window, bucket or staleness.
    """

    def __init__(
        self,
        spec: Spec,
        k: int,
        *,
        swarm: str = "",
        verdicts: int = 8,
        rounds: int = 5,
        bucket_s: float = 1.0,
        buckets: int = 12,
        half: float = DEFAULT_HALF,
        goal: tuple[float, float, float, float] = DEFAULT_GOAL,
        link_window_s: float = 5.0,
        stale_s: float = 3.0,
        commands: int = 5,
        origin: float | None = None,
        log: int = 500,
    ) -> None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k!r}")
        if bucket_s <= 0 or buckets < 1:
            raise ValueError("bucket_s must be > 0 and buckets >= 1")
        if link_window_s <= 0 or stale_s <= 0:
            raise ValueError("link_window_s and stale_s must be > 0")
        self.spec = spec
        self.k = k
        self.swarm = swarm
        self.cons = spec.consensus
        self.bucket_s = bucket_s
        self.buckets = buckets
        self.half = half
        self.goal = goal
        self.max_rounds = rounds
        self.link_window_s = link_window_s
        self.stale_s = stale_s
        self.rejected = 0  # frames the adapter could not open
        self.ignored = 0  # heartbeats from robots outside 0..k-1
        self.bad_keys = 0  # liveliness tokens on keys naming no robot (set by the adapter)
        self.errors = 0  # inputs whose handling raised (set by the adapter)
        self.transitions = 0
        self._robots = [_Robot() for _ in range(k)]
        self._beats: list[Beat | None] = [None] * k
        self._commands: deque[CommandRow] = deque(maxlen=commands)
        self._verdicts: deque[VerdictRow] = deque(maxlen=verdicts)
        self._rounds: dict[int, _Round] = {}
        self._world: WorldView | None = None
        self._t0: float | None = None
        self.origin = origin
        self._hlc_s: float | None = None  # the newest HLC stamp seen, in seconds
        self._hlc_first: float | None = None  # the oldest
        self._ended: float | None = None  # the run's end, when told (on_run_end)
        self._end_noted = False
        self.history = History(k, log=log)

    # ------------------------------------------------------------------ inputs

    def _seen(self, now: float) -> None:
        if self._t0 is None or now < self._t0:
            self._t0 = now

    def _clock(self, hlc_wall_ns: int) -> None:
        """A robot's frame stamped ``hlc_wall_ns``: swarm time is the newest stamp seen."""
        t = hlc_wall_ns / 1e9
        if self._hlc_s is None or t > self._hlc_s:
            self._hlc_s = t
        if self._hlc_first is None or t < self._hlc_first:
            self._hlc_first = t

    def _note(self, now: float, kind: str, robot: int | None, text: str, bad: bool = False) -> None:
        self.history.note(LogRow(now, kind, robot, text, bad))

    def _meta(self) -> tuple[list[str | None], list[int]]:
        """Each robot's state in the meta-state (None: out of it) and the robots whose state is unknown."""
        meta: list[str | None] = []
        unknown: list[int] = []
        for i, r in enumerate(self._robots):
            meta.append(r.state if r.status == "alive" else None)
            if not (r.status == "stopped" or (r.status == "alive" and r.state is not None)):
                unknown.append(i)
        return meta, unknown

    def _judge(self, now: float) -> None:
        """Keep the illegal intervals: does a known robot set break an invariant from ``now`` on?"""
        meta, _ = self._meta()
        broken = [
            inv.name
            for inv in self.spec.invariants
            if sum(1 for s in meta if s is not None and s in inv.of) > inv.at_most
        ]
        if self.history.judge(bool(broken), now):
            text = f"meta-state illegal: {', '.join(broken)} broken" if broken else "meta-state legal again"
            self._note(now, "verdict", None, text, bad=bool(broken))
        if not self._end_noted and self.ended() is not None:
            self._end_noted = True
            self._note(now, "run", None, "run ended: every robot stopped")

    def on_transition(self, env: Envelope, now: float) -> None:
        """A robot's TRANSITION envelope (opened and checked), received at ``now``."""
        if env.kind is not Kind.TRANSITION or not 0 <= env.sender < self.k:
            return
        self.on_event(event_of(env, int(now * 1e9)), now)

    def on_event(self, e: Event, now: float) -> None:
        """A robot's transition as the monitor sees it (from an envelope, or from a recording), at ``now``."""
        if not 0 <= e.robot < self.k:
            return
        r = self._robots[e.robot]
        if (e.restarts, e.step) <= (r.restarts, r.step):
            return  # a duplicate, or late from an incarnation already superseded
        self._seen(now)
        self._clock(e.hlc[0])
        self.transitions += 1
        r.restarts, r.step = e.restarts, e.step
        if r.state != e.dst or r.entered is None:
            r.entered = now
        r.state = e.dst
        r.round = e.round if e.round >= 0 else None
        r.label = e.label
        r.last_seen = now
        if e.label == "stop":
            r.stopping = True
            self._note(now, "state", e.robot, f"robot {e.robot} stops in {e.dst}")
        else:
            if e.label == "boot" or r.status != "alive":
                r.stopping = False
                if r.status in ("unknown", "crashed", "stopped"):
                    r.status = "alive"
                    r.down_at = None
            rnd = f" · round {e.round}" if e.round >= 0 else ""
            moved = e.dst if e.src == e.dst else f"{e.src} → {e.dst}"
            self._note(now, "state", e.robot, f"robot {e.robot} {moved} ({e.label}){rnd}")
        self.history.enter(e.robot, r.state if r.status == "alive" else None, now)
        self._track_round(e, now)
        self._judge(now)

    def _track_round(self, e: Event, now: float) -> None:
        c = self.cons
        if c is None or e.round < 0 or e.label in _PSEUDO:
            return
        if e.src == e.dst or not ({e.src, e.dst} & {c.state, c.winner, c.follower}):
            return
        rnd = self._rounds.get(e.round)
        if rnd is None:
            rnd = self._rounds[e.round] = _Round()
            for old in sorted(self._rounds)[: -4 * self.max_rounds]:
                del self._rounds[old]
        if e.dst in (c.state, c.follower) and e.src != e.dst and rnd.started is None:
            rnd.started = now
        if e.dst == c.winner and e.src != c.winner:
            rnd.master = e.robot
            rnd.decided = now
            if rnd.started is None:
                rnd.started = now
        elif e.src == c.winner and e.dst != c.winner:
            rnd.master = e.robot
            rnd.path_sent = now
        elif e.src == c.follower and e.master >= 0 and rnd.master is None:
            rnd.master = e.master  # the path's sender, when the master's own transitions were missed

    def on_presence(self, robot: int, alive: bool, now: float) -> None:
        """Robot ``robot`` is up (``alive``) or down, as the adapter's presence tracker judged it."""
        if not 0 <= robot < self.k:
            return
        self._seen(now)
        r = self._robots[robot]
        was = r.status
        r.last_seen = now
        if alive:
            r.status = "alive"
            r.stopping = False
            r.down_at = None
            if r.state is not None:
                self.history.enter(robot, r.state, now)
        else:
            r.status = "stopped" if r.stopping else "crashed"
            if r.down_at is None:
                r.down_at = now
            self.history.enter(robot, None, now)
        if r.status != was:
            text = {"alive": "is up", "stopped": "stopped", "crashed": "is down without a stop: state unknown"}
            self._note(now, "presence", robot, f"robot {robot} {text[r.status]}", bad=r.status == "crashed")
        self._judge(now)

    def on_run_end(self, now: float) -> None:
        """The run ended at ``now`` (a replay's recordings ran out): the picture stops there."""
        if self._ended is None:
            self._seen(now)
            stopped = self.ended()  # every robot stopped before: the run ended then
            self._ended = now if stopped is None else stopped
            if not self._end_noted:
                self._end_noted = True
                self._note(now, "run", None, "run ended: the recordings end here")

    def ended(self) -> float | None:
        """When the run ended: told by :meth:`on_run_end`, or the last robot's stop (None: still running)."""
        if self._ended is not None:
            return self._ended
        if all(r.status == "stopped" and r.down_at is not None for r in self._robots):
            return max(r.down_at for r in self._robots if r.down_at is not None)
        return None

    def on_verdict(self, body: Mapping[str, Any], now: float) -> None:
        """A VERDICT envelope's body (``verdict``, ``text``, ``robots``, ``round``, ``start``, ``end``)."""
        self._seen(now)
        robots = body.get("robots", ())
        row = VerdictRow(
            at=now,
            verdict=str(body.get("verdict", "?")),
            text=str(body.get("text", "")),
            robots=tuple(int(x) for x in robots) if isinstance(robots, Sequence) else (),
            round=int(body.get("round", -1)),
            ongoing=body.get("end") is None and str(body.get("verdict", "")) in ("illegal-meta-state", "stall"),
        )
        self._verdicts.append(row)
        bad = row.verdict in _BAD_VERDICTS
        self._note(now, "verdict", row.robots[0] if len(row.robots) == 1 else None, f"{row.verdict}: {row.text}", bad)

    def on_world_state(self, body: Mapping[str, Any], now: float) -> None:
        """A ``world/state`` body (``robots``, ``target``, ``decoys``, ``episode``, ``time``, ``in_goal``)."""
        self._seen(now)
        self._world = WorldView(
            robots=tuple(_pose(p) for p in body.get("robots", ())),
            target=_pose(body["target"]) if body.get("target") is not None else None,
            goal=self.goal,
            half=self.half,
            decoys=tuple(_pose(p) for p in body.get("decoys", ())),
            episode=int(body.get("episode", 0)),
            time=float(body.get("time", 0.0)),
            in_goal=bool(body.get("in_goal", False)),
        )

    def on_stats(self, env: Envelope, now: float) -> None:
        """A robot's STATS heartbeat (opened and checked), received at ``now``.

        Heartbeats are ordered by the envelope's (epoch, seq); an older or repeated one
        is dropped.  A new epoch or a grown ``restarts`` is a new incarnation: its
        links' history starts afresh.  Senders outside ``0..k-1`` are skipped.
        """
        if env.kind is not Kind.STATS or not 0 <= env.sender < self.k:
            self.ignored += 1
            return
        b = env.body
        old = self._beats[env.sender]
        if old is not None and (env.epoch, env.seq) <= (old.epoch, old.seq):
            return  # a duplicate, or late
        self._seen(now)
        self._clock(env.hlc.wall)
        restarts = int(b["restarts"])
        same = old is not None and old.epoch == env.epoch and old.stats.restarts == restarts
        cutoff = now - self.link_window_s
        links: dict[int, deque[Sample]] = {}
        for src, delivered, lost, faulted, delay_ms in b["links"]:
            if not 0 <= src < self.k or src == env.sender or src in links:
                continue
            sample = Sample(now, int(delivered), int(lost), int(faulted), float(delay_ms))
            hist = old.links.get(src) if old is not None and same else None
            if hist is None or (hist and hist[-1].above(sample)):
                hist = deque()
            hist.append(sample)
            while len(hist) > HISTORY_MAX or (len(hist) > 1 and hist[1].at <= cutoff):
                hist.popleft()  # keep the newest sample at or before the cutoff: the baseline
            links[src] = hist
        stats = RobotStats(
            at=now,
            state=str(b["state"]),
            restarts=restarts,
            step=int(b["step"]),
            sent=int(b["sent"]),
            received=int(b["received"]),
            rejected=int(b["rejected"]),
            skew_ms=float(b["skew_ms"]),
            stale=False,
        )
        faults = tuple((str(f[0]), str(f[1]), None if f[2] is None else float(f[2])) for f in b["faults"])
        self._beats[env.sender] = Beat(env.epoch, env.seq, stats, faults, links)

    def on_fault_command(self, env: Envelope, now: float) -> None:
        """An operator's FAULT envelope seen on ``fault/net`` (``action``, ``args``): logged, not applied."""
        if env.kind is not Kind.FAULT:
            return
        self._seen(now)
        args = env.body.get("args")
        pairs = tuple((str(k), v) for k, v in args.items()) if isinstance(args, Mapping) else ()
        row = CommandRow(now, env.sender, str(env.body.get("action", "?")), pairs)
        self._commands.append(row)
        self._note(now, "fault", None, f"command {row.text}")

    def on_message(self, env: Envelope, now: float) -> None:
        """A protocol message seen on ``msg/<n>`` or ``bcast``: out for its sender, in for its receivers."""
        if env.kind in (Kind.TRANSITION, Kind.CLOCK, Kind.STATS, Kind.VERDICT, Kind.FAULT):
            return
        self._seen(now)
        if 0 <= env.sender < self.k:
            self._clock(env.hlc.wall)
        bucket = math.floor(now / self.bucket_s)
        if 0 <= env.sender < self.k:
            self._count(self._robots[env.sender], bucket, out=True)
        receivers = [env.receiver] if env.receiver >= 0 else [i for i in range(self.k) if i != env.sender]
        for i in receivers:
            if 0 <= i < self.k:
                self._count(self._robots[i], bucket, out=False)

    def _count(self, r: _Robot, bucket: int, *, out: bool) -> None:
        buckets = r.out_buckets if out else r.in_buckets
        buckets[bucket] = buckets.get(bucket, 0) + 1
        if len(buckets) > 2 * self.buckets:
            for old in sorted(buckets)[: -self.buckets]:
                del buckets[old]

    # ------------------------------------------------------------------ the snapshot

    def role(self, state: str | None) -> str:
        """A robot's role in ``state``: master, follower, candidate or ``-`` (no consensus, or elsewhere)."""
        c = self.cons
        if c is None or state is None:
            return "-"
        if state == c.winner:
            return "master"
        if state == c.follower:
            return "follower"
        if state == c.state:
            return "candidate"
        return "-"

    def _stale(self, robot: int, beat: Beat, now: float) -> bool:
        """Is ``beat`` too old, or did its robot go down after sending it?"""
        r = self._robots[robot]
        down = r.status in ("crashed", "stopped") and r.last_seen is not None and r.last_seen >= beat.stats.at
        return down or now - beat.stats.at > self.stale_s

    def snapshot(self, now: float) -> Snapshot:
        """Everything to draw, as it stands at ``now`` (after the run's end, time in state stops there)."""
        ended = self.ended()
        world = self._world
        stale = [beat is not None and self._stale(i, beat, now) for i, beat in enumerate(self._beats)]
        bucket = math.floor(now / self.bucket_s)
        span = range(bucket - self.buckets + 1, bucket + 1)
        rows: list[RobotRow] = []
        meta, unknown = self._meta()
        for i, r in enumerate(self._robots):
            until = now if ended is None else min(now, ended)
            if r.down_at is not None:
                until = min(until, r.down_at)  # a robot that is down is not seen to stay in its state
            pos = queue(r.round, self.k).index(i) if r.round is not None else None
            pose = world.robots[i] if world is not None and i < len(world.robots) else None
            rows.append(
                RobotRow(
                    id=i,
                    state=r.state,
                    in_state_s=max(0.0, until - r.entered) if r.entered is not None else None,
                    round=r.round,
                    role=self.role(r.state) if r.status != "crashed" else "-",
                    queue_pos=pos,
                    pose=pose,
                    status=r.status,
                    last_seen=r.last_seen,
                    label=r.label,
                    restarts=max(0, r.restarts),
                    stats=None if (beat := self._beats[i]) is None else replace(beat.stats, stale=stale[i]),
                )
            )
        invariants = tuple(
            InvariantStatus(
                name=inv.name,
                at_most=inv.at_most,
                of=inv.of,
                robots=(inside := tuple(i for i, s in enumerate(meta) if s is not None and s in inv.of)),
                legal=len(inside) <= inv.at_most,
            )
            for inv in self.spec.invariants
        )
        rounds = tuple(
            RoundRow(n, rd.master, rd.started, rd.decided, rd.path_sent)
            for n, rd in sorted(self._rounds.items(), reverse=True)[: self.max_rounds]
        )
        t0 = self.origin if self.origin is not None else self._t0 if self._t0 is not None else now
        origin = self.origin if self.origin is not None else self._hlc_first
        return Snapshot(
            now=now,
            t0=t0,
            design=self.spec.name,
            swarm=self.swarm,
            k=self.k,
            robots=tuple(rows),
            meta=tuple(meta),
            invariants=invariants,
            verdicts=tuple(self._verdicts),
            rounds=rounds,
            world=world,
            rates_out={i: tuple(r.out_buckets.get(b, 0) for b in span) for i, r in enumerate(self._robots)},
            rates_in={i: tuple(r.in_buckets.get(b, 0) for b in span) for i, r in enumerate(self._robots)},
            bucket_s=self.bucket_s,
            faults=faults_of(self._beats, stale, now),
            has_consensus=self.cons is not None,
            path_channel=self.cons.path if self.cons is not None else "path",
            transitions=self.transitions,
            rejected=self.rejected,
            links=links_of(self._beats, stale),
            link_window_s=self.link_window_s,
            commands=tuple(self._commands),
            ignored=self.ignored,
            bad_keys=self.bad_keys,
            errors=self.errors,
            unknown=tuple(unknown),
            ended=ended,
            swarm_t=None if self._hlc_s is None or origin is None else self._hlc_s - origin,
            log=tuple(self.history.log),
            states=self.spec.states,
            lanes=tuple(tuple(lane) for lane in self.history.lanes),
            illegal=tuple(self.history.illegal),
        )


def _pose(p: object) -> Pose:
    if not isinstance(p, Sequence) or len(p) < 2:
        raise ValueError(f"a pose is [x, y, heading], got {p!r}")
    heading = float(p[2]) if len(p) > 2 else 0.0
    return (float(p[0]), float(p[1]), heading)
