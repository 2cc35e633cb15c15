"""How a round ends and how a robot catches up: the path followed, the outcome learnt from peers.

The layer of :class:`swarmrt.core.consensus.Core` above its ballots
(:mod:`swarmrt.core._consensus_ballots`): a ``DECIDE`` or ``PATH`` heard, the round followed
to its completion (with held rounds, until its master's release), the ``STATUS`` that tells a
robot the outcome of a round it missed or resynchronises a restarted one, the ``RESYNC`` a
robot answers, and traffic of a round already over or of one not yet reached.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import TYPE_CHECKING, Self

from swarmrt.core._consensus_ballots import _Ballots
from swarmrt.core._consensus_values import (
    Decision,
    Durable,
    Effect,
    Kind,
    Msg,
    Persist,
    Phase,
    Role,
    Send,
    SetTimer,
    Timer,
    majority,
)

if TYPE_CHECKING:  # mypy checks each call's fields and types as dataclasses.replace's
    from dataclasses import replace
else:  # the same result, at a tenth of the cost (see swarmrt.core._evolve)
    from swarmrt.core._evolve import replace

__all__: list[str] = []


class _Rounds(_Ballots):
    """The rounds layer of :class:`swarmrt.core.consensus.Core`: completions, ``STATUS``, ``RESYNC``, stale traffic."""

    if TYPE_CHECKING:  # defined by Core, which makes new cores

        def receive(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]: ...

        def _complete(self, master: int, path: Hashable, durable: Durable) -> Self: ...

    def _on_decide(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        if self.master >= 0 or self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        return self._decided(msg.master, announce=False)

    def _on_path(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        if msg.src != msg.master or self.phase in (Phase.MASTER, Phase.HOLDING, Phase.FOLLOWING):
            return self, ()
        if self.hold:  # the round goes on until its master releases it
            core = self._standing_down(phase=Phase.FOLLOWING, master=msg.master, waiting_on=msg.master)
            return core, (
                SetTimer(Timer.RETRY, on=False),
                SetTimer(Timer.WAIT),
                Decision(Role.FOLLOWER, self.round, msg.master, msg.path),
            )
        return self._follow(msg.master, msg.path)

    def _followed(self) -> Durable:
        """The durable record once this robot completed its round as a follower: the next round's, fresh.

        Without it a restarted follower would resume in the round it had completed and, hearing first
        from a peer that missed that round, could resynchronise to it: its view of the queue would go
        back.  (The acceptor record of a completed round is no longer needed: a robot still in that
        round gets the outcome as a STATUS.)
        """
        return Durable(round=self.round + 1, led=self.durable.led, path=self.durable.path)

    def _follow(self, master: int, path: Hashable) -> tuple[Self, tuple[Effect, ...]]:
        """The round is complete here as a follower's (with held rounds: released by its master)."""
        durable = self._followed()
        done = self._complete(master, path, durable)
        role = Role.RELEASED if self.hold else Role.FOLLOWER
        return done, (
            Persist(durable),
            SetTimer(Timer.RETRY, on=False),
            SetTimer(Timer.WAIT, on=False),
            Decision(role, self.round, master, path),
        )

    def _status(self, to: int) -> Msg:
        last = self.last
        return Msg(
            Kind.STATUS,
            self.me,
            to,
            self.round,
            master=self.master,
            path=last[2] if last else None,
            last_round=last[0] if last else -1,
            last_master=last[1] if last else -1,
        )

    def _on_status(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        if self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        core: Self = self
        effects: list[Effect] = []
        resyncing = core.phase is Phase.RESYNCING
        if msg.last_round >= core.round and msg.last_master >= 0:
            # the swarm completed our round, or a later one, without us: that outcome is ours
            if core.phase in (Phase.WAITING, Phase.PREPARING, Phase.PROPOSING, Phase.FOLLOWING):
                core, more = replace(core, round=msg.last_round)._follow(msg.last_master, msg.path)
                effects.extend(more)
            else:
                core = replace(core, round=msg.last_round)
                durable = core._followed()
                core = core._complete(msg.last_master, msg.path, durable)
                effects.append(Persist(durable))
        if msg.round > core.round:
            core = core._moved_on(msg.round)
        if resyncing:
            heard = self.heard | {msg.src}
            core = replace(core, phase=Phase.RESYNCING, heard=heard)
            if msg.round == core.round and msg.master == core.me and core.durable.led < core.round:
                return core._resume_master(effects)
            if len(heard) + 1 >= majority(core.k):
                # A robot that joined this round while resynchronising (an ACCEPT or SYNC it answered)
                # waits on that round's path again: its FSM already follows the round.
                joined = core.waiting_on >= 0
                core = replace(core, phase=Phase.WAITING if joined else Phase.IDLE, heard=frozenset())
                effects.append(SetTimer(Timer.RESYNC, on=False))
                if msg.round == core.round and msg.master >= 0:
                    core, more = core._decided(msg.master, announce=False)
                    effects.extend(more)
                elif core.candidate:
                    core, more = core._prepare(0)
                    effects.extend(more)
                elif joined:
                    effects.append(SetTimer(Timer.WAIT))
        elif msg.round == core.round and msg.master >= 0 and core.master < 0:
            core, more = core._decided(msg.master, announce=False)
            effects.extend(more)
        return core, tuple(effects)

    def _resume_master(self, effects: list[Effect]) -> tuple[Self, tuple[Effect, ...]]:
        """Restarted as the decided master of the swarm's round: find the path again."""
        core = replace(self, phase=Phase.IDLE, heard=frozenset())
        core, more = core._decided(self.me, announce=False)
        return core, (*effects, SetTimer(Timer.RESYNC, on=False), *more)

    def _moved_on(self, round_: int) -> Self:
        """Jump to a later round: everything of the old one is over for us."""
        return replace(
            self,
            round=round_,
            phase=Phase.IDLE if self.phase is not Phase.RESYNCING else self.phase,
            candidate=False,
            ballot=None,
            votes=frozenset(),
            best=None,
            proposal=-1,
            master=-1,
            waiting_on=-1,
        )

    def _answer_resync(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        """A restarted robot always gets our status; a lookup only when we know more than it does.

        A lookup names the master when its sender knows it: a robot of that round that does not
        learns it here (it may be the master itself, whose ACCEPT and DECIDE were lost).
        """
        core: Self = self
        effects: tuple[Effect, ...] = ()
        learn = msg.round == self.round and msg.master >= 0 and self.master < 0 and not msg.restarted
        if learn and self.phase not in (Phase.RESYNCING, Phase.MASTER, Phase.HOLDING):
            core, effects = self._decided(msg.master, announce=False)
        if core.phase is Phase.HOLDING and msg.round == core.round:
            # a robot of our held round asks: it may have missed the path, which only we may give
            path = Msg(Kind.PATH, core.me, msg.src, core.round, master=core.me, path=core.durable.path)
            effects = (*effects, Send(path))
        if msg.restarted or core.round > msg.round or (core.round == msg.round and core.master >= 0):
            return core, (*effects, Send(core._status(msg.src)))
        return core, effects

    def _stale(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        """A message from a round this robot has completed: tell the sender where we are."""
        if msg.kind in (Kind.SYNC, Kind.ACCEPT):
            return self, (Send(self._status(msg.src)),)
        return self, ()

    def _behind(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        """Traffic of a later round: our round completed without us.  Catch up, then handle it."""
        if self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        first: tuple[Effect, ...] = ()
        if self.phase is Phase.FOLLOWING:  # a later round: ours was released
            first = (Decision(Role.RELEASED, self.round, self.master),)
        core, more = self._moved_on(msg.round).receive(msg)
        return core, (SetTimer(Timer.RETRY, on=False), *first, *more)
