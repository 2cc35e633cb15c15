"""What a robot node does by itself in a state, and the plain channels' mailboxes.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there): after every move it
schedules the robot's own work (its internal events, path computation and release, plain sends
and receives) after the substrate's compute time for each, or the environment's delay; a plan
made in an older state is void when it comes due.
"""

from __future__ import annotations

from collections import deque

from swarmrt.core.spec import Action, ChannelKind, Transition
from swarmrt.runtime._node_driver import Driver
from swarmrt.runtime._node_state import NodeState
from swarmrt.runtime.trace import plain
from swarmrt.wire import Envelope

__all__ = ["Planner"]


class Planner:
    """Schedules the robot's own work in its current state, and receives on its plain channels.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState`; ``driver``
    steps the core when a planned piece of work comes due.
    """

    def __init__(self, state: NodeState, driver: Driver) -> None:
        self.st = state
        self.driver = driver
        self.gen = 0  # bumped on every FSM move: plans made in an older state are void
        self.mailbox: dict[str, deque[tuple[Envelope, int]]] = {}  # channel -> (message, which copy of it)
        self.pending_receive: set[str] = set()
        self.triggered: set[str] = set()  # world-triggered events pending in this state

    # ------------------------------------------------------------------ plain channels

    def on_plain(self, env: Envelope, copy: int = 0) -> None:
        """A plain-channel message arrived: keep it in its channel's mailbox until the robot receives it."""
        st = self.st
        channel = str(env.body["channel"])
        if channel not in st.spec.channels or channel in st.ex.owned:
            st.stats["unexpected"] += 1
            st.ratelog.warning(
                "unknown-channel", "robot %d got a message on channel %r it does not use", st.me, channel
            )
            return
        box = self.mailbox.setdefault(channel, deque())
        if len(box) >= st.config.mailbox:
            box.popleft()
            st.stats["mailbox-overflow"] += 1
            st.ratelog.warning(
                "mailbox", "robot %d: mailbox of channel %r full, dropped its oldest message", st.me, channel
            )
        box.append((env, copy))
        if st.started:
            self._plan_receive(channel)

    def _plan_receive(self, channel: str) -> None:
        if channel in self.pending_receive or not self.mailbox.get(channel):
            return
        options = self.st.ex.plain_receives(self.st.robot, channel)
        if not options:
            return
        t = options[0]
        self.pending_receive.add(channel)
        gen = self.gen
        self.st.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._receive(gen, channel, t))

    def _receive(self, gen: int, channel: str, t: Transition) -> None:
        self.pending_receive.discard(channel)
        if self.st.stopped or gen != self.gen or not self.mailbox.get(channel):
            return
        env, copy = self.mailbox[channel].popleft()
        if self.st.trace is not None:
            who = {"sender": env.sender, "epoch": env.epoch, "seq": env.seq, "copy": copy}
            self.st.record("receive", channel=channel, src=t.src, dst=t.dst, **who)
        robot, effects = self.st.ex.receive_plain(self.st.robot, t)
        self.driver.step((robot, effects), master=env.sender, path=env.body.get("data"))

    # ------------------------------------------------------------------ planning the robot's own work

    def _dwell(self, t: Transition, fallback: float | None = None) -> float:
        d = self.st.substrate.dwell(t.src, t.dst)
        if d is not None:
            return d
        if fallback is not None:
            return fallback
        return self.st.env.delay(t.label, self._since_start())

    def _since_start(self) -> float:
        """Seconds since the swarm started: the environment's schedule is shared by every robot."""
        st = self.st
        if st.config.start_at_ns:
            return max(0.0, (st.clock.wall_ns() - st.config.start_at_ns) / 1e9)
        return st.clock.now() - st.t0

    def plan(self) -> None:
        """Schedule what the robot does by itself in its current state (called after every move)."""
        st = self.st
        self.gen += 1
        self.pending_receive.clear()
        self.triggered.clear()
        gen = self.gen
        robot = st.robot
        if st.ex.can_send_path(robot):
            t = self._winner_send()
            st.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._path_ready(gen))
        if st.ex.can_release(robot):
            t = st.ex.release_send(robot)
            st.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._release(gen))
        sends = st.ex.plain_sends(robot)
        if sends:  # one send at a time
            send = sends[0]
            st.clock.call_later(self._dwell(send, fallback=0.0), lambda: self._send_plain(gen, send))
        events = st.ex.local_events(robot)
        if events:
            event = st.env.choose(events)  # None: the world will trigger() one when it happens
            if event is not None:
                st.clock.call_later(self._dwell(event), lambda: self._fire(gen, event))
        for channel in list(self.mailbox):
            self._plan_receive(channel)

    def _winner_send(self) -> Transition:
        cons = self.st.spec.consensus
        assert cons is not None
        for t in self.st.spec.transitions:
            if t.src == cons.winner and t.action is Action.SEND and t.label == cons.path:
                return t
        raise AssertionError("a consensus spec has a send of the path from the winner state")

    def trigger(self, label: str) -> bool:
        """The world says internal event ``label`` happened (:meth:`swarmrt.runtime.node.RobotNode.trigger`)."""
        st = self.st
        if st.stopped or not st.started:
            return False
        match = [t for t in st.ex.local_events(st.robot) if t.label == label]
        if not match:
            return False
        if label not in self.triggered:
            self.triggered.add(label)
            t, gen = match[0], self.gen
            st.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._fire(gen, t))
        return True

    def _fire(self, gen: int, t: Transition) -> None:
        if self.st.stopped or gen != self.gen:
            return
        self.st.record("fire", label=t.label, src=t.src, dst=t.dst)
        self.driver.step(self.st.ex.fire(self.st.robot, t))

    def _path_ready(self, gen: int) -> None:
        st = self.st
        if st.stopped or gen != self.gen or not st.ex.can_send_path(st.robot):
            return
        assert st.robot.core is not None
        path = st.env.path_for(st.robot.core.round, st.me)
        if st.trace is not None:
            st.record("path", path=plain(path))
        self.driver.step(st.ex.path_ready(st.robot, path), master=st.me, path=path)

    def _release(self, gen: int) -> None:
        if self.st.stopped or gen != self.gen or not self.st.ex.can_release(self.st.robot):
            return
        self.st.record("release")
        self.driver.step(self.st.ex.release(self.st.robot), master=self.st.me)

    def _send_plain(self, gen: int, t: Transition) -> None:
        st = self.st
        if st.stopped or gen != self.gen:
            return
        to = None if st.spec.channels[t.label] is ChannelKind.BROADCAST else st.env.peer()
        path = st.env.path_for(st.step, st.me)
        st.record("send_plain", label=t.label, src=t.src, dst=t.dst, to=to)
        robot, effects = st.ex.send_plain(st.robot, t, st.me, to)
        self.driver.step((robot, effects), master=st.me, path=path)
