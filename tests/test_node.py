"""The robot node on the in-memory bus and a virtual clock: the runtime's logic, fast and deterministic.

End-to-end claims are made over real Zenoh in test_e2e_runtime.py; these tests pin the node's
behaviour exactly (same seed, same run) and reach corner cases at chosen instants.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from swarmrt.core.consensus import Kind
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import MemoryTransport, keys
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.localswarm import LocalSwarm
from swarmrt.wire import BROADCAST, Sealer, generate_key

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
FLAWED = load_spec(SPECS / "paper_flawed.yaml")
CORRECTED = load_spec(SPECS / "paper_corrected.yaml")


def swarm(spec, substrate="physical", seed=1, **kw):
    s = LocalSwarm(spec, load_profile(substrate, spec), seed=seed, **kw)
    s.start()
    return s


@pytest.mark.parametrize("substrate", ["simulation", "physical"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_corrected_design_is_clean_and_makes_progress(substrate, seed):
    s = swarm(CORRECTED, substrate, seed)
    s.run_for(40)
    summary = s.finish()
    assert summary["illegal_meta_states"] == 0
    assert summary["consensus_disagreements"] == 0
    assert summary["rounds_completed"] >= 4
    # every round up to the last completed one had exactly one master (the last may be under way)
    rounds = sorted(int(r) for r in summary["masters"])
    assert rounds[: summary["rounds_completed"]] == list(range(summary["rounds_completed"]))
    assert len(rounds) <= summary["rounds_completed"] + 1


def test_flawed_design_reaches_two_path_finders_on_the_physical_substrate():
    # seed 15: two robots identify the object within one path-finding time of each other (0.87 s in)
    s = swarm(FLAWED, "physical", 15)
    s.run_for(20)
    summary = s.finish()
    assert summary["illegal_meta_states"] >= 1
    iv = summary["illegal_intervals"][0]
    assert iv["invariant"] == "one-path-finder"
    assert len(iv["robots"]) == 2
    assert iv["meta_state"].count("path_finding") == 2
    assert 0 < iv["duration_ms"] < 1000


def test_same_seed_same_run():
    def trace(seed):
        s = swarm(CORRECTED, "physical", seed)
        s.run_for(15)
        return [(r["robot"], r["src"], r["dst"], r["label"], r["round"], r["hlc"]) for r in s.records]

    assert trace(7) == trace(7)
    assert trace(7) != trace(8)


def test_master_killed_while_finding_the_path_rejoins_and_resyncs():
    s = swarm(CORRECTED, "physical", 3)
    killed: list[int] = []

    def watch_for_master() -> None:
        for n in s.nodes:
            if n is not None and n.state_name() == "path_finding" and not killed:
                killed.append(n.me)
                s.crash(n.me)
                s.at(s.clock.now() + 1.5, lambda me=n.me: s.boot(me))
                return
        if not killed:
            s.at(s.clock.now() + 0.001, watch_for_master)

    s.at(0.0, watch_for_master)
    s.run_for(45)
    summary = s.finish()
    assert killed, "no robot became master"
    assert summary["crashes"] == 1
    assert summary["rejoins"] == 1
    assert summary["resyncs"] == 1
    assert summary["consensus_disagreements"] == 0
    assert summary["illegal_meta_states"] == 0
    rounds_after = [r["round"] for r in s.records if r["robot"] == killed[0] and r["restarts"] == 1]
    assert rounds_after
    assert max(rounds_after) >= 2
    assert summary["rounds_completed"] >= 4


def test_forged_and_replayed_messages_are_rejected_and_counted():
    s = swarm(CORRECTED, "physical", 2)
    intruder = MemoryTransport(s.bus, s.swarm)
    wrong = Sealer(generate_key(), s.swarm, 1, 1)
    captured: list[bytes] = []
    intruder.subscribe(keys.BCAST, lambda key, payload: captured.append(payload))
    body = {
        "ballot": [9, 2],
        "master": 1,
        "path": None,
        "extra_ballot": [-1, -1],
        "last_round": -1,
        "last_master": -1,
        "restarted": False,
    }
    from swarmrt.core.hlc import Hlc

    def attack() -> None:
        genuine = list(captured[:5])
        assert len(genuine) == 5
        for i in range(20):
            intruder.publish(keys.BCAST, wrong.seal(BROADCAST, Kind.DECIDE, 0, Hlc(s.clock.wall_ns(), i), body))
        for frame in genuine:
            intruder.publish(keys.BCAST, frame)  # replays of genuine frames
        intruder.publish(keys.msg(0), b"\x00garbage")

    s.at(8.0, attack)
    s.run_for(30)
    summary = s.finish()
    assert captured
    for n in s.nodes:
        assert n is not None
        assert n.opener.rejected["bad-mac"] == 20
        assert n.opener.rejected["replay"] >= 5
        assert n.stats["rejected"] >= 25
    assert s.nodes[0] is not None
    assert s.nodes[0].opener.rejected["short"] == 1
    assert summary["consensus_disagreements"] == 0
    assert summary["illegal_meta_states"] == 0
    assert summary["rounds_completed"] >= 3


def test_own_broadcasts_are_not_counted_as_rejected():
    s = swarm(CORRECTED, "simulation", 1)
    s.run_for(10)
    for n in s.nodes:
        assert n is not None
        assert n.stats["rejected"] == 0
        assert n.stats["sent"] > 0
        assert n.stats["received"] > 0


def test_environment_overrides_change_the_model_and_name_bad_values():
    from swarmrt.core.errors import UsageError
    from swarmrt.runtime.environment import EnvModel, parse_env_overrides

    m = parse_env_overrides(EnvModel(), ["locate=100,50", "weight.reject=0.5", "object_gap_ms=4000,1000", "speed=2"])
    assert m.events["locate"] == (100.0, 50.0)
    assert m.weights["reject"] == 0.5
    assert m.object_gap_ms == (4000.0, 1000.0)
    assert m.speed == 2.0
    for bad, says in [("locate", "KEY=VALUE"), ("speed=-1", "> 0"), ("transported=1,x", "MEAN,STD")]:
        with pytest.raises(UsageError, match=says):
            parse_env_overrides(EnvModel(), [bad])


def test_a_robot_waits_for_the_supervisor_then_boots_and_pulses_its_clock_while_it_has_nothing_to_publish(caplog):
    from swarmrt.runtime.node import NodeConfig
    from swarmrt.wire import Opener

    config = NodeConfig(pulse_s=0.025, await_supervisor_s=5.0)
    s = LocalSwarm(CORRECTED, load_profile("physical", CORRECTED), seed=4, config=config)
    frames: list[tuple[float, int, Kind, tuple[int, int], dict]] = []
    opener = Opener(s.key, s.swarm, s.k)

    def seen(key, payload):
        env = opener.open(payload)
        frames.append((s.clock.now(), env.sender, env.kind, (env.hlc.wall, env.hlc.logical), dict(env.body)))

    watch = MemoryTransport(s.bus, s.swarm)
    watch.subscribe(keys.ALL_STATES, seen)
    s.start()
    s.run_for(1.0)
    assert frames == []  # no supervisor yet: nothing published (it would be lost to it over Zenoh)
    watch.declare_presence(keys.SUPERVISOR_ALIVE)
    s.run_for(4.0)
    for r in range(s.k):
        mine = [f for f in frames if f[1] == r]
        assert mine[0][2] is Kind.TRANSITION
        assert mine[0][4]["label"] == "boot"
        assert mine[0][0] >= 1.0
        # one ordered stream: HLCs never go back, and a pulse's step counts the transitions before it
        assert all(a[3] <= b[3] for a, b in itertools.pairwise(mine))
        steps = 0
        for _, _, kind, _, body in mine:
            if kind is Kind.CLOCK:
                assert body["step"] == steps
            else:
                steps += 1
        # never two pulse periods without a frame, and pulses only where there was nothing else to send
        times = [f[0] for f in mine]
        assert max(b - a for a, b in itertools.pairwise(times)) <= 2 * 0.025 + 1e-9
        assert sum(f[2] is Kind.CLOCK for f in mine) <= 4.0 / 0.025 + 1
    summary = s.finish()
    assert summary["rounds_completed"] >= 1
    assert summary["illegal_meta_states"] == 0
    assert summary["bad_events"] == 0

    # no supervisor at all: the robot boots when the wait is over, and says so
    config = NodeConfig(await_supervisor_s=0.5)
    s = LocalSwarm(CORRECTED, load_profile("physical", CORRECTED), robots=2, seed=4, config=config)
    opener = Opener(s.key, s.swarm, s.k)
    frames.clear()
    watch = MemoryTransport(s.bus, s.swarm)
    watch.subscribe(keys.ALL_STATES, seen)
    with caplog.at_level("WARNING", logger="swarmrt.runtime.node"):  # other tests may quieten "swarmrt"
        s.start()
        s.run_for(1.0)
    assert sorted(f[1] for f in frames if f[4].get("label") == "boot") == [0, 1]
    assert min(f[0] for f in frames) >= 0.5
    assert "no supervisor seen within 0.5 s" in caplog.text
