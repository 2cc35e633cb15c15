"""The message pools: every step one robot's own, computed once per context.

With ``pool`` a link is the set of every message sent on it that its receiver may
still use, and delivering one leaves it there.  Besides the network's partitions,
every step is one robot's: its own moves, a message of a pool arriving, and (with
the late failure detector) its crash, restart, suspicion and trust; with the perfect
detector a crash or restart is one step that every robot that can see it sees.  A
robot's moves depend only on its context, so they are cached by it
(:meth:`_Pools._moves_of`), and so is what a core does with an input
(:meth:`_Pools._each`).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterator, Sequence
from functools import partial
from typing import Any

from swarmrt.core.consensus import Core, Decision, Durable, Effect, Msg, Phase, Send, Timer
from swarmrt.core.executor import ChanMsg, Moved, Robot
from swarmrt.verify._async_base import _AsyncBase
from swarmrt.verify._async_state import AsyncStep, Budget, Down, GState, Move, _compositions, _put

__all__ = ["INPUTS_CACHED", "MOVES_CACHED"]

MOVES_CACHED = 20_000  # robot contexts whose moves are kept (the cache starts again when full)
INPUTS_CACHED = 200_000  # (core, input) pairs whose outcome is kept (likewise)


class _Pools(_AsyncBase):
    """The steps of the message pools (:class:`~swarmrt.verify.asyncsem.AsyncSystem` with ``pool``)."""

    _moves: dict[Hashable, list[tuple[AsyncStep, Move | None]]]
    _inputs: dict[Hashable, tuple[Core | None, tuple[Effect, ...]]]

    def shares(self) -> list[tuple[int, ...]]:
        """The ways the root shares the crashes out among the robots (with pools): robot i may crash share[i] times.

        Each is a graph of its own below the root: its states carry its budgets, so no
        other state is in two of them, and every run is a run of one of them.
        """
        if not (self.options.pool and self.options.crash):
            return [(0,) * self.k]
        return [self.options.share] if self.options.share else _compositions(self.options.crash, self.k)

    def _budgets(self, crashes: Sequence[int]) -> tuple[Budget, ...]:
        return tuple(Budget(c, 0, (0,) * self.k) for c in crashes)

    def _choose_faults(self, g: GState) -> Iterator[tuple[AsyncStep, GState | None]]:
        """At the root: which robots may crash (``crash`` crashes shared out among them, every way: :meth:`shares`)."""
        for share in self.shares():
            yield AsyncStep("faults", -1, detail=share), g._replace(local=self._budgets(share))

    def _seen_faults(self, g: GState) -> Iterator[tuple[AsyncStep, GState | None]]:
        """With the perfect failure detector: a crash, or a restart, and every robot that can see it sees it at once.

        A robot cut off from the victim by a partition sees it at the heal (it saw the
        victim go down when the partition began).
        """
        for i, slot in enumerate(g.robots):
            if isinstance(slot, Down):
                step, nxt = self._restart_local(g, i, slot)
                up = True
            elif g.local[i].crashes:
                assert isinstance(slot, Robot)
                step, nxt = self._crash_local(g, i, slot)
                up = False
            else:
                continue
            if nxt is None:
                yield step, None
                continue
            seen = [(j, i, up) for j in range(self.k) if j != i and not self._cut(nxt, i, j)]
            yield self._notify(nxt, step, seen)

    def _robot_steps(self, g: GState, i: int) -> Iterator[tuple[AsyncStep, GState | None]]:
        """Everything robot i does with pools (see :meth:`_local_steps`), from a cache.

        What robot i does depends only on its context: its slot and budget, the pools
        into and out of it, its peers' crash counts, the ghost record, the violations
        seen, the round limit and the partition in force.  The same context recurs in
        many global states (the other robots differ), so its moves are computed once:
        each move is the new slot and budget of robot i, the pools it changed, and the
        ghost and violations after it.  Applying a move prunes what a changed pool's
        receiver ignores.
        """
        for step, move in self._moves_of(g, i):
            yield step, g if move is None else self._apply(g, i, move)

    def _moves_of(self, g: GState, i: int) -> list[tuple[AsyncStep, Move | None]]:
        """Robot i's moves in ``g``'s context (cached); a step that changes nothing has the move None."""
        k = self.k
        key = (
            i,
            g.robots[i],
            g.local[i],
            g.links[i::k],
            g.links[i * k : i * k + k],
            tuple(b.crashed for b in g.local),
            g.ghost,
            g.bad,
            g.limit,
            g.cut,
        )
        moves = self._moves.get(key)
        if moves is not None:
            return moves
        moves = []
        for step, raw in self._local_steps(g, i):
            assert raw is not None, "with pools no bound cuts a step"
            changed = tuple(  # only links into or out of robot i change, and out of it only by sends
                (at, raw.links[at], tuple(m for m in raw.links[at] if m not in g.links[at]))
                for at in range(k * k)
                if raw.links[at] is not g.links[at]
            )
            if not changed and raw == g:
                moves.append((step, None))  # it changes nothing: no step for the search
                continue
            moves.append((step, (raw.robots[i], raw.local[i], changed, raw.ghost, raw.bad)))
        if len(self._moves) >= MOVES_CACHED:
            self._moves.clear()
        self._moves[key] = moves
        return moves

    def _apply(self, g: GState, i: int, move: Move) -> GState:
        k = self.k
        slot, budget, changed, ghost, bad = move
        links = list(g.links)
        for at, link, added in changed:
            j = at % k
            receiver = g.robots[j]
            core = receiver.core if isinstance(receiver, Robot) else None
            if j != i and added and core is not None and not g.local[j].crashes:
                # Robot j keeps nothing it ignores (see _commit): the rest of the link was pruned
                # when j last changed, or when it restarted, and what it ignores stays ignored.
                ignored = [m for m in added if isinstance(m, Msg) and core.ignores(m)]
                if ignored:
                    link = tuple(m for m in link if m not in ignored)
            links[at] = link
        return GState(
            _put(g.robots, i, slot),
            tuple(links),
            g.cut,
            g.crashes,
            g.partitions,
            ghost,
            bad,
            g.limit,
            _put(g.local, i, budget),
        )

    def _local_steps(self, g: GState, i: int) -> Iterator[tuple[AsyncStep, GState | None]]:
        """Everything robot i does with pools; none of it touches another robot's state.

        Besides its own steps: a message of a pool to it arrives (unless a partition cuts
        it off from the sender).  With the late detector, too: it crashes (its budget) or
        restarts; it suspects a peer that crashed since it last noticed, or trusts a
        suspected peer again (not one a partition cuts it off from: the heal tells it).
        (With the perfect one those are :meth:`_seen_faults`.)  Messages stay in the pools when
        their receiver crashes, and are sent to robots that are down or suspected: a pool
        may lose any of them anyway, so every run of crashes and partitions is one of
        these runs.  A folded robot (:class:`LocalCycles`) does what it would do from each
        state of its class, but the quiet events inside it.
        """
        k, ex = self.k, self.ex
        slot = g.robots[i]
        budget = g.local[i]
        late = self.options.detector == "late"  # else crashes and restarts are steps that every robot sees
        if isinstance(slot, Down):
            if late:
                yield self._restart_local(g, i, slot)
            return
        assert isinstance(slot, Robot)
        cycles = self.cycles
        slots: tuple[tuple[Robot, int], ...] = ((slot, -1),)
        if cycles is not None and cycles.folded(slot):
            slots = tuple((slot._replace(state=s), s) for s in cycles.members[slot.state])
        for member, start in slots:
            for step, nxt in self._fsm_steps(g, i, member):
                if start < 0:
                    yield step, nxt
                elif not (step.kind == "event" and step.detail in cycles.quiet):  # type: ignore[union-attr]
                    yield step._replace(start=start), nxt  # (going round the class is no step)
        if slot.core is not None:
            for timer in Timer:
                yield from self._each(
                    g, i, slots, AsyncStep("timeout", i, detail=timer), partial(Core.timeout, timer=timer), True
                )
        for src in range(k):
            link = g.links[src * k + i]
            if link and not self._cut(g, src, i):  # across a partition nothing arrives until the heal
                for msg in link:
                    if isinstance(msg, ChanMsg):
                        for member, start in slots:
                            for t in ex.plain_receives(member, msg.channel):
                                robot, eff = ex.receive_plain(member, t)
                                step = AsyncStep("dup", i, src, (msg, t), start=start)
                                yield self._commit(g, step, i, robot, eff)
                    else:  # any message of the pool arrives (and stays)
                        step = AsyncStep("dup", i, src, msg)
                        yield from self._each(g, i, slots, step, partial(Core.receive, msg=msg), False)
        if budget.crashes and late:
            yield self._crash_local(g, i, slot)
        if slot.core is None or not late:
            return
        for peer in range(k):
            if peer == i:
                continue
            if peer in slot.core.down:
                if not self._cut(g, i, peer):  # across a partition, the heal tells it
                    trust = AsyncStep("trust", i, peer)
                    yield from self._each(g, i, slots, trust, partial(Core.peer_up, peer=peer), None)
                continue
            if g.local[peer].crashed > budget.noticed[peer]:
                spent = budget._replace(noticed=_put(budget.noticed, peer, g.local[peer].crashed))
                suspect = AsyncStep("suspect", i, peer, "crashed")
                for step, nxt in self._each(g, i, slots, suspect, partial(Core.peer_down, peer=peer), None):
                    yield step, None if nxt is None else nxt._replace(local=_put(nxt.local, i, spent))

    def _each(
        self,
        g: GState,
        i: int,
        slots: tuple[tuple[Robot, int], ...],
        step: AsyncStep,
        take: partial[tuple[Core, tuple[Effect, ...]]],
        sends: bool | None,
    ) -> Iterator[tuple[AsyncStep, GState | None]]:
        """One input of robot i's core (``take``: a method of Core and its arguments), from each of ``slots``.

        ``slots``: the robot's slot, or the states of its class.

        ``sends``: the step counts only if it sends something not yet in the pools (True:
        a timer), or if it does that or changes the robot (False: a delivery; a copy
        already answered is the same state again), or always (None).  The core takes the
        input once; the states of a class end alike (once folded) unless the core decides
        something or waits in a round, and then two that end alike give one step.
        """
        core = slots[0][0].core
        assert core is not None
        # A core is an immutable value and its inputs are pure: the same core takes the same input
        # alike in every context, so what it does is kept (the input: its method and arguments).
        key = (core, take.func, *take.keywords.items())
        taken = self._inputs.get(key)
        if taken is None:
            if len(self._inputs) >= INPUTS_CACHED:
                self._inputs.clear()
            new, out = take(core)
            taken = self._inputs[key] = (None if new is core else new, out)
        new = core if taken[0] is None else taken[0]  # (a core left as it was stays this very object)
        out = taken[1]
        cycles = self.cycles
        done: list[tuple[Robot, tuple[Any, ...]]] = []
        for n, (member, start) in enumerate(slots):
            if n:
                assert cycles is not None
                if not (new.phase is Phase.WAITING and cycles.waits[member.state]) and not any(
                    isinstance(e, Decision) for e in out
                ):
                    return  # nothing tells the states of the class apart: the first one's step is the step
            robot, eff = self.ex.land(member, new, out)
            if sends is not None:
                fresh = any(isinstance(e, Send) and not self._in_flight(g, i, e.msg) for e in eff)
                if not fresh and (sends or robot == member):
                    continue
            if start >= 0:
                assert cycles is not None
                end = (cycles.fold(robot), tuple(e for e in eff if not isinstance(e, Moved)))
                if end in done:
                    continue
                done.append(end)
            yield self._commit(g, step if start < 0 else step._replace(start=start), i, robot, eff)

    def _crash_local(self, g: GState, i: int, slot: Robot) -> tuple[AsyncStep, GState | None]:
        durable = slot.core.durable if slot.core else Durable()
        budget = g.local[i]
        spent = budget._replace(crashes=budget.crashes - 1, crashed=budget.crashed + 1)
        return AsyncStep("crash", i), g._replace(robots=_put(g.robots, i, Down(durable)), local=_put(g.local, i, spent))

    def _restart_local(self, g: GState, i: int, slot: Down) -> tuple[AsyncStep, GState | None]:
        robot, eff = self.ex.restart(i, slot.durable)
        step, nxt = self._commit(g, AsyncStep("restart", i), i, robot, eff)
        if nxt is not None:  # a restarted robot starts with no suspicion, and may notice every crash again
            fresh = g.local[i]._replace(noticed=(0,) * self.k)
            nxt = nxt._replace(local=_put(nxt.local, i, fresh))
        return step, nxt
