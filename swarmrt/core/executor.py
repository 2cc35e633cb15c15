"""One robot as a pure value: its FSM state plus its consensus core.

This is what every engine runs -- the async checker, the deterministic simulator
and the robot process -- so what the checker proves is what the robots execute.
Inputs go in, a new :class:`Robot` and effects come out; no I/O.

How the FSM and the consensus core meet (the spec's ``consensus:`` block):

* firing the block's ``trigger`` event moves the FSM into the candidate state and
  calls :meth:`Core.trigger`;
* the core's decisions assign roles: ``MASTER`` puts the FSM in the winner state;
  ``LOST`` and ``JOINED`` move a candidate, or a robot in a join state (one with a
  ``receive`` of the sync channel), to the follower state; ``FOLLOWER`` moves such
  a robot, or a follower, along the follower's ``receive`` of the path channel;
* a master in the winner state sends its path with :meth:`Executor.path_ready`;
* a robot that enters a join state while the core waits in a round joins it.

With a ``release`` channel in the block (held rounds: the winner's successor states
are still ones the invariant counts) the round lasts until the master releases it:

* a master that holds the round and stands where the FSM sends on ``release``
  releases it with :meth:`Executor.release` (the core's :meth:`Core.release`), along
  that send;
* the core's ``RELEASED`` moves a follower along its ``receive`` of the path (if it
  never got it) and then along its ``receive`` of ``release``.

The release channel is the consensus's, as the sync and the path are: no plain
message travels on it, so no stale one can free a robot of a later round.

Transitions on channels the block does not own are plain messages: a send puts
one message per receiver in flight, a receive consumes one.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import NamedTuple

from swarmrt.core.consensus import Core, Decision, Durable, Effect, Msg, Phase, Role, Timer, Variant
from swarmrt.core.renaming import Renaming
from swarmrt.core.spec import Action, ChannelKind, Spec, Transition

__all__ = ["ChanMsg", "Executor", "Moved", "Robot"]


class ChanMsg(NamedTuple):
    """A message on a channel that no consensus block owns."""

    channel: str
    src: int  # the sending robot
    dst: int  # the receiving robot

    def renamed(self, rn: Renaming) -> ChanMsg:
        """This message in a state renamed by ``rn`` (fields: :data:`CHANMSG_FIELDS`)."""
        return self._replace(src=rn.robot(self.src), dst=rn.robot(self.dst))


CHANMSG_FIELDS = {"channel": "kept", "src": "robot", "dst": "robot"}


class Robot(NamedTuple):
    """One robot's whole state: where its FSM stands and its consensus core."""

    state: int  # index into spec.states
    core: Core | None  # None when the spec has no consensus block


@dataclass(frozen=True)
class Moved:
    """An FSM transition the robot took (for logs, the supervisor and timelines)."""

    src: str  # the state it left
    dst: str  # the state it entered
    label: str  # the event, "c!" / "c?" for channels, "role:…" for a role the consensus assigned
    round: int = -1  # the core's round when it moved (-1: no consensus block)


Out = tuple[Robot, tuple[Effect | ChanMsg | Moved, ...]]


class Executor:
    """The rules of one spec, applied to :class:`Robot` values.

    ``spec`` is the robot's FSM, ``robots`` the swarm's size and ``variant`` the
    consensus protocol the cores run (a deliberately broken one, to test the checker).
    """

    def __init__(self, spec: Spec, robots: int, variant: Variant = Variant.CORRECT) -> None:
        self.spec = spec
        self.k = robots
        self.variant = variant
        self.idx = {s: i for i, s in enumerate(spec.states)}
        cons = spec.consensus
        self.cons = cons
        owned = {cons.sync, cons.path, *((cons.release,) if cons.release else ())} if cons else set()
        self.hold = bool(cons and cons.release)
        self.release_sends: dict[int, Transition] = {}  # state -> its send of the release (the first)
        self.release_receives: dict[int, Transition] = {}  # state -> its receive of the release (the first)
        self.owned = owned
        self.events: list[list[Transition]] = [[] for _ in spec.states]
        self.sends: list[list[Transition]] = [[] for _ in spec.states]
        self.receives: list[dict[str, list[Transition]]] = [{} for _ in spec.states]
        for t in spec.transitions:
            s = self.idx[t.src]
            if t.action is Action.EVENT:
                self.events[s].append(t)
            elif t.label in owned:
                if cons and t.label == cons.release:
                    table = self.release_sends if t.action is Action.SEND else self.release_receives
                    table.setdefault(s, t)
                continue
            elif t.action is Action.SEND:
                self.sends[s].append(t)
            else:
                self.receives[s].setdefault(t.label, []).append(t)
        if cons:
            self.candidate = self.idx[cons.state]
            self.winner = self.idx[cons.winner]
            self.follower = self.idx[cons.follower]
            self.joins = frozenset(self.idx[s] for s in cons.join_states(spec))
            self.follows_to = self.idx[cons.follows_to(spec)]
            self.leads_to = self.idx[cons.leads_to(spec)]

    # ------------------------------------------------------------------ life cycle

    def start(self, me: int) -> Robot:
        """Robot ``me`` at boot: in the initial state, with a fresh core."""
        core = Core(me=me, k=self.k, variant=self.variant, hold=self.hold) if self.cons else None
        return Robot(self.idx[self.spec.initial], core)

    def restart(self, me: int, durable: Durable) -> Out:
        """Robot ``me`` back from a crash: in the initial state, its core rebuilt from ``durable``; and its effects."""
        if not self.cons:
            return Robot(self.idx[self.spec.initial], None), ()
        core, effects = Core.restart(me, self.k, durable, self.variant, self.hold)
        return Robot(self.idx[self.spec.initial], core), effects

    # ------------------------------------------------------------------ what a robot can do by itself

    def local_events(self, robot: Robot) -> list[Transition]:
        """The internal events ``robot`` may fire where it stands."""
        return self.events[robot.state]

    def can_send_path(self, robot: Robot) -> bool:
        """The robot is the master, in the winner state: :meth:`path_ready` may be called."""
        return bool(self.cons and robot.state == self.winner and robot.core and robot.core.phase is Phase.MASTER)

    def can_release(self, robot: Robot) -> bool:
        """The master holds its round and stands where the FSM sends the release."""
        return bool(robot.state in self.release_sends and robot.core and robot.core.phase is Phase.HOLDING)

    def release_send(self, robot: Robot) -> Transition:
        """The FSM's send of the release where ``robot`` stands (KeyError if there is none)."""
        return self.release_sends[robot.state]

    def plain_sends(self, robot: Robot) -> list[Transition]:
        """The sends on plain channels ``robot`` may take where it stands."""
        return self.sends[robot.state]

    def plain_receives(self, robot: Robot, channel: str) -> list[Transition]:
        """The receives of ``channel`` (a plain one) ``robot`` may take where it stands."""
        return self.receives[robot.state].get(channel, [])

    # ------------------------------------------------------------------ inputs

    def fire(self, robot: Robot, t: Transition) -> Out:
        """An internal event of the robot."""
        assert t.action is Action.EVENT and self.idx[t.src] == robot.state
        moved = Moved(t.src, t.dst, t.label, self._round(robot))
        robot = robot._replace(state=self.idx[t.dst])
        effects: list[Effect | ChanMsg | Moved] = [moved]
        if self.cons and t.label == self.cons.trigger and robot.state == self.candidate and robot.core:
            core, out = robot.core.trigger()
            robot, more = self._apply(robot._replace(core=core), out)
            effects.extend(more)
        robot, more = self._settle(robot)
        return robot, (*effects, *more)

    def send_plain(self, robot: Robot, t: Transition, me: int, to: int | None = None) -> Out:
        """A send on a plain channel: one message per receiver (``to`` for unicast)."""
        assert t.action is Action.SEND and self.idx[t.src] == robot.state
        if self.spec.channels[t.label] is ChannelKind.BROADCAST:
            msgs = tuple(ChanMsg(t.label, me, j) for j in range(self.k) if j != me)
        else:
            assert to is not None and to != me
            msgs = (ChanMsg(t.label, me, to),)
        robot = robot._replace(state=self.idx[t.dst])
        return robot, (Moved(t.src, t.dst, f"{t.label}!", self._round(robot)), *msgs)

    def receive_plain(self, robot: Robot, t: Transition) -> Out:
        """A receive on a plain channel: the robot takes ``t``, consuming one message."""
        assert t.action is Action.RECEIVE and self.idx[t.src] == robot.state
        return robot._replace(state=self.idx[t.dst]), (Moved(t.src, t.dst, f"{t.label}?", self._round(robot)),)

    def path_ready(self, robot: Robot, path: Hashable) -> Out:
        """The master's path is computed: send it and follow it."""
        assert self.cons and robot.core and self.can_send_path(robot)
        round_ = robot.core.round
        core, out = robot.core.path_ready(path)
        moved = Moved(self.cons.winner, self.spec.states[self.leads_to], f"{self.cons.path}!", round_)
        robot, more = self._apply(Robot(self.leads_to, core), out)
        return robot, (moved, *more)

    def release(self, robot: Robot) -> Out:
        """Held rounds: the master leaves what it held and tells every robot, along the FSM's send of the release."""
        assert self.cons and robot.core and self.can_release(robot)
        t = self.release_sends[robot.state]
        round_ = robot.core.round
        core, out = robot.core.release()
        robot, more = self._apply(Robot(self.idx[t.dst], core), out)
        return robot, (Moved(t.src, t.dst, f"{t.label}!", round_), *more)

    def deliver(self, robot: Robot, msg: Msg) -> Out:
        """A consensus message arrived."""
        assert robot.core is not None
        core, out = robot.core.receive(msg)
        return self._apply(robot._replace(core=core), out)

    def timeout(self, robot: Robot, timer: Timer) -> Out:
        """The core's ``timer`` fired (nothing happens without a consensus block)."""
        return self._core_input(robot, lambda core: core.timeout(timer))

    def peer_down(self, robot: Robot, peer: int) -> Out:
        """Robot ``peer`` is down, as the robot's failure detector says."""
        return self._core_input(robot, lambda core: core.peer_down(peer))

    def peer_up(self, robot: Robot, peer: int) -> Out:
        """Robot ``peer`` is up again."""
        return self._core_input(robot, lambda core: core.peer_up(peer))

    def land(self, robot: Robot, core: Core, out: tuple[Effect, ...]) -> Out:
        """The robot once its core took an input: ``core`` and ``out`` are what the core returned."""
        return self._apply(robot._replace(core=core), out)

    def _core_input(self, robot: Robot, step: Callable[[Core], tuple[Core, tuple[Effect, ...]]]) -> Out:
        if robot.core is None:
            return robot, ()
        core, out = step(robot.core)
        return self._apply(robot._replace(core=core), out)

    # ------------------------------------------------------------------ role assignment

    def _round(self, robot: Robot) -> int:
        return robot.core.round if robot.core else -1

    def _apply(self, robot: Robot, out: tuple[Effect, ...]) -> Out:
        effects: list[Effect | ChanMsg | Moved] = []
        for e in out:
            effects.append(e)
            if isinstance(e, Decision):
                robot, moves = self._decide(robot, e)
                effects.extend(moves)
        robot, more = self._settle(robot)
        return robot, (*effects, *more)

    def _move(self, robot: Robot, dst: int, label: str, round_: int) -> tuple[Robot, Moved]:
        moved = Moved(self.spec.states[robot.state], self.spec.states[dst], label, round_)
        return robot._replace(state=dst), moved

    def _decide(self, robot: Robot, d: Decision) -> tuple[Robot, list[Moved]]:
        assert self.cons is not None
        moves: list[Moved] = []
        sync, path = self.cons.sync, self.cons.path
        free = robot.state == self.candidate or robot.state in self.joins
        if d.role is Role.MASTER:
            if robot.state != self.winner:
                label = f"{sync}!" if robot.state == self.candidate else "role:master"
                robot, m = self._move(robot, self.winner, label, d.round)
                moves.append(m)
        elif d.role in (Role.LOST, Role.JOINED):
            if free:
                robot, m = self._move(robot, self.follower, f"{sync}?", d.round)
                moves.append(m)
        elif d.role is Role.FOLLOWER:
            if free:
                robot, m = self._move(robot, self.follower, f"{sync}?", d.round)
                moves.append(m)
            if robot.state == self.follower:
                robot, m = self._move(robot, self.follows_to, f"{path}?", d.round)
                moves.append(m)
        elif d.role is Role.RELEASED:
            if robot.state == self.follower:  # the path never came: the release says where it led
                robot, m = self._move(robot, self.follows_to, f"{path}?", d.round)
                moves.append(m)
            t = self.release_receives.get(robot.state)
            if t is not None:
                robot, m = self._move(robot, self.idx[t.dst], f"{t.label}?", d.round)
                moves.append(m)
        return robot, moves

    def _settle(self, robot: Robot) -> Out:
        """Rules that apply whenever the FSM lands somewhere."""
        if not self.cons or robot.core is None:
            return robot, ()
        core = robot.core
        if robot.state in self.joins and core.phase is Phase.WAITING:
            robot, m = self._move(robot, self.follower, f"{self.cons.sync}?", core.round)
            return robot, (m,)
        if robot.state == self.candidate and not core.candidate and core.phase is Phase.IDLE:
            # the round we wanted ended without us: stand again in the current one
            new, out = core.trigger()
            return self._apply(robot._replace(core=new), out)
        return robot, ()
