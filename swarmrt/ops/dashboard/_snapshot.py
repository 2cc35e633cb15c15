"""The dashboard's snapshot: frozen values saying everything it shows at one moment.

:meth:`swarmrt.ops.dashboard.Model.snapshot` builds a :class:`Snapshot`;
:func:`swarmrt.ops.dashboard.render` draws one.  Times are ``now`` values of
the clock the model was fed with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "CommandRow",
    "FaultRow",
    "InvariantStatus",
    "LinkCell",
    "LogRow",
    "Pose",
    "RobotRow",
    "RobotStats",
    "RoundRow",
    "Snapshot",
    "VerdictRow",
    "WorldView",
]

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class RobotStats:
    """A robot's latest heartbeat: its own counters (this incarnation) and clock skew."""

    at: float  # ``now`` when it arrived
    state: str  # the state the robot reports itself in
    restarts: int  # how many times the robot restarted
    step: int  # the robot's transition counter
    sent: int  # messages it sent, this incarnation
    received: int  # messages it received
    rejected: int  # frames it could not open
    skew_ms: float  # the robot's injected HLC offset
    stale: bool  # older than the model's ``stale_s``, or the robot is down since


@dataclass(frozen=True)
class RobotRow:
    """One robot's line in the robots table: what the model knows of it at the snapshot's ``now``."""

    id: int  # the robot's index, 0..k-1
    state: str | None  # None: not heard of yet
    in_state_s: float | None  # seconds in ``state``
    round: int | None  # its consensus round (None: none yet)
    role: str  # master | follower | candidate | -
    queue_pos: int | None  # index in queue(round, k); 0 is the head
    pose: Pose | None  # from the world's state (None: no world seen)
    status: str  # alive | crashed | stopped | unknown
    last_seen: float | None  # ``now`` of the last transition or presence change
    label: str = ""  # the last transition's label
    restarts: int = 0  # as its last transition told
    stats: RobotStats | None = None  # None: no heartbeat yet

    @property
    def alive(self) -> bool:
        """Is the robot up, as its presence says?"""
        return self.status == "alive"

    @property
    def crashed(self) -> bool:
        """Did the robot go down without first announcing its stop?"""
        return self.status == "crashed"

    @property
    def skew_ms(self) -> float | None:
        """The clock offset the robot last reported (None: no heartbeat yet)."""
        return None if self.stats is None else self.stats.skew_ms

    @property
    def known(self) -> bool:
        """Is the robot's state known: up and heard of, or out of the swarm after announcing its stop?

        A robot that went down without a stop may be crashed or only cut off by a partition:
        its state is unknown, and so is one never heard of.
        """
        return self.status == "stopped" or (self.status == "alive" and self.state is not None)


@dataclass(frozen=True)
class LinkCell:
    """Messages from one robot to another over the recent past, as the receiver counted them."""

    delivered: int = 0  # to the receiver's executor
    lost: int = 0  # by the substrate emulation (range, cone, loss)
    faulted: int = 0  # by injected faults (partition, loss fault)
    delay_ms: float | None = None  # the mean emulated delay of the delivered ones (None: none delivered)
    stale: bool = False  # the receiver's heartbeat is old or it is down

    @property
    def dropped(self) -> int:
        """The messages lost by the emulation or dropped by faults."""
        return self.lost + self.faulted

    @property
    def loss(self) -> float | None:
        """The fraction dropped (lost or faulted); None without traffic."""
        total = self.delivered + self.dropped
        return self.dropped / total if total > 0 else None


@dataclass(frozen=True)
class FaultRow:
    """A fault in force at one or more robots."""

    id: str  # the fault's id, as the operator named it
    text: str  # what the fault does, as the robots describe it
    left_s: float | None  # the least time left among the robots reporting it; None: until healed
    robots: tuple[int, ...]  # the robots reporting it, sorted


@dataclass(frozen=True)
class CommandRow:
    """A fault command seen on ``fault/net``."""

    at: float  # ``now`` when it was seen
    sender: int  # the envelope's sender id (the injector's)
    action: str  # set, heal, ...
    args: tuple[tuple[str, Any], ...]  # the command's arguments, in the order they came

    @property
    def text(self) -> str:
        """``set f3 loss p=0.5 for_s=10``: the id and kind first, then the other arguments that are set."""
        args = dict(self.args)
        head = [str(args.pop(k)) for k in ("id", "kind") if args.get(k) is not None]
        rest = [f"{k}={_arg(v)}" for k, v in args.items() if v is not None]
        return " ".join([self.action, *head, *rest])


@dataclass(frozen=True)
class LogRow:
    """One line of the event log: something the dashboard saw happen."""

    at: float  # ``now`` when it happened (as received)
    kind: str  # state | verdict | presence | fault | run
    robot: int | None  # the robot it is about (None: the swarm, or several)
    text: str  # what happened, in a few words
    bad: bool = False  # an illegal or failing verdict, or a crash: drawn in red


@dataclass(frozen=True)
class InvariantStatus:
    """One of the spec's invariants, judged on the meta-state of the moment."""

    name: str  # the invariant's name in the spec
    at_most: int  # how many robots may be in its states at once
    of: tuple[str, ...]  # its states
    robots: tuple[int, ...]  # the robots known to be in ``of`` now
    legal: bool  # no more than ``at_most`` of them (robots whose state is unknown may break it yet)


@dataclass(frozen=True)
class VerdictRow:
    """A verdict of the supervisor, as the verdicts panel lists it."""

    at: float  # ``now`` when it was seen
    verdict: str  # its kind (``two-masters``, ``stall``, ...)
    text: str  # the supervisor's sentence
    robots: tuple[int, ...]  # the robots it names
    round: int  # its consensus round (-1: none)
    ongoing: bool  # an interval verdict whose end is not known yet


@dataclass(frozen=True)
class RoundRow:
    """One consensus round, as the rounds table lists it; times are ``now`` values (None: not seen)."""

    round: int  # the round's number
    master: int | None  # the robot that won it (None: not known yet)
    started: float | None  # the first candidate (or follower) of the round
    decided: float | None  # the master entered the winner state
    path_sent: float | None  # the master left the winner state, sending the path

    @property
    def duration(self) -> float | None:
        """Seconds from the round's start to its decision (None: either not seen)."""
        if self.started is None or self.decided is None:
            return None
        return max(0.0, self.decided - self.started)


@dataclass(frozen=True)
class WorldView:
    """The world's last published state, with the arena's geometry the model was given."""

    robots: tuple[Pose, ...]  # each robot's pose, by id
    target: Pose | None  # the target's pose (None: none in the scene)
    goal: tuple[float, float, float, float]  # x0, y0, x1, y1 of the goal zone
    half: float  # the arena spans [-half, half] m in x and y
    decoys: tuple[Pose, ...] = ()  # the decoys' poses
    episode: int = 0  # the world's episode counter
    time: float = 0.0  # the world's simulated time, in seconds
    in_goal: bool = False  # the target is in the goal zone


@dataclass(frozen=True)
class Snapshot:
    """Everything the dashboard shows, at ``now``."""

    now: float
    t0: float  # the first input's time: times are shown relative to it
    design: str  # the spec's name
    swarm: str  # the swarm id ("" when not known)
    k: int  # the number of robots
    robots: tuple[RobotRow, ...]  # by id
    meta: tuple[str | None, ...]  # the meta-state: each live robot's state (None: down or unknown)
    invariants: tuple[InvariantStatus, ...]  # the spec's, in its order
    verdicts: tuple[VerdictRow, ...]  # the last ones, oldest first
    rounds: tuple[RoundRow, ...]  # the last ones, newest first
    world: WorldView | None  # None: no world state seen
    rates_out: Mapping[int, tuple[int, ...]]  # robot -> messages per bucket, oldest first
    rates_in: Mapping[int, tuple[int, ...]]  # the same, received
    bucket_s: float  # the length of a bucket, in seconds
    faults: tuple[FaultRow, ...] = ()  # the faults in force, by id
    has_consensus: bool = True  # the spec has a consensus block
    transitions: int = 0  # transitions taken in, all robots
    rejected: int = 0  # frames the adapter could not open
    links: tuple[tuple[LinkCell, ...], ...] = ()  # links[src][dst], k x k; the diagonal is empty
    link_window_s: float = 5.0  # the recent past the link cells count over, in seconds
    commands: tuple[CommandRow, ...] = ()  # the last fault commands seen, oldest first
    ignored: int = 0  # heartbeats from robots outside 0..k-1
    path_channel: str = "path"  # the consensus block's path channel, named as the spec names it
    bad_keys: int = 0  # liveliness tokens on keys that name no robot of 0..k-1
    errors: int = 0  # inputs whose handling raised (counted, not fatal)
    unknown: tuple[int, ...] = ()  # the robots whose state is unknown (never heard of, or down without a stop)
    ended: float | None = None  # ``now`` when the run ended (every robot stopped, or the recording ended)
    swarm_t: float | None = None  # swarm time: the newest HLC stamp seen, in seconds from ``t0``
    log: tuple[LogRow, ...] = ()  # the event log, oldest first
    states: tuple[str, ...] = ()  # the FSM's states, in the spec's order: the timeline's lanes
    lanes: tuple[tuple[tuple[float, str | None], ...], ...] = ()  # per robot: (since, state; None unknown)
    illegal: tuple[tuple[float, float | None], ...] = ()  # intervals of an illegal meta-state (end None: now)

    @property
    def legal(self) -> bool:
        """Is every robot's state known, and does every invariant hold in the meta-state?"""
        return not self.unknown and all(inv.legal for inv in self.invariants)

    @property
    def verdict(self) -> str:
        """The meta-state judged: ``ENDED``, ``ILLEGAL``, ``UNKNOWN`` or ``LEGAL``, in that precedence.

        ILLEGAL needs no more than the robots whose state is known (more robots in a state
        can only break an ``at_most`` invariant, never mend it); LEGAL needs every robot's.
        """
        if self.ended is not None:
            return "ENDED"
        if self.broken:
            return "ILLEGAL"
        return "UNKNOWN" if self.unknown else "LEGAL"

    @property
    def broken(self) -> tuple[InvariantStatus, ...]:
        """The invariants that do not hold, in the spec's order."""
        return tuple(inv for inv in self.invariants if not inv.legal)

    def robot(self, robot: int) -> RobotRow | None:
        """The row of robot ``robot`` (None: out of range)."""
        return self.robots[robot] if 0 <= robot < len(self.robots) else None

    def link(self, src: int, dst: int) -> LinkCell | None:
        """The cell of messages from ``src`` to ``dst`` (None: out of range)."""
        if 0 <= src < len(self.links) and 0 <= dst < len(self.links[src]):
            return self.links[src][dst]
        return None

    @property
    def skewed(self) -> tuple[RobotRow, ...]:
        """The robots whose fresh heartbeat reports a clock offset (of half a millisecond or more)."""
        return tuple(
            r for r in self.robots if r.stats is not None and not r.stats.stale and abs(r.stats.skew_ms) >= 0.5
        )


def _arg(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)
