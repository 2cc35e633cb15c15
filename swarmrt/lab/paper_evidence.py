"""The evidence ``swarmrt paper`` gathers beyond its live swarms, and the claims it prints.

Two small measurements, each printed with the width of its intervals so a
reader sees how much (or how little) they can tell apart:

* :func:`world_cells` -- the mission in the pymunk world, in the deterministic
  simulator: both designs x both substrates, ``trials`` seeds each;
* :func:`model_cells` -- the race model (:mod:`swarmrt.lab.race`) of the flawed
  design with the environment the world calibrated
  (:mod:`swarmrt.runtime.calibration`), per episode.

:func:`print_claims` judges the paper's claims from every source gathered
(:mod:`swarmrt.lab.claims`) and prints them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from swarmrt.core.errors import SpecError
from swarmrt.core.spec import load_spec
from swarmrt.lab.claims import Cell, ClaimVerdict, judge, render, summary_line
from swarmrt.lab.designs import PAPER_CORRECTED, PAPER_FLAWED
from swarmrt.lab.race import double_finder, episode_race_probability, episodes, transition_events
from swarmrt.lab.race_check import model_for
from swarmrt.runtime.substrate import load_profile

__all__ = [
    "PER_OBJECT",
    "calibrated_cells",
    "design_of",
    "model_cells",
    "object_hit",
    "print_claims",
    "world_cells",
]

PER_OBJECT = "/object"  # a source's cells under the reading "two path finders for one object"

SUBSTRATES = ("simulation", "physical")


def design_of(name: str) -> str:
    """``flawed`` or ``corrected`` for a spec name or file stem of the paper's designs."""
    return "corrected" if "corrected" in name else "flawed"


def object_hit(swarm: Any) -> bool:
    """Did a finished :class:`~swarmrt.sim.localswarm.LocalSwarm` run have two path finders for one object?"""
    return any(double_finder(e) for e in episodes(transition_events(swarm.records, swarm.config.start_at_ns)))


def world_cells(trials: int, duration: float, seed: int, robots: int) -> list[Cell]:
    """The mission in the world (simulator), both designs x both substrates, seeds ``seed..seed+trials-1``."""
    from swarmrt.sim.engine import Sim

    print("\n== how often, in the world: the mission in the deterministic simulator (pymunk world, virtual clock),")
    print(f"   {trials} seeds ({seed}..{seed + trials - 1}) per design x substrate, {duration:g} s each")
    print(f"{'design':<16} {'substrate':<11} {'runs with illegal':>17} {'95 % interval':>15} {'episodes':>8}")
    cells = []
    t0 = time.perf_counter()
    for path in (PAPER_FLAWED, PAPER_CORRECTED):
        spec = load_spec(path)
        for sub in SUBSTRATES:
            profile = load_profile(sub, spec)
            hits = objects = delivered = 0
            for s in range(seed, seed + trials):
                r = Sim(spec, profile, robots=robots, seed=s, world=True).play(None, duration)
                hits += r.summary.get("illegal_meta_states", 0) > 0
                delivered += sum(1 for e in r.events if e["kind"] == "transition" and e["label"] == "transported")
                if design_of(spec.name) == "flawed":
                    objects += any(double_finder(e) for e in episodes(r.events))
            cell = Cell("world", design_of(spec.name), sub, hits, trials)
            _, lo, hi = cell.interval
            iv = f"{100 * lo:.0f}-{100 * hi:.0f} %"
            print(f"{spec.name:<16} {sub:<11} {f'{hits}/{trials}':>17} {iv:>15} {delivered // robots:>8}")
            cells.append(cell)
            if design_of(spec.name) == "flawed":
                cells.append(Cell("world" + PER_OBJECT, "flawed", sub, objects, trials))
    print(f"   ({time.perf_counter() - t0:.0f} s; an interval this wide tells apart only large differences)")
    return cells


def calibrated_cells(trials: int, duration: float, robots: int) -> list[Cell]:
    """The abstract environment with the world's timing (no physics), both designs x both substrates."""
    from swarmrt.runtime.calibration import calibrated_env
    from swarmrt.sim.engine import Sim

    try:
        envs = {sub: calibrated_env(sub) for sub in SUBSTRATES}
    except SpecError as e:
        print(f"\n== the calibrated abstract environment: skipped ({e})")
        return []
    print("\n== how often, in the abstract environment calibrated from the world (sightings, transport and")
    print(f"   object gaps as the world measured them): seeds 1..{trials}, {duration:g} s each")
    print(f"{'design':<16} {'substrate':<11} {'runs with illegal':>17} {'95 % interval':>15}")
    cells = []
    for path in (PAPER_FLAWED, PAPER_CORRECTED):
        spec = load_spec(path)
        for sub in SUBSTRATES:
            profile = load_profile(sub, spec)
            hits = objects = 0
            for s in range(1, trials + 1):
                r = Sim(spec, profile, robots=robots, seed=s, env=envs[sub]).play(None, duration)
                hits += r.summary.get("illegal_meta_states", 0) > 0
                if design_of(spec.name) == "flawed":
                    objects += any(double_finder(e) for e in episodes(r.events))
            cell = Cell("calibrated", design_of(spec.name), sub, hits, trials)
            _, lo, hi = cell.interval
            print(f"{spec.name:<16} {sub:<11} {f'{hits}/{trials}':>17} {f'{100 * lo:.0f}-{100 * hi:.0f} %':>15}")
            cells.append(cell)
            if design_of(spec.name) == "flawed":
                cells.append(Cell("calibrated" + PER_OBJECT, "flawed", sub, objects, trials))
    return cells


def model_cells(robots: int, n: int = 20000) -> list[Cell]:
    """The race model per episode, with the world-calibrated environment (none if there is no calibration)."""
    from swarmrt.runtime.calibration import calibrated_env, load_calibration

    try:
        source = load_calibration()["source"]
    except SpecError as e:
        print(f"\n== the race model: skipped ({e})")
        return []
    spec = load_spec(PAPER_FLAWED)
    print("\n== the race model (swarmrt.lab.race): one object, every robot searching; a race when a second robot")
    print("   decides while the first computes its path; the sightings from the world calibration")
    print(f"   ({source.get('command')}, commit {str(source.get('commit'))[:12]})")
    cells = []
    for sub in SUBSTRATES:
        env = calibrated_env(sub)
        model = model_for(spec, load_profile(sub, spec), env, robots)
        hits, total = episode_race_probability(model, n)
        double, _ = episode_race_probability(model, n, per_object=True)
        cells.append(Cell("model", "flawed", sub, hits, total, "episodes"))
        cells.append(Cell("model" + PER_OBJECT, "flawed", sub, double, total, "episodes"))
        loc = model.sighting
        print(
            f"   {sub:<11} sighting {loc[0]:.0f} ± {loc[1]:.0f} ms, identification {model.detect[0]:g} ± "
            f"{model.detect[1]:g} ms, path finding {model.path_finding[0]:g} ms: two path finding at once in "
            f"{100 * hits / total:.2f} % of episodes, two path finders for the object in {100 * double / total:.2f} %"
        )
    return cells


def print_claims(cells: Sequence[Cell]) -> tuple[ClaimVerdict, ...]:
    """The paper's three claims with their verdicts and evidence; returns the verdicts."""
    verdicts = judge([c for c in cells if not c.source.endswith(PER_OBJECT)])
    print("\n== the paper's claims, judged from every source above (swarmrt.lab.claims); an illegal meta-state")
    print("   is the checker's: two robots path finding at the same instant")
    for line in render(verdicts):
        print(line)
    print(f"claims: {summary_line(verdicts)}")
    per_object = [replace(c, source=c.source.removesuffix(PER_OBJECT)) for c in cells if c.source.endswith(PER_OBJECT)]
    if per_object:
        print("\n   the same flawed runs, read as the paper's sentence also allows (\"if two or more robots")
        print('   simultaneously detect an object, the swarm enters an illegal meta-state"): two robots became path')
        print("   finders for one object, at once or one after the other")
        for line in render([v for v in judge(per_object) if v.claim in (1, 2)]):
            print(f"   {line}")
    return verdicts
