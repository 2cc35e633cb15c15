"""The ``swarmrt`` command line: one program, one subcommand per job.

Exit codes: 0 when every verdict is clean, 1 when a verdict fails, 2 on bad
input (a :class:`SwarmError`, printed as one line, never a traceback).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmrt.core import argtypes
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.spec import Spec, SpecWarning, load_spec
from swarmrt.lab.designs import PAPER_CORRECTED, PAPER_FLAWED
from swarmrt.verify.progress import Reporter, peak_memory

if TYPE_CHECKING:
    from swarmrt.verify.certify import Certificate


# The names Eq. (2) of the paper gives the flawed design's processes, events and channel.
PAPER_PROCESSES = {"idle": "R", "path_finding": "P", "path_following": "F"}
PAPER_EVENTS = {"locate": "l", "detect": "d", "reject": "¬d", "transported": "t"}
PAPER_CHANNELS = {"path": "c"}

Handler = Callable[[argparse.Namespace], int]

# Subcommands that are whole programs with their own parsers (and the processes `swarmrt up` and compose start).
PROCESSES = {
    "supervise": ("swarmrt.runtime.supervisor", "main"),
    "router": ("swarmrt.runtime.router", "main"),
    "certs": ("swarmrt.runtime.certs", "main"),
    "dash": ("swarmrt.ops.dash", "main"),
    "inject": ("swarmrt.ops.inject", "main"),
    "scenario": ("swarmrt.ops.scenario_runner", "main"),
    "fuzz": ("swarmrt.sim.fuzz_runner", "main"),
    "campaign": ("swarmrt.lab.campaign_runner", "main"),
}


PROGRESS_S = 10.0  # seconds between two progress lines of a search on a terminal


# The value types of this program's flags (shared with every other program: see swarmrt.core.argtypes).
_count = argtypes.count()
_seconds = argtypes.seconds()
_positive = argtypes.positive()
_robots = argtypes.robots
MAX_JOBS = 256  # worker processes: far more than the cores of any machine this runs on


def _load(args: argparse.Namespace) -> Spec:
    spec = load_spec(args.spec)
    if getattr(args, "robots", None) is not None:
        spec = spec.with_robots(args.robots)
    return spec


def cmd_check(args: argparse.Namespace) -> int:
    from swarmrt.verify.checker import check
    from swarmrt.verify.cutoff import cutoff
    from swarmrt.verify.timeline import render_result

    spec = _load(args)
    every = args.progress if args.progress is not None else (PROGRESS_S if sys.stderr.isatty() else 0.0)
    reporter = Reporter(sys.stderr, every, time.monotonic, memory=peak_memory) if every > 0 else None
    try:
        if args.semantics == "async":
            result = _check_async(spec, args, reporter)
        else:
            faults = [f"--{n.replace('_', '-')}" for n in ASYNC_FLAGS if getattr(args, n) not in (None, False, 0)]
            if faults:
                raise UsageError(f"{', '.join(faults)} {'needs' if len(faults) == 1 else 'need'} --semantics async")
            result = check(spec, symmetry=args.symmetry == "on", progress=reporter)
    except KeyboardInterrupt:
        where = f" after {reporter.line()}" if reporter is not None and reporter.transitions else ""
        print(f"interrupted: the search stopped{where}; no verdict", file=sys.stderr)
        return 130
    if args.cutoff and args.semantics == "csp":
        result.extra["cutoff"] = cutoff(spec).to_json()
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(render_result(result))
    return 0 if result.clean else 1


ASYNC_FLAGS = (
    "loss",
    "dup",
    "reorder",
    "pool",
    "no_covering",
    "no_fold",
    "detector",
    "crash",
    "partition",
    "channel_bound",
    "rounds",
    "max_lag",
    "max_states",
    "jobs",
)


def _check_async(spec: Spec, args: argparse.Namespace, progress: Reporter | None = None) -> Any:
    from swarmrt.core.consensus import Variant
    from swarmrt.verify.asynccheck import check_async
    from swarmrt.verify.asyncsem import AsyncOptions

    if args.no_covering and not args.pool:
        raise UsageError("--no-covering needs --pool: the covering search applies to message pools only")
    if args.no_fold and not args.pool:
        raise UsageError("--no-fold needs --pool: local cycles are folded with message pools only")
    if args.detector and not args.pool:
        raise UsageError(
            f"--detector {args.detector} needs --pool: on the explicit links every robot sees a crash at once"
        )
    if args.pool and args.channel_bound:
        raise UsageError(f"--channel-bound {args.channel_bound} means nothing with --pool: pooled links are unbounded")
    defaults = AsyncOptions()
    options = AsyncOptions(
        loss=args.loss,
        dup=args.dup,
        reorder=args.reorder,
        crash=args.crash or 0,
        partition=args.partition or 0,
        channel_bound=args.channel_bound or defaults.channel_bound,
        rounds=defaults.rounds if args.rounds is None else args.rounds,
        max_lag=args.max_lag or defaults.max_lag,
        max_states=args.max_states or 0,
        symmetry=args.symmetry == "on",
        variant=Variant(args.variant),
        pool=args.pool,
        reduce=not args.no_covering,
        fold=not args.no_fold,
        detector=args.detector or defaults.detector,
    )
    if spec.consensus is None and options.variant is not Variant.CORRECT:
        raise UsageError(f"--variant {args.variant} needs a spec with a consensus block")
    if args.jobs is not None:
        if not (args.pool and args.crash):
            raise UsageError(
                f"--jobs {args.jobs} needs --pool and --crash: it runs one search per way of sharing out the crashes"
            )
        from swarmrt.verify.shares import check_shares

        # each worker prints its own progress lines, as often as this search's reporter would
        return check_shares(spec, options=options, jobs=args.jobs, every=progress.every if progress else 0.0)
    return check_async(spec, options=options, progress=progress)


def cmd_repair(args: argparse.Namespace) -> int:
    """Repair, then verify what repair wrote (csp for every k, async with faults) before calling it correct."""
    from swarmrt.verify.certify import certify
    from swarmrt.verify.repair import RepairError, corrected_equations, repair, to_yaml

    spec = load_spec(args.spec)
    try:
        result = repair(spec, max_robots=args.robots)
    except RepairError as exc:
        return _refuse(spec, args.robots, exc)
    if result.trigger is not None:
        trigger = result.trigger
        print(f"== {spec.name}: consensus inserted on {trigger.event} ({trigger.describe()}); verified below")
        print(f"\n== trigger: {trigger.event} ({trigger.describe()}), first at k={trigger.k}\n{trigger.reason}")
        print("\n== the corrected robot in CSP (Eq. (3), made correct)\n" + corrected_equations(result.spec))
        print("== meta-states and verdicts per k under csp semantics, before and after\n" + result.table())
    else:
        print(
            f"== {spec.name} passes every check under csp semantics for k=2..{args.robots}: nothing to repair, "
            "the spec is returned unchanged; verified below"
        )
    for note in result.notes:
        print(f"note: {note}")
    every = args.progress if args.progress is not None else (PROGRESS_S if sys.stderr.isatty() else 0.0)

    def progress(label: str) -> Reporter | None:
        return Reporter(sys.stderr, every, time.monotonic, label=label, memory=peak_memory) if every > 0 else None

    try:
        cert = certify(
            result.spec, max_robots=args.robots, max_states=args.max_states, quick=args.quick, progress=progress
        )
    except KeyboardInterrupt:
        print("interrupted: the verification stopped; no verdict, nothing written", file=sys.stderr)
        return 130
    print(f"\n== what was verified on {result.spec.name}\n" + cert.table())
    _print_failures(cert)
    print(cert.summary())
    if args.quick:
        print("--quick: async semantics (the real consensus code under faults) was not checked")
    try:
        Path(args.output).write_text(to_yaml(result.spec), encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"-o {args.output}: cannot write: {exc.strerror}") from None
    what = "it fails the verification above" if cert.failed else "every check above that ran found no violation"
    print(f"wrote {args.output} ({what})", file=sys.stderr)
    return 1 if cert.failed else 0


def _print_failures(cert: Certificate) -> None:
    """The first failing check's counterexample, in its semantics' timeline (or an argument's reasons)."""
    from swarmrt.verify.timeline import render_result

    failures = cert.failures()
    if not failures:
        return
    row = failures[0]
    faults = "no faults" if row.faults == "none" else row.faults
    print(f"== counterexample: {row.semantics} semantics, k={row.robots}, {faults}")
    print(render_result(row.result) if row.result is not None else row.note)
    if len(failures) > 1:
        print("(also failing: " + ", ".join(f"{r.semantics} k={r.robots}" for r in failures[1:]) + ")")
    print()


def _refuse(spec: Spec, max_robots: int, exc: SwarmError) -> int:
    """Repair does not apply: say why, show the first failing check, write nothing, exit 1."""
    from swarmrt.verify.checker import check
    from swarmrt.verify.timeline import render_result

    print(f"repair refused: {exc}")
    for k in range(2, max_robots + 1):
        result = check(spec, robots=k, symmetry=True)
        if not result.clean:
            print(f"\n== the first failing check, at k={k}\n" + render_result(result))
            break
    print("nothing written")
    return 1


def cmd_csp(args: argparse.Namespace) -> int:
    from swarmrt.verify.csp import csp_equations, to_cspm
    from swarmrt.verify.promela import to_promela

    spec = _load(args)
    print(csp_equations(spec))
    for option, render in (("cspm", to_cspm), ("promela", to_promela)):
        target = getattr(args, option)
        if target:
            text = render(spec, spec.robots)
            try:
                Path(target).write_text(text, encoding="utf-8")
            except OSError as exc:
                raise UsageError(f"--{option} {target}: cannot write: {exc.strerror}") from None
            print(f"wrote {target} ({option}, {spec.robots} robots)", file=sys.stderr)
    return 0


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


def cmd_paper(args: argparse.Namespace) -> int:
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
        return _paper(args, stages)
    except KeyboardInterrupt as e:
        signum = e.signum if isinstance(e, _StopSignal) else int(signal.SIGINT)
        sys.stdout.flush()
        print(stages.line(signal.Signals(signum).name), file=sys.stderr)
        return 128 + signum
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _paper(args: argparse.Namespace, stages: _Stages) -> int:
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import calibrated_cells, model_cells, print_claims, world_cells

    evidence: list[Cell] = []
    verified = 0
    if not args.skip_verify:
        stages.begin("the model checks")
        verified = _paper_verify(evidence)
    print()
    stages.begin("the experiment (four swarms over Zenoh)")
    ran = _paper_experiment(args, evidence)
    mission = 0
    if args.world_duration > 0:
        stages.begin("the mission in the world (four swarms)")
        mission = _paper_mission(args, evidence)
    if args.world_trials > 0:
        stages.begin("the world trials in the simulator")
        evidence.extend(world_cells(args.world_trials, args.world_duration or 90.0, args.seed, args.robots))
    stages.begin("the calibrated and modelled incidences")
    evidence.extend(calibrated_cells(args.campaign, args.world_duration or 90.0, args.robots))
    evidence.extend(model_cells(args.robots))
    print_claims(evidence)
    dirty = any(c.design == "corrected" and c.source != "checker" and c.hits for c in evidence)  # any run at all
    if verified or ran or mission or dirty:
        print("result: NOT what the method guarantees (see above)")
        return 1
    if args.skip_verify:
        print("result: the corrected design reached no illegal meta-state in any run above (model checks skipped)")
    else:
        print("result: what the method guarantees holds: the model checker finds the flawed design's illegal")
        print("        meta-state (two path finders) and none in the corrected design, for every k and under async")
        print("        faults; the corrected design reached none in any run above")
    return 0


def _paper_verify(evidence: list[Any]) -> int:
    from swarmrt.verify.asynccheck import check_async
    from swarmrt.verify.asyncsem import AsyncOptions
    from swarmrt.verify.checker import check
    from swarmrt.verify.csp import csp_equations
    from swarmrt.verify.cutoff import cutoff
    from swarmrt.verify.repair import corrected_equations, repair, to_yaml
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
    args: argparse.Namespace, duration: float, *, world: bool
) -> tuple[list[tuple[Path, str]], dict[int, dict[str, Any]], dict[int, str]]:
    """Flawed and corrected x simulation and physical, side by side; their summaries by index into the runs."""
    from swarmrt.runtime.launch import Swarm, UpOptions

    # every process must have booted before the swarms start: about 0.35 CPU-s each, on 2 cores
    processes = len(PAPER_RUNS) * (args.robots + (2 if world else 1))
    delay = 1.5 + 0.25 * processes
    swarms = [
        Swarm(
            UpOptions(
                spec=str(spec),
                robots=args.robots,
                substrate=sub,
                duration=duration,
                seed=args.seed,
                world=world,
                start_delay=delay,
            )
        )
        for spec, sub in PAPER_RUNS
    ]
    results, errors = _side_by_side(swarms)
    return PAPER_RUNS, results, errors


def _side_by_side(swarms: list[Any]) -> tuple[dict[int, dict[str, Any]], dict[int, str]]:
    """Run swarms at once, one thread each; Ctrl-C stops them all, then goes on up (KeyboardInterrupt)."""
    import threading

    results: dict[int, dict[str, Any]] = {}
    errors: dict[int, str] = {}

    # Waiting is on events, not on Thread.join: a Ctrl-C that interrupts join() on Python 3.11 can mark
    # the thread joined as stopped while it still runs (bpo-45274), and the process would then exit
    # under the swarm that thread is stopping, leaving its processes behind.
    done = [threading.Event() for _ in swarms]

    def go(i: int) -> None:
        try:
            results[i] = swarms[i].run()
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


def _pooled(stats: list[dict[str, Any]]) -> tuple[int, float, float] | None:
    """Pool (n, mean, std) measurements into one."""
    stats = [st for st in stats if st and st.get("n")]
    n = sum(int(st["n"]) for st in stats)
    if n == 0:
        return None
    mean = sum(st["n"] * st["mean_ms"] for st in stats) / n
    ss = sum((st["n"] - 1) * st["std_ms"] ** 2 + st["n"] * (st["mean_ms"] - mean) ** 2 for st in stats)
    return n, mean, (ss / (n - 1)) ** 0.5 if n > 1 else 0.0


def _paper_mission(args: argparse.Namespace, evidence: list[Any]) -> int:
    """The whole mission in the pymunk world: both designs x both substrates, four swarms at once."""

    secs = args.world_duration
    print(f"\n== the mission in the world: a pymunk world server, a supervisor and {args.robots} robots per swarm,")
    print(f"   {secs:g} s per run, seed {args.seed}: search, identify, converge and push the object into the goal")
    runs, results, errors = _four_swarms(args, secs, world=True)
    head = f"{'design':<16} {'substrate':<11} {'episodes':>8} {'s/episode':>9}"
    print(head + f" {'illegal meta-states':>20} {'disagreements':>13}")
    for i, (spec, sub) in enumerate(runs):
        r = results.get(i)
        if r is None:
            print(f"{spec.stem:<16} {sub:<11} failed: {errors.get(i)}")
            continue
        w = r.get("world") or {}
        n = int(w.get("episodes", 0))
        durations = w.get("episode_s") or []
        per = f"{sum(durations) / len(durations):.1f}" if durations else "-"
        line = f"{r['design']:<16} {sub:<11} {n:>8} {per:>9}"
        print(line + f" {r['illegal_meta_states']:>20} {r['consensus_disagreements']:>13}")
    print("\n   Table I, the paper's (mean ± delta, ms) beside the times measured in these runs (mean ± std, n):")
    print(f"   {'':<8} {'':<27} {'paper sim':>17} {'measured sim':>24} {'paper phys':>19} {'measured phys':>24}")
    for row, name, sim, phys, keys in TABLE_I:
        cells = []
        for sub in ("simulation", "physical"):
            found = [r["timing"].get(k, {}) for i, r in results.items() for k in keys if runs[i][1] == sub]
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
        print(f"   {r['run_dir']}/")
    _live_cells(evidence, "world-live", runs, results)
    if errors or len(results) != len(runs):
        return 1
    clean = all(results[i]["illegal_meta_states"] == 0 and results[i]["consensus_disagreements"] == 0 for i in (2, 3))
    moved = all(int((results[i].get("world") or {}).get("episodes", 0)) >= 1 for i in (2, 3))
    if not clean:
        print("mission: the corrected design was not clean")
    if not moved:
        print("mission: the corrected design did not complete an episode on every substrate")
    return 0 if clean and moved else 1


def _live_cells(evidence: list[Any], source: str, runs: list[tuple[Path, str]], results: dict[int, Any]) -> None:
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import design_of

    for i, (spec, sub) in enumerate(runs):
        if i in results:
            evidence.append(Cell(source, design_of(spec.stem), sub, int(results[i]["illegal_meta_states"] > 0), 1))


def _paper_experiment(args: argparse.Namespace, evidence: list[Any]) -> int:
    """Both designs x both substrates, as real processes over Zenoh on loopback (four swarms at once)."""

    print(f"== the experiment: {args.robots} robot processes per swarm over Zenoh (peer mode on loopback),")
    print(f"   {args.duration:g} s per run, seed {args.seed}; the four swarms run side by side")
    runs, results, errors = _four_swarms(args, args.duration, world=False)
    header = f"{'design':<16} {'substrate':<11} {'rounds':>6} {'illegal meta-states':>20} {'disagreements':>13}"
    print(header + f" {'msgs sent':>9} {'rejected':>8}")
    for i, (spec, sub) in enumerate(runs):
        r = results.get(i)
        if r is None:
            print(f"{spec.stem:<16} {sub:<11} failed: {errors.get(i)}")
            continue
        print(
            f"{r['design']:<16} {sub:<11} {r['rounds_completed']:>6} {r['illegal_meta_states']:>20}"
            f" {r['consensus_disagreements']:>13} {r['messages_sent']:>9} {r['messages_rejected']:>8}"
        )
    for _, r in sorted(results.items()):
        for iv in r["illegal_intervals"][:3]:
            where = f"{r['design']} / {r['substrate']}"
            print(f"   {where}: {iv['invariant']} robots {iv['robots']} for {iv['duration_ms']:.1f} ms")
    print("recordings (MCAP, one per process; open them in Foxglove):")
    for _, r in sorted(results.items()):
        print(f"   {r['run_dir']}/  ({len(r['recordings'])} files, report.json)")
    _live_cells(evidence, "live", runs, results)
    if args.campaign:
        _paper_campaign(args, runs, evidence)
    if errors or len(results) != len(runs):
        return 1
    flawed_bad = results[1]["illegal_meta_states"] > 0  # physical: evidence for claim 1, not a guarantee
    corrected_ok = all(
        results[i]["illegal_meta_states"] == 0
        and results[i]["consensus_disagreements"] == 0
        and results[i]["rounds_completed"] > 0
        for i in (2, 3)
    )
    if not flawed_bad:
        print("experiment: the flawed design showed no illegal meta-state on the physical substrate this time")
    if not corrected_ok:
        print("experiment: the corrected design was not clean, or completed no round")
    return 0 if corrected_ok else 1


def _paper_campaign(args: argparse.Namespace, runs: list[tuple[Path, str]], evidence: list[Any]) -> None:
    """How often the race shows: the same robot code in the deterministic simulator, over many seeds."""
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import PER_OBJECT, design_of, object_hit
    from swarmrt.runtime.substrate import load_profile
    from swarmrt.sim.localswarm import LocalSwarm

    n = args.campaign
    print("\n== how often: the same robot code in the deterministic simulator (in-memory bus, virtual clock),")
    print(f"   seeds 1..{n}, {args.duration:g} s of swarm time each")
    print(f"{'design':<16} {'substrate':<11} {'runs with illegal':>17} {'illegal episodes':>16} {'rounds':>7}")
    for path, sub in runs:
        spec = load_spec(path)
        profile = load_profile(sub, spec)
        hit = episodes = rounds = objects = 0
        for seed in range(1, n + 1):
            sim = LocalSwarm(spec, profile, robots=args.robots, seed=seed)
            sim.start()
            sim.run_for(args.duration)
            summary = sim.finish()
            hit += summary["illegal_meta_states"] > 0
            objects += object_hit(sim)
            episodes += summary["illegal_meta_states"]
            rounds += summary["rounds_completed"]
        print(f"{spec.name:<16} {sub:<11} {f'{hit}/{n}':>17} {episodes:>16} {rounds:>7}")
        evidence.append(Cell("abstract", design_of(spec.name), sub, hit, n))
        if design_of(spec.name) == "flawed":
            evidence.append(Cell("abstract" + PER_OBJECT, "flawed", sub, objects, n))


def cmd_up(args: argparse.Namespace) -> int:
    from swarmrt.runtime.launch import Swarm, UpOptions, safety_violated, signals_cancel

    opts = UpOptions(
        spec=args.spec,
        robots=args.robots,
        substrate=args.substrate,
        duration=args.duration,
        seed=args.seed,
        swarm=args.swarm or "",
        run_dir=args.run_dir or "",
        sub=args.sub,
        env=args.env,
        variant=args.variant,
        zenoh_mode=args.zenoh_mode or "",
        zenoh_connect=args.zenoh_connect or [],
        window_ms=args.window_ms,
        hold_ms=args.hold_ms,
        stall_s=args.stall_s,
        world=args.world,
        record_video=args.record_video or "",
        tls_dir=args.tls_dir or "",
    )
    swarm = Swarm(opts)
    for line in swarm.warnings:
        print(f"swarmrt: warning: {line}", file=sys.stderr, flush=True)
    with signals_cancel(swarm):  # Ctrl-C, SIGTERM, SIGHUP: stop every process, write the summary, then exit
        summary = swarm.run()
    signum = _signal_number(summary["ended_by"])
    if summary["interrupted"]:
        why = f"by {summary['ended_by']}" if signum else f"({summary['ended_by']})"
        print(
            f"interrupted {why}: the swarm was stopped early; its summary is in {swarm.run_dir / 'summary.json'}",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "robot_stats"}, indent=2))
    else:
        print(f"{summary['design']} on {summary['substrate']}: {summary['robots']} robots, seed {summary['seed']}")
        for key in ("rounds_completed", "illegal_meta_states", "consensus_disagreements", "stalls", "crashes"):
            print(f"  {key.replace('_', ' '):<24} {summary[key]}")
        print(f"  {'messages sent/rejected':<24} {summary['messages_sent']} / {summary['messages_rejected']}")
        for ex in summary.get("exits", []):
            said = f": {ex['said']}" if ex.get("said") else ""
            print(f"  {ex['name']} ended at {ex['t_s']:.1f} s, not by the launcher ({ex['how']}){said}")
        for iv in summary["illegal_intervals"]:
            print(
                f"  illegal: {iv['invariant']} robots {iv['robots']} {iv['meta_state']} for {iv['duration_ms']:.1f} ms"
            )
        d = summary["verdict_delay_ms"]
        if d:
            print(f"  verdict delay p50/p99   {d.get('p50', 0):.2f} / {d.get('p99', 0):.2f} ms")
        w = summary.get("world") or {}
        if w:
            print(f"  episodes completed       {w.get('episodes', w.get('error', '?'))}")
        if summary.get("video"):
            print(f"  video                    {summary['video']}")
        if summary.get("tls"):
            print(f"  links                    mutual TLS, certificates in {summary['tls']['dir']}")
        print(f"  run directory            {summary['run_dir']}")
    if safety_violated(summary):
        return 1
    return 128 + signum if signum else 0


def _signal_number(name: str) -> int:
    """The number of the signal called ``name`` (e.g. ``SIGTERM``: 15); 0 if it names none."""
    try:
        return int(signal.Signals[name]) if name.startswith("SIG") else 0
    except KeyError:
        return 0


def cmd_snapshot(args: argparse.Namespace) -> int:
    from world.snapshot import snapshot

    path = snapshot(args.output, robots=args.robots, seed=args.seed, substrate=args.substrate)
    print(f"wrote {path}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from swarmrt.runtime.recover import recover_all

    for r in recover_all(args.paths):
        print(r.describe())
    return 0
def _variants() -> tuple[str, ...]:
    from swarmrt.core.consensus import Variant

    return tuple(v.value for v in Variant)


def _add_up_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--substrate", default="physical", help="simulation, physical (default), or a profile file")
    p.add_argument("--duration", type=_seconds, default=20.0, help="seconds the swarm runs (default 20)")
    p.add_argument("--seed", type=argtypes.seed, default=1, help="seeds every random choice of the run (default 1)")
    p.add_argument("--sub", action="append", default=[], metavar="KEY=VALUE", help="override a substrate setting")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="override the environment")
    p.add_argument(
        "--variant",
        default="correct",
        choices=_variants(),
        help="consensus variant (a deliberately broken one, to see it caught)",
    )
    p.add_argument("--swarm", type=argtypes.swarm_name, help="swarm id (default: derived from design, substrate, seed)")
    p.add_argument(
        "--run-dir",
        type=argtypes.output_dir,
        help="where logs, recordings and the report go (default runs/<stamp>-<swarm>)",
    )
    p.add_argument("--window-ms", type=argtypes.milliseconds(), default=5.0, help="the supervisor's HLC reorder window")
    p.add_argument(
        "--hold-ms",
        type=argtypes.milliseconds(),
        default=2000.0,
        help="the supervisor waits for every live robot's stream (its CLOCK pulses) this long at most (0: not)",
    )
    p.add_argument(
        "--stall-s",
        type=argtypes.seconds(strict=True),
        help="the supervisor's stall threshold (default 10 s; 60 s with --world)",
    )
    p.add_argument("--world", action="store_true", help="run the pymunk world server: the whole mission")
    p.add_argument("--record-video", metavar="FILE.mp4", help="with --world: an MP4 of the arena from above")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), help="multi-host: mode towards the router")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT", help="multi-host: a zenohd router endpoint")
    p.add_argument(
        "--tls-dir",
        metavar="DIR",
        help="mutual TLS on every link, with the CA and per-process certificates of `swarmrt certs --out DIR "
        "--hosts supervisor,robot-0,...` (default: plain TCP, authenticated but readable)",
    )


def build_parser() -> argparse.ArgumentParser:
    from swarmrt.verify.asyncsem import DETECTORS
    from swarmrt.verify.certify import DEFAULT_MAX_STATES

    parser = argtypes.Parser(prog="swarmrt", description="Correct-by-design robot swarms.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("check", help="explore the k-robot meta-state graph and report the verdicts")
    p.add_argument("spec", help="the spec (YAML)")
    p.add_argument("--robots", "-k", type=_robots, help="number of robots (default: the spec's)")
    p.add_argument("--semantics", choices=("csp", "async"), default="csp", help="csp (default) or async")
    p.add_argument(
        "--symmetry",
        choices=("on", "off"),
        default="on",
        help="csp: counter abstraction; async: rotation of the ring (default on)",
    )
    p.add_argument("--cutoff", action="store_true", help="csp: also settle the verdicts for every k where possible")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--progress",
        type=_seconds,
        metavar="S",
        help=f"a progress line on stderr every S seconds while the search runs (default: every {PROGRESS_S:g} s "
        "on a terminal, else none; 0: none)",
    )
    net = p.add_argument_group("async semantics")
    net.add_argument("--loss", action="store_true", help="any message may be lost")
    net.add_argument("--dup", action="store_true", help="any message may be delivered twice")
    net.add_argument("--reorder", action="store_true", help="messages of a link may overtake each other")
    net.add_argument(
        "--pool",
        action="store_true",
        help="loss, dup and reorder as unbounded message pools: a smaller graph, safety verdicts only",
    )
    net.add_argument(
        "--no-covering",
        action="store_true",
        help="with --pool: store every state (no closures, no covering: see swarmrt.verify.covering)",
    )
    net.add_argument(
        "--no-fold",
        action="store_true",
        help="with --pool: keep each robot's place on its invisible local cycles (see verify.asyncsem.LocalCycles)",
    )
    net.add_argument("--crash", type=_count, metavar="N", help="up to N crashes, each followed by a restart")
    net.add_argument(
        "--detector",
        choices=DETECTORS,
        help="with --pool: every robot sees a crash or restart at once (perfect, the default), "
        "or each notices it when it likes (late: more runs, more states)",
    )
    net.add_argument(
        "--partition",
        type=_count,
        nargs="?",
        const=1,
        metavar="N",
        help="up to N network partitions (default 1), each healing",
    )
    net.add_argument("--channel-bound", type=_positive, metavar="B", help="messages per link (default 2)")
    net.add_argument("--rounds", type=_count, metavar="R", help="consensus rounds a run may start (default 2; 0 = any)")
    net.add_argument("--max-lag", type=_positive, metavar="L", help="rounds live robots may be apart (default 2)")
    net.add_argument(
        "--max-states", type=_positive, metavar="N", help="stop expanding after N states (a bounded search)"
    )
    net.add_argument(
        "--jobs",
        "-j",
        type=argtypes.positive(MAX_JOBS),
        metavar="N",
        help="with --pool and --crash: one search per way of sharing out the crashes among the robots, "
        "N at a time in separate processes (see swarmrt.verify.shares; --max-states then bounds each)",
    )
    net.add_argument(
        "--variant",
        default="correct",
        choices=_variants(),
        help="run a deliberately broken consensus protocol, to see it caught",
    )
    p.set_defaults(handler=cmd_check)

    p = sub.add_parser("repair", help="find the racing event and insert consensus (Alg. 1 and 2)")
    p.add_argument("spec")
    p.add_argument("-o", "--output", required=True, metavar="OUT.yaml")
    p.add_argument("--robots", "-k", type=_robots, default=6, help="check k = 2..K under csp (default 6)")
    p.add_argument(
        "--max-states",
        type=_positive,
        default=DEFAULT_MAX_STATES,
        metavar="N",
        help=f"the state budget of the bounded async search at k=3 (default {DEFAULT_MAX_STATES:,}: about 20 s)",
    )
    p.add_argument("--quick", action="store_true", help="skip the async checks (the real consensus code under faults)")
    p.add_argument(
        "--progress", type=_seconds, metavar="S", help="a progress line on stderr every S seconds of an async search"
    )
    p.set_defaults(handler=cmd_repair)

    p = sub.add_parser("csp", help="print the robot process as CSP; export CSPm and Promela")
    p.add_argument("spec")
    p.add_argument("--robots", "-k", type=_robots)
    p.add_argument("--cspm", metavar="FILE", help="write a CSPm script for FDR4")
    p.add_argument("--promela", metavar="FILE", help="write a Promela model for SPIN")
    p.set_defaults(handler=cmd_csp)

    p = sub.add_parser("paper", help="run the paper's experiment end to end (the README's main job)")
    p.add_argument("--duration", type=argtypes.seconds(strict=True), default=20.0, help="seconds per run (default 20)")
    p.add_argument(
        "--seed",
        type=argtypes.seed,
        default=15,
        help="seed of every run (default 15: the race shows 0.87 s into the run)",
    )
    p.add_argument(
        "--campaign",
        type=_count,
        default=100,
        help="seeds per design x substrate in the simulator (100: enough to tell 40 %% from 15 %%)",
    )
    p.add_argument("--robots", "-k", type=_robots, default=3, help="robots per swarm (default 3, as in the paper)")
    p.add_argument("--skip-verify", action="store_true", help="only run the swarms")
    p.add_argument(
        "--world-trials",
        type=_count,
        default=4,
        help="seeds per design x substrate of the mission in the simulator's world (default 4; 0: skip)",
    )
    p.add_argument(
        "--world-duration",
        type=_seconds,
        default=90.0,
        help="seconds per mission in the world (default 90: an episode takes 30-50 s on 2 busy cores; 0: skip)",
    )
    p.set_defaults(handler=cmd_paper)

    p = sub.add_parser("up", help="run a swarm: a supervisor and K robot processes over Zenoh on loopback")
    p.add_argument("--spec", required=True, help="the robot FSM (YAML)")
    p.add_argument("--robots", "-k", type=_robots, help="number of robots (default: the spec's)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _add_up_flags(p)
    p.set_defaults(handler=cmd_up)

    sub.add_parser("supervise", help="the live supervisor process (started by `swarmrt up`; see its --help)")
    sub.add_parser("router", help="a Zenoh router, for swarms across machines (see its --help)")
    sub.add_parser("certs", help="a CA and a TLS certificate per host, for tls/ endpoints (see its --help)")
    sub.add_parser("dash", help="the live terminal dashboard of a running swarm (see its --help)")
    sub.add_parser("inject", help="inject a fault into a running swarm (see its --help)")
    sub.add_parser("scenario", help="run a swarm under a fault scenario file (see its --help)")
    sub.add_parser("fuzz", help="nemesis fuzzing in the deterministic simulator (see its --help)")
    sub.add_parser("campaign", help="seeded trials per design x substrate: Table I and the incidence (see its --help)")

    p = sub.add_parser(
        "recover", help="finish the MCAP recordings of processes that died, so that every MCAP tool opens them"
    )
    p.add_argument("paths", nargs="+", metavar="RUN_DIR|FILE.mcap", help="a run directory (its *.mcap) or files")
    p.set_defaults(handler=cmd_recover)

    p = sub.add_parser("snapshot", help="write a PNG of a freshly seeded arena, seen from above")
    p.add_argument("output", nargs="?", default="arena.png", metavar="FILE.png")
    p.add_argument("--robots", "-k", type=_robots, default=3)
    p.add_argument("--seed", type=argtypes.seed, default=1)
    p.add_argument("--substrate", choices=("simulation", "physical"), default="simulation")
    p.set_defaults(handler=cmd_snapshot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PROCESSES:  # programs with their own parser: see `swarmrt NAME --help`
        import importlib

        module, function = PROCESSES[argv[0]]
        program: Callable[[list[str]], int] = getattr(importlib.import_module(module), function)
        try:
            return program(argv[1:])
        except SystemExit as exc:  # a usage error (2) or --help (0): main(argv) returns the code, as documented
            return argtypes.exit_code(exc)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return argtypes.exit_code(exc)
    handler: Handler = args.handler
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SpecWarning)
        try:
            code = handler(args)
        except SwarmError as exc:
            _flush(caught)
            print(f"swarmrt: error: {argtypes.one_line(exc)}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 1
    _flush(caught)
    return code


def _flush(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        print(f"swarmrt: warning: {w.message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
