"""A pooled search with crashes, one search per way of sharing the crashes out, in parallel.

With message pools the ``crash`` crashes are shared out among the robots at the
root of the graph, every way (:meth:`AsyncSystem.shares`): at k=3 with one crash,
robot 0, 1 or 2 may crash.  Below the root each way is a graph of its own: its
states carry its robots' fault budgets, so no state but the root is in two of
them, and every run is a run of exactly one.  So the verdicts of the whole graph
are those of the searches of its shares together, and a counterexample of one
share is a run of the whole; :func:`check_shares` runs those searches, ``jobs`` at
a time in separate processes, and adds them up into one result.

The counts are the sum of the shares' (the root once), and the same as one
search's: that search, depth first, searches each share's graph in turn, and no
state of one share covers one of another (before its crash, a state holds its own
robots' crashes left; after, its own robots' crashes done).  With ``max_states``,
each share's search stops at that many.
"""

from __future__ import annotations

import multiprocessing
import pickle
import queue
import signal
import sys
import time
from dataclasses import replace
from multiprocessing.process import BaseProcess
from typing import Any

from swarmrt.core.errors import SwarmError
from swarmrt.core.spec import Spec
from swarmrt.verify.asynccheck import check_async
from swarmrt.verify.asyncsem import AsyncOptions, AsyncSystem, describe_share
from swarmrt.verify.checker import CheckResult, Witness
from swarmrt.verify.progress import Reporter, peak_memory

__all__ = ["SearchFailed", "check_shares"]

WAIT_S = 0.5  # how often the caller looks at its workers while it waits
STOP_S = 10.0  # how long a worker told to stop may take before it is killed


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
    results = [_search(*task) for task in tasks] if jobs == 1 else _apart(tasks, jobs)
    return _together(spec, k, opts, jobs, shares, results, time.perf_counter() - start)


class SearchFailed(SwarmError):
    """A worker's search ended without a result (killed, or out of memory)."""


def _apart(tasks: list[tuple[Spec, int, AsyncOptions, float]], jobs: int) -> list[CheckResult]:
    """Each task's search in a process of its own, at most ``jobs`` at once; results in task order.

    Spawned, not forked: a fresh interpreter per worker, whatever threads the caller
    runs, and each search has its memory to itself.  Whatever ends this call (the
    results, an error, Ctrl-C), every worker still running is stopped by its pid.
    """
    spawn = multiprocessing.get_context("spawn")
    done = spawn.Queue()  # (task number, its result or the exception it raised)
    running: dict[int, BaseProcess] = {}
    results: dict[int, CheckResult] = {}
    todo = list(range(len(tasks)))
    try:
        while todo or running:
            while todo and len(running) < jobs:
                n = todo.pop(0)
                worker: BaseProcess = spawn.Process(target=_work, args=(n, tasks[n], done), daemon=True)
                worker.start()
                running[n] = worker
            try:
                n, payload = done.get(timeout=WAIT_S)
            except queue.Empty:
                for n, worker in running.items():
                    if worker.exitcode not in (None, 0):  # (one that ended well has its result on the way)
                        who = describe_share(tasks[n][2].share)
                        raise SearchFailed(
                            f"the search where only {who} may crash ended without a result "
                            f"(exit code {worker.exitcode}; -9 is a kill, as for want of memory)"
                        ) from None
                continue
            running.pop(n).join()
            out = pickle.loads(payload)
            if isinstance(out, BaseException):
                raise out
            results[n] = out
    finally:
        for worker in running.values():
            worker.terminate()
        for worker in running.values():
            worker.join(STOP_S)
            if worker.exitcode is None:
                worker.kill()
                worker.join()
    return [results[n] for n in range(len(tasks))]


def _work(n: int, task: tuple[Spec, int, AsyncOptions, float], done: Any) -> None:
    """A worker: one share's search, its result (or its error) back to the caller, pickled here.

    (Pickled here, not by the queue's feeder thread, which would drop what it cannot pickle
    and leave the caller waiting for it.)
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the caller's: it stops the workers
    who = describe_share(task[2].share)
    try:
        out: CheckResult | BaseException = _search(*task)
    except MemoryError:
        out = SearchFailed(f"the search where only {who} may crash ran out of memory")
    except Exception as exc:  # the caller raises it
        out = exc
    try:
        payload = pickle.dumps(out)
    except Exception as exc:
        failed = SearchFailed(f"the search where only {who} may crash could not send back {type(out).__name__}: {exc}")
        payload = pickle.dumps(failed)
    done.put((n, payload))


def _search(spec: Spec, k: int, options: AsyncOptions, every: float) -> CheckResult:
    """The search of one share (in a worker process, or here)."""
    label = f"only {describe_share(options.share)} may crash"
    reporter = Reporter(sys.stderr, every, time.monotonic, label, peak_memory) if every > 0 else None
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
