"""The race of the flawed design: episodes read from event logs, and the model against the simulator."""

from __future__ import annotations

import math
from typing import Any

import pytest

from swarmrt.core.spec import load_spec
from swarmrt.lab.designs import PAPER_FLAWED
from swarmrt.lab.race import (
    RaceModel,
    claim2_crossover_ms,
    episode_race_probability,
    episodes,
    pair_race_normal,
    summarise,
)
from swarmrt.lab.race_check import model_for, sweep, with_sighting
from swarmrt.lab.stats import wilson
from swarmrt.runtime.environment import EnvModel
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.engine import Sim

FLAWED = load_spec(PAPER_FLAWED)


def tr(t: float, robot: int, src: str, dst: str, label: str, master: int = -1) -> dict[str, Any]:
    return {"kind": "transition", "t": t, "robot": robot, "src": src, "dst": dst, "label": label, "master": master}


def boot(robots: int = 3) -> list[dict[str, Any]]:
    return [tr(0.0, r, "idle", "idle", "boot") for r in range(robots)]


def test_a_second_decision_inside_the_window_is_a_race() -> None:
    log = [
        *boot(),
        tr(1.0, 0, "idle", "detection", "locate"),
        tr(1.01, 1, "idle", "detection", "locate"),
        tr(1.1, 0, "detection", "path_finding", "detect"),
        tr(1.12, 1, "detection", "path_finding", "detect"),
        tr(1.2, 0, "path_finding", "path_following", "path!", 0),
        tr(1.22, 1, "path_finding", "path_following", "path!", 1),
        {"kind": "deliver", "t": 1.2, "robot": 2, "sender": 0, "msg": "PLAIN", "at": 1.25, "delay": 0.05, "held": True},
        tr(1.3, 2, "idle", "path_following", "path?", 0),
    ]
    (ep,) = episodes(log)
    assert (ep.leader, ep.kind) == (0, "illegal")
    assert [c.robot for c in ep.racers] == [1]
    assert ep.racers[0].margin_s == pytest.approx(-0.08)
    receipt = {r.robot: r for r in ep.receipts}[2]
    assert (receipt.arrived, receipt.delay_s, receipt.held, receipt.took) == (1.25, 0.05, True, 1.3)


def test_a_second_decision_after_the_send_is_a_near_miss_and_a_reject_is_clean() -> None:
    log = [
        *boot(),
        tr(1.0, 0, "idle", "detection", "locate"),
        tr(1.05, 1, "idle", "detection", "locate"),
        tr(1.06, 2, "idle", "detection", "locate"),
        tr(1.1, 0, "detection", "path_finding", "detect"),
        tr(1.2, 0, "path_finding", "path_following", "path!", 0),
        tr(1.5, 1, "detection", "path_finding", "detect"),
        tr(1.6, 1, "path_finding", "path_following", "path!", 1),
        tr(1.7, 2, "detection", "idle", "reject"),
    ]
    (ep,) = episodes(log)  # robot 1's late decision belongs to robot 0's episode
    assert ep.kind == "near-miss"
    by = {c.robot: c for c in ep.contenders}
    assert by[1].outcome == "detect"
    assert by[1].margin_s == pytest.approx(0.3)
    assert by[2].outcome == "reject"
    alone = [*boot(), tr(1.0, 0, "idle", "detection", "locate"), tr(1.1, 0, "detection", "path_finding", "detect")]
    assert [e.kind for e in episodes(alone)] == ["clean"]
    s = summarise(episodes(log))
    assert (s.episodes, s.near_miss, s.illegal, s.margins_s) == (1, 1, 0, pytest.approx((0.3,)))


@pytest.mark.parametrize("substrate", ["simulation", "physical"])
def test_the_episodes_find_the_races_the_supervisor_saw(substrate: str) -> None:
    """Per run, an illegal episode in the log iff the monitor reported an illegal meta-state."""
    profile = load_profile(substrate, FLAWED)
    agree = []
    for seed in range(1, 21):
        r = Sim(FLAWED, profile, seed=seed, trace=True).play(None, 20.0)
        found = any(e.kind == "illegal" for e in episodes(r.events))
        agree.append(found == (r.summary["illegal_meta_states"] > 0))
    assert all(agree)


def test_the_trace_adds_deliveries_and_changes_nothing_else() -> None:
    profile = load_profile("physical", FLAWED)
    plain = Sim(FLAWED, profile, seed=15).play(None, 8.0)
    traced = Sim(FLAWED, profile, seed=15, trace=True).play(None, 8.0)
    assert [e for e in traced.events if e["kind"] != "deliver"] == plain.events
    assert any(e["kind"] == "deliver" for e in traced.events)


def test_the_closed_form_and_the_crossover() -> None:
    # identical decision times race always; the spread shrinks the window's share
    assert pair_race_normal(0.0, 0.0, 31.0) == 1.0
    assert pair_race_normal(100.0, 0.0, 31.0) > pair_race_normal(300.0, 0.0, 31.0)
    # Table I: above the crossover physical's longer path finding wins, below it simulation's tight timing does
    x = claim2_crossover_ms(0.02, 31.16, 1390.8, 116.1)
    assert x is not None
    assert 380.0 < x < 395.0
    assert pair_race_normal(x, 0.02, 31.16) == pytest.approx(pair_race_normal(x, 1390.8, 116.1), rel=1e-6)
    assert pair_race_normal(2 * x, 1390.8, 116.1) > pair_race_normal(2 * x, 0.02, 31.16)
    assert pair_race_normal(x / 2, 1390.8, 116.1) < pair_race_normal(x / 2, 0.02, 31.16)
    assert claim2_crossover_ms(0.0, 100.0, 0.0, 50.0) is None


def test_the_monte_carlo_matches_the_closed_form_for_two_robots() -> None:
    m = RaceModel(robots=2, sighting=(1000.0, 50.0), detect=(500.0, 50.0), path_finding=(60.0, 0.0))
    hits, n = episode_race_probability(m, 20000, seed=3)
    want = pair_race_normal(50.0, 50.0, 60.0)
    assert abs(hits / n - want) < 0.03  # lognormals with a small spread are nearly normal


def test_the_model_predicts_the_simulator_on_a_small_sweep() -> None:
    """Each run's first object (all robots idle and searching, as the model assumes), 150 seeds a point.

    Tolerance: the model's probability lies in the simulator's 99 % Wilson interval at every point.
    """
    profiles = [load_profile("simulation", FLAWED), load_profile("physical", FLAWED)]
    points = sweep(FLAWED, profiles, [0.0, 100.0], seeds=range(1, 151), duration=10.0, model_n=20000)
    assert len(points) == 4
    for p in points:
        _, lo, hi = wilson(p.illegal, p.episodes, z=2.576)
        assert p.episodes >= 140, p
        assert lo <= p.model_p <= hi, p
    sim0 = next(p for p in points if p.substrate == "simulation" and p.sighting_std_ms == 0.0)
    phys0 = next(p for p in points if p.substrate == "physical" and p.sighting_std_ms == 0.0)
    assert sim0.sim_p > phys0.sim_p  # near-simultaneous sightings: simulation's tight timing races more


def test_model_for_reads_the_profile_and_the_environment() -> None:
    env = with_sighting(EnvModel(), 500.0, 40.0)
    m = model_for(FLAWED, load_profile("physical", FLAWED), env)
    assert m.sighting == (500.0, 40.0)
    assert m.detect == (1588.60, 1390.80)
    assert m.path_finding == (116.10, 56.50)
    assert math.isclose(m.p_detect, 0.75)
    assert m.take_ms == pytest.approx(79.0 + 4.0)


def test_two_finders_for_one_object_include_every_race() -> None:
    m = model_for(FLAWED, load_profile("physical", FLAWED), EnvModel())
    instant, n = episode_race_probability(m, 4000, seed=5)
    per_object, _ = episode_race_probability(m, 4000, seed=5, per_object=True)
    assert instant < per_object <= n


def test_a_local_swarm_run_reads_the_same_as_the_simulator() -> None:
    from swarmrt.lab.paper_evidence import object_hit
    from swarmrt.lab.race import double_finder
    from swarmrt.sim.localswarm import LocalSwarm

    profile = load_profile("physical", FLAWED)
    for seed in (2, 15):
        swarm = LocalSwarm(FLAWED, profile, seed=seed)
        swarm.start()
        swarm.run_for(12.0)
        swarm.finish()
        r = Sim(FLAWED, profile, seed=seed).play(None, 12.0)
        assert object_hit(swarm) == any(double_finder(e) for e in episodes(r.events))
