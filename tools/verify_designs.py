"""Verdicts of the committed designs, as CI shows them (run by ``python3 tools/dev.py test``).

* flawed: deadlock, one-path-finder violated and livelock at k=3 (csp semantics);
* corrected: clean under csp semantics for k=2..6;
* corrected: clean under async semantics with loss, duplication, reordering, one crash
  and restart and one partition for k=2..4 (a bounded search: see the state counts);
* corrected: safe with message pools (loss, duplication and reordering as unbounded sets),
  by the covering search: exhaustive safety verdicts for the searches in ``POOLED``, with the
  perfect failure detector and with the late one (each robot notices a crash when it likes);
* k=4 with message pools, bounded at ``K4_BOUND`` states (``K4_VARIANTS``): the corrected
  protocol safe as far as the search goes, and each deliberately broken one caught within the
  same bound (one master per round violated), so that bound is not vacuous;
* the gallery (``robots/specs/examples``): each design repairs to its committed file, clean
  under csp semantics for every k (the cutoff), and the repaired file safe with message pools,
  one crash and restart and one partition at k=2 and k=3, each search bounded at
  ``GALLERY_BOUND`` states to fit CI (the README gives the complete k=2 searches), and the dock
  with its round ended by the winner's announcement (no release) caught at k=2 within the same
  bound, so that bound is not vacuous; the designs repair cannot repair soundly are refused, with
  the reason.

Exits 1 when a verdict is not the expected one.
"""

from __future__ import annotations

import dataclasses
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from swarmrt.core.consensus import Variant
from swarmrt.core.spec import load_spec
from swarmrt.verify.asynccheck import check_async
from swarmrt.verify.asyncsem import ONE_MASTER, AsyncOptions
from swarmrt.verify.checker import check
from swarmrt.verify.cutoff import cutoff
from swarmrt.verify.repair import RepairError, repair, to_yaml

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


# k=4 with pools, bounded: the corrected protocol is safe as far as the search goes, and each
# deliberately broken one is caught within the same bound, so that bound is not vacuous
K4_VARIANTS = ("correct", "ack-twice", "minority", "ignore-accepted")
K4_BOUND = 20_000


def _pooled_k4(variant: str) -> tuple[str, bool]:
    corrected = load_spec(SPECS / "paper_corrected.yaml")
    options = AsyncOptions(rounds=1, pool=True, max_states=K4_BOUND, variant=Variant(variant))
    r = check_async(corrected, robots=4, options=options)
    failed = sorted(name for name, cx in r.violations.items() if cx is not None)
    named = ", ".join(failed)
    if variant == "correct":
        who, verdict, good = "corrected", f"NOT SAFE: {named}" if failed else "safe", not failed
    else:
        who, verdict, good = "broken   ", f"caught: {named}" if failed else "NOT CAUGHT", ONE_MASTER in failed
    return f"{who} pooled k=4: {r.states:>7} states (bounded, {r.seconds:.1f} s, variant {variant})  {verdict}", good


EXAMPLES = SPECS / "examples"
GALLERY_BOUND = 20_000


def _gallery_names() -> tuple[list[str], list[str]]:
    """The designs with a repaired file, and those without (repair must refuse them)."""
    designs = sorted(p.stem for p in EXAMPLES.glob("*.yaml") if not p.name.endswith(".repaired.yaml"))
    repaired = [n for n in designs if (EXAMPLES / f"{n}.repaired.yaml").exists()]
    return repaired, [n for n in designs if n not in repaired]


def _gallery_repair(name: str) -> tuple[str, bool]:
    try:
        result = repair(load_spec(EXAMPLES / f"{name}.yaml"))
    except RepairError as exc:
        return f"gallery {name:<16} repair REFUSED: {exc}", False
    same = to_yaml(result.spec) == (EXAMPLES / f"{name}.repaired.yaml").read_text(encoding="utf-8")
    every = cutoff(result.spec)
    settled = all(v.all_k for v in every.verdicts if not v.verdict.startswith("livelock"))
    held = result.spec.consensus.release if result.spec.consensus else ""
    good = result.clean and same and settled
    how = f"held until {held}" if held else "one-shot"
    verdict = "clean for k=2..6, invariants and deadlock for every k" if result.clean and settled else "NOT CLEAN"
    return f"gallery {name:<16} csp: repaired ({how}), {verdict}{'' if same else ', NOT THE COMMITTED FILE'}", good


def _gallery_refused(name: str) -> tuple[str, bool]:
    try:
        repair(load_spec(EXAMPLES / f"{name}.yaml"))
    except RepairError as exc:
        reason = str(exc).split(": ", 1)[-1]
        return f"gallery {name:<16} repair refuses: {reason}", True
    return f"gallery {name:<16} repair DID NOT REFUSE", False


def _gallery_async(job: tuple[str, int]) -> tuple[str, bool]:
    name, k = job
    spec = load_spec(EXAMPLES / f"{name}.repaired.yaml")
    options = AsyncOptions(pool=True, crash=1, partition=1, max_states=GALLERY_BOUND)
    r = check_async(spec, robots=k, options=options)
    search = "complete" if r.extra["complete"] else "bounded"
    line = (
        f"gallery {name:<16} pooled k={k}: {r.states:>7} states ({search}, {r.seconds:.1f} s, crash 1, partition 1, "
        f"{options.rounds} rounds)  {'safe' if r.clean else 'NOT SAFE'}"
    )
    return line, r.clean


def _gallery_one_shot_dock(k: int) -> tuple[str, bool]:
    """The repaired dock with the round ended by the winner's announcement: two holders, caught."""
    spec = load_spec(EXAMPLES / "charging_dock.repaired.yaml")
    assert spec.consensus is not None
    one_shot = dataclasses.replace(spec, consensus=dataclasses.replace(spec.consensus, release=""))
    options = AsyncOptions(pool=True, crash=1, partition=1, max_states=GALLERY_BOUND)
    r = check_async(one_shot, robots=k, options=options)
    caught = r.violations.get("one-at-the-dock") is not None
    verdict = "caught: one-at-the-dock" if caught else "NOT CAUGHT"
    return f"one-shot charging_dock  pooled k={k}: {r.states:>7} states (bounded, {r.seconds:.1f} s)  {verdict}", caught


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
        for line, good in workers.map(_pooled_k4, K4_VARIANTS):
            print(line)
            ok &= good
        repaired, refused = _gallery_names()
        for line, good in [*map(_gallery_repair, repaired), *map(_gallery_refused, refused)]:
            print(line)
            ok &= good
        for line, good in workers.map(_gallery_async, [(n, k) for n in repaired for k in (2, 3)]):
            print(line)
            ok &= good
        for line, good in workers.map(_gallery_one_shot_dock, [2]):
            print(line)
            ok &= good
    print("verdicts as expected" if ok else "UNEXPECTED VERDICTS")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
