"""The deterministic simulator (:mod:`swarmrt.sim.engine`): one seed is one run, faults as in the live system,
the event log.

Everything here runs on virtual time in this process (plus two short subprocesses for the
cross-process determinism check); the whole module takes a few seconds.
"""

from __future__ import annotations

import itertools
import logging
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Spec, load_spec
from swarmrt.runtime.judge import SAFETY_VERDICTS
from swarmrt.runtime.substrate import Profile, load_profile
from swarmrt.sim.engine import Sim, SimResult
from swarmrt.sim.scenario import Scenario, load_scenario, parse_scenario

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parent.parent
FAULTS = ROOT / "swarmrt" / "ops" / "scenarios"
CORRECTED = ROOT / "robots" / "specs" / "paper_corrected.yaml"
FLAWED = ROOT / "robots" / "specs" / "paper_flawed.yaml"

# A scenario with every network fault the sim carries out, a partition and a crash with restart.
MIXED = {
    "name": "mixed",
    "steps": [
        {"id": "lossy", "at": 2, "do": "loss", "p": 0.3, "for": 3},
        {"id": "cut", "at": 6, "do": "partition", "isolate": 1, "for": 3},
        {"id": "crash0", "at": 10, "do": "kill", "robot": 0, "for": 2},
        {"id": "skewed", "at": 13, "do": "skew", "robot": 2, "ms": 500, "for": 2},
        {"id": "dups", "at": 14, "do": "dup", "p": 0.3, "for": 2},
        {"id": "shuffle", "at": 15, "do": "reorder", "p": 0.3, "for": 2},
        {"id": "slow", "at": 16, "do": "delay", "ms": 200, "jitter": 50, "for": 2},
    ],
}


@pytest.fixture(autouse=True)
def quiet_logs() -> Iterator[None]:
    """The fault-command and world-pause log lines are expected here; keep the output readable."""
    loggers = [logging.getLogger(n) for n in ("swarmrt", "world", "robots")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    yield
    for lg, lv in zip(loggers, levels, strict=True):
        lg.setLevel(lv)


@pytest.fixture(scope="module")
def corrected() -> Spec:
    return load_spec(CORRECTED)


@pytest.fixture(scope="module")
def physical(corrected: Spec) -> Profile:
    return load_profile("physical", corrected)


def mixed() -> Scenario:
    return parse_scenario(MIXED)


def shipped(name: str) -> tuple[Scenario, int, float]:
    sc = load_scenario(FAULTS / f"{name}.yaml")
    return sc, int(sc.swarm["seed"]), float(sc.swarm["duration"])


def kinds(r: SimResult, kind: str) -> list[dict[str, Any]]:
    return [e for e in r.events if e["kind"] == kind]


# --------------------------------------------------------------------------- determinism


def test_same_seed_twice_in_one_process_gives_the_same_events_and_digest(corrected: Spec, physical: Profile) -> None:
    a = Sim(corrected, physical, seed=3).play(mixed(), 30)
    b = Sim(corrected, physical, seed=3).play(mixed(), 30)
    assert a.events == b.events
    assert a.digest() == b.digest()
    assert len(a.events) > 50  # a run with something in it, not two empty logs


def test_different_seeds_give_different_digests(corrected: Spec, physical: Profile) -> None:
    digests = {Sim(corrected, physical, seed=s).play(mixed(), 20).digest() for s in (1, 2, 3, 4)}
    assert len(digests) == 4


def test_the_digest_depends_on_every_event(corrected: Spec, physical: Profile) -> None:
    r = Sim(corrected, physical, seed=5).play(None, 10)
    before = r.digest()
    r.events[len(r.events) // 2]["t"] += 1e-6
    assert r.digest() != before


CROSS_PROCESS = r"""
import logging, sys
for name in ("swarmrt", "world", "robots"):
    logging.getLogger(name).setLevel(logging.ERROR)
from swarmrt.sim.scenario import load_scenario, parse_scenario
from swarmrt.sim.engine import Sim
from swarmrt.core.spec import load_spec
from swarmrt.runtime.substrate import load_profile

spec = load_spec(sys.argv[1])
physical = load_profile("physical", spec)
simulation = load_profile("simulation", spec)
mixed = parse_scenario(eval(sys.argv[2]))
partition = load_scenario(sys.argv[3])
print("mixed", Sim(spec, physical, seed=3).play(mixed, 30).digest())
print("partition", Sim(spec, physical, seed=13).play(partition, 34).digest())
print("simulation", Sim(spec, simulation, seed=13).play(mixed, 30).digest())
print("world", Sim(spec, physical, seed=3, world=True).play(None, 2).digest())
"""


def digests_in_subprocess(hash_seed: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    partition = FAULTS / "partition-isolates-master.yaml"
    p = subprocess.run(
        [sys.executable, "-c", CROSS_PROCESS, str(CORRECTED), repr(MIXED), str(partition)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    out = dict(line.split(" ", 1) for line in p.stdout.splitlines() if line.strip())
    assert set(out) == {"mixed", "partition", "simulation", "world"}, p.stdout
    return out


def test_determinism_across_processes_whatever_the_hash_seed(corrected: Spec, physical: Profile) -> None:
    """Set and dict orders of str keys change with PYTHONHASHSEED; the digests must not."""
    a = digests_in_subprocess("0")
    b = digests_in_subprocess("12345")
    assert a == b
    # and this process (its own hash seed) agrees too
    assert a["mixed"] == Sim(corrected, physical, seed=3).play(mixed(), 30).digest()


# --------------------------------------------------------------------------- the shipped scenarios


@pytest.mark.parametrize("name", ["partition-isolates-master", "loss-bursts"])
def test_corrected_design_is_safe_and_live_under_a_shipped_scenario(
    corrected: Spec, physical: Profile, name: str
) -> None:
    sc, seed, duration = shipped(name)
    r = Sim(corrected, physical, robots=int(sc.swarm["robots"]), seed=seed).play(sc, duration)
    assert r.safe, r.safety_violations
    assert r.summary["illegal_meta_states"] == 0
    assert r.summary["consensus_disagreements"] == 0
    assert r.summary["rounds_completed"] >= max(sc.checks.min_rounds, 2)
    assert r.unfired == []
    assert kinds(r, "fault"), "the scenario's faults were carried out"
    assert r.last_fault_end_s > 0
    assert sc.checks.live_within_s is not None
    assert r.live_after(r.last_fault_end_s, sc.checks.live_within_s), (r.last_fault_end_s, r.progress_s)
    assert r.speedup > 1


def test_partition_isolates_the_robot_that_became_master(corrected: Spec, physical: Profile) -> None:
    sc, seed, duration = shipped("partition-isolates-master")
    r = Sim(corrected, physical, seed=seed).play(sc, duration)
    (fault,) = kinds(r, "fault")
    assert fault["id"] == "isolate-master"
    entered = [e for e in kinds(r, "transition") if e["dst"] == "path_finding" and e["t"] >= 2]
    assert entered, "somebody became master after 2 s"
    first = entered[0]
    assert fault["what"].startswith(f"partition {first['robot']}|")
    assert abs(fault["t"] - first["t"]) < 0.05  # at the tick that saw it


def test_flawed_design_is_caught_on_physical_seed_15() -> None:
    spec = load_spec(FLAWED)
    r = Sim(spec, load_profile("physical", spec), seed=15).play(None, 30)
    assert r.summary["illegal_meta_states"] >= 1
    assert "illegal-meta-state" in {v["verdict"] for v in kinds(r, "verdict")}
    assert not r.safe
    assert {v["verdict"] for v in r.safety_violations} <= SAFETY_VERDICTS


# --------------------------------------------------------------------------- faults


def test_kill_with_for_crashes_then_restarts_the_robot(corrected: Spec, physical: Profile) -> None:
    sc = parse_scenario({"name": "k", "steps": [{"id": "k1", "at": 4, "do": "kill", "robot": 1, "for": 3}]})
    r = Sim(corrected, physical, seed=7).play(sc, 20)
    lifecycle = [(e["kind"], e["t"]) for e in r.events if e["kind"] in ("crash", "boot") and e["robot"] == 1]
    assert [k for k, _ in lifecycle] == ["boot", "crash", "boot"]
    (_, t_boot0), (_, t_crash), (_, t_boot1) = lifecycle
    assert t_boot0 == 0.0
    assert t_crash == pytest.approx(4.0, abs=0.02)
    assert t_boot1 == pytest.approx(7.0, abs=0.02)
    boots = [e for e in kinds(r, "boot") if e["robot"] == 1]
    assert [b["restarts"] for b in boots] == [0, 1]
    seen = {v["verdict"] for v in kinds(r, "verdict") if 1 in v["robots"]}
    assert {"crash", "rejoin", "resynced"} <= seen, seen
    assert r.summary["crashes"] == 1
    assert r.summary["rejoins"] == 1
    assert r.summary["resyncs"] == 1
    assert r.safe
    # the restarted robot runs again
    assert any(e["robot"] == 1 and e["t"] > t_boot1 and e["label"] != "boot" for e in kinds(r, "transition"))


def test_kill_without_for_leaves_the_robot_down(corrected: Spec, physical: Profile) -> None:
    sc = parse_scenario({"name": "k", "steps": [{"at": 3, "do": "kill", "robot": 2}]})
    r = Sim(corrected, physical, seed=7).play(sc, 12)
    assert [e["kind"] for e in r.events if e["kind"] in ("crash", "boot") and e["robot"] == 2] == ["boot", "crash"]
    assert not any(e["robot"] == 2 and e["t"] > 3.01 for e in kinds(r, "transition"))
    assert r.safe


@pytest.mark.parametrize("do", ["stop", "cont"])
def test_process_signal_steps_are_refused_before_the_run(corrected: Spec, physical: Profile, do: str) -> None:
    step: dict[str, Any] = {"id": "sig", "at": 2, "do": do, "robot": 1}
    if do == "stop":
        step["for"] = 2
    sim = Sim(corrected, physical, seed=1)
    with pytest.raises(UsageError, match=rf"{do} needs a real process.*kill"):
        sim.play(parse_scenario({"name": "p", "steps": [step]}), 10)
    assert sim.events == []  # refused up front: nothing ran


def test_shipped_frozen_robot_scenario_is_refused(corrected: Spec, physical: Profile) -> None:
    sc, seed, duration = shipped("frozen-robot")
    with pytest.raises(UsageError, match="stop"):
        Sim(corrected, physical, seed=seed).play(sc, duration)


def test_a_when_step_that_never_fires_is_reported_unfired(corrected: Spec, physical: Profile) -> None:
    sc = parse_scenario(
        {"name": "u", "steps": [{"id": "never", "at": 1, "do": "kill", "robot": 1, "when": {"enters": "nowhere"}}]}
    )
    r = Sim(corrected, physical, seed=5).play(sc, 5)
    assert r.unfired == ["never"]
    assert not kinds(r, "crash")


# --------------------------------------------------------------------------- the event log


def test_event_log_has_transitions_faults_verdicts_in_time_order(corrected: Spec, physical: Profile) -> None:
    r = Sim(corrected, physical, seed=3).play(mixed(), 30)
    by_kind: dict[str, list[float]] = {}
    for e in r.events:
        assert isinstance(e["t"], float | int), e
        assert 0.0 <= e["t"] <= 30.0 + 1e-6, e
        by_kind.setdefault(e["kind"], []).append(e["t"])
    assert {"transition", "fault", "verdict", "boot", "crash"} <= set(by_kind), set(by_kind)
    for kind, ts in by_kind.items():
        assert all(a <= b for a, b in itertools.pairwise(ts)), f"{kind} times go backwards: {ts}"
    faults = {e["id"] for e in kinds(r, "fault")}
    assert faults == {"lossy", "cut", "skewed", "dups", "shuffle", "slow"}  # the kill shows as crash/boot
    t = kinds(r, "transition")[5]
    assert {"robot", "src", "dst", "label", "round", "hlc"} <= set(t)
    assert "wall_ns" not in t
    v = kinds(r, "verdict")[0]
    assert {"verdict", "text", "robots"} <= set(v)
    assert r.verdicts == kinds(r, "verdict")
    assert r.progress_s == [e["t"] for e in kinds(r, "transition") if e["label"] in corrected.progress]
    assert r.progress_s, "rounds completed"


def test_result_fields(corrected: Spec, physical: Profile) -> None:
    r = Sim(corrected, physical, seed=2).play(None, 15)
    assert (r.seed, r.design, r.substrate, r.robots, r.variant) == (2, corrected.name, "physical", 3, "correct")
    assert r.sim_s == 15
    assert r.wall_s > 0
    assert r.speedup == pytest.approx(15 / r.wall_s)
    assert r.last_fault_end_s == 0.0
    assert r.unfired == []
    assert r.summary["rounds_completed"] >= 1
    assert r.live_after(0.0, 15.0)
    assert not r.live_after(15.0, 5.0)


def test_simulation_substrate_and_other_swarm_sizes(corrected: Spec) -> None:
    sim_profile = load_profile("simulation", corrected)
    r = Sim(corrected, sim_profile, seed=5).play(mixed(), 30)
    assert r.substrate == "simulation"
    assert r.safe
    assert r.summary["rounds_completed"] >= 1
    physical = load_profile("physical", corrected)
    for k in (2, 5):
        sc = parse_scenario(
            {
                "name": "k",
                "steps": [
                    {"at": 1, "do": "partition", "isolate": k - 1, "for": 2},
                    {"at": 4, "do": "kill", "robot": k - 1, "for": 2},
                ],
            }
        )
        r = Sim(corrected, physical, robots=k, seed=5).play(sc, 30)
        assert r.robots == k, (k, r.summary)
        assert r.safe, (k, r.summary)
        assert r.summary["rounds_completed"] >= 1, (k, r.summary)


# --------------------------------------------------------------------------- the world


def test_world_run_is_short_safe_and_deterministic(corrected: Spec, physical: Profile) -> None:
    sc = parse_scenario(
        {
            "name": "w",
            "steps": [
                {"id": "k1", "at": 1, "do": "kill", "robot": 1, "for": 1},
                {"id": "pw", "at": 2.5, "do": "pause-world", "for": 0.5},
            ],
        }
    )
    a = Sim(corrected, physical, seed=5, world=True).play(sc, 3)
    b = Sim(corrected, physical, seed=5, world=True).play(sc, 3)
    assert a.digest() == b.digest()
    assert a.safe
    assert [e["kind"] for e in a.events if e.get("robot") == 1 and e["kind"] in ("crash", "boot")] == [
        "boot",
        "crash",
        "boot",
    ]
    assert any(e["kind"] == "fault" and e["what"].startswith("pause-world") for e in a.events)
    assert kinds(a, "transition")
    c = Sim(corrected, physical, seed=6, world=True).play(sc, 3)
    assert c.digest() != a.digest()


def test_pause_world_needs_the_world(corrected: Spec, physical: Profile) -> None:
    with pytest.raises(UsageError, match="pause-world needs the world"):
        Sim(corrected, physical, seed=1).pause_world(1.0)


def test_world_server_accepts_the_robots_commands(corrected: Spec) -> None:
    sim = Sim(corrected, load_profile("simulation", corrected), seed=1, world=True)
    sim.start()
    sim.run_for(0.5)
    before = {i: e.poses()[i] for i, e in sim.world_envs.items()}
    sim.run_for(2.5)
    after = {i: e.poses()[i] for i, e in sim.world_envs.items()}
    server = sim.world_server
    assert dict(server.opener.rejected) == {}, dict(server.opener.rejected)  # actual: {'future-timestamp': ~180}
    assert server.stats["commands"] > 0
    assert any(before[i][:2] != after[i][:2] for i in before), "some robot drove somewhere"


def _world_run(spec: Spec, profile: Profile, seed: int, seconds: float, *, gated: bool) -> tuple[SimResult, Sim]:
    sim = Sim(spec, profile, seed=seed, world=True)
    if not gated:
        sim.world_server.camera_wanted = None  # draw every robot's camera, as the live world server does
    return sim.play(None, seconds), sim


@pytest.mark.parametrize("seed", [1, 4])
def test_the_simulator_draws_only_the_cameras_that_matter_and_nothing_the_robots_do_changes(
    corrected: Spec, physical: Profile, seed: int
) -> None:
    """Frames for robots that are not looking are not drawn; the run is the one with every frame drawn."""
    gated, gsim = _world_run(corrected, physical, seed, 45, gated=True)
    full, fsim = _world_run(corrected, physical, seed, 45, gated=False)
    assert kinds(gated, "transition"), "the swarm did something"
    assert any(e["dst"] == "path_following" for e in kinds(gated, "transition")), "a round completed"
    assert gated.digest() == full.digest()
    g, f = gsim.world_server.stats, fsim.world_server.stats
    # (the full run's first frames fall due at start, before any robot has booted)
    assert g["frames_unwanted"] > 10 * max(1, f["frames_unwanted"])
    assert g["frames"] + g["frames_unwanted"] == f["frames"] + f["frames_unwanted"]
    assert g["topdowns"] == 0  # nobody reads the map in the simulator
    # the frames the full run drew for robots that were not looking were opened and ignored
    ignored = sum(e.frames_ignored for e in fsim.world_envs.values())
    assert ignored > 0
    assert sum(e.frames_ignored for e in gsim.world_envs.values()) == 0
