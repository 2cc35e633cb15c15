"""Fuzz seeds in one process, on a local Dask cluster of 2 workers, and on a running 2-worker cluster: seeds/s.

Run by hand: ``python tools/bench_cluster.py [--seeds N]`` (default 100).

The units are those of ``swarmrt fuzz`` (:func:`swarmrt.sim.fuzz_runner._one`, 8
seeds a unit), corrected design, physical substrate, the default fault schedule.
Every figure is measured in this run, each against the first, in this process:

``here``      the seeds one after another in this process (``--jobs 1``): the baseline.
``local 2``   a LocalCluster of 2 worker processes (``--jobs 2``), timed twice: the
              run alone, and with the cluster's start and close (what one
              ``swarmrt fuzz --jobs 2`` pays).
``external``  a ``dask scheduler`` and two ``dask worker`` processes (1 thread each)
              started here on 127.0.0.1 before the clock starts (a cluster that is
              already up, as ``--cluster`` uses one), stopped by their pids after.

Each way's outcomes (seed, verdict, detail, rounds) are compared with the baseline's:
a difference is printed as such.  The machine's load average is printed beside: the
ratios mean little on a machine whose cores are busy with other work.  Exit status 0.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # runnable as a script; the imports below need it (E402)

from swarmrt.core.spec import load_spec  # noqa: E402
from swarmrt.core.units import InProcess, Runner, in_order  # noqa: E402
from swarmrt.runtime.cluster import open_runner  # noqa: E402
from swarmrt.runtime.substrate import load_profile  # noqa: E402
from swarmrt.sim.fuzz import FuzzConfig  # noqa: E402
from swarmrt.sim.fuzz_runner import CHUNK, _one  # noqa: E402

CORRECTED = ROOT / "robots" / "specs" / "paper_corrected.yaml"
BIN = Path(sys.executable).parent
START_S = 60.0
STOP_S = 15.0


def _fuzz(runner: Runner, seeds: range) -> list[tuple[Any, ...]]:
    spec = load_spec(CORRECTED)
    one = functools.partial(_one, spec, load_profile("physical", spec), FuzzConfig(), "correct", None)
    return [out[:5] for out in in_order(runner.run(one, seeds, name=lambda i: f"seed {seeds[i]}", chunk=CHUNK))]


def _timed(fn: Callable[[], list[tuple[Any, ...]]]) -> tuple[float, list[tuple[Any, ...]]]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


@contextlib.contextmanager
def _external(workers: int) -> Iterator[str]:
    """A running scheduler with ``workers`` single-threaded workers on loopback; its address."""
    procs: list[subprocess.Popen[bytes]] = []
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(tmp) / "scheduler.json"

        def start(*args: str) -> None:
            cmd = [str(BIN / "dask"), *args]
            quiet = subprocess.DEVNULL
            procs.insert(0, subprocess.Popen(cmd, env=env, stdout=quiet, stderr=quiet, start_new_session=True))

        try:
            http = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
            start("scheduler", "--host", "127.0.0.1", "--port", "0", *http, "--scheduler-file", str(where))
            deadline = time.monotonic() + START_S
            while not where.exists() and time.monotonic() < deadline:
                time.sleep(0.1)
            address = str(json.loads(where.read_text())["address"])
            for n in range(workers):
                start("worker", address, "--name", f"w{n}", "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard")
            with open_runner(cluster=address) as runner:
                runner.client.wait_for_workers(workers, timeout=START_S)  # type: ignore[attr-defined]
            yield address
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            for p in procs:
                try:
                    p.wait(timeout=STOP_S)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(timeout=STOP_S)


def main(argv: list[str]) -> int:
    """Run the three ways and print their seeds/s and ratios to the first."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    args = ap.parse_args(argv)
    logging.getLogger("swarmrt").setLevel(logging.ERROR)
    seeds = range(1, max(1, args.seeds) + 1)
    load = os.getloadavg()[0]
    print(f"fuzz {len(seeds)} seeds, {os.cpu_count()} cores, load average {load:.1f} at the start")

    base_s, base = _timed(lambda: _fuzz(InProcess(), seeds))
    rows: list[tuple[str, float, list[tuple[Any, ...]]]] = [("here (--jobs 1)", base_s, base)]
    t0 = time.perf_counter()
    with open_runner(jobs=2) as runner:
        _fuzz(runner, range(1, 3))  # the workers import swarmrt once: a cost of the start
        run_s, out = _timed(lambda: _fuzz(runner, seeds))
    rows.append(("local 2 workers, run", run_s, out))
    rows.append(("local 2 workers, with start+close", time.perf_counter() - t0, out))
    with _external(2) as address, open_runner(cluster=address) as runner:
        _fuzz(runner, range(1, 3))
        rows.append(("external 2 workers, run", *_timed(lambda: _fuzz(runner, seeds))))

    for name, seconds, outcomes in rows:
        same = "same outcomes" if outcomes == base else "OUTCOMES DIFFER from the baseline"
        print(
            f"  {name:<36} {seconds:7.2f} s  {len(seeds) / seconds:6.1f} seeds/s  "
            f"x{base_s / seconds:4.2f} the baseline's speed  ({same})"
        )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
