"""The paper's three empirical claims, judged from the incidences we measured.

The paper (Results and Discussion) claims that

1. the flawed design reaches illegal meta-states on both substrates;
2. it does so more often on the physical substrate than in simulation;
3. the corrected design never does.

Evidence comes from several *sources*, each a count of trials (runs or
episodes) with an illegal meta-state per design x substrate: the race
``model`` (:mod:`swarmrt.lab.race`), the ``abstract`` environment in the
simulator (as shipped, and ``calibrated`` from the world), ``live`` swarms of real processes (abstract environment), the
pymunk ``world`` in the simulator (the mission itself) and ``world-live``
swarms of real processes with a world server.  The checker's verdicts (the flawed design
violates ``one-path-finder``; the corrected one is clean) are what the method
guarantees and are judged as claims 1 and 3 of the ``checker`` source.

:func:`judge` is pure: per claim and per source it says ``holds``, ``does not
hold`` or ``not shown``, by rules fixed here, before any number is seen:

* claim 1 holds in a source where the flawed design had an illegal trial on
  both substrates; with none on a substrate it is *not shown* there (absence in
  n trials is not proof of absence);
* claim 2 holds where physical's Wilson 95 % interval lies wholly above
  simulation's, does not hold where it lies wholly below (reversed), and is not
  shown where they overlap;
* claim 3 holds where the corrected design had no illegal trial on either
  substrate (with trials on both), does not hold where it had one.

The claims are empirical, so only measurements decide them: the ``checker`` and
the ``model`` are printed beside them as what was predicted, never as evidence
that a claim holds.  Overall, a claim does not hold if any measurement
contradicts it; otherwise it holds if some measurement shows it, and the
verdict names the measurements that do and those that do not (and the
predictions that agree); otherwise it is not shown.  :func:`render` prints the lines that
``swarmrt paper`` shows; the word "as in the paper" is only ever printed for a
claim that holds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from swarmrt.lab.stats import wilson

__all__ = ["CLAIMS", "Cell", "ClaimVerdict", "Verdict", "judge", "render", "summary_line"]

SOURCES = ("checker", "model", "abstract", "calibrated", "live", "world", "world-live")  # from the method to the robots
PREDICTIONS = ("checker", "model")  # what the method and the race model predict; the rest are measurements
SUBSTRATES = ("simulation", "physical")

CLAIMS = {
    1: "the flawed design reaches illegal meta-states on both substrates",
    2: "it does so more often on the physical substrate than in simulation",
    3: "the corrected design never does",
}


class Verdict(Enum):
    """What the evidence says of a claim, overall or from one source."""

    HOLDS = "holds"
    FAILS = "does not hold"
    NOT_SHOWN = "not shown"


@dataclass(frozen=True)
class Cell:
    """Trials with an illegal meta-state out of ``n``, for one source x design x substrate."""

    source: str
    design: str  # "flawed" or "corrected"
    substrate: str
    hits: int  # trials with an illegal meta-state
    n: int
    unit: str = "runs"  # what a trial is: "runs", "episodes", "k" (checker)

    def __post_init__(self) -> None:
        if not 0 <= self.hits <= self.n:
            raise ValueError(f"Cell: expected 0 <= hits <= n, found hits={self.hits!r}, n={self.n!r}")
        if self.design not in ("flawed", "corrected"):
            raise ValueError(f"Cell.design: expected 'flawed' or 'corrected', found {self.design!r}")

    @property
    def interval(self) -> tuple[float, float, float]:
        """``(share, low, high)``: ``hits / n`` and its Wilson 95 % interval, which claim 2 compares."""
        return wilson(self.hits, self.n)

    def text(self) -> str:
        """This cell as evidence: the count and its interval (for the checker, whether it is reachable at all)."""
        if self.source == "checker":
            found = "an illegal meta-state is reachable" if self.hits else "no illegal meta-state is reachable"
            return f"every interleaving, so every substrate's timing: {found}"
        p, lo, hi = self.interval
        share = f"{100 * p:.1f} %, CI {100 * lo:.1f}-{100 * hi:.1f} %"
        return f"{self.substrate} {self.hits}/{self.n} {self.unit} ({share})"


@dataclass(frozen=True)
class SourceVerdict:
    """What one source says of one claim."""

    source: str  # one of SOURCES
    verdict: Verdict  # by the claim's rule, applied to this source's cells
    evidence: str  # its cells' counts and intervals, the line printed under the claim


@dataclass(frozen=True)
class ClaimVerdict:
    """One claim's overall verdict, from the measurements, and each source's verdict behind it."""

    claim: int  # 1, 2 or 3: the key in CLAIMS
    text: str  # the claim as the paper words it
    verdict: Verdict  # overall: decided by the measurements only, never by the predictions
    sources: tuple[SourceVerdict, ...]  # sources with data on both substrates, in SOURCES order (claim 2: no checker)

    def _measured(self, verdict: Verdict) -> tuple[str, ...]:
        return tuple(s.source for s in self.sources if s.verdict is verdict and s.source not in PREDICTIONS)

    @property
    def showing(self) -> tuple[str, ...]:
        """The measurements that show the claim."""
        return self._measured(Verdict.HOLDS)

    @property
    def contradicting(self) -> tuple[str, ...]:
        """The measurements that contradict the claim; any one of them makes it not hold."""
        return self._measured(Verdict.FAILS)

    @property
    def silent(self) -> tuple[str, ...]:
        """The measurements that neither show nor contradict the claim."""
        return self._measured(Verdict.NOT_SHOWN)

    @property
    def predicting(self) -> tuple[str, ...]:
        """The predictions (checker, model) that agree with the claim."""
        return tuple(s.source for s in self.sources if s.verdict is Verdict.HOLDS and s.source in PREDICTIONS)


def _cells(cells: Sequence[Cell], source: str, design: str) -> dict[str, Cell]:
    return {c.substrate: c for c in cells if c.source == source and c.design == design and c.n > 0}


def _claim1(by: dict[str, Cell]) -> Verdict:
    return Verdict.HOLDS if all(by[s].hits > 0 for s in SUBSTRATES) else Verdict.NOT_SHOWN


def _claim2(by: dict[str, Cell]) -> Verdict:
    _, sim_lo, sim_hi = by["simulation"].interval
    _, phys_lo, phys_hi = by["physical"].interval
    if phys_lo > sim_hi:
        return Verdict.HOLDS
    if phys_hi < sim_lo:
        return Verdict.FAILS
    return Verdict.NOT_SHOWN


def _claim3(by: dict[str, Cell]) -> Verdict:
    return Verdict.FAILS if any(by[s].hits > 0 for s in SUBSTRATES) else Verdict.HOLDS


def judge(cells: Sequence[Cell]) -> tuple[ClaimVerdict, ...]:
    """Per claim, per source with data on both substrates, the verdict and its evidence line; then overall."""
    out = []
    for claim, rule, design in ((1, _claim1, "flawed"), (2, _claim2, "flawed"), (3, _claim3, "corrected")):
        per: list[SourceVerdict] = []
        for source in SOURCES:
            if claim == 2 and source == "checker":
                continue  # the checker says whether, never how often
            by = _cells(cells, source, design)
            if not all(s in by for s in SUBSTRATES):
                continue
            texts = [by["simulation"].text()] if source == "checker" else [by[s].text() for s in SUBSTRATES]
            evidence = "; ".join(texts)
            per.append(SourceVerdict(source, rule(by), evidence))
        measured = [s for s in per if s.source not in PREDICTIONS]
        if any(s.verdict is Verdict.FAILS for s in measured):
            overall = Verdict.FAILS
        elif any(s.verdict is Verdict.HOLDS for s in measured):
            overall = Verdict.HOLDS
        else:
            overall = Verdict.NOT_SHOWN
        out.append(ClaimVerdict(claim, CLAIMS[claim], overall, tuple(per)))
    return tuple(out)


def _names(sources: Sequence[str]) -> str:
    return ", ".join(sources)


def render(verdicts: Sequence[ClaimVerdict]) -> list[str]:
    """The lines ``swarmrt paper`` prints: each claim, its verdict, and one evidence line per source."""
    lines = []
    for v in verdicts:
        notes = []
        if v.verdict is Verdict.HOLDS:
            notes.append(f"shown by: {_names(v.showing)}")
            if v.silent:
                notes.append(f"not shown by: {_names(v.silent)}")
        elif v.verdict is Verdict.FAILS:
            notes.append(f"contradicted by: {_names(v.contradicting)}")
        if v.predicting:
            notes.append(f"predicted by: {_names(v.predicting)}")
        head = f"claim {v.claim}, {v.text}: {v.verdict.value}"
        lines.append(head + (f" ({'; '.join(notes)})" if notes else ""))
        for s in v.sources:
            kind = "predicts" if s.source in PREDICTIONS else "measured"
            lines.append(f"   {s.source:<10} {kind:<8} {s.verdict.value:<13} {s.evidence}")
        if not v.sources:
            lines.append("   (no source measured both substrates)")
    return lines


def summary_line(verdicts: Sequence[ClaimVerdict]) -> str:
    """One sentence: which claims are as in the paper, which are not, which were not shown."""
    held = [str(v.claim) for v in verdicts if v.verdict is Verdict.HOLDS]
    failed = [str(v.claim) for v in verdicts if v.verdict is Verdict.FAILS]
    silent = [str(v.claim) for v in verdicts if v.verdict is Verdict.NOT_SHOWN]
    parts = []
    if held:
        parts.append(f"claim{'s' if len(held) > 1 else ''} {' and '.join(held)} as in the paper")
    if failed:
        parts.append(f"claim{'s' if len(failed) > 1 else ''} {' and '.join(failed)} not as in the paper")
    if silent:
        parts.append(f"claim{'s' if len(silent) > 1 else ''} {' and '.join(silent)} not shown by these runs")
    return "; ".join(parts)
