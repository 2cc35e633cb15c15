"""Unit tests of :mod:`swarmrt.core.consensus`: the pure core, one input at a time.

The multi-robot scenarios run on the :class:`~harness.swarm.Swarm`
harness (real cores, a scheduled network and the safety checks of the stateful
tests); the message-level behaviour is checked on single cores.
"""

from __future__ import annotations

import itertools
import random

import pytest
from harness.swarm import Swarm
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmrt.core.consensus import (
    NO_BALLOT,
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
    majority,
    priority,
    queue,
)


def sends(effects: tuple[Effect, ...]) -> list[Msg]:
    return [e.msg for e in effects if isinstance(e, Send)]


def decisions(effects: tuple[Effect, ...]) -> list[Decision]:
    return [e for e in effects if isinstance(e, Decision)]


def flush(s: Swarm, limit: int = 1000) -> None:
    """Reliable FIFO delivery until nothing is in flight; masters send their path when asked."""
    for _ in range(limit):
        if s.inflight:
            s.deliver(0)
        elif s.masters():
            s.path_ready(s.masters()[0])
        else:
            return
    raise AssertionError("the network did not go quiet")


def roles(s: Swarm, round_: int) -> dict[int, list[Role]]:
    out: dict[int, list[Role]] = {}
    for i, d in s.decisions:
        if d.round == round_:
            out.setdefault(i, []).append(d.role)
    return out


# ---------------------------------------------------------------------- the queue


def test_queue_and_priorities_rotate_with_the_round() -> None:
    assert queue(0, 3) == (0, 1, 2)
    assert queue(1, 3) == (1, 2, 0)
    assert queue(5, 5) == (0, 1, 2, 3, 4)
    for k in (3, 5):
        for r in range(2 * k):
            q = queue(r, k)
            # the head has the highest priority, and priorities fall along the queue
            assert [priority(i, r, k) for i in q] == list(range(k - 1, -1, -1))
    assert [majority(k) for k in (1, 2, 3, 4, 5)] == [1, 2, 2, 3, 3]


# ---------------------------------------------------------------------- one candidate


@pytest.mark.parametrize("k", [3, 5])
@pytest.mark.parametrize("who", [0, 1, 2])
def test_a_single_candidate_becomes_master_and_the_others_follow_its_path(k: int, who: int) -> None:
    s = Swarm(k)
    assert s.core(0).queue() == queue(0, k)
    s.trigger(who)
    flush(s)
    path = ("path", who, 0)
    assert roles(s, 0)[who] == [Role.MASTER]
    for i in range(k):
        core = s.core(i)
        assert core.round == 1
        assert core.phase is Phase.IDLE
        assert not core.candidate
        assert core.last == (0, who, path)
        assert core.queue() == queue(1, k) == (*range(1, k), 0)  # the head rotated
        if i != who:
            assert roles(s, 0)[i] == [Role.JOINED, Role.FOLLOWER]
    assert [d for i, d in s.decisions if d.role is Role.FOLLOWER] == [Decision(Role.FOLLOWER, 0, who, path)] * (k - 1)
    assert s.core(who).durable.led == 0


def test_consecutive_rounds_rotate_the_head() -> None:
    s = Swarm(3)
    for r in range(6):
        head = s.core(0).queue()[0]
        assert head == r % 3
        s.trigger(head)
        flush(s)
        assert s.ghost_master[r] == head
    assert {s.core(i).round for i in range(3)} == {6}


def test_a_lone_candidate_step_by_step() -> None:
    k = 3
    c0, c1 = Core(me=0, k=k), Core(me=1, k=k)
    c0, out = c0.trigger()
    assert c0.phase is Phase.PREPARING
    assert c0.candidate
    assert c0.ballot == (0, 2)
    assert isinstance(out[0], Persist)
    assert out[0].durable.promised == (0, 2)  # persisted before the SYNC
    (sync,) = sends(out)
    assert sync == Msg(Kind.SYNC, 0, -1, 0, (0, 2))
    assert SetTimer(Timer.RETRY) in out
    c1, out = c1.receive(sync)
    assert c1.phase is Phase.WAITING
    assert c1.waiting_on == 0
    assert c1.durable.promised == (0, 2)
    assert decisions(out) == [Decision(Role.JOINED, 0)]
    (ack,) = sends(out)
    assert ack.kind is Kind.ACK
    assert ack.dst == 0
    assert ack.extra_ballot == NO_BALLOT
    c0, out = c0.receive(ack)  # a majority (0 and 1): propose itself
    assert c0.phase is Phase.PROPOSING
    assert c0.proposal == 0
    (accept,) = sends(out)
    assert accept == Msg(Kind.ACCEPT, 0, -1, 0, (0, 2), 0)
    c1, out = c1.receive(accept)
    assert c1.durable.accepted == ((0, 2), 0)
    (accepted,) = sends(out)
    c0, out = c0.receive(accepted)
    assert c0.phase is Phase.MASTER
    assert decisions(out) == [Decision(Role.MASTER, 0, 0)]
    assert not sends(out)  # the master announces itself with its path
    c0, out = c0.path_ready("p")
    assert c0.round == 1
    assert c0.durable.led == 0
    (path,) = sends(out)
    assert path == Msg(Kind.PATH, 0, -1, 0, master=0, path="p")
    c1, out = c1.receive(path)
    assert c1.round == 1
    assert decisions(out) == [Decision(Role.FOLLOWER, 0, 0, "p")]
    assert SetTimer(Timer.WAIT, on=False) in out


# ---------------------------------------------------------------------- two candidates


@pytest.mark.parametrize("k", [3, 5])
def test_two_candidates_exactly_one_master_in_every_interleaving_of_the_first_messages(k: int) -> None:
    for a, b in itertools.permutations(range(3), 2):
        base = Swarm(k)
        base.trigger(a)
        base.trigger(b)
        first = base.inflight[:4]
        for order in itertools.permutations(first):
            s = Swarm(k)
            s.trigger(a)
            s.trigger(b)
            for item in order:  # these first messages in this order, then the rest FIFO
                s.deliver(s.inflight.index(item))
            flush(s)
            master = s.ghost_master[0]
            assert master in (a, b)
            assert [i for i, d in s.decisions if d.role is Role.MASTER] == [master]
            assert {s.core(i).round for i in range(k)} == {1}
            loser = b if master == a else a
            assert Role.FOLLOWER in roles(s, 0)[loser]


@settings(max_examples=150, deadline=None, derandomize=True)
@given(k=st.sampled_from([3, 5]), candidates=st.sets(st.integers(0, 4), min_size=2), seed=st.integers(0, 2**32))
def test_racing_candidates_under_random_reordering_agree_on_one_master(k: int, candidates: set[int], seed: int) -> None:
    rng = random.Random(seed)
    s = Swarm(k)
    for c in sorted(candidates):
        s.trigger(c % k)
    for _ in range(2000):
        if s.inflight:
            s.deliver(rng.randrange(len(s.inflight)))
        elif s.masters():
            s.path_ready(s.masters()[0])
        else:
            break
    assert len(s.ghost_master) == 1
    assert 0 in s.ghost_master
    assert {s.core(i).round for i in range(k)} == {1}


def test_the_higher_priority_candidate_wins_when_its_sync_arrives_first() -> None:
    s = Swarm(3)
    s.trigger(0)  # head of round 0, ballot (0, 2)
    s.trigger(1)  # ballot (0, 1)
    flush(s)
    assert s.ghost_master == {0: 0}
    assert roles(s, 0)[1] == [Role.LOST, Role.FOLLOWER]


# ---------------------------------------------------------------------- NACK and deference


def test_a_lower_ballot_is_nacked_with_the_promise_and_its_candidate_defers() -> None:
    k = 3
    acceptor = Core(me=2, k=k)
    acceptor, _ = acceptor.receive(Msg(Kind.SYNC, 0, -1, 0, (0, 2)))
    low, out = Core(me=1, k=k).trigger()
    (sync,) = sends(out)
    acceptor, out = acceptor.receive(sync)
    (nack,) = sends(out)
    assert nack == Msg(Kind.NACK, 2, 1, 0, (0, 1), extra_ballot=(0, 2))
    assert acceptor.durable.promised == (0, 2)
    low, out = low.receive(nack)
    assert low.phase is Phase.WAITING
    assert low.waiting_on == 0
    assert low.candidate
    assert decisions(out) == [Decision(Role.LOST, 0)]
    assert SetTimer(Timer.RETRY, on=False) in out
    assert SetTimer(Timer.WAIT) in out
    assert not sends(out)  # it defers: no higher ballot while the owner of (0, 2) is up
    # a NACK of another ballot (an old attempt) is ignored
    same, out = low.receive(nack._replace(ballot=(7, 1)))
    assert same == low
    assert out == ()


def test_a_higher_sync_or_accept_preempts_a_candidate() -> None:
    k = 3
    for kind in (Kind.SYNC, Kind.ACCEPT):
        c, _ = Core(me=1, k=k).trigger()
        c, out = c.receive(Msg(kind, 0, -1, 0, (0, 2), master=0))
        assert c.phase is Phase.WAITING
        assert c.waiting_on == 0
        assert Decision(Role.LOST, 0) in decisions(out)
        assert c.durable.promised == (0, 2)


def test_a_retransmitted_sync_is_acked_again() -> None:
    """The ACK may have been lost: a SYNC equal to the promise gets the same ACK, not silence."""
    c = Core(me=1, k=3)
    sync = Msg(Kind.SYNC, 0, -1, 0, (0, 2))
    c, first = c.receive(sync)
    again, second = c.receive(sync)
    assert again.durable == c.durable
    assert [m for m in sends(second) if m.kind is Kind.ACK] == [m for m in sends(first) if m.kind is Kind.ACK]


def test_an_ack_reports_the_accepted_value_and_the_next_candidate_proposes_it() -> None:
    k = 3
    acc = Core(me=2, k=k)
    acc, _ = acc.receive(Msg(Kind.ACCEPT, 0, -1, 0, (0, 2), master=0))  # 2 accepted (0, 2) -> 0
    cand = Core(me=1, k=k)
    cand, _ = cand.peer_down(0)  # 1 saw 0 go down (before it knew of 0's ballot)
    cand, out = cand.trigger()
    (sync,) = sends(out)
    assert sync.ballot == (0, 1)
    acc, out = acc.receive(sync)
    (nack,) = sends(out)
    assert nack.kind is Kind.NACK
    assert nack.extra_ballot == (0, 2)
    cand, out = cand.receive(nack)  # the ballot it would defer to is 0's, and 0 is down: take over
    assert cand.phase is Phase.PREPARING
    assert cand.ballot is not None
    assert cand.ballot > (0, 2)
    assert not decisions(out)
    (sync2,) = sends(out)
    acc, out = acc.receive(sync2)
    (ack,) = sends(out)
    assert ack.kind is Kind.ACK
    assert ack.extra_ballot == (0, 2)
    assert ack.master == 0
    cand, out = cand.receive(ack)
    assert cand.phase is Phase.PROPOSING
    assert cand.proposal == 0  # the accepted value, not itself
    assert cand.ballot == sync2.ballot
    assert sends(out)[0] == Msg(Kind.ACCEPT, 1, -1, 0, sync2.ballot, 0)


# ---------------------------------------------------------------------- stale rounds and STATUS


def test_a_stale_round_sync_gets_a_status_that_catches_its_sender_up() -> None:
    s = Swarm(3)
    s.trigger(0)
    flush(s)
    done = s.core(1)
    assert done.round == 1
    late, out = Core(me=2, k=3).trigger()  # a robot that missed round 0 entirely
    (sync,) = sends(out)
    done2, out = done.receive(sync)
    assert done2 == done
    (status,) = sends(out)
    assert status.kind is Kind.STATUS
    assert status.dst == 2
    assert status.round == 1
    assert (status.last_round, status.last_master, status.path) == (0, 0, ("path", 0, 0))
    late, out = late.receive(status)
    assert late.round == 1
    assert late.phase is Phase.IDLE
    assert Decision(Role.FOLLOWER, 0, 0, ("path", 0, 0)) in decisions(out)
    # ACKs, NACKs and the like of a completed round are simply dropped
    assert done.receive(Msg(Kind.ACK, 2, 1, 0, (0, 0))) == (done, ())


def test_traffic_of_a_later_round_moves_a_robot_on() -> None:
    c = Core(me=2, k=3)
    c, out = c.receive(Msg(Kind.SYNC, 1, -1, 1, (0, 2)))
    assert c.round == 1
    assert c.phase is Phase.WAITING
    assert c.waiting_on == 1
    assert Decision(Role.JOINED, 1) in decisions(out)


# ---------------------------------------------------------------------- restarts


def test_a_restarted_robot_keeps_its_durable_promise() -> None:
    c = Core(me=2, k=3)
    c, out = c.receive(Msg(Kind.SYNC, 0, -1, 0, (0, 2)))
    persisted = [e.durable for e in out if isinstance(e, Persist)][-1]
    assert persisted == c.durable
    assert persisted.promised == (0, 2)
    r, out = Core.restart(2, 3, persisted)
    assert r.durable == persisted
    assert r.phase is Phase.RESYNCING
    assert r.round == 0
    assert sends(out) == [Msg(Kind.RESYNC, 2, -1, 0, restarted=True)]
    assert SetTimer(Timer.RESYNC) in out
    # still an acceptor while resyncing: the old promise refuses a lower ballot
    r2, out = r.receive(Msg(Kind.SYNC, 1, -1, 0, (0, 1)))
    assert [m.kind for m in sends(out)] == [Kind.NACK]
    assert sends(out)[0].extra_ballot == (0, 2)
    assert r2.phase is Phase.RESYNCING


def test_a_restarted_robot_resyncs_the_round_from_a_majority() -> None:
    s = Swarm(5)
    s.crash(4)
    for r in range(3):
        s.trigger(r)
        flush(s)
    assert {s.core(i).round for i in range(4)} == {3}
    s.restart(4)
    assert s.core(4).round == 0
    assert s.core(4).phase is Phase.RESYNCING
    flush(s)
    c = s.core(4)
    assert c.round == 3
    assert c.phase is Phase.IDLE
    assert c.queue() == queue(3, 5)
    assert c.last == (2, 2, ("path", 2, 2))


def test_a_resyncing_robot_waits_for_a_majority_of_answers() -> None:
    r, _ = Core.restart(0, 5, Durable())
    status = Msg(Kind.STATUS, 1, 0, 4, last_round=3, last_master=3, path="p")
    r, _ = r.receive(status)
    assert r.phase is Phase.RESYNCING
    assert r.round == 4  # one answer (plus itself) is no majority of 5
    r, out = r.receive(status._replace(src=2))
    assert r.phase is Phase.IDLE
    assert r.round == 4
    assert SetTimer(Timer.RESYNC, on=False) in out


def test_a_robot_that_joined_a_round_while_resyncing_waits_on_its_path_and_looks_it_up() -> None:
    """Found by the async checker (k=2, loss, crash): the restarted follower's core went IDLE in the
    round its FSM follows, so a lost PATH was never looked up."""
    r, _ = Core.restart(1, 2, Durable())
    r, out = r.receive(Msg(Kind.ACCEPT, 0, -1, 0, (0, 1), 0))  # phase 2 of robot 0's ballot, while resyncing
    assert r.phase is Phase.RESYNCING
    assert r.waiting_on == 0
    assert [m.kind for m in sends(out)] == [Kind.ACCEPTED]
    assert Decision(Role.JOINED, 0) in decisions(out)
    r, out = r.receive(Msg(Kind.STATUS, 0, 1, 0))  # robot 0 has not decided yet: a majority of 2 answered
    assert r.phase is Phase.WAITING
    assert r.waiting_on == 0
    assert r.round == 0
    assert SetTimer(Timer.WAIT) in out
    assert SetTimer(Timer.RESYNC, on=False) in out
    r, out = r.timeout(Timer.WAIT)  # the PATH was lost: look it up
    assert sends(out) == [Msg(Kind.RESYNC, 1, -1, 0, master=-1)]
    done = Msg(Kind.STATUS, 0, 1, 1, last_round=0, last_master=0, path="p")  # robot 0 completed round 0
    r, out = r.receive(done)
    assert r.round == 1
    assert r.last == (0, 0, "p")
    assert any(d.role is Role.FOLLOWER and d.path == "p" for d in decisions(out))


def test_a_restarted_master_resumes_when_the_swarm_still_waits_for_its_path() -> None:
    s = Swarm(3)
    s.trigger(0)
    while s.inflight:
        s.deliver(0)
    assert s.core(0).phase is Phase.MASTER
    s.crash(0)
    s.restart(0)
    flush(s)
    # the takeover ballots of 1 and 2 beat 0's (LOST), but their phase 1 finds 0 chosen: 0 leads again
    mine = [d.role for i, d in s.decisions if i == 0]
    assert mine[0] is Role.MASTER
    assert mine[-1] is Role.MASTER
    assert Role.FOLLOWER not in mine
    assert s.ghost_path == {0: ("path", 0, 0)}
    assert {s.core(i).round for i in range(3)} == {1}


def test_a_restarted_master_resumes_on_a_status_naming_it() -> None:
    record = Durable(round=0, promised=(0, 2), accepted=((0, 2), 0))
    r, _ = Core.restart(0, 3, record)
    assert r.candidate  # its own ballot is its promise: it stands again once resynchronised
    r, out = r.receive(Msg(Kind.STATUS, 1, 0, 0, master=0))
    assert r.phase is Phase.MASTER
    assert decisions(out) == [Decision(Role.MASTER, 0, 0)]
    assert SetTimer(Timer.RESYNC, on=False) in out
    # once it sent that round's path it restarts after it, with the path to relay, and never leads it again
    led = Durable(round=0, promised=(0, 2), accepted=((0, 2), 0), led=0, path="p")
    r, _ = Core.restart(0, 3, led)
    assert r.round == 1
    assert r.last == (0, 0, "p")
    assert not r.candidate
    r, out = r.receive(Msg(Kind.RESYNC, 1, -1, 0, master=0))
    (status,) = sends(out)
    assert (status.round, status.last_round, status.last_master, status.path) == (1, 0, 0, "p")


def test_a_lookup_names_the_master_and_teaches_it_to_whoever_lacks_it() -> None:
    waiting = Core(me=1, k=3)
    waiting, _ = waiting.receive(Msg(Kind.DECIDE, 2, -1, 0, (1, 0), master=0))
    same, out = waiting.timeout(Timer.WAIT)
    assert same == waiting
    assert SetTimer(Timer.WAIT) in out
    (lookup,) = sends(out)
    assert lookup == Msg(Kind.RESYNC, 1, -1, 0, master=0)
    master, out = Core(me=0, k=3).receive(lookup)  # 0 never heard that it won
    assert master.phase is Phase.MASTER
    assert decisions(out) == [Decision(Role.MASTER, 0, 0)]
    other, out = Core(me=2, k=3).receive(lookup)
    assert other.phase is Phase.WAITING
    assert other.master == 0
    assert decisions(out) == [Decision(Role.JOINED, 0, 0)]


def test_a_master_that_sent_its_path_restarts_after_that_round_and_relays_it() -> None:
    s = Swarm(3)
    s.trigger(0)
    while s.inflight:
        s.deliver(0)
    s.partition(frozenset({0}))
    s.path_ready(0)  # the PATH is cut off
    s.crash(0)
    s.heal()
    s.restart(0)
    assert s.core(0).round == 1
    assert s.core(0).last == (0, 0, ("path", 0, 0))
    assert s.fair_run()
    assert {s.core(i).round for i in range(3)} == {1}
    assert [d.role for i, d in s.decisions if i == 0] == [Role.MASTER]  # never master twice


# ---------------------------------------------------------------------- takeover


def test_takeover_when_the_awaited_candidate_is_seen_down() -> None:
    c = Core(me=1, k=3)
    c, _ = c.receive(Msg(Kind.SYNC, 0, -1, 0, (0, 2)))
    assert c.waiting_on == 0
    same, out = c.peer_down(2)  # not the one we wait on
    assert out == ()
    assert same.down == frozenset({2})
    c, out = same.peer_down(0)
    assert c.phase is Phase.PREPARING
    assert c.candidate
    assert c.ballot == (1, 1)
    assert [m.kind for m in sends(out)] == [Kind.SYNC]
    assert sends(out)[0].ballot == (1, 1)
    assert c.down == frozenset({0, 2})
    c, _ = c.peer_up(0)
    assert c.down == frozenset({2})


def test_no_takeover_once_the_master_is_known() -> None:
    c = Core(me=1, k=3)
    c, _ = c.receive(Msg(Kind.DECIDE, 2, -1, 0, (0, 0), master=0))
    assert c.master == 0
    assert c.phase is Phase.WAITING
    c2, out = c.peer_down(0)
    assert out == ()
    assert c2.phase is Phase.WAITING
    assert c2.master == 0


def test_takeover_elects_the_value_already_chosen() -> None:
    s = Swarm(3)
    s.trigger(0)
    while s.core(0).phase is not Phase.MASTER:
        s.deliver(0)
    s.crash(0)  # 1 and 2 accepted 0 but do not know it was chosen: they take over
    assert any(s.core(i).phase is Phase.PREPARING for i in (1, 2))
    flush(s)
    assert s.named[0] == 0
    assert all(s.core(i).phase is Phase.WAITING and s.core(i).master == 0 for i in (1, 2))
    s.restart(0)  # the docstring: a round whose master is down completes when it returns
    flush(s)
    assert {s.core(i).round for i in range(3)} == {1}


# ---------------------------------------------------------------------- purity


def _script(seed: int) -> list[tuple[int, tuple[Core, tuple[Effect, ...]]]]:
    s = Swarm(5)
    rng = random.Random(seed)
    trace: list[tuple[int, tuple[Core, tuple[Effect, ...]]]] = []
    for step in range(300):
        if step % 40 == 0:
            s.trigger(rng.randrange(5))
        if s.masters():
            s.path_ready(s.masters()[0])
        elif s.inflight:
            n = rng.randrange(len(s.inflight))
            dst, msg = s.inflight[n]
            before = s.core(dst)
            s.deliver(n)
            trace.append((dst, (before, before.receive(msg)[1])))
        elif s.armed():
            s.timeout(*s.armed()[0])
    return trace


def test_the_same_inputs_give_equal_cores_and_effects() -> None:
    """No I/O, clock or randomness inside: a replayed input sequence gives the same values."""
    first, again = _script(7), _script(7)
    assert len(first) > 50
    assert first == again
    for _, (core, _effects) in first:
        for m in (Msg(Kind.SYNC, (core.me + 1) % 5, -1, core.round, (9, 0)), Msg(Kind.RESYNC, 0, -1, 0)):
            assert core.receive(m) == core.receive(m)
        for t in Timer:
            assert core.timeout(t) == core.timeout(t)


def test_core_is_an_immutable_hashable_value() -> None:
    a, _ = Core(me=0, k=3).trigger()
    b, _ = Core(me=0, k=3).trigger()
    assert a == b
    assert hash(a) == hash(b)
    assert len({a, b, Core(me=0, k=3)}) == 2
    with pytest.raises(AttributeError):
        a.round = 5  # type: ignore[misc]
    c, _ = a.receive(Msg(Kind.ACK, 1, 0, 0, (0, 2)))
    assert a == b  # the input did not touch the old value
    assert c != a
    assert hash(c) is not None
    assert hash(Durable(promised=(0, 1), accepted=((0, 1), 2))) is not None


def test_messages_not_for_this_robot_are_ignored() -> None:
    c = Core(me=1, k=3)
    for m in (
        Msg(Kind.SYNC, 1, -1, 0, (0, 2)),  # from itself
        Msg(Kind.SYNC, 0, 2, 0, (0, 2)),  # for robot 2
        Msg(Kind.SYNC, 7, -1, 0, (0, 2)),  # not a robot of this swarm
    ):
        assert c.receive(m) == (c, ())


def test_a_follower_keeps_the_round_it_completed_across_a_restart() -> None:
    # Robot 1 follows round 0 (robot 0 leads) while robot 2 hears nothing of it; robot 1 crashes and
    # restarts, and the first answer it gets is robot 2's, still in round 0.  The round it completed
    # is durable, so it resumes in round 1: its view of the queue does not go back.
    c = Core(me=1, k=3)
    c, _ = c.receive(Msg(Kind.SYNC, 0, -1, 0, (0, 2)))
    c, _ = c.receive(Msg(Kind.DECIDE, 0, -1, 0, (0, 2), master=0))
    c, out = c.receive(Msg(Kind.PATH, 0, -1, 0, master=0, path=("p", 0)))
    assert c.round == 1
    assert Decision(Role.FOLLOWER, 0, 0, ("p", 0)) in out
    saved = [e.durable for e in out if isinstance(e, Persist)]
    assert saved
    assert saved[-1].round == 1
    assert saved[-1].promised is None
    assert saved[-1] == c.durable
    r, _ = Core.restart(1, 3, saved[-1])
    assert r.round == 1
    assert r.phase is Phase.RESYNCING
    lagging = Msg(Kind.STATUS, 2, 1, 0, master=-1, last_round=-1, last_master=-1)
    r, _ = r.receive(lagging)
    assert r.round == 1
    assert r.phase is Phase.IDLE


def test_an_accepted_sent_to_a_robots_last_life_counts_once_it_proposes_that_ballot_again() -> None:
    """A restarted candidate stands again with its promised ballot: an ACCEPTED of it is not stale."""
    c, _ = Core(me=2, k=3).trigger()
    ballot = c.ballot
    assert ballot is not None
    c, _ = c.receive(Msg(Kind.ACK, 0, 2, 0, ballot))  # a majority of promises: it proposes itself, then crashes
    assert c.phase is Phase.PROPOSING
    assert c.proposal == 2
    accepted = Msg(Kind.ACCEPTED, 0, 2, 0, ballot, 2)  # robot 0 accepts; its answer reaches the next life
    c, _ = Core.restart(2, 3, c.durable)
    c, _ = c.receive(Msg(Kind.STATUS, 0, 2, 0))  # resynchronised: it stands again, with the same ballot
    assert c.phase is Phase.PREPARING
    assert c.ballot == ballot
    assert not c.ignores(accepted)  # the checker must keep it: it counts later
    c, _ = c.receive(Msg(Kind.ACK, 1, 2, 0, ballot))
    assert c.phase is Phase.PROPOSING
    assert c.proposal == 2
    c, out = c.receive(accepted)
    assert c.phase is Phase.MASTER
    assert Decision(Role.MASTER, 0, 2) in out
