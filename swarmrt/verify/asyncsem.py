"""Asynchronous, lossy semantics: k robots exchanging messages through bounded links.

Every robot is an :class:`~swarmrt.core.executor.Robot` driven by the real
:class:`~swarmrt.core.executor.Executor` and, when the spec has a consensus block, the
real :class:`~swarmrt.core.consensus.Core`: the checker executes the robots' code, it
does not run a model of it.  A global state holds the robots (or the durable
record of a crashed one), one buffer per ordered pair of robots, the partition
in force, the fault budgets used, and a ghost record of each round's master.

Nondeterministic choices, one step each:

* a robot fires an internal event, sends on a plain channel, or (as master)
  sends its path, or releases the round it holds (held rounds);
* a message is delivered: the oldest of a link, or any with ``reorder``; with
  ``dup`` a copy may stay behind; with ``loss`` any message may vanish;
* a timer of a robot expires (timers may expire at any time: the core ignores
  the ones that mean nothing in its phase);
* with ``crash=N``, up to N times a robot crashes (its volatile state and the
  messages to it are lost) and later restarts from its durable record; the
  others see it go down and come back at once (a perfect failure detector, as
  Zenoh's liveliness tokens are for a killed process, give or take the time
  each session takes to notice: see ``detector`` below);
* with ``partition=N``, up to N times the robots split into two groups that
  cannot talk (each side sees the other go down) until the partition heals.

What a crash keeps is ``Down(durable)``: the core's :class:`~swarmrt.core.consensus.Durable`
record (round, promise, accepted ballot, the round it led and that path), and
nothing else -- the FSM state, the rest of the core, timers and mailboxes are
lost, and the restart is :meth:`~swarmrt.core.executor.Executor.restart` from that
record.  The robot process keeps the same record (:class:`swarmrt.runtime.node.Saved`,
written at every ``Persist`` before the sends that rely on it, so a SIGKILL at
any instant leaves it equal to the core's), and three things below this model:
its restart count, its epoch and its replay horizon.  The model takes the
channels as authenticated and free of replays; the horizon keeps that true
across the receiver's own restart (:meth:`swarmrt.wire.Opener.resume`): a
frame an earlier incarnation accepted is refused by the new one.  A frame no
incarnation accepted may still arrive after the restart, as a message delayed
in the network does: the pools' runs, where messages to a crashed robot stay.
A durable file damaged other than by a torn last write is refused, not read
past (:class:`robots.process.FileStore`): a restart from an older record forgets
promises, as the ``amnesia`` variant does, which elects two masters at k=3 with
a crash.

With ``pool`` (safety only), loss, duplication and reordering come together in
a smaller graph: a link is the set of every message sent on it that its
receiver may still use, unbounded, and delivering one leaves it there.  Any of
them may arrive, any number of times, in any order, or never, and timers may
expire at any time.  Liveness is not judged: a message that may be delivered at
any later time stands for a sender that retransmits for ever, which would hide
a missing retransmission.

With pools every other step is one robot's own, so that a robot's moves depend
only on its context and are computed once per context
(:meth:`AsyncSystem._robot_steps`): a robot's events, sends, path and timers, and
the delivery of a message of a pool to it.  The ``crash`` crashes are shared out
among the robots at the root of the graph, every way (step ``faults``); a robot
is down from its crash until its restart, and the pools keep the messages to it
and take the ones sent to it while it is down.  Who sees a crash, and when, is
the failure detector's (``detector``):

* ``perfect`` (the default, and the explicit links' detector): a crash, and a
  restart, is one step in which every robot that can see the victim sees it go
  down (``peer_down``), or come back (``peer_up``); one cut off from it by a
  partition sees it at the heal;
* ``late``: a crash and a restart are the victim's own steps, and each peer
  notices the crash when it likes (a step ``suspect``: once per crash) and may
  trust a suspected peer again at any time (``trust``), unless a partition cuts
  it off.  Its runs include the perfect detector's, and ones where robots act
  on a crash at different times (Zenoh's liveliness tokens are dropped for each
  peer when its session notices), at a price in states (the README's figures
  give both).

A partition is what it is on the explicit links, a step of the network: the
robots split into two groups, each robot sees the other side go down at once,
nothing crosses until the heal, and at the heal each sees every robot of the
other side that is up come back.  (The messages sent across stay in the pools:
they may arrive after the heal, or never.)  It is not left to each robot's own
pace, as the late detector's crash notice is:
two robots that each suspected the other while still hearing of each other's
ballots through a third would outbid each other for ever -- safe, not live, and
no run of the explicit links -- and the pools would be infinite.

Every run of the explicit links is one of these runs, with either detector (a
test walks them side by side): a lost message is one never delivered; a crash
is the same crash (with the late detector, the victim's crash and each peer's
suspicion); a partition is the same partition, and the messages it cut are ones
never delivered.  So an invariant that holds here holds there.

The pooled semantics is *monotone* (:mod:`swarmrt.verify.covering`): a state whose
pools hold more messages, with the same robots, has every run of one with fewer
(a delivery stays possible, a timer that would resend what is already there is
no step), and the verdicts read no pool.  So the search takes each state's
closure under the steps that only add messages, and skips a state that a stored
one covers (:meth:`AsyncSystem.split`).  The one bound that reads the pools,
``max_lag`` (through the oldest round a message holds), cuts nothing while the
rounds a run may start are at most ``max_lag``; when it cuts, the output says so
and the search is bounded by it.

With pools and ``fold`` (the default), a robot anywhere on an invisible local
cycle of its FSM (the paper's ``idle --locate--> detection --reject--> idle``:
events that move nothing but the FSM, between states no invariant tells apart)
is one state of the search, and takes the steps of every state of the cycle
(:class:`LocalCycles`).  The global states it merges reach one another by steps
no verdict sees, so they reach the same verdicts; a counterexample is replayed
with the quiet events put back.

Messages the receiver will ignore forever (:meth:`Core.ignores`) are dropped as
soon as they become stale: delivering them later or losing them is the same.
(With pools, not while the receiver may still crash: see :meth:`AsyncSystem._commit`.)

Bounds that keep the graph finite, each reported when it cut anything: at most
``channel_bound`` messages per link (a send into a full link is lost when loss
is on, and otherwise not explored), and live robots at most ``max_lag`` rounds
apart.  Rounds are relative: every state is shifted so its oldest round is 0,
and with symmetry on the robot ids are rotated with it -- round r's queue starts
at robot r mod k, so shifting rounds by one and renaming robot i as i-1 is an
exact symmetry: the rotation of the ring.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any, NamedTuple

from swarmrt.core.consensus import Core, Decision, Durable, Effect, Msg, Phase, Role, Send, Timer, Variant
from swarmrt.core.executor import ChanMsg, Executor, Moved, Robot
from swarmrt.core.renaming import Renaming
from swarmrt.core.spec import Action, Spec, Transition

__all__ = ["AsyncOptions", "AsyncStep", "AsyncSystem", "Budget", "Down", "GState", "LocalCycles", "describe_share"]

ONE_MASTER = "one-master-per-round"
DETECTORS = ("perfect", "late")
FOLLOWS_MASTER = "follower-follows-its-master"


@dataclass(frozen=True)
class AsyncOptions:
    loss: bool = False
    dup: bool = False
    reorder: bool = False
    crash: int = 0
    partition: int = 0
    channel_bound: int = 2
    max_lag: int = 2
    rounds: int = 2  # consensus rounds a run may start (0: unbounded)
    max_in_flight: int = 0  # messages in flight at once (0: unbounded)
    max_states: int = 0  # stop expanding after this many states (0: exhaustive)
    symmetry: bool = True
    variant: Variant = Variant.CORRECT
    pool: bool = False  # links as sets of every usable message sent (loss + dup + reorder; safety only)
    reduce: bool = True  # with pools: closures and covering (swarmrt.verify.covering) rather than every state
    fold: bool = True  # with pools: one state for each robot's invisible local cycles (see LocalCycles)
    detector: str = "perfect"  # with pools: "perfect" (a crash or restart is seen at once) or "late" (see below)
    share: tuple[int, ...] = ()  # with pools: only this way of sharing out the crashes at the root (() = every way)

    def __post_init__(self) -> None:
        if self.detector not in DETECTORS:
            raise ValueError(f"detector {self.detector!r}: expected one of {', '.join(DETECTORS)}")
        if self.detector == "late" and not self.pool:
            raise ValueError(
                "the late failure detector needs pools: on the explicit links every robot sees a crash at once"
            )
        if self.share and not (self.pool and self.crash):
            raise ValueError(f"share {self.share}: a sharing-out of the crashes needs pools and crash > 0")
        if self.share and (min(self.share) < 0 or sum(self.share) != self.crash):
            raise ValueError(f"share {self.share}: expected crashes per robot, >= 0, that add up to crash={self.crash}")
        if self.pool and self.max_in_flight:
            raise ValueError("max_in_flight cuts the bigger pools: with pools a search must keep every message")
        if self.pool and not (self.loss and self.dup and self.reorder):
            object.__setattr__(self, "loss", True)
            object.__setattr__(self, "dup", True)
            object.__setattr__(self, "reorder", True)

    def describe(self) -> str:
        if self.pool:
            faults = ["loss, dup and reorder as message pools (unbounded links; safety only)"]
            if self.crash:
                faults.append(f"crash+restart {self.crash} (messages kept, {self.detector} failure detector)")
            if self.share:
                faults.append(f"only {describe_share(self.share)} may crash")
            if self.partition:
                faults.append(f"partition {self.partition}")
            if self.reduce:
                faults.append("covering search")
            if self.fold:
                faults.append("local cycles folded")
            return ", ".join(faults)
        faults = [n for n in ("loss", "dup", "reorder") if getattr(self, n)]
        if self.crash:
            faults.append(f"crash+restart {self.crash}")
        if self.partition:
            faults.append(f"partition {self.partition}")
        return ", ".join(faults) or "reliable FIFO links"


class Down(NamedTuple):
    durable: Durable


Slot = Robot | Down
Message = Msg | ChanMsg


class Budget(NamedTuple):
    """With pools, the crashes one robot may still perform itself, and those of its peers it noticed."""

    crashes: int  # crashes left
    crashed: int  # how often it crashed (its peers may notice each)
    noticed: tuple[int, ...]  # per peer: how many of its crashes this robot noticed (late detector; else 0s)


class GState(NamedTuple):
    robots: tuple[Slot, ...]
    links: tuple[tuple[Message, ...], ...]  # index src * k + dst
    cut: int  # bitmask of one side of the partition, 0 when none
    crashes: int  # crashes so far
    partitions: int  # partitions so far
    ghost: tuple[tuple[int, int], ...]  # every (round, master) decided so far, rounds still in play, sorted
    bad: tuple[str, ...]  # the safety violations seen on the way here, sorted
    limit: int  # robots may trigger rounds below this one (-1: no limit)
    local: tuple[Budget, ...] = ()  # with pools: each robot's own fault budget (() at the root: not chosen yet)


class LocalCycles:
    """Each robot's invisible local cycles: the FSM states a robot goes round alone, unseen.

    A *quiet* event is an internal event other than the consensus trigger: firing it
    moves the robot's FSM and nothing else -- no message, no core input.  The FSM
    states that quiet events join into a cycle (a strongly connected set: the paper's
    ``idle --locate--> detection --reject--> idle``) form a *class* when no invariant
    tells them apart (each invariant counts all of them or none) and the class holds
    no candidate state (landing there stands the robot again).  A robot whose FSM is
    in a class can then go from any of its states to any other at any time, alone,
    whatever the other robots and the network do, and changes nothing else on the way:
    unless its core waits in a round and the class holds a join state, where landing
    would follow the round (:meth:`Executor._settle`).  Such a robot is *folded*.

    So two global states that differ only in where folded robots are on their classes
    reach each other by steps that change no verdict: they reach the same verdicts.
    With ``fold`` the pooled search keeps one of them, every folded robot at its
    class's representative (the spec's initial state if the class holds it), and gives
    that robot the steps of every state of its class (:attr:`AsyncStep.start` names the
    state each step leaves from).  Every run of the robots is then matched by a run of
    representatives (a quiet step inside a class is no step; any other step of a robot
    at state y of a class is the representative's step from y), and each run of
    representatives is a run of the robots with the quiet steps put back
    (:meth:`AsyncSystem.replay` does).  The folded system is monotone as the robots
    are (each step of each state is), so the covering search applies to it.  Liveness
    is not judged with pools, so that going round a class for ever is no concern.
    """

    def __init__(self, spec: Spec, ex: Executor) -> None:
        cons = spec.consensus
        idx = ex.idx
        quiet = [t for t in spec.transitions if t.action is Action.EVENT and not (cons and t.label == cons.trigger)]
        nxt: dict[int, list[Transition]] = {}
        for t in quiet:
            nxt.setdefault(idx[t.src], []).append(t)

        def paths_from(a: int) -> dict[int, tuple[Transition, ...]]:
            out: dict[int, tuple[Transition, ...]] = {a: ()}
            todo = [a]
            while todo:  # breadth first: the shortest quiet path to each state
                here, todo = todo, []
                for s in here:
                    for t in nxt.get(s, ()):
                        if idx[t.dst] not in out:
                            out[idx[t.dst]] = (*out[s], t)
                            todo.append(idx[t.dst])
            return out

        reach = {a: paths_from(a) for a in range(len(spec.states))}
        self.members: dict[int, tuple[int, ...]] = {}  # state -> its class, the representative first
        self.paths: dict[tuple[int, int], tuple[Transition, ...]] = {}  # (a, b) in one class -> quiet events a to b
        self.waits: dict[int, bool] = {}  # state -> whether its class holds a join state
        invariants = [frozenset(idx[s] for s in inv.of) for inv in spec.invariants]
        candidate = idx[cons.state] if cons else -1
        joins = frozenset(idx[s] for s in cons.join_states(spec)) if cons else frozenset()
        inside: set[Transition] = set()  # the quiet events inside a class
        for a in range(len(spec.states)):
            if a in self.members:
                continue
            cls = sorted(b for b in reach[a] if a in reach[b])
            if len(cls) < 2 or candidate in cls or any(0 < len(inv & set(cls)) < len(cls) for inv in invariants):
                continue
            initial = idx[spec.initial]
            rep = initial if initial in cls else cls[0]
            ordered = (rep, *(b for b in cls if b != rep))
            for b in cls:
                self.members[b] = ordered
                self.waits[b] = bool(joins & set(cls))
                for c in cls:
                    self.paths[(b, c)] = reach[b][c]
            inside.update(t for t in quiet if idx[t.src] in cls and idx[t.dst] in cls)
        self.quiet = frozenset(inside)

    def describe(self, spec: Spec) -> list[str]:
        """Each class, as its states and the quiet events that join them."""
        out = []
        for cls in dict.fromkeys(self.members.values()):
            events = sorted({t.label for t in self.quiet if spec.states.index(t.src) in cls})
            out.append(f"{{{', '.join(spec.states[s] for s in cls)}}} ({', '.join(events)})")
        return out

    def folded(self, slot: Robot) -> bool:
        """The robot is on a class, and may go round it unseen now."""
        if slot.state not in self.members:
            return False
        return not (self.waits[slot.state] and slot.core is not None and slot.core.phase is Phase.WAITING)

    def fold(self, slot: Robot) -> Robot:
        """The robot at its class's representative, if it is folded."""
        if self.folded(slot):
            rep = self.members[slot.state][0]
            if rep != slot.state:
                return slot._replace(state=rep)
        return slot


MOVES_CACHED = 20_000  # robot contexts whose moves are kept (the cache starts again when full)
LINKS_CACHED = 1_000_000  # links whose messages' bits are kept (likewise)
INPUTS_CACHED = 200_000  # (core, input) pairs whose outcome is kept (likewise)


class AsyncStep(NamedTuple):
    kind: str  # event, send, path, release, deliver, dup, lose, timeout, crash, restart, partition, heal, suspect,
    # trust, faults
    robot: int  # the actor (-1 for the network)
    other: int = -1  # the sender of a delivered message, the receiver of a unicast send
    detail: Hashable = None  # the transition, the message, the timer, the partition mask
    moved: tuple[tuple[int, Moved], ...] = ()  # FSM transitions this step caused
    start: int = -1  # with folded local cycles: the FSM state on the cycle the robot took the step from


Move = tuple[
    Slot,  # robot i's new slot
    Budget,  # and fault budget
    tuple[tuple[int, tuple[Message, ...], tuple[Message, ...]], ...],  # (link index, its messages, those added)
    tuple[tuple[int, int], ...],  # the ghost record after the move
    tuple[str, ...],  # the violations seen after it
]


@dataclass
class AsyncSystem:
    spec: Spec
    k: int
    options: AsyncOptions = field(default_factory=AsyncOptions)
    pruned: dict[str, int] = field(default_factory=dict)
    truncated: set[GState | None] = field(default_factory=set)  # states with a successor cut by a bound

    def __post_init__(self) -> None:
        self._expanding: GState | None = None
        self._moves: dict[Hashable, list[tuple[AsyncStep, Move | None]]] = {}
        self._inputs: dict[Hashable, tuple[Core | None, tuple[Effect, ...]]] = {}  # (core, input) -> what it does
        # with pools: each (link, message) met, numbered, and each crash a robot may have left (link -1)
        self._bit: dict[tuple[int, Message | tuple[int, int]], int] = {}
        self._messages: list[tuple[int, Message | tuple[int, int]]] = []  # and by number
        self._link_bits: dict[tuple[int, tuple[Message, ...]], int] = {}  # a link's messages as bits (a cache)
        self._spare: dict[tuple[Budget, ...], tuple[tuple[Budget, ...], int]] = {}  # faults left as bits (a cache)
        self.ex = Executor(self.spec, self.k, self.options.variant)
        self.idx = self.ex.idx
        self.progress = frozenset(self.spec.progress)
        self.invariants = [
            (inv.name, frozenset(self.idx[s] for s in inv.of), inv.at_most) for inv in self.spec.invariants
        ]
        self.builtin = [ONE_MASTER, FOLLOWS_MASTER] if self.spec.consensus else []
        cons = self.spec.consensus
        self.trigger = next(
            (t for t in self.spec.transitions if cons and t.label == cons.trigger and t.dst == cons.state), None
        )
        cycles = LocalCycles(self.spec, self.ex) if self.options.pool and self.options.fold else None
        self.cycles = cycles if cycles is not None and cycles.members else None
        if self.options.share and len(self.options.share) != self.k:
            raise ValueError(f"share {self.options.share}: expected one number of crashes per robot, {self.k} robots")

    def shares(self) -> list[tuple[int, ...]]:
        """The ways the root shares the crashes out among the robots (with pools): robot i may crash share[i] times.

        Each is a graph of its own below the root: its states carry its budgets, so no
        other state is in two of them, and every run is a run of one of them.
        """
        if not (self.options.pool and self.options.crash):
            return [(0,) * self.k]
        return [self.options.share] if self.options.share else _compositions(self.options.crash, self.k)

    # ------------------------------------------------------------------ the System protocol

    def initial_state(self) -> GState:
        robots = tuple(self.ex.start(i) for i in range(self.k))
        limit = self.options.rounds if self.spec.consensus and self.options.rounds > 0 else -1
        local: tuple[Budget, ...] = ()
        if self.options.pool and not self.options.crash:
            local = self._budgets((0,) * self.k)
        return GState(robots, ((),) * (self.k * self.k), 0, 0, 0, (), (), limit, local)

    def _budgets(self, crashes: Sequence[int]) -> tuple[Budget, ...]:
        return tuple(Budget(c, 0, (0,) * self.k) for c in crashes)

    def accepting(self, g: GState) -> bool:
        """The bounded run is over: every robot is up, past the last round allowed, and out of rounds."""
        return g.limit >= 0 and all(
            isinstance(r, Robot) and r.core is not None and r.core.round >= g.limit and not r.core.in_round
            for r in g.robots
        )

    def is_progress(self, step: AsyncStep) -> bool:
        return any(m.label.rstrip("!?") in self.progress and not m.label.endswith("?") for _, m in step.moved)

    def invariant_names(self) -> list[str]:
        return [name for name, _, _ in self.invariants] + self.builtin

    def violated(self, g: GState) -> list[str]:
        out = []
        for name, states, at_most in self.invariants:
            if sum(1 for r in g.robots if isinstance(r, Robot) and r.state in states) > at_most:
                out.append(name)
        out.extend(g.bad)
        return out

    def replay(self, path: Sequence[AsyncStep], closure: Sequence[bool] = ()) -> list[tuple[AsyncStep, GState]]:
        """The steps of a path of normal forms, as one run in the robots' own ids and rounds.

        A step marked in ``closure`` only added messages (see :mod:`swarmrt.verify.covering`); it
        is left out where an earlier one already sent them all.
        """
        state = self.initial_state()
        shift = 0
        out: list[tuple[AsyncStep, GState]] = []
        for at, step in enumerate(path):
            for s, raw in self._raw_successors(state):
                if s == step and raw is not None:
                    canon, more = self.canonical(raw)
                    if canon is not None:
                        break
            else:
                if at < len(closure) and closure[at]:
                    continue
                raise AssertionError(f"step {step} is not a step of its state")
            if at < len(closure) and closure[at] and canon == state:
                continue
            out.append(
                (rename_step(step, -shift, -(shift % self.k), self.k), _renamed(raw, -shift, -(shift % self.k), self.k))
            )
            state, shift = canon, shift + more
        return out if self.cycles is None else self._unfolded(out)

    def folded(self, g: GState) -> GState:
        """``g`` with every folded robot at its class's representative (:class:`LocalCycles`)."""
        cycles = self.cycles
        if cycles is None:
            return g
        return g._replace(robots=tuple(cycles.fold(r) if isinstance(r, Robot) else r for r in g.robots))

    def _unfolded(self, run: list[tuple[AsyncStep, GState]]) -> list[tuple[AsyncStep, GState]]:
        """A run of representatives as a run of the robots: each where it really is, its quiet events put back."""
        cycles = self.cycles
        assert cycles is not None
        idx = self.idx
        prev = self.initial_state()
        shown = [r.state if isinstance(r, Robot) else -1 for r in prev.robots]  # where each robot really is
        out: list[tuple[AsyncStep, GState]] = []
        for step, g in run:
            moves: dict[int, list[Moved]] = {}
            for r, m in step.moved:
                moves.setdefault(r, []).append(m)
            for r in range(self.k):
                start = step.start if step.robot == r and step.start >= 0 else None
                if start is None and r in moves:
                    start = idx[moves[r][0].src]
                if start is None or shown[r] < 0 or start == shown[r]:
                    continue
                for t in cycles.paths[(shown[r], start)]:  # the robot goes round its class to where it acts from
                    slot = prev.robots[r]
                    assert isinstance(slot, Robot)
                    moved = Moved(t.src, t.dst, t.label, slot.core.round if slot.core else -1)
                    prev = prev._replace(robots=_put(prev.robots, r, slot._replace(state=idx[t.dst])))
                    out.append((AsyncStep("event", r, detail=t, moved=((r, moved),)), prev))
                shown[r] = start
            robots = list(g.robots)
            for r, slot in enumerate(g.robots):
                if not isinstance(slot, Robot):
                    shown[r] = -1
                    continue
                if r in moves:
                    real = idx[moves[r][-1].dst]
                elif step.robot == r and step.start >= 0:
                    real = step.start
                else:
                    real = shown[r] if shown[r] >= 0 else slot.state
                if real != slot.state and (real, slot.state) in cycles.paths:
                    robots[r] = slot._replace(state=real)  # folded in the search, not in the run
                shown[r] = robots[r].state  # type: ignore[union-attr]
            prev = g._replace(robots=tuple(robots))
            out.append((step, prev))
        return out

    def successors(self, g: GState) -> Iterator[tuple[AsyncStep, GState]]:
        self._expanding = g
        for step, raw in self._raw_successors(g):
            canon = self._normal(raw)
            if canon is not None:
                yield step, canon

    def split(self, g: GState) -> tuple[tuple[Any, ...], int]:
        """With pools (for :func:`~.covering.explore_covering`): the state without its pools, and the pools.

        The pooled semantics is monotone: a state whose pools hold more messages has
        every run of one with fewer, and the verdicts read no pool.  So does a state
        whose robots have more crashes left: a crash a robot may still do is one it
        may also never do, and a robot that may still crash prunes nothing it
        ignores, so its pools only hold more.  The rest is the state's fields but
        ``links``, with the crashes left out; the pools are a set of bits, one per
        (link, message) this system has met, and one per crash left (n crashes as n
        bits, so that fewer is a subset).  See :mod:`swarmrt.verify.covering`.
        """
        bits = 0
        masks = self._link_bits
        for at, link in enumerate(g.links):
            if link:
                mask = masks.get((at, link))
                if mask is None:
                    mask = self._bits_of(at, link)
                bits |= mask
        local = g.local
        if local:
            spare = self._spare.get(local)
            if spare is None:
                spare = self._spare_bits(local)
            local, more = spare
            bits |= more
        return (g.robots, g.cut, g.crashes, g.partitions, g.ghost, g.bad, g.limit, local), bits

    def _spare_bits(self, local: tuple[Budget, ...]) -> tuple[tuple[Budget, ...], int]:
        """The budgets without their crashes left, and those as bits."""
        if len(self._spare) >= LINKS_CACHED:
            self._spare.clear()
        bits = 0
        for i, budget in enumerate(local):
            for unit in range(budget.crashes):
                token = (-1, (i, unit))
                bit = self._bit.get(token)
                if bit is None:
                    bit = self._bit[token] = len(self._messages)
                    self._messages.append(token)
                bits |= 1 << bit
        rest = tuple(b._replace(crashes=0) for b in local)
        self._spare[local] = (rest, bits)
        return rest, bits

    def _bits_of(self, at: int, link: tuple[Message, ...]) -> int:
        if len(self._link_bits) >= LINKS_CACHED:
            self._link_bits.clear()
        mask = 0
        for m in link:
            bit = self._bit.get((at, m))
            if bit is None:
                bit = self._bit[(at, m)] = len(self._messages)
                self._messages.append((at, m))
            mask |= 1 << bit
        self._link_bits[(at, link)] = mask
        return mask

    def with_pools(self, g: GState, pools: int) -> GState:
        """``g`` with the messages of ``pools`` in its links (the closure of :mod:`swarmrt.verify.covering`).

        Its crashes left stay: the closure takes steps that only add to the pools, and no
        step adds a crash to a budget.
        """
        links: list[list[Message]] = [[] for _ in g.links]
        while pools:
            low = pools & -pools
            at, m = self._messages[low.bit_length() - 1]
            if at >= 0:
                assert isinstance(m, Msg | ChanMsg)
                links[at].append(m)
            pools ^= low
        return g._replace(links=tuple(_sorted(tuple(link)) for link in links))

    def _normal(self, raw: GState | None) -> GState | None:
        if raw is None:
            return None
        canon, _shift = self.canonical(raw)
        if canon is None:
            self._prune("max_lag")
            return None
        if self.options.max_in_flight and sum(map(len, canon.links)) > self.options.max_in_flight:
            self._prune("max_in_flight")
            return None
        return canon

    # ------------------------------------------------------------------ steps

    def _raw_successors(self, g: GState) -> Iterator[tuple[AsyncStep, GState | None]]:
        if self.options.pool:
            if not g.local:
                yield from self._choose_faults(g)
                return
            for i in range(self.k):
                yield from self._robot_steps(g, i)
            if self.options.detector == "perfect":
                yield from self._seen_faults(g)
            yield from self._network_steps(g)
            return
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

    def _network_steps(self, g: GState) -> Iterator[tuple[AsyncStep, GState | None]]:
        """A partition (at most ``partition`` of them, one at a time) and its heal."""
        if self.options.partition and self.k >= 2:
            if g.cut == 0 and g.partitions < self.options.partition:
                for mask in range(1, 1 << self.k, 2):  # groups that contain robot 0; the rest is the other side
                    if mask != (1 << self.k) - 1:
                        yield self._partition(g, mask)
            elif g.cut:
                yield self._heal(g)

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

    # ------------------------------------------------------------------ pools: every step is one robot's own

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

    # ------------------------------------------------------------------ effects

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

    # ------------------------------------------------------------------ normal form

    def canonical(self, g: GState) -> tuple[GState | None, int]:
        """Shift rounds so the oldest in play is 0 (and rotate ids with it); None past max_lag.

        Returns the normal form and the shift applied (ids rotate by shift mod k).
        """
        low, top = -1, -1  # the oldest round of a robot, and the newest of a live one
        for slot in g.robots:
            if isinstance(slot, Down):
                r = slot.durable.round
            elif slot.core is None:
                r = 0
            else:
                r = slot.core.round
                top = max(top, r)
            low = r if low < 0 else min(low, r)
        if top < 0:
            return g, 0  # no consensus: nothing carries a round
        if low == 0:  # the common case: nothing to shift, and no ghost round below 0
            return (None, 0) if top > self.options.max_lag else (g, 0)
        # Every round of a normal form is >= 0 and a step makes no round below one it read,
        # so only when every robot is past round 0 may a message hold the oldest round.
        low = _oldest(g.links, low)
        if top - low > self.options.max_lag:
            return None, 0
        k = self.k
        ghost = tuple(x for x in g.ghost if x[0] >= low)
        if ghost != g.ghost:
            g = g._replace(ghost=ghost)
        shift = low if self.options.symmetry else low - low % k
        if shift == 0:
            return g, 0
        return _renamed(g, shift, shift % k, k, self.options.reorder), shift


def _oldest(links: tuple[tuple[Message, ...], ...], low: int) -> int:
    """The oldest round among ``low`` and the messages' (none is below 0: stop at the first 0)."""
    for link in links:
        for m in link:
            if isinstance(m, Msg) and m.round < low:
                low = m.round
                if low == 0:
                    return 0
    return low


def _msg_key(m: Message) -> tuple[Any, ...]:
    if isinstance(m, ChanMsg):
        return (0, m.channel, m.src, m.dst)
    return (1, m.kind, m.src, m.dst, m.round, m.ballot, m.master, m.extra_ballot, m.last_round, m.last_master,
            -2 if m.path is None else m.path, m.restarted)  # fmt: skip


def describe_share(share: Sequence[int]) -> str:
    """Who may crash how often, as in "robot 0 1x, robot 2 1x" ("nobody" when none)."""
    return ", ".join(f"robot {i} {n}x" for i, n in enumerate(share) if n) or "nobody"


def _put(items: tuple[Any, ...], at: int, value: Any) -> tuple[Any, ...]:
    return (*items[:at], value, *items[at + 1 :])


def _compositions(total: int, parts: int) -> list[tuple[int, ...]]:
    """Every way to share ``total`` out among ``parts`` (in order)."""
    if parts == 1:
        return [(total,)]
    return [(first, *rest) for first in range(total, -1, -1) for rest in _compositions(total - first, parts - 1)]


def _remove(links: tuple[tuple[Message, ...], ...], at: int, msg: Message) -> tuple[tuple[Message, ...], ...]:
    link = list(links[at])
    link.remove(msg)
    out = list(links)
    out[at] = tuple(link)
    return tuple(out)


# ---------------------------------------------------------------------- renaming (round shift + ring rotation)


def _sorted(link: tuple[Message, ...]) -> tuple[Message, ...]:
    """A link in its normal form when messages may overtake each other: its order then means nothing."""
    return tuple(sorted(link, key=_msg_key))


def _renamed(g: GState, shift: int, rot: int, k: int, unordered: bool = False) -> GState:
    """``g`` renamed by the symmetry (``shift``, ``rot``): each value renames itself (:mod:`swarmrt.core.renaming`)."""
    rn = Renaming(shift, rot, k)
    robots: list[Slot] = [Down(Durable())] * k
    for i, s in enumerate(g.robots):
        j = rn.robot(i)
        if isinstance(s, Down):
            robots[j] = Down(s.durable.renamed(rn))
        else:
            robots[j] = s if s.core is None else s._replace(core=s.core.renamed(rn))
    links: list[tuple[Message, ...]] = [()] * (k * k)
    for a in range(k):
        for b in range(k):
            link = g.links[a * k + b]
            if link:
                moved = tuple(m.renamed(rn) for m in link)
                links[rn.robot(a) * k + rn.robot(b)] = _sorted(moved) if unordered else moved
    cut = 0
    if g.cut:
        side = [i for i in range(k) if (g.cut >> i) & 1]
        cut = sum(1 << rn.robot(i) for i in side)
        if not cut & 1:
            cut = ((1 << k) - 1) ^ cut
    ghost = tuple(sorted((r - shift, rn.robot(m)) for r, m in g.ghost if r - shift >= 0))
    limit = g.limit - shift if g.limit >= 0 else g.limit
    local = g.local
    if local and rot:
        turned: list[Budget] = list(local)
        for i, budget in enumerate(local):
            noticed = [0] * k
            for peer in range(k):
                noticed[rn.robot(peer)] = budget.noticed[peer]
            turned[rn.robot(i)] = budget._replace(noticed=tuple(noticed))
        local = tuple(turned)
    return GState(tuple(robots), tuple(links), cut, g.crashes, g.partitions, ghost, g.bad, limit, local)


def rename_step(step: AsyncStep, shift: int, rot: int, k: int) -> AsyncStep:
    """The same step, seen in a state whose rounds were shifted and ids rotated."""
    rn = Renaming(shift, rot, k)
    detail = step.detail
    if isinstance(detail, Msg | ChanMsg):
        detail = detail.renamed(rn)
    elif isinstance(detail, tuple) and detail and isinstance(detail[0], ChanMsg):
        detail = (detail[0].renamed(rn), detail[1])
    elif step.kind in ("partition", "heal") and isinstance(detail, int):
        detail = sum(1 << rn.robot(i) for i in range(k) if (detail >> i) & 1)
    moved = tuple(
        (rn.robot(i), replace(m, round=m.round - shift if m.round >= 0 else m.round)) for i, m in step.moved
    )
    return step._replace(robot=rn.robot(step.robot), other=rn.robot(step.other), detail=detail, moved=moved)
