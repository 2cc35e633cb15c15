"""What repair verified about the design it wrote, check by check, before it calls it correct.

Repair (:mod:`swarmrt.verify.repair`) re-checks its output under csp semantics, where a
broadcast waits for every robot: a consensus round there cannot start while the
last winner is still in its critical section.  The real consensus code decides
with a majority, so a design can be clean under csp and still break its
invariant when the robots run (a robot that keeps a dock past the decision, then
a crash, and a second round elects a second robot).  So :func:`certify` runs,
on the repaired spec:

1. csp semantics for k = 2..K, each a complete search;
2. csp semantics for every k, by the cutoff arguments of :mod:`swarmrt.verify.cutoff`
   (livelock is never settled beyond the exact searches, and says so);
3. async semantics with the real consensus :class:`~swarmrt.core.consensus.Core`,
   message pools (loss, duplication, reordering), one crash and one
   partition: k = 2 as a complete search (up to a cap that makes it bounded and
   says so), k = 3 bounded by a stated budget of states.

Each check is one :class:`Verified` row carrying exactly what ran: semantics,
robots, faults, complete or bounded, states, seconds and verdict.  A check that
did not run is a row that says so and why (``--quick``; an earlier check
already failed), never a verdict.  A bounded search that found nothing says "no
violation within N states", never "clean"; a pooled search judges safety only
and says "safe", not "clean".  :meth:`Certificate.failures` hands back the
failing checks with their :class:`~swarmrt.verify.checker.CheckResult` so the caller
can print the counterexample with the usual timeline renderers.

Pure apart from the searches it runs: no printing, no files; the clock is
injected.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from swarmrt.core.spec import Spec
from swarmrt.verify.asynccheck import check_async
from swarmrt.verify.asyncsem import AsyncOptions
from swarmrt.verify.checker import CheckResult, check
from swarmrt.verify.cutoff import cutoff
from swarmrt.verify.progress import Progress

__all__ = [
    "ASYNC_OPTIONS",
    "COMPLETE_CAP",
    "DEFAULT_MAX_STATES",
    "Certificate",
    "Search",
    "Verified",
    "certify",
]

# The k=3 budget: on a lightly loaded 2-core machine the paper's corrected design stores about 1,000 states a
# second there (20,000 in 20 s) and its complete k=2 search takes 39 s, so the two together fit about a minute.
DEFAULT_MAX_STATES = 20_000
# k=2 runs to the end, but not for ever: a design whose k=2 graph is larger than this is reported bounded.
COMPLETE_CAP = 400_000
# The faults of `swarmrt check SPEC --semantics async --pool --crash 1 --partition 1 --rounds 1`.
ASYNC_OPTIONS = AsyncOptions(pool=True, crash=1, partition=1, rounds=1)
ASYNC_FAULTS = "pools (loss, dup, reorder), 1 crash, 1 partition, 1 round"

ProgressFor = Callable[[str], Progress | None]  # a progress hook for the search with this label, or None


class Search(enum.Enum):
    """How far a check went: to the end, to a budget, by an argument, or not at all."""

    COMPLETE = "complete"
    BOUNDED = "bounded"
    ARGUMENT = "cutoff argument"
    NOT_RUN = "not run"


@dataclass(frozen=True)
class Verified:
    """One check: what ran, how far, and what it found."""

    semantics: str  # "csp" or "async"
    robots: str  # "2", "3", "every k"
    faults: str  # "none", or what the async search let the network and robots do
    search: Search  # how far it went
    states: int = 0  # states it stored
    seconds: float = 0.0  # wall time it took
    failed: tuple[str, ...] = ()  # failing verdicts, e.g. "violation:one-at-the-dock"
    liveness: bool = True  # whether deadlock and livelock were judged (not with message pools)
    budget: int = 0  # the state budget that cut a bounded search
    note: str = ""  # an argument's statement, or why a check was not run
    cut: str = ""  # a bounded search: the bounds of the semantics that cut it (besides the state budget)
    result: CheckResult | None = field(default=None, compare=False, repr=False)  # for the counterexample

    def __post_init__(self) -> None:
        if self.search is Search.NOT_RUN and (self.failed or self.states):
            raise ValueError("a check that did not run has no states and no verdicts")
        if self.search is Search.BOUNDED and self.budget <= 0:
            raise ValueError("a bounded search names the budget that cut it")

    @property
    def ran(self) -> bool:
        """Whether the check ran at all."""
        return self.search is not Search.NOT_RUN

    @property
    def ok(self) -> bool:
        """Ran and found nothing (a bounded search included: within its budget)."""
        return self.ran and not self.failed

    def verdict(self) -> str:
        """What the table says it found: never "clean" for a search that did not reach its end."""
        if not self.ran:
            return f"not run: {self.note}"
        if self.failed:
            return "FAILS: " + ", ".join(self.failed)
        if self.search is Search.BOUNDED and self.cut:
            return f"no violation within the bounds ({self.cut})"
        if self.search is Search.BOUNDED:
            return f"no violation within {self.budget:,} states"
        if self.search is Search.ARGUMENT:
            return self.note
        return "clean" if self.liveness else "safe (deadlock and livelock not judged with message pools)"


@dataclass(frozen=True)
class Certificate:
    """Every check :func:`certify` ran, or did not run, on one spec."""

    name: str  # the spec's name
    rows: tuple[Verified, ...]  # one per check, in the order they ran

    @property
    def failed(self) -> bool:
        """Whether any check found a failing verdict."""
        return any(r.failed for r in self.rows)

    def failures(self) -> tuple[Verified, ...]:
        """The checks that failed, with their results for the counterexamples."""
        return tuple(r for r in self.rows if r.failed)

    def table(self) -> str:
        """The table of exactly what was verified, one row per check."""
        head = ("semantics", "k", "faults", "search", "states", "seconds", "verdict")
        body = [
            (
                r.semantics,
                r.robots,
                r.faults,
                r.search.value,
                f"{r.states:,}" if r.ran else "-",
                f"{r.seconds:.1f}" if r.ran else "-",
                r.verdict(),
            )
            for r in self.rows
        ]
        widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]
        right = (False, False, False, False, True, True, False)

        def line(cells: Sequence[str]) -> str:
            parts = [c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells, widths, right, strict=True)]
            return "  ".join(parts).rstrip()

        return "\n".join([line(head), *(line(b) for b in body)]) + "\n"

    def summary(self) -> str:
        """One sentence that claims no more than the rows hold."""
        if self.failed:
            bad = self.failures()[0]
            return (
                f"{self.name} is NOT verified: under {bad.semantics} semantics, {_k(bad)} "
                f"({'no faults' if bad.faults == 'none' else bad.faults}), it fails {', '.join(bad.failed)}"
            )
        parts: list[str] = []
        clean = [
            r
            for r in self.rows
            if r.semantics == "csp" and r.search is Search.COMPLETE and r.liveness and r.robots.isdigit()
        ]
        if clean:
            parts.append(f"clean under csp semantics for k={_span([r.robots for r in clean])}")
        searched: dict[tuple[str, str], list[str]] = {}
        for r in self.rows:
            if r in clean:
                continue
            if r.search is Search.ARGUMENT:
                parts.append(f"under {r.semantics} semantics: {r.note}")
            elif not r.ran:
                parts.append(f"{r.semantics} semantics at {_k(r)} not checked ({r.note})")
            else:
                searched.setdefault((r.semantics, r.faults), []).append(_found(r))
        for (semantics, faults), found in searched.items():
            under = f"under {semantics} semantics" + ("" if faults == "none" else f" with {faults}")
            parts.append(f"{under}: {', '.join(found)}")
        return f"verified: {self.name}: " + "; ".join(parts)


def _found(r: Verified) -> str:
    if r.search is Search.BOUNDED and r.cut:
        return f"no violation at {_k(r)} within the bounds of the search ({r.cut})"
    if r.search is Search.BOUNDED:
        return f"no violation within {r.budget:,} states at {_k(r)} (a bounded search)"
    if r.liveness:
        return f"clean at {_k(r)} (a complete search)"
    return f"safe at {_k(r)} (a complete search; deadlock and livelock not judged with message pools)"


def _span(ks: Sequence[str]) -> str:
    nums = [int(k) for k in ks]
    if nums == list(range(nums[0], nums[0] + len(nums))) and len(nums) > 1:
        return f"{nums[0]}..{nums[-1]}"
    return ", ".join(ks)


def _k(row: Verified) -> str:
    return f"k={row.robots}" if row.robots.isdigit() else row.robots


def _csp_row(spec: Spec, k: int, clock: Callable[[], float], progress: Progress | None = None) -> Verified:
    start = clock()
    result = check(spec, robots=k, symmetry=True, progress=progress)
    failed = tuple(n for n, bad in result.verdicts().items() if bad)
    return Verified("csp", str(k), "none", Search.COMPLETE, result.states, clock() - start, failed, result=result)


def _none_of(verdict: str) -> str:
    """A clean verdict in words: "no deadlock", "no violation of one-path-finder", "no livelock"."""
    kind, _, name = verdict.partition(":")
    return f"no violation of {name}" if kind == "violation" else f"no {kind}"


def _cutoff_row(spec: Spec, upto: int, clock: Callable[[], float]) -> Verified:
    start = clock()
    cut = cutoff(spec, exact_up_to=upto)
    seconds = clock() - start
    bad = [v for v in cut.verdicts if not v.statement.startswith("holds")]
    failed = tuple(v.verdict for v in bad)
    everywhere = [v.verdict for v in cut.verdicts if v.all_k and v.statement.startswith("holds")]
    only = [v.verdict for v in cut.verdicts if not v.all_k and v.statement.startswith("holds")]
    if bad:  # no timeline to show for an argument: its statements and reasons are the evidence
        note = "; ".join(f"{v.verdict} {v.statement} ({v.reason})" for v in bad)
    else:
        note = f"{' and '.join(_none_of(v) for v in everywhere) or 'nothing settled'}, for every k"
        if only:
            note += f"; {' and '.join(_none_of(v) for v in only)} for k <= {cut.exact_up_to} (not settled beyond)"
    return Verified(
        "csp",
        "every k",
        f"none (counter abstraction, c={cut.bound})",
        Search.ARGUMENT,
        cut.abstract_states,
        seconds,
        failed,
        note=note,
    )


def _async_row(spec: Spec, k: int, budget: int, clock: Callable[[], float], progress: Progress | None) -> Verified:
    options = dataclasses.replace(ASYNC_OPTIONS, max_states=budget)
    start = clock()
    result = check_async(spec, robots=k, options=options, progress=progress)
    seconds = clock() - start
    failed = tuple(n for n, bad in result.verdicts().items() if bad)
    # what the search reached decides the row, not what was asked: a graph it finished but whose runs a bound of
    # the semantics cut (max_lag, channel_bound) is bounded too, and says by what
    pruned = dict(result.extra.get("pruned", {}))
    cut = ", ".join(f"{why} cut {n:,} step(s)" for why, n in sorted(pruned.items()))
    if cut and result.extra.get("complete"):
        cut = f"all {result.states:,} states within them; {cut}"
    done = bool(result.extra.get("complete")) and not pruned
    return Verified(
        "async",
        str(k),
        ASYNC_FAULTS,
        Search.COMPLETE if done else Search.BOUNDED,
        result.states,
        seconds,
        failed,
        liveness=bool(result.extra.get("liveness_judged")),
        budget=0 if done else budget,
        result=result,
        cut=cut,
    )


def certify(
    spec: Spec,
    *,
    max_robots: int = 6,
    max_states: int = DEFAULT_MAX_STATES,
    quick: bool = False,
    complete_cap: int = COMPLETE_CAP,
    clock: Callable[[], float] = time.perf_counter,
    progress: ProgressFor | None = None,
) -> Certificate:
    """Check ``spec`` under csp for k = 2..``max_robots`` and every k, then (unless ``quick``) under async faults.

    A later check runs only when the earlier ones found nothing: a failure is
    reported with its counterexample at once, and the rest say they were not run.
    """
    if max_robots < 2 or max_states < 1 or complete_cap < 1:
        raise ValueError(f"certify: expected max_robots >= 2 and positive budgets, found {max_robots}, {max_states}")
    rows: list[Verified] = [
        _csp_row(spec, k, clock, progress(f"csp k={k}") if progress is not None else None)
        for k in range(2, max_robots + 1)
    ]
    if any(r.failed for r in rows):
        rows.append(
            Verified("csp", "every k", "none", Search.NOT_RUN, note=f"it already fails for some k <= {max_robots}")
        )
    else:
        rows.append(_cutoff_row(spec, max_robots, clock))
    for k, budget in ((2, complete_cap), (3, max_states)):
        if quick:
            rows.append(Verified("async", str(k), ASYNC_FAULTS, Search.NOT_RUN, note="--quick skips async semantics"))
        elif any(r.failed for r in rows):
            first = next(r for r in rows if r.failed)
            why = f"{first.semantics} k={first.robots} already fails"
            rows.append(Verified("async", str(k), ASYNC_FAULTS, Search.NOT_RUN, note=why))
        else:
            hook = progress(f"async k={k}") if progress is not None else None
            rows.append(_async_row(spec, k, budget, clock, hook))
    return Certificate(spec.name, tuple(rows))
