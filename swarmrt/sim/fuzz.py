"""Nemesis fuzzing in the simulator, in the manner of FoundationDB's simulation and TigerBeetle's VOPR.

``swarmrt fuzz --seeds N [--start S] [--faults loss,dup,...] [--variant V]`` runs, for
each seed, one swarm in :class:`swarmrt.sim.engine.Sim` under a random fault schedule drawn
from that seed (:func:`schedule`): loss, duplication, reordering, long delays,
partitions, crashes with restarts, clock skew, one after another, each healed, until
``fair_at``; after it the network is fair.  Each run is checked:

* **safety at every step** -- the supervisor's monitor runs inside the simulation
  on every transition: an illegal meta-state or a consensus disagreement (two
  masters, a foreign path, a queue regression, a round without a master) fails
  the seed;
* **liveness once fair** -- every consensus round under way when the schedule turns
  fair, or triggered after, completes within ``live_s`` (:func:`rounds_pending`); for a
  design without consensus, some progress within ``live_s``.  (Progress itself is not
  the test: the environment may offer only decoys for a while.)
* **conformance** -- each node's trace (every input its executor took, every message
  sent) is replayed against the model the checker explores, and the traces must fit
  together (:mod:`swarmrt.runtime.conform`, as ``swarmrt conform`` on a live run): a
  node that did what no run of the model does fails the seed.

A failing seed prints a one-line replay command and a *shrunk* schedule: steps
are removed one at a time, and fault durations halved, as long as the run still
fails the same way (runs are deterministic, so the shrunk schedule is a
reproduction, written as a scenario file that ``--replay`` runs again).

The broken protocol variants of :class:`swarmrt.core.consensus.Variant` are there to
show the fuzzer finds what it should: ``--variant amnesia`` must fail.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from swarmrt.core.consensus import Variant
from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Spec
from swarmrt.runtime.conform import check, incarnations
from swarmrt.runtime.judge import judge_sim_run
from swarmrt.runtime.substrate import Profile
from swarmrt.sim.engine import Sim, SimResult
from swarmrt.sim.scenario import Checks, Scenario, Step

__all__ = ["FAULTS", "FuzzConfig", "Outcome", "rounds_pending", "run_seed", "schedule", "shrink", "to_yaml"]

FAULTS = ("loss", "dup", "reorder", "delay", "partition", "kill", "skew")


@dataclass(frozen=True)
class FuzzConfig:
    """How each seed's run and fault schedule are drawn; the same for every seed of a campaign."""

    duration: float = 30.0  # virtual seconds per seed
    fair_at: float = 18.0  # no fault starts or lasts beyond this
    live_s: float = 12.0  # progress must come within this long after the last fault ends
    start: float = 1.0  # the first fault, at the earliest
    gap: tuple[float, float] = (0.2, 2.0)  # between one fault's end and the next's start
    max_for: float = 3.0  # the longest a fault lasts
    overlap: float = 0.5  # the chance that the next fault starts before this one ends
    faults: tuple[str, ...] = FAULTS  # the kinds to draw from (see FAULTS)
    conform: bool = True  # each seed's traces replayed against the model too (swarmrt.runtime.conform)

    def __post_init__(self) -> None:
        unknown = [f for f in self.faults if f not in FAULTS]
        if unknown or not self.faults:
            raise UsageError(f"--faults: unknown {', '.join(unknown) or '(none given)'} (known: {', '.join(FAULTS)})")
        if not 0 < self.fair_at < self.duration:
            raise UsageError(f"fair_at {self.fair_at:g} s must lie within the run of {self.duration:g} s")


@dataclass
class Outcome:
    """One seed's run and its judgement."""

    seed: int
    ok: bool  # safe at every step and live once fair
    why: str  # "" when ok; else the first safety verdict kind, or "liveness"
    result: SimResult  # the run itself: events, verdicts, the monitor's summary
    scenario: Scenario  # the fault schedule it ran
    detail: str = ""  # a sentence on what failed ("" when ok)
    shrunk: Scenario | None = None  # a smaller schedule that fails the same way, once one is found
    extra: dict[str, Any] = field(default_factory=dict)  # whatever more a caller keeps with the outcome


def schedule(seed: int, k: int, cfg: FuzzConfig) -> Scenario:
    """The fault schedule of ``seed``: steps one after another (some overlapping), each healed, all by ``fair_at``."""
    rng = random.Random(f"fuzz/{seed}")
    steps: list[Step] = []
    t = cfg.start + rng.uniform(0.0, cfg.gap[1])
    i = 0
    while t < cfg.fair_at and i < 1000:
        kind = cfg.faults[rng.randrange(len(cfg.faults))]
        dur = round(min(rng.uniform(0.2, cfg.max_for), cfg.fair_at - t), 3)
        if dur <= 0.05:
            break
        robot = rng.randrange(k)
        args: dict[str, Any]
        if kind in ("loss", "dup", "reorder"):
            args = {"p": round(rng.uniform(0.2, 1.0 if kind == "loss" else 0.8), 2)}
        elif kind == "delay":
            args = {"ms": float(rng.choice([50, 200, 500, 1500])), "jitter": float(rng.choice([0, 50, 400]))}
        elif kind == "partition":
            args = {"isolate": robot}
        elif kind == "skew":
            args = {"robot": robot, "ms": float(rng.choice([-2000, -400, 400, 2000]))}
        else:
            args = {"robot": robot}
        steps.append(Step(i, round(t, 3), kind, args, for_s=dur, id=f"f{i}", origin="fuzz"))
        i += 1
        # faults compose: half the time the next one starts while this one lasts (a delay and a crash
        # together are what an acceptor that forgets its promises needs to elect two masters)
        t += rng.uniform(0.0, dur) if rng.random() < cfg.overlap else dur + rng.uniform(*cfg.gap)
    return Scenario(f"fuzz-{seed}", f"the fault schedule of seed {seed}", {}, tuple(steps), Checks(cfg.live_s), "fuzz")


def rounds_pending(r: SimResult, spec: Spec, fair: float, live_s: float) -> list[str]:
    """The rounds that did not complete within ``live_s`` once the network was fair (after ``fair``).

    A robot is *in a round* from the moment it enters the consensus block's candidate,
    winner or follower state until it leaves them (or goes down: a crash or a boot ends
    it).  Every stay that is under way at ``fair`` or starts after it must end within
    ``live_s`` of the later of ``fair`` and its start -- unless the run ends first.
    """
    c = spec.consensus
    if c is None:
        return []
    inside = {c.state, c.winner, c.follower}
    since: dict[int, float] = {}
    late: list[str] = []
    end = r.sim_s

    def close(robot: int, t: float) -> None:
        start = since.pop(robot, None)
        if start is not None and t > max(start, fair) + live_s:
            late.append(f"robot {robot} was in a round from {start:.2f} s until {t:.2f} s")

    for e in r.events:
        if e["kind"] in ("crash", "boot"):
            since.pop(int(e["robot"]), None)
        elif e["kind"] == "transition" and e["label"] not in ("boot", "resync", "stop"):
            robot, t = int(e["robot"]), float(e["t"])
            if e["dst"] in inside and e["src"] not in inside:
                since[robot] = t
            elif e["dst"] not in inside and e["src"] in inside:
                close(robot, t)
    for robot, start in sorted(since.items()):
        if end > max(start, fair) + live_s:
            late.append(f"robot {robot} has been in a round since {start:.2f} s (the run ended at {end:.2f} s)")
    return late


def run_seed(
    spec: Spec,
    profile: Profile,
    seed: int,
    cfg: FuzzConfig,
    *,
    variant: Variant = Variant.CORRECT,
    robots: int | None = None,
    scenario: Scenario | None = None,
) -> Outcome:
    """One seed: its schedule (or ``scenario``) against the design in the simulator, judged.

    Judged by :func:`swarmrt.runtime.judge.judge_sim_run`: safe at every step, and live once the
    last fault has ended (:func:`rounds_pending`, or some progress for a design without consensus).
    """
    k = robots or spec.robots
    sc = scenario if scenario is not None else schedule(seed, k, cfg)
    sim = Sim(spec, profile, robots=k, seed=seed, variant=variant, traces=cfg.conform)
    r = sim.play(sc, cfg.duration)
    fair = max(r.last_fault_end_s, 0.0)
    j = judge_sim_run(
        r.verdicts,
        consensus=spec.consensus is not None,
        fair=fair,
        live_s=cfg.live_s,
        late_rounds=lambda: rounds_pending(r, spec, fair, cfg.live_s),
        progressed=lambda: r.live_after(fair, cfg.live_s),
    )
    if j.ok and cfg.conform:  # safe and live; and did every node do what the model does?
        c = check(spec, k, variant, incarnations(sim.traces))
        if c.failure is not None:
            return Outcome(seed, False, "conform", r, sc, c.failure.text(sim.config.start_at_ns))
    return Outcome(seed, j.ok, j.why, r, sc, j.detail)


def shrink(failing: Outcome, rerun: Callable[[Scenario], Outcome], *, budget: int = 200) -> tuple[Scenario, int]:
    """A smaller schedule that fails the same way: drop steps, then halve durations; (schedule, runs used)."""
    best = failing.scenario
    runs = 0

    def still(sc: Scenario) -> bool:
        nonlocal runs
        runs += 1
        o = rerun(sc)
        return not o.ok and o.why == failing.why

    changed = True
    while changed and runs < budget:
        changed = False
        for i in range(len(best.steps)):
            if runs >= budget or len(best.steps) <= 1:  # one step stays: a schedule file needs one
                break
            cand = replace(best, steps=best.steps[:i] + best.steps[i + 1 :])
            if still(cand):
                best, changed = cand, True
                break
    for i, s in enumerate(best.steps):
        while s.for_s is not None and s.for_s > 0.2 and runs < budget:
            shorter = replace(s, for_s=round(s.for_s / 2, 3))
            cand = replace(best, steps=(*best.steps[:i], shorter, *best.steps[i + 1 :]))
            if not still(cand):
                break
            best, s = cand, shorter
    return best, runs


def to_yaml(
    sc: Scenario,
    spec_path: str,
    substrate: str,
    seed: int,
    duration: float,
    variant: str,
    robots: int | None = None,
) -> str:
    """The schedule as a scenario file (for ``swarmrt fuzz --replay`` and ``swarmrt scenario``).

    ``robots``: the swarm's size, written when it is not the spec's (None), so the file replays the same swarm.
    """
    import yaml

    def step(s: Step) -> dict[str, Any]:
        d: dict[str, Any] = {"id": s.id, "at": s.at, "do": s.do, **dict(s.args)}
        if "jitter" in d and d["jitter"] == 0:
            del d["jitter"]
        if s.for_s is not None:
            d["for"] = s.for_s
        return d

    swarm: dict[str, Any] = {"spec": spec_path, "substrate": substrate, "seed": seed, "duration": duration}
    swarm["variant"] = variant
    if robots is not None:
        swarm["robots"] = robots
    doc = {
        "name": sc.name,
        "about": sc.about,
        "swarm": swarm,
        "steps": [step(s) for s in sc.steps],
        "checks": {"live_within_s": sc.checks.live_within_s} if sc.checks.live_within_s else {},
    }
    return yaml.safe_dump(doc, sort_keys=False, width=120)


def summary_line(o: Outcome) -> str:
    """One line per seed for the console: the verdict, rounds, faults and speed-up over real time."""
    s = o.result.summary
    return (
        f"seed {o.seed}: {'ok' if o.ok else 'FAIL ' + o.why} -- {s.get('rounds_completed', 0)} rounds, "
        f"{len(o.scenario.steps)} faults, {o.result.speedup:.0f}x real time"
    )


def seeds_of(start: int, n: int) -> Sequence[int]:
    """The seeds of ``--start start --seeds n``; ``n`` below 1 is a usage error."""
    if n < 1:
        raise UsageError(f"--seeds {n}: expected at least 1")
    return range(start, start + n)
