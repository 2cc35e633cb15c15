"""Verdicts for every number of robots, where an argument settles them.

Three sound arguments, each reported with its reason:

* **Upward closure of a violation.**  A counterexample at k0 robots that uses no
  broadcast step stays a valid run for every k >= k0: the extra robots stay in
  the initial state, event and unicast steps do not need them, and invariant
  counts can only grow.  So the invariant fails for every k >= k0.
* **A jam every robot walks into alone.**  If each robot reaches a state s by
  its own events, and s has no event and no send that another robot in s could
  receive, then all k robots can go to s one after another and stop there: a
  deadlock for every k >= 2.
* **Parametric counter abstraction.**  Counting robots per local state only up
  to c (``c+1`` standing for "more than c") gives one finite system whose
  reachable states cover those of every swarm with more than c robots.  With
  c >= every invariant's bound and c >= 1, an abstract state violates an
  invariant, or is a deadlock, exactly when every swarm it stands for does.  So
  if no reachable abstract state is bad, and the swarms of 1..c robots checked
  exactly are clean, the verdict holds for every k.

What none of them settles (livelock always, and a failure the abstraction
finds but no small swarm shows) is reported as checked only up to the largest k
searched exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from swarmrt.core.spec import Action, ChannelKind, Spec
from swarmrt.verify.checker import check, explore, violates
from swarmrt.verify.semantics import CountingSystem

__all__ = ["CutoffResult", "cutoff"]


@dataclass(frozen=True)
class Settled:
    """What is known of one verdict across swarm sizes, and the argument for it."""

    verdict: str  # "deadlock", "violation:NAME" or "livelock"
    statement: str  # "holds for every k", "fails for every k >= 2", "checked for k <= 6"
    reason: str  # the argument, in one sentence
    all_k: bool  # True when the statement covers every k


@dataclass(frozen=True)
class CutoffResult:
    """Each verdict of a design for every swarm size, as far as the arguments of this module settle it."""

    bound: int  # c of the abstraction
    abstract_states: int  # reachable states of the abstraction
    exact_up_to: int  # swarms of 1..this many robots were checked exactly
    verdicts: tuple[Settled, ...]  # deadlock, each invariant's violation, livelock

    @property
    def summary(self) -> str:
        """One line: each verdict and its statement, e.g. ``deadlock holds for every k (none); ...``."""
        return "; ".join(f"{v.verdict} {v.statement}" for v in self.verdicts)

    def to_json(self) -> dict[str, Any]:
        """The result for ``swarmrt check --json`` (under ``cutoff``)."""
        return {
            "bound": self.bound,
            "abstract_states": self.abstract_states,
            "exact_up_to": self.exact_up_to,
            "summary": self.summary,
            "verdicts": {
                v.verdict: {"statement": v.statement, "reason": v.reason, "all_k": v.all_k} for v in self.verdicts
            },
        }


def cutoff(spec: Spec, *, exact_up_to: int = 6) -> CutoffResult:
    """Settle each verdict of ``spec`` for every k where an argument allows, else say up to which k it is checked.

    Swarms of 1..``exact_up_to`` robots (at least c+1, c being the largest invariant bound and at
    least 1) are checked exactly, then the abstraction that counts up to c.
    """
    c = max([1, *(inv.at_most for inv in spec.invariants)])
    upto = max(exact_up_to, c + 1)
    exact = {k: check(spec, robots=k, symmetry=True) for k in range(1, upto + 1)}
    system = CountingSystem(spec, c + 1, saturate=c)
    graph = explore(system)
    index = system.index

    verdicts: list[Settled] = []
    abstract_deadlock = any(not out for out in graph.succ)
    small = [k for k in range(1, c + 1) if exact[k].deadlock is not None]
    if not abstract_deadlock and not small:
        verdicts.append(
            Settled(
                "deadlock",
                "holds for every k (none)",
                f"no deadlock for k <= {c}, none in the abstraction of k > {c}",
                True,
            )
        )
    else:
        stuck = _jammed_state(spec)
        found = [k for k in exact if exact[k].deadlock is not None]
        if stuck is not None and all(k in found for k in range(2, upto + 1)):
            verdicts.append(
                Settled(
                    "deadlock",
                    "fails for every k >= 2" + (" (and k = 1)" if 1 in found else ""),
                    f"every robot reaches {stuck!r} by its own events, and a swarm all in {stuck!r} cannot move",
                    True,
                )
            )
        else:
            verdicts.append(_checked("deadlock", found, upto))

    for inv in spec.invariants:
        name = f"violation:{inv.name}"
        bad_abstract = any(violates(inv, m, index) for m in graph.order)
        small = [k for k in range(1, c + 1) if exact[k].violations[inv.name] is not None]
        if not bad_abstract and not small:
            verdicts.append(
                Settled(name, "holds for every k", f"holds for k <= {c}, and in the abstraction of k > {c}", True)
            )
            continue
        upward = next((k for k in sorted(exact) if _no_broadcast(spec, exact[k], inv.name)), None)
        if upward is not None and all(exact[k].violations[inv.name] is not None for k in exact if k >= upward):
            below = [k for k in exact if k < upward and exact[k].violations[inv.name] is not None]
            suffix = f" (and k in {below})" if below else ""
            verdicts.append(
                Settled(
                    name,
                    f"fails for every k >= {upward}{suffix}",
                    f"the counterexample at k={upward} uses no broadcast, so extra idle robots cannot block it",
                    True,
                )
            )
        else:
            found = [k for k in exact if exact[k].violations[inv.name] is not None]
            verdicts.append(_checked(name, found, upto))

    found = [k for k in exact if exact[k].livelock is not None]
    verdicts.append(_checked("livelock", found, upto))
    return CutoffResult(bound=c, abstract_states=len(graph.order), exact_up_to=upto, verdicts=tuple(verdicts))


def _jammed_state(spec: Spec) -> str | None:
    """A state every robot reaches alone by events and where k >= 2 robots together are stuck."""
    reach = {spec.initial}
    frontier = [spec.initial]
    while frontier:
        state = frontier.pop()
        for t in spec.outgoing(state):
            if t.action is Action.EVENT and t.dst not in reach:
                reach.add(t.dst)
                frontier.append(t.dst)
    for state in spec.states:
        if state not in reach:
            continue
        out = spec.outgoing(state)
        if any(t.action is Action.EVENT for t in out):
            continue
        receives = {t.label for t in out if t.action is Action.RECEIVE}
        if all(t.label not in receives for t in out if t.action is Action.SEND):
            return state
    return None


def _checked(verdict: str, found: list[int], upto: int) -> Settled:
    what = f"fails for k in {found}" if found else "holds"
    return Settled(verdict, f"{what}, checked for k <= {upto} only", "no argument covers larger k", False)


def _no_broadcast(spec: Spec, result: Any, name: str) -> bool:
    cx = result.violations.get(name)
    if cx is None:
        return False
    # events never share a name with a channel, so a step labelled by a broadcast
    # channel is a broadcast send
    return all(spec.channels.get(step.label) is not ChannelKind.BROADCAST for step, _ in cx.steps)
