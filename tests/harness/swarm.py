"""The consensus harness: k real consensus cores under a network, failure detector and path finders the test plays.

Its checks after every input are listed in :mod:`test_consensus_stateful`'s docstring; the directed
tests of :mod:`test_consensus` drive it by hand.
"""

from __future__ import annotations

from collections.abc import Hashable

from swarmrt.core.consensus import (
    Core,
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
    majority,
)

FAIR_STEPS = 2000


class Violation(AssertionError):
    """A safety or liveness property of the protocol failed."""


def _path(me: int, round_: int) -> Hashable:
    return ("path", me, round_)


class Swarm:
    """k real cores, a network that the caller schedules, and the ghost state the checks need."""

    def __init__(self, k: int, variant: Variant = Variant.CORRECT, *, strict: bool = True) -> None:
        self.k = k
        self.variant = variant
        self.strict = strict  # also check the auxiliary invariants (off for the broken variants)
        self.cores: list[Core | None] = [Core(me=i, k=k, variant=variant) for i in range(k)]
        self.persisted: list[Durable] = [Durable() for _ in range(k)]
        self.inflight: list[tuple[int, Msg]] = []  # (receiver, message), oldest first
        self.timers: list[set[Timer]] = [set() for _ in range(k)]
        self.side: frozenset[int] | None = None  # one side of the partition, if any
        self.ghost_master: dict[int, int] = {}  # round -> the robot that got MASTER
        self.ghost_path: dict[int, Hashable] = {}  # round -> the path its master sent
        self.named: dict[int, int] = {}  # round -> the master any decision named
        self.life_round: list[int] = [0] * k  # highest round of the current life
        self.durable_seen: list[Durable] = [Durable() for _ in range(k)]  # highest durable record, across lives
        self.decisions: list[tuple[int, Decision]] = []
        self.log: list[str] = []
        self.cursor = 0  # round-robin position over (robot, timer) for the fair schedules
        self.keep_down = False  # fair_run(restart_all=False): down robots stay down
        self.sent_to: list[set[Msg]] = [set() for _ in range(k)]  # every message sent to each robot in its life
        self.ignored: list[set[Msg]] = [set() for _ in range(k)]  # those its core said it ignores

    # ------------------------------------------------------------------ topology

    def up(self, i: int) -> bool:
        return self.cores[i] is not None

    def core(self, i: int) -> Core:
        c = self.cores[i]
        assert c is not None, f"robot {i} is down"
        return c

    def linked(self, i: int, j: int) -> bool:
        return self.side is None or ((i in self.side) == (j in self.side))

    def reachable(self, i: int, j: int) -> bool:
        return i != j and self.up(j) and self.linked(i, j)

    # ------------------------------------------------------------------ inputs

    def trigger(self, i: int) -> None:
        if self.up(i):
            self._apply(i, f"trigger {i}", *self.core(i).trigger())

    def deliver(self, n: int, *, keep: bool = False) -> None:
        dst, msg = self.inflight[n] if keep else self.inflight.pop(n)
        self._apply(dst, f"{'dup' if keep else 'deliver'} {_fmt(msg)} -> {dst}", *self.core(dst).receive(msg))

    def lose(self, n: int) -> None:
        dst, msg = self.inflight.pop(n)
        self.log.append(f"lose {_fmt(msg)} -> {dst}")

    def timeout(self, i: int, timer: Timer) -> None:
        if self.up(i):
            self.timers[i].discard(timer)
            self._apply(i, f"timeout {i} {timer.name}", *self.core(i).timeout(timer))

    def path_ready(self, i: int) -> None:
        if self.up(i) and self.core(i).phase is Phase.MASTER:
            c = self.core(i)
            self._apply(i, f"path_ready {i}", *c.path_ready(_path(i, c.round)))

    def crash(self, i: int) -> None:
        if not self.up(i):
            return
        self.log.append(f"crash {i}")
        self.cores[i] = None
        self.timers[i] = set()
        self.sent_to[i], self.ignored[i] = set(), set()  # a crash loses what is on its way (and ignores resets)
        self.inflight = [(d, m) for d, m in self.inflight if d != i]
        for j in range(self.k):
            if j != i and self.up(j) and self.linked(i, j):
                self._apply(j, f"peer_down {j}:{i}", *self.core(j).peer_down(i))

    def restart(self, i: int) -> None:
        if self.up(i):
            return
        before = self.persisted[i]
        core, out = Core.restart(i, self.k, before, self.variant)
        if core.round < before.round:
            raise Violation(f"robot {i} restarted in round {core.round}, below its durable round {before.round}")
        self.cores[i] = core
        self.life_round[i] = core.round
        self.persisted[i] = core.durable  # what the restarted process holds (amnesia drops part of it)
        self._apply(i, f"restart {i}", core, out)
        for j in range(self.k):
            if j != i and self.up(j):
                if self.linked(i, j):
                    self._apply(j, f"peer_up {j}:{i}", *self.core(j).peer_up(i))
                else:
                    self._apply(i, f"peer_down {i}:{j}", *self.core(i).peer_down(j))
        for j in range(self.k):
            if j != i and not self.up(j):
                self._apply(i, f"peer_down {i}:{j}", *self.core(i).peer_down(j))

    def partition(self, side: frozenset[int]) -> None:
        if self.side is not None or not side or len(side) >= self.k:
            return
        self.log.append(f"partition {sorted(side)} | {sorted(set(range(self.k)) - side)}")
        self.side = side
        self.inflight = [(d, m) for d, m in self.inflight if self.linked(m.src, d)]
        for i in range(self.k):
            for j in range(self.k):
                if i != j and self.up(i) and self.up(j) and not self.linked(i, j):
                    self._apply(i, f"peer_down {i}:{j}", *self.core(i).peer_down(j))

    def heal(self) -> None:
        if self.side is None:
            return
        self.log.append("heal")
        old, self.side = self.side, None
        for i in range(self.k):
            for j in range(self.k):
                if i != j and self.up(i) and self.up(j) and ((i in old) != (j in old)):
                    self._apply(i, f"peer_up {i}:{j}", *self.core(i).peer_up(j))

    # ------------------------------------------------------------------ effects and safety

    def _apply(self, i: int, label: str, core: Core, effects: tuple[Effect, ...]) -> None:
        self.log.append(label)
        assert self.cores[i] is not None
        self.cores[i] = core
        for e in effects:
            if isinstance(e, Send):
                self._send(i, e.msg)
            elif isinstance(e, Persist):
                self.persisted[i] = e.durable
            elif isinstance(e, SetTimer):
                if e.on:
                    self.timers[i].add(e.timer)
                else:
                    self.timers[i].discard(e.timer)
            elif isinstance(e, Decision):
                self._decision(i, e)
            else:  # pragma: no cover
                raise AssertionError(f"unknown effect {e!r}")
        self._check(i)

    def _send(self, i: int, msg: Msg) -> None:
        if msg.src != i:
            raise Violation(f"robot {i} sent a message as {msg.src}: {msg}")
        if msg.kind is Kind.PATH:
            if msg.master != i or self.ghost_master.get(msg.round) != i:
                raise Violation(f"robot {i} sent a PATH of round {msg.round} without being its master: {msg}")
            sent = self.ghost_path.setdefault(msg.round, msg.path)
            if sent != msg.path:
                raise Violation(f"round {msg.round}: two paths sent, {sent!r} and {msg.path!r}")
        targets = [j for j in range(self.k) if j != i] if msg.dst == -1 else [msg.dst]
        for j in targets:
            if self.reachable(i, j):
                self.inflight.append((j, msg))
                self.sent_to[j].add(msg)

    def _decision(self, i: int, d: Decision) -> None:
        self.decisions.append((i, d))
        self.log.append(f"  robot {i}: {d.role.name} round {d.round} master {d.master} path {d.path!r}")
        if d.role is Role.MASTER:
            if d.master != i:
                raise Violation(f"robot {i} got MASTER naming {d.master}")
            prev = self.ghost_master.setdefault(d.round, i)
            if prev != i:
                raise Violation(f"two masters in round {d.round}: {prev} and {i}")
            if d.round in self.ghost_path:
                raise Violation(f"robot {i} became master of round {d.round} again after sending its path")
        if d.master >= 0:
            named = self.named.setdefault(d.round, d.master)
            if named != d.master:
                raise Violation(f"two masters in round {d.round}: decisions name {named} and {d.master}")
        if d.role is Role.FOLLOWER:
            master = self.ghost_master.get(d.round)
            if master != d.master:
                raise Violation(f"robot {i} follows {d.master} in round {d.round}, whose master is {master}")
            if d.round not in self.ghost_path or self.ghost_path[d.round] != d.path:
                raise Violation(
                    f"robot {i} follows path {d.path!r} in round {d.round}; "
                    f"its master sent {self.ghost_path.get(d.round)!r}"
                )

    def _check(self, i: int) -> None:
        core = self.core(i)
        if core.durable != self.persisted[i]:
            raise Violation(f"robot {i}'s durable record {core.durable} is not what it persisted {self.persisted[i]}")
        if core.round < self.life_round[i]:
            raise Violation(f"robot {i}'s round went back from {self.life_round[i]} to {core.round}")
        self.life_round[i] = core.round
        if core.round >= 1 and core.round - 1 not in self.ghost_path:
            raise Violation(f"robot {i} is in round {core.round} but round {core.round - 1} has no path")
        if not self.strict:
            return
        self._check_ignores(i, core)
        self._check_tidy(i, core)
        old, new = self.durable_seen[i], core.durable
        if new.round < old.round:
            raise Violation(f"robot {i}'s durable round went back from {old.round} to {new.round}")
        if new.round == old.round:
            if _b(new.promised) < _b(old.promised):
                raise Violation(f"robot {i} promised {new.promised} after {old.promised} in round {new.round}")
            if _b(new.accepted[0] if new.accepted else None) < _b(old.accepted[0] if old.accepted else None):
                raise Violation(f"robot {i} accepted {new.accepted} after {old.accepted} in round {new.round}")
        if new.led < old.led:
            raise Violation(f"robot {i} forgot it led round {old.led}")
        self.durable_seen[i] = new

    def _check_tidy(self, i: int, core: Core) -> None:
        """A field that means nothing in the core's phase is at its default there (so equal situations are equal)."""
        running = core.phase in (Phase.PREPARING, Phase.PROPOSING)
        stale = {
            "ballot": core.ballot is not None and not running,
            "votes": bool(core.votes) and not running,
            "best": core.best is not None and core.phase is not Phase.PREPARING,
            "proposal": core.proposal != -1 and core.phase is not Phase.PROPOSING,
            "candidate": core.candidate and core.phase is Phase.MASTER,
            "waiting_on": core.waiting_on != -1 and core.phase is Phase.MASTER,
        }
        if any(stale.values()):
            raise Violation(f"robot {i} keeps {[f for f, bad in stale.items() if bad]} in {core.phase.name}: {core}")

    def _check_ignores(self, i: int, core: Core) -> None:
        """What a core ignores (the checker drops it at once) changes nothing now, and stays ignored in this life."""
        for msg in self.sent_to[i]:
            if msg in self.ignored[i]:
                if not core.ignores(msg):
                    raise Violation(f"robot {i} ignored {_fmt(msg)} before, and does not now")
            elif core.ignores(msg):
                self.ignored[i].add(msg)
            else:
                continue
            after, out = core.receive(msg)
            if after != core or out:
                raise Violation(f"robot {i} ignores {_fmt(msg)}, but receiving it gives {out} and {after}")

    def armed(self) -> list[tuple[int, Timer]]:
        return [(i, t) for i in range(self.k) if self.up(i) for t in sorted(self.timers[i])]

    def masters(self) -> list[int]:
        return [i for i in range(self.k) if self.up(i) and self.core(i).phase is Phase.MASTER]

    def check_global(self) -> None:
        masters: dict[int, int] = {}
        for i, c in enumerate(self.cores):
            if c is not None and c.phase is Phase.MASTER:
                other = masters.setdefault(c.round, i)
                if other != i:
                    raise Violation(f"robots {other} and {i} are both master of round {c.round}")
                if self.ghost_master.get(c.round) != i:
                    raise Violation(f"robot {i} is in phase MASTER of round {c.round} without a MASTER decision")

    # ------------------------------------------------------------------ liveness

    def settled(self) -> bool:
        """Quiet: nothing in flight, and every robot is up, IDLE and no candidate (or excused, see below)."""
        return not self.inflight and all(self._at_rest(i) for i in range(self.k))

    def _at_rest(self, i: int) -> bool:
        c = self.cores[i]
        if c is None:
            return self.keep_down  # a robot left down on purpose by ``fair_run(restart_all=False)``
        if c.phase is Phase.IDLE and not c.candidate:
            return True
        # The docstring's exception: a round whose decided master is down completes when it returns.
        return self.keep_down and c.phase is Phase.WAITING and c.master >= 0 and not self.up(c.master)

    def calm(self, budget: int) -> bool:
        """A fair schedule for at most ``budget`` inputs: FIFO delivery, masters finish, timers round-robin.

        Returns whether the swarm settled (see :meth:`settled`).
        """
        slots = [(i, t) for i in range(self.k) for t in Timer]
        quiet: set[Hashable] = set()  # global states seen with nothing in flight and no master busy
        for _ in range(budget):
            if self.settled():
                return True
            if self.inflight:
                self.deliver(0)
                continue
            masters = self.masters()
            if masters:
                self.path_ready(masters[0])
                continue
            key = (tuple(self.cores), tuple(frozenset(t) for t in self.timers), self.cursor)
            if key in quiet:
                return False  # the timers go round and round and nothing changes: stuck for good
            quiet.add(key)
            for step in range(len(slots)):
                i, t = slots[(self.cursor + step) % len(slots)]
                if self.up(i) and t in self.timers[i]:
                    self.cursor = (self.cursor + step + 1) % len(slots)
                    self.timeout(i, t)
                    break
            else:
                return self.settled()  # nothing in flight, no timer armed: quiet for good
        return self.settled()

    def fair_run(self, budget: int = FAIR_STEPS, *, restart_all: bool = True) -> bool:
        """Heal, restart everyone (or only as many as it takes to have a majority up), then :meth:`calm`."""
        self.heal()
        self.keep_down = not restart_all
        for i in range(self.k):
            up = sum(self.up(j) for j in range(self.k))
            if not self.up(i) and (restart_all or up < majority(self.k)):
                self.restart(i)
        return self.calm(budget)

    def check_liveness_with_robots_down(self) -> None:
        """The robots still down stay down (a majority is up): every round completes, but one whose master is down."""
        if not self.fair_run(restart_all=False):
            raise Violation("with a minority down for good, the fair schedule did not settle:\n" + self.describe())
        for i, c in enumerate(self.cores):
            if c is not None and c.phase is Phase.WAITING and self.named.get(c.round) != c.master:
                raise Violation(f"robot {i} waits on {c.master} in round {c.round}, not its decided master")

    def check_liveness(self) -> None:
        if not self.fair_run():
            raise Violation("the fair schedule did not settle:\n" + self.describe())
        top = max(self.core(i).round for i in range(self.k))
        for r in range(top):
            if r not in self.ghost_master or r not in self.ghost_path:
                raise Violation(f"round {r} is below the swarm's round {top} but has no master path")
        # Robots that never heard of a round may lag (see the module docstring): a probe round catches them up.
        head = min(i for i in range(self.k) if self.core(i).round == top)
        self.trigger(head)
        if not self.fair_run():
            raise Violation(f"the probe round {top} (robot {head}) did not settle:\n" + self.describe())
        rounds = {self.core(i).round for i in range(self.k)}
        if rounds != {top + 1}:
            raise Violation(f"after the probe round {top} the robots are in rounds {rounds}:\n" + self.describe())

    def describe(self) -> str:
        lines = [f"  robot {i}: {c}" for i, c in enumerate(self.cores)]
        lines += [f"  in flight -> {d}: {_fmt(m)}" for d, m in self.inflight[:20]]
        lines += [f"  timers {i}: {sorted(t.name for t in ts)}" for i, ts in enumerate(self.timers)]
        lines += ["  last steps:", *("    " + s for s in self.log[-60:])]
        return "\n".join(lines)


def _b(ballot: tuple[int, int] | None) -> tuple[int, int]:
    return (-2, -2) if ballot is None else ballot


def _fmt(m: Msg) -> str:
    extra = []
    if m.kind in (Kind.SYNC, Kind.ACK, Kind.NACK, Kind.ACCEPT, Kind.ACCEPTED, Kind.DECIDE):
        extra.append(f"b={m.ballot}")
    if m.master >= 0:
        extra.append(f"m={m.master}")
    if m.extra_ballot != (-1, -1):
        extra.append(f"x={m.extra_ballot}")
    if m.kind is Kind.STATUS:
        extra.append(f"last=({m.last_round},{m.last_master})")
    if m.restarted:
        extra.append("restarted")
    return f"{m.kind.name}[{m.src}->{m.dst} r{m.round} {' '.join(extra)}]"
