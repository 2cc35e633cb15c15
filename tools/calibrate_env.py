"""Calibrate the abstract environment from the world: how long robots take to find the object.

The abstract environment (:mod:`swarmrt.runtime.environment`) draws each robot's
``locate`` delay, the ``transported`` time and the gap between objects from
distributions that were a modelling choice.  This script measures them in the
pymunk world, in the deterministic simulator (``Sim(world=True)``), per substrate:

* **search**: a search-only robot (idle -> detection -> found, and found is
  final) on a fresh arena per seed: every robot's time from the start until it
  first identifies the target, uncensored by anyone else's path, and the
  differences between the robots of one arena;
* **mission**: the flawed design doing the whole mission, traced: every episode
  (:func:`swarmrt.lab.race.episodes`) with its sightings, contenders, races and
  near misses; the time to carry the object into the goal (``transported``) and
  the time between two objects (the world puts the next one out when the last
  one is delivered).

It writes ``swarmrt/runtime/profiles/world_env.yaml`` (``--out`` to write
elsewhere): per substrate the fitted ``locate``, ``transported``,
``object_gap_ms`` (mean and standard deviation, ms, as the environment's
lognormals take them), what they were fitted from, the race counts, and where
it all came from (this command, the seeds, the git commit).  Nothing is tuned:
the numbers are the sample moments.

    python tools/calibrate_env.py --seeds 12 --duration 90      # about 2 x 12 x (9 + 11) s on one core
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from swarmrt.core.spec import Spec, load_spec, parse_spec
from swarmrt.lab.designs import PAPER_FLAWED
from swarmrt.lab.race import episodes, summarise
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.engine import Sim

SEARCH_SPEC = """name: search-only
robots: 3
initial: idle
states: [idle, detection, found]
transitions:
  - {from: idle, event: locate, to: detection}
  - {from: detection, event: detect, to: found}
  - {from: detection, event: reject, to: idle}
# identifying takes what Table I says, so a decoy seen on the way costs its real time
timing:
  simulation:
    "detection->found": [0.07, 0.02]
    "detection->idle": [129.04, 2.99]
  physical:
    "detection->found": [1588.60, 1390.80]
    "detection->idle": [1698.10, 1414.00]
"""

OUT = Path(__file__).resolve().parents[1] / "swarmrt" / "runtime" / "profiles" / "world_env.yaml"


def _moments(xs: list[float]) -> dict[str, Any]:
    if not xs:
        return {"n": 0}
    xs = sorted(xs)
    q = statistics.quantiles(xs, n=4, method="inclusive") if len(xs) > 1 else [xs[0]] * 3
    return {
        "n": len(xs),
        "mean_ms": round(statistics.fmean(xs), 1),
        "std_ms": round(statistics.stdev(xs), 1) if len(xs) > 1 else 0.0,
        "median_ms": round(q[1], 1),
        "q1_ms": round(q[0], 1),
        "q3_ms": round(q[2], 1),
    }


def search(spec: Spec, substrate: str, seeds: range, duration: float) -> dict[str, Any]:
    """Every robot's time to first identify the target, from a fresh start, all robots searching."""
    profile = load_profile(substrate, spec)
    found: list[float] = []
    diffs: list[float] = []
    missed = 0
    same_frame = 0
    pairs = 0
    outcomes = {"detect": 0, "reject": 0}
    for seed in seeds:
        r = Sim(spec, profile, seed=seed, world=True).play(None, duration)
        first: dict[int, float] = {}
        locate_at: dict[int, float] = {}
        for e in sorted((e for e in r.events if e["kind"] == "transition"), key=lambda e: e["t"]):
            if e["label"] == "locate":
                locate_at[e["robot"]] = e["t"]
            elif e["label"] in outcomes:
                outcomes[e["label"]] += 1
                if e["dst"] == "found" and e["robot"] not in first:
                    first[e["robot"]] = locate_at[e["robot"]]
        missed += r.robots - len(first)
        times = sorted(first.values())
        found.extend(t * 1000.0 for t in times)
        for i in range(len(times)):
            for j in range(i + 1, len(times)):
                d = (times[j] - times[i]) * 1000.0
                diffs.append(d)
                pairs += 1
                same_frame += d < 1.0
    return {
        "robots_searching": len(seeds) * spec.robots,
        "not_found_within_s": {"count": missed, "duration_s": duration},
        "time_to_find": _moments(found),
        "difference_between_robots": {**_moments(diffs), "same_camera_frame": same_frame, "pairs": pairs},
        "identifications": outcomes,
    }


def mission(spec: Spec, substrate: str, seeds: range, duration: float) -> dict[str, Any]:
    """The flawed design's whole mission: episodes, races, near misses, transport and object gaps."""
    profile = load_profile(substrate, spec)
    eps = []
    runs_illegal = 0
    transported: list[float] = []
    gaps: list[float] = []
    first_finder: list[float] = []
    for seed in seeds:
        r = Sim(spec, profile, seed=seed, world=True, trace=True).play(None, duration)
        runs_illegal += r.counts.illegal_meta_states > 0
        found = episodes(r.events)
        eps.extend(found)
        trans = sorted((e for e in r.events if e["kind"] == "transition"), key=lambda e: e["t"])
        entered: dict[int, float] = {}
        ends: list[float] = []
        for e in trans:
            if e["dst"] == "path_following":
                entered[e["robot"]] = e["t"]
            if e["label"] == "transported":
                if e["robot"] in entered:
                    transported.append((e["t"] - entered.pop(e["robot"])) * 1000.0)
                if not ends or e["t"] - ends[-1] > 1.0:
                    ends.append(e["t"])
        starts = [0.0, *ends]
        gaps.extend((b - a) * 1000.0 for a, b in zip(starts, ends, strict=False))
        for ep in found:
            start = max((s for s in starts if s <= ep.located), default=0.0)
            first_finder.append((ep.located - start) * 1000.0)
    s = summarise(eps)
    return {
        "runs": len(seeds),
        "runs_with_illegal": runs_illegal,
        "episodes": s.episodes,
        "illegal_episodes": s.illegal,
        "near_miss_episodes": s.near_miss,
        "contended_episodes": s.contended,
        "sighting_gap_to_leader": _moments([g * 1000.0 for g in s.sighting_gaps_s]),
        "near_miss_margin": _moments([m * 1000.0 for m in s.margins_s]),
        "first_finder_delay": _moments(first_finder),
        "transported": _moments(transported),
        "object_gap": _moments(gaps),
    }


def _commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True)
        return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _pair(m: dict[str, Any]) -> list[float] | None:
    if not m.get("n"):
        return None
    mean, std = float(m["mean_ms"]), float(m["std_ms"])
    return [mean, std] if math.isfinite(mean) and mean > 0 else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=12, help="arenas per substrate (seeds 1..N)")
    p.add_argument("--duration", type=float, default=90.0, help="seconds of mission per seed")
    p.add_argument("--search-duration", type=float, default=90.0, help="seconds of search per seed")
    p.add_argument("--substrates", default="simulation,physical")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    seeds = range(1, args.seeds + 1)
    flawed = load_spec(PAPER_FLAWED)
    searcher = parse_spec(SEARCH_SPEC, file="<search-only>")
    doc: dict[str, Any] = {}
    commit = _commit()  # before the runs: the code they ran
    t0 = time.perf_counter()
    for sub in args.substrates.split(","):
        t = time.perf_counter()
        found = search(searcher, sub, seeds, args.search_duration)
        print(f"{sub}: search done in {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
        t = time.perf_counter()
        run = mission(flawed, sub, seeds, args.duration)
        print(f"{sub}: mission done in {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
        env = {
            "locate": _pair(found["time_to_find"]),
            "transported": _pair(run["transported"]),
            "object_gap_ms": _pair(run["object_gap"]),
        }
        ids = found["identifications"]
        total = ids["detect"] + ids["reject"]
        calibrated: dict[str, Any] = {k: v for k, v in env.items() if v is not None}
        # The time to find is to the first sighting of the *target*: the decoys seen and rejected on the way are
        # in it.  So in the calibrated abstract environment every sighting is the target (a reject there would
        # drop the robot from this object, which a decoy does not do in the world).
        calibrated["weights"] = {"detect": 1.0, "reject": 0.0}
        found["identifications"]["target_share"] = round(ids["detect"] / total, 3) if total else None
        doc[sub] = {"env": calibrated, "search": found, "mission": run}
    cmd = " ".join(["python", "tools/calibrate_env.py", *(argv if argv is not None else sys.argv[1:])])
    doc["source"] = {
        "command": cmd,
        "seeds": f"1..{args.seeds}",
        "commit": commit,
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d"),
        "wall_s": round(time.perf_counter() - t0),
    }
    header = (
        "# The abstract environment, calibrated from the pymunk world (tools/calibrate_env.py; do not edit by hand).\n"
        "# env: what swarmrt.runtime.calibration.calibrated_env() hands the abstract environment (ms, mean and std);\n"
        "# search / mission: what it was fitted from, and the races the world showed.\n"
    )
    args.out.write_text(header + yaml.safe_dump(doc, sort_keys=False, width=110), encoding="utf-8")
    print(f"wrote {args.out} in {doc['source']['wall_s']} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
