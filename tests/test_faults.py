"""Injected faults: the parsers, the wire form, FaultSet's semantics, and the node on the in-memory bus.

The pure part (:mod:`swarmrt.core.faults`) is pinned exactly; the node tests run a 3-robot swarm of the
corrected design on the virtual clock (:class:`swarmrt.sim.localswarm.LocalSwarm`) and send it sealed
``FAULT`` envelopes on ``fault/net`` as an operator would.  Everything is seeded; every loop is bounded.
"""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmrt.core.consensus import Kind
from swarmrt.core.errors import UsageError
from swarmrt.core.faults import (
    DUP_SPREAD_S,
    ID_RE,
    KINDS,
    MAX_DELAY_MS,
    MAX_SKEW_MS,
    REORDER_HOLD_S,
    Fault,
    FaultError,
    FaultSet,
    Heal,
    command,
    parse_command,
    parse_delay,
    parse_groups,
    parse_prob,
    parse_robots,
)
from swarmrt.core.hlc import Hlc
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import MemoryTransport, keys
from swarmrt.runtime.monitor import DISAGREEMENTS
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.localswarm import LocalSwarm
from swarmrt.wire import BROADCAST, OPERATOR, Envelope, Opener, Sealer, generate_key

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
CORRECTED = load_spec(SPECS / "paper_corrected.yaml")
SAFETY = frozenset({"illegal-meta-state", *DISAGREEMENTS})

G = frozenset  # groups and robot sets read better as G({0, 1})


# =========================================================================== command-line syntax


def test_parse_groups_reads_groups_in_order():
    assert parse_groups("0,1|2", 3) == (G({0, 1}), G({2}))
    assert parse_groups(" 2 | 1 , 0 ", 3) == (G({2}), G({0, 1}))
    assert parse_groups("0|1", 3) == (G({0}), G({1}))  # robot 2, named nowhere, is one more group
    assert parse_groups("0,1", 3) == (G({0, 1}),)  # likewise: 0,1 | 2
    assert parse_groups("3|0", 5) == (G({3}), G({0}))


@pytest.mark.parametrize(
    ("text", "robots", "says"),
    [
        ("0,3|1", 3, ["robot 3", "swarm of 3"]),
        ("0,1|1,2", 3, ["robot 1", "two groups"]),
        ("0,1,2", 3, ["every robot", "one group"]),
        ("2,0,1", 3, ["every robot", "one group"]),
        ("a|b", 3, ["'a'", "not a robot id"]),
        ("0|x1", 3, ["'x1'", "not a robot id"]),
        ("0,-1|2", 3, ["'-1'", "not a robot id"]),
        ("", 3, ["expected robot ids"]),
        ("0||1", 3, ["expected robot ids"]),
        ("0,|1", 3, ["''", "not a robot id"]),
    ],
)
def test_parse_groups_errors_name_the_problem(text, robots, says):
    with pytest.raises(FaultError) as e:
        parse_groups(text, robots)
    assert isinstance(e.value, UsageError)
    for s in says:
        assert s in str(e.value)


def test_parse_robots():
    assert parse_robots(" 2, 0 ", 3, "--robots") == G({0, 2})
    for bad, says in [("3", "swarm of 3"), ("0,a", "'a'"), (" ", "expected robot ids"), (7, "expected robot ids")]:
        with pytest.raises(FaultError, match=says) as e:
            parse_robots(bad, 3, "--robots")
        assert str(e.value).startswith("--robots: ")


def test_parse_groups_error_names_where():
    with pytest.raises(FaultError, match=r"^--partition: "):
        parse_groups("9", 3, "--partition")


def test_parse_groups_unicode_digit_is_a_fault_error():
    with pytest.raises(FaultError):
        parse_groups("0|²", 3)


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("200", (200.0, 0.0)),
        ("200ms", (200.0, 0.0)),
        ("200 ms", (200.0, 0.0)),
        ("200±50", (200.0, 50.0)),
        ("200+-50", (200.0, 50.0)),
        ("200+/-50", (200.0, 50.0)),
        ("200±50ms", (200.0, 50.0)),
        (" 10 ± 2 ", (10.0, 2.0)),
        ("0", (0.0, 0.0)),
        ("2.5±0.5", (2.5, 0.5)),
        (f"{MAX_DELAY_MS:g}", (MAX_DELAY_MS, 0.0)),
    ],
)
def test_parse_delay(text, want):
    assert parse_delay(text) == want


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("", "not a delay"),
        ("abc", "not a delay"),
        ("-5", "not a delay"),
        ("200±", "not a delay"),
        ("200±-5", "not a delay"),
        ("1e3", "not a delay"),
        (".5", "not a delay"),
        ("200 s", "not a delay"),
        ("200ms±50", "not a delay"),
        (f"{MAX_DELAY_MS + 1:g}", "more than"),
        (f"10±{MAX_DELAY_MS + 1:g}", "more than"),
    ],
)
def test_parse_delay_errors(text, says):
    with pytest.raises(FaultError, match=says) as e:
        parse_delay(text, "--delay")
    assert str(e.value).startswith("--delay: ")
    assert repr(text) in str(e.value)


@pytest.mark.parametrize(
    ("text", "want"),
    [("0.5", 0.5), ("50%", 0.5), (" 50 % ", 0.5), ("0", 0.0), ("1", 1.0), ("100%", 1.0), ("0%", 0.0), ("1e-1", 0.1)],
)
def test_parse_prob(text, want):
    assert parse_prob(text) == pytest.approx(want)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("150%", "not within 0..1"),
        ("-0.1", "not within 0..1"),
        ("1.01", "not within 0..1"),
        ("nan", "not within 0..1"),
        ("inf", "not within 0..1"),
        ("x", "not a probability"),
        ("", "not a probability"),
        ("%", "not a probability"),
        ("50%%", "not a probability"),
    ],
)
def test_parse_prob_errors(text, says):
    with pytest.raises(FaultError, match=says) as e:
        parse_prob(text, "--loss")
    assert str(e.value).startswith("--loss: ")


# =========================================================================== the wire form

K = 5  # robots in the swarm of the wire-form tests

fault_ids = st.from_regex(r"[A-Za-z0-9_.:-]{1,64}", fullmatch=True)
durations = st.none() | st.floats(min_value=1e-3, max_value=1e6, allow_nan=False, allow_infinity=False)
links = st.none() | st.frozensets(st.integers(0, K - 1), min_size=1)
probs = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
delays_ms = st.floats(min_value=0.0, max_value=MAX_DELAY_MS, allow_nan=False)


@st.composite
def partitions(draw: st.DrawFn) -> tuple[frozenset[int], ...]:
    """Valid groups for a swarm of K: each robot in at most one group, not everyone in a single one."""
    where = draw(st.lists(st.integers(-1, 3), min_size=K, max_size=K))  # robot -> group (-1: named nowhere)
    order: list[int] = []
    for g in where:
        if g >= 0 and g not in order:
            order.append(g)
    groups = tuple(G(r for r, g in enumerate(where) if g == want) for want in order)
    if not groups or (len(groups) == 1 and groups[0] == set(range(K))):
        return (G({0}),)
    return groups


@st.composite
def faults(draw: st.DrawFn) -> Fault:
    kind = draw(st.sampled_from(KINDS))
    kw: dict[str, Any] = {"id": draw(fault_ids), "kind": kind, "for_s": draw(durations)}
    if kind == "partition":
        kw["groups"] = draw(partitions())
        kw["robots"] = draw(links)
    elif kind == "delay":
        kw["ms"] = draw(delays_ms)
        kw["jitter_ms"] = draw(delays_ms)
        kw["robots"] = draw(links)
    elif kind == "skew":
        kw["ms"] = draw(st.floats(min_value=-MAX_SKEW_MS, max_value=MAX_SKEW_MS, allow_nan=False))
        kw["robots"] = G({draw(st.integers(0, K - 1))})
    else:
        kw["p"] = draw(probs)
        kw["robots"] = draw(links)
    return Fault(**kw)


heals = st.builds(Heal, st.none() | fault_ids, st.none() | st.sampled_from(KINDS))


def over_the_wire(body: dict[str, Any]) -> dict[str, Any]:
    """The body as a robot sees it: sealed by the operator, opened by the strict decoder."""
    key = bytes(range(32))
    frame = Sealer(key, "wire", OPERATOR, 1).seal(BROADCAST, Kind.FAULT, -1, Hlc(1, 0), body)
    env = Opener(key, "wire", K).open(frame)
    assert env.kind is Kind.FAULT
    assert env.sender == OPERATOR
    return env.body


@settings(max_examples=300, deadline=None, derandomize=True)
@given(faults())
def test_every_fault_round_trips_through_its_command(f):
    body = command(f)
    assert body["action"] == "set"
    assert parse_command(**body, robots=K) == f
    assert parse_command(**over_the_wire(body), robots=K) == f
    assert len(f.text()) <= 1024


@settings(max_examples=100, deadline=None, derandomize=True)
@given(heals)
def test_every_heal_round_trips_through_its_command(h):
    body = command(h)
    assert body["action"] == "heal"
    assert parse_command(**body, robots=K) == h
    assert parse_command(**over_the_wire(body), robots=K) == h


@pytest.mark.parametrize(
    "f",
    [
        Fault("p1", "partition", groups=(G({0, 1}), G({2}))),
        Fault("l", "loss", p=0.25, robots=G({1, 3}), for_s=5),
        Fault("d", "delay", ms=200, jitter_ms=50),
        Fault("u", "dup", p=1.0),
        Fault("r", "reorder", p=0.0, for_s=0.5),
        Fault("s", "skew", ms=-300, robots=G({4})),
    ],
)
def test_examples_round_trip(f):
    assert parse_command(**command(f), robots=K) == f


def test_fault_texts():
    assert Fault("a", "loss", p=0.5, robots=G({1}), for_s=5).text() == "loss 50% on the links of robot 1 for 5 s"
    assert Fault("a", "dup", p=0.1, robots=G({2, 0})).text() == "dup 10% on the links of robots 0,2"
    assert Fault("a", "delay", ms=200, jitter_ms=50).text() == "delay 200±50 ms on all links"
    assert Fault("a", "partition", groups=(G({1, 0}), G({2}))).text() == "partition 0,1|2"
    assert Fault("a", "skew", ms=300, robots=G({1})).text() == "skew robot 1 +300 ms"
    assert Heal("x").text() == "heal x"
    assert Heal(kind="loss").text() == "heal loss"
    assert Heal().text() == "heal all"


def test_a_fault_on_no_links_is_refused():
    with pytest.raises(FaultError, match="robots: an empty set"):
        Fault("a", "loss", p=0.5, robots=G())


def _set(**args: Any) -> dict[str, Any]:
    return {"action": "set", "args": args}


LOSS = {"id": "a", "kind": "loss", "p": 0.5}

# (body, the key the message must name): errors parse_command itself raises, naming where.key
MALFORMED = [
    pytest.param({"action": "nope", "args": {}}, "action", id="unknown-action"),
    pytest.param(_set(id="a", kind="bogus", p=0.5), "kind", id="unknown-kind"),
    pytest.param(_set(id="a", p=0.5), "kind", id="no-kind"),
    pytest.param(_set(id="a", kind=["loss"], p=0.5), "kind", id="kind-not-text"),
    pytest.param(_set(**LOSS, x=1), "x", id="extra-key"),
    pytest.param(_set(**LOSS, ms=1.0), "ms", id="key-of-another-kind"),
    pytest.param(_set(kind="loss", p=0.5), "id", id="no-id"),
    pytest.param(_set(id=5, kind="loss", p=0.5), "id", id="id-not-text"),
    pytest.param(_set(id="a", kind="loss", p="0.5"), "p", id="p-text"),
    pytest.param(_set(id="a", kind="loss", p=True), "p", id="p-bool"),
    pytest.param(_set(id="a", kind="loss"), "p", id="p-missing"),
    pytest.param(_set(id="a", kind="loss", p=math.nan), "p", id="p-nan"),
    pytest.param(_set(id="a", kind="dup", p=math.inf), "p", id="p-inf"),
    pytest.param(_set(id="a", kind="delay", ms=5.0), "jitter_ms", id="jitter-missing"),
    pytest.param(_set(id="a", kind="delay", ms=-math.inf, jitter_ms=0.0), "ms", id="ms-inf"),
    pytest.param(_set(id="a", kind="skew", ms=math.nan, robots="1"), "ms", id="skew-nan"),
    pytest.param(_set(**LOSS, for_s=math.inf), "for_s", id="for-inf"),
    pytest.param(_set(**LOSS, for_s="5"), "for_s", id="for-text"),
    pytest.param(_set(**LOSS, robots="5"), "robots", id="robot-out-of-range"),
    pytest.param(_set(**LOSS, robots="0,x"), "robots", id="robot-junk"),
    pytest.param(_set(**LOSS, robots="0,"), "robots", id="robot-empty-part"),
    pytest.param(_set(**LOSS, robots=""), "robots", id="robots-empty"),
    pytest.param(_set(**LOSS, robots=1), "robots", id="robots-int"),
    pytest.param(_set(id="a", kind="partition", groups=5), "groups", id="groups-int"),
    pytest.param(_set(id="a", kind="partition", groups="0,9|1"), "groups", id="groups-out-of-range"),
    pytest.param(_set(id="a", kind="partition", groups="0,1,2,3,4"), "groups", id="groups-everyone"),
    pytest.param(_set(id="a", kind="partition", groups="0|0"), "groups", id="groups-twice"),
    pytest.param({"action": "heal", "args": {"id": "a", "x": 1}}, "x", id="heal-extra"),
    pytest.param({"action": "heal", "args": {"id": 5}}, "id", id="heal-id-int"),
    pytest.param({"action": "heal", "args": {"id": "a b"}}, "id", id="heal-bad-id"),
    pytest.param({"action": "heal", "args": {"kind": "bogus"}}, "kind", id="heal-kind"),
]

# errors raised by Fault's own validation: FaultError, but under "fault '<id>'" rather than where.key
RANGE = [
    pytest.param(_set(id="a b", kind="loss", p=0.5), "id", id="bad-id"),
    pytest.param(_set(id="x" * 65, kind="loss", p=0.5), "id", id="long-id"),
    pytest.param(_set(id="a", kind="loss", p=1.5), "p", id="p-over-1"),
    pytest.param(_set(id="a", kind="reorder", p=-0.1), "p", id="p-negative"),
    pytest.param(_set(id="a", kind="delay", ms=5.0, jitter_ms=-1.0), "jitter_ms", id="jitter<0"),
    pytest.param(_set(id="a", kind="delay", ms=1e9, jitter_ms=0.0), "ms", id="delay-too-long"),
    pytest.param(_set(id="a", kind="skew", ms=1e9, robots="1"), "ms", id="skew-too-big"),
    pytest.param(_set(**LOSS, for_s=0), "for_s", id="for-zero"),
    pytest.param(_set(**LOSS, for_s=-1.0), "for_s", id="for-negative"),
    pytest.param(_set(id="a", kind="skew", ms=5.0), "robots", id="skew-no-robot"),
    pytest.param(_set(id="a", kind="skew", ms=5.0, robots="0,1"), "robots", id="skew-two"),
]


@pytest.mark.parametrize(("body", "key"), MALFORMED + RANGE)
def test_malformed_commands_are_fault_errors(body, key):
    with pytest.raises(FaultError) as e:
        parse_command(**body, robots=K)
    assert isinstance(e.value, UsageError)


@pytest.mark.parametrize(("body", "key"), MALFORMED + RANGE)
def test_malformed_command_errors_name_where_and_the_key(body, key):
    with pytest.raises(FaultError) as e:
        parse_command(**body, robots=K, where="cmd 7")
    msg = str(e.value)
    assert msg.startswith("cmd 7"), msg
    assert key in msg, msg


@pytest.mark.parametrize(
    ("body", "says"),
    [
        (_set(id="a b", kind="loss", p=0.5), "id"),
        (_set(id="a", kind="loss", p=1.5), "probability 1.5"),
        (_set(id="a", kind="delay", ms=5.0, jitter_ms=-1.0), "delay"),
        (_set(**LOSS, for_s=0), "positive number of seconds"),
        (_set(id="a", kind="skew", ms=5.0, robots="0,1"), "exactly one robot"),
        (_set(id="a", kind="skew", ms=5.0), "exactly one robot"),
    ],
)
def test_range_errors_say_what_is_wrong(body, says):
    """What the range errors do say today."""
    with pytest.raises(FaultError, match=says):
        parse_command(**body, robots=K)


def test_unicode_digit_robot_is_a_fault_error():
    with pytest.raises(FaultError):
        parse_command(**_set(**LOSS, robots="²"), robots=K)


def test_ids_are_the_documented_alphabet():
    assert ID_RE.fullmatch("a-Z_0.9:x")
    assert ID_RE.fullmatch("x" * 64)
    for bad in ("", "x" * 65, "a b", "é", "a/b"):
        assert not ID_RE.fullmatch(bad)
        with pytest.raises(FaultError, match="id"):
            Fault(bad, "loss", p=0.1)


# =========================================================================== FaultSet: one robot's faults


def fset(me: int = 0, robots: int = 3, seed: int = 0) -> FaultSet:
    return FaultSet(me, robots, random.Random(seed))


def set_with(*items: Fault, me: int = 0, robots: int = 3, seed: int = 0, now: float = 0.0) -> FaultSet:
    s = fset(me, robots, seed)
    for f in items:
        s.apply(f, now)
    return s


PASS = ((0.0,), None)


def test_no_fault_passes_everything_untouched():
    s = fset()
    for src in (1, 2):
        assert s.route(src, 0.0) == PASS
    assert s.active(0.0) == []
    assert s.next_expiry() is None
    assert s.skew_ms(0.0) == 0.0


def test_partition_drops_between_groups_both_ways_and_only_between_groups():
    part = Fault("p", "partition", groups=(G({0, 1}), G({2, 3})))  # robot 4 forms a third group
    group = {0: 0, 1: 0, 2: 1, 3: 1, 4: 2}
    for me in range(5):
        s = set_with(part, me=me, robots=5)
        for src in range(5):
            if src == me:
                continue
            across = group[src] != group[me]
            assert s.reachable(src, 1.0) is not across
            assert s.route(src, 1.0) == (((), "partition") if across else PASS), (me, src)
        assert s.dropped["loss"] == 0
        assert s.dropped["partition"] == sum(1 for src in range(5) if group[src] != group[me])


def test_partition_robots_named_nowhere_are_their_own_group():
    s = set_with(Fault("p", "partition", groups=(G({0}),)), me=1, robots=3)
    assert s.route(0, 0.0) == ((), "partition")
    assert s.route(2, 0.0) == PASS  # 1 and 2 are both named nowhere: the same group


@pytest.mark.parametrize(("p", "dropped"), [(1.0, 1000), (0.0, 0)])
def test_loss_extremes(p, dropped):
    s = set_with(Fault("l", "loss", p=p))
    out = [s.route(1 + i % 2, i * 0.01) for i in range(1000)]
    assert sum(1 for o in out if o == ((), "loss")) == dropped
    assert all(o == PASS for o in out if o[1] is None)
    assert s.dropped == {"partition": 0, "loss": dropped}


def test_loss_rate_is_p():
    s = set_with(Fault("l", "loss", p=0.3), seed=11)
    lost = sum(1 for i in range(10_000) if s.route(1, i * 0.001)[1] == "loss")
    assert abs(lost / 10_000 - 0.3) <= 0.03
    assert s.dropped["loss"] == lost


def test_loss_on_some_robots_links_touches_only_those_links():
    only1 = Fault("l", "loss", p=1.0, robots=G({1}))
    at0 = set_with(only1, me=0)
    assert at0.route(1, 0.0) == ((), "loss")  # from robot 1
    assert at0.route(2, 0.0) == PASS  # 2 -> 0 is not robot 1's link
    at1 = set_with(only1, me=1)
    assert at1.route(0, 0.0) == ((), "loss")
    assert at1.route(2, 0.0) == ((), "loss")  # to robot 1
    assert only1.touches(1, 0)
    assert only1.touches(0, 1)
    assert not only1.touches(2, 0)


def test_dup_always_gives_two_copies_the_second_soon_after():
    s = set_with(Fault("u", "dup", p=1.0), seed=3)
    for i in range(500):
        extra, why = s.route(1, i * 0.01)
        assert why is None
        assert len(extra) == 2
        assert extra[0] == 0.0
        assert 0.0 <= extra[1] < DUP_SPREAD_S
    assert s.duplicated == 500


def test_dup_never_with_p_0_and_on_touched_links_only():
    s = set_with(Fault("u", "dup", p=0.0), Fault("v", "dup", p=1.0, robots=G({2})))
    assert s.route(1, 0.0) == PASS
    assert len(s.route(2, 0.0)[0]) == 2
    assert s.duplicated == 1


def test_two_dup_faults_can_make_three_copies():
    s = set_with(Fault("u", "dup", p=1.0), Fault("v", "dup", p=1.0))
    extra, why = s.route(1, 0.0)
    assert why is None
    assert len(extra) == 3
    assert s.duplicated == 2


def test_delay_with_jitter_stays_within_bounds_and_averages_the_delay():
    s = set_with(Fault("d", "delay", ms=200, jitter_ms=50), seed=5)
    ds = []
    for i in range(4000):
        extra, why = s.route(1, i * 0.01)
        assert why is None
        assert len(extra) == 1
        ds.append(extra[0])
    assert all(0.15 <= d <= 0.25 for d in ds)
    assert sum(ds) / len(ds) == pytest.approx(0.2, abs=0.003)
    assert min(ds) < 0.16
    assert max(ds) > 0.24  # the jitter spans its range


def test_delay_never_goes_negative_and_fixed_delay_is_exact():
    s = set_with(Fault("d", "delay", ms=10, jitter_ms=50), seed=5)
    assert all(s.route(1, 0.0)[0][0] >= 0.0 for _ in range(500))
    s = set_with(Fault("d", "delay", ms=120, jitter_ms=0))
    assert all(s.route(2, 0.0) == ((0.12,), None) for _ in range(50))


def test_delays_add_up():
    s = set_with(Fault("a", "delay", ms=100), Fault("b", "delay", ms=30))
    assert s.route(1, 0.0)[0] == (pytest.approx(0.13),)


@pytest.mark.parametrize(("p", "hold"), [(1.0, REORDER_HOLD_S), (0.0, 0.0)])
def test_reorder_holds_back(p, hold):
    s = set_with(Fault("r", "reorder", p=p))
    assert all(s.route(1, 0.0) == ((hold,), None) for _ in range(200))


def test_reorder_rate_is_p():
    s = set_with(Fault("r", "reorder", p=0.5), seed=2)
    held = sum(1 for _ in range(4000) if s.route(1, 0.0)[0] == (REORDER_HOLD_S,))
    assert abs(held / 4000 - 0.5) <= 0.03


def test_partition_wins_over_everything():
    s = set_with(
        Fault("p", "partition", groups=(G({0}), G({1, 2}))),
        Fault("l", "loss", p=0.0),
        Fault("u", "dup", p=1.0),
        Fault("d", "delay", ms=100),
        Fault("r", "reorder", p=1.0),
    )
    state = s.rng.getstate()
    assert s.route(1, 0.0) == ((), "partition")
    assert s.rng.getstate() == state  # a partitioned message draws nothing
    assert s.dropped == {"partition": 1, "loss": 0}
    assert s.duplicated == 0


def test_loss_comes_before_duplication():
    s = set_with(Fault("u", "dup", p=1.0), Fault("l", "loss", p=1.0))
    assert s.route(1, 0.0) == ((), "loss")
    assert s.duplicated == 0
    assert s.dropped["loss"] == 1


def test_every_copy_is_delayed_and_held_back():
    s = set_with(Fault("u", "dup", p=1.0), Fault("d", "delay", ms=100), Fault("r", "reorder", p=1.0), seed=4)
    extra, why = s.route(1, 0.0)
    assert why is None
    assert len(extra) == 2
    assert extra[0] == pytest.approx(0.1 + REORDER_HOLD_S)
    assert 0.1 + REORDER_HOLD_S <= extra[1] < 0.1 + REORDER_HOLD_S + DUP_SPREAD_S


def test_for_s_expiry():
    s = fset()
    f = Fault("l", "loss", p=1.0, for_s=2.0)
    forever = Fault("d", "delay", ms=5)
    assert s.apply(f, 10.0) == []
    assert s.apply(forever, 10.0) == []
    assert s.next_expiry() == 12.0
    assert s.active(11.0) == [(forever, None), (f, pytest.approx(1.0))]  # in id order
    assert s.route(1, 11.999) == ((), "loss")
    assert s.route(1, 12.0) == ((0.005,), None)  # its time is up even before expire() forgets it
    assert s.active(12.0) == [(forever, None)]
    assert s.expire(11.5) == []
    assert s.expire(12.0) == [f]
    assert s.next_expiry() is None
    assert s.active(100.0) == [(forever, None)]


def test_next_expiry_is_the_earliest_and_apply_expires_first():
    s = fset()
    s.apply(Fault("a", "loss", p=0.1, for_s=5), 0.0)
    s.apply(Fault("b", "loss", p=0.1, for_s=1), 0.0)
    assert s.next_expiry() == 1.0
    s.apply(Fault("c", "dup", p=0.1), 3.0)  # b's time is up by then: forgotten on the way
    assert [f.id for f, _ in s.active(3.0)] == ["a", "c"]
    assert s.next_expiry() == 5.0


def test_same_id_replaces_and_restarts_the_clock():
    s = fset()
    old = Fault("x", "loss", p=1.0, for_s=2)
    new = Fault("x", "loss", p=0.0, for_s=2)
    s.apply(old, 0.0)
    assert s.apply(new, 1.5) == [old]
    assert s.active(1.5) == [(new, pytest.approx(2.0))]
    assert s.route(1, 3.0) == PASS
    other_kind = Fault("x", "delay", ms=50)
    assert s.apply(other_kind, 3.0) == [new]
    assert s.active(3.0) == [(other_kind, None)]
    assert s.route(1, 3.0) == ((0.05,), None)


def test_heal_by_id_by_kind_and_all():
    a, b = Fault("a", "loss", p=1.0), Fault("b", "loss", p=1.0, robots=G({2}))
    c = Fault("c", "partition", groups=(G({0}),))
    s = set_with(a, b, c)
    assert s.apply(Heal("nope"), 0.0) == []
    assert s.apply(Heal(kind="dup"), 0.0) == []
    assert s.apply(Heal("a"), 0.0) == [a]
    assert [f for f, _ in s.active(0.0)] == [b, c]
    assert s.apply(Heal(kind="loss"), 0.0) == [b]
    assert s.apply(Heal("c", kind="loss"), 0.0) == [c]  # an id wins over a kind
    s = set_with(a, b, c)
    assert sorted(f.id for f in s.apply(Heal(), 0.0)) == ["a", "b", "c"]
    assert s.active(0.0) == []
    assert s.route(1, 0.0) == PASS
    assert s.reachable(1, 0.0)


def test_skew_applies_only_at_its_robot_and_sums():
    plus, minus = Fault("s1", "skew", ms=300, robots=G({1})), Fault("s2", "skew", ms=-100, robots=G({1}))
    at1 = set_with(plus, minus, me=1)
    assert at1.skew_ms(0.0) == 200.0
    assert [f for f, _ in at1.active(0.0)] == [plus, minus]
    assert at1.route(0, 0.0) == PASS  # skew does nothing to messages
    for me in (0, 2):
        other = fset(me)
        assert other.apply(plus, 0.0) == []
        assert other.skew_ms(0.0) == 0.0
        assert other.active(0.0) == []
    at1.apply(Heal("s1"), 1.0)
    assert at1.skew_ms(1.0) == -100.0
    timed = set_with(Fault("s", "skew", ms=50, robots=G({0}), for_s=1.0), me=0)
    assert timed.skew_ms(0.5) == 50.0
    assert timed.skew_ms(1.0) == 0.0


def test_skew_moved_to_another_robot_replaces_it_here():
    at1 = set_with(Fault("s", "skew", ms=300, robots=G({1})), me=1)
    at1.apply(Fault("s", "skew", ms=300, robots=G({2})), 1.0)
    assert at1.skew_ms(1.0) == 0.0


# ------------------------------------------------------------------ randomness: replay from the seed

MIX = (
    Fault("l", "loss", p=0.3, robots=G({1})),
    Fault("u", "dup", p=0.2),
    Fault("d", "delay", ms=50, jitter_ms=40),
    Fault("r", "reorder", p=0.1, robots=G({2, 3})),
)


def traffic(n: int, seed: int, robots: int = 4) -> list[tuple[int, float]]:
    rng = random.Random(seed)
    return [(rng.randrange(1, robots), i * 0.003) for i in range(n)]


def test_equally_seeded_fault_sets_route_identically():
    msgs = traffic(2000, seed=1)
    a = set_with(*MIX, robots=4, seed=42)
    b = set_with(*MIX, robots=4, seed=42)
    ra = [a.route(src, t) for src, t in msgs]
    rb = [b.route(src, t) for src, t in msgs]
    assert ra == rb
    assert a.dropped == b.dropped
    assert a.duplicated == b.duplicated
    assert a.dropped["loss"] > 0
    assert a.duplicated > 0
    c = set_with(*MIX, robots=4, seed=43)
    assert [c.route(src, t) for src, t in msgs] != ra


class CountingRandom(random.Random):
    """Counts the variates drawn (FaultSet draws only ``random()``)."""

    calls = 0

    def random(self) -> float:
        self.calls += 1
        return super().random()


@pytest.mark.parametrize(
    "f",
    [
        Fault("l", "loss", p=0.5, robots=G({1})),
        Fault("u", "dup", p=0.5, robots=G({1})),
        Fault("d", "delay", ms=50, jitter_ms=50, robots=G({1})),
        Fault("r", "reorder", p=0.5, robots=G({1})),
    ],
    ids=lambda f: f.kind,
)
def test_each_message_draws_a_fixed_number_of_variates_per_fault(f):
    """Whatever a draw decides, one fault costs the same number of variates on the same link."""
    rng = CountingRandom(9)
    s = FaultSet(0, 3, rng)
    s.apply(f, 0.0)
    used: dict[int, set[int]] = {1: set(), 2: set()}
    outcomes: set[tuple[tuple[float, ...], str | None]] = set()
    for i in range(400):
        src = 1 + i % 2
        before = rng.calls
        out = s.route(src, 0.0)
        used[src].add(rng.calls - before)
        if src == 1:
            outcomes.add(out)
        else:
            assert out == PASS  # 2 -> 0 is not robot 1's link
    assert len(used[1]) == 1, used
    assert len(used[2]) == 1, used
    assert len(outcomes) > 1  # the draws did decide different things


def test_untouched_links_do_not_disturb_a_loss_faults_draws():
    """Loss draws only for the links it touches: other traffic in between changes nothing on them."""
    f = Fault("l", "loss", p=0.5, robots=G({1}))
    alone = set_with(f, seed=8)
    mixed = set_with(f, seed=8)
    want = [alone.route(1, i * 0.01) for i in range(300)]
    got = []
    for i in range(300):
        got.append(mixed.route(1, i * 0.01))
        assert mixed.route(2, i * 0.01) == PASS
    assert got == want


def test_faults_without_draws_consume_no_randomness():
    s = set_with(
        Fault("p", "partition", groups=(G({0, 1}), G({2}))), Fault("s", "skew", ms=5, robots=G({0})), me=0, seed=1
    )
    state = s.rng.getstate()
    for src in (1, 2) * 50:
        s.route(src, 0.0)
    assert s.rng.getstate() == state


# =========================================================================== the node on the in-memory bus


class Rig:
    """A 3-robot swarm of the corrected design, an operator who can send it faults, and its heartbeats."""

    def __init__(self, substrate: str = "simulation", seed: int = 1) -> None:
        self.s = LocalSwarm(CORRECTED, load_profile(substrate, CORRECTED), seed=seed)
        self.op = MemoryTransport(self.s.bus, self.s.swarm)
        self.sealer = Sealer(self.s.key, self.s.swarm, OPERATOR, 1)
        self.heartbeats: list[tuple[str, bytes]] = []
        self.op.subscribe(keys.ALL_STATS, lambda key, payload: self.heartbeats.append((key, payload)))
        self.s.start()

    @property
    def nodes(self) -> list[Any]:
        assert all(n is not None for n in self.s.nodes)
        return self.s.nodes

    def seal(self, item: Fault | Heal | dict[str, Any], to: int = BROADCAST, sealer: Sealer | None = None) -> bytes:
        body = item if isinstance(item, dict) else command(item)
        return (sealer or self.sealer).seal(to, Kind.FAULT, -1, Hlc(self.s.clock.wall_ns(), 0), body)

    def send(self, item: Fault | Heal | dict[str, Any], to: int = BROADCAST, sealer: Sealer | None = None) -> bytes:
        """Publish a fault command and let the robots take it in (at this instant)."""
        frame = self.seal(item, to, sealer)
        self.publish(frame)
        return frame

    def publish(self, frame: bytes) -> None:
        self.op.publish(keys.FAULT_NET, frame)
        self.s.clock.advance(0.0)

    def run(self, seconds: float) -> None:
        self.s.run_for(seconds)

    def rounds(self) -> int:
        return int(self.s.monitor.summary()["rounds_completed"])

    def safety(self) -> list[Any]:
        return [v for v in self.s.verdicts if v.verdict in SAFETY]

    def down(self) -> list[set[int]]:
        return [set(n.robot.core.down) for n in self.nodes]

    def stats_of(self, robot: int) -> list[Envelope]:
        """Robot ``robot``'s heartbeats so far, opened by the strict decoder (each must pass)."""
        opener = Opener(self.s.key, self.s.swarm, self.s.k)
        out = []
        for key, frame in self.heartbeats:
            if key == keys.stats(robot):
                env = opener.open(frame)
                assert env.kind is Kind.STATS
                assert env.sender == robot
                assert env.receiver == BROADCAST
                out.append(env)
        return out


def delivered(links: dict[int, list[float]]) -> dict[int, int]:
    return {src: int(v[0]) for src, v in links.items()}


def faulted(links: dict[int, list[float]]) -> int:
    return sum(int(v[2]) for v in links.values())


def test_partition_isolating_one_robot_shows_it_down_and_up_again_after_heal():
    r = Rig(seed=2)
    r.run(5)
    assert r.down() == [set(), set(), set()]
    before = r.rounds()
    assert before >= 1
    r.send(Fault("cut", "partition", groups=(G({0, 1}), G({2}))))
    assert r.down() == [{2}, {2}, {0, 1}]
    n0, n1, n2 = r.nodes
    seen_by_2 = delivered(n2.links)
    seen_from_2 = [int(n.links.get(2, [0])[0]) for n in (n0, n1)]
    faulted_at_2 = faulted(n2.links)
    r.run(10)
    assert r.rounds() > before  # the majority side goes on without robot 2
    assert r.down() == [{2}, {2}, {0, 1}]
    assert delivered(n2.links) == seen_by_2  # the isolated robot received nothing from the others ...
    assert faulted(n2.links) > faulted_at_2  # ... while they did send to it
    assert n2.stats["faulted-partition"] == faulted(n2.links)
    assert [int(n.links[2][0]) for n in (n0, n1)] == seen_from_2  # and nothing of it got through
    assert all(n.links[2][2] > 0 for n in (n0, n1))
    assert all(n.stats["faulted-loss"] == 0 for n in r.nodes)
    r.send(Heal("cut"))
    assert r.down() == [set(), set(), set()]
    mid = r.rounds()
    r.run(20)
    assert delivered(n2.links)[0] > seen_by_2.get(0, 0)
    assert delivered(n2.links)[1] > seen_by_2.get(1, 0)
    assert r.rounds() > mid
    r.s.finish()
    assert r.safety() == []
    assert [n.fault_log[-1]["command"] for n in r.nodes] == ["heal cut"] * 3
    assert [n.fault_log[-1]["ended"] for n in r.nodes] == [["cut"]] * 3


def test_a_timed_partition_heals_by_itself():
    r = Rig(seed=2)
    r.run(3)
    r.send(Fault("cut", "partition", groups=(G({0}),), for_s=2.0))  # 0 | 1,2
    assert r.down() == [{1, 2}, {0}, {0}]
    assert [len(n.faults.active(r.s.clock.now())) for n in r.nodes] == [1, 1, 1]
    r.run(1.9)
    assert r.down() == [{1, 2}, {0}, {0}]
    r.run(0.2)
    assert r.down() == [set(), set(), set()]
    assert all(n.faults.active(r.s.clock.now()) == [] for n in r.nodes)
    r.run(15)
    r.s.finish()
    assert r.safety() == []


@pytest.mark.parametrize(("substrate", "seed"), [("simulation", 1), ("physical", 2)])
def test_total_loss_stops_rounds_and_healing_restarts_them_safely(substrate, seed):
    r = Rig(substrate, seed)
    r.run(5)
    r.send(Fault("black", "loss", p=1.0))
    lost = [n.stats["faulted-loss"] for n in r.nodes]
    r.run(1)  # what was already on its way lands
    stuck = r.rounds()
    r.run(15)
    assert r.rounds() == stuck
    assert all(n.stats["faulted-loss"] > x for n, x in zip(r.nodes, lost, strict=True))
    assert all(n.stats["faulted"] == n.stats["faulted-loss"] for n in r.nodes)
    assert all(n.faults.dropped["loss"] == n.stats["faulted-loss"] for n in r.nodes)
    assert r.safety() == []
    r.send(Heal(kind="loss"))
    r.run(20)
    assert r.rounds() >= stuck + 2
    summary = r.s.finish()
    assert summary["illegal_meta_states"] == 0
    assert summary["consensus_disagreements"] == 0
    assert r.safety() == []


@pytest.mark.parametrize(
    "f",
    [
        Fault("x", "loss", p=0.3),
        Fault("x", "dup", p=1.0),
        Fault("x", "delay", ms=150, jitter_ms=150),
        Fault("x", "reorder", p=0.5),
        Fault("x", "loss", p=1.0, robots=G({0})),
    ],
    ids=lambda f: f.text(),
)
def test_the_corrected_design_stays_safe_and_live_under_each_fault(f):
    r = Rig("physical", 3)
    r.run(2)
    r.send(f)
    r.run(30)
    summary = r.s.finish()
    assert summary["rounds_completed"] >= 3
    assert summary["illegal_meta_states"] == 0
    assert summary["consensus_disagreements"] == 0
    assert r.safety() == []
    if f.kind == "dup":
        assert all(n.faults.duplicated > 0 for n in r.nodes)


def test_skew_offsets_only_the_named_robots_hlc_and_shows_in_its_stats():
    r = Rig()
    r.run(3)
    r.send(Fault("drift", "skew", ms=300, robots=G({1})))
    n0, n1, n2 = r.nodes
    assert (n0.skew_ns, n1.skew_ns, n2.skew_ns) == (0, 300_000_000, 0)
    ahead = n1.hlc.now().wall - r.s.clock.wall_ns()
    assert abs(ahead - 300_000_000) < 1_000_000
    assert [n.stats_body()["skew_ms"] for n in r.nodes] == [0.0, 300.0, 0.0]
    assert r.stats_of(1)[-1].body["skew_ms"] == 300.0  # published at once
    r.run(2.5)
    assert abs(n1.hlc.now().wall - r.s.clock.wall_ns() - 300_000_000) < 1_000_000
    assert [r.stats_of(i)[-1].body["skew_ms"] for i in range(3)] == [0.0, 300.0, 0.0]
    r.send(Fault("drift2", "skew", ms=-100, robots=G({1})))
    assert n1.skew_ns == 200_000_000
    r.send(Heal(kind="skew"))
    assert n1.skew_ns == 0
    assert r.stats_of(1)[-1].body["skew_ms"] == 0.0
    r.run(1.0)  # the HLC never goes back: it rejoins the physical clock once that catches up
    assert abs(n1.hlc.now().wall - r.s.clock.wall_ns()) < 1_000_000


def test_a_fault_addressed_to_one_robot_is_applied_there_only():
    r = Rig()
    r.run(2)
    r.send(Fault("l", "loss", p=1.0), to=2)
    assert [len(n.faults.active(r.s.clock.now())) for n in r.nodes] == [0, 0, 1]
    assert [n.stats["fault-commands"] for n in r.nodes] == [0, 0, 1]
    r.run(3)
    assert [n.stats["faulted-loss"] > 0 for n in r.nodes] == [False, False, True]


def trace(r: Rig) -> list[tuple[Any, ...]]:
    return [(x["robot"], x["src"], x["dst"], x["label"], x["round"], tuple(x["hlc"])) for x in r.s.records]


def test_forged_and_malformed_fault_commands_are_counted_and_change_nothing():
    clean = Rig(seed=4)
    clean.run(12)

    r = Rig(seed=4)
    r.run(4)
    forger = Sealer(generate_key(random.Random(99)), r.s.swarm, OPERATOR, 1)
    black = Fault("black", "loss", p=1.0)
    r.send(black, sealer=forger)  # wrong key
    r.send(_set(**LOSS, robot="1"))  # a key loss does not take
    r.send(_set(id="black", kind="loss", p=1.5))  # a value Fault rejects
    r.send({"action": "break", "args": {}})  # an unknown action
    r.send(_set(id="black", kind="partition", groups="0|7"))  # a robot not in the swarm
    r.publish(b"\x00garbage")
    heartbeat = next(frame for key, frame in reversed(r.heartbeats) if key == keys.stats(0))
    r.publish(heartbeat)  # a robot's genuine heartbeat replayed as a command
    genuine = r.send(Fault("ok", "loss", p=0.0))
    r.send(Heal("ok"))
    r.publish(genuine)  # a replay of a genuine command does not set it again
    for n in r.nodes:
        assert n.opener.rejected["bad-mac"] == 1
        assert n.opener.rejected["bad-fault"] == 4
        assert n.opener.rejected["short"] == 1
        assert n.opener.rejected["replay"] == 1
        assert n.stats["unexpected"] == 1
        assert n.stats["rejected"] == 7
        assert n.stats["fault-commands"] == 2
        assert n.faults.active(r.s.clock.now()) == []
        assert n.skew_ns == 0
    r.run(8)
    assert all(n.stats["faulted"] == 0 for n in r.nodes)
    # the protocol ran exactly as it does without any of it (the heartbeats aside)
    assert trace(r) == trace(clean)


def test_a_command_with_a_unicode_digit_is_rejected_not_fatal():
    r = Rig()
    r.run(2)
    r.send(_set(**LOSS, robots="²"))
    r.run(1)
    assert all(n.opener.rejected["bad-fault"] == 1 for n in r.nodes)


def test_heartbeats_pass_the_strict_decoder_and_list_the_faults_in_force():
    r = Rig(seed=3)
    r.run(3.5)
    for i in range(3):
        beats = r.stats_of(i)
        assert 3 <= len(beats) <= 5  # about one a second (stats_s = 1)
        assert beats[-1].body["faults"] == ()
        assert beats[-1].body["skew_ms"] == 0.0
    n0 = r.nodes[0]
    count = len(r.stats_of(0))
    f = Fault("slow", "delay", ms=20, jitter_ms=5, for_s=5.0)
    r.send(f)
    beats = r.stats_of(0)
    assert len(beats) == count + 1  # one at once, after the command
    assert beats[-1].body["faults"] == (("slow", f.text(), 5.0),)
    assert set(beats[-1].body) == set(n0.stats_body())
    r.run(2.0)
    lefts = [b.body["faults"][0][2] for b in r.stats_of(0)[count:]]
    assert len(lefts) >= 3
    assert lefts == sorted(lefts, reverse=True)
    assert 2.9 <= lefts[-1] < 4.0
    forever = Fault("cut", "partition", groups=(G({2}),))
    r.send(forever)
    body = r.stats_of(0)[-1].body
    assert body["faults"][0] == ("cut", "partition 2", None)  # until healed
    assert body["faults"][1][:2] == ("slow", f.text())
    r.run(4.0)  # slow ends; cut stays
    for i in range(3):
        last = r.stats_of(i)[-1].body
        assert last["faults"] == (("cut", "partition 2", None),)
        assert last["state"] == r.nodes[i].state_name()
        assert last["sent"] > 0
        assert last["received"] > 0
        assert last["rejected"] == 0
        for src, ok, lost, bad, delay_ms in last["links"]:
            assert 0 <= src < 3
            assert src != i
            assert ok >= 0
            assert lost >= 0
            assert bad >= 0
            assert delay_ms >= 0.0
    from_2 = [row for row in r.stats_of(0)[-1].body["links"] if row[0] == 2]
    assert from_2
    assert from_2[0][3] > 0  # robot 0 counts what the partition kept from robot 2


def test_same_seed_same_run_with_faults():
    def run(seed: int) -> list[tuple[Any, ...]]:
        r = Rig("physical", seed)
        r.run(2)
        r.send(Fault("a", "loss", p=0.2))
        r.send(Fault("b", "dup", p=0.3))
        r.send(Fault("c", "delay", ms=40, jitter_ms=40))
        r.send(Fault("d", "reorder", p=0.2))
        r.run(10)
        return trace(r) + [tuple(sorted(n.stats.items())) for n in r.nodes]

    assert run(5) == run(5)
    assert run(5) != run(6)
