"""Held consensus rounds (a consensus block with a ``release``): the core's rules, the executor's moves, the spec key.

A held round lasts until its master releases it: the master's ``PATH`` leaves it
holding, a follower that gets the path keeps the round's record and waits, and
only the master's release (a ``STATUS`` to all) completes the round anywhere.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmrt.core.consensus import Core, Decision, Durable, Kind, Msg, Persist, Phase, Role, Send, Timer
from swarmrt.core.errors import SpecError
from swarmrt.core.executor import Executor
from swarmrt.core.spec import load_spec, parse_spec

ROOT = Path(__file__).resolve().parent.parent
DOCK = ROOT / "robots" / "specs" / "examples" / "charging_dock.repaired.yaml"


def _decided(k: int = 3) -> tuple[Core, Core, Msg]:
    """Robot 0 master of round 0 (robot 1 accepted it), and robot 1: both cores, and robot 0's ACCEPT."""
    c0 = Core(me=0, k=k, hold=True)
    c1 = Core(me=1, k=k, hold=True)
    c0, out = c0.trigger()
    sync = next(e.msg for e in out if isinstance(e, Send))
    c1, out = c1.receive(sync)
    ack = next(e.msg for e in out if isinstance(e, Send) and e.msg.kind is Kind.ACK)
    c0, out = c0.receive(ack)
    accept = next(e.msg for e in out if isinstance(e, Send) and e.msg.kind is Kind.ACCEPT)
    c1, out = c1.receive(accept)
    accepted = next(e.msg for e in out if isinstance(e, Send) and e.msg.kind is Kind.ACCEPTED)
    c0, out = c0.receive(accepted)
    assert c0.phase is Phase.MASTER
    assert any(isinstance(e, Decision) and e.role is Role.MASTER for e in out)
    return c0, c1, accept


def test_the_path_leaves_the_master_holding_and_the_follower_waiting_in_the_same_round() -> None:
    c0, c1, _ = _decided()
    c0, out = c0.path_ready("p")
    path = next(e.msg for e in out if isinstance(e, Send))
    assert c0.phase is Phase.HOLDING
    assert c0.round == 0
    assert c0.durable.led == 0 == c0.durable.round
    c1, out = c1.receive(path)
    assert c1.phase is Phase.FOLLOWING
    assert c1.round == 0
    assert c1.master == 0
    assert [e.role for e in out if isinstance(e, Decision)] == [Role.FOLLOWER]
    assert not any(isinstance(e, Persist) for e in out)  # the round's promises stay in the record
    assert c1.durable.accepted is not None
    assert c1.durable.round == 0


def test_only_the_release_completes_a_held_round() -> None:
    c0, c1, _ = _decided()
    c0, out = c0.path_ready("p")
    c1, _ = c1.receive(next(e.msg for e in out if isinstance(e, Send)))
    c0, out = c0.release()
    release = next(e.msg for e in out if isinstance(e, Send))
    assert release.kind is Kind.STATUS
    assert release.dst == -1
    assert (release.last_round, release.last_master) == (0, 0)
    assert c0.round == 1
    assert c0.phase is Phase.IDLE
    assert c0.durable == Durable(round=1, led=0, path="p")
    c1, out = c1.receive(release)
    assert c1.round == 1
    assert c1.phase is Phase.IDLE
    assert [(e.role, e.round, e.master) for e in out if isinstance(e, Decision)] == [(Role.RELEASED, 0, 0)]


def test_a_claim_in_a_held_round_elects_the_holder_again() -> None:
    """Robot 2 never heard of round 0 and claims while robot 0 holds it: the round's promises make it follow."""
    c0, c1, _ = _decided()
    c0, _ = c0.path_ready("p")
    c2, out = Core(me=2, k=3, hold=True).trigger()
    sync = next(e.msg for e in out if isinstance(e, Send))
    c1, out = c1.receive(sync)  # a lower ballot than robot 0's: refused, and robot 2 waits on robot 0
    nack = next(e.msg for e in out if isinstance(e, Send) and e.msg.dst == 2)
    assert nack.kind is Kind.NACK
    c2, out = c2.receive(nack)
    assert c2.phase is Phase.WAITING
    assert c2.waiting_on == 0
    c2, out = c2.timeout(Timer.WAIT)
    lookup = next(e.msg for e in out if isinstance(e, Send))
    c0, out = c0.receive(lookup)
    path = next(e.msg for e in out if isinstance(e, Send) and e.msg.kind is Kind.PATH)
    c2, out = c2.receive(path)
    assert c2.phase is Phase.FOLLOWING
    assert c2.master == 0
    # a higher ballot (robot 2 taking over) learns robot 0's accepted value and proposes it, never itself
    higher, out = Core(me=2, k=3, hold=True)._prepare(1)
    c1, out = c1.receive(next(e.msg for e in out if isinstance(e, Send)))
    ack = next(e.msg for e in out if isinstance(e, Send) and e.msg.dst == 2)
    assert ack.kind is Kind.ACK
    assert ack.master == 0
    higher, out = higher.receive(ack)
    assert [e.msg.master for e in out if isinstance(e, Send) and e.msg.kind is Kind.ACCEPT] == [0]


def test_a_holder_that_restarts_releases_its_round_first() -> None:
    c0, _, _ = _decided()
    c0, _ = c0.path_ready("p")
    back, out = Core.restart(0, 3, c0.durable, hold=True)
    assert back.round == 1
    assert back.durable == Durable(round=1, led=0, path="p")
    persist = [e for e in out if isinstance(e, Persist)]
    sends = [e.msg for e in out if isinstance(e, Send)]
    assert persist
    assert out.index(persist[0]) < out.index(next(e for e in out if isinstance(e, Send)))
    assert sends[0].kind is Kind.STATUS
    assert (sends[0].last_round, sends[0].last_master) == (0, 0)
    # without held rounds, the same record restarts as before (the paper's one-shot rounds)
    plain, out = Core.restart(0, 3, c0.durable)
    assert plain.round == 1
    assert not any(isinstance(e, Persist) for e in out)


def test_the_holder_answers_a_lookup_of_its_round_with_its_path() -> None:
    c0, _, _ = _decided()
    c0, _ = c0.path_ready("p")
    c0, out = c0.receive(Msg(Kind.RESYNC, 2, -1, 0, master=0))
    paths = [e.msg for e in out if isinstance(e, Send) and e.msg.kind is Kind.PATH]
    assert paths == [Msg(Kind.PATH, 0, 2, 0, master=0, path="p")]


def test_a_follower_that_misses_the_release_learns_it_from_a_later_round() -> None:
    c0, c1, _ = _decided()
    c0, out = c0.path_ready("p")
    c1, _ = c1.receive(next(e.msg for e in out if isinstance(e, Send)))
    c1, out = c1.receive(Msg(Kind.SYNC, 2, -1, 1, (0, 2)))
    assert c1.round == 1
    assert (Role.RELEASED, 0) in [(e.role, e.round) for e in out if isinstance(e, Decision)]


def test_the_executor_releases_along_the_fsm_and_moves_followers_out() -> None:
    spec = load_spec(DOCK)
    ex = Executor(spec, 2)
    assert ex.hold
    assert "free" in ex.owned
    assert not [t for s in ex.sends for t in s if t.label == "free"]  # no plain message on the release channel
    s = spec.states.index
    c0, c1, _ = _decided(k=2)
    holder = ex.start(0)._replace(state=s("charging"))
    holder = holder._replace(core=c0)
    holder, _ = ex.path_ready(holder._replace(state=s("claimed")), "p")
    assert spec.states[holder.state] == "charging"
    assert holder.core is not None
    assert not ex.can_release(holder)  # it releases where the FSM sends free: when it leaves
    holder = holder._replace(state=s("leaving"))
    assert ex.can_release(holder)
    holder, out = ex.release(holder)
    assert spec.states[holder.state] == "working"
    release = next(e.msg for e in out if isinstance(e, Send))
    follower = ex.start(1)._replace(state=s("awaiting_taken"), core=c1)
    follower, _ = ex.deliver(follower, release)  # the path never came: the release says where it led
    assert spec.states[follower.state] == "working"


@pytest.mark.parametrize(
    ("release", "error"),
    [
        ("nope", r"consensus\.release.*'nope'"),
        ("sync", r"consensus\.release: expected a channel of its own, found 'sync'"),
        ("lane", r"consensus\.release: the consensus channel 'lane' must be broadcast"),
        ("quiet", r"consensus\.release: expected a transition \{send: quiet, \.\.\.\}, found none"),
    ],
)
def test_a_bad_release_key_is_one_clear_line(release: str, error: str) -> None:
    text = DOCK.read_text().replace("release: free}", f"release: {release}}}")
    text = text.replace("sync: broadcast}", "sync: broadcast, lane: unicast, quiet: broadcast}")
    with pytest.raises(SpecError, match=error):
        parse_spec(text, file="dock.yaml")
