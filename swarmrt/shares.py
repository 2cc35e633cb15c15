"""A pooled search with crashes, one search per way of sharing the crashes out, in parallel.

With message pools the ``crash`` crashes are shared out among the robots at the
root of the graph, every way (:meth:`AsyncSystem.shares`): at k=3 with one crash,
robot 0, 1 or 2 may crash.  Below the root each way is a graph of its own: its
states carry its robots' fault budgets, so no state but the root is in two of
them, and every run is a run of exactly one.  So the verdicts of the whole graph
are those of the searches of its shares together, and a counterexample of one
share is a run of the whole; :func:`check_shares` runs those searches, ``jobs`` at
a time in separate processes, and adds them up into one result.

The counts are the sum of the shares' (the root once): the same as one search's
but for the few states before any crash where the one search's covering merges
two shares.  With ``max_states``, each share's search stops at that many.
"""

from __future__ import annotations

import multiprocessing
import signal
import sys
import time
from dataclasses import replace
from typing import Any

from swarmrt.asynccheck import check_async
from swarmrt.asyncsem import AsyncOptions, AsyncSystem, describe_share
from swarmrt.checker import CheckResult, Witness
from swarmrt.progress import Reporter
from swarmrt.spec import Spec

__all__ = ["check_shares"]


def check_shares(
    spec: Spec, *, robots: int | None = None, options: AsyncOptions | None = None, jobs: int = 1, every: float = 0.0
) -> CheckResult:
    """One search per sharing-out of the crashes, ``jobs`` at a time, as one result.

    ``jobs`` 1 runs them one after another in this process; more run each in a
    process of its own (at most ``jobs`` at once).  ``every``: seconds between two
    progress lines of each search on stderr, each named by its share (0: none).
    """
    k = spec.robots if robots is None else robots
    opts = options or AsyncOptions()
    if not (opts.pool and opts.crash) or opts.share:
        raise ValueError("a search split by who may crash needs pools, crash > 0 and every sharing-out")
    if jobs < 1:
        raise ValueError(f"jobs {jobs}: expected at least 1")
    shares = AsyncSystem(spec, k, opts).shares()
    tasks = [(spec, k, replace(opts, share=s), every) for s in shares]
    start = time.perf_counter()
    if jobs == 1:
        results = [_search(*task) for task in tasks]
    else:
        # spawn, not fork: a fresh interpreter per worker, whatever threads the caller runs; one share
        # per worker process, so each search starts with its memory to itself.  Leaving the block stops
        # the workers (Pool.terminate), so an interrupted caller leaves none behind.
        spawn = multiprocessing.get_context("spawn")
        with spawn.Pool(min(jobs, len(tasks)), initializer=_ignore_interrupts, maxtasksperchild=1) as pool:
            results = pool.starmap(_search, tasks, chunksize=1)
    return _together(spec, k, opts, jobs, shares, results, time.perf_counter() - start)


def _ignore_interrupts() -> None:
    """In a worker: Ctrl-C is the caller's to handle (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _search(spec: Spec, k: int, options: AsyncOptions, every: float) -> CheckResult:
    """The search of one share (in a worker process, or here)."""
    label = f"only {describe_share(options.share)} may crash"
    reporter = Reporter(sys.stderr, every, time.monotonic, label) if every > 0 else None
    return check_async(spec, robots=k, options=options, progress=reporter)


def _together(
    spec: Spec,
    k: int,
    opts: AsyncOptions,
    jobs: int,
    shares: list[tuple[int, ...]],
    results: list[CheckResult],
    seconds: float,
) -> CheckResult:
    def total(counts: list[int]) -> int:  # every share's search stores the root: count it once
        return 1 + sum(n - 1 for n in counts)

    violations: dict[str, Witness | None] = {}
    for r in results:
        for name, cx in r.violations.items():
            if violations.get(name) is None:
                violations[name] = cx  # the first share's counterexample, in the order of the shares
    first = results[0].extra
    pruned: dict[str, int] = {}
    for r in results:
        for why, n in r.extra.get("pruned", {}).items():
            pruned[why] = pruned.get(why, 0) + n
    extra: dict[str, Any] = {
        **first,
        "network": opts.describe(),
        "pruned": pruned,
        "truncated_states": total([r.extra["truncated_states"] for r in results]),
        "complete": all(r.extra["complete"] for r in results),
        "jobs": min(jobs, len(shares)),
        "shares": [
            {
                "crashes": list(share),
                "states": r.states,
                "transitions": r.transitions,
                "seconds": round(r.seconds, 3),
                "complete": r.extra["complete"],
                "clean": r.clean,
            }
            for share, r in zip(shares, results, strict=True)
        ],
    }
    if "covering" in first:
        cov = [r.extra["covering"] for r in results]
        extra["covering"] = {
            "closure_steps": sum(c["closure_steps"] for c in cov),
            "covered_states": sum(c["covered_states"] for c in cov),
            "stored_states": total([c["stored_states"] for c in cov]),
        }
    return CheckResult(
        spec=spec,
        robots=k,
        symmetry=opts.symmetry,
        states=total([r.states for r in results]),
        transitions=sum(r.transitions for r in results),
        deadlock=None,  # with pools neither deadlock nor livelock is judged
        violations=violations,
        livelock=None,
        seconds=seconds,
        semantics="async",
        extra=extra,
    )
