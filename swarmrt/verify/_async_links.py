"""The explicit links: bounded buffers, each message delivered, duplicated or lost, and faults every robot sees.

Without ``pool`` a link is a sequence of messages, at most ``channel_bound`` of them,
and every step is a step of the whole system: a robot's own move, a delivery (the
oldest of a link, or any with ``reorder``; a copy may stay with ``dup``), a loss, a
crash (the messages to the victim are lost with it) or a restart, a partition or its
heal.
"""

from __future__ import annotations

from collections.abc import Iterator

from swarmrt.core.consensus import Durable, Send, Timer
from swarmrt.core.executor import ChanMsg, Robot
from swarmrt.verify._async_base import _AsyncBase
from swarmrt.verify._async_state import AsyncStep, Down, GState, Message, _msg_key, _remove

__all__: list[str] = []


class _Links(_AsyncBase):
    """The steps of the explicit links (:class:`~swarmrt.verify.asyncsem.AsyncSystem` without ``pool``)."""

    def _link_successors(self, g: GState) -> Iterator[tuple[AsyncStep, GState | None]]:
        """Every step of a state of the explicit links: robots' own, deliveries and losses, faults, the network."""
        k, opt = self.k, self.options
        for i, slot in enumerate(g.robots):
            if isinstance(slot, Robot):
                yield from self._own_steps(g, i, slot)
        for src in range(k):
            for dst in range(k):
                link = g.links[src * k + dst]
                if not link:
                    continue
                target = g.robots[dst]
                choices = sorted(set(link), key=_msg_key) if opt.reorder else [link[0]]
                for msg in choices:
                    if isinstance(target, Robot):
                        yield from self._deliver(g, src, dst, target, msg)
                    if opt.loss:
                        yield AsyncStep("lose", -1, src, msg), g._replace(links=_remove(g.links, src * k + dst, msg))
        for i, slot in enumerate(g.robots):
            if isinstance(slot, Robot) and g.crashes < opt.crash:
                yield self._crash(g, i, slot)
            if isinstance(slot, Down):
                yield self._restart(g, i, slot)
        yield from self._network_steps(g)

    def _own_steps(self, g: GState, i: int, slot: Robot) -> Iterator[tuple[AsyncStep, GState | None]]:
        """What a robot that is up does by itself: events, plain sends, its path, timers."""
        k, ex, opt = self.k, self.ex, self.options
        yield from self._fsm_steps(g, i, slot)
        if slot.core is not None and (opt.pool or not any(g.links[j * k + i] for j in range(k))):
            # timers are slower than the network: one expires only when nothing is on its way here
            # (with pools, any time: what is on its way may never come)
            for timer in Timer:
                robot, eff = ex.timeout(slot, timer)
                if any(isinstance(e, Send) and not self._in_flight(g, i, e.msg) for e in eff):
                    yield self._commit(g, AsyncStep("timeout", i, detail=timer), i, robot, eff)

    def _deliver(
        self, g: GState, src: int, dst: int, target: Robot, msg: Message
    ) -> Iterator[tuple[AsyncStep, GState | None]]:
        keep_copy = [False, True] if self.options.dup else [False]
        for keep in keep_copy:
            links = g.links if keep else _remove(g.links, src * self.k + dst, msg)
            base = g._replace(links=links)
            kind = "dup" if keep else "deliver"
            if isinstance(msg, ChanMsg):
                for t in self.ex.plain_receives(target, msg.channel):
                    robot, eff = self.ex.receive_plain(target, t)
                    yield self._commit(base, AsyncStep(kind, dst, src, (msg, t)), dst, robot, eff)
            else:
                robot, eff = self.ex.deliver(target, msg)
                yield self._commit(base, AsyncStep(kind, dst, src, msg), dst, robot, eff)

    def _crash(self, g: GState, i: int, slot: Robot) -> tuple[AsyncStep, GState | None]:
        assert slot.core is not None or not self.spec.consensus
        durable = slot.core.durable if slot.core else Durable()
        robots = list(g.robots)
        robots[i] = Down(durable)
        links = list(g.links)
        for j in range(self.k):
            links[j * self.k + i] = ()
        g2 = g._replace(robots=tuple(robots), links=tuple(links), crashes=g.crashes + 1)
        return self._notify(g2, AsyncStep("crash", i), [(j, i, False) for j in range(self.k) if j != i])

    def _restart(self, g: GState, i: int, slot: Down) -> tuple[AsyncStep, GState | None]:
        robot, eff = self.ex.restart(i, slot.durable)
        step = AsyncStep("restart", i)
        step, g2 = self._commit(g, step, i, robot, eff)
        if g2 is None:
            return step, None
        return self._notify(g2, step, [(j, i, True) for j in range(self.k) if j != i and not self._cut(g2, i, j)])
