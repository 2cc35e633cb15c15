"""Automatic repair of a racing robot FSM with consensus (the paper's Alg. 1 and Alg. 2).

:func:`find_trigger` (Alg. 1) checks the spec under csp semantics for k = 2..K and
reads the triggering event off a counterexample.  The rule:

1. take the smallest k with an invariant violation and, at that k, the shortest
   violation counterexample (ties: the invariant declared first);
2. the *offending* robots are those in the invariant's ``of`` states in its last
   meta-state;
3. for each of them take the move by which it last entered the ``of`` states; if
   that move is an internal event, it is the robot's entering event; if it is a
   communication, the robot's last internal event before it stands in;
4. the trigger is the entering transition shared by the most offending robots
   (ties: the one fired first in the run).  It is the last event of each robot's
   *chain* (its internal events since its last communication): the events before
   it lead only into legal states, so consensus goes where the race becomes illegal
   (the paper, Sec. V, would take the first event of a chain, at a cost in
   pessimism).

Deadlocks and livelocks at that k are said to have the *same cause* when their
run passes through a meta-state that breaks the chosen invariant.  Consensus goes
on every ``X --e--> W`` with the trigger's event and target (Alg. 1 applies it
wherever the event is defined).

:func:`repair` (Alg. 2) rewrites the trigger ``X --e--> W`` into
``X --e--> consensus``, ``consensus --sync!--> W`` (the head of the queue leads),
``consensus --sync?--> awaiting_path`` (everyone else follows), and every receive
``J --path?--> D`` of the channel W sends on into ``J --sync?--> awaiting_path``
plus ``awaiting_path --path?--> D`` (the follower ends where the path led it, in
path following, not in path finding as the loose Eq. (3) has it), then
re-verifies.  A timing entry follows its transition when only the target changed
(the trigger's time is the time to reach the decision point) and is dropped when
the transition was replaced by another event: nothing is split or guessed.

When the winner's message on the path leads it to a state the broken invariant
still counts (a robot that claims a dock, announces it, then charges there), the
illegal states extend past the decision: a round that ended with the announcement
would let a robot that missed it, or restarted and forgot it, win the next round
while the winner still holds the dock.  The block then names a ``release``
(:func:`_release`): the channel the winner sends on when it leaves and the
followers wait for where the path led them.  The round is held until the winner
sends it (:mod:`swarmrt.core.consensus`, held rounds), and repair refuses, naming the
states, where no such message exists, where the winner could claim or join a round
again before sending it, or where the release leads back into the illegal states.

:func:`to_yaml` writes a spec back as a document :func:`~swarmrt.core.spec.parse_spec`
loads to an equal spec, and :func:`corrected_equations` prints the repaired robot
in the paper's names.

Everything here is pure: no printing, no file I/O.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

from swarmrt.core.errors import SpecError
from swarmrt.core.spec import Spec, SpecWarning, parse_spec
from swarmrt.verify._repair_rewrite import _rewrite
from swarmrt.verify._repair_trigger import (
    DEFAULT_ROBOTS,
    RepairError,
    TriggerReport,
    _robot_range,
    _trigger_from,
    find_trigger,
)
from swarmrt.verify._repair_yaml import PAPER_CHANNELS, PAPER_EVENTS, PAPER_PROCESSES, corrected_equations, to_yaml
from swarmrt.verify.checker import CheckResult, check

__all__ = [
    "DEFAULT_ROBOTS",
    "PAPER_CHANNELS",
    "PAPER_EVENTS",
    "PAPER_PROCESSES",
    "RepairError",
    "RepairResult",
    "Row",
    "TriggerReport",
    "corrected_equations",
    "find_trigger",
    "repair",
    "to_yaml",
]


@dataclass(frozen=True)
class Row:
    """The verdicts of one k."""

    k: int  # the number of robots
    states: int  # meta-states the check stored (with symmetry reduction)
    failed: tuple[str, ...]  # names of the failing verdicts, e.g. "deadlock", "violation:one-path-finder"

    @property
    def clean(self) -> bool:
        """No verdict failed at this k."""
        return not self.failed

    @classmethod
    def of(cls, result: CheckResult) -> Row:
        """The row of a check's result."""
        return cls(result.robots, result.states, tuple(n for n, bad in result.verdicts().items() if bad))


@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair` did: the corrected spec, the trigger it chose, and the verdicts per k before and after."""

    spec: Spec  # the corrected spec, or the input when nothing needed repair
    original: Spec  # the input
    changed: bool  # whether consensus was inserted (False: the input passed every check)
    message: str  # the outcome in one sentence
    trigger: TriggerReport | None  # what Alg. 1 found (None when nothing needed repair)
    before: tuple[Row, ...]  # the input's verdicts, k = 2..K
    after: tuple[Row, ...]  # the corrected spec's verdicts, k = 2..K (the input's when unchanged)
    notes: tuple[str, ...] = ()  # what happened to timing entries and the like

    @property
    def clean(self) -> bool:
        """The spec returned passes every check for every k."""
        return all(r.clean for r in self.after)

    def table(self) -> str:
        """Before/after per k: meta-states (with symmetry reduction) and failing verdicts."""
        head = ("k", "states before", "verdicts before", "states after", "verdicts after")
        body = [
            (str(b.k), str(b.states), ", ".join(b.failed) or "clean", str(a.states), ", ".join(a.failed) or "clean")
            for b, a in zip(self.before, self.after, strict=True)
        ]
        widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
        right = (True, True, False, True, False)

        def line(cells: Sequence[str]) -> str:
            parts = [c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells, widths, right, strict=True)]
            return "  ".join(parts).rstrip()

        return "\n".join([line(head), *(line(r) for r in body)]) + "\n"


def repair(spec: Spec, max_robots: int = DEFAULT_ROBOTS) -> RepairResult:
    """Alg. 2: insert consensus on the trigger of Alg. 1 and re-verify for k = 2..``max_robots``."""
    ks = _robot_range(max_robots)
    results = [check(spec, robots=k, symmetry=True) for k in ks]
    before = tuple(Row.of(r) for r in results)
    if all(r.clean for r in results):
        message = (
            f"{spec.name} passes every check for k=2..{max_robots}: nothing to repair, the spec is returned unchanged"
        )
        return RepairResult(spec, spec, False, message, None, before, before)
    if spec.consensus is not None:
        bad = next(r for r in before if not r.clean)
        raise RepairError(
            f"{spec.source}: {spec.name} already has a consensus block (on {spec.consensus.trigger!r}) and still "
            f"fails at k={bad.k} ({', '.join(bad.failed)}); a spec carries one consensus block, so repair "
            "cannot add another"
        )
    report = _trigger_from(spec, results)
    if report is None:
        bad = next(r for r in before if not r.clean)
        raise RepairError(
            f"{spec.source}: {spec.name} fails at k={bad.k} ({', '.join(bad.failed)}) but breaks no invariant "
            f"for k=2..{max_robots}; consensus repairs races into illegal states, and there is none to repair"
        )
    fixed, notes = _rewrite(spec, report)
    fixed = _reload(fixed)
    after = tuple(Row.of(check(fixed, robots=k, symmetry=True)) for k in ks)
    verdict = (
        f"{fixed.name} is clean for k=2..{max_robots}"
        if all(r.clean for r in after)
        else f"{fixed.name} still fails at k={', '.join(str(r.k) for r in after if not r.clean)}"
    )
    message = f"{spec.name}: consensus inserted on {report.event} ({report.describe()}); {verdict}"
    return RepairResult(fixed, spec, True, message, report, before, after, notes)


def _reload(spec: Spec) -> Spec:
    """The spec as :func:`parse_spec` reads what :func:`to_yaml` writes: validated, and exactly what is saved."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SpecWarning)  # unreachable states were reported when the input loaded
        try:
            return parse_spec(to_yaml(spec), file=spec.source)
        except SpecError as exc:  # pragma: no cover - a bug in the rewrite, not a user mistake
            raise AssertionError(f"repair produced an invalid spec: {exc}") from exc
