"""What a robot node does by itself in a state, and the plain channels' mailboxes.

A layer of :class:`swarmrt.runtime.node.RobotNode`: after every move it schedules the
robot's own work (its internal events, path computation and release, plain sends and
receives) after the substrate's compute time for each, or the environment's delay; a plan
made in an older state is void when it comes due.
"""

from __future__ import annotations

from collections import deque

from swarmrt.core.spec import Action, ChannelKind, Transition
from swarmrt.runtime._node_core import _NodeCore
from swarmrt.runtime.trace import plain
from swarmrt.wire import Envelope

__all__: list[str] = []


class _NodePlanning(_NodeCore):
    """The planning layer of :class:`swarmrt.runtime.node.RobotNode`."""

    # ------------------------------------------------------------------ plain channels

    def _on_plain(self, env: Envelope, copy: int = 0) -> None:
        channel = str(env.body["channel"])
        if channel not in self.spec.channels or channel in self.ex.owned:
            self.stats["unexpected"] += 1
            self.log.warning(
                "unknown-channel", "robot %d got a message on channel %r it does not use", self.me, channel
            )
            return
        box = self.mailbox.setdefault(channel, deque())
        if len(box) >= self.config.mailbox:
            box.popleft()
            self.stats["mailbox-overflow"] += 1
            self.log.warning(
                "mailbox", "robot %d: mailbox of channel %r full, dropped its oldest message", self.me, channel
            )
        box.append((env, copy))
        if self.started:
            self._plan_receive(channel)

    def _plan_receive(self, channel: str) -> None:
        if channel in self.pending_receive or not self.mailbox.get(channel):
            return
        options = self.ex.plain_receives(self.robot, channel)
        if not options:
            return
        t = options[0]
        self.pending_receive.add(channel)
        gen = self.gen
        self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._receive(gen, channel, t))

    def _receive(self, gen: int, channel: str, t: Transition) -> None:
        self.pending_receive.discard(channel)
        if self.stopped or gen != self.gen or not self.mailbox.get(channel):
            return
        env, copy = self.mailbox[channel].popleft()
        who = {"sender": env.sender, "epoch": env.epoch, "seq": env.seq, "copy": copy}
        self._trace("receive", channel=channel, src=t.src, dst=t.dst, **who)
        robot, effects = self.ex.receive_plain(self.robot, t)
        self._step((robot, effects), master=env.sender, path=env.body.get("data"))

    # ------------------------------------------------------------------ planning the robot's own work

    def _dwell(self, t: Transition, fallback: float | None = None) -> float:
        d = self.substrate.dwell(t.src, t.dst)
        if d is not None:
            return d
        if fallback is not None:
            return fallback
        return self.env.delay(t.label, self._since_start())

    def _since_start(self) -> float:
        """Seconds since the swarm started: the environment's schedule is shared by every robot."""
        if self.config.start_at_ns:
            return max(0.0, (self.clock.wall_ns() - self.config.start_at_ns) / 1e9)
        return self.clock.now() - self.t0

    def _plan(self) -> None:
        """Schedule what the robot does by itself in its current state (called after every move)."""
        self.gen += 1
        self.pending_receive.clear()
        self.triggered.clear()
        gen = self.gen
        robot = self.robot
        if self.ex.can_send_path(robot):
            t = self._winner_send()
            self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._path_ready(gen))
        if self.ex.can_release(robot):
            t = self.ex.release_send(robot)
            self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._release(gen))
        sends = self.ex.plain_sends(robot)
        if sends:  # one send at a time
            send = sends[0]
            self.clock.call_later(self._dwell(send, fallback=0.0), lambda: self._send_plain(gen, send))
        events = self.ex.local_events(robot)
        if events:
            event = self.env.choose(events)  # None: the world will trigger() one when it happens
            if event is not None:
                self.clock.call_later(self._dwell(event), lambda: self._fire(gen, event))
        for channel in list(self.mailbox):
            self._plan_receive(channel)

    def _winner_send(self) -> Transition:
        cons = self.spec.consensus
        assert cons is not None
        for t in self.spec.transitions:
            if t.src == cons.winner and t.action is Action.SEND and t.label == cons.path:
                return t
        raise AssertionError("a consensus spec has a send of the path from the winner state")

    def trigger(self, label: str) -> bool:
        """The world says internal event ``label`` happened (e.g. the camera sees the target).

        It fires after the substrate's compute time for the transition (T), if
        the robot is still in the same state by then.  False when the current
        state has no such event (nothing happens).
        """
        if self.stopped or not self.started:
            return False
        match = [t for t in self.ex.local_events(self.robot) if t.label == label]
        if not match:
            return False
        if label not in self.triggered:
            self.triggered.add(label)
            t, gen = match[0], self.gen
            self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._fire(gen, t))
        return True

    def _fire(self, gen: int, t: Transition) -> None:
        if self.stopped or gen != self.gen:
            return
        self._trace("fire", label=t.label, src=t.src, dst=t.dst)
        self._step(self.ex.fire(self.robot, t))

    def _path_ready(self, gen: int) -> None:
        if self.stopped or gen != self.gen or not self.ex.can_send_path(self.robot):
            return
        assert self.robot.core is not None
        path = self.env.path_for(self.robot.core.round, self.me)
        self._trace("path", path=plain(path))
        self._step(self.ex.path_ready(self.robot, path), master=self.me, path=path)

    def _release(self, gen: int) -> None:
        if self.stopped or gen != self.gen or not self.ex.can_release(self.robot):
            return
        self._trace("release")
        self._step(self.ex.release(self.robot), master=self.me)

    def _send_plain(self, gen: int, t: Transition) -> None:
        if self.stopped or gen != self.gen:
            return
        to = None if self.spec.channels[t.label] is ChannelKind.BROADCAST else self.env.peer()
        path = self.env.path_for(self.step, self.me)
        self._trace("send_plain", label=t.label, src=t.src, dst=t.dst, to=to)
        robot, effects = self.ex.send_plain(self.robot, t, self.me, to)
        self._step((robot, effects), master=self.me, path=path)
