"""Consensus on a circular priority queue: who finds the path in each round.

A pure, deterministic state machine (sans-IO): every input returns the next
immutable :class:`Core` and a tuple of effects.  No sockets, clocks or
randomness live here; the checker, the simulator and the robot processes all
run this same code.

The queue
---------
The k robot ids form a ring.  Round r's queue starts at robot ``r mod k``, so
the head rotates after every completed round and master duty rotates with it.
A robot's *priority* in round r is ``k - 1 - ((id - r) mod k)``: the head has the
highest.  Knowing the round number is knowing the queue; re-synchronising the
queue means learning the round.

Message kinds (every message carries its round)
-----------------------------------------------
``SYNC``      candidate -> all: phase 1 of ballot b (the paper's ``c!s``)
``ACK``       -> candidate: promise for b, with the (ballot, master) accepted so far
              in this round, if any (the paper's ``c!ack``)
``NACK``      -> candidate: refused, a higher ballot was promised (carries it)
``ACCEPT``    candidate -> all: phase 2 of ballot b, proposing master m
``ACCEPTED``  -> candidate: accepted (b, m)
``DECIDE``    -> all: the round's master is m (sent when the learner is not m)
``PATH``      master -> all: the round's path (the paper's ``c!p``); also decides
``RESYNC``    -> all: where is the swarm?  (restart, or a lost path; a waiting robot's
              lookup names the master it knows)
``STATUS``    -> asker: my round and its master if decided, and the last completed
              round's master and path

Ballots are pairs ``(attempt, priority)``, ordered lexicographically, so within
an attempt the robot nearer the head of the queue wins; ballots are unique
because priorities are.

State diagram of one robot in one round (``phase``)::

              trigger                majority ACK            majority ACCEPTED
    IDLE ─────────────────▶ PREPARING ────────────▶ PROPOSING ─────────────────▶ decided
      │  SYNC/ACCEPT seen        │ NACK / DECIDE / PATH  │                       (MASTER if m = me,
      ▼                          ▼                       ▼                        else DECIDE to all)
    WAITING ◀─────────────────────────────────────────────
      │  PATH from the master (or STATUS carrying it)      MASTER ── path_ready ──▶ PATH to all
      ▼                                                     │
    round + 1, IDLE ◀───────────────────────────────────────┘

    restart ──▶ RESYNCING ── STATUS from a majority ──▶ IDLE / WAITING in the swarm's round
                                                        (PREPARING if it stands again, see below)

Why it is safe
--------------
Per round this is single-decree Paxos whose value is the master's id.  A robot
promises only ballots higher than any it promised, and accepts only ballots at
least as high; a candidate that gathers a majority of promises proposes the
master accepted under the highest ballot among them, and itself only when
there is none.  Two majorities intersect, so once a majority accepted
(b, m), every higher ballot proposes m: at most one master per round, even under
partition, loss, duplication and reordering.  The acceptor record (round,
promised, accepted, and the last round this robot led with that round's path) is
*durable*: the effect ``Persist`` precedes every send that depends on it, and a
restart keeps it.  A master that sent its path restarts after that round and
never leads it twice, so a round has one path even if its master crashes.  Once
a round is over here (followed, or led to its path), the record is the next
round's, fresh: a robot still in the old round gets its outcome as a ``STATUS``,
so that round's promises are no longer needed.  A
robot that forgot its promises could promise twice and elect two masters; the
``amnesia`` variant (:mod:`swarmrt.core.variants`) does exactly that and the checker finds it.
Followers take the path only from the master's ``PATH`` (or from a peer's
``STATUS`` relaying it), so every follower follows its round's master.

Held rounds (``hold``: a critical section)
------------------------------------------
When what the master wins is held for a while (a dock it charges at: the states
after the decision are still ones the invariant counts), a round that ended with
the ``PATH`` would let a robot that never heard of it, or restarted and forgot
it, start the next round and win it while the first master still holds.  With
``hold`` the round lasts until its master releases it::

    MASTER ── path_ready: PATH to all ──▶ HOLDING ── release: STATUS to all ──▶ round + 1, IDLE
    WAITING ── PATH from the master ──▶ FOLLOWING ── the release (or any STATUS of a later round) ──▶ round + 1

The master's record says it holds (it led the round it is in: ``led == round``);
the release is a ``STATUS`` to all (the round complete, its master and path), and
every robot that misses it learns it by asking, as for any completed round.  A
follower's record keeps the round's promises until the release.  No robot leaves
a round before its master released it (a completion starts at the master, a
``STATUS`` relays one, and traffic of a later round comes from a robot that
completed it), so within a round Paxos elects one master and across rounds the
next is elected only once the holder let go: at most one holder at any time.  A
robot that restarts starts again in its FSM's initial state with its record: a
holder is then out of what it held and releases the round at once (record first,
then the ``STATUS``); any other robot resynchronises from a majority, and learns
that the round is held (its master, from a majority's ``STATUS``; the path, from
the holder, who answers a ``RESYNC`` of its round with its ``PATH``) before a
trigger of its can decide anything: a claim in a held round can only elect the
holder again (the promises of that round are durable), and the claimant follows.

Why it is live
--------------
Messages are retransmitted on timer expiry until answered (a retransmitted
``SYNC`` is acknowledged again).  A candidate refused by a higher ballot defers
to that ballot's owner; it starts a higher ballot only when the robot it waits
on is seen down (at once if it is down already: a late message from a crashed
robot brings no ``peer_down``), so ballots grow only with failures.  A restarted
robot whose promise is its own ballot stands again, since others may be
deferring to that ballot.  When the robots that can talk form a majority and the
network is fair, the highest live ballot gathers its majorities and the round is
decided; the master sends its path and every waiting robot gets it, from the
master or by ``RESYNC``/``STATUS``; the waiting robots' lookups name the master,
so a master whose ``ACCEPT`` and ``DECIDE`` were lost learns that it is one, and a
master that restarts after sending its path relays it from its durable record.
A round whose decided master is down completes when that master returns: the
swarm will not pick a second path finder for a round while the first might
still be computing behind a partition.  A robot that heard nothing of a round
(every message of it lost) stays idle in the round before; it catches up with
the first message of a later round, or with a ``STATUS`` as soon as it asks.
Liveness also needs the failure detector to stop suspecting robots that can
talk: two candidates that each see the other down while their messages, or
news of their ballots through a third robot, still arrive start higher ballots
at once, and can outbid each other for ever (safe, not live).  In the runtime a
robot is seen down when its Zenoh liveliness token goes, with its session; in
the checker a partition is seen by every robot at once and cuts every message
across it until the heal, and a crash or a restart is seen by every robot at
once (the perfect detector) or, with pools and ``--detector late``, by each robot
when it likes.

Where the code is
-----------------
This module names the protocol's API.  The values (kinds, phases, messages, the
durable record, the effects) are in :mod:`swarmrt.core._consensus_values`;
:class:`Core` is here, with its inputs and queries, and inherits the protocol's
steps from its two layers: the ballots of a round up to its decision
(:mod:`swarmrt.core._consensus_ballots`), and the round's completion, ``STATUS`` and
``RESYNC`` (:mod:`swarmrt.core._consensus_rounds`).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from swarmrt.core._consensus_ballots import _RULES
from swarmrt.core._consensus_rounds import _Rounds
from swarmrt.core._consensus_values import (
    DURABLE_FIELDS,
    MSG_FIELDS,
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
    queue,
)
from swarmrt.core.renaming import Renaming

if TYPE_CHECKING:  # mypy checks each call's fields and types as dataclasses.replace's
    from dataclasses import replace
else:  # the same result, at a tenth of the cost (see swarmrt.core._evolve)
    from swarmrt.core._evolve import replace

__all__ = [
    "CORE_FIELDS",
    "DURABLE_FIELDS",
    "MSG_FIELDS",
    "Ballot",
    "Core",
    "Decision",
    "Durable",
    "Effect",
    "Kind",
    "Msg",
    "Persist",
    "Phase",
    "Role",
    "Send",
    "SetTimer",
    "Timer",
    "Variant",
    "majority",
    "priority",
    "queue",
]

# best: (ballot, master); last: (record round, master, path): each part renamed by its role.
CORE_FIELDS = {
    "me": "robot",
    "k": "kept",
    "durable": "nested",
    "round": "round",
    "phase": "kept",
    "candidate": "kept",
    "ballot": "kept",
    "votes": "robots",
    "best": "composite",
    "proposal": "robot",
    "master": "robot",
    "waiting_on": "robot",
    "down": "robots",
    "last": "composite",
    "heard": "robots",
    "variant": "kept",
    "hold": "kept",  # held rounds: the same for every robot of a design
}


@dataclass(frozen=True)
class Core(_Rounds):
    """One robot's consensus state.  Immutable and hashable, so the checker can store it.

    A field that means nothing in the current phase is at its default there:
    ``ballot`` and ``votes`` outside PREPARING and PROPOSING, ``best`` outside
    PREPARING, ``proposal`` outside PROPOSING, ``candidate`` and ``waiting_on`` in
    MASTER.  So two robots in the same situation have equal cores (the checker
    stores one state for them), and a stale value can never be read by mistake.

    The inputs and queries are defined here; the protocol's steps, in the layers it
    inherits (the module docstring, "Where the code is").
    """

    me: int  # this robot's id
    k: int  # robots in the swarm
    durable: Durable = Durable()  # what this robot keeps across a crash  # noqa: RUF009 (frozen: one shared default)
    round: int = 0  # rounds below this one are complete for this robot
    phase: Phase = Phase.IDLE
    candidate: bool = False  # this robot wants to find the path of ``round``
    ballot: Ballot | None = None  # this robot's ballot as candidate
    votes: frozenset[int] = frozenset()  # ACK (PREPARING) or ACCEPTED (PROPOSING) senders, me included
    best: tuple[Ballot, int] | None = None  # highest accepted value among the ACKs
    proposal: int = -1  # the master proposed in phase 2
    master: int = -1  # the decided master of ``round``, when known
    waiting_on: int = -1  # the robot whose ballot this one waits on
    down: frozenset[int] = frozenset()  # the robots seen down (peer_down, not yet peer_up)
    last: tuple[int, int, Hashable] | None = None  # (round, master, path) of the last completed round
    heard: frozenset[int] = frozenset()  # RESYNCING: who answered
    variant: Variant = field(default=Variant.CORRECT, compare=False)  # the protocol run (broken ones: variants)
    hold: bool = field(default=False, compare=False)  # held rounds: a round lasts until its master releases it

    def renamed(self, rn: Renaming) -> Core:
        """This core in a state renamed by ``rn`` (fields: :data:`CORE_FIELDS`)."""
        best = self.best
        last = self.last
        return replace(
            self,
            me=rn.robot(self.me),
            durable=self.durable.renamed(rn),
            round=rn.round(self.round),
            votes=rn.robots(self.votes),
            best=None if best is None else (best[0], rn.robot(best[1])),
            proposal=rn.robot(self.proposal),
            master=rn.robot(self.master),
            waiting_on=rn.robot(self.waiting_on),
            down=rn.robots(self.down),
            last=None if last is None else (rn.record(last[0]), rn.robot(last[1]), rn.path(last[2])),
            heard=rn.robots(self.heard),
        )

    # ------------------------------------------------------------------ inputs

    @staticmethod
    def restart(
        me: int, k: int, durable: Durable, variant: Variant = Variant.CORRECT, hold: bool = False
    ) -> tuple[Core, tuple[Effect, ...]]:
        """The robot came back: keep the durable record, ask the swarm where it is.

        With held rounds a master that still held its round (its record says it led the
        round it is in) restarts in its FSM's initial state, out of what it held: it
        releases the round first, in its record and to every robot.
        """
        kept = _RULES[variant].kept(durable)
        effects: tuple[Effect, ...] = ()
        if hold and kept.led >= 0 and kept.led == kept.round:
            kept = Durable(round=kept.led + 1, led=kept.led, path=kept.path)
            release = Msg(Kind.STATUS, me, -1, kept.round, last_round=kept.led, last_master=me, path=kept.path)
            effects = (Persist(kept), Send(release))
        # A master that sent round ``led``'s path has completed that round: resume after it, with its
        # path at hand for whoever still waits on it (the PATH it sent may never have arrived).
        start = max(kept.round, kept.led + 1)
        last = (kept.led, me, kept.path) if kept.led >= 0 and kept.led == start - 1 else None
        core = Core(me=me, k=k, durable=kept, round=start, phase=Phase.RESYNCING, last=last, variant=variant, hold=hold)
        if kept.round == start and kept.promised is not None and _owner(kept.promised, start, k) == me:
            # We were a candidate and our ballot is the highest we know: others may defer to it and
            # wait on us, so stand again once resynchronised (unless the round turns out to be over).
            core = replace(core, candidate=True)
        return core, (*effects, Send(Msg(Kind.RESYNC, me, -1, core.round, restarted=True)), SetTimer(Timer.RESYNC))

    def trigger(self) -> tuple[Core, tuple[Effect, ...]]:
        """This robot wants to find the path of the current round."""
        if self.candidate or self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        if self.phase is Phase.RESYNCING:
            return replace(self, candidate=True), ()
        if self.master >= 0:  # the round is decided already: follow it
            return replace(self, candidate=True), (Decision(Role.LOST, self.round, self.master),)
        return replace(self, candidate=True)._prepare(0)

    def receive(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        """A message arrived (one not for this robot, or from itself, changes nothing)."""
        if msg.src == self.me or not (0 <= msg.src < self.k) or msg.dst not in (-1, self.me):
            return self, ()
        if self.phase is Phase.RESYNCING and msg.kind is not Kind.STATUS:
            return self._while_resyncing(msg)
        if msg.kind is Kind.RESYNC:
            return self._answer_resync(msg)
        if msg.kind is Kind.STATUS:
            return self._on_status(msg)
        if msg.round < self.round:
            return self._stale(msg)
        if msg.round > self.round:
            return self._behind(msg)
        handler = _HANDLERS[msg.kind]
        return handler(self, msg)

    def timeout(self, timer: Timer) -> tuple[Core, tuple[Effect, ...]]:
        """``timer`` expired: retransmit what is still unanswered (a timer of another phase does nothing)."""
        if timer is Timer.RETRY and self.phase in (Phase.PREPARING, Phase.PROPOSING):
            kind = Kind.SYNC if self.phase is Phase.PREPARING else Kind.ACCEPT
            assert self.ballot is not None
            sends = tuple(
                Send(Msg(kind, self.me, j, self.round, self.ballot, self.proposal))
                for j in range(self.k)
                if j != self.me and j not in self.votes
            )
            return self, (*sends, SetTimer(Timer.RETRY))
        if timer is Timer.WAIT and self.phase in (Phase.WAITING, Phase.FOLLOWING):
            lookup = Msg(Kind.RESYNC, self.me, -1, self.round, master=self.master)  # tell what we know, too
            return self, (Send(lookup), SetTimer(Timer.WAIT))
        if timer is Timer.RESYNC and self.phase is Phase.RESYNCING:
            return self, (Send(Msg(Kind.RESYNC, self.me, -1, self.round, restarted=True)), SetTimer(Timer.RESYNC))
        return self, ()

    def peer_down(self, peer: int) -> tuple[Core, tuple[Effect, ...]]:
        """``peer`` is seen down: take over if this robot waited on its ballot and nothing is decided."""
        core = replace(self, down=self.down | {peer})
        if peer != self.waiting_on or self.master >= 0:
            return core, ()
        return core._take_over(NO_BALLOT)

    def peer_up(self, peer: int) -> tuple[Core, tuple[Effect, ...]]:
        """``peer`` is seen up again."""
        return replace(self, down=self.down - {peer}), ()

    def path_ready(self, path: Hashable) -> tuple[Core, tuple[Effect, ...]]:
        """The master computed its path: send it, and the round is complete here.

        With held rounds the round goes on: the master holds it (its record says it led
        it, in the round it is in) until :meth:`release`.
        """
        if self.phase is not Phase.MASTER:
            return self, ()
        if self.hold:
            durable = replace(self._durable_round(), led=self.round, path=path)
            holding = replace(self, durable=durable, phase=Phase.HOLDING)
            return holding, (Persist(durable), Send(Msg(Kind.PATH, self.me, -1, self.round, master=self.me, path=path)))
        # the next round's record, fresh, as a follower's (:meth:`_followed`): this round is over
        durable = Durable(round=self.round + 1, led=self.round, path=path)
        done = self._complete(self.me, path, durable)
        return done, (Persist(durable), Send(Msg(Kind.PATH, self.me, -1, self.round, master=self.me, path=path)))

    def release(self) -> tuple[Core, tuple[Effect, ...]]:
        """Held rounds: the master leaves what it held; the round is complete here, and it tells every robot.

        The release is a ``STATUS`` to all: the round, complete, its master and path.  A
        robot that misses it learns it by asking (``RESYNC``), as for any completed round.
        """
        if self.phase is not Phase.HOLDING:
            return self, ()
        path = self.durable.path
        durable = Durable(round=self.round + 1, led=self.round, path=path)
        done = self._complete(self.me, path, durable)
        release = Msg(Kind.STATUS, self.me, -1, done.round, last_round=self.round, last_master=self.me, path=path)
        return done, (Persist(durable), Send(release))

    # ------------------------------------------------------------------ queries

    def ignores(self, msg: Msg) -> bool:
        """True when delivering ``msg``, now or at any later time, changes nothing here.

        Rounds, ballots and promises only grow while a robot is up (a crash loses the
        messages on their way to it), so a message that is stale by them stays stale.
        The checker drops such messages at once: delivering one later or losing it are
        the same, so the states merged are equivalent.
        """
        if msg.src == self.me or msg.dst not in (-1, self.me) or msg.kind in (Kind.RESYNC, Kind.SYNC, Kind.ACCEPT):
            return False
        if msg.kind is Kind.STATUS:
            return (
                self.phase is not Phase.RESYNCING
                and msg.last_round < self.round
                and (msg.round < self.round or (msg.round == self.round and (msg.master < 0 or self.master >= 0)))
            )
        if msg.round > self.round:
            return False
        if msg.round < self.round:
            return True
        if self.phase is Phase.RESYNCING:
            return False
        if msg.kind is Kind.DECIDE:
            return self.master >= 0 or self.phase in (Phase.MASTER, Phase.HOLDING)
        if msg.kind is Kind.PATH:
            return msg.src != msg.master or self.phase in (Phase.MASTER, Phase.HOLDING, Phase.FOLLOWING)
        # ACK, ACCEPTED, NACK answer one of our ballots
        if self.phase in (Phase.MASTER, Phase.HOLDING):
            return True  # the round is ours: no ballot of it matters again
        if self.phase is Phase.WAITING:
            # Every ballot we had in this round is at most our promise (it was promised when
            # prepared), and every one we may take is above it -- or equal, if we may still
            # stand again: prepare(0) may reuse our own promised ballot.
            promised = self.durable.promised if self.durable.round == self.round else None
            if promised is None or msg.ballot > promised:
                return False
            return msg.ballot < promised or self.candidate
        if self.ballot is None or msg.ballot > self.ballot:
            return False
        if msg.ballot < self.ballot:
            return True
        # (an ACCEPTED of our ballot may come before its ACCEPT: sent to our last life, which
        # proposed the same ballot; it counts once we propose again)
        wanted = {Kind.ACK: (Phase.PREPARING,), Kind.ACCEPTED: (Phase.PREPARING, Phase.PROPOSING)}
        return self.phase not in wanted.get(msg.kind, (Phase.PREPARING, Phase.PROPOSING))

    @property
    def in_round(self) -> bool:
        """A round is running here and this robot has not finished it."""
        return self.phase in (
            Phase.WAITING,
            Phase.PREPARING,
            Phase.PROPOSING,
            Phase.MASTER,
            Phase.HOLDING,
            Phase.FOLLOWING,
        )

    def queue(self) -> tuple[int, ...]:
        """The priority queue of this robot's current round: head first."""
        return queue(self.round, self.k)

    # ------------------------------------------------------------------ what makes new cores, and dispatch

    def _complete(self, master: int, path: Hashable, durable: Durable) -> Core:
        return Core(
            me=self.me,
            k=self.k,
            durable=durable,
            round=self.round + 1,
            down=self.down,
            last=(self.round, master, path),
            variant=self.variant,
            hold=self.hold,
        )

    def _while_resyncing(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        """A restarted robot still answers as an acceptor (its record is durable) and serves RESYNC."""
        if msg.kind is Kind.RESYNC:
            return self._answer_resync(msg)
        if msg.round > self.round:
            return self._moved_on(msg.round), ()
        if msg.round < self.round or msg.kind not in (Kind.SYNC, Kind.ACCEPT, Kind.DECIDE, Kind.PATH):
            return self, ()
        core, effects = _HANDLERS[msg.kind](replace(self, phase=Phase.IDLE), msg)
        if core.round == self.round and core.phase in (Phase.IDLE, Phase.WAITING):
            core = replace(core, phase=Phase.RESYNCING, heard=self.heard)
            effects = tuple(e for e in effects if not (isinstance(e, SetTimer) and e.timer is Timer.WAIT))
        return core, effects


_HANDLERS = {
    Kind.SYNC: Core._on_sync,
    Kind.ACK: Core._on_ack,
    Kind.NACK: Core._on_nack,
    Kind.ACCEPT: Core._on_accept,
    Kind.ACCEPTED: Core._on_accepted,
    Kind.DECIDE: Core._on_decide,
    Kind.PATH: Core._on_path,
}
