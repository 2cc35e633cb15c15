"""The gallery of designs (robots/specs/examples/): each repairs to its committed file, or repair refuses and says why.

And held rounds, the repair of critical sections: a design whose winner stays in the
illegal states after the decision (the charging dock) is repaired with a release,
and the repaired file is safe under async semantics with a crash, where consensus
that ended with the winner's announcement was not.  The crash model is the same in
the checker, the simulator and the robot process: what a robot keeps across a
restart (its durable record), and where it restarts from it.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterator
from pathlib import Path

import pytest

from robots.process import FileStore
from swarmrt.core.consensus import Phase
from swarmrt.core.executor import Robot
from swarmrt.core.spec import Spec, load_spec
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.engine import Sim
from swarmrt.verify.asynccheck import AsyncCounterexample, check_async
from swarmrt.verify.asyncsem import AsyncOptions, AsyncSystem, Down
from swarmrt.verify.checker import check
from swarmrt.verify.cutoff import cutoff
from swarmrt.verify.repair import RepairError, repair, to_yaml
from swarmrt.verify.timeline import render_result

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "robots" / "specs" / "examples"

# name -> the release channel repair must find ("" : a one-shot role, the round ends with the result)
REPAIRED = {
    "recruiter": "",
    "charging_dock": "free",
    "two_chargers": "unplugged",
    "crate_sequence": "dropped",
}
REFUSED = {
    "not_a_race": r"fails at k=2 \(deadlock\) but breaks no invariant",
    "unicast_result": r"unicast channel 'job'.*'job' must be broadcast",
    "lift_pair": r"no robot entered \{lifting\} by an internal event",
}


@pytest.fixture(autouse=True)
def quiet_logs() -> Iterator[None]:
    logging.disable(logging.WARNING)
    yield
    logging.disable(logging.NOTSET)


def test_every_design_of_the_gallery_is_tested() -> None:
    names = {p.name.removesuffix(".yaml") for p in EXAMPLES.glob("*.yaml") if not p.name.endswith(".repaired.yaml")}
    assert names == set(REPAIRED) | set(REFUSED)
    assert {p.name.removesuffix(".repaired.yaml") for p in EXAMPLES.glob("*.repaired.yaml")} == set(REPAIRED)
    for name in names:  # each says what race it has, or why it has none
        assert (EXAMPLES / f"{name}.yaml").read_text().startswith("# ")


@pytest.mark.parametrize("name", sorted(REPAIRED))
def test_each_design_repairs_to_its_committed_file_clean_for_every_k(name: str) -> None:
    result = repair(load_spec(EXAMPLES / f"{name}.yaml"))
    assert result.changed, result.table()
    assert result.clean, result.table()
    assert not all(r.clean for r in result.before)
    assert to_yaml(result.spec) == (EXAMPLES / f"{name}.repaired.yaml").read_text()
    fixed = load_spec(EXAMPLES / f"{name}.repaired.yaml")
    assert fixed.consensus is not None
    assert fixed.consensus.release == REPAIRED[name]
    every = cutoff(fixed)
    assert all(v.all_k for v in every.verdicts if not v.verdict.startswith("livelock")), every.summary
    assert "holds for every k" in every.summary


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_repair_refuses_what_it_cannot_repair_and_says_why(name: str) -> None:
    with pytest.raises(RepairError, match=REFUSED[name]):
        repair(load_spec(EXAMPLES / f"{name}.yaml"))


def test_a_winner_that_can_claim_again_before_it_releases_is_refused() -> None:
    dock = load_spec(EXAMPLES / "charging_dock.yaml")
    # the winner, charging, also listens for another robot's "taken": it could join a round while it holds one
    extra = dataclasses.replace(dock.transitions[5], src="charging", index=len(dock.transitions))
    stay = r"\{charging, claimed, low, working\}"
    with pytest.raises(RepairError, match=rf"before it sends 'free' the winner can reach {stay}, where it could claim"):
        repair(dataclasses.replace(dock, transitions=(*dock.transitions, extra)))


def test_a_stay_with_no_release_is_refused() -> None:
    dock = load_spec(EXAMPLES / "charging_dock.yaml")
    # followers wait for nothing the winner sends when it leaves
    kept = tuple(t for t in dock.transitions if t.label != "free" or t.action.value == "send")
    kept = tuple(dataclasses.replace(t, index=i) for i, t in enumerate(kept))
    with pytest.raises(RepairError, match=r"consensus must hold until the winner leaves them"):
        repair(dataclasses.replace(dock, transitions=kept))


def test_the_papers_design_keeps_its_one_shot_repair() -> None:
    result = repair(load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml"))
    assert result.spec.consensus is not None
    assert result.spec.consensus.release == ""
    assert to_yaml(result.spec) == (ROOT / "robots" / "specs" / "paper_corrected.yaml").read_text()


# ------------------------------------------------------------------------------------------ async, with a crash


def _dock() -> Spec:
    return load_spec(EXAMPLES / "charging_dock.repaired.yaml")


def test_repaired_dock_is_safe_with_a_crash_at_k2() -> None:
    """The defect: with the round ended by the winner's "taken", a restarted robot claimed the held dock."""
    r = check_async(_dock(), robots=2, options=AsyncOptions(pool=True, crash=1, max_lag=3))
    assert r.clean, render_result(r)
    assert r.extra["complete"]  # no bound cut anything: every run of two robots, two rounds and a crash
    print(f"dock k=2 pooled crash 1: {r.states} states, {r.seconds:.1f} s")


def test_the_dock_without_held_rounds_has_two_holders_under_a_crash() -> None:
    """The same design with the round ended by the winner's message (no release): the checker finds two holders."""
    spec = _dock()
    assert spec.consensus is not None
    one_shot = dataclasses.replace(spec, consensus=dataclasses.replace(spec.consensus, release=""))
    assert check(one_shot, robots=3).clean  # csp semantics cannot see it
    r = check_async(one_shot, robots=2, options=AsyncOptions(pool=True, crash=1))
    cx = r.violations["one-at-the-dock"]
    assert isinstance(cx, AsyncCounterexample)
    final = [spec.states[s.state] for s in cx.final().robots if isinstance(s, Robot)]
    assert sorted(final) == ["charging", "claimed"]


# ------------------------------------------------------------------------------------------ the crash model


def _restart_in_checker(spec: Spec, robots: tuple[Robot, ...], victim: int) -> Robot:
    """What the checker's crash and restart of ``victim`` make of it (pools, the perfect detector)."""
    system = AsyncSystem(spec, len(robots), AsyncOptions(pool=True, crash=1, fold=False))
    g = system.initial_state()
    share = tuple(1 if i == victim else 0 for i in range(len(robots)))
    g = g._replace(robots=robots, local=system._budgets(share))
    down = next(n for s, n in system._raw_successors(g) if s.kind == "crash" and s.robot == victim)
    assert down is not None
    slot = down.robots[victim]
    assert isinstance(slot, Down)
    victim_robot = robots[victim]
    assert victim_robot.core is not None
    assert slot.durable == victim_robot.core.durable
    up = next(n for s, n in system._raw_successors(down) if s.kind == "restart" and s.robot == victim)
    assert up is not None
    back = up.robots[victim]
    assert isinstance(back, Robot)
    return back


def test_a_restart_is_the_same_in_the_checker_the_simulator_and_the_robot_process(tmp_path: Path) -> None:
    """Same restart, same state: the record the robot process keeps is the one the checker keeps.

    The simulator runs the robot process's node on the robot process's durable file
    (:class:`robots.process.FileStore`); at the moment a robot holds the dock and another
    waits for its release, each is killed and restarted there, and in the checker from
    the same global state: both come back the same robot, FSM state and consensus core.
    """
    spec = _dock()
    sim = Sim(spec, load_profile("simulation", spec), seed=3, robots=3)
    sim.stores = [FileStore(tmp_path / f"robot-{i}.durable") for i in range(3)]  # type: ignore[misc]
    sim.start()

    def robots() -> tuple[Robot, ...]:
        out = []
        for node in sim.nodes:
            assert node is not None
            out.append(node.robot)
        return tuple(out)

    for _ in range(3000):  # at most 30 s of virtual time
        phases = [r.core.phase if r.core else None for r in robots()]
        if Phase.HOLDING in phases and Phase.FOLLOWING in phases:
            break
        sim.run_for(0.01)
    else:
        pytest.fail("no robot held the dock while another followed within 30 s")
    now = robots()
    holder = next(i for i, r in enumerate(now) if r.core and r.core.phase is Phase.HOLDING)
    follower = next(i for i, r in enumerate(now) if r.core and r.core.phase is Phase.FOLLOWING)
    assert spec.states[now[holder].state] in ("claimed", "charging")
    for victim in (holder, follower):
        now = robots()
        core = now[victim].core
        assert core is not None
        saved = FileStore(tmp_path / f"robot-{victim}.durable").load()  # what the robot process left on disk
        assert saved is not None
        assert saved.durable == core.durable
        expected = _restart_in_checker(spec, now, victim)
        sim.crash(victim)
        node = sim.boot(victim)
        assert node.robot == expected
        assert spec.states[node.robot.state] == spec.initial
        assert node.robot.core is not None
        assert node.robot.core.phase is Phase.RESYNCING
        if victim == holder:  # out of the dock: its record says the round is released
            assert node.robot.core.round == core.round + 1
            assert node.robot.core.durable.led == core.round
        else:  # it keeps the held round's promises, and learns the round from the swarm
            assert node.robot.core.round == core.round
            assert node.robot.core.durable == core.durable
        sim.run_for(0.5)
    sim.run_for(10.0)
    summary = sim.finish()
    assert not [v for v in sim.verdicts if v.verdict == "illegal-meta-state"], summary
