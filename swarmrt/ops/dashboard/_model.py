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
  authority; this is the picture of the moment;
* the consensus rounds: when the first robot became a candidate (or follower),
  when the master entered the winner state (decided), when it sent the path;
* the world: robot poses, the target, the decoys, the goal zone, the episode;
* from the heartbeats (:meth:`Model.on_stats`, one a second per robot): the
  robot's own counters and clock skew (:class:`RobotStats`), the link matrix
  and the faults in force (below);
* the operator's last fault commands seen on ``fault/net``, with their age: what
  was asked, not what is in force.

Messages "in" count the frames addressed to a robot on the bus (its own key and
every broadcast of another robot), before the receiver's substrate emulation
drops or delays any: what was offered to it, not what it processed.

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
import re
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from swarmrt.core.consensus import Kind, queue
from swarmrt.core.spec import Spec
from swarmrt.ops.dashboard._snapshot import (
    CommandRow,
    FaultRow,
    InvariantStatus,
    LinkCell,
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
_HISTORY_MAX = 64  # samples kept per link, whatever the heartbeat rate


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
    msgs_in: int = 0
    msgs_out: int = 0
    seen_msgs: bool = False
    out_buckets: dict[int, int] = field(default_factory=dict)
    in_buckets: dict[int, int] = field(default_factory=dict)


@dataclass
class _Sample:
    """One heartbeat's counters for one sender."""

    at: float
    delivered: int
    lost: int
    faulted: int
    delay_ms: float

    def above(self, later: _Sample) -> bool:
        """Did a counter go down from this sample to ``later`` (a restart the body did not tell)?"""
        return later.delivered < self.delivered or later.lost < self.lost or later.faulted < self.faulted


_Fault = tuple[str, str, float | None]


@dataclass
class _Beat:
    """A robot's latest heartbeat and its links' recent history (this incarnation)."""

    epoch: int
    seq: int
    stats: RobotStats
    faults: tuple[_Fault, ...]
    links: dict[int, deque[_Sample]]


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
    and a heartbeat older than ``stale_s`` seconds is stale.  Raises :exc:`ValueError`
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
        self._beats: list[_Beat | None] = [None] * k
        self._commands: deque[CommandRow] = deque(maxlen=commands)
        self._verdicts: deque[VerdictRow] = deque(maxlen=verdicts)
        self._rounds: dict[int, _Round] = {}
        self._world: WorldView | None = None
        self._t0: float | None = None

    # ------------------------------------------------------------------ inputs

    def _seen(self, now: float) -> None:
        if self._t0 is None or now < self._t0:
            self._t0 = now

    def on_transition(self, env: Envelope, now: float) -> None:
        """A robot's TRANSITION envelope (opened and checked), received at ``now``."""
        if env.kind is not Kind.TRANSITION or not 0 <= env.sender < self.k:
            return
        e = event_of(env, int(now * 1e9))
        r = self._robots[e.robot]
        if (e.restarts, e.step) <= (r.restarts, r.step):
            return  # a duplicate, or late from an incarnation already superseded
        self._seen(now)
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
        elif e.label == "boot" or r.status != "alive":
            r.stopping = False
            if r.status in ("unknown", "crashed", "stopped"):
                r.status = "alive"
        self._track_round(e, now)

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
        r.last_seen = now
        if alive:
            r.status = "alive"
            r.stopping = False
        else:
            r.status = "stopped" if r.stopping else "crashed"

    def on_verdict(self, body: Mapping[str, Any], now: float) -> None:
        """A VERDICT envelope's body (``verdict``, ``text``, ``robots``, ``round``, ``start``, ``end``)."""
        self._seen(now)
        robots = body.get("robots", ())
        self._verdicts.append(
            VerdictRow(
                at=now,
                verdict=str(body.get("verdict", "?")),
                text=str(body.get("text", "")),
                robots=tuple(int(x) for x in robots) if isinstance(robots, Sequence) else (),
                round=int(body.get("round", -1)),
                ongoing=body.get("end") is None and str(body.get("verdict", "")) in ("illegal-meta-state", "stall"),
            )
        )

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
        restarts = int(b["restarts"])
        same = old is not None and old.epoch == env.epoch and old.stats.restarts == restarts
        cutoff = now - self.link_window_s
        links: dict[int, deque[_Sample]] = {}
        for src, delivered, lost, faulted, delay_ms in b["links"]:
            if not 0 <= src < self.k or src == env.sender or src in links:
                continue
            sample = _Sample(now, int(delivered), int(lost), int(faulted), float(delay_ms))
            hist = old.links.get(src) if old is not None and same else None
            if hist is None or (hist and hist[-1].above(sample)):
                hist = deque()
            hist.append(sample)
            while len(hist) > _HISTORY_MAX or (len(hist) > 1 and hist[1].at <= cutoff):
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
        self._beats[env.sender] = _Beat(env.epoch, env.seq, stats, faults, links)

    def on_fault_command(self, env: Envelope, now: float) -> None:
        """An operator's FAULT envelope seen on ``fault/net`` (``action``, ``args``): logged, not applied."""
        if env.kind is not Kind.FAULT:
            return
        self._seen(now)
        args = env.body.get("args")
        pairs = tuple((str(k), v) for k, v in args.items()) if isinstance(args, Mapping) else ()
        self._commands.append(CommandRow(now, env.sender, str(env.body.get("action", "?")), pairs))

    def on_message(self, env: Envelope, now: float) -> None:
        """A protocol message seen on ``msg/<n>`` or ``bcast``: out for its sender, in for its receivers."""
        if env.kind in (Kind.TRANSITION, Kind.CLOCK, Kind.STATS, Kind.VERDICT, Kind.FAULT):
            return
        self._seen(now)
        bucket = math.floor(now / self.bucket_s)
        if 0 <= env.sender < self.k:
            self._count(self._robots[env.sender], bucket, out=True)
        receivers = [env.receiver] if env.receiver >= 0 else [i for i in range(self.k) if i != env.sender]
        for i in receivers:
            if 0 <= i < self.k:
                self._count(self._robots[i], bucket, out=False)

    def _count(self, r: _Robot, bucket: int, *, out: bool) -> None:
        r.seen_msgs = True
        buckets = r.out_buckets if out else r.in_buckets
        if out:
            r.msgs_out += 1
        else:
            r.msgs_in += 1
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

    def _stale(self, robot: int, beat: _Beat, now: float) -> bool:
        """Is ``beat`` too old, or did its robot go down after sending it?"""
        r = self._robots[robot]
        down = r.status in ("crashed", "stopped") and r.last_seen is not None and r.last_seen >= beat.stats.at
        return down or now - beat.stats.at > self.stale_s

    def _links(self, stale: Sequence[bool]) -> tuple[tuple[LinkCell, ...], ...]:
        cells = [[LinkCell() for _ in range(self.k)] for _ in range(self.k)]
        for dst, beat in enumerate(self._beats):
            if beat is None:
                continue
            for src, hist in beat.links.items():
                cells[src][dst] = _cell(hist, stale[dst])
        return tuple(tuple(row) for row in cells)

    def _faults(self, stale: Sequence[bool], now: float) -> tuple[FaultRow, ...]:
        seen: dict[str, tuple[str, list[float], list[int]]] = {}
        for robot, beat in enumerate(self._beats):
            if beat is None or stale[robot]:
                continue
            age = max(0.0, now - beat.stats.at)
            for fid, text, left in beat.faults:
                _, lefts, robots = seen.setdefault(fid, (text, [], []))
                if left is not None:
                    lefts.append(max(0.0, left - age))
                if robot not in robots:
                    robots.append(robot)
        return tuple(
            FaultRow(fid, text, min(lefts) if lefts else None, tuple(sorted(robots)))
            for fid, (text, lefts, robots) in sorted(seen.items(), key=lambda kv: _natural(kv[0]))
        )

    def snapshot(self, now: float) -> Snapshot:
        """Everything to draw, as it stands at ``now``."""
        world = self._world
        stale = [beat is not None and self._stale(i, beat, now) for i, beat in enumerate(self._beats)]
        bucket = math.floor(now / self.bucket_s)
        span = range(bucket - self.buckets + 1, bucket + 1)
        rows: list[RobotRow] = []
        meta: list[str | None] = []
        for i, r in enumerate(self._robots):
            pos = queue(r.round, self.k).index(i) if r.round is not None else None
            pose = world.robots[i] if world is not None and i < len(world.robots) else None
            rows.append(
                RobotRow(
                    id=i,
                    state=r.state,
                    in_state_s=max(0.0, now - r.entered) if r.entered is not None else None,
                    round=r.round,
                    role=self.role(r.state) if r.status != "crashed" else "-",
                    queue_pos=pos,
                    pose=pose,
                    msgs_in=r.msgs_in if r.seen_msgs else None,
                    msgs_out=r.msgs_out if r.seen_msgs else None,
                    status=r.status,
                    last_seen=r.last_seen,
                    label=r.label,
                    restarts=max(0, r.restarts),
                    stats=None if (beat := self._beats[i]) is None else replace(beat.stats, stale=stale[i]),
                )
            )
            meta.append(r.state if r.status in ("alive", "unknown") else None)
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
        return Snapshot(
            now=now,
            t0=self._t0 if self._t0 is not None else now,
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
            faults=self._faults(stale, now),
            has_consensus=self.cons is not None,
            path_channel=self.cons.path if self.cons is not None else "path",
            transitions=self.transitions,
            rejected=self.rejected,
            links=self._links(stale),
            link_window_s=self.link_window_s,
            commands=tuple(self._commands),
            ignored=self.ignored,
            bad_keys=self.bad_keys,
            errors=self.errors,
        )


def _cell(hist: Sequence[_Sample], stale: bool) -> LinkCell:
    """The deltas from the oldest kept sample to the newest (from zero when there is only one)."""
    last = hist[-1]
    base = hist[0] if len(hist) > 1 else _Sample(last.at, 0, 0, 0, 0.0)
    delivered = max(0, last.delivered - base.delivered)
    delay = None
    if delivered > 0:
        delay = max(0.0, (last.delay_ms * last.delivered - base.delay_ms * base.delivered) / delivered)
    return LinkCell(
        delivered=delivered,
        lost=max(0, last.lost - base.lost),
        faulted=max(0, last.faulted - base.faulted),
        delay_ms=delay,
        stale=stale,
    )


def _natural(s: str) -> tuple[tuple[int, int, str], ...]:
    """A sort key putting ``f2`` before ``f10``."""
    return tuple((0, int(c), "") if c.isdigit() else (1, 0, c) for c in re.findall(r"\d+|\D+", s))


def _pose(p: object) -> Pose:
    if not isinstance(p, Sequence) or len(p) < 2:
        raise ValueError(f"a pose is [x, y, heading], got {p!r}")
    heading = float(p[2]) if len(p) > 2 else 0.0
    return (float(p[0]), float(p[1]), heading)
