"""The simulator's speed: virtual seconds per real second, and fuzz seeds per second.

Run by hand: ``python tools/bench_sim.py [--only ITEM[,ITEM]] [--fuzz-seeds N] [--json]``.

Every figure is a ratio against real time measured in this run (``time.perf_counter``
around building the :class:`swarmrt.sim.engine.Sim` and playing it); the CPU time of this
process is given too, since a busy machine slows the wall clock figures down.
Items (``--only`` takes their names):

``abstract``  3 robots, the corrected design, the abstract environment, 120 s of virtual
              time, once on the ``physical`` and once on the ``simulation`` substrate, no
              faults.  Target: at least 100x real time each.
``world``     the same swarm with the pymunk world server and each robot's camera
              environment (``Sim(world=True)``), physical substrate, 60 s of virtual time
              (searching, consensus, planning and pushing: about two episodes), seeds 1
              and 2.  The world's modules (pymunk, OpenCV) are imported before the clock
              starts: a one-off cost of the process, not of simulating.  Target: at least
              10x real time.
``fuzz``      :func:`swarmrt.sim.fuzz.run_seed` on seeds 1..100 (the default fault schedule,
              30 s each), corrected design, physical substrate: seeds per second.  Target:
              the abstract target, 100x real time (3.3 seeds/s at 30 s a seed).

``scale``     swarms of ``--sizes`` robots (default 3, 10, 30, 100; the issue's scale is 100 to
              1,000), the corrected design, the abstract environment, ``--scale-s`` (default 30) s
              of virtual time on ``--scale-substrate`` (default physical), no faults, seed 1: real
              time and CPU time factors, and the CPU seconds per robot against the smallest size
              of the run (1.0 would be linear growth).  With ``--against REV`` each size also
              runs on the tree of commit ``REV``, right after this one: the speed-up is the ratio
              of their CPU seconds, and the event logs' digests say whether the runs are the
              same.  Each run is a child process (see ``tools/_bench_sim_scale.py``), killed
              after ``--scale-timeout`` s.  Targets: 100 robots at least 100x real time, 1,000 at
              least 10x.  Not in the default items (it takes minutes).

Everything else runs in this process; the scale item's children end before it returns and the
tree it exports is removed.  Exit status 0 (a MISS is a figure, not an error).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # runnable as a script; the imports below need it (E402)

from swarmrt.core.spec import load_spec  # noqa: E402
from swarmrt.runtime.substrate import load_profile  # noqa: E402
from swarmrt.sim.engine import Sim  # noqa: E402
from swarmrt.sim.fuzz import FuzzConfig, run_seed  # noqa: E402
from tools._bench_sim_scale import bench_scale  # noqa: E402

CORRECTED = ROOT / "robots" / "specs" / "paper_corrected.yaml"
ITEMS = ("abstract", "world", "fuzz", "scale")
DEFAULT_ITEMS = ("abstract", "world", "fuzz")
SCALE_TARGETS = {100: 100.0, 1000: 10.0}  # robots -> x real time
ROBOTS = 3
ABSTRACT_S = 120.0
ABSTRACT_TARGET = 100.0
WORLD_S = 60.0
WORLD_TARGET = 10.0
FUZZ_TARGET = 100.0  # x real time

_out: IO[str] = sys.stdout


def say(text: str = "") -> None:
    print(text, file=_out, flush=True)


def row(item: str, metric: str, value: str, note: str = "") -> None:
    say(f"  {item:<9} {metric:<44} {value:>14}  {note}")


def verdict(x: float, target: float) -> str:
    return f"{'PASS' if x >= target else 'MISS'} (target >= {target:g}x)"


def loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """``fn()``, its wall seconds and this process's CPU seconds."""
    w0, c0 = time.perf_counter(), time.process_time()
    r = fn()
    return r, time.perf_counter() - w0, time.process_time() - c0


def one_run(substrate: str, seconds: float, world: bool, seed: int = 1) -> dict[str, Any]:
    spec = load_spec(CORRECTED)
    profile = load_profile(substrate, spec)
    r, wall, cpu = timed(lambda: Sim(spec, profile, robots=ROBOTS, seed=seed, world=world).play(None, seconds))
    return {
        "substrate": substrate,
        "seed": seed,
        "world": world,
        "robots": ROBOTS,
        "virtual_s": seconds,
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "x_real_time": round(seconds / wall, 1),
        "x_cpu_time": round(seconds / cpu, 1) if cpu > 0 else None,
        "events": len(r.events),
        "events_per_wall_s": round(len(r.events) / wall),
        "rounds_completed": r.counts.rounds_completed,
        "safe": r.safe,
    }


def show_run(item: str, res: dict[str, Any], target: float) -> None:
    what = f"{res['substrate']}, {res['robots']} robots, {res['virtual_s']:g} s virtual, seed {res['seed']}"
    row(item, what, f"{res['x_real_time']:.1f}x real", verdict(res["x_real_time"], target))
    row(
        item,
        "  wall / CPU s, x CPU time",
        f"{res['wall_s']:.2f} / {res['cpu_s']:.2f}",
        f"{res['x_cpu_time']}x per CPU second",
    )
    row(
        item,
        "  events (/wall s), rounds, safe",
        f"{res['events']} ({res['events_per_wall_s']}/s)",
        f"{res['rounds_completed']} rounds, {'safe' if res['safe'] else 'UNSAFE'}",
    )


def bench_abstract() -> dict[str, Any]:
    out: dict[str, Any] = {"target_x": ABSTRACT_TARGET}
    for substrate in ("physical", "simulation"):
        res = one_run(substrate, ABSTRACT_S, world=False)
        res["pass"] = res["x_real_time"] >= ABSTRACT_TARGET
        out[substrate] = res
        show_run("abstract", res, ABSTRACT_TARGET)
    return out


def bench_world() -> dict[str, Any]:
    import robots.world_env  # noqa: F401  (the imports' one-off cost stays out of the figure)
    import world.server  # noqa: F401

    runs = [one_run("physical", WORLD_S, world=True, seed=seed) for seed in (1, 2)]
    for res in runs:
        show_run("world", res, WORLD_TARGET)
    worst = min(runs, key=lambda r: r["x_real_time"])
    return {**worst, "runs": runs, "target_x": WORLD_TARGET, "pass": worst["x_real_time"] >= WORLD_TARGET}


def bench_fuzz(n: int) -> dict[str, Any]:
    spec = load_spec(CORRECTED)
    profile = load_profile("physical", spec)
    cfg = FuzzConfig()

    def run_all() -> list[Any]:
        return [run_seed(spec, profile, seed, cfg) for seed in range(1, n + 1)]

    outcomes, wall, cpu = timed(run_all)
    failed = [o.seed for o in outcomes if not o.ok]
    virtual = n * cfg.duration
    x = virtual / wall
    res = {
        "seeds": n,
        "seconds_per_seed": cfg.duration,
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "seeds_per_s": round(n / wall, 2),
        "seeds_per_cpu_s": round(n / cpu, 2) if cpu > 0 else None,
        "x_real_time": round(x, 1),
        "faults": sum(len(o.scenario.steps) for o in outcomes),
        "rounds_completed": sum(o.result.counts.rounds_completed for o in outcomes),
        "failed_seeds": failed,
        "target_x": FUZZ_TARGET,
        "pass": x >= FUZZ_TARGET,
    }
    row(
        "fuzz",
        f"seeds 1..{n}, {cfg.duration:g} s each, physical",
        f"{res['seeds_per_s']:.1f} seeds/s",
        f"{x:.1f}x real, {verdict(x, FUZZ_TARGET)} = {FUZZ_TARGET / cfg.duration:.1f} seeds/s",
    )
    row(
        "fuzz",
        "  wall / CPU s, seeds per CPU second",
        f"{res['wall_s']:.2f} / {res['cpu_s']:.2f}",
        f"{res['seeds_per_cpu_s']} seeds per CPU second",
    )
    row(
        "fuzz",
        "  faults, rounds, failed seeds",
        f"{res['faults']} / {res['rounds_completed']}",
        f"failed: {failed or 'none'}",
    )
    return res


def main(argv: list[str] | None = None) -> int:
    global _out
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", default="", help=f"comma-separated subset of {', '.join(ITEMS)}")
    p.add_argument("--fuzz-seeds", type=int, default=100, help="seeds for the fuzz item (default 100)")
    p.add_argument("--sizes", default="3,10,30,100", help="robots per swarm of the scale item (default 3,10,30,100)")
    p.add_argument("--scale-s", type=float, default=30.0, help="virtual seconds per scale run (default 30)")
    p.add_argument("--scale-substrate", default="physical", choices=("physical", "simulation"))
    p.add_argument("--scale-timeout", type=float, default=1800.0, help="seconds a scale run may take (default 1800)")
    p.add_argument("--against", metavar="REV", help="the scale item runs each size on commit REV's tree too")
    p.add_argument("--json", action="store_true", help="print one JSON object at the end (the table goes to stderr)")
    args = p.parse_args(argv)
    only = [x.strip() for x in args.only.split(",") if x.strip()] or list(DEFAULT_ITEMS)
    unknown = [x for x in only if x not in ITEMS]
    if unknown:
        p.error(f"--only: unknown item(s) {', '.join(unknown)} (known: {', '.join(ITEMS)})")
    if args.fuzz_seeds < 1:
        p.error("--fuzz-seeds: expected at least 1")
    try:
        sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
    except ValueError:
        p.error(f"--sizes {args.sizes!r}: expected robot counts separated by commas")
    if not sizes or any(not 2 <= k <= 1000 for k in sizes):
        p.error(f"--sizes {args.sizes!r}: expected 2 to 1000 robots each")
    if not 0 < args.scale_s <= 3600 or not args.scale_timeout > 0:
        p.error("--scale-s: expected 0 < S <= 3600; --scale-timeout: expected > 0")
    if args.json:
        _out = sys.stderr
    for name in ("swarmrt", "world", "robots"):
        logging.getLogger(name).setLevel(logging.ERROR)  # every fault carried out logs a line
    results: dict[str, Any] = {"machine": {"cores": os.cpu_count(), "loadavg_start": loadavg()}}
    started = time.monotonic()
    say(f"swarmrt simulator benchmark, {os.cpu_count()} cores, load {results['machine']['loadavg_start']}")
    say(f"  {'item':<9} {'figure':<44} {'value':>14}  note")
    runs: dict[str, Callable[[], dict[str, Any]]] = {
        "abstract": bench_abstract,
        "world": bench_world,
        "fuzz": lambda: bench_fuzz(args.fuzz_seeds),
        "scale": lambda: bench_scale(
            sizes, args.scale_s, args.scale_substrate, args.against, CORRECTED, row, args.scale_timeout
        ),
    }
    for name in ITEMS:
        if name not in only:
            continue
        t = time.monotonic()
        try:
            results[name] = runs[name]()
        except Exception as e:  # one item failing must not stop the others
            results[name] = {"error": f"{type(e).__name__}: {e}"}
            row(name, "ERROR", "", results[name]["error"][:200])
        results[name]["elapsed_s"] = round(time.monotonic() - t, 1)
    results["machine"]["loadavg_end"] = loadavg()
    results["elapsed_s"] = round(time.monotonic() - started, 1)
    checks = []
    if "abstract" in results and "error" not in results["abstract"]:
        checks += [(f"abstract {s}", results["abstract"][s]["pass"]) for s in ("physical", "simulation")]
    for name in ("world", "fuzz"):
        if name in results and "error" not in results[name]:
            checks.append((name, results[name]["pass"]))
    for r in results.get("scale", {}).get("runs", []):
        target = SCALE_TARGETS.get(r["robots"])
        if target is not None and "x_real" in r["new"] and args.scale_s >= 30:
            checks.append((f"scale {r['robots']} robots ({r['new']['x_real']}x)", r["new"]["x_real"] >= target))
    summary = ", ".join(f"{n} {'PASS' if ok else 'MISS'}" for n, ok in checks)
    say(f"targets: {summary or '-'}")
    say(f"done in {results['elapsed_s']} s, load {results['machine']['loadavg_end']}")
    if args.json:
        print(json.dumps(results, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
