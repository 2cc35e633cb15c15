"""A pooled search with crashes, one search per way of sharing the crashes out, in parallel.

With message pools the ``crash`` crashes are shared out among the robots at the
root of the graph, every way (:meth:`AsyncSystem.shares`): at k=3 with one crash,
robot 0, 1 or 2 may crash.  Below the root each way is a graph of its own: its
states carry its robots' fault budgets, so no state but the root is in two of
them, and every run is a run of exactly one.  So the verdicts of the whole graph
are those of the searches of its shares together, and a counterexample of one
share is a run of the whole; :func:`check_shares` runs those searches as units of
work (in this process, or on Dask workers: :mod:`swarmrt.core.units`), and adds them
up into one result.

The counts are the sum of the shares' (the root once), and the same as one
search's: that search, depth first, searches each share's graph in turn, and no
state of one share covers one of another (before its crash, a state holds its own
robots' crashes left; after, its own robots' crashes done).  With ``max_states``,
each share's search stops at that many.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from typing import Any

from swarmrt.core.errors import SwarmError
from swarmrt.core.spec import Spec
from swarmrt.core.units import InProcess, Runner
from swarmrt.verify.asynccheck import check_async
from swarmrt.verify.asyncsem import AsyncOptions, AsyncSystem, describe_share
from swarmrt.verify.checker import CheckResult, Witness
from swarmrt.verify.progress import Reporter, peak_memory

__all__ = ["SearchFailed", "check_shares"]


def check_shares(
    spec: Spec,
    *,
    robots: int | None = None,
    options: AsyncOptions | None = None,
    runner: Runner | None = None,
    every: float = 0.0,
) -> CheckResult:
    """One search per sharing-out of the crashes, run by ``runner``, as one result.

    ``runner`` (default: one after another in this process) runs the searches as
    units of work, ``runner.workers`` at a time (:mod:`swarmrt.core.units`; the
    command line's ``--jobs`` and ``--cluster`` pick a Dask one).  ``every``: seconds
    between two progress lines of each search on stderr (the stderr of the process
    that runs it), each named by its share (0: none).
    """
    k = spec.robots if robots is None else robots
    opts = options or AsyncOptions()
    if not (opts.pool and opts.crash) or opts.share:
        raise ValueError("a search split by who may crash needs pools, crash > 0 and every sharing-out")
    runner = runner or InProcess()
    shares = AsyncSystem(spec, k, opts).shares()
    tasks = [(spec, k, replace(opts, share=s), every) for s in shares]
    start = time.perf_counter()
    found: dict[int, CheckResult] = {}
    for n, result in runner.run(
        _work, tasks, name=lambda n: f"the search where only {describe_share(shares[n])} may crash"
    ):
        found[n] = result
    results = [found[n] for n in range(len(tasks))]
    return _together(spec, k, opts, runner.workers, runner.where, shares, results, time.perf_counter() - start)


class SearchFailed(SwarmError):
    """A search that ended without a result (out of memory)."""


def _work(task: tuple[Spec, int, AsyncOptions, float]) -> CheckResult:
    """One unit: one share's search; out of memory, an error that names the share."""
    try:
        return _search(*task)
    except MemoryError:
        raise SearchFailed(
            f"the search where only {describe_share(task[2].share)} may crash ran out of memory"
        ) from None


def _search(spec: Spec, k: int, options: AsyncOptions, every: float) -> CheckResult:
    """The search of one share (in a worker process, or here)."""
    label = f"only {describe_share(options.share)} may crash"
    reporter = Reporter(sys.stderr, every, time.monotonic, label, peak_memory) if every > 0 else None
    return check_async(spec, robots=k, options=options, progress=reporter)


def _together(
    spec: Spec,
    k: int,
    opts: AsyncOptions,
    workers: int,
    where: str,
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
        "jobs": min(workers, len(shares)),
        "where": where,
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
