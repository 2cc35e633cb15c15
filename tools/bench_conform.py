"""The cost of ``swarmrt conform``: a real swarm's recordings replayed against the model, against reading them.

Run by hand: ``python tools/bench_conform.py [--robots K] [--duration S] [--repeats N] [--keep]``.

One ``swarmrt up`` of the corrected design (K robot processes over Zenoh on loopback, physical
substrate, seed 3) for S seconds; then, on its run directory, each ``--repeats`` times: the
baseline, reading every robot recording (:func:`swarmrt.runtime.recording.read_records`), and
conform's two steps, reading the run (:func:`swarmrt.runtime.conform.load_run`: the recordings, the
spec and its digest) and checking it (:func:`swarmrt.runtime.conform.check`).  Prints the medians,
each as a ratio of the baseline, and the whole conform as a fraction of the run's length.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from swarmrt.lab.designs import PAPER_CORRECTED
from swarmrt.runtime.conform import check, load_run
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.recording import read_records


def main(argv: list[str] | None = None) -> int:
    """Run the swarm, time conform on its recordings, print the figures."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=3)
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--keep", action="store_true", help="keep the run directory")
    ns = p.parse_args(argv)
    base = Path(tempfile.mkdtemp(prefix="bench-conform-"))
    try:
        run_dir = base / "run"
        opts = UpOptions(
            spec=str(PAPER_CORRECTED),
            robots=ns.robots,
            substrate="physical",
            duration=ns.duration,
            seed=3,
            run_dir=str(run_dir),
        )
        Swarm(opts).run()
        files = sorted(run_dir.glob("robot-*.mcap"))
        reading, loading, checking = [], [], []
        result = None
        for _ in range(ns.repeats):
            t0 = time.perf_counter()
            for f in files:
                read_records(f)
            t1 = time.perf_counter()
            run = load_run(run_dir)
            t2 = time.perf_counter()
            result = check(run.spec, run.k, run.variant, run.robots)
            t3 = time.perf_counter()
            reading.append(t1 - t0)
            loading.append(t2 - t1)
            checking.append(t3 - t2)
        assert result is not None
        read_s, load_s, check_s = (statistics.median(x) for x in (reading, loading, checking))
        size = sum(f.stat().st_size for f in files)
        print(
            f"conform on a {ns.duration:g} s run of {ns.robots} robots ({len(files)} recordings, "
            f"{size / 1024:.0f} KiB; "
            f"{result.events} events, {result.accepted} messages accepted; "
            f"{'conforms' if result.failure is None else 'FAILS'}), medians of {ns.repeats}:"
        )
        print(f"  baseline: reading the recordings   {read_s * 1e3:8.1f} ms   1.00x")
        print(f"  conform: reading the run           {load_s * 1e3:8.1f} ms   {load_s / read_s:.2f}x")
        print(f"  conform: replaying and fitting     {check_s * 1e3:8.1f} ms   {check_s / read_s:.2f}x")
        whole = load_s + check_s
        print(
            f"  conform in all                     {whole * 1e3:8.1f} ms   {whole / read_s:.2f}x, "
            f"{whole / ns.duration * 100:.2f} % of the run's length"
        )
        return 0 if result.failure is None else 1
    finally:
        if ns.keep:
            print(f"run directory kept: {base / 'run'}", file=sys.stderr)
        else:
            shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
