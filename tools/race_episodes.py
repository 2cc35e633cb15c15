"""Every episode of the flawed design over many seeds: what made each race and each near miss.

Runs the deterministic simulator (traced) per substrate, in the abstract
environment (as shipped, or ``--calibrated`` from the world) or in the pymunk
world (``--world``), and prints per substrate: runs with an illegal meta-state,
episodes, races (two robots path finding at once), near misses (a second path
finder after the first had sent), and what decided them -- the gap between the
sightings, the identification times, the margin by which near misses missed,
the path's delivery delay and how many deliveries a WiFi stall held.
``--json FILE`` writes every episode.

    python tools/race_episodes.py --seeds 60 --duration 30            # abstract, ~1 min on one core
    python tools/race_episodes.py --seeds 16 --duration 90 --world     # the mission, ~8 min on one core
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from swarmrt.core.spec import load_spec
from swarmrt.lab.designs import PAPER_FLAWED
from swarmrt.lab.race import Episode, episodes
from swarmrt.runtime.calibration import calibrated_env
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.engine import Sim


def _median_ms(xs: list[float]) -> str:
    return f"{1000 * statistics.median(xs):.0f}" if xs else "-"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=60)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--world", action="store_true", help="the pymunk world instead of the abstract environment")
    p.add_argument("--calibrated", action="store_true", help="the abstract environment calibrated from the world")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    spec = load_spec(PAPER_FLAWED)
    where = "world" if args.world else ("abstract, calibrated" if args.calibrated else "abstract")
    print(f"flawed design, {where}, seeds 1..{args.seeds}, {args.duration:g} s each")
    head = (
        f"{'substrate':<11} {'runs illegal':>12} {'episodes':>8} {'races':>5} {'near misses':>11} "
        f"{'gap ms':>7} {'race gap':>8} {'ident ms':>8} {'margin ms':>9} {'path ms':>7} {'held':>5}"
    )
    print(head)
    dump: dict[str, Any] = {}
    for sub in ("simulation", "physical"):
        t0 = time.perf_counter()
        profile = load_profile(sub, spec)
        env = calibrated_env(sub) if args.calibrated else None
        runs_illegal = 0
        eps: list[Episode] = []
        for seed in range(1, args.seeds + 1):
            r = Sim(spec, profile, seed=seed, env=env, world=args.world, trace=True).play(None, args.duration)
            runs_illegal += r.counts.illegal_meta_states > 0
            eps.extend(episodes(r.events))
        gaps = [abs(c.located - e.located) for e in eps for c in e.contenders]
        race_gaps = [abs(c.located - e.located) for e in eps if e.kind == "illegal" for c in e.racers]
        idents = [e.detection_s for e in eps]
        margins = [c.margin_s for e in eps for c in e.contenders if c.outcome == "detect" and c.margin_s >= 0]
        delays = [r.delay_s for e in eps for r in e.receipts if r.delay_s is not None]
        held = sum(r.held for e in eps for r in e.receipts)
        print(
            f"{sub:<11} {f'{runs_illegal}/{args.seeds}':>12} {len(eps):>8} "
            f"{sum(e.kind == 'illegal' for e in eps):>5} {sum(e.kind == 'near-miss' for e in eps):>11} "
            f"{_median_ms(gaps):>7} {_median_ms(race_gaps):>8} {_median_ms(idents):>8} {_median_ms(margins):>9} "
            f"{_median_ms(delays):>7} {held:>5}   ({time.perf_counter() - t0:.0f} s)"
        )
        dump[sub] = [e.as_dict() for e in eps]
    print("(medians; gap: between the leader's sighting and a contender's; race gap: the same, for racers only;")
    print(" ident: the leader's identification time; margin: how late a near miss decided after the leader sent;")
    print(" path: the substrate's delay of the leader's path message; held: deliveries a WiFi stall held)")
    if args.json:
        args.json.write_text(json.dumps(dump, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
