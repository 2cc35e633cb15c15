"""Strict parsing of robot ids in keys, and presence backed by sealed frames (the pure core).

Keys come from anyone on the Zenoh network, so :func:`swarmrt.core.transport.keys.robot_of` must
return an id or None for *any* string, never raise, and accept only the exact layouts.
:class:`swarmrt.runtime.presence.PresenceTracker` must not count a token as a robot without sealed
frames from it, and must see a robot down when its frames stop even if a token stays.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmrt.core.transport import MemoryBus, MemoryTransport, keys, parse_robot_id
from swarmrt.runtime.presence import Change, PresenceTracker

K = 5
SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
ODD_DIGITS = ["²", "³", "¹", "٣", "۷", "߁", "१", "১", "௫", "๓", "０", "１", "𝟘", "𝟙", "⑤", "²³"]


# --------------------------------------------------------------------------- robot ids in keys


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        ("robot/0/alive", 0),
        ("robot/4/alive", 4),
        ("robot/3/state", 3),
        ("robot/2/stats", 2),
        ("msg/1", 1),
        ("robot/²/alive", None),
        ("robot/٣/alive", None),
        ("robot/１/alive", None),
        ("robot/01/alive", None),
        ("robot/00/alive", None),
        ("robot/5/alive", None),  # not below k
        ("robot/99/alive", None),
        ("robot/" + "9" * 5000 + "/alive", None),
        ("robot//alive", None),
        ("robot/-1/alive", None),
        ("robot/+1/alive", None),
        ("robot/ 1/alive", None),
        ("robot/1 /alive", None),
        ("robot/1_0/alive", None),
        ("robot/1/alive/extra", None),
        ("robot/1/alive/", None),
        ("robot/1", None),
        ("robot/1/other", None),
        ("msg/1/x", None),
        ("msg/", None),
        ("", None),
        ("/", None),
        ("robot", None),
        ("supervisor/alive", None),
    ],
)
def test_robot_of_is_strict(key: str, expected: int | None) -> None:
    assert keys.robot_of(key, K) == expected


def test_robot_of_without_k_still_bounds_the_digits() -> None:
    assert keys.robot_of("robot/123456/alive") == 123456
    assert keys.robot_of("robot/1234567/alive") is None  # more digits than any swarm has robots
    assert keys.robot_of("robot/" + "1" * 10**6 + "/alive") is None  # too long to parse at all


@given(st.text(max_size=40))
def test_robot_of_never_raises_and_agrees_with_the_rule(segment: str) -> None:
    got = keys.robot_of(f"robot/{segment}/alive", K)
    ok = (
        0 < len(segment) <= 6
        and all(c in "0123456789" for c in segment)
        and (segment == "0" or not segment.startswith("0"))
        and int(segment) < K
    )
    assert got == (int(segment) if ok else None)
    if got is not None:
        assert str(got) == segment  # the id names exactly one key: no aliases such as "01"


@given(st.sampled_from(ODD_DIGITS), st.sampled_from(["", "1", "0"]))
def test_unicode_digits_are_not_ids(odd: str, other: str) -> None:
    for text in (odd, other + odd, odd + other):
        assert text.isdigit()  # what the old check accepted ...
        assert parse_robot_id(text, K) is None  # ... and int() then failed on or aliased
        assert keys.robot_of(f"robot/{text}/alive", K) is None


@given(st.lists(st.text(alphabet="robt/alive0123²", max_size=8), max_size=6).map("/".join))
def test_any_key_shape_is_an_id_or_none(key: str) -> None:
    got = keys.robot_of(key, K)
    assert got is None or (0 <= got < K and key in {f"robot/{got}/{s}" for s in ("alive", "state", "stats")})


@given(st.integers(min_value=0, max_value=10**30))
def test_huge_numbers_are_rejected_above_k(n: int) -> None:
    assert keys.robot_of(f"robot/{n}/alive", K) == (n if n < K else None)


# --------------------------------------------------------------------------- the tracker


def test_a_token_counts_only_with_sealed_frames() -> None:
    p = PresenceTracker(3, 3.0)
    assert p.token("robot/1/alive", True, 0.0) == []  # an outsider's token, or a robot not booted yet
    assert p.counts["unproven-token"] == 1
    assert not p.is_up(1)
    assert p.sealed(1, 7, 0.5) == [Change(1, True, "proven")]
    assert p.up() == {1}
    # the order may be the other way round: a frame first, its token after
    assert p.sealed(2, 9, 1.0) == []
    assert p.token("robot/2/alive", True, 1.1) == [Change(2, True, "proven")]


def test_a_stale_frame_does_not_prove_a_later_token() -> None:
    p = PresenceTracker(3, 3.0)
    p.sealed(0, 1, 0.0)
    assert p.token("robot/0/alive", True, 3.0) == []  # the frame is 3 s old: not evidence any more
    assert p.counts["unproven-token"] == 1


def test_down_when_the_token_goes_or_the_frames_stop() -> None:
    p = PresenceTracker(3, 3.0)
    for r in (0, 1):
        p.token(f"robot/{r}/alive", True, 0.0)
        p.sealed(r, 1, 0.0)
    assert p.up() == {0, 1}
    assert p.token("robot/0/alive", False, 1.0) == [Change(0, False, "token-lost")]
    # robot 1 killed while a forged token keeps its key alive: no DELETE comes, its frames stop
    p.sealed(1, 1, 1.0)
    assert p.next_expiry() == pytest.approx(4.0)
    assert p.expire(3.9) == []
    assert p.expire(4.0) == [Change(1, False, "silent")]
    assert p.up() == frozenset()
    assert p.next_expiry() is None
    assert p.counts["silent"] == 1
    assert p.counts["token-lost"] == 1
    # a late frame of the same incarnation brings it back while its token is there (it was only slow)
    assert p.sealed(1, 1, 5.0) == [Change(1, True, "proven")]
    # the token already gone: frames alone never make a robot up
    assert p.sealed(0, 1, 5.0) == []


def test_a_newer_incarnation_while_up_is_a_crash_and_a_rejoin() -> None:
    p = PresenceTracker(2, 3.0)
    p.token("robot/1/alive", True, 0.0)
    p.sealed(1, 100, 0.0)
    # killed and restarted within the timeout, its token never seen to go (a forger held the key)
    assert p.sealed(1, 200, 1.0) == [Change(1, False, "restarted"), Change(1, True, "proven")]
    assert p.sealed(1, 100, 1.1) == []  # the old incarnation's frame changes nothing
    assert p.is_up(1)


def test_bad_keys_are_counted_and_rate_logged_never_raised(caplog: pytest.LogCaptureFixture) -> None:
    p = PresenceTracker(3, 3.0, who="supervisor")
    bad = ["robot/²/alive", "robot/99/alive", "robot/01/alive", "robot/1/alive/x", "", "robot/1/state"]
    with caplog.at_level(logging.WARNING, logger="swarmrt.runtime.presence"):
        for i in range(300):
            assert p.token(bad[i % len(bad)], True, float(i)) == []
    assert p.counts["bad-key"] == 300
    assert p.up() == frozenset()
    lines = [r for r in caplog.records if "ignored a liveliness sample" in r.getMessage()]
    assert 10 <= len(lines) <= 13  # the first ten, then one per hundred
    assert "'robot/²/alive'" in lines[0].getMessage()
    assert "supervisor" in lines[0].getMessage()


def test_timeout_zero_trusts_tokens_alone_but_still_parses_strictly() -> None:
    p = PresenceTracker(2, 0.0)
    assert p.token("robot/0/alive", True, 0.0) == [Change(0, True, "token")]
    assert p.token("robot/٣/alive", True, 0.0) == []
    assert p.expire(1e9) == []
    assert p.next_expiry() is None
    assert p.token("robot/0/alive", False, 1.0) == [Change(0, False, "token-lost")]


def test_odd_senders_and_arguments() -> None:
    p = PresenceTracker(2, 1.0)
    assert p.sealed(-2, 1, 0.0) == []
    assert p.sealed(2, 1, 0.0) == []
    assert p.sealed(True, 1, 0.0) == []
    for robots, timeout in ((0, 1.0), (True, 1.0), (2, -1.0), (2, float("nan")), (2, float("inf"))):
        with pytest.raises(ValueError):
            PresenceTracker(robots, timeout)


def test_memory_bus_tokens_aggregate_like_zenoh() -> None:
    """The in-memory adapter reports a key down only when its last holder goes, as Zenoh does."""
    bus = MemoryBus()
    seen: list[tuple[str, bool]] = []
    watcher = MemoryTransport(bus, "s")
    watcher.watch_presence(keys.ALL_ALIVE, lambda key, alive: seen.append((key, alive)))
    real, forger = MemoryTransport(bus, "s"), MemoryTransport(bus, "s")
    real.declare_presence(keys.alive(1))
    forger.declare_presence(keys.alive(1))
    real.close()
    assert seen == [("robot/1/alive", True)]  # the kill is hidden from the token
    forger.close()
    assert seen == [("robot/1/alive", True), ("robot/1/alive", False)]


# --------------------------------------------------------------------------- the robots' own view


def _local(presence_timeout_s: float) -> Any:
    from swarmrt.core.spec import load_spec
    from swarmrt.runtime.node import NodeConfig
    from swarmrt.runtime.substrate import load_profile
    from swarmrt.sim.localswarm import LocalSwarm

    spec = load_spec(SPECS / "paper_corrected.yaml")
    config = NodeConfig(start_at_ns=1_700_000_000_000_000_000, presence_timeout_s=presence_timeout_s)
    s = LocalSwarm(spec, load_profile("physical", spec), seed=1, config=config)
    s.start()
    return s


def test_a_forged_token_does_not_keep_a_dead_peer_up_for_the_robots() -> None:
    s = _local(3.0)
    forger = MemoryTransport(s.bus, s.swarm)  # an outsider: no key, only a token on robot 1's key
    forger.declare_presence(keys.alive(1))
    forger.declare_presence("robot/²/alive")
    s.run_for(2.0)
    node0 = s.nodes[0]
    assert node0 is not None
    assert node0.seen_up.get(1) is True
    assert node0.stats["handler-errors"] == 0
    assert node0.presence.counts["bad-key"] == 1
    s.crash(1)  # its token goes, the forger's stays: the bus reports no loss
    s.run_for(1.9)
    assert node0.seen_up.get(1) is True  # its last heartbeat, at most 1 s before the crash, is 3 s fresh
    s.run_for(1.2)
    assert node0.seen_up.get(1) is False
    assert node0.presence.counts["silent"] == 1
    assert node0.snapshot()["peers_up"] == [2]
    # the peer restarts: its heartbeats prove it again, under a new incarnation
    s.boot(1)
    s.run_for(1.5)
    assert node0.seen_up.get(1) is True


def test_tokens_alone_are_trusted_only_when_asked() -> None:
    s = _local(0.0)
    forger = MemoryTransport(s.bus, s.swarm)
    forger.declare_presence(keys.alive(1))
    s.run_for(1.0)
    s.crash(1)
    s.run_for(6.0)
    node0 = s.nodes[0]
    assert node0 is not None
    assert node0.seen_up.get(1) is True  # what a forged token does to a trusting robot


def test_presence_timeout_needs_heartbeats_more_often() -> None:
    from swarmrt.runtime.node import NodeConfig

    with pytest.raises(ValueError, match="needs heartbeats"):
        _local_with(NodeConfig(presence_timeout_s=1.0, stats_s=1.0))
    with pytest.raises(ValueError, match="needs heartbeats"):
        _local_with(NodeConfig(presence_timeout_s=3.0, stats_s=0.0))


def _local_with(config: Any) -> Any:
    from swarmrt.core.spec import load_spec
    from swarmrt.runtime.substrate import load_profile
    from swarmrt.sim.localswarm import LocalSwarm

    spec = load_spec(SPECS / "paper_corrected.yaml")
    s = LocalSwarm(spec, load_profile("physical", spec), seed=1, config=config)
    s.start()
    return s


# --------------------------------------------------------------------------- the supervisor


def test_the_supervisor_survives_bad_keys_and_raising_inputs_and_needs_sealed_frames() -> None:
    from swarmrt.core.clock import WallClock
    from swarmrt.core.consensus import Kind
    from swarmrt.core.hlc import Hlc
    from swarmrt.core.spec import load_spec
    from swarmrt.runtime.monitor import Monitor
    from swarmrt.runtime.supervisor import Supervisor
    from swarmrt.wire import BROADCAST, SUPERVISOR, Opener, Sealer, generate_key

    spec = load_spec(SPECS / "paper_corrected.yaml")
    bus, key, clock = MemoryBus(), generate_key(), WallClock()
    sup = Supervisor(
        Monitor(spec, 3),
        MemoryTransport(bus, "s"),
        clock,
        Opener(key, "s", 3),
        Sealer(key, "s", SUPERVISOR, 1),
        3,
        echo=False,
        presence_timeout_s=0.5,
    )
    sup.start()
    forger = MemoryTransport(bus, "s")
    for bad in ("robot/²/alive", "robot/99/alive", "robot/01/alive", "robot/1/alive/x"):
        forger.declare_presence(bad)
    forger.declare_presence(keys.alive(1))
    sup._post("frame", lambda: 1 / 0)  # a bug in handling one input
    clock.run(until=clock.now() + 0.3)
    assert sup.counts["handler_errors"] == 1
    assert sup.presence.counts["bad-key"] == 3  # robot/1/alive/x is no liveliness key we watch
    assert sup.monitor.alive() == frozenset()  # the forged robot/1/alive proves nothing
    # robot 1's sealed frames make it count; when they stop, it is down although the token stays
    robot1 = Sealer(key, "s", 1, 7)
    robot = MemoryTransport(bus, "s")
    pulse = robot1.seal(BROADCAST, Kind.CLOCK, 0, Hlc(clock.wall_ns(), 0), {"restarts": 0, "step": 0})
    robot.publish(keys.state(1), pulse)
    clock.run(until=clock.now() + 0.2)
    assert sup.monitor.alive() == {1}
    clock.run(until=clock.now() + 0.6)
    assert sup.monitor.alive() == frozenset()
    crash = [v for v in sup.verdicts if v.verdict == "crash"]
    assert len(crash) == 1
    assert "no sealed frame for 0.5 s" in crash[0].text
    report = sup.report()
    assert report["presence"]["bad-key"] == 3
    assert report["presence"]["silent"] == 1
    assert report["handler_errors"] == 1


# --------------------------------------------------------------------------- the dashboard


def test_the_dashboard_counts_bad_keys_survives_raising_inputs_and_shows_a_silent_robot_crashed() -> None:
    import io
    import time

    from rich.console import Console

    from swarmrt.core.consensus import Kind
    from swarmrt.core.hlc import Hlc
    from swarmrt.ops import dash
    from swarmrt.ops.dashboard import render
    from swarmrt.runtime.zenoh_transport import ZenohOptions
    from swarmrt.wire import BROADCAST, Sealer, generate_key

    key = generate_key()
    d = dash.Dash(dash.Target("s", key, str(SPECS / "paper_corrected.yaml"), 3, ZenohOptions(), 3.0))
    now = time.time()
    boot = {"src": "idle", "dst": "idle", "label": "boot", "master": -1, "path": None, "restarts": 0, "step": 0}
    frame = Sealer(key, "s", 1, 5).seal(BROADCAST, Kind.TRANSITION, 0, Hlc(time.time_ns(), 0), boot)
    for bad in ("robot/²/alive", "robot/99/alive", "robot/1/alive/x"):
        d.apply("alive", (bad, True), now)
    d.apply("alive", ("robot/2/alive", True), now)  # a token alone: robot 2 stays unknown
    d.apply("alive", ("robot/1/alive", True), now)
    d.apply("state", frame, now)
    d.put("alive", None)  # malformed: handling it raises, the dashboard carries on
    d.drain()
    snap = d.model.snapshot(now)
    assert snap.bad_keys == 3
    assert snap.errors == 1
    assert [r.status for r in snap.robots] == ["unknown", "alive", "unknown"]
    # robot 1 goes silent while its token stays: crashed after the timeout
    d._presence(d.presence.expire(now + 3.5), now + 3.5)
    assert d.model.snapshot(now + 3.5).robots[1].status == "crashed"
    console = Console(width=200, record=True, file=io.StringIO())
    console.print(render(d.model.snapshot(now + 3.5)))
    head = console.export_text().splitlines()[0]
    assert "bad keys 3" in head, head
    assert "errors 1" in head, head


# --------------------------------------------------------------------------- the flags


@pytest.mark.parametrize(
    ("tool", "flag", "value", "says"),
    [
        ("supervisor", "--presence-timeout-s", "-1", "--presence-timeout-s -1: expected a number of seconds >= 0"),
        ("supervisor", "--presence-timeout-s", "nan", "--presence-timeout-s nan: expected a number of seconds >= 0"),
        ("robot", "--presence-timeout", "-1", "--presence-timeout -1: expected a number of seconds >= 0"),
        ("robot", "--presence-timeout", "0.5", "must be 0 or more than the heartbeat period (1 s)"),
        ("dash", "--presence-timeout", "inf", "--presence-timeout inf: expected a number of seconds >= 0"),
    ],
)
def test_a_bad_presence_timeout_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], tool: str, flag: str, value: str, says: str
) -> None:
    from robots import process
    from swarmrt.ops import dash
    from swarmrt.runtime import supervisor

    key = tmp_path / "k.key"
    key.write_text("ab" * 32)
    spec = str(SPECS / "paper_corrected.yaml")
    common = ["--spec", spec, "--key-file", str(key), flag, value]
    try:  # a program's parser may exit with the usage error's code, as the process would
        if tool == "supervisor":
            rc = supervisor.main([*common, "--run-dir", str(tmp_path)])
        elif tool == "robot":
            rc = process.main(["--id", "0", "--substrate", "physical", *common, "--run-dir", str(tmp_path)])
        else:
            rc = dash.main(["--swarm", "s", "--once", *common])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert says in err, err
    assert "\n" not in err, err


# --------------------------------------------------------------------------- what Zenoh does with a forged token


@pytest.mark.timeout(60)
def test_zenoh_aggregates_tokens_on_one_key_so_a_forger_hides_deaths_but_fakes_none() -> None:
    """The premise of the design, on real Zenoh sessions: the key is down only when its last holder goes."""
    import time

    from swarmrt.runtime.zenoh_transport import ZenohTransport, free_tcp_ports, mesh

    opts = mesh(free_tcp_ports(3))
    seen: list[tuple[str, bool]] = []
    watcher = ZenohTransport("agg", opts[0])
    real = ZenohTransport("agg", opts[1])
    forger = ZenohTransport("agg", opts[2])
    try:
        watcher.watch_presence(keys.ALL_ALIVE, lambda key, alive: seen.append((key, alive)))
        real.declare_presence(keys.alive(1))
        forger.declare_presence(keys.alive(1))
        deadline = time.monotonic() + 10
        while not seen and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        assert seen == [("robot/1/alive", True)]
        forger.close()  # the forger withdraws: the real robot's token keeps the key alive
        time.sleep(1.5)
        assert seen == [("robot/1/alive", True)]
        forger = ZenohTransport("agg", opts[2])
        forger.declare_presence(keys.alive(1))
        time.sleep(1.0)
        real.close()  # the real robot dies: the forged token hides it -- hence the sealed frames
        time.sleep(1.5)
        assert seen == [("robot/1/alive", True)]
        forger.close()
        deadline = time.monotonic() + 10
        while len(seen) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert seen == [("robot/1/alive", True), ("robot/1/alive", False)]
    finally:
        for t in (watcher, real, forger):
            t.close()
