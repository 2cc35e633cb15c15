"""The mission in the pymunk world, in the simulator: both designs x both substrates, in worker processes.

``swarmrt paper`` measures how often each design reaches an illegal meta-state in the world (the
``world`` source of :mod:`swarmrt.lab.claims`).  A small campaign (4 seeds a cell) shows only large
differences; ``swarmrt paper --full`` runs :data:`FULL_TRIALS` seeds a cell, enough that an
incidence above zero up to :data:`DESIGN_INCIDENCE` has a Wilson 95 % interval no wider than
+-5 points (:func:`trials_for_width`).

The unit is the *run* (one seed, ``duration`` seconds of mission), as in ``swarmrt campaign``: runs
of different seeds are independent, so their count is a binomial and the Wilson interval applies.
The episodes (objects) of one run are not: they share the arena, and the next object appears while
the robots stand together in the goal, so their sightings cluster.

:func:`plan` is pure (the trials a campaign would run); :func:`run_trial` runs one trial and is
what each worker does; :func:`run_campaign` runs them on a runner of :mod:`swarmrt.core.units` (in this process, or on a
Dask cluster: ``--jobs``), in plan order;
:func:`cells` turns the trials into the claims' cells.  A trial here is the same simulator run as
``swarmrt campaign --world`` makes for the same design, substrate, seed and duration.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from swarmrt.core.units import Runner, in_order
from swarmrt.lab.claims import Cell
from swarmrt.lab.designs import PAPER_CORRECTED, PAPER_FLAWED
from swarmrt.lab.stats import wilson

__all__ = [
    "DESIGN_INCIDENCE",
    "FULL_TRIALS",
    "HALF_WIDTH",
    "WorldTask",
    "WorldTrial",
    "cells",
    "default_jobs",
    "half_width",
    "plan",
    "run_campaign",
    "run_trial",
    "trials_for_width",
]

HALF_WIDTH = 0.05  # the widest a 95 % interval may be either side of an incidence above zero (5 points)
# The highest per-run incidence of the flawed design seen in the world before the campaign: 2 of 16
# simulation runs in the calibration (12.5 %, CI 3-36 %), 0 of 16 physical, 0 of 4 in `swarmrt paper`'s
# small campaign; 10 % is where that evidence centres, and the widths printed say how it came out.
DESIGN_INCIDENCE = 0.10
DESIGNS = (("flawed", PAPER_FLAWED), ("corrected", PAPER_CORRECTED))
SUBSTRATES = ("simulation", "physical")
MAX_TRIALS = 100_000


def half_width(hits: int, n: int) -> float:
    """Half the width of the Wilson 95 % interval of ``hits / n`` (0.5 with no trials)."""
    _, lo, hi = wilson(hits, n)
    return (hi - lo) / 2


def trials_for_width(incidence: float, half: float = HALF_WIDTH) -> int:
    """The fewest runs a cell that give every incidence above zero, up to ``incidence``, a 95 % interval of +-``half``.

    The Wilson interval widens as the incidence rises towards 1/2, so the bound is checked for every
    count from 1 to ``floor(incidence * n)``: whatever the count in that range, its interval is no wider.
    """
    if not (isinstance(incidence, float | int) and 0 < incidence <= 0.5):
        raise ValueError(f"trials_for_width: incidence must be in (0, 0.5], found {incidence!r}")
    if not (isinstance(half, float | int) and 0 < half < 0.5):
        raise ValueError(f"trials_for_width: half must be in (0, 0.5), found {half!r}")
    for n in range(1, MAX_TRIALS + 1):
        top = max(1, math.floor(incidence * n + 1e-9))
        if half_width(top, n) <= half:  # the widest of the counts 1..top, since the width grows with the count
            return n
    raise ValueError(f"trials_for_width: more than {MAX_TRIALS} runs needed for +-{half} at {incidence}")


FULL_TRIALS = trials_for_width(DESIGN_INCIDENCE)  # 136: 13/136 (9.6 %) has 5.7-15.7 %


@dataclass(frozen=True)
class WorldTask:
    """One run of the mission to make: a design on a substrate with one seed."""

    design: str  # "flawed" or "corrected"
    spec_path: str  # the design's spec file
    substrate: str
    seed: int
    duration: float  # seconds of mission (virtual time)
    robots: int = 3  # robots in the swarm, as in the paper


@dataclass(frozen=True)
class WorldTrial:
    """What one run showed: an illegal meta-state at all, two path finders for one object, objects delivered."""

    task: WorldTask  # the run this is
    illegal: bool  # the checker's illegal meta-state: two robots path finding at the same instant
    double: bool  # two robots became path finders for one object, at once or one after the other
    episodes: int  # objects brought into the goal
    cpu_s: float  # CPU seconds the run took in its worker


def plan(trials: int, *, seed: int = 1, duration: float = 90.0, robots: int = 3) -> list[WorldTask]:
    """Every run of a world campaign, cell by cell (flawed, then corrected; simulation, then physical).

    Every cell runs seeds ``seed .. seed + trials - 1``, as ``swarmrt campaign`` does.
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"plan: trials must be an int >= 1, found {trials!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"plan: duration must be a number of seconds > 0, found {duration!r}")
    return [
        WorldTask(design, str(path), sub, s, float(duration), robots)
        for design, path in DESIGNS
        for sub in SUBSTRATES
        for s in range(seed, seed + trials)
    ]


def run_trial(task: WorldTask) -> WorldTrial:
    """Run one mission in the simulator's world and say what it showed."""
    import logging

    from swarmrt.core.spec import load_spec
    from swarmrt.lab.race import double_finder, episodes
    from swarmrt.runtime.substrate import load_profile
    from swarmrt.sim.engine import Sim

    for name in ("swarmrt", "robots", "world"):  # a robot's fallbacks, 544 runs of them, are not the result
        logging.getLogger(name).setLevel(logging.ERROR)
    spec = load_spec(task.spec_path)
    profile = load_profile(task.substrate, spec)
    t0 = time.process_time()
    r = Sim(spec, profile, robots=task.robots, seed=task.seed, world=True).play(None, task.duration)
    delivered = sum(1 for e in r.events if e["kind"] == "transition" and e["label"] == "transported")
    double = task.design == "flawed" and any(double_finder(e) for e in episodes(r.events))
    return WorldTrial(
        task,
        illegal=r.summary.get("illegal_meta_states", 0) > 0,
        double=double,
        episodes=delivered // task.robots,
        cpu_s=time.process_time() - t0,
    )


def default_jobs() -> int:
    """Worker processes by default: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_campaign(
    tasks: Sequence[WorldTask], runner: Runner, progress: Callable[[int, int], None] | None = None
) -> list[WorldTrial]:
    """Every task's trial, in task order, run by ``runner`` (:mod:`swarmrt.core.units`: in this process or on Dask).

    ``progress(done, total)`` is called after each trial, in task order.
    """
    out: list[WorldTrial] = []
    name = _namer(tasks)
    for trial in in_order(runner.run(run_trial, tasks, name)):
        out.append(trial)
        if progress is not None:
            progress(len(out), len(tasks))
    return out


def _namer(tasks: Sequence[WorldTask]) -> Callable[[int], str]:
    def name(i: int) -> str:
        t = tasks[i]
        return f"the world run of the {t.design} design on {t.substrate}, seed {t.seed}"

    return name


def cells(trials: Sequence[WorldTrial], source: str = "world", per_object: str = "/object") -> list[Cell]:
    """Per design x substrate: runs with an illegal meta-state (``source``), and, for the flawed design,
    runs with two path finders for one object (``source + per_object``)."""
    out = []
    for design, _ in DESIGNS:
        for sub in SUBSTRATES:
            group = [t for t in trials if t.task.design == design and t.task.substrate == sub]
            if not group:
                continue
            out.append(Cell(source, design, sub, sum(t.illegal for t in group), len(group)))
            if design == "flawed":
                out.append(Cell(source + per_object, design, sub, sum(t.double for t in group), len(group)))
    return out
