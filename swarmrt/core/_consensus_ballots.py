"""The ballots of one round: the single-decree Paxos that elects the round's master.

The lowest layer of :class:`swarmrt.core.consensus.Core`, which inherits it: the acceptor
(``SYNC`` and ``ACCEPT`` answered from the durable record, promised before it is sent) and the
candidate (its ballot prepared, the ``ACK`` s and ``ACCEPTED`` s counted to a quorum, a higher
ballot deferred to or, its owner down, taken over) up to the decision.  Where a broken
variant deviates it asks its rules (:mod:`swarmrt.core.variants`).  Why this elects at most
one master per round is in :mod:`swarmrt.core.consensus`.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import Field
from typing import TYPE_CHECKING, Any, ClassVar, Self

from swarmrt.core._consensus_values import (
    NO_BALLOT,
    Ballot,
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
    Variant,
    _owner,
    majority,
    priority,
)
from swarmrt.core.variants import RULES, Rules

if TYPE_CHECKING:  # mypy checks each call's fields and types as dataclasses.replace's
    from dataclasses import replace
else:  # the same result, at a tenth of the cost (see swarmrt.core._evolve)
    from swarmrt.core._evolve import replace

__all__: list[str] = []


class _CoreFields:
    """The fields of :class:`swarmrt.core.consensus.Core` that its layers read, declared for the type checker.

    ``Core`` (a frozen dataclass) defines them, with their defaults and what each holds; a
    layer only reads them, and makes new cores with :func:`dataclasses.replace`.
    """

    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]
    me: int
    k: int
    durable: Durable
    round: int
    phase: Phase
    candidate: bool
    ballot: Ballot | None
    votes: frozenset[int]
    best: tuple[Ballot, int] | None
    proposal: int
    master: int
    waiting_on: int
    down: frozenset[int]
    last: tuple[int, int, Hashable] | None
    heard: frozenset[int]
    variant: Variant
    hold: bool


class _Ballots(_CoreFields):
    """The ballots layer of :class:`swarmrt.core.consensus.Core`: acceptor and candidate, up to the decision."""

    # ------------------------------------------------------------------ rules

    @property
    def _rules(self) -> Rules:
        """Where this core's variant deviates from the protocol (:mod:`swarmrt.core.variants`)."""
        return _RULES[self.variant]

    def _quorum(self) -> int:
        return self._rules.quorum(self.k, majority(self.k))

    def _prepare(self, attempt: int) -> tuple[Self, tuple[Effect, ...]]:
        ballot = (attempt, priority(self.me, self.round, self.k))
        durable = self._durable_round()
        if durable.promised is not None and durable.promised > ballot:
            ballot = (durable.promised[0] + 1, ballot[1])
        accepted = durable.accepted
        durable = replace(durable, promised=ballot)
        core = replace(
            self,
            durable=durable,
            phase=Phase.PREPARING,
            ballot=ballot,
            votes=frozenset({self.me}),
            best=accepted,
            proposal=-1,
            waiting_on=-1,
        )
        effects: list[Effect] = [
            Persist(durable),
            Send(Msg(Kind.SYNC, self.me, -1, self.round, ballot)),
            SetTimer(Timer.RETRY),
        ]
        core, more = core._maybe_propose()
        return core, (*effects, *more)

    def _durable_round(self) -> Durable:
        if self.durable.round == self.round:
            return self.durable
        return Durable(round=self.round, led=self.durable.led, path=self.durable.path)

    def _on_sync(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        durable = self._durable_round()
        # A ballot equal to our promise is a retransmission: our ACK may have been lost, so answer again.
        if durable.promised is not None and self._rules.refuses(durable.promised, msg.ballot):
            return self, (
                Send(Msg(Kind.NACK, self.me, msg.src, self.round, msg.ballot, extra_ballot=durable.promised)),
            )
        durable = replace(durable, promised=msg.ballot)
        acc = self._rules.reported(durable.accepted)
        ack = Msg(
            Kind.ACK,
            self.me,
            msg.src,
            self.round,
            msg.ballot,
            master=acc[1] if acc else -1,
            extra_ballot=acc[0] if acc else NO_BALLOT,
        )
        core = replace(self, durable=durable)
        effects: list[Effect] = [Persist(durable), Send(ack)]
        core, more = core._yield_to(msg.src, msg.ballot)
        return core, (*effects, *more)

    def _standing_down(self, **fields: Any) -> Self:
        """Out of the running in this round (``fields`` say where to): the candidate's fields at their defaults."""
        return replace(self, ballot=None, votes=frozenset(), best=None, proposal=-1, **fields)

    def _take_over(self, seen: Ballot) -> tuple[Self, tuple[Effect, ...]]:
        """The robot whose ballot we wait on (``seen``, if known) is down and nothing is decided: take over."""
        record = self._durable_round().promised  # (a record of an earlier round promises nothing here)
        promised = record[0] if record else 0
        attempt = max(promised, self.ballot[0] if self.ballot else 0, seen[0])
        return replace(self, candidate=True)._prepare(attempt + 1)

    def _yield_to(self, owner: int, ballot: Ballot) -> tuple[Self, tuple[Effect, ...]]:
        """A higher ballot than ours is out there: wait for its owner (take over if it is seen down already)."""
        if self.phase in (Phase.PREPARING, Phase.PROPOSING):
            if self.ballot is not None and ballot > self.ballot:
                if owner in self.down:
                    return self._take_over(ballot)
                core = self._standing_down(phase=Phase.WAITING, waiting_on=owner)
                return core, (SetTimer(Timer.RETRY, on=False), SetTimer(Timer.WAIT), Decision(Role.LOST, self.round))
            return self, ()
        effects: tuple[Effect, ...] = ()
        if self.phase is Phase.IDLE:
            core = replace(self, phase=Phase.WAITING, waiting_on=owner)
            effects = (SetTimer(Timer.WAIT), Decision(Role.JOINED, self.round))
        elif self.phase is Phase.WAITING and self.master < 0:
            core = replace(self, waiting_on=owner)
        else:
            return self, ()
        if owner in core.down:  # a late message from a robot that is gone: no peer_down will come
            core, more = core._take_over(ballot)
            effects = (*effects, *more)
        return core, effects

    def _on_ack(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        if self.phase is not Phase.PREPARING or msg.ballot != self.ballot:
            return self, ()
        best = self.best
        if msg.extra_ballot != NO_BALLOT and (best is None or msg.extra_ballot > best[0]):
            best = (msg.extra_ballot, msg.master)
        return replace(self, votes=self.votes | {msg.src}, best=best)._maybe_propose()

    def _maybe_propose(self) -> tuple[Self, tuple[Effect, ...]]:
        if self.phase is not Phase.PREPARING or len(self.votes) < self._quorum():
            return self, ()
        assert self.ballot is not None
        value = self._rules.proposal(self.best, self.me)
        durable = self._durable_round()
        if durable.promised is not None and durable.promised > self.ballot:
            return self, ()
        durable = replace(durable, promised=self.ballot, accepted=(self.ballot, value))
        core = replace(
            self, durable=durable, phase=Phase.PROPOSING, votes=frozenset({self.me}), best=None, proposal=value
        )
        effects: list[Effect] = [
            Persist(durable),
            Send(Msg(Kind.ACCEPT, self.me, -1, self.round, self.ballot, value)),
            SetTimer(Timer.RETRY),
        ]
        core, more = core._maybe_decide()
        return core, (*effects, *more)

    def _on_nack(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        if self.phase not in (Phase.PREPARING, Phase.PROPOSING) or msg.ballot != self.ballot:
            return self, ()
        owner = _owner(msg.extra_ballot, self.round, self.k)
        return self._yield_to(owner, msg.extra_ballot)

    def _on_accept(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        durable = self._durable_round()
        if durable.promised is not None and self._rules.refuses(durable.promised, msg.ballot):
            return self, (
                Send(Msg(Kind.NACK, self.me, msg.src, self.round, msg.ballot, extra_ballot=durable.promised)),
            )
        durable = replace(durable, promised=msg.ballot, accepted=(msg.ballot, msg.master))
        core = replace(self, durable=durable)
        effects: list[Effect] = [
            Persist(durable),
            Send(Msg(Kind.ACCEPTED, self.me, msg.src, self.round, msg.ballot, msg.master)),
        ]
        core, more = core._yield_to(msg.src, msg.ballot)
        return core, (*effects, *more)

    def _on_accepted(self, msg: Msg) -> tuple[Self, tuple[Effect, ...]]:
        if self.phase is not Phase.PROPOSING or msg.ballot != self.ballot:
            return self, ()
        return replace(self, votes=self.votes | {msg.src})._maybe_decide()

    def _maybe_decide(self) -> tuple[Self, tuple[Effect, ...]]:
        if self.phase is not Phase.PROPOSING or len(self.votes) < self._quorum():
            return self, ()
        return self._decided(self.proposal, announce=True)

    def _decided(self, master: int, *, announce: bool) -> tuple[Self, tuple[Effect, ...]]:
        """The round's master is known here."""
        off = SetTimer(Timer.RETRY, on=False)
        if master == self.me:
            if self.durable.led >= self.round:  # sent this round's path before a crash
                return self, ()
            ours = self._standing_down(phase=Phase.MASTER, master=master, candidate=False, waiting_on=-1)
            return ours, (
                off,
                SetTimer(Timer.WAIT, on=False),
                Decision(Role.MASTER, self.round, master),
            )
        effects: list[Effect] = [off]
        if announce:
            effects.append(Send(Msg(Kind.DECIDE, self.me, -1, self.round, self.ballot or (0, 0), master)))
        was = self.phase
        core = self._standing_down(phase=Phase.WAITING, master=master, waiting_on=master)
        effects.append(SetTimer(Timer.WAIT))
        if was in (Phase.PREPARING, Phase.PROPOSING):
            effects.append(Decision(Role.LOST, self.round, master))
        elif was is Phase.IDLE:
            effects.append(Decision(Role.JOINED, self.round, master))
        return core, tuple(effects)


# Each variant's rules (swarmrt.core.variants), by its Variant.
_RULES: dict[Variant, Rules] = {v: RULES[v.value] for v in Variant}
