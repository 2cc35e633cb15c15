"""Async checking of the corrected design: states and time for k=2..5, each fault option on and off.

Run by hand: ``python tools/bench_async.py [--max-k 5] [--max-states 50000] [--rounds 1]``.
Each row is one search; "complete" means exhaustive within the bounds printed
(channel bound, rounds, lag), "bounded" that it stopped at --max-states.
The ``pool`` rows model loss, duplication and reordering as message pools
(``swarmrt check --pool``): every run of the bounded lossy links is one of
theirs, in fewer states, and only their safety verdicts are judged; they use
the covering search (``swarmrt.verify.covering``: closures and covered states skipped)
except in the row "pool every state", the baseline that stores every state.
The rows "(no fold)" keep each robot's place on its invisible local cycles
(``swarmrt check --no-fold``, see ``swarmrt.verify.asyncsem.LocalCycles``): the baseline
for folding them, measured in the same run.  The row "pool+partition 1 (gc on)"
is "pool+partition 1" with Python's cyclic collector left on during the search
(as before the search turned it off): the baseline for that saving, measured in
the same run.  The rows "(late detector)" let each robot notice a crash when it
likes (``swarmrt check --detector late``) instead of at once: the baseline for the
perfect failure detector, measured in the same run.  The row "pool+crash 1 (jobs 2)" is
"pool+crash 1" as one search per way of sharing out the crash, in two worker processes
(``swarmrt check --jobs 2``, see ``swarmrt.verify.shares``): "pool+crash 1" is its baseline; its
peak memory is the workers', not counted in this process's.
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarmrt.core.spec import load_spec  # noqa: E402
from swarmrt.runtime.cluster import open_runner  # noqa: E402
from swarmrt.verify import covering  # noqa: E402 -- runnable as a script from a checkout
from swarmrt.verify.asynccheck import check_async  # noqa: E402
from swarmrt.verify.asyncsem import AsyncOptions  # noqa: E402
from swarmrt.verify.shares import check_shares  # noqa: E402

FAULTS: dict[str, dict[str, object]] = {
    "none": {},
    "loss": {"loss": True},
    "dup": {"dup": True},
    "reorder": {"reorder": True},
    "crash 1": {"crash": 1},
    "partition 1": {"partition": 1},
    "all": {"loss": True, "dup": True, "reorder": True, "crash": 1, "partition": 1},
    # message pools: loss + dup + reorder as unbounded sets (safety verdicts only), the same faults otherwise
    "pool": {"pool": True},
    "pool (no fold)": {"pool": True, "fold": False},
    "pool every state": {"pool": True, "reduce": False},
    "pool+crash 1": {"pool": True, "crash": 1},
    "pool+crash 1 (no fold)": {"pool": True, "crash": 1, "fold": False},
    "pool+crash 1 (late detector)": {"pool": True, "crash": 1, "detector": "late"},
    "pool+crash 1 (jobs 2)": {"pool": True, "crash": 1},  # one search per share, two worker processes
    "pool+partition 1": {"pool": True, "partition": 1},
    "pool+partition 1 (no fold)": {"pool": True, "partition": 1, "fold": False},
    "pool+partition 1 (gc on)": {"pool": True, "partition": 1},  # the collector left on: the baseline
    "pool+all": {"pool": True, "crash": 1, "partition": 1},
    "pool+all (no fold)": {"pool": True, "crash": 1, "partition": 1, "fold": False},
    "pool+all (late detector)": {"pool": True, "crash": 1, "partition": 1, "detector": "late"},
}


@contextlib.contextmanager
def _collector_left_on() -> Iterator[None]:
    saved = covering.no_cyclic_gc
    covering.no_cyclic_gc = contextlib.nullcontext  # type: ignore[assignment]
    try:
        yield
    finally:
        covering.no_cyclic_gc = saved


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--max-k", type=int, default=5)
    parser.add_argument("--max-states", type=int, default=50000)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--only", default="", help="comma-separated fault rows (default all)")
    args = parser.parse_args()
    spec = load_spec(ROOT / "robots" / "specs" / "paper_corrected.yaml")
    print(f"corrected design, rounds={args.rounds}, channel bound 2, max lag 2, budget {args.max_states} states")
    head = f"{'k':>2} {'faults':<30} {'states':>8} {'transitions':>11} {'seconds':>8} {'states/s':>9} {'search':>9}"
    print(head + "  verdicts")
    for k in range(2, args.max_k + 1):
        for name, faults in FAULTS.items():
            if args.only and name not in args.only.split(","):
                continue
            opts = AsyncOptions(rounds=args.rounds, max_states=args.max_states, **faults)  # type: ignore[arg-type]
            if name.endswith("(gc on)"):
                with _collector_left_on():
                    r = check_async(spec, robots=k, options=opts)
            elif name.endswith("(jobs 2)"):
                with open_runner(jobs=2) as runner:  # its seconds are the searches', not the cluster's start
                    r = check_shares(spec, robots=k, options=opts, runner=runner)
            else:
                r = check_async(spec, robots=k, options=opts)
            verdict = ", ".join(n for n, bad in r.verdicts().items() if bad) or "clean"
            if r.extra.get("liveness_judged") is False:
                verdict += " (safety)"
            search = "complete" if r.extra["complete"] else "bounded"
            rate = r.states / r.seconds if r.seconds else 0.0
            row = f"{k:>2} {name:<30} {r.states:>8} {r.transitions:>11} {r.seconds:>8.2f} {rate:>9.0f} {search:>9}"
            print(f"{row}  {verdict}", flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory of this process: {peak:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
