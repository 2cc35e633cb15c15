"""``swarmrt fuzz``: random fault schedules against a design in the deterministic simulator.

    swarmrt fuzz --seeds 1000                         # the corrected design, seeds 1..1000
    swarmrt fuzz --seeds 100000 --jobs 2              # the long run (about 35 min on 2 cores)
    swarmrt fuzz --seeds 100000 --cluster tcp://10.0.0.5:8786    # on a running Dask scheduler's workers
    swarmrt fuzz --seeds 1000 --variant amnesia       # a broken protocol: found, and shrunk
    swarmrt fuzz --seeds 1 --start 417 --variant amnesia         # replay one seed
    swarmrt fuzz --replay fuzz-failures/amnesia-seed-417.yaml    # replay a shrunk schedule

Each failure prints its replay command and its shrunk schedule, which is also
written to ``--out`` (default ``fuzz-failures/``) as a scenario file.  Exit 0: every
seed passed; 1: some seed failed (the variant was caught); 2: a usage error.
See :mod:`swarmrt.sim.fuzz` for what a seed runs and how it is judged.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import logging
import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from swarmrt.core import argtypes
from swarmrt.core.consensus import Variant
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.heartbeat import HEARTBEAT_S, Heartbeat, heartbeat_every
from swarmrt.core.spec import Spec, load_spec
from swarmrt.core.units import in_order
from swarmrt.runtime.cluster import open_runner
from swarmrt.runtime.substrate import Profile, load_profile
from swarmrt.sim.fuzz import FAULTS, FuzzConfig, Outcome, run_seed, seeds_of, shrink, summary_line, to_yaml
from swarmrt.sim.scenario import load_scenario

__all__ = ["main", "parser"]

DEFAULT_SPEC = "robots/specs/paper_corrected.yaml"


MAX_JOBS = 256  # worker processes
CHUNK = 8  # seeds a worker runs at a time: a seed takes tens of milliseconds, a round trip about one


def parser() -> argparse.ArgumentParser:
    """The parser of ``swarmrt fuzz``."""
    p = argtypes.Parser(prog="swarmrt fuzz", description="Nemesis fuzzing in the deterministic simulator.")
    p.add_argument("--seeds", type=argtypes.positive(), default=100, help="how many seeds (default 100)")
    p.add_argument("--start", type=argtypes.seed, default=1, help="the first seed (default 1)")
    p.add_argument("--faults", default=",".join(FAULTS), help=f"comma-separated (default {','.join(FAULTS)})")
    p.add_argument(
        "--variant",
        default="correct",
        choices=[v.value for v in Variant],
        help="the consensus protocol: correct or a broken variant",
    )
    p.add_argument("--spec", default=DEFAULT_SPEC, help="the design (default the corrected paper design)")
    p.add_argument("--substrate", default="physical", help="simulation, physical or a profile file")
    p.add_argument("--robots", "-k", type=argtypes.robots, help="swarm size, 2 to 1000 (default the spec's)")
    p.add_argument(
        "--duration", type=argtypes.seconds(strict=True), default=30.0, help="virtual seconds per seed (default 30)"
    )
    p.add_argument("--fair-at", type=argtypes.seconds(), default=18.0, help="faults end by then (default 18 s)")
    p.add_argument(
        "--live-s",
        type=argtypes.seconds(strict=True),
        default=12.0,
        help="progress must come this soon after (default 12 s)",
    )
    p.add_argument(
        "--jobs", type=argtypes.positive(MAX_JOBS), help="worker processes of a local Dask cluster (default 1: none)"
    )
    p.add_argument(
        "--cluster",
        type=argtypes.scheduler_address,
        metavar="tcp://HOST:PORT",
        help="run the seeds on the workers of a running Dask scheduler (`dask scheduler`, `dask worker ADDRESS`)",
    )
    p.add_argument("--replay", metavar="FILE", help="run one scenario file (e.g. a shrunk schedule) instead")
    p.add_argument("--shrink-budget", type=argtypes.count(), default=150, help="runs allowed to shrink a failure")
    p.add_argument("--stop-after", type=argtypes.count(), default=1, help="stop after this many failures (0: never)")
    p.add_argument("--out", type=argtypes.output_dir, help="where shrunk schedules go (default fuzz-failures)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--progress",
        type=argtypes.seconds(),
        metavar="S",
        help=f"a line on stderr every S seconds: seeds done, seeds/s, memory, seconds (default {HEARTBEAT_S:g} "
        "where no progress bar is drawn: off a terminal or with --quiet; 0: none)",
    )
    p.add_argument(
        "--no-conform",
        action="store_true",
        help="judge safety and liveness only: do not replay each seed's traces against the model",
    )
    return p


def _one(
    spec: Spec, profile: Profile, cfg: FuzzConfig, variant: str, robots: int | None, seed: int
) -> tuple[int, bool, str, str, int, float]:
    """One unit: a seed's run, as the values the report needs (the design travels with it, loaded here)."""
    o = run_seed(spec, profile, seed, cfg, variant=Variant(variant), robots=robots)
    return seed, o.ok, o.why, o.detail, int(o.result.summary.get("rounds_completed", 0)), o.result.speedup


def main(argv: list[str]) -> int:
    """``swarmrt fuzz`` on ``argv``: 0 when every seed passed, 1 when one failed, 2 on bad input."""
    ns = parser().parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    try:
        return run(ns)
    except SwarmError as e:
        print(f"swarmrt fuzz: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2


def _setup(ns: argparse.Namespace) -> tuple[Spec, Profile, FuzzConfig]:
    if ns.variant not in {v.value for v in Variant}:
        raise UsageError(f"--variant {ns.variant!r}: unknown (known: {', '.join(v.value for v in Variant)})")
    if ns.jobs is not None and ns.jobs < 1:
        raise UsageError(f"--jobs {ns.jobs}: expected at least 1")
    if ns.jobs is not None and ns.cluster is not None:
        raise UsageError(f"--jobs {ns.jobs} means nothing with --cluster: the cluster's workers run the seeds")
    faults = tuple(f.strip() for f in ns.faults.split(",") if f.strip())
    cfg = FuzzConfig(
        duration=ns.duration, fair_at=ns.fair_at, live_s=ns.live_s, faults=faults, conform=not ns.no_conform
    )
    spec = load_spec(ns.spec)
    k = ns.robots or spec.robots
    if k < 2:  # the schedules partition the swarm into groups and crash robots while the others go on
        where = f"--robots {k}" if ns.robots else f"{ns.spec}: robots: {k}"
        raise UsageError(f"{where}: fuzzing needs a swarm of at least 2 robots")
    return spec, load_profile(ns.substrate, spec), cfg


def _replay_cmd(ns: argparse.Namespace, seed: int) -> str:
    parts = ["swarmrt fuzz --seeds 1", f"--start {seed}"]
    if ns.variant != "correct":
        parts.append(f"--variant {ns.variant}")
    if ns.spec != DEFAULT_SPEC:
        parts.append(f"--spec {ns.spec}")
    if ns.substrate != "physical":
        parts.append(f"--substrate {ns.substrate}")
    if ns.faults != ",".join(FAULTS):
        parts.append(f"--faults {ns.faults}")
    for flag, v, d in (
        ("--duration", ns.duration, 30.0),
        ("--fair-at", ns.fair_at, 18.0),
        ("--live-s", ns.live_s, 12.0),
    ):
        if v != d:
            parts.append(f"{flag} {v:g}")
    if ns.robots:
        parts.append(f"--robots {ns.robots}")
    return " ".join(parts)


def run(ns: argparse.Namespace) -> int:
    """Fuzz the seeds (or replay the file) the parsed flags ``ns`` name; 0 when all passed, else 1."""
    if ns.replay:  # the file says what ran: its swarm block wins over the defaults of the flags
        sc = load_scenario(ns.replay)
        sw = sc.swarm
        ns.spec = str(sw.get("spec", ns.spec))
        ns.substrate = str(sw.get("substrate", ns.substrate))
        ns.variant = str(sw.get("variant", ns.variant))
        ns.duration = float(sw.get("duration", ns.duration))
        if "robots" in sw:
            k = sw["robots"]
            if isinstance(k, bool) or not isinstance(k, int) or not 2 <= k <= argtypes.MAX_ROBOTS:
                raise UsageError(f"{ns.replay}: swarm.robots: expected 2 to {argtypes.MAX_ROBOTS} robots, found {k!r}")
            ns.robots = k
        if sc.checks.live_within_s is not None:
            ns.live_s = sc.checks.live_within_s
    spec, profile, cfg = _setup(ns)
    variant = Variant(ns.variant)
    console = Console(stderr=True)
    if ns.replay:
        seed = int(sc.swarm.get("seed", ns.start))
        o = run_seed(spec, profile, seed, cfg, variant=variant, robots=ns.robots, scenario=sc)
        print(summary_line(o) + (f": {o.detail}" if o.detail else ""))
        return 0 if o.ok else 1
    seeds = seeds_of(ns.start, ns.seeds)
    failures: list[tuple[int, str, str]] = []
    t0 = time.perf_counter()
    rounds = 0
    done = 0
    every = heartbeat_every(ns.progress, bar=console.is_terminal and not ns.quiet)
    beat = Heartbeat(sys.stderr, every, time.monotonic, "fuzz", "seeds", len(seeds)) if every > 0 else None
    with Progress(
        TextColumn("[bold]fuzz[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=ns.quiet,
        transient=True,
    ) as bar:
        task = bar.add_task(f"{spec.name} ({variant.value}, {ns.substrate})", total=len(seeds))
        one = functools.partial(_one, spec, profile, cfg, variant.value, ns.robots)
        with open_runner(ns.jobs or 1, ns.cluster) as runner:
            # in seed order, as in one process: the run stops at the same first failures
            results = runner.run(one, seeds, name=lambda i: f"seed {seeds[i]}", chunk=CHUNK)
            with contextlib.closing(results):  # leaving early cancels the seeds not yet run
                for seed, ok, why, detail, r, _speed in in_order(results):
                    done += 1
                    rounds += r
                    bar.advance(task)
                    if beat is not None:
                        beat(done)
                    if not ok:
                        failures.append((seed, why, detail))
                        if ns.stop_after and len(failures) >= ns.stop_after:
                            break
    wall = time.perf_counter() - t0
    sim_s = done * cfg.duration
    print(
        f"fuzz: {done} seed(s) from {ns.start} of {spec.name} ({variant.value}, {ns.substrate}): "
        f"{len(failures)} failed, {rounds} rounds, {sim_s:.0f} s of swarm time in {wall:.1f} s "
        f"({sim_s / wall:.0f}x real time, {done / wall:.1f} seeds/s)"
    )
    for seed, why, detail in failures:
        print(f"\nseed {seed} FAILED: {why}: {detail}")
        print(f"  replay: {_replay_cmd(ns, seed)}")
        first = run_seed(spec, profile, seed, cfg, variant=variant, robots=ns.robots)

        def rerun(sc: Any, seed: int = seed) -> Outcome:
            return run_seed(spec, profile, seed, cfg, variant=variant, robots=ns.robots, scenario=sc)

        small, used = shrink(first, rerun, budget=ns.shrink_budget)
        out = Path(ns.out or "fuzz-failures")
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{variant.value}-seed-{seed}.yaml"
        text = to_yaml(small, ns.spec, ns.substrate, seed, cfg.duration, variant.value, robots=ns.robots)
        path.write_text(text)
        print(f"  shrunk from {len(first.scenario.steps)} to {len(small.steps)} fault(s) in {used} runs: {path}")
        for s in small.steps:
            print(f"    {s.describe()}")
        print(f"  replay the shrunk schedule: swarmrt fuzz --replay {path}")
    return 1 if failures else 0
