"""What every step of the async semantics shares: the robot's own moves, the network's, and their effects.

:class:`_AsyncBase` is the base of :class:`~swarmrt.verify.asyncsem.AsyncSystem` and of
its parts (:mod:`._async_links`, :mod:`._async_pools`, :mod:`._async_covering`,
:mod:`._async_symmetry`): it declares what they all read, and holds the steps both the
explicit links and the pools take -- a robot's events, plain sends and path, a partition
and its heal, the notices of a peer going down or up -- and :meth:`_AsyncBase._commit`,
which applies a step's effects to a global state.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from swarmrt.core.consensus import Decision, Msg, Role, Send
from swarmrt.core.executor import ChanMsg, Executor, Moved, Robot
from swarmrt.core.spec import Spec, Transition
from swarmrt.verify._async_folding import LocalCycles
from swarmrt.verify._async_state import FOLLOWS_MASTER, ONE_MASTER, AsyncOptions, AsyncStep, GState, _sorted

__all__: list[str] = []


class _AsyncBase:
    """The state the parts of :class:`~swarmrt.verify.asyncsem.AsyncSystem` read, and the steps they share."""

    spec: Spec
    k: int
    options: AsyncOptions
    pruned: dict[str, int]
    truncated: set[GState | None]
    ex: Executor
    idx: dict[str, int]
    trigger: Transition | None
    cycles: LocalCycles | None
    _expanding: GState | None

    def _network_steps(self, g: GState) -> Iterator[tuple[AsyncStep, GState | None]]:
        """A partition (at most ``partition`` of them, one at a time) and its heal."""
        if self.options.partition and self.k >= 2:
            if g.cut == 0 and g.partitions < self.options.partition:
                for mask in range(1, 1 << self.k, 2):  # groups that contain robot 0; the rest is the other side
                    if mask != (1 << self.k) - 1:
                        yield self._partition(g, mask)
            elif g.cut:
                yield self._heal(g)

    def _fsm_steps(self, g: GState, i: int, slot: Robot) -> Iterator[tuple[AsyncStep, GState | None]]:
        """A robot's events, plain sends and path."""
        k, ex = self.k, self.ex
        for t in ex.local_events(slot):
            if g.limit >= 0 and slot.core is not None and t is self.trigger and slot.core.round >= g.limit:
                continue  # the bounded run starts no more rounds
            robot, eff = ex.fire(slot, t)
            yield self._commit(g, AsyncStep("event", i, detail=t), i, robot, eff)
        if ex.can_send_path(slot):
            robot, eff = ex.path_ready(slot, i)
            yield self._commit(g, AsyncStep("path", i), i, robot, eff)
        if ex.can_release(slot):
            robot, eff = ex.release(slot)
            yield self._commit(g, AsyncStep("release", i), i, robot, eff)
        for t in ex.plain_sends(slot):
            targets: Sequence[int | None] = (
                [None] if self.spec.channels[t.label].value == "broadcast" else [j for j in range(k) if j != i]
            )
            for j in targets:
                robot, eff = ex.send_plain(slot, t, i, j)
                yield self._commit(g, AsyncStep("send", i, -1 if j is None else j, t), i, robot, eff)

    def _partition(self, g: GState, mask: int) -> tuple[AsyncStep, GState | None]:
        k = self.k
        links = list(g.links)
        pairs = []
        for a in range(k):
            for b in range(k):
                if a != b and ((mask >> a) & 1) != ((mask >> b) & 1):
                    if not self.options.pool:  # a pool keeps them: they may arrive after the heal, or never
                        links[a * k + b] = ()
                    pairs.append((a, b, False))
        g2 = g._replace(links=tuple(links), cut=mask, partitions=g.partitions + 1)
        return self._notify(g2, AsyncStep("partition", -1, detail=mask), pairs)

    def _heal(self, g: GState) -> tuple[AsyncStep, GState | None]:
        """The partition heals: each robot sees every robot of the other side that is up come back."""
        k, mask = self.k, g.cut
        pairs = [
            (a, b, True)
            for a in range(k)
            for b in range(k)
            if a != b and ((mask >> a) & 1) != ((mask >> b) & 1) and isinstance(g.robots[b], Robot)
        ]
        return self._notify(g._replace(cut=0), AsyncStep("heal", -1, detail=mask), pairs)

    def _notify(
        self, g: GState, step: AsyncStep, pairs: list[tuple[int, int, bool]]
    ) -> tuple[AsyncStep, GState | None]:
        """Tell each observer (first) that a peer (second) went down or came up."""
        cur: GState | None = g
        for observer, peer, up in pairs:
            assert cur is not None
            slot = cur.robots[observer]
            if not isinstance(slot, Robot):
                continue
            robot, eff = (self.ex.peer_up if up else self.ex.peer_down)(slot, peer)
            step, cur = self._commit(cur, step, observer, robot, eff)
            if cur is None:
                return step, None
        return step, cur

    def _in_flight(self, g: GState, i: int, msg: Msg) -> bool:
        """Every copy of ``msg`` that would be sent is already on its way (or cannot be sent)."""
        k = self.k
        dsts = [j for j in range(k) if j != i] if msg.dst == -1 else [msg.dst]
        if self.options.pool:  # pools take every message, to robots down or suspected too
            return all(msg._replace(dst=j) in g.links[i * k + j] for j in dsts)
        return all(
            not isinstance(g.robots[j], Robot) or self._cut(g, i, j) or msg._replace(dst=j) in g.links[i * k + j]
            for j in dsts
        )

    def _cut(self, g: GState, a: int, b: int) -> bool:
        return bool(g.cut) and ((g.cut >> a) & 1) != ((g.cut >> b) & 1)

    def _commit(
        self, g: GState, step: AsyncStep, i: int, robot: Robot, effects: Sequence[Any]
    ) -> tuple[AsyncStep, GState | None]:
        k = self.k
        robots = list(g.robots)
        robots[i] = robot if self.cycles is None else self.cycles.fold(robot)
        links = list(g.links)
        decided = any(isinstance(e, Decision) for e in effects)
        ghost = set(g.ghost) if decided else g.ghost  # (the ghost and the violations change only with a decision)
        bad = set(g.bad) if decided else g.bad
        pool = self.options.pool
        moved = list(step.moved)
        # Every state's links hold nothing their receiver ignores; here only robot i changed and only
        # links out of i gained messages, so those links are the ones to look at again (the links into
        # i only if its core changed: what a core ignores is the core's).
        before = g.robots[i]
        same = isinstance(before, Robot) and before.core is robot.core
        touched = set() if same else {a * k + i for a in range(k)}
        for e in effects:
            if isinstance(e, Moved):
                moved.append((i, e))
            elif isinstance(e, Send | ChanMsg):
                msg = e.msg if isinstance(e, Send) else e
                dsts = [j for j in range(k) if j != i] if msg.dst == -1 else [msg.dst]
                for j in dsts:
                    if not pool and (not isinstance(robots[j], Robot) or self._cut(g, i, j)):
                        continue  # nobody there to receive it: lost with the link
                    copy = msg._replace(dst=j)
                    link = links[i * k + j]
                    if copy in link:
                        continue
                    if len(link) >= self.options.channel_bound and not pool:
                        if self.options.loss:
                            continue
                        self._prune("channel_bound")
                        return step, None
                    links[i * k + j] = _sorted((*link, copy)) if self.options.reorder else (*link, copy)
                    if not pool:  # with pools, _apply prunes what robot j ignores
                        touched.add(i * k + j)
            elif isinstance(e, Decision):  # the ghost is a set, so decisions of different robots commute
                assert isinstance(ghost, set) and isinstance(bad, set)
                if e.role is Role.MASTER:
                    if any(r == e.round and m != i for r, m in ghost):
                        bad.add(ONE_MASTER)
                    ghost.add((e.round, i))
                elif e.role is Role.FOLLOWER and ((e.round, e.master) not in ghost or e.path != e.master):
                    bad.add(FOLLOWS_MASTER)
        for at in touched:
            link = links[at]
            slot = robots[at % k]
            if pool and g.local and g.local[at % k].crashes:
                # A robot that may still crash keeps what it ignores: its restarted core may not
                # ignore it, and the pools keep what was sent to it before it crashed.
                continue
            if link and isinstance(slot, Robot) and slot.core is not None:
                core = slot.core
                if any(isinstance(m, Msg) and core.ignores(m) for m in link):
                    links[at] = tuple(m for m in link if not (isinstance(m, Msg) and core.ignores(m)))
        nxt = GState(
            tuple(robots),
            tuple(links),
            g.cut,
            g.crashes,
            g.partitions,
            tuple(sorted(ghost)) if decided else g.ghost,
            tuple(sorted(bad)) if decided else g.bad,
            g.limit,
            g.local,
        )
        return step._replace(moved=tuple(moved)) if len(moved) != len(step.moved) else step, nxt

    def _prune(self, why: str) -> None:
        self.pruned[why] = self.pruned.get(why, 0) + 1
        self.truncated.add(self._expanding)
