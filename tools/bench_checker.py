#!/usr/bin/env python3
"""Benchmark swarmrt's checker (symmetry off and on) against SPIN on the exported Promela.

    python tools/bench_checker.py [--max-k 12] [--big 100] [--spin-max-k 11] [--off-max-k 10]

For k = 2..max-k robots of the spec (default: the paper's flawed design) it
prints one row: swarmrt with symmetry off and on (states, transitions, search
seconds, states/s, peak memory) and SPIN (states, spin -a + gcc + search
seconds, the search alone, pan's "total actual memory usage"), then the ratios:
swarmrt-symmetry-on seconds over SPIN (spin -a + gcc + search) seconds, and
states with symmetry off over on.  Then one
row for k = --big with symmetry only.

Every swarmrt run happens in a fresh Python process, so its peak memory (the
process's VmHWM, interpreter included) is that run's alone.  Runs that exceed
--timeout seconds or --mem-gb show "timeout" / "out of memory" instead of
numbers; symmetry-off runs beyond --off-max-k and SPIN runs beyond
--spin-max-k show "skipped".  A "!" after SPIN's states marks a disagreement
with swarmrt's symmetry-off count.  Hand-run only; nothing here is a test.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarmrt.core.spec import load_spec  # noqa: E402
from swarmrt.verify.promela import SpinError, run_spin, to_promela  # noqa: E402

DEFAULT_SPEC = ROOT / "robots" / "specs" / "paper_flawed.yaml"


def _peak_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def worker(spec_path: str, k: int, symmetry: bool) -> None:
    """Child process: one check, its numbers as JSON on stdout."""
    from swarmrt.verify.checker import check

    spec = load_spec(spec_path)
    try:
        r = check(spec, robots=k, symmetry=symmetry)
    except MemoryError:
        print(json.dumps({"error": "out of memory"}))
        return
    print(json.dumps({"states": r.states, "transitions": r.transitions, "seconds": r.seconds, "mb": _peak_mb()}))


def measure(spec_path: Path, k: int, symmetry: bool, timeout: float, mem_gb: float) -> dict[str, Any]:
    limit = int(mem_gb * 2**30)

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    cmd = [sys.executable, __file__, "--worker", str(spec_path), str(k), "on" if symmetry else "off"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=cap, check=False)
    except subprocess.TimeoutExpired:
        return {"error": "timeout"}
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        oom = "MemoryError" in proc.stderr or proc.returncode < 0
        return {"error": "out of memory" if oom else f"failed (exit {proc.returncode}): {proc.stderr[-300:]}"}
    out: dict[str, Any] = json.loads(lines[-1])
    return out


def spin(spec_path: Path, k: int, timeout: float) -> dict[str, Any]:
    spec = load_spec(spec_path)
    bound = len(spec.states) ** k  # no more meta-states than this; size pan's hash table by it
    hash_bits = min(27, max(16, math.ceil(math.log2(bound)) + 1))
    with tempfile.TemporaryDirectory(prefix="swarmrt-bench-spin-") as workdir:
        try:
            r = run_spin(
                to_promela(spec, k),
                Path(workdir),
                timeout=timeout,
                optimize="-O2",
                memlim_mb=16000,
                hash_bits=hash_bits,
            )
        except SpinError as exc:
            return {"error": exc.kind if exc.kind != "failed" else f"failed: {str(exc)[:300]}"}
    return {
        "states": r.states,
        "transitions": r.transitions,
        "seconds": r.seconds,
        "search": r.search_seconds,
        "mb": r.memory_mb,
        "deadlock": r.deadlock,
        "violation": r.violation,
    }


def _num(run: dict[str, Any] | None, key: str, fmt: str = "{:,}") -> str:
    if run is None:
        return "skipped"
    if "error" in run:
        return str(run["error"])
    return fmt.format(run[key])


def _rate(run: dict[str, Any] | None) -> str:
    if run is None or "error" in run:
        return "-"
    return f"{run['states'] / run['seconds']:,.0f}" if run["seconds"] > 0 else "inf"


def _ratio(a: dict[str, Any] | None, b: dict[str, Any] | None, key: str) -> str:
    if a is None or b is None or "error" in a or "error" in b or not b[key]:
        return "-"
    return f"{a[key] / b[key]:,.3g}"


COLUMNS = [
    ("k", 4),
    ("off states", 12),
    ("off trans", 12),
    ("off s", 9),
    ("off st/s", 10),
    ("off MB", 8),
    ("on states", 10),
    ("on trans", 10),
    ("on s", 8),
    ("on st/s", 10),
    ("on MB", 7),
    ("spin states", 12),
    ("spin s", 8),
    ("pan s", 8),
    ("spin MB", 9),
    ("on/spin s", 10),
    ("off/on st", 10),
]


def row(cells: list[str]) -> str:
    return "  ".join(c.rjust(w) for c, (_, w) in zip(cells, COLUMNS, strict=True))


def main(argv: list[str]) -> int:
    if argv[:1] == ["--worker"]:
        worker(argv[1], int(argv[2]), argv[3] == "on")
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, default=DEFAULT_SPEC, help="the spec to benchmark (default: paper_flawed)")
    ap.add_argument("--min-k", type=int, default=2)
    ap.add_argument("--max-k", type=int, default=12)
    ap.add_argument("--big", type=int, default=100, help="one more k, symmetry on only (0: none)")
    ap.add_argument("--spin-max-k", type=int, default=11, help="skip SPIN beyond this k")
    ap.add_argument("--off-max-k", type=int, default=10, help="skip swarmrt with symmetry off beyond this k")
    ap.add_argument("--timeout", type=float, default=1800, help="seconds allowed per run")
    ap.add_argument("--mem-gb", type=float, default=16, help="address-space limit of each swarmrt run")
    args = ap.parse_args(argv)

    print(f"spec {args.spec}; off = swarmrt symmetry off, on = symmetry on (orbits), spin = SPIN on the export")
    print("seconds: swarmrt search time; spin s = spin -a + gcc -O2 + full search, pan s = that search alone.")
    print("MB: swarmrt process peak RSS (interpreter included); SPIN: pan's 'total actual memory usage'.")
    print(row([name for name, _ in COLUMNS]))
    disagreements: list[str] = []
    for k in range(args.min_k, args.max_k + 1):
        off = measure(args.spec, k, False, args.timeout, args.mem_gb) if k <= args.off_max_k else None
        on = measure(args.spec, k, True, args.timeout, args.mem_gb)
        sp = spin(args.spec, k, args.timeout) if k <= args.spin_max_k else None
        spin_states = _num(sp, "states")
        if sp and off and "error" not in sp and "error" not in off and sp["states"] != off["states"]:
            spin_states += "!"
            disagreements.append(f"k={k}: SPIN {sp['states']} states, swarmrt {off['states']}")
        print(
            row(
                [
                    str(k),
                    _num(off, "states"),
                    _num(off, "transitions"),
                    _num(off, "seconds", "{:.3f}"),
                    _rate(off),
                    _num(off, "mb", "{:.0f}"),
                    _num(on, "states"),
                    _num(on, "transitions"),
                    _num(on, "seconds", "{:.3f}"),
                    _rate(on),
                    _num(on, "mb", "{:.0f}"),
                    spin_states,
                    _num(sp, "seconds", "{:.2f}"),
                    _num(sp, "search", "{:.2f}"),
                    _num(sp, "mb", "{:.0f}"),
                    _ratio(on, sp, "seconds"),
                    _ratio(off, on, "states"),
                ]
            ),
            flush=True,
        )
    if args.big:
        on = measure(args.spec, args.big, True, args.timeout, args.mem_gb)
        empty = ["skipped"] * 5
        print(
            row(
                [
                    str(args.big),
                    *empty,
                    _num(on, "states"),
                    _num(on, "transitions"),
                    _num(on, "seconds", "{:.3f}"),
                    _rate(on),
                    _num(on, "mb", "{:.0f}"),
                    "skipped",
                    "skipped",
                    "skipped",
                    "skipped",
                    "-",
                    "-",
                ]
            )
        )
    for line in disagreements:
        print("DISAGREEMENT", line)
    return 1 if disagreements else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
