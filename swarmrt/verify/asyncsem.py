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
record.  The robot process keeps the same record (:class:`swarmrt.runtime.durable.Saved`,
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
from dataclasses import dataclass, field

from swarmrt.core.consensus import Core, Effect
from swarmrt.core.executor import Executor, Robot
from swarmrt.core.spec import Spec
from swarmrt.verify._async_covering import _PoolBits
from swarmrt.verify._async_folding import LocalCycles, _unfold
from swarmrt.verify._async_links import _Links
from swarmrt.verify._async_pools import _Pools
from swarmrt.verify._async_state import (
    DETECTORS,
    FOLLOWS_MASTER,
    ONE_MASTER,
    AsyncOptions,
    AsyncStep,
    Budget,
    Down,
    GState,
    Message,
    Move,
    Slot,
    describe_share,
)
from swarmrt.verify._async_symmetry import _renamed, _Symmetry, rename_step

__all__ = [
    "DETECTORS",
    "FOLLOWS_MASTER",
    "ONE_MASTER",
    "AsyncOptions",
    "AsyncStep",
    "AsyncSystem",
    "Budget",
    "Down",
    "GState",
    "LocalCycles",
    "Message",
    "Slot",
    "describe_share",
    "rename_step",
]


@dataclass
class AsyncSystem(_Pools, _PoolBits, _Links, _Symmetry):
    """The async semantics of ``k`` robots of ``spec``, under the network and faults of ``options``.

    It is a system for the searches of :mod:`swarmrt.verify.checker` (:meth:`initial_state`,
    :meth:`successors`, :meth:`violated`, ...) and, with pools, of
    :mod:`swarmrt.verify.covering` (:meth:`split`, :meth:`with_pools`).  Its steps are
    those of the explicit links (:mod:`._async_links`) or of the message pools
    (:mod:`._async_pools`), every state is in its normal form under the round shift and
    the ring's rotation (:mod:`._async_symmetry`), and with ``fold`` each robot's
    invisible local cycles are one state (:mod:`._async_folding`).

    Args:
        spec: the robot FSM, with its consensus block if it has one.
        k: the number of robots.
        options: the network, the faults and the bounds (reliable FIFO links by default).
        pruned: how many successors each bound cut, by the bound's name (filled as states are expanded;
            normally left empty).
        truncated: the states with a successor cut by a bound (likewise).

    Raises:
        ValueError: ``options.share`` does not name one number of crashes per robot.
    """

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

    # ------------------------------------------------------------------ the System protocol

    def initial_state(self) -> GState:
        """Every robot at the spec's initial state, every link empty; with pools and no crash, the budgets too."""
        robots = tuple(self.ex.start(i) for i in range(self.k))
        limit = self.options.rounds if self.spec.consensus and self.options.rounds > 0 else -1
        local: tuple[Budget, ...] = ()
        if self.options.pool and not self.options.crash:
            local = self._budgets((0,) * self.k)
        return GState(robots, ((),) * (self.k * self.k), 0, 0, 0, (), (), limit, local)

    def accepting(self, g: GState) -> bool:
        """The bounded run is over: every robot is up, past the last round allowed, and out of rounds."""
        return g.limit >= 0 and all(
            isinstance(r, Robot) and r.core is not None and r.core.round >= g.limit and not r.core.in_round
            for r in g.robots
        )

    def is_progress(self, step: AsyncStep) -> bool:
        """The step moved a robot by one of the spec's progress events (a send or an internal event)."""
        return any(m.label.rstrip("!?") in self.progress and not m.label.endswith("?") for _, m in step.moved)

    def invariant_names(self) -> list[str]:
        """The spec's invariants, then the built-in consensus properties when the spec has consensus."""
        return [name for name, _, _ in self.invariants] + self.builtin

    def violated(self, g: GState) -> list[str]:
        """The invariants ``g`` breaks, and the consensus properties broken on the way to it."""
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
        return out if self.cycles is None else _unfold(self.cycles, self.idx, self.initial_state(), out)

    def folded(self, g: GState) -> GState:
        """``g`` with every folded robot at its class's representative (:class:`LocalCycles`)."""
        cycles = self.cycles
        if cycles is None:
            return g
        return g._replace(robots=tuple(cycles.fold(r) if isinstance(r, Robot) else r for r in g.robots))

    def successors(self, g: GState) -> Iterator[tuple[AsyncStep, GState]]:
        """Every step of ``g`` and the normal form it leads to; a step a bound cuts is counted in :attr:`pruned`."""
        self._expanding = g
        for step, raw in self._raw_successors(g):
            canon = self._normal(raw)
            if canon is not None:
                yield step, canon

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
        yield from self._link_successors(g)
