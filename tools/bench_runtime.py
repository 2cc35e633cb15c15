"""The runtime benchmark: real robot and supervisor processes over Zenoh on loopback, against a Zenoh baseline.

Run by hand: ``python tools/bench_runtime.py [--quick] [--only ITEM[,ITEM]] [--json] [--keep]``.

Every figure is measured in this run; latencies are also given as a ratio of
the raw Zenoh round trip measured first (:func:`tools.bench_zenoh.measure_rtt`).
Items (``--only`` takes their names; the baseline always runs):

``baseline``    raw Zenoh round trip between two processes (ping-pong through a queue), p50 / p99; and the
                sealed round trip (:func:`tools.bench_zenoh.measure_sealed_rtt`): a sealed SYNC opened on a
                robot's event loop and answered with a sealed ACK -- two message hops of the runtime's own
                code, no protocol step, durable write or transition.  A consensus round is four hops, so two
                sealed round trips are the floor under it; and the round's message pattern in bare Zenoh
                (:func:`tools.bench_zenoh.measure_round`: 3 processes, a broadcast answered by two, twice),
                after 100 ms of quiet as a round comes after the robots' own work, and back to back.
``consensus``   one consensus round (phase 1 + phase 2) with zero emulated link delay: the corrected
                design, 3 robots, physical profile with ``latency_s=0 jitter_s=0 tail_prob=0
                stall_rate_hz=0`` and ``speed=4`` (``--consensus-speed``: the environment and the timing
                rows run faster, for more rounds in 20 s; a round itself is message-driven); the
                supervisor's ``consensus->path_finding`` timing and, from the robots' MCAP logs, per round
                the HLC of ``detect`` (into consensus) to ``sync!`` (into path_finding), and of the first
                hop (detect to a peer's ``sync?``).  Also the cost of one fsync in the run directory: what a
                robot started with ``--fsync`` pays at each write of its transition log and its durable record,
                to survive a power loss (by default both are written to the kernel only, which survives a killed
                process).
``throughput``  protocol messages handled per second by one robot process: a corrected-design swarm of
                4 in which robot 3 is not started; this process joins the mesh as robot 3 and keeps a
                bounded number of restarted-robot RESYNC lookups in flight to robot 0, which opens,
                checks and answers each with a STATUS (counted here and in robot 0's stats file).
``supervisor``  the supervisor's verdict delay (decoded -> applied) at 8 robots x 100 transitions/s: only
                the supervisor process runs; this process publishes sealed TRANSITION envelopes walking
                valid cycles of the flawed design, with liveliness tokens, staggered so that at most one
                robot is in path_finding; with the default 5 ms reorder window and hold (each
                transition waits until every robot's stream is past it), with the window alone, and
                with a 1 ms window, each twice (``--supervisor-repeats``), with the supervisor's queue
                before decoding (its recorded arrival time minus the HLC wall) to tell a busy loop from
                the window.
``detect``      how long the supervisor takes to see a killed robot (SIGKILL, 5 times: restarted from its durable
                record and back in the swarm in between; the median) and a frozen one (SIGSTOP,
                bounded by the Zenoh link lease): the ``crash`` verdict's start HLC in supervisor.mcap
                against the wall time just before ``os.kill``; for the killed one also when ``wait`` returned
                (the kernel tears the process down, closing its sockets -- which is how its peers see it go
                -- near the end, just before it reports the exit).
``scale``       the largest stable swarm: the corrected design on the physical profile with K robots
                (8, 16, 32), resident memory and CPU of every process, machine load; ``--scale-sizes``,
                ``--scale-substrate`` and ``--scale-s`` choose other sizes, substrate and duration.

Everything is bounded in time and every process started is stopped by pid in a
``finally``.  Run directories go to a fresh temporary directory (removed at the
end unless ``--keep``) or under ``--run-dir``.  Exit status 0.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools._bench_runtime_common import ITEMS, loadavg, output_to, row, say  # noqa: E402 -- runnable as a script
from tools._bench_runtime_rounds import bench_baseline, bench_consensus, bench_throughput  # noqa: E402
from tools._bench_runtime_scale import bench_scale  # noqa: E402
from tools._bench_runtime_supervisor import bench_detect, bench_supervisor  # noqa: E402

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark's items (``argv``: the command line) and print the table; exit status 0."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print one JSON object at the end (the table goes to stderr)")
    p.add_argument("--quick", action="store_true", help="shorter runs, K = 8 only")
    p.add_argument(
        "--only", default="", help=f"comma-separated subset of {', '.join(ITEMS)} (the baseline always runs)"
    )
    p.add_argument("--run-dir", default="", help="where the run directories go (default: a temporary directory)")
    p.add_argument("--keep", action="store_true", help="keep the run directories")
    p.add_argument(
        "--consensus-speed",
        type=float,
        default=4.0,
        help="time-lapse (--sub speed=) of the consensus item, for more rounds in its 20 s "
        "(default 4; a round is message-driven and the link delay is 0)",
    )
    p.add_argument(
        "--supervisor-repeats",
        type=int,
        default=0,
        help="runs of each window in the supervisor item (default 2, quick 1)",
    )
    p.add_argument("--scale-sizes", default="", help="robots per swarm of the scale item (default 8,16,32)")
    p.add_argument("--scale-substrate", default="physical", choices=("physical", "simulation"))
    p.add_argument("--scale-s", type=float, default=0.0, help="seconds per scale run (default 20, quick 10)")
    args = p.parse_args(argv)
    only = [x.strip() for x in args.only.split(",") if x.strip()] or list(ITEMS)
    try:
        scale_sizes = tuple(int(x) for x in args.scale_sizes.split(",") if x.strip())
    except ValueError:
        p.error(f"--scale-sizes {args.scale_sizes!r}: expected robot counts separated by commas")
    if any(not 2 <= k <= 1000 for k in scale_sizes) or args.scale_s < 0:
        p.error("--scale-sizes: expected 2 to 1000 robots each; --scale-s: expected >= 0")
    unknown = [x for x in only if x not in ITEMS]
    if unknown:
        p.error(f"--only: unknown item(s) {', '.join(unknown)} (known: {', '.join(ITEMS)})")
    repeats = args.supervisor_repeats or (1 if args.quick else 2)
    if args.json:
        output_to(sys.stderr)
    base = Path(args.run_dir).resolve() if args.run_dir else Path(tempfile.mkdtemp(prefix="swarmrt-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"machine": {"cores": os.cpu_count(), "loadavg_start": loadavg()}}
    started = time.monotonic()
    say(f"swarmrt runtime benchmark ({'quick' if args.quick else 'full'}), {os.cpu_count()} cores, loopback")
    say(f"  {'item':<11} {'figure':<40} {'value':>16}  note")
    rtt_p50: float | None = None

    def run(name: str, fn: Callable[[], dict[str, Any]]) -> None:
        t = time.monotonic()
        try:
            results[name] = fn()
        except Exception as e:  # one item failing must not stop the others
            results[name] = {"error": f"{type(e).__name__}: {e}"}
            row(name, "ERROR", "", results[name]["error"][:200])
        results[name]["elapsed_s"] = round(time.monotonic() - t, 1)

    try:
        run("baseline", lambda: bench_baseline(args.quick))
        rtt_p50 = results["baseline"].get("p50_ms")
        if "consensus" in only:
            sealed_p50 = results["baseline"].get("sealed", {}).get("p50_ms")
            run("consensus", lambda: bench_consensus(base, args.quick, rtt_p50, args.consensus_speed, sealed_p50))
        if "throughput" in only:
            run("throughput", lambda: bench_throughput(base, args.quick))
        if "supervisor" in only:
            run("supervisor", lambda: bench_supervisor(base, args.quick, repeats))
        if "detect" in only:
            run("detect", lambda: bench_detect(base, args.quick))
        if "scale" in only:
            run(
                "scale",
                lambda: bench_scale(base, args.quick, scale_sizes or None, args.scale_substrate, args.scale_s or None),
            )
    finally:
        results["elapsed_s"] = round(time.monotonic() - started, 1)
        results["machine"]["loadavg_end"] = loadavg()
        if args.keep or args.run_dir:
            results["run_dir"] = str(base)
        else:
            shutil.rmtree(base, ignore_errors=True)
    say(f"done in {results['elapsed_s']} s" + (f"; run directories in {base}" if "run_dir" in results else ""))
    if args.json:
        print(json.dumps(results, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
