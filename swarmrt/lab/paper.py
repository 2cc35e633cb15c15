"""The paper's experiment end to end (``swarmrt paper``): verify, repair, verify again, then run both designs.

:func:`run` is the whole experiment; the command line only parses its flags into
:class:`PaperOptions`.  The stages, in order:

* the model checks (unless skipped): the flawed design's CSP view in the paper's names, its
  verification, the repair (Alg. 1 and 2), and the corrected design under csp and async semantics;
* the experiment: flawed and corrected x simulation and physical, four swarms of real processes
  over Zenoh on loopback, side by side, then the same robot code over many seeds in the
  deterministic simulator;
* the mission in the pymunk world (four swarms), and its trials in the simulator (with ``full``, the
  world campaign of :mod:`swarmrt.lab.world_campaign`, sized for +-5-point intervals);
* the calibrated and modelled incidences (:mod:`swarmrt.lab.paper_evidence`), then the paper's
  claims judged from everything measured (:mod:`swarmrt.lab.claims`).
"""

from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmrt.core.errors import SwarmError
from swarmrt.core.spec import load_spec
from swarmrt.lab.designs import PAPER_CORRECTED, PAPER_FLAWED

if TYPE_CHECKING:  # the runtime is imported when a swarm runs, not when the command line is read
    from swarmrt.runtime.launch import Swarm
    from swarmrt.runtime.summary import RunSummary

__all__ = ["PAPER_RUNS", "TABLE_I", "PaperOptions", "run", "world_plan"]


@dataclass(frozen=True)
class PaperOptions:
    """What one ``swarmrt paper`` run does (the defaults are the command's)."""

    duration: float = 20.0  # seconds per run of the four swarms over Zenoh
    seed: int = 15  # seed of every run (15: the race shows 0.87 s into the run)
    campaign: int = 100  # seeds per design x substrate in the simulator (0: none)
    robots: int = 3  # robots per swarm, as in the paper
    skip_verify: bool = False  # only run the swarms
    world_trials: int = 4  # seeds per design x substrate of the mission in the simulator's world (0: none)
    world_duration: float = 90.0  # seconds per mission in the world (0: no mission over Zenoh)
    full: bool = False  # the full world campaign instead of the small one (swarmrt.lab.world_campaign)
    jobs: int = 1  # worker processes of the world trials in the simulator


def run(options: PaperOptions) -> int:
    """The paper's experiment end to end: verify, repair, verify again, then run both designs on both substrates.

    The paper's empirical claims are judged one by one from what was measured (swarmrt.lab.claims); the
    exit code is what the method guarantees: the flawed design's illegal meta-state is found in the model,
    and the corrected design reaches none, in the model or in any run.

    Ctrl-C (SIGTERM, SIGHUP) at any stage stops the swarms that run (every process by pid, each
    swarm's summary written), prints one line naming the stage and those done, and exits 128 + the
    signal (130 for Ctrl-C).
    """
    stages = _Stages()
    old = {sig: signal.signal(sig, _raise_stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return _paper(options, stages)
    except KeyboardInterrupt as e:
        signum = e.signum if isinstance(e, _StopSignal) else int(signal.SIGINT)
        sys.stdout.flush()
        print(stages.line(signal.Signals(signum).name), file=sys.stderr)
        return 128 + signum
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class _Stages:
    """Which stage of ``swarmrt paper`` runs now and which are done: an interrupted run says how far it got."""

    def __init__(self) -> None:
        self.done: list[str] = []
        self.now = ""

    def begin(self, stage: str) -> None:
        if self.now:
            self.done.append(self.now)
        self.now = stage

    def line(self, signame: str) -> str:
        done = f"; done before it: {', '.join(self.done)}" if self.done else ""
        return f"interrupted by {signame}: swarmrt paper stopped during {self.now or 'start-up'}{done}; no result"


class _StopSignal(KeyboardInterrupt):
    """SIGTERM or SIGHUP, treated as Ctrl-C is: the swarms are stopped, the run says how far it got."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stop(signum: int, _frame: object) -> None:
    raise _StopSignal(signum)


def _paper(options: PaperOptions, stages: _Stages) -> int:
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import calibrated_cells, model_cells, print_claims, world_cells

    evidence: list[Cell] = []
    verified = 0
    if not options.skip_verify:
        stages.begin("the model checks")
        verified = _paper_verify(evidence)
    print()
    stages.begin("the experiment (four swarms over Zenoh)")
    ran = _paper_experiment(options, evidence)
    mission = 0
    if options.world_duration > 0:
        stages.begin("the mission in the world (four swarms)")
        mission = _paper_mission(options, evidence)
    plan = world_plan(options)
    if plan is not None:
        stages.begin("the full world campaign" if options.full else "the world trials in the simulator")
        trials, first = plan
        duration = options.world_duration or 90.0
        evidence.extend(world_cells(trials, duration, first, options.robots, options.jobs, full=options.full))
    stages.begin("the calibrated and modelled incidences")
    evidence.extend(calibrated_cells(options.campaign, options.world_duration or 90.0, options.robots))
    evidence.extend(model_cells(options.robots))
    print_claims(evidence)
    dirty = any(c.design == "corrected" and c.source != "checker" and c.hits for c in evidence)  # any run at all
    if verified or ran or mission or dirty:
        print("result: NOT what the method guarantees (see above)")
        return 1
    if options.skip_verify:
        print("result: the corrected design reached no illegal meta-state in any run above (model checks skipped)")
    else:
        print("result: what the method guarantees holds: the model checker finds the flawed design's illegal")
        print("        meta-state (two path finders) and none in the corrected design, for every k and under async")
        print("        faults; the corrected design reached none in any run above")
    return 0


def world_plan(options: PaperOptions) -> tuple[int, int] | None:
    """The world campaign in the simulator that ``options`` ask for, as (runs per cell, first seed); None for none.

    ``--full`` runs :data:`~swarmrt.lab.world_campaign.FULL_TRIALS` seeds a cell from seed 1, the seeds
    ``swarmrt campaign --world`` runs; the small campaign runs ``world_trials`` seeds from ``seed``.
    """
    if options.full:
        from swarmrt.lab.world_campaign import FULL_TRIALS

        return FULL_TRIALS, 1
    if options.world_trials > 0:
        return options.world_trials, options.seed
    return None


def _paper_verify(evidence: list[Any]) -> int:
    from swarmrt.verify.asynccheck import check_async
    from swarmrt.verify.asyncsem import AsyncOptions
    from swarmrt.verify.checker import check
    from swarmrt.verify.csp import csp_equations
    from swarmrt.verify.cutoff import cutoff
    from swarmrt.verify.repair import (
        PAPER_CHANNELS,
        PAPER_EVENTS,
        PAPER_PROCESSES,
        corrected_equations,
        repair,
        to_yaml,
    )
    from swarmrt.verify.timeline import render_result

    flawed = load_spec(PAPER_FLAWED)
    print("== the flawed robot's CSP view, in the paper's names (Eq. (2))")
    print(csp_equations(flawed, process_names=PAPER_PROCESSES, event_names=PAPER_EVENTS, channel_names=PAPER_CHANNELS))
    print()
    print(f"== verification of {flawed.name} at k={flawed.robots}")
    before = check(flawed)
    print(render_result(before))
    print(f"\n== for every number of robots: {cutoff(flawed).summary}")

    fixed = repair(flawed, max_robots=6)
    trigger = fixed.trigger
    assert trigger is not None
    print(f"\n== repair (Alg. 1): the racing event is {trigger.event!r} ({trigger.describe()}), first at k={trigger.k}")
    print(trigger.reason)
    print("\n== the corrected robot in CSP (Alg. 2; Eq. (3), made correct)")
    print(corrected_equations(fixed.spec))
    print("== meta-states and verdicts per k under csp semantics, before and after")
    print(fixed.table())
    print(f"\n== the corrected design for every number of robots: {cutoff(fixed.spec).summary}")

    print("\n== the corrected design under async semantics, running the real consensus code")
    runs = [
        (2, AsyncOptions(rounds=1, loss=True, dup=True, reorder=True)),
        (2, AsyncOptions(rounds=1, crash=1, partition=1)),
        (3, AsyncOptions(rounds=1, loss=True, dup=True, reorder=True, crash=1, partition=1, max_states=20000)),
    ]
    async_clean = True
    print(f"{'k':>3} {'network and faults':<52} {'states':>8} {'search':>10}  verdicts")
    for k, options in runs:
        r = check_async(fixed.spec, robots=k, options=options)
        async_clean &= r.clean
        bad = ", ".join(name for name, failed in r.verdicts().items() if failed) or "clean"
        search = "complete" if r.extra["complete"] else "bounded"
        print(f"{k:>3} {options.describe():<52} {r.states:>8} {search:>10}  {bad}")
    after = check(fixed.spec)
    from swarmrt.lab.claims import Cell

    found = int(before.violations.get("one-path-finder") is not None)
    for sub in ("simulation", "physical"):  # the checker covers every interleaving, so every substrate's timing
        evidence.append(Cell("checker", "flawed", sub, found, 1, "k"))
        evidence.append(Cell("checker", "corrected", sub, int(not (after.clean and async_clean)), 1, "k"))
    if before.violations.get("one-path-finder") is None or not after.clean or not async_clean:
        print("verification: NOT as in the paper")
        return 1
    if to_yaml(fixed.spec) != PAPER_CORRECTED.read_text(encoding="utf-8"):
        print(f"verification: the repair differs from {PAPER_CORRECTED.name}, which the experiment runs")
        return 1
    return 0


PAPER_RUNS = [(spec, sub) for spec in (PAPER_FLAWED, PAPER_CORRECTED) for sub in ("simulation", "physical")]


def _four_swarms(
    options: PaperOptions, duration: float, *, world: bool
) -> tuple[list[tuple[Path, str]], dict[int, RunSummary], dict[int, str]]:
    """Flawed and corrected x simulation and physical, side by side; their summaries by index into the runs."""
    from swarmrt.runtime.launch import Swarm, UpOptions

    # every process must have booted before the swarms start: about 0.35 CPU-s each, on 2 cores
    processes = len(PAPER_RUNS) * (options.robots + (2 if world else 1))
    delay = 1.5 + 0.25 * processes
    swarms = [
        Swarm(
            UpOptions(
                spec=str(spec),
                robots=options.robots,
                substrate=sub,
                duration=duration,
                seed=options.seed,
                world=world,
                start_delay=delay,
            )
        )
        for spec, sub in PAPER_RUNS
    ]
    results, errors = _side_by_side(swarms)
    return PAPER_RUNS, results, errors


def _side_by_side(swarms: list[Swarm]) -> tuple[dict[int, RunSummary], dict[int, str]]:
    """Run swarms at once, one thread each; Ctrl-C stops them all, then goes on up (KeyboardInterrupt)."""
    import threading

    results: dict[int, RunSummary] = {}
    errors: dict[int, str] = {}

    # Waiting is on events, not on Thread.join: a Ctrl-C that interrupts join() on Python 3.11 can mark
    # the thread joined as stopped while it still runs (bpo-45274), and the process would then exit
    # under the swarm that thread is stopping, leaving its processes behind.
    done = [threading.Event() for _ in swarms]

    def go(i: int) -> None:
        try:
            swarms[i].run()
            result = swarms[i].result
            assert result is not None  # run() returned: its summary is written
            results[i] = result
        except SwarmError as e:
            errors[i] = str(e)
        finally:
            done[i].set()

    threads = [threading.Thread(target=go, args=(i,)) for i in range(len(swarms))]
    started: list[threading.Event] = []
    try:
        for t, ev in zip(threads, done, strict=True):
            t.start()
            started.append(ev)
        for ev in done:
            while not ev.wait(0.2):
                pass
    except KeyboardInterrupt as e:
        name = signal.Signals(e.signum).name if isinstance(e, _StopSignal) else "SIGINT"
        for s in swarms:
            s.cancel(name)
        _wait_all(started)
        raise
    return results, errors


def _wait_all(events: list[Any]) -> None:
    """Wait until every event is set, through further Ctrl-Cs: each swarm's stop is bounded (SIGKILL after grace)."""
    pending = list(events)
    while pending:
        try:
            for ev in pending:
                while not ev.wait(0.2):
                    pass
        except KeyboardInterrupt:
            pass
        pending = [ev for ev in pending if not ev.is_set()]


# Table I of the paper (ms, mean ± delta), and the transitions of the two designs that correspond to its rows.
TABLE_I = (
    ("s0 -> s1", "detection -> consensus", (0.07, 0.02), (1588.60, 1390.80), ("detection->consensus",)),
    ("s1 -> s2", "consensus -> path finding", (160.19, 4.50), (98.90, 57.70), ("consensus->path_finding",)),
    ("s2 -> s3", "path finding -> following", (31.16, 1.66), (116.10, 56.50), ("path_finding->path_following",)),
    ("s0 -> s4", "detection -> idle", (129.04, 2.99), (1698.10, 1414.00), ("detection->idle",)),
    ("s4 -> s3", "idle -> path following", (37.48, 1.90), (79.00, 26.70), ("idle->path_following",)),
)


def _pooled(stats: list[tuple[int, float, float] | None]) -> tuple[int, float, float] | None:
    """Pool (n, mean, std) measurements into one (None and empty ones are none)."""
    rows = [st for st in stats if st is not None and st[0]]
    n = sum(k for k, _, _ in rows)
    if n == 0:
        return None
    mean = sum(k * m for k, m, _ in rows) / n
    ss = sum((k - 1) * sd**2 + k * (m - mean) ** 2 for k, m, sd in rows)
    return n, mean, (ss / (n - 1)) ** 0.5 if n > 1 else 0.0


def _paper_mission(options: PaperOptions, evidence: list[Any]) -> int:
    """The whole mission in the pymunk world: both designs x both substrates, four swarms at once."""
    from swarmrt.lab.campaign import timing_from_counts

    secs = options.world_duration
    print(f"\n== the mission in the world: a pymunk world server, a supervisor and {options.robots} robots per swarm,")
    print(f"   {secs:g} s per run, seed {options.seed}: search, identify, converge and push the object into the goal")
    runs, results, errors = _four_swarms(options, secs, world=True)
    head = f"{'design':<16} {'substrate':<11} {'episodes':>8} {'s/episode':>9}"
    print(head + f" {'illegal meta-states':>20} {'disagreements':>13}")
    for i, (spec, sub) in enumerate(runs):
        r = results.get(i)
        if r is None:
            print(f"{spec.stem:<16} {sub:<11} failed: {errors.get(i)}")
            continue
        w = r.world
        n = int(w.get("episodes", 0))
        durations = w.get("episode_s") or []
        per = f"{sum(durations) / len(durations):.1f}" if durations else "-"
        line = f"{r.design:<16} {sub:<11} {n:>8} {per:>9}"
        print(line + f" {r.counts.illegal_meta_states:>20} {r.counts.consensus_disagreements:>13}")
    print("\n   Table I, the paper's (mean ± delta, ms) beside the times measured in these runs (mean ± std, n):")
    print(f"   {'':<8} {'':<27} {'paper sim':>17} {'measured sim':>24} {'paper phys':>19} {'measured phys':>24}")
    for row, name, sim, phys, keys in TABLE_I:
        cells = []
        for sub in ("simulation", "physical"):
            found = [timing_from_counts(r.counts).get(k) for i, r in results.items() for k in keys if runs[i][1] == sub]
            pooled = _pooled(found)
            cells.append("-" if pooled is None else f"{pooled[1]:.1f} ± {pooled[2]:.1f} ({pooled[0]})")
        print(
            f"   {row:<8} {name:<27} {sim[0]:>8.2f} ± {sim[1]:<6.2f} {cells[0]:>24}"
            f" {phys[0]:>9.2f} ± {phys[1]:<7.2f} {cells[1]:>24}"
        )
    print("   (times include the stay in the first state, as the paper defines them; in the world, s0 -> s1 and")
    print("   s0 -> s4 are the emulated compute time T, the others come from the network, the consensus and the")
    print("   robots' own motion)")
    print("recordings (MCAP per process, world.json, report.json):")
    for _, r in sorted(results.items()):
        print(f"   {r.run_dir}/")
    _live_cells(evidence, "world-live", runs, results)
    if errors or len(results) != len(runs):
        return 1
    counts = [results[i].counts for i in (2, 3)]
    clean = all(c.illegal_meta_states == 0 and c.consensus_disagreements == 0 for c in counts)
    moved = all(int(results[i].world.get("episodes", 0)) >= 1 for i in (2, 3))
    if not clean:
        print("mission: the corrected design was not clean")
    if not moved:
        print("mission: the corrected design did not complete an episode on every substrate")
    return 0 if clean and moved else 1


def _live_cells(evidence: list[Any], source: str, runs: list[tuple[Path, str]], results: dict[int, RunSummary]) -> None:
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import design_of

    for i, (spec, sub) in enumerate(runs):
        if i in results:
            evidence.append(Cell(source, design_of(spec.stem), sub, int(results[i].counts.illegal_meta_states > 0), 1))


def _paper_experiment(options: PaperOptions, evidence: list[Any]) -> int:
    """Both designs x both substrates, as real processes over Zenoh on loopback (four swarms at once)."""

    print(f"== the experiment: {options.robots} robot processes per swarm over Zenoh (peer mode on loopback),")
    print(f"   {options.duration:g} s per run, seed {options.seed}; the four swarms run side by side")
    runs, results, errors = _four_swarms(options, options.duration, world=False)
    header = f"{'design':<16} {'substrate':<11} {'rounds':>6} {'illegal meta-states':>20} {'disagreements':>13}"
    print(header + f" {'msgs sent':>9} {'rejected':>8}")
    for i, (spec, sub) in enumerate(runs):
        r = results.get(i)
        if r is None:
            print(f"{spec.stem:<16} {sub:<11} failed: {errors.get(i)}")
            continue
        print(
            f"{r.design:<16} {sub:<11} {r.counts.rounds_completed:>6} {r.counts.illegal_meta_states:>20}"
            f" {r.counts.consensus_disagreements:>13} {r.messages_sent:>9} {r.messages_rejected:>8}"
        )
    for _, r in sorted(results.items()):
        for iv in r.counts.illegal_intervals[:3]:
            where = f"{r.design} / {r.substrate}"
            print(f"   {where}: {iv['invariant']} robots {iv['robots']} for {iv['duration_ms']:.1f} ms")
    print("recordings (MCAP, one per process; open them in Foxglove):")
    for _, r in sorted(results.items()):
        print(f"   {r.run_dir}/  ({len(r.recordings)} files, report.json)")
    _live_cells(evidence, "live", runs, results)
    if options.campaign:
        _paper_campaign(options, runs, evidence)
    if errors or len(results) != len(runs):
        return 1
    flawed_bad = results[1].counts.illegal_meta_states > 0  # physical: evidence for claim 1, not a guarantee
    corrected_ok = all(
        results[i].counts.illegal_meta_states == 0
        and results[i].counts.consensus_disagreements == 0
        and results[i].counts.rounds_completed > 0
        for i in (2, 3)
    )
    if not flawed_bad:
        print("experiment: the flawed design showed no illegal meta-state on the physical substrate this time")
    if not corrected_ok:
        print("experiment: the corrected design was not clean, or completed no round")
    return 0 if corrected_ok else 1


def _paper_campaign(options: PaperOptions, runs: list[tuple[Path, str]], evidence: list[Any]) -> None:
    """How often the race shows: the same robot code in the deterministic simulator, over many seeds."""
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import PER_OBJECT, design_of, interval_columns, object_hit
    from swarmrt.runtime.substrate import load_profile
    from swarmrt.runtime.summary import RunCounts
    from swarmrt.sim.localswarm import LocalSwarm

    n = options.campaign
    print("\n== how often: the same robot code in the deterministic simulator (in-memory bus, virtual clock),")
    print(f"   seeds 1..{n}, {options.duration:g} s of swarm time each")
    head = f"{'design':<16} {'substrate':<11} {'runs with illegal':>17} {'95 % interval':>15} {'width':>9}"
    print(head + f" {'illegal episodes':>16} {'rounds':>7}")
    for path, sub in runs:
        spec = load_spec(path)
        profile = load_profile(sub, spec)
        hit = episodes = rounds = objects = 0
        for seed in range(1, n + 1):
            sim = LocalSwarm(spec, profile, robots=options.robots, seed=seed)
            sim.start()
            sim.run_for(options.duration)
            counts = RunCounts.from_mapping(sim.finish(), "the simulator's summary")
            hit += counts.illegal_meta_states > 0
            objects += object_hit(sim)
            episodes += counts.illegal_meta_states
            rounds += counts.rounds_completed
        cell = Cell("abstract", design_of(spec.name), sub, hit, n)
        print(f"{spec.name:<16} {sub:<11} {f'{hit}/{n}':>17} {interval_columns(cell)} {episodes:>16} {rounds:>7}")
        evidence.append(cell)
        if design_of(spec.name) == "flawed":
            evidence.append(Cell("abstract" + PER_OBJECT, "flawed", sub, objects, n))
