"""Units of work on Dask (swarmrt.runtime.cluster): the results of one process, workers that die, bad addresses."""

from __future__ import annotations

import functools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from swarmrt.core.spec import load_spec
from swarmrt.core.units import InProcess, UnitLost, in_order
from swarmrt.runtime.cluster import DaskRunner, open_runner
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.fuzz import FuzzConfig
from swarmrt.sim.fuzz_runner import _one

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = ROOT / "robots" / "specs" / "paper_corrected.yaml"
SEEDS = range(1, 21)


def _seeds(runner: InProcess | DaskRunner) -> list[tuple[int, bool, str, str, int]]:
    """The fuzzing of SEEDS on ``runner``, in seed order (the wall-clock speed-up left out)."""
    spec = load_spec(CORRECTED)
    one = functools.partial(_one, spec, load_profile("physical", spec), FuzzConfig(), "amnesia", None)
    return [out[:5] for out in in_order(runner.run(one, SEEDS, name=str, chunk=3))]


def test_the_seeds_give_the_same_outcomes_here_on_a_local_cluster_and_on_a_running_scheduler(
    local_runner: DaskRunner, dask_cluster: str
) -> None:
    here = _seeds(InProcess())
    assert [s for s, *_ in here] == list(SEEDS)
    assert sum(r for *_, r in here) > len(SEEDS)  # the swarm made progress: the outcomes are not all empty
    assert _seeds(local_runner) == here
    with open_runner(cluster=dask_cluster) as runner:
        assert isinstance(runner, DaskRunner)
        assert runner.workers == 2
        assert runner.where == f"on the cluster at {dask_cluster}"
        assert _seeds(runner) == here
    assert local_runner.workers == 2


def _worker_running(runner: DaskRunner, deadline: float) -> tuple[str, int]:
    """The address and pid of a worker processing a unit, once one is."""
    while time.monotonic() < deadline:
        busy = [w for w, keys in runner.client.processing().items() if keys]
        if busy:
            pids = runner.client.run(os.getpid, workers=busy[:1])
            return busy[0], int(pids[busy[0]])
        time.sleep(0.05)
    raise AssertionError("no worker took the unit")


def _naps(runner: DaskRunner, seconds: float) -> tuple[threading.Thread, dict[str, object]]:
    """One unit (``time.sleep(seconds)``) run on ``runner`` by a thread of its own; what it got lands in the dict."""
    box: dict[str, object] = {}

    def go() -> None:
        try:
            box["results"] = list(runner.run(time.sleep, [seconds], name=lambda i: f"the nap {i}"))
        except UnitLost as exc:
            box["lost"] = str(exc)

    reader = threading.Thread(target=go, daemon=True)
    reader.start()
    return reader, box


def _kill(pid: int, deadline: float) -> None:
    os.kill(pid, signal.SIGKILL)
    while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)


def test_a_unit_whose_worker_dies_runs_again_and_a_second_death_names_it(
    local_runner: DaskRunner, capfd: pytest.CaptureFixture[str]
) -> None:
    deadline = time.monotonic() + 120
    local_runner.client.wait_for_workers(2, timeout=60)
    reader, box = _naps(local_runner, 3.0)
    address, pid = _worker_running(local_runner, deadline)
    _kill(pid, deadline)  # the first death: the unit runs again, on another worker, and comes back
    reader.join(timeout=60)
    assert box == {"results": [(0, None)]}
    assert f"worker {address} left (died or was stopped); its units run again elsewhere" in capfd.readouterr().err

    local_runner.client.wait_for_workers(2, timeout=60)  # the nanny started another in place of the dead one
    reader, box = _naps(local_runner, 5.0)
    for _ in range(2):  # the worker running it, then the one running it again
        _kill(_worker_running(local_runner, deadline)[1], deadline)
    reader.join(timeout=60)
    assert box == {"lost": "the nap 0: lost: each of the 2 worker(s) that ran it died (killed, or out of memory)"}
    local_runner.client.wait_for_workers(2, timeout=60)


def test_a_run_left_early_on_a_running_scheduler_stops_the_unit_its_worker_runs(dask_cluster: str) -> None:
    """The worker running a unit of a run given up (Ctrl-C, a failure found) is restarted: the unit runs no more."""
    with open_runner(cluster=dask_cluster) as runner:
        assert isinstance(runner, DaskRunner)
        before = runner.client.run(os.getpid)
        t0 = time.monotonic()
        results = runner.run(time.sleep, [0.0, 60.0], name=str)
        assert next(results) == (0, None)
        deadline = time.monotonic() + 60
        while not any(runner.client.processing().values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        results.close()
        runner.client.wait_for_workers(2, timeout=60)
        after = runner.client.run(os.getpid)
        assert time.monotonic() - t0 < 50
        assert len(set(before.values()) - set(after.values())) == 1, (before, after)  # one restarted, one untouched
        assert not any(runner.client.processing().values())


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening_not_dask() -> socket.socket:
    """A port on loopback where something listens and says nothing a Dask scheduler would."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


COMMANDS = {
    "check": ["check", str(CORRECTED), "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--crash", "1"],
    "fuzz": ["fuzz", "--seeds", "2", "--quiet"],
    "campaign": ["campaign", "--trials", "1", "--duration", "1", "--quiet", "--designs", "flawed"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_cluster_addresses_are_one_line_and_exit_2(command: str, tmp_path: Path) -> None:
    silent = _listening_not_dask()
    port = silent.getsockname()[1]
    cases = {
        "nope": "expected a scheduler address tcp://HOST:PORT",
        "127.0.0.1:8786": "expected a scheduler address tcp://HOST:PORT",
        "tcp://127.0.0.1:0": "port 1 to 65535",
        "tcp://127.0.0.1:99999": "port 1 to 65535",
        "tcp://a b:1": "expected a scheduler address",
        f"tcp://127.0.0.1:{_closed_port()}": "cannot connect (Connection refused)",
    }
    if command == "fuzz":  # one program sees the silent listener time out (it costs the 10 s connect timeout)
        cases[f"tcp://127.0.0.1:{port}"] = "what answers there is no Dask scheduler, or not within 10 s"
    try:
        for value, needle in cases.items():
            extra = ["--out", str(tmp_path / "out")] if command == "campaign" else []
            p = subprocess.run(
                [sys.executable, "-m", "swarmrt", *COMMANDS[command], *extra, "--cluster", value],
                capture_output=True,
                text=True,
                timeout=120,
                cwd=ROOT,
            )
            assert p.returncode == 2, (value, p.stderr)
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1, (value, p.stderr)
            assert needle in lines[0], (value, lines[0])
            assert "--cluster" in lines[0], (value, lines[0])
    finally:
        silent.close()


def test_jobs_and_cluster_together_are_refused(tmp_path: Path) -> None:
    for command, args in COMMANDS.items():
        extra = ["--out", str(tmp_path / "out")] if command == "campaign" else []
        p = subprocess.run(
            [sys.executable, "-m", "swarmrt", *args, *extra, "--jobs", "2", "--cluster", "tcp://127.0.0.1:1"],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
        assert p.returncode == 2, (command, p.stderr)
        assert "--jobs 2 means nothing with --cluster" in p.stderr, (command, p.stderr)
