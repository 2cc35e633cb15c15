"""The evidence ``swarmrt paper`` gathers beyond its live swarms, and the claims it prints.

Measurements beyond the swarms, each printed with the width of its intervals
so a reader sees how much (or how little) they can tell apart:

* :func:`world_cells` -- the mission in the pymunk world, in the deterministic
  simulator: both designs x both substrates, ``trials`` seeds each, in worker
  processes (:mod:`swarmrt.lab.world_campaign`; ``--full`` sizes it by the
  Wilson interval);
* :func:`calibrated_cells` -- the abstract environment with the world's timing;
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
from swarmrt.lab.stats import wilson
from swarmrt.runtime.substrate import load_profile

__all__ = [
    "PER_OBJECT",
    "calibrated_cells",
    "design_of",
    "interval_columns",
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


def world_cells(
    trials: int, duration: float, seed: int, robots: int, jobs: int = 1, *, full: bool = False
) -> list[Cell]:
    """The mission in the world (simulator), both designs x both substrates, seeds ``seed..seed+trials-1``.

    ``jobs`` worker processes of a local Dask cluster run the trials (:mod:`swarmrt.lab.world_campaign`);
    the table gives each cell's interval and its width, against the +-5 points that ``--full`` is sized for.
    """
    from swarmrt.lab import world_campaign as wc
    from swarmrt.runtime.cluster import open_runner

    what = "the full world campaign" if full else "how often, in the world"
    print(f"\n== {what}: the mission in the deterministic simulator (pymunk world, virtual clock),")
    seeds = f"{trials} seeds ({seed}..{seed + trials - 1}) per design x substrate"
    tasks = wc.plan(trials, seed=seed, duration=duration, robots=robots)
    t0 = time.perf_counter()
    with open_runner(jobs) as runner:
        print(f"   {seeds}, {duration:g} s each, {runner.where}")
        done = wc.run_campaign(tasks, runner, _progress if full else None)
    wall = time.perf_counter() - t0
    got = wc.cells(done, "world", PER_OBJECT)
    head = f"{'design':<16} {'substrate':<11} {'runs with illegal':>17} {'95 % interval':>15} {'width':>9}"
    print(head + f" {'episodes':>8}")
    for cell in got:
        if cell.source != "world":
            continue
        name = "paper-flawed" if cell.design == "flawed" else "paper-corrected"
        delivered = sum(t.episodes for t in done if t.task.design == cell.design and t.task.substrate == cell.substrate)
        print(f"{name:<16} {cell.substrate:<11} {f'{cell.hits}/{cell.n}':>17} {interval_columns(cell)} {delivered:>8}")
    cpu = sum(t.cpu_s for t in done)
    print(
        f"   ({wall:.0f} s wall, {cpu:.0f} s CPU in the workers, {cpu / max(1, len(done)):.2f} s CPU a run; "
        + _width_note(got, trials)
        + ")"
    )
    return got


def interval_columns(cell: Cell) -> str:
    """A cell's Wilson 95 % interval and its half-width, as two right-aligned table columns (15 and 9 wide)."""
    _, lo, hi = cell.interval
    return f"{f'{100 * lo:.1f}-{100 * hi:.1f} %':>15} {f'+-{50 * (hi - lo):.1f} pt':>9}"


def _progress(done: int, total: int) -> None:
    """One line every tenth of a long campaign, so a reader sees it move."""
    step = max(1, total // 10)
    if done % step == 0 or done == total:
        print(f"   {done}/{total} runs", flush=True)


def _width_note(cells: Sequence[Cell], trials: int) -> str:
    """Whether these intervals are as narrow as ``--full`` is sized for: +-5 points for an incidence above zero."""
    from swarmrt.lab.world_campaign import DESIGN_INCIDENCE, FULL_TRIALS, HALF_WIDTH, half_width

    above = [c for c in cells if c.source == "world" and c.hits > 0]
    widest = max((half_width(c.hits, c.n) for c in above), default=None)
    target = f"+-{100 * HALF_WIDTH:.0f} points"
    if widest is None:
        return f"no incidence above zero; with none, 0/{trials} has an upper end of {100 * wilson(0, trials)[2]:.1f} %"
    verdict = "within" if widest <= HALF_WIDTH + 1e-12 else "wider than"
    sized = (
        f"{FULL_TRIALS} runs a cell give {target} up to {100 * DESIGN_INCIDENCE:.0f} %"
        if trials < FULL_TRIALS
        else f"sized for {target} up to {100 * DESIGN_INCIDENCE:.0f} %"
    )
    return f"the widest interval above zero is +-{100 * widest:.1f} points, {verdict} {target}; {sized}"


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
    print(f"{'design':<16} {'substrate':<11} {'runs with illegal':>17} {'95 % interval':>15} {'width':>9}")
    cells = []
    for path in (PAPER_FLAWED, PAPER_CORRECTED):
        spec = load_spec(path)
        for sub in SUBSTRATES:
            profile = load_profile(sub, spec)
            hits = objects = 0
            for s in range(1, trials + 1):
                r = Sim(spec, profile, robots=robots, seed=s, env=envs[sub]).play(None, duration)
                hits += r.counts.illegal_meta_states > 0
                if design_of(spec.name) == "flawed":
                    objects += any(double_finder(e) for e in episodes(r.events))
            cell = Cell("calibrated", design_of(spec.name), sub, hits, trials)
            print(f"{spec.name:<16} {sub:<11} {f'{hits}/{trials}':>17} {interval_columns(cell)}")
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
