"""Stateful property tests of :mod:`swarmrt.core.consensus`: k real cores under an adversarial network.

A :class:`Swarm` runs k REAL :class:`~swarmrt.core.consensus.Core` values and plays the
network, the failure detector and the robots' path finders: every message a core
sends is put in flight per receiver, and any in-flight message can be delivered
(in any order), duplicated or lost; robots crash (only the persisted durable
record survives, messages to them are dropped, the others get ``peer_down``) and
restart (also at once: ``reboot``); the swarm splits into two sides (messages
across are dropped, both sides see the other as down) and heals; robots trigger,
masters finish their path (``path_ready`` with ``("path", me, round)``), timers
fire (also ones the core did not ask for); ``calm`` is a short spell of fair
weather so that rounds complete between faults.  The hypothesis state machine
:class:`ConsensusMachine` drives it through random schedules of 3 or 5 robots,
some of which may trigger at once from the start.

Checked after EVERY input of every core (``Swarm._check``, plus the machine's
``@invariant``):

* one master per round: no two robots ever get a ``MASTER`` decision for the same
  round (a ghost ``round -> master`` survives crashes), and every decision that
  names a master (``MASTER``, ``LOST``/``JOINED`` with a master, ``FOLLOWER``)
  names the same one;
* followers follow their master: a ``FOLLOWER`` decision's master is the round's
  ghost master and its path is the path that master sent (a ``PATH`` send, which
  only the ghost master may emit, once per round's path); a master is never
  (re-)elected for a round whose path it already sent;
* no round is skipped globally: a robot in round r >= 1 implies round r - 1's
  master sent its path;
* durability: the core's durable record is always the last one it persisted
  (``Persist`` effects), which is all a crash keeps;
* monotonicity: within one life a robot's ``round`` never decreases.  Across a
  restart it *can* decrease -- the core restarts at its durable round (or just
  after the round it led), which lags the rounds it completed as a follower
  without ever promising in them (a robot only writes its record when it acts as
  an acceptor or candidate) -- and that is harmless: it only answers as an
  acceptor for rounds whose record it still has, and STATUS from a majority
  moves it forward.  What must never decrease, even across crashes, is the
  durable record itself: its round, its ``led``, and within one round its promise
  and the ballot of its accepted value (Paxos' acceptor invariant).  The
  restarted core is checked to start no lower than its durable round;
* what a core says it ignores (``Core.ignores``: the checker drops such messages
  at once) changes nothing when it arrives, and stays ignored for the rest of
  that life: every message sent to the robot is looked at after each of its inputs;
* tidiness: a field that means nothing in the core's phase is at its default
  there (``Core``'s docstring), so equal situations give equal cores.

Liveness (the machine's ``teardown``): after the random schedule the network is
made fair -- heal, restart every crashed robot, then deliver every message in
FIFO order, let every master finish its path and fire armed timers round-robin,
for at most ``FAIR_STEPS`` inputs.  It must settle: no robot resyncing, none in
a round (candidate, waiting or master) and every round below the highest has a
master that sent its path.  The fairness assumption is restricted in one way,
on purpose: messages lost *before* the fair phase stay lost, and the protocol
has no anti-entropy for a robot that never heard of a round (it is IDLE and sets
no timer), so such a robot may still sit in an earlier round.  That is by design
-- it joins the swarm's round with the next round's first message -- and the
test checks exactly that: a probe round is triggered at the swarm's head round
and after a second fair phase all robots must be in the same round.  Crashed
masters are not a restriction here, since the fair phase restarts everybody (the
docstring: a round whose decided master is down completes when it returns).

A second fair phase, on a copy of the same final state, checks the docstring's
claim for robots that stay down: the crashed robots stay crashed (as long as a
majority is up; else just enough restart), and the swarm must still settle,
except that a robot may wait for the path of a decided master that is down.

The broken :class:`~swarmrt.core.consensus.Variant` s are run through the same machine
(safety checks only) and must be caught with two masters; each also has a
directed, minimal schedule.  The regression tests at the end are the schedules on
which the protocol as first written failed; each names its fix.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import pytest
from harness.swarm import Swarm, Violation
from hypothesis import HealthCheck, settings
from hypothesis import Phase as HPhase
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from swarmrt.core.consensus import (
    Kind,
    Phase,
    Role,
    Timer,
    Variant,
)

# ---------------------------------------------------------------------- the hypothesis state machine

ROBOT = st.integers(0, 4)  # reduced modulo k
PICK = st.integers(0, 63)  # an index into the current candidates (messages, robots, timers), modulo their number


def _inflight(self: ConsensusMachine) -> bool:
    return self.swarm is not None and bool(self.swarm.inflight)


def _armed(self: ConsensusMachine) -> bool:
    return self.swarm is not None and bool(self.swarm.armed())


def _masters(self: ConsensusMachine) -> bool:
    return self.swarm is not None and bool(self.swarm.masters())


def _inflight_faults(self: ConsensusMachine) -> bool:
    return self.faults and _inflight(self)


def _some_up(self: ConsensusMachine) -> bool:
    return self.faults and self.swarm is not None and any(self.swarm.up(i) for i in range(self.swarm.k))


def _some_down(self: ConsensusMachine) -> bool:
    return self.faults and self.swarm is not None and not all(self.swarm.up(i) for i in range(self.swarm.k))


class ConsensusMachine(RuleBasedStateMachine):
    """Random schedules of a swarm of 3 or 5 robots; every rule is one adversary's move."""

    variant = Variant.CORRECT
    strict = True  # also check the auxiliary invariants
    liveness = True  # run the fair phases at the end
    faults = True  # crashes, restarts, partitions, loss and duplication (else only reordering)

    def __init__(self) -> None:
        super().__init__()
        self.swarm: Swarm | None = None
        self.failed = False

    def _run(self, f: Callable[..., object], *args: Any) -> None:
        try:
            f(*args)
        except BaseException:
            self.failed = True
            raise

    @property
    def s(self) -> Swarm:
        assert self.swarm is not None
        return self.swarm

    @initialize(k=st.sampled_from([3, 5]), racers=st.lists(ROBOT, max_size=3))
    def init(self, k: int, racers: list[int]) -> None:
        """A swarm of k robots, some of which trigger at once (candidates racing from the start)."""
        self.swarm = Swarm(k, self.variant, strict=self.strict)
        for i in racers:
            self._run(self.swarm.trigger, i % k)

    @rule(i=ROBOT)
    def trigger(self, i: int) -> None:
        self._run(self.s.trigger, i % self.s.k)

    @precondition(_inflight)
    @rule(n=PICK)
    def deliver(self, n: int) -> None:
        """Any message in flight: the network reorders."""
        self._run(self.s.deliver, n % len(self.s.inflight))

    @precondition(_inflight)
    @rule(count=st.integers(1, 12))
    def deliver_oldest(self, count: int) -> None:
        """A burst of in-order delivery, so that rounds get somewhere between the faults."""
        for _ in range(count):
            if self.s.inflight:
                self._run(self.s.deliver, 0)

    @rule(steps=st.integers(1, 60))
    def calm(self, steps: int) -> None:
        """A spell of fair weather (no heal, no restart): lets rounds complete between the faults."""
        self._run(self.s.calm, steps)

    @precondition(_inflight_faults)
    @rule(n=PICK)
    def duplicate(self, n: int) -> None:
        self._run(lambda: self.s.deliver(n % len(self.s.inflight), keep=True))

    @precondition(_inflight_faults)
    @rule(n=PICK)
    def lose(self, n: int) -> None:
        self._run(self.s.lose, n % len(self.s.inflight))

    @precondition(_armed)
    @rule(n=PICK)
    def timeout(self, n: int) -> None:
        armed = self.s.armed()
        self._run(self.s.timeout, *armed[n % len(armed)])

    @rule(i=ROBOT, timer=st.sampled_from(Timer))
    def spurious_timeout(self, i: int, timer: Timer) -> None:
        """A timer firing that the core did not (or no longer) ask for: it must be harmless."""
        self._run(self.s.timeout, i % self.s.k, timer)

    @precondition(_masters)
    @rule(n=PICK)
    def path_ready(self, n: int) -> None:
        masters = self.s.masters()
        self._run(self.s.path_ready, masters[n % len(masters)])

    @precondition(_some_up)
    @rule(n=PICK)
    def crash(self, n: int) -> None:
        up = [i for i in range(self.s.k) if self.s.up(i)]
        self._run(self.s.crash, up[n % len(up)])

    @precondition(_some_up)
    @rule(n=PICK)
    def reboot(self, n: int) -> None:
        """A crash and an immediate restart: only the durable record carries over."""
        up = [i for i in range(self.s.k) if self.s.up(i)]
        self._run(self.s.crash, up[n % len(up)])
        self._run(self.s.restart, up[n % len(up)])

    @precondition(_some_down)
    @rule(n=PICK)
    def restart(self, n: int) -> None:
        down = [i for i in range(self.s.k) if not self.s.up(i)]
        self._run(self.s.restart, down[n % len(down)])

    @precondition(lambda self: self.faults and self.swarm is not None and self.swarm.side is None)
    @rule(mask=st.integers(1, 30))
    def partition(self, mask: int) -> None:
        self._run(self.s.partition, frozenset(i for i in range(self.s.k) if mask >> i & 1))

    @precondition(lambda self: self.swarm is not None and self.swarm.side is not None)
    @rule()
    def heal(self) -> None:
        self._run(self.s.heal)

    @invariant()
    def one_master_per_round(self) -> None:
        if self.swarm is not None:
            self._run(self.swarm.check_global)

    def teardown(self) -> None:
        if self.swarm is None or self.failed or not self.liveness:
            return
        copy.deepcopy(self.swarm).check_liveness_with_robots_down()
        self.swarm.check_liveness()


SETTINGS = settings(
    max_examples=1000,
    stateful_step_count=50,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

TestConsensus = ConsensusMachine.TestCase
TestConsensus.settings = SETTINGS


# ---------------------------------------------------------------------- the broken variants are caught

VARIANT_SETTINGS = settings(
    max_examples=10_000,  # amnesia needs about 1,100-2,000 of them (since followers keep their round durably)
    stateful_step_count=50,
    deadline=None,
    derandomize=True,
    database=None,
    report_multiple_bugs=False,
    phases=[HPhase.generate],  # finding one is the point; a shrunk one is in the directed tests below
    suppress_health_check=list(HealthCheck),
)


def _broken(variant: Variant) -> type[ConsensusMachine]:
    return type(
        f"Machine_{variant.name}",
        (ConsensusMachine,),
        {"variant": variant, "strict": False, "liveness": False},
    )


@pytest.mark.parametrize("variant", [Variant.ACK_TWICE, Variant.AMNESIA, Variant.IGNORE_ACCEPTED, Variant.MINORITY])
def test_random_schedules_find_the_broken_variant(variant: Variant) -> None:
    with pytest.raises(Violation, match="two masters"):
        run_state_machine_as_test(_broken(variant), settings=VARIANT_SETTINGS)


# ---------------------------------------------------------------------- directed schedules


def _at(s: Swarm, kind: Kind, src: int, dst: int) -> int:
    for n, (d, m) in enumerate(s.inflight):
        if m.kind is kind and m.src == src and d == dst:
            return n
    raise LookupError(f"no {kind.name} {src} -> {dst} in flight")


def _deliver(s: Swarm, *hops: tuple[Kind, int, int]) -> None:
    for kind, src, dst in hops:
        s.deliver(_at(s, kind, src, dst))


def _lose(s: Swarm, kind: Kind, src: int, dst: int) -> None:
    s.lose(_at(s, kind, src, dst))


def _until_quiet(s: Swarm) -> None:
    while s.inflight:
        s.deliver(0)


SYNC, ACK, ACCEPT, ACCEPTED, DECIDE = Kind.SYNC, Kind.ACK, Kind.ACCEPT, Kind.ACCEPTED, Kind.DECIDE


def test_ack_twice_elects_two_masters() -> None:
    """2 promises (0, 1) after (0, 2): both candidates get a majority with it, nothing accepted yet."""
    s = Swarm(3, Variant.ACK_TWICE, strict=False)
    s.trigger(0)
    s.trigger(1)
    _deliver(s, (SYNC, 0, 2), (SYNC, 1, 2), (ACK, 2, 0), (ACK, 2, 1), (ACCEPT, 0, 2), (ACCEPT, 1, 2), (ACCEPTED, 2, 0))
    assert s.ghost_master == {0: 0}
    with pytest.raises(Violation, match="two masters in round 0: 0 and 1"):
        _deliver(s, (ACCEPTED, 2, 1))


def test_amnesia_elects_two_masters() -> None:
    """1 accepted 0 as master, forgets it on restart, and lets 2 win with 1's empty ACK."""
    s = Swarm(3, Variant.AMNESIA, strict=False)
    s.trigger(0)
    _deliver(s, (SYNC, 0, 1), (ACK, 1, 0), (ACCEPT, 0, 1), (ACCEPTED, 1, 0))
    assert s.ghost_master == {0: 0}
    s.crash(1)
    s.restart(1)
    _deliver(s, (Kind.RESYNC, 1, 2), (Kind.STATUS, 2, 1))  # 2 knows nothing yet: 1 settles in round 0
    s.trigger(2)
    _deliver(s, (SYNC, 2, 1), (ACK, 1, 2), (ACCEPT, 2, 1))
    with pytest.raises(Violation, match="two masters in round 0: 0 and 2"):
        _deliver(s, (ACCEPTED, 1, 2))


def test_amnesia_is_safe_without_the_variant() -> None:
    """The same schedule with the durable record kept: 1 still refuses 2's lower ballot, and 2 defers to 0."""
    s = Swarm(3)
    s.trigger(0)
    _deliver(s, (SYNC, 0, 1), (ACK, 1, 0), (ACCEPT, 0, 1), (ACCEPTED, 1, 0))
    s.crash(1)
    s.restart(1)
    assert s.core(1).durable.accepted == ((0, 2), 0)
    _deliver(s, (Kind.RESYNC, 1, 2), (Kind.STATUS, 2, 1))
    s.trigger(2)
    _deliver(s, (SYNC, 2, 1), (Kind.NACK, 1, 2))
    assert s.core(2).phase is Phase.WAITING
    assert s.core(2).waiting_on == 0
    assert s.fair_run()
    assert s.ghost_master == {0: 0}
    assert {s.core(i).round for i in range(3)} == {1}


def test_ignore_accepted_elects_two_masters() -> None:
    """0 is master; 1 and 2 saw it go down before they knew, take over, and 1 proposes itself anyway."""
    s = Swarm(3, Variant.IGNORE_ACCEPTED, strict=False)
    s.trigger(0)
    _deliver(s, (SYNC, 0, 1), (SYNC, 0, 2), (ACK, 1, 0), (ACCEPT, 0, 1), (ACCEPT, 0, 2), (ACCEPTED, 1, 0))
    assert s.ghost_master == {0: 0}
    s.crash(0)
    _deliver(s, (SYNC, 1, 2), (ACK, 2, 1), (ACCEPT, 1, 2))
    with pytest.raises(Violation, match="two masters in round 0: 0 and 1"):
        _deliver(s, (ACCEPTED, 2, 1))


def test_minority_elects_two_masters() -> None:
    """With a quorum of k // 2 = 1 of 3, every candidate decides on its own vote."""
    s = Swarm(3, Variant.MINORITY, strict=False)
    s.trigger(0)
    with pytest.raises(Violation, match="two masters in round 0: 0 and 1"):
        s.trigger(1)
    s5 = Swarm(5, Variant.MINORITY, strict=False)  # 2 of 5: two disjoint pairs
    s5.trigger(0)
    s5.trigger(1)
    _deliver(s5, (SYNC, 0, 2), (SYNC, 1, 3), (ACK, 2, 0), (ACK, 3, 1), (ACCEPT, 0, 2), (ACCEPT, 1, 3))
    _deliver(s5, (ACCEPTED, 2, 0))
    with pytest.raises(Violation, match="two masters in round 0: 0 and 1"):
        _deliver(s5, (ACCEPTED, 3, 1))


# Regressions: schedules on which the protocol as first written failed its liveness property.


def test_regression_a_restarted_candidate_stands_again() -> None:
    """0 triggers and crashes with its SYNC in flight; 1 and 2 promise it after the peer_down.

    Before the fix 0 came back as a non-candidate: everybody waited on a ballot nobody ran.
    """
    s = Swarm(3)
    s.trigger(0)
    s.crash(0)
    s.restart(0)
    assert s.core(0).candidate
    s.check_liveness()


def test_regression_a_retransmitted_sync_is_answered() -> None:
    """1's ACK to 0 is lost and 2 is down: 0 retransmits SYNC to 1, which used to stay silent."""
    s = Swarm(3)
    s.crash(2)
    s.trigger(0)
    _deliver(s, (SYNC, 0, 1))
    _lose(s, ACK, 1, 0)
    s.timeout(0, Timer.RETRY)
    _deliver(s, (SYNC, 0, 1), (ACK, 1, 0))
    assert s.core(0).phase is Phase.PROPOSING
    s.check_liveness_with_robots_down()


def test_regression_a_master_that_sent_its_path_relays_it_after_a_restart() -> None:
    """0 is master, sends its path into a partition and crashes.

    Before the fix 0 restarted in round 0, refused to lead it again (it had: ``led``) and had no
    path to give: 1 and 2 waited forever.  Now the path is durable and 0 restarts in round 1.
    """
    s = Swarm(3)
    s.trigger(0)
    _until_quiet(s)
    assert s.core(0).phase is Phase.MASTER
    s.partition(frozenset({0}))
    s.path_ready(0)
    s.crash(0)
    s.heal()
    s.check_liveness()
    assert [d.role for i, d in s.decisions if i == 0 and d.round == 0] == [Role.MASTER]


def test_regression_the_decided_master_learns_it_from_a_lookup() -> None:
    """1 takes 0's accepted value with a higher ballot; the ACCEPT and the DECIDE to 0 are lost.

    0, restarted and idle, never learnt that it was the master while 1 and 2 waited for its path;
    now the waiting robots' lookups name the master they know.
    """
    s = Swarm(3)
    s.trigger(0)
    _deliver(s, (SYNC, 0, 1), (SYNC, 0, 2), (ACK, 1, 0), (ACK, 2, 0), (ACCEPT, 0, 1))
    _lose(s, ACCEPT, 0, 2)
    s.trigger(1)  # 1 stands too: its ballot (1, 1) beats (0, 2)
    _deliver(s, (SYNC, 1, 0))
    s.crash(0)
    s.restart(0)
    while any(m.kind in (Kind.RESYNC, Kind.STATUS) for _, m in s.inflight):
        s.deliver(next(n for n, (_, m) in enumerate(s.inflight) if m.kind in (Kind.RESYNC, Kind.STATUS)))
    assert s.core(0).phase is Phase.IDLE
    assert not s.core(0).candidate
    _deliver(s, (SYNC, 1, 2), (ACK, 0, 1))
    assert s.core(1).proposal == 0
    _lose(s, ACCEPT, 1, 0)
    _deliver(s, (ACCEPT, 1, 2), (ACCEPTED, 2, 1))
    _lose(s, DECIDE, 1, 0)
    s.check_liveness()
    assert s.ghost_master[0] == 0


def test_regression_a_late_sync_from_a_robot_seen_down_is_taken_over() -> None:
    """0's SYNC reaches 1 after 1 saw 0 go down: 1 used to wait on 0 for good, with a majority up."""
    s = Swarm(3)
    s.trigger(0)
    s.crash(0)
    _deliver(s, (SYNC, 0, 1))
    assert s.core(1).phase is Phase.PREPARING
    s.check_liveness_with_robots_down()
    assert s.ghost_master == {0: 1}


def test_regression_a_nack_naming_a_robot_seen_down_is_taken_over() -> None:
    """1 is NACKed with the ballot of 0, which it saw go down: it takes over instead of deferring.

    2 promised 0's ballot and was down itself when 0 crashed, so nobody took over for 0.
    """
    s = Swarm(3)
    s.trigger(0)
    _deliver(s, (SYNC, 0, 2))
    s.crash(2)
    s.crash(0)
    s.restart(2)
    s.trigger(1)
    _deliver(s, (SYNC, 1, 2), (Kind.NACK, 2, 1))
    taker = s.core(1)
    assert taker.phase is Phase.PREPARING
    assert taker.ballot is not None
    assert taker.ballot > (0, 2)
    s.check_liveness_with_robots_down()
