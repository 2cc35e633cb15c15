"""How long ``swarmrt repair`` takes per design, its csp part and its async part apart.

Run by hand: ``python tools/bench_repair.py [SPEC ...] [--max-states N] [--target S]``.
Without specs it times the paper's flawed design and every
``robots/specs/examples/*.yaml`` that exists.  For each design it measures, in
this run and this process:

* the baseline: ``swarmrt check SPEC`` (csp semantics, the spec's own k);
* the csp part of repair: finding the trigger and rewriting (Alg. 1 and 2 over
  k = 2..6), then verifying the result under csp for k = 2..6 and every k;
* the async part: the searches with message pools, a crash and a partition,
  k = 2 complete and k = 3 bounded at ``--max-states`` (what ``repair`` runs
  unless ``--quick``).

Each part is printed with its ratio to the baseline, the total (wall clock)
against the target (60 s a design on 2 cores), and the CPU seconds the
verification took, which tell a slow design from a busy machine.  A design repair refuses, or whose repaired
form fails a check, is timed as far as repair got and says so.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarmrt.core.errors import SwarmError  # noqa: E402
from swarmrt.core.spec import load_spec  # noqa: E402
from swarmrt.verify.certify import DEFAULT_MAX_STATES, certify  # noqa: E402 -- runnable as a script from a checkout
from swarmrt.verify.checker import check  # noqa: E402
from swarmrt.verify.repair import RepairError, repair  # noqa: E402

TARGET_S = 60.0


def designs(given: list[str]) -> list[Path]:
    if given:
        return [Path(g) for g in given]
    return [
        ROOT / "robots" / "specs" / "paper_flawed.yaml",
        *sorted((ROOT / "robots" / "specs" / "examples").glob("*.yaml")),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("specs", nargs="*", metavar="SPEC", help="designs to time (default: see above)")
    parser.add_argument("--max-states", type=int, default=DEFAULT_MAX_STATES, help="the k=3 budget, as repair's")
    parser.add_argument("--robots", "-k", type=int, default=6, help="repair's largest k under csp (default 6)")
    parser.add_argument("--target", type=float, default=TARGET_S, help="seconds a design may take (default 60)")
    args = parser.parse_args(argv)
    clock = time.perf_counter
    head = f"{'design':<28} {'baseline s':>10} {'csp part s':>10} {'x base':>9} {'async s':>8} {'x base':>9}"
    print(head + f" {'total s':>8} {'verify cpu':>9}  {'target':<7} outcome")
    missed = 0
    for path in designs(args.specs):
        try:
            spec = load_spec(path)
        except SwarmError as exc:
            print(f"{path.name:<28} cannot load: {exc}")
            missed += 1
            continue
        start = clock()
        check(spec)
        baseline = clock() - start
        start = clock()
        try:
            result = repair(spec, max_robots=args.robots)
        except RepairError:
            spent = clock() - start
            print(f"{spec.name:<28} {baseline:>10.4f} {spent:>10.3f} {spent / baseline:>8.0f}x {'-':>8} {'-':>9}"
                  f" {spent:>8.1f}  {'-':<7} repair refused (not a race)")  # fmt: skip
            continue
        rewrite = clock() - start
        cpu0 = time.process_time()
        cert = certify(result.spec, max_robots=args.robots, max_states=args.max_states, clock=clock)
        cpu = time.process_time() - cpu0
        csp = rewrite + sum(r.seconds for r in cert.rows if r.semantics == "csp")
        ran = [r for r in cert.rows if r.semantics == "async" and r.ran]
        asy = sum(r.seconds for r in ran)
        total = csp + asy
        met = total <= args.target
        missed += not met
        states = ", ".join(f"k={r.robots} {r.states:,} {r.search.value}" for r in ran) or "async not run"
        outcome = "fails: " + ", ".join(cert.failures()[0].failed) if cert.failed else "no violation found"
        print(
            f"{spec.name:<28} {baseline:>10.4f} {csp:>10.3f} {csp / baseline:>8.0f}x"
            f" {asy:>8.1f} {asy / baseline:>8.0f}x {total:>8.1f} {cpu:>9.1f}  {'met' if met else 'MISSED':<7}"
            f" {outcome} ({states})"
        )
    print(
        "(x base: the part's time over the baseline, `swarmrt check SPEC` of the same design in this run; "
        "verify cpu: the CPU seconds of this process for the verification, which other load on the machine does "
        f"not inflate; target: total wall-clock seconds <= {args.target:g})"
    )
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
