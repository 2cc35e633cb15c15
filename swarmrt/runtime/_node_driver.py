"""How a robot node steps its core: effects applied in order, the core's timers, the durable record.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there).  Every input ends in
:meth:`Driver.step`: the executor's new robot and its effects, applied as transitions and the
durable record first, then the messages they cause, then timers.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any

from swarmrt.core.clock import Handle
from swarmrt.core.consensus import Decision, Durable, Persist, Phase, Role, Send, SetTimer, Timer
from swarmrt.core.executor import ChanMsg, Moved, Robot
from swarmrt.runtime._node_publisher import Publisher
from swarmrt.runtime._node_state import NodeState
from swarmrt.runtime.durable import Saved

__all__ = ["Driver"]


def _unplanned() -> None:
    raise NotImplementedError("the node wires the planner's plan into its driver")


class Driver:
    """Applies what the executor decides: the robot's next state, its effects, its timers and its durable record.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState`; ``publisher``
    sends what the effects say.  :attr:`on_move` is called after every move of a started FSM (the
    node wires the planner's :meth:`swarmrt.runtime._node_planning.Planner.plan` into it).
    """

    def __init__(self, state: NodeState, publisher: Publisher) -> None:
        self.st = state
        self.publisher = publisher
        self.on_move: Callable[[], None] = _unplanned
        self.timers: dict[Timer, Handle] = {}
        self.durable = Durable()  # the core's record as last saved
        self.horizon_ns = 0  # the replay horizon as last saved (see Saved)

    # ------------------------------------------------------------------ effects

    def step(self, out: tuple[Robot, tuple[Any, ...]], master: int = -1, path: Hashable = None) -> None:
        """Take the executor's ``out`` (the new robot and its effects); ``master`` and ``path`` go on its records."""
        st = self.st
        before = st.robot.state
        st.robot = out[0]
        self.effects(out[1], master, path)
        if st.resyncing and st.robot.core is not None and st.robot.core.phase is not Phase.RESYNCING:
            st.resyncing = False
            state = st.spec.states[st.robot.state]
            self.publisher.publish(Moved(state, state, "resync", st.round()))
        if st.started and st.robot.state != before:
            self.on_move()

    def effects(self, effects: tuple[Any, ...], master: int = -1, path: Hashable = None) -> None:
        """Apply ``effects`` in order: transitions and the durable record, then the messages, then timers."""
        st = self.st
        decision: Decision | None = None
        for e in effects:
            if isinstance(e, Decision):
                decision = e
            elif isinstance(e, Moved):
                m, p = master, path
                if decision is not None and decision.role in (Role.FOLLOWER, Role.RELEASED):
                    m, p = decision.master, decision.path
                self.publisher.publish(e, m, p)
                st.env.moved(e.dst, m, p)
            elif isinstance(e, Persist):
                self.save(e.durable)
        for e in effects:
            if isinstance(e, Send):
                self.publisher.send(e.msg)
            elif isinstance(e, ChanMsg):
                self.publisher.send_chan(e, path)
        for e in effects:
            if isinstance(e, SetTimer):
                old = self.timers.pop(e.timer, None)
                if old is not None:
                    old.cancel()
                if e.on:
                    self._set_timer(e.timer)

    # ------------------------------------------------------------------ the core's timers

    def _set_timer(self, timer: Timer) -> None:
        holder: list[Handle] = []
        h = self.st.clock.call_later(self.st.config.timer_s(timer), lambda: self._on_timer(timer, holder[0]))
        holder.append(h)
        self.timers[timer] = h

    def _on_timer(self, timer: Timer, handle: Handle) -> None:
        if self.st.stopped or self.timers.get(timer) is not handle:
            return
        del self.timers[timer]
        self.st.record("timer", timer=timer.name)
        self.step(self.st.ex.timeout(self.st.robot, timer))

    # ------------------------------------------------------------------ the durable record

    def save(self, durable: Durable | None = None) -> None:
        """Save the durable record: ``durable`` (default: the core's own) with the incarnation and horizon."""
        st = self.st
        if durable is None:
            durable = st.robot.core.durable if st.robot.core else Durable()
        st.store.save(Saved(durable, st.restarts, st.sealer.epoch, self.horizon_ns))
        self.durable = durable

    def reserve_horizon(self, horizon_ns: int) -> None:
        """The opener is about to accept a frame stamped past the horizon: move it, durably, first."""
        st = self.st
        st.store.save(Saved(self.durable, st.restarts, st.sealer.epoch, horizon_ns))
        self.horizon_ns = horizon_ns
        st.stats["horizon-saves"] += 1
