"""Fixtures shared by test modules: the Dask clusters the parallel runs use (each costs seconds to start),
the process's signal handlers, the same after every test as before it, and the check that every run an
end-to-end test leaves in its ``tmp_path`` conforms to the model (``swarmrt conform``)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from harness.runs import assert_runs_conform

from swarmrt.runtime.cluster import DaskRunner, open_runner

BIN = Path(sys.executable).parent
START_S = 60.0  # a scheduler and its workers up, on a loaded machine
STOP_S = 15.0


_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@pytest.fixture(autouse=True)
def same_signal_handlers() -> Iterator[None]:
    """A test that runs a process's main in this process (``robots.process.main``) installs its handlers
    for SIGINT, SIGTERM and SIGHUP; they are put back after it.  Left, they reached the workers that later
    tests fork: a worker stopped with SIGTERM raised in its task instead of ending, and the pool's join
    waited for it until the test's timeout."""
    saved = {s: signal.getsignal(s) for s in _SIGNALS}
    yield
    for s, handler in saved.items():
        if signal.getsignal(s) is not handler:
            signal.signal(s, handler)


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[pytest.TestReport]:
    """Keep each phase's report on the test item, so that a fixture's teardown knows whether the test passed."""
    report: pytest.TestReport = yield
    setattr(item, f"report_{report.when}", report)
    return report


@pytest.fixture(autouse=True)
def runs_conform(request: pytest.FixtureRequest) -> Iterator[None]:
    """After an end-to-end test that passed, every run directory in its ``tmp_path`` conforms to the model.

    Each robot's recorded trace is replayed against the executor, the consensus core and the crash
    model, and the traces must fit together (:mod:`swarmrt.runtime.conform`); a test that edits its
    recordings on purpose is marked ``recordings_edited``.
    """
    wanted = request.node.get_closest_marker("e2e") and not request.node.get_closest_marker("recordings_edited")
    tmp: Path | None = request.getfixturevalue("tmp_path") if wanted and "tmp_path" in request.fixturenames else None
    yield
    call = getattr(request.node, "report_call", None)
    if tmp is not None and call is not None and call.passed:
        assert_runs_conform(tmp)


@pytest.fixture(scope="session")
def local_runner() -> Iterator[DaskRunner]:
    """A local cluster of 2 worker processes (``--jobs 2``), shared by every test that runs units on one."""
    with open_runner(jobs=2) as runner:
        assert isinstance(runner, DaskRunner)
        yield runner


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    """Each process stopped by its pid (SIGTERM, then SIGKILL to the session it leads), workers first."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)  # the session it leads: its worker process too
            p.wait(timeout=STOP_S)


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The address of a running ``dask scheduler`` with two ``dask worker`` processes (one thread each), on loopback.

    Started as a user would (README), with ``allowed-failures`` 1 as the local cluster's;
    stopped by their pids when the session ends.
    """
    tmp = tmp_path_factory.mktemp("dask")
    env = {
        **os.environ,
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1",
        "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
    }
    where = tmp / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str) -> None:
        log = (tmp / f"{len(procs)}.log").open("wb")
        procs.insert(
            0, subprocess.Popen([str(BIN / "dask"), *args], env=env, stdout=log, stderr=log, start_new_session=True)
        )

    try:
        start(
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--dashboard-address",
            "127.0.0.1:0",
            "--scheduler-file",
            str(where),
        )
        deadline = time.monotonic() + START_S
        while not where.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(where.read_text())["address"]
        for name in ("w1", "w2"):
            start("worker", address, "--name", name, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard")
        with open_runner(cluster=address) as runner:
            assert isinstance(runner, DaskRunner)
            runner.client.wait_for_workers(2, timeout=START_S)
        yield address
    finally:
        _stop(procs)
