"""Verdicts of the committed designs, as CI shows them (run by ``python3 tools/dev.py test``).

* flawed: deadlock, one-path-finder violated and livelock at k=3 (csp semantics);
* corrected: clean under csp semantics for k=2..6;
* corrected: clean under async semantics with loss, duplication, reordering, one crash
  and restart and one partition for k=2..4 (a bounded search: see the state counts);
* corrected: safe with message pools (loss, duplication and reordering as unbounded sets),
  by the covering search: exhaustive safety verdicts for the searches in ``POOLED``, with the
  perfect failure detector and with the late one (each robot notices a crash when it likes).

Exits 1 when a verdict is not the expected one.
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from swarmrt.asynccheck import check_async
from swarmrt.asyncsem import AsyncOptions
from swarmrt.checker import check
from swarmrt.spec import load_spec

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"


POOLED: list[tuple[int, dict[str, Any]]] = [
    (2, {"partition": 1}),
    (2, {"crash": 1}),
    (2, {"crash": 1, "detector": "late"}),  # each robot notices the crash when it likes
    (2, {"crash": 1, "partition": 1}),
    (2, {"crash": 1, "partition": 1, "detector": "late"}),
    (3, {}),
]


def _pooled(job: tuple[int, dict[str, Any]]) -> tuple[str, bool]:
    k, extra = job
    corrected = load_spec(SPECS / "paper_corrected.yaml")
    pooled = AsyncOptions(rounds=1, pool=True, **extra)
    r = check_async(corrected, robots=k, options=pooled)
    search = "complete" if r.extra["complete"] else "bounded"
    line = (
        f"corrected pooled k={k}: {r.states:>7} states ({search}, {r.seconds:.1f} s, {pooled.describe()})  "
        f"{'safe' if r.clean else 'NOT SAFE'}"
    )
    return line, r.clean and r.extra["complete"]


def main() -> int:
    flawed = load_spec(SPECS / "paper_flawed.yaml")
    corrected = load_spec(SPECS / "paper_corrected.yaml")
    ok = True
    r = check(flawed, robots=3)
    failed = sorted(name for name, bad in r.verdicts().items() if bad)
    expected = ["deadlock", "livelock", "violation:one-path-finder"]
    print(f"flawed    csp    k=3: {r.states:>7} states  fails: {', '.join(failed)}")
    ok &= failed == expected
    for k in range(2, 7):
        r = check(corrected, robots=k, symmetry=False)
        print(f"corrected csp    k={k}: {r.states:>7} states  {'clean' if r.clean else 'NOT CLEAN'}")
        ok &= r.clean
    faults = AsyncOptions(rounds=1, loss=True, dup=True, reorder=True, crash=1, partition=1, max_states=40000)
    for k in range(2, 5):
        r = check_async(corrected, robots=k, options=faults)
        search = "complete" if r.extra["complete"] else "bounded"
        print(
            f"corrected async  k={k}: {r.states:>7} states ({search}, {r.seconds:.1f} s, {faults.describe()})  "
            f"{'clean' if r.clean else 'NOT CLEAN'}"
        )
        ok &= r.clean
    # message pools (loss + dup + reorder as unbounded sets), covering search: exhaustive safety;
    # the searches run side by side (one per core), and print in order
    with ProcessPoolExecutor(max_workers=2) as workers:
        for line, good in workers.map(_pooled, POOLED):
            print(line)
            ok &= good
    print("verdicts as expected" if ok else "UNEXPECTED VERDICTS")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
