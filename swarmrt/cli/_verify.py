"""The verification subcommands: ``swarmrt check``, ``swarmrt repair`` and ``swarmrt csp``.

Each handler takes the parsed flags (:func:`swarmrt.cli.commands.build_parser`) and returns the
exit code: 0 when every verdict is clean, 1 when one fails.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.heartbeat import HEARTBEAT_S, heartbeat_every
from swarmrt.core.spec import Spec, load_spec
from swarmrt.verify.progress import MemoryGuard, Reporter, SearchTooLarge, available_memory, csp_bound, peak_memory

if TYPE_CHECKING:
    from swarmrt.verify.certify import Certificate

__all__ = ["ASYNC_FLAGS", "PROGRESS_S", "cmd_check", "cmd_csp", "cmd_repair"]

PROGRESS_S = HEARTBEAT_S  # seconds between two progress lines of a search, on a terminal or off one
BUDGET_SHARE = 0.8  # of the memory the machine can give, a csp search's default budget
# bytes a csp meta-state takes with its transitions, measured (flawed paper design, k=120 with
# symmetry: 302,621 states in 165 MB; k=10 without: 1,048,576 states in 950 MB): for the estimate only
BYTES_PER_STATE = {True: 600, False: 1000}


def _budget(args: argparse.Namespace) -> int | None:
    """The csp search's memory budget in bytes: --max-memory, else a share of what the machine can give."""
    if args.max_memory is not None:
        return int(args.max_memory * 2**30)
    free = available_memory()
    return int(free * BUDGET_SHARE) if free else None


def _big(n: int) -> str:
    """A count as digits, or as a power of ten once it has more than 15 digits (4**1000 is a float's overflow)."""
    return f"{n:,}" if n < 10**15 else f"10^{len(str(n)) - 1}"


def _size_note(spec: Spec, symmetry: bool, budget: int | None) -> str | None:
    """A line on the search's size, when its bound does not fit the budget (None when it does)."""
    bound = csp_bound(len(spec.states), spec.robots, symmetry=symmetry)
    need = bound * BYTES_PER_STATE[symmetry]
    if budget is None or need <= budget:
        return None
    how = "the counter abstraction's bound" if symmetry else "a state per robot, without symmetry"
    return (
        f"note: {spec.robots} robots of {len(spec.states)} states have up to {_big(bound)} meta-states ({how}), "
        f"about {_big(need // 2**30)} GB, more than the memory budget of {budget / 2**30:.1f} GB: the search "
        "stops if it passes the budget (--max-memory GB sets it)"
    )


def _load(args: argparse.Namespace) -> Spec:
    """The spec the flags name, with ``--robots`` robots when given."""
    spec = load_spec(args.spec)
    if getattr(args, "robots", None) is not None:
        spec = spec.with_robots(args.robots)
    return spec


def cmd_check(args: argparse.Namespace) -> int:
    """``swarmrt check``: explore the k-robot meta-state graph under csp or async semantics; print the verdicts."""
    from swarmrt.verify.checker import check
    from swarmrt.verify.cutoff import cutoff
    from swarmrt.verify.timeline import render_result

    spec = _load(args)
    every = heartbeat_every(args.progress)
    reporter = Reporter(sys.stderr, every, time.monotonic, memory=peak_memory) if every > 0 else None
    try:
        if args.semantics == "async":
            result = _check_async(spec, args, reporter)
        else:
            faults = [f"--{n.replace('_', '-')}" for n in ASYNC_FLAGS if getattr(args, n) not in (None, False, 0)]
            if faults:
                raise UsageError(f"{', '.join(faults)} {'needs' if len(faults) == 1 else 'need'} --semantics async")
            symmetry = args.symmetry == "on"
            budget = _budget(args)
            if (note := _size_note(spec, symmetry, budget)) is not None:
                print(note, file=sys.stderr, flush=True)
            hook = MemoryGuard(budget, peak_memory, reporter) if budget else reporter
            result = check(spec, symmetry=symmetry, progress=hook)
    except SearchTooLarge as exc:
        print(f"swarmrt check: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        where = f" after {reporter.line()}" if reporter is not None and reporter.transitions else ""
        print(f"interrupted: the search stopped{where}; no verdict", file=sys.stderr)
        return 130
    if args.cutoff and args.semantics == "csp":
        result.extra["cutoff"] = cutoff(spec).to_json()
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(render_result(result, wide=args.wide))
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
    "cluster",
)


def _check_async(spec: Spec, args: argparse.Namespace, progress: Reporter | None = None) -> Any:
    """The async search the flags ask for (the real consensus code under faults); refuses flags that mean nothing."""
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
    if args.jobs is not None or args.cluster is not None:
        flag = f"--jobs {args.jobs}" if args.cluster is None else f"--cluster {args.cluster}"
        if not (args.pool and args.crash):
            raise UsageError(f"{flag} needs --pool and --crash: it runs one search per way of sharing out the crashes")
        if args.jobs is not None and args.cluster is not None:
            raise UsageError(f"--jobs {args.jobs} means nothing with --cluster: the cluster's workers run the searches")
        from swarmrt.runtime.cluster import open_runner
        from swarmrt.verify.shares import check_shares

        with open_runner(args.jobs or 1, args.cluster) as runner:
            # each worker prints its own progress lines, as often as this search's reporter would
            return check_shares(spec, options=options, runner=runner, every=progress.every if progress else 0.0)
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
    every = heartbeat_every(args.progress)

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
    """``swarmrt csp``: print the robot process as CSP, and write its CSPm and Promela models when asked."""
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
