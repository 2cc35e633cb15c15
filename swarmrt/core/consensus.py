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
"""

from __future__ import annotations

import enum
from collections.abc import Hashable
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

from swarmrt.core.renaming import Renaming
from swarmrt.core.variants import RULES, Rules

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


class Kind(enum.IntEnum):
    """What a message is: the consensus kinds (SYNC .. STATUS) and the swarm's other kinds.

    One enum for the whole swarm, so that a consensus message and the envelope that carries it
    have the same kind; the values are the wire's (:mod:`swarmrt.wire`), so they never change.
    The consensus core sends and handles SYNC .. STATUS only.
    """

    SYNC = 1
    ACK = 2
    NACK = 3
    ACCEPT = 4
    ACCEPTED = 5
    DECIDE = 6
    PATH = 7
    RESYNC = 8
    STATUS = 9
    PLAIN = 20  # a message on a spec channel that no consensus block owns
    TRANSITION = 30  # a robot FSM transition, for the supervisor
    CLOCK = 31  # a robot's watermark on its state key: no transition stamped before its HLC is still to come
    STATS = 35  # a robot's heartbeat: its counters, links and the faults in force
    VERDICT = 40  # from the supervisor
    FAULT = 50  # from an operator's fault-injection tool


class Phase(enum.IntEnum):
    """Where one robot is in its current round (the state diagram above)."""

    IDLE = 0  # not in a round yet (no traffic of the current round seen)
    WAITING = 1  # in the round as a follower: waiting for the master's path
    PREPARING = 2  # candidate, phase 1
    PROPOSING = 3  # candidate, phase 2
    MASTER = 4  # decided master: computing the path
    RESYNCING = 5  # restarted: asking the swarm where it is
    HOLDING = 6  # held rounds: the master sent its path and still holds the round, until it releases it
    FOLLOWING = 7  # held rounds: a follower has the master's path and waits for the release


class Role(enum.IntEnum):
    """What a :class:`Decision` tells the robot's FSM about its part in a round."""

    MASTER = 1  # this robot finds the path of the round
    FOLLOWER = 2  # this robot follows ``master``'s path (``path`` set)
    LOST = 3  # this candidate will not be master: wait for the path
    JOINED = 4  # a round is running: a robot that is free should wait for its path
    RELEASED = 5  # held rounds: the master released the round (it is complete here)


class Timer(enum.IntEnum):
    """The timers a core sets and cancels (:class:`SetTimer`); their expiry is :meth:`Core.timeout`."""

    RETRY = 1  # a candidate retransmits SYNC / ACCEPT to who has not answered
    WAIT = 2  # a follower asks for the path it has not received
    RESYNC = 3  # a restarted robot asks again where the swarm is


class Variant(enum.Enum):
    """The protocol a core runs: the correct one, or a deliberately broken one, to show that the checker catches it.

    Where each broken one deviates is in :mod:`swarmrt.core.variants`.
    """

    CORRECT = "correct"
    ACK_TWICE = "ack-twice"  # ack every SYNC as if it were the first of the round: two masters get acks
    AMNESIA = "amnesia"  # forget promises and accepts on restart
    IGNORE_ACCEPTED = "ignore-accepted"  # always propose yourself, ignoring accepted values
    MINORITY = "minority"  # decide on half the swarm instead of a majority


Ballot = tuple[int, int]  # (attempt, priority)
NO_BALLOT: Ballot = (-1, -1)


class Msg(NamedTuple):
    """One consensus message, as it travels between robots; the fields a kind does not use are at their defaults."""

    kind: Kind  # what the message is
    src: int  # the sender
    dst: int  # -1: every other robot
    round: int  # the round it belongs to (every message carries its round)
    ballot: Ballot = (0, 0)  # SYNC/ACK/NACK/ACCEPT/ACCEPTED/DECIDE: the ballot it is about
    master: int = -1  # ACK: accepted master; ACCEPT/ACCEPTED/DECIDE/PATH: the master; STATUS: decided master
    path: Hashable = None  # PATH: the path; STATUS: the last completed round's path
    extra_ballot: Ballot = (-1, -1)  # ACK: the ballot of the accepted value (or none); NACK: the promise
    last_round: int = -1  # STATUS: the sender's last completed round
    last_master: int = -1  # STATUS: that round's master
    restarted: bool = False  # RESYNC: from a robot that restarted (always answered), not a lookup

    def renamed(self, rn: Renaming) -> Msg:
        """This message in a state renamed by ``rn`` (:mod:`swarmrt.core.renaming`; fields: :data:`MSG_FIELDS`)."""
        return self._replace(
            src=rn.robot(self.src),
            dst=rn.robot(self.dst),
            round=rn.round(self.round),
            master=rn.robot(self.master),
            path=rn.path(self.path),
            last_round=rn.record(self.last_round),
            last_master=rn.robot(self.last_master),
        )


# What each field of Msg holds under renaming (roles: swarmrt.core.renaming.ROLES).  Ballots are kept: their
# priority is relative to the round, which the renaming shifts together with the ids.
MSG_FIELDS = {
    "kind": "kept",
    "src": "robot",
    "dst": "robot",
    "round": "round",
    "ballot": "kept",
    "master": "robot",
    "path": "path",
    "extra_ballot": "kept",
    "last_round": "record",
    "last_master": "robot",
    "restarted": "kept",
}


@dataclass(frozen=True)
class Durable:
    """What a robot keeps across a crash (written before the sends that rely on it)."""

    round: int = 0  # the round the acceptor record below is of
    promised: Ballot | None = None  # the highest ballot promised in that round
    accepted: tuple[Ballot, int] | None = None  # (ballot, master) accepted last in that round
    led: int = -1  # the last round whose path this robot sent as master
    path: Hashable = None  # that round's path: a restarted master still has it to relay

    def renamed(self, rn: Renaming) -> Durable:
        """This record in a state renamed by ``rn`` (fields: :data:`DURABLE_FIELDS`)."""
        acc = self.accepted
        return Durable(
            round=rn.record(self.round),
            promised=self.promised,
            accepted=None if acc is None else (acc[0], rn.robot(acc[1])),
            led=rn.record(self.led),
            path=rn.path(self.path),
        )


# accepted: (ballot, master), the master renamed.
DURABLE_FIELDS = {"round": "record", "promised": "kept", "accepted": "composite", "led": "record", "path": "path"}


@dataclass(frozen=True)
class Send:
    """Effect: send ``msg`` (to ``msg.dst``, or to every other robot)."""

    msg: Msg


@dataclass(frozen=True)
class Persist:
    """Effect: write ``durable`` to stable storage, before any send that follows it."""

    durable: Durable


@dataclass(frozen=True)
class SetTimer:
    """Effect: (re)start ``timer``, or cancel it."""

    timer: Timer
    on: bool = True  # False: cancel


@dataclass(frozen=True)
class Decision:
    """Effect: tell the robot's FSM its ``role`` in ``round``, with the round's ``master`` and ``path`` when known."""

    role: Role
    round: int
    master: int = -1  # -1: not known yet
    path: Hashable = None  # FOLLOWER and RELEASED: the master's path


Effect = Send | Persist | SetTimer | Decision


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


def majority(k: int) -> int:
    """The smallest number of robots out of ``k`` that any two such sets share one of."""
    return k // 2 + 1


def priority(robot: int, round_: int, k: int) -> int:
    """The priority of ``robot`` in round ``round_`` of a ring of ``k``: ``k - 1`` at the head of the queue."""
    return k - 1 - ((robot - round_) % k)


def queue(round_: int, k: int) -> tuple[int, ...]:
    """The priority queue of a round: head first."""
    return tuple((round_ + i) % k for i in range(k))


@dataclass(frozen=True)
class Core:
    """One robot's consensus state.  Immutable and hashable, so the checker can store it.

    A field that means nothing in the current phase is at its default there:
    ``ballot`` and ``votes`` outside PREPARING and PROPOSING, ``best`` outside
    PREPARING, ``proposal`` outside PROPOSING, ``candidate`` and ``waiting_on`` in
    MASTER.  So two robots in the same situation have equal cores (the checker
    stores one state for them), and a stale value can never be read by mistake.
    """

    me: int  # this robot's id
    k: int  # robots in the swarm
    durable: Durable = Durable()  # what this robot keeps across a crash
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

    # ------------------------------------------------------------------ rules

    @property
    def _rules(self) -> Rules:
        """Where this core's variant deviates from the protocol (:mod:`swarmrt.core.variants`)."""
        return _RULES[self.variant]

    def _quorum(self) -> int:
        return self._rules.quorum(self.k, majority(self.k))

    def _prepare(self, attempt: int) -> tuple[Core, tuple[Effect, ...]]:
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

    def _on_sync(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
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

    def _standing_down(self, **fields: Any) -> Core:
        """Out of the running in this round (``fields`` say where to): the candidate's fields at their defaults."""
        return replace(self, ballot=None, votes=frozenset(), best=None, proposal=-1, **fields)

    def _take_over(self, seen: Ballot) -> tuple[Core, tuple[Effect, ...]]:
        """The robot whose ballot we wait on (``seen``, if known) is down and nothing is decided: take over."""
        record = self._durable_round().promised  # (a record of an earlier round promises nothing here)
        promised = record[0] if record else 0
        attempt = max(promised, self.ballot[0] if self.ballot else 0, seen[0])
        return replace(self, candidate=True)._prepare(attempt + 1)

    def _yield_to(self, owner: int, ballot: Ballot) -> tuple[Core, tuple[Effect, ...]]:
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

    def _on_ack(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        if self.phase is not Phase.PREPARING or msg.ballot != self.ballot:
            return self, ()
        best = self.best
        if msg.extra_ballot != NO_BALLOT and (best is None or msg.extra_ballot > best[0]):
            best = (msg.extra_ballot, msg.master)
        return replace(self, votes=self.votes | {msg.src}, best=best)._maybe_propose()

    def _maybe_propose(self) -> tuple[Core, tuple[Effect, ...]]:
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

    def _on_nack(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        if self.phase not in (Phase.PREPARING, Phase.PROPOSING) or msg.ballot != self.ballot:
            return self, ()
        owner = _owner(msg.extra_ballot, self.round, self.k)
        return self._yield_to(owner, msg.extra_ballot)

    def _on_accept(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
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

    def _on_accepted(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        if self.phase is not Phase.PROPOSING or msg.ballot != self.ballot:
            return self, ()
        return replace(self, votes=self.votes | {msg.src})._maybe_decide()

    def _maybe_decide(self) -> tuple[Core, tuple[Effect, ...]]:
        if self.phase is not Phase.PROPOSING or len(self.votes) < self._quorum():
            return self, ()
        return self._decided(self.proposal, announce=True)

    def _decided(self, master: int, *, announce: bool) -> tuple[Core, tuple[Effect, ...]]:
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

    def _on_decide(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        if self.master >= 0 or self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        return self._decided(msg.master, announce=False)

    def _on_path(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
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

    def _follow(self, master: int, path: Hashable) -> tuple[Core, tuple[Effect, ...]]:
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

    def _on_status(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        if self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        core: Core = self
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

    def _resume_master(self, effects: list[Effect]) -> tuple[Core, tuple[Effect, ...]]:
        """Restarted as the decided master of the swarm's round: find the path again."""
        core = replace(self, phase=Phase.IDLE, heard=frozenset())
        core, more = core._decided(self.me, announce=False)
        return core, (*effects, SetTimer(Timer.RESYNC, on=False), *more)

    def _moved_on(self, round_: int) -> Core:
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

    def _answer_resync(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        """A restarted robot always gets our status; a lookup only when we know more than it does.

        A lookup names the master when its sender knows it: a robot of that round that does not
        learns it here (it may be the master itself, whose ACCEPT and DECIDE were lost).
        """
        core: Core = self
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

    def _stale(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        """A message from a round this robot has completed: tell the sender where we are."""
        if msg.kind in (Kind.SYNC, Kind.ACCEPT):
            return self, (Send(self._status(msg.src)),)
        return self, ()

    def _behind(self, msg: Msg) -> tuple[Core, tuple[Effect, ...]]:
        """Traffic of a later round: our round completed without us.  Catch up, then handle it."""
        if self.phase in (Phase.MASTER, Phase.HOLDING):
            return self, ()
        first: tuple[Effect, ...] = ()
        if self.phase is Phase.FOLLOWING:  # a later round: ours was released
            first = (Decision(Role.RELEASED, self.round, self.master),)
        core, more = self._moved_on(msg.round).receive(msg)
        return core, (SetTimer(Timer.RETRY, on=False), *first, *more)


def _owner(ballot: Ballot, round_: int, k: int) -> int:
    """The robot whose priority in ``round_`` is ``ballot[1]``."""
    return (round_ + (k - 1 - ballot[1])) % k


# Each variant's rules (swarmrt.core.variants), by its Variant.
_RULES: dict[Variant, Rules] = {v: RULES[v.value] for v in Variant}

_HANDLERS = {
    Kind.SYNC: Core._on_sync,
    Kind.ACK: Core._on_ack,
    Kind.NACK: Core._on_nack,
    Kind.ACCEPT: Core._on_accept,
    Kind.ACCEPTED: Core._on_accepted,
    Kind.DECIDE: Core._on_decide,
    Kind.PATH: Core._on_path,
}
