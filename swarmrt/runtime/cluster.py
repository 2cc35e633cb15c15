"""The Dask adapter of the units port: units of work on a local cluster or on a running scheduler's workers.

    with open_runner(jobs=2) as runner:                          # a local cluster: 2 worker processes
        for i, result in runner.run(fn, units, name=str): ...
    with open_runner(cluster="tcp://10.0.0.5:8786") as runner:  # `dask scheduler` and its `dask worker`s

The local cluster is this process's scheduler and ``jobs`` worker processes (one
thread each: a unit is pure Python, and each has its memory to itself), listening on
127.0.0.1 only, without a dashboard, its logs quiet.  A worker that dies (killed, out
of memory) takes its units with it: the scheduler runs them again on another worker,
once (``allowed-failures`` 1); a unit whose second worker dies too is :class:`UnitLost`,
named.  On a running scheduler that count is the scheduler's own setting (Dask's
default is 3; ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1 dask scheduler``
makes it the same).  Every worker that leaves while units run is reported on stderr.

Whatever ends a run (its results, an error, Ctrl-C), the units not done are cancelled,
and the local cluster is closed: its worker processes are stopped by their nanny, and
a worker whose parent is gone stops itself.  On a running scheduler the workers still
running one of its units are restarted by their nannies (a running unit cannot be
stopped otherwise); the others go on serving.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import os
import queue
import socket
import sys
from collections.abc import Callable, Generator, Iterator, Sequence
from typing import TypeVar

import dask
from distributed import Client, Future, KilledWorker, LocalCluster
from distributed.comm.core import connect

from swarmrt.core.errors import UsageError
from swarmrt.core.units import InProcess, Runner, UnitLost

__all__ = ["DaskRunner", "open_runner"]

A = TypeVar("A")
R = TypeVar("R")

CONNECT_S = 10.0  # how long a running scheduler may take to answer
WORKERS_S = 10.0  # how long it may take to have a worker
CLOSE_S = 10.0  # how long closing the client and the local cluster may take
POLL_S = 1.0  # how often a run looks for workers that left while it waits for results
LOCAL_FAILURES = 1  # a unit whose worker died runs once more; a second death loses it

_serial = itertools.count()  # tells this process's runs apart in the scheduler's task keys


def _batch(fn: Callable[[A], R], units: list[A], level: int) -> list[R]:
    """On a worker: ``fn`` of each unit, logging as the caller does (its level of ``swarmrt``)."""
    logging.getLogger("swarmrt").setLevel(level)
    return [fn(u) for u in units]


class DaskRunner:
    """The units on the workers of a Dask ``client``: a local ``cluster``'s (closed with it), or a running scheduler's.

    ``where`` says where they run, in the words of a report (``on 2 local worker processes``).
    """

    def __init__(self, client: Client, where: str, cluster: LocalCluster | None = None) -> None:
        self.client = client
        self.where = where
        self._cluster = cluster
        self._workers = set(self._worker_addresses())

    def _worker_addresses(self) -> list[str]:
        return list(self.client.scheduler_info(n_workers=-1)["workers"])

    @property
    def workers(self) -> int:
        """The threads of the cluster's workers: how many units run at once."""
        return sum(self.client.nthreads().values())

    def run(
        self, fn: Callable[[A], R], units: Sequence[A], name: Callable[[int], str], chunk: int = 1
    ) -> Generator[tuple[int, R], None, None]:
        """``(i, fn(units[i]))`` as the units complete (see :meth:`swarmrt.core.units.Runner.run`)."""
        run = f"swarmrt-{os.getpid()}-{next(_serial)}"
        level = logging.getLogger("swarmrt").getEffectiveLevel()
        batches: dict[Future[list[R]], range] = {}
        for start in range(0, len(units), max(1, chunk)):
            part = range(start, min(start + max(1, chunk), len(units)))
            future = self.client.submit(_batch, fn, [units[i] for i in part], level, key=f"{run}-{start}", pure=False)
            batches[future] = part
        finished: queue.SimpleQueue[Future[list[R]]] = queue.SimpleQueue()
        for future in batches:
            future.add_done_callback(finished.put)  # called from the client's thread when it is done
        pending = set(batches)
        try:
            while pending:
                try:
                    future = finished.get(timeout=POLL_S)
                except queue.Empty:
                    self._report_departures()
                    continue
                pending.discard(future)
                part = batches[future]
                try:
                    out = future.result()
                except KilledWorker as exc:
                    raise UnitLost(_lost(part, name, exc)) from None
                self._report_departures()
                yield from zip(part, out, strict=True)
        finally:
            if pending:
                self._stop(pending)

    def _stop(self, pending: set[Future[list[R]]]) -> None:
        """Cancel the units not done; on a running scheduler, restart the workers still running one.

        A unit that runs cannot be stopped in its thread: cancelled, it would run on to its
        end (hours, for a search) on a scheduler's worker.  Its nanny starts the worker anew.
        A local cluster's workers are stopped with the cluster instead.
        """
        keys = {f.key for f in pending}
        busy = [] if self._cluster is not None else [w for w, ks in self.client.processing().items() if keys & set(ks)]
        self.client.cancel(list(pending), force=True)
        if busy:
            print(f"swarmrt: restarting {len(busy)} worker(s) to stop the units they run", file=sys.stderr)
            self.client.restart_workers(busy, timeout=CLOSE_S, raise_for_error=False)

    def _report_departures(self) -> None:
        now = set(self._worker_addresses())
        for gone in sorted(self._workers - now):
            print(f"swarmrt: worker {gone} left (died or was stopped); its units run again elsewhere", file=sys.stderr)
        self._workers = now

    def close(self) -> None:
        """Close the client, and the local cluster with its worker processes."""
        try:
            self.client.close(timeout=CLOSE_S)
        finally:
            if self._cluster is not None:
                self._cluster.close(timeout=CLOSE_S)


def _lost(part: range, name: Callable[[int], str], exc: KilledWorker) -> str:
    which = name(part[0]) if len(part) == 1 else f"{name(part[0])} to {name(part[-1])}"
    tries = getattr(exc, "allowed_failures", 0) + 1
    return f"{which}: lost: each of the {tries} worker(s) that ran it died (killed, or out of memory)"


def _local(jobs: int) -> DaskRunner:
    # read when the scheduler (here) and the workers (passed on by their nannies) start
    settings = {
        "distributed.scheduler.allowed-failures": LOCAL_FAILURES,
        # a statistical profiler samples each worker's stack every 10 ms, for a dashboard that is off
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(settings):
        cluster = LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            # no dashboard, and its HTTP server (health checks) on a free port, not 8787 which another may hold
            scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.CRITICAL,
        )
    try:
        client = Client(cluster, set_as_default=False)
    except BaseException:
        cluster.close(timeout=CLOSE_S)
        raise
    return DaskRunner(client, f"on {jobs} local worker processes", cluster)


async def _handshake(address: str) -> None:
    comm = await connect(address, timeout=CONNECT_S)
    await comm.close()


def _connect(address: str) -> DaskRunner:
    logging.getLogger("distributed").setLevel(logging.CRITICAL)  # its reconnection warnings are not ours to print
    host, _, port = address.removeprefix("tcp://").rpartition(":")
    try:  # a plain connection first: Dask's own retries a refused one until its timeout
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_S).close()
    except OSError as exc:
        why = exc.strerror or type(exc).__name__.replace("Error", "").lower() or "no answer"
        raise UsageError(f"--cluster {address}: cannot connect ({why})") from None
    try:  # then a handshake: a Client that fails half-made is left retrying its closing for 20 s
        asyncio.run(asyncio.wait_for(_handshake(address), CONNECT_S))  # (connect's timeout ends at the connection)
        client = Client(address, timeout=CONNECT_S, set_as_default=False)
    except Exception as exc:  # what answered is no Dask scheduler (or it stopped answering)
        raise UsageError(
            f"--cluster {address}: what answers there is no Dask scheduler, or not within {CONNECT_S:g} s "
            f"({type(exc).__name__})"
        ) from None
    try:
        client.wait_for_workers(1, timeout=WORKERS_S)
    except (OSError, TimeoutError):
        client.close(timeout=CLOSE_S)
        raise UsageError(f"--cluster {address}: the scheduler has no worker after {WORKERS_S:g} s") from None
    return DaskRunner(client, f"on the cluster at {address}")


@contextlib.contextmanager
def open_runner(jobs: int = 1, cluster: str | None = None) -> Iterator[Runner]:
    """The runner of ``--jobs`` / ``--cluster``: in this process (1 job), a local cluster, or a running scheduler's."""
    if jobs < 1:
        raise UsageError(f"--jobs {jobs}: expected at least 1")
    if cluster is None and jobs == 1:
        yield InProcess()
        return
    runner = _connect(cluster) if cluster is not None else _local(jobs)
    try:
        yield runner
    finally:
        runner.close()
