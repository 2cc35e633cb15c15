"""Alg. 1: the triggering event, read off the shortest counterexample of an invariant.

:func:`find_trigger` checks a spec under csp semantics for k = 2..K and applies the
rule of :mod:`swarmrt.verify.repair` to the first violation; :class:`TriggerReport` is
what it found and why.  :class:`RepairError` is raised, here and by the rewrite, where
a spec fails in a way consensus on one event cannot repair.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.spec import Action, Invariant, Spec, Transition
from swarmrt.verify.checker import CheckResult, Counterexample, check, violates
from swarmrt.verify.semantics import Meta

__all__ = ["DEFAULT_ROBOTS", "RepairError", "TriggerReport", "find_trigger"]

DEFAULT_ROBOTS = 6


class RepairError(SwarmError):
    """The spec fails, but not in a way consensus on one event can repair."""


@dataclass(frozen=True)
class TriggerReport:
    """The triggering event found by Alg. 1 and why it was chosen."""

    event: str
    transitions: tuple[Transition, ...]  # every X --event--> W that repair rewrites
    k: int  # the smallest number of robots at which the race shows
    invariant: str  # the invariant the race breaks
    robots: tuple[int, ...]  # the offending robots of the counterexample that fired the trigger
    chain: tuple[str, ...]  # internal events of a chosen robot since its last communication
    reason: str  # why this event, in sentences (what ``swarmrt repair`` prints)
    counterexample: Counterexample  # the shortest violation the trigger was read off
    same_cause: tuple[str, ...] = ()  # other verdicts at k whose run goes through the same illegal states

    def describe(self) -> str:
        """The transitions repair rewrites, as ``src -> dst``, comma-separated."""
        return ", ".join(f"{t.src} -> {t.dst}" for t in self.transitions)


def _robot_range(max_robots: int) -> range:
    if isinstance(max_robots, bool) or not isinstance(max_robots, int) or max_robots < 2:
        raise UsageError(f"expected a largest number of robots K >= 2 (a race needs two robots), found {max_robots!r}")
    return range(2, max_robots + 1)


@dataclass(frozen=True)
class _Entry:
    """How one offending robot got into the invariant's states."""

    robot: int
    step: int  # index of the entering step in the counterexample, -1 if it was there from the start
    move: Transition | None  # the entering move
    candidate: Transition | None  # the internal event that stands for it
    fired_at: int  # step index of the candidate
    chain: tuple[str, ...]


def _entries(cx: Counterexample, inv: Invariant) -> list[_Entry]:
    of = set(inv.of)
    final = cx.named(cx.final())
    out: list[_Entry] = []
    for r in (r for r, s in enumerate(final) if s in of):
        mine = [(i, mv.transition) for i, (step, _) in enumerate(cx.steps) for mv in step.moves if mv.robot == r]
        enter = next(
            (n for n in range(len(mine) - 1, -1, -1) if mine[n][1].src not in of and mine[n][1].dst in of), None
        )
        if enter is None:
            out.append(_Entry(r, -1, None, None, -1, ()))
            continue
        step, move = mine[enter]
        last = enter if move.action is Action.EVENT else enter - 1
        start = last
        while start >= 0 and mine[start][1].action is Action.EVENT:
            start -= 1
        chain = tuple(t.label for _, t in mine[start + 1 : last + 1])
        cand = mine[last] if last > start else None
        out.append(_Entry(r, step, move, cand[1] if cand else None, cand[0] if cand else -1, chain))
    return out


def _robots(rs: Sequence[int]) -> str:
    if len(rs) == 1:
        return f"robot {rs[0]}"
    return "robots " + ", ".join(str(r) for r in rs[:-1]) + f" and {rs[-1]}"


def _states(of: Iterable[str]) -> str:
    return "{" + ", ".join(of) + "}"


def _arrow(t: Transition) -> str:
    return f"{t.src} -> {t.dst}"


@dataclass(frozen=True)
class _Finding:
    trigger: Transition
    robots: tuple[int, ...]
    chain: tuple[str, ...]
    reason: str


def _analyse(spec: Spec, inv: Invariant, cx: Counterexample, k: int) -> _Finding:
    entries = _entries(cx, inv)
    offenders = tuple(e.robot for e in entries)
    of = _states(inv.of)
    words = [
        f"At k={k} the shortest violation of {inv.name!r} ({inv.describe()}) takes {len(cx.steps)} step(s) "
        f"and ends with {_robots(offenders)} in {of}."
    ]
    counted = [e for e in entries if e.candidate is not None]
    for e in entries:
        if e.move is None:
            words.append(f"Robot {e.robot} has been in {of} since the start: it is not counted.")
        elif e.move.action is not Action.EVENT:
            via = f"{e.move.describe()} ({_arrow(e.move)})"
            if e.candidate is None:
                words.append(
                    f"Robot {e.robot} entered {of} by the communication {via} and fired no internal event "
                    "since its last communication: it is not counted."
                )
            else:
                words.append(
                    f"Robot {e.robot} entered {of} by the communication {via}; its last internal event "
                    f"before it, {e.candidate.label} ({_arrow(e.candidate)}), stands in for it."
                )
    if not counted:
        raise RepairError(
            f"{spec.source}: invariant {inv.name!r} fails at k={k}, but no robot entered {of} by an internal "
            "event, so there is no triggering event to put consensus on"
        )
    tally: dict[Transition, list[_Entry]] = {}
    for e in counted:
        assert e.candidate is not None
        tally.setdefault(e.candidate, []).append(e)
    trigger = min(tally, key=lambda t: (-len(tally[t]), min(e.fired_at for e in tally[t])))
    chosen = tally[trigger]
    by = tuple(e.robot for e in chosen)
    if len(tally) == 1:
        every = "Both" if len(chosen) == 2 else f"All {len(chosen)}" if len(chosen) > 2 else "It"
        how = f"{every} entered {of} by the internal event {trigger.label} ({_arrow(trigger)})"
        if len(chosen) > 1:
            words.append(f"{how} and were still in {of} together: {trigger.label} fired concurrently is the trigger.")
        else:
            words.append(f"{how}: {trigger.label} is the trigger.")
    else:
        kinds = "; ".join(f"{t.label} ({_arrow(t)}) by {_robots([e.robot for e in es])}" for t, es in tally.items())
        words.append(
            f"The robots entered {of} by different internal events: {kinds}. Repair chose {trigger.label}, "
            "fired by the most of them (ties go to the event fired first in the run); consensus on it alone "
            "may not be enough, and the re-verification says whether it is."
        )
    chain = chosen[0].chain
    if len(chain) > 1:
        earlier = ", ".join(dict.fromkeys(chain[:-1]))
        words.append(
            f"The violation needs the sequence {' → '.join(chain)}; repair puts consensus on its last event, "
            f"{trigger.label}, the one that enters the illegal states. The earlier event(s) ({earlier}) lead "
            "only into legal states, so consensus there (as the paper's Sec. V suggests for sequences) would "
            "only add pessimism."
        )
    return _Finding(trigger, by, chain, " ".join(words))


def _passes_through(cx: Counterexample, inv: Invariant, spec: Spec) -> bool:
    index = {s: i for i, s in enumerate(spec.states)}
    metas: list[Meta] = [cx.initial, *(m for _, m in cx.steps + cx.loop)]
    n = len(spec.states)
    for meta in metas:
        counts = [0] * n
        for s in meta[: cx.robots]:
            counts[s] += 1
        if violates(inv, tuple(counts), index):
            return True
    return False


def _trigger_from(spec: Spec, results: Sequence[CheckResult]) -> TriggerReport | None:
    for result in results:
        found = [
            (len(w.steps), n, inv, w)
            for n, inv in enumerate(spec.invariants)
            if isinstance(w := result.violations.get(inv.name), Counterexample)
        ]
        if not found:
            continue
        _, _, inv, cx = min(found, key=lambda f: (f[0], f[1]))
        k = result.robots
        finding = _analyse(spec, inv, cx, k)
        t = finding.trigger
        rewritten = tuple(
            u
            for u in spec.transitions
            if u.action is Action.EVENT and u.label == t.label and u.dst == t.dst and u.src != t.dst
        )
        words = [finding.reason]
        if len(rewritten) > 1:
            words.append(
                f"{t.label} enters {t.dst} from more than one state ({', '.join(u.src for u in rewritten)}): "
                "consensus goes on each of them (Alg. 1 applies it wherever the event is defined)."
            )
        same: list[str] = []
        for verdict, w in (("deadlock", result.deadlock), ("livelock", result.livelock)):
            if not isinstance(w, Counterexample):
                continue
            if _passes_through(w, inv, spec):
                same.append(verdict)
                words.append(f"The {verdict} at k={k} goes through a meta-state that breaks {inv.name!r}: same cause.")
            else:
                words.append(
                    f"The {verdict} at k={k} never breaks {inv.name!r}: a separate problem, which consensus on "
                    f"{t.label} may not fix."
                )
        for other in spec.invariants:
            w = result.violations.get(other.name)
            if other is inv or not isinstance(w, Counterexample):
                continue
            try:
                alt = _analyse(spec, other, w, k).trigger
            except RepairError:
                agree = "no internal event enters its states"
            else:
                agree = "the same trigger" if alt == t else f"trigger {alt.label} ({_arrow(alt)}), not chosen"
            words.append(f"{other.name!r} also fails at k={k} ({agree}).")
        return TriggerReport(
            event=t.label,
            transitions=rewritten,
            k=k,
            invariant=inv.name,
            robots=finding.robots,
            chain=finding.chain,
            reason=" ".join(words),
            counterexample=cx,
            same_cause=tuple(same),
        )
    return None


def find_trigger(spec: Spec, max_robots: int = DEFAULT_ROBOTS) -> TriggerReport | None:
    """Alg. 1: the internal event whose concurrent firing breaks an invariant, or None up to ``max_robots``."""
    results = [check(spec, robots=k, symmetry=True) for k in _robot_range(max_robots)]
    return _trigger_from(spec, results)
