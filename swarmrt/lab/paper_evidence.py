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

from swarmrt.core.errors import SpecError
from swarmrt.core.spec import load_spec
from swarmrt.lab.claims import Cell, ClaimVerdict, judge, render, summary_line
from swarmrt.lab.designs import PAPER_CORRECTED, PAPER_FLAWED
from swarmrt.lab.race import episode_race_probability
from swarmrt.lab.race_check import model_for
from swarmrt.runtime.substrate import load_profile

__all__ = ["design_of", "model_cells", "print_claims", "world_cells"]

SUBSTRATES = ("simulation", "physical")


def design_of(name: str) -> str:
    """``flawed`` or ``corrected`` for a spec name or file stem of the paper's designs."""
    return "corrected" if "corrected" in name else "flawed"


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
            hits = episodes = 0
            for s in range(seed, seed + trials):
                r = Sim(spec, profile, robots=robots, seed=s, world=True).play(None, duration)
                hits += r.summary.get("illegal_meta_states", 0) > 0
                episodes += sum(1 for e in r.events if e["kind"] == "transition" and e["label"] == "transported")
            cell = Cell("world", design_of(spec.name), sub, hits, trials)
            _, lo, hi = cell.interval
            iv = f"{100 * lo:.0f}-{100 * hi:.0f} %"
            print(f"{spec.name:<16} {sub:<11} {f'{hits}/{trials}':>17} {iv:>15} {episodes // robots:>8}")
            cells.append(cell)
    print(f"   ({time.perf_counter() - t0:.0f} s; an interval this wide tells apart only large differences)")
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
    print("   decides while the first computes its path; sightings, detect share and transport from the world")
    print(f"   calibration ({source.get('command')}, commit {str(source.get('commit'))[:12]})")
    cells = []
    for sub in SUBSTRATES:
        env = calibrated_env(sub)
        model = model_for(spec, load_profile(sub, spec), env, robots)
        hits, total = episode_race_probability(model, n)
        cells.append(Cell("model", "flawed", sub, hits, total, "episodes"))
        loc = model.sighting
        print(
            f"   {sub:<11} sighting {loc[0]:.0f} ± {loc[1]:.0f} ms, identification {model.detect[0]:g} ± "
            f"{model.detect[1]:g} ms, path finding {model.path_finding[0]:g} ms: {100 * hits / total:.2f} % of episodes"
        )
    return cells


def print_claims(cells: Sequence[Cell]) -> tuple[ClaimVerdict, ...]:
    """The paper's three claims with their verdicts and evidence; returns the verdicts."""
    verdicts = judge(cells)
    print("\n== the paper's claims, judged from every source above (swarmrt.lab.claims)")
    for line in render(verdicts):
        print(line)
    print(f"claims: {summary_line(verdicts)}")
    return verdicts
