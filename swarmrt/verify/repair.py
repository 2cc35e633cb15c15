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

import dataclasses
import re
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import yaml

from swarmrt.core.errors import SpecError, SwarmError, UsageError
from swarmrt.core.spec import (
    Action,
    ChannelKind,
    ConsensusBlock,
    Invariant,
    Spec,
    SpecWarning,
    Transition,
    parse_spec,
)
from swarmrt.verify.checker import CheckResult, Counterexample, check, violates
from swarmrt.verify.csp import csp_equations
from swarmrt.verify.semantics import Meta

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

DEFAULT_ROBOTS = 6

# Names of Eq. (2)/(3) of the paper, used where the spec has these states and events.
PAPER_PROCESSES = {"idle": "R", "path_finding": "P", "path_following": "F"}
PAPER_EVENTS = {"locate": "l", "detect": "d", "reject": "¬d", "transported": "t"}
PAPER_CHANNELS = {"path": "c"}


class RepairError(SwarmError):
    """The spec fails, but not in a way consensus on one event can repair."""


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TriggerReport:
    """The triggering event found by Alg. 1 and why it was chosen."""

    event: str
    transitions: tuple[Transition, ...]  # every X --event--> W that repair rewrites
    k: int  # the smallest number of robots at which the race shows
    invariant: str  # the invariant the race breaks
    robots: tuple[int, ...]  # the offending robots of the counterexample that fired the trigger
    chain: tuple[str, ...]  # internal events of a chosen robot since its last communication
    reason: str
    counterexample: Counterexample
    same_cause: tuple[str, ...] = ()  # other verdicts at k whose run goes through the same illegal states

    def describe(self) -> str:
        return ", ".join(f"{t.src} -> {t.dst}" for t in self.transitions)


@dataclass(frozen=True)
class Row:
    """The verdicts of one k."""

    k: int
    states: int
    failed: tuple[str, ...]  # names of the failing verdicts, e.g. "deadlock", "violation:one-path-finder"

    @property
    def clean(self) -> bool:
        return not self.failed

    @classmethod
    def of(cls, result: CheckResult) -> Row:
        return cls(result.robots, result.states, tuple(n for n, bad in result.verdicts().items() if bad))


@dataclass(frozen=True)
class RepairResult:
    spec: Spec  # the corrected spec, or the input when nothing needed repair
    original: Spec
    changed: bool
    message: str
    trigger: TriggerReport | None
    before: tuple[Row, ...]
    after: tuple[Row, ...]
    notes: tuple[str, ...] = ()  # what happened to timing entries and the like

    @property
    def clean(self) -> bool:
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


# --------------------------------------------------------------------------- Alg. 1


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


# --------------------------------------------------------------------------- Alg. 2


def _fresh(base: str, taken: Iterable[str]) -> str:
    used = set(taken)
    name, n = base, 2
    while name in used:
        name, n = f"{base}_{n}", n + 1
    return name


def _corrected_name(name: str) -> str:
    if name.endswith("-corrected"):
        return name
    m = re.match(r"^(.*?)[-_ ]flawed$", name)
    return f"{m.group(1)}-corrected" if m else f"{name}-corrected"


_Edge = tuple[str, Action, str, str]


def _rewrite(spec: Spec, report: TriggerReport) -> tuple[Spec, tuple[str, ...]]:
    trig = set(report.transitions)
    winner = report.transitions[0].dst
    sends = [t for t in spec.outgoing(winner) if t.action is Action.SEND]
    if not sends:
        raise RepairError(
            f"{spec.source}: the trigger {report.event} leads to {winner!r}, which sends nothing; consensus "
            "needs the winner to announce its result to the others on a broadcast channel"
        )
    path = sends[0].label
    notes: list[str] = []
    if len({t.label for t in sends}) > 1:
        notes.append(f"{winner} sends on several channels; the first, {path}, is taken as the path channel")
    if spec.channels[path] is not ChannelKind.BROADCAST:
        raise RepairError(
            f"{spec.source}: {winner!r} sends its result on the unicast channel {path!r}; consensus needs every "
            f"follower to hear the winner, so {path!r} must be broadcast"
        )
    joins = [t for t in spec.transitions if t.action is Action.RECEIVE and t.label == path]
    if not joins:
        raise RepairError(
            f"{spec.source}: no state receives on {path!r}, so there is nowhere a follower could go "
            "once the winner's message arrives"
        )
    release, hold_notes = _release(spec, report, winner, sends[0].dst, joins)
    notes += hold_notes
    consensus = _fresh("consensus", spec.states)
    follower = _fresh(f"awaiting_{path}", [*spec.states, consensus])
    sync = _fresh("sync", [*spec.channels, *spec.events])

    states = list(spec.states)
    src = report.transitions[0].src
    states.insert(states.index(src) + 1, consensus)
    states.insert(states.index(winner) + 1, follower)

    rows: list[_Edge] = []

    def add(row: _Edge) -> None:
        if row not in rows:
            rows.append(row)

    # The design's own transitions keep their places (so their indices stay put); what
    # Alg. 2 adds comes after them: the round (sync), the joins, the follower's receives.
    replaced: dict[Transition, _Edge] = {}
    for t in spec.transitions:
        if t in trig:
            replaced[t] = (t.src, t.action, t.label, consensus)
            add(replaced[t])
        elif t in joins:
            replaced[t] = (t.src, Action.RECEIVE, sync, follower)
        else:
            add((t.src, t.action, t.label, t.dst))
    add((consensus, Action.SEND, sync, winner))
    add((consensus, Action.RECEIVE, sync, follower))
    for t in joins:
        add(replaced[t])
    for t in joins:
        add((follower, Action.RECEIVE, path, t.dst))
    if len({t.dst for t in joins}) > 1:
        notes.append(
            f"the receives of {path} go to different states ({', '.join(dict.fromkeys(t.dst for t in joins))}); "
            f"{follower} keeps all of them, so a follower may end in any"
        )
    transitions = tuple(Transition(src=s, action=a, label=lab, dst=d, index=i) for i, (s, a, lab, d) in enumerate(rows))
    timing, timing_notes = _retime(spec, replaced)
    notes += timing_notes
    block = ConsensusBlock(
        trigger=report.event, state=consensus, sync=sync, winner=winner, follower=follower, path=path, release=release
    )
    fixed = dataclasses.replace(
        spec,
        name=_corrected_name(spec.name),
        states=tuple(states),
        channels={**spec.channels, sync: ChannelKind.BROADCAST},
        transitions=transitions,
        timing=timing,
        consensus=block,
        source=f"<repair of {spec.source}>",
    )
    return fixed, tuple(notes)


def _release(
    spec: Spec, report: TriggerReport, winner: str, leads_to: str, joins: Sequence[Transition]
) -> tuple[str, list[str]]:
    """The channel that ends a held round ("" when the round ends with the path), and notes.

    When the winner's message on the path leads it to a state the broken invariant
    still counts, the illegal states extend past the decision: the winner holds
    something (a dock, a role) for a while, and a round that ended with the path would
    let a robot that forgot it, or never heard it, decide again while the winner still
    holds it.  The round must then last until the winner leaves: its release is the
    message it sends on its way out that the followers wait for, where the path led
    them.  Repair refuses where that message cannot be found, or does not end the stay.
    """
    inv = next(i for i in spec.invariants if i.name == report.invariant)
    of = set(inv.of)
    if leads_to not in of:
        return "", []
    where = (
        f"{spec.source}: after the decision the winner goes from {winner!r} to {leads_to!r}, still in {_states(inv.of)}"
    )
    path = joins[0].label
    waits = {t.dst for t in joins}
    # Where the winner may go, by its own moves, until it sends what the followers wait for.
    candidates = [
        c
        for c in spec.channels
        if c != path and any(t.action is Action.RECEIVE and t.label == c and t.src in waits for t in spec.transitions)
    ]
    stay: set[str] = set()
    todo = [leads_to]
    ends: list[Transition] = []
    while todo:
        s = todo.pop()
        if s in stay:
            continue
        stay.add(s)
        for t in spec.outgoing(s):
            if t.action is Action.SEND and t.label in candidates:
                ends.append(t)
            else:
                todo.append(t.dst)
    if not ends:
        followers = _states(sorted(waits))
        raise RepairError(
            f"{where}: consensus must hold until the winner leaves them, but the winner sends nothing on the way "
            f"that the followers wait for in {followers}; a release message the others must see is needed "
            "(e.g. a broadcast the winner sends when it leaves, received where the path led the followers)"
        )
    channels = list(dict.fromkeys(t.label for t in ends))
    if len(channels) > 1:
        raise RepairError(
            f"{where}: the winner may leave by sending on {', '.join(repr(c) for c in channels)}; a held round "
            "needs one release channel"
        )
    release = channels[0]
    if spec.channels[release] is not ChannelKind.BROADCAST:
        raise RepairError(
            f"{where}: the winner leaves by sending on the unicast channel {release!r}; every follower must see "
            f"the release, so {release!r} must be broadcast"
        )
    triggers = {t.src for t in report.transitions}
    joined = {t.src for t in joins}
    again = sorted(stay & (triggers | joined | {winner}))
    if again:
        raise RepairError(
            f"{where}: before it sends {release!r} the winner can reach {_states(again)}, where it could claim "
            "or join a round again while it still holds this one"
        )
    inside = sorted({t.dst for t in ends if t.dst in of})
    if inside:
        raise RepairError(
            f"{where}: its send of {release!r} leads to {_states(inside)}, still in {_states(inv.of)}: the release "
            "would not end the stay"
        )
    others = sorted({t.src for t in spec.transitions if t.label == release and t.action is Action.SEND} - stay)
    if others:
        raise RepairError(
            f"{where}: {release!r} is also sent from {_states(others)}, outside the winner's stay; the release "
            "channel must be the winner's alone"
        )
    note = (
        f"the winner's {path} leads to {leads_to}, still in {_states(inv.of)}: the round is held until the winner "
        f"sends {release} ({', '.join(f'{t.src} -> {t.dst}' for t in ends)}), the release every follower waits for"
    )
    return release, [note]


def _retime(
    spec: Spec, replaced: Mapping[Transition, _Edge]
) -> tuple[dict[str, dict[str, tuple[float, float]]], list[str]]:
    """Carry each timing entry to the transitions that replace it, when the same event leaves the same state.

    A trigger keeps its event and source, only its target changes: its time (spent in
    the source until the event) is the time to reach the decision point.  A receive of
    the path becomes a receive of the sync, another event: its measured time says
    nothing about the new transition and is dropped, never split or guessed.
    """
    out: dict[str, dict[str, tuple[float, float]]] = {}
    notes: list[str] = []
    for profile, table in spec.timing.items():
        entries: dict[str, tuple[float, float]] = {}
        clashes: set[str] = set()
        for key, value in table.items():
            s, d = key.split("->")
            keys: list[str] = []
            dropped: list[Transition] = []
            for t in spec.transitions:
                if (t.src, t.dst) != (s, d):
                    continue
                row = replaced.get(t, (t.src, t.action, t.label, t.dst))
                if row[1:3] == (t.action, t.label):
                    keys.append(f"{row[0]}->{row[3]}")
                else:
                    dropped.append(t)
            if dropped and not keys:
                what = ", ".join(f"{t.src} --{t.describe()}--> {t.dst}" for t in dropped)
                notes.append(f"timing {profile} {key!r} dropped: {what} is replaced by other events")
            for new in dict.fromkeys(keys):
                if new in entries and entries[new] != value:
                    clashes.add(new)
                entries.setdefault(new, value)
                if new != key:
                    notes.append(f"timing {profile} {key!r} is now {new!r} (same event, same source state)")
        for new in sorted(clashes):
            del entries[new]
            notes.append(f"timing {profile} {new!r} dropped: the entries carried to it disagree")
        out[profile] = entries
    return out, notes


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


# --------------------------------------------------------------------------- writing YAML

_CONSENSUS_KEYS = ("trigger", "state", "sync", "winner", "follower", "path")
_CONSENSUS_OPTIONAL = ("release",)
_PLAIN = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


def _scalar(value: str) -> str:
    if _PLAIN.match(value) and yaml.safe_load(value) == value:
        return value
    text: str = yaml.safe_dump(value, default_style='"', width=2**31 - 1, allow_unicode=True)
    return text.rstrip("\n").removesuffix("\n...").rstrip("\n")


def _number(v: float) -> str:
    text = repr(float(v))
    if "e" in text and "." not in text.split("e")[0]:
        mantissa, exp = text.split("e")
        text = f"{mantissa}.0e{exp}"
    if "e" in text and text.split("e")[1][0] not in "+-":
        mantissa, exp = text.split("e")
        text = f"{mantissa}e+{exp}"
    return text


def _flow(items: Iterable[str]) -> str:
    return "[" + ", ".join(_scalar(i) for i in items) + "]"


def _msg(channel: str) -> str:
    letters = [c for c in channel if c.isalpha()]
    return letters[0].lower() if letters else "x"


def _reading(spec: Spec, t: Transition, events: Mapping[str, str], channels: Mapping[str, str]) -> str:
    """The transition's CSP reading, in the names :func:`corrected_equations` prints, and its role."""
    cons = spec.consensus
    if t.action is Action.EVENT:
        name = events.get(t.label, t.label)
        if cons and t.label == cons.trigger and t.dst == cons.state:
            return f"{name} : internal; the robot becomes a candidate in the queue"
        return f"{name} : internal"
    prefix = f"{channels.get(t.label, t.label)}{'!' if t.action is Action.SEND else '?'}{_msg(t.label)}"
    broadcast = spec.channels[t.label] is ChannelKind.BROADCAST
    if cons and t.label == cons.sync and t.dst in (cons.winner, cons.follower):
        if t.action is Action.SEND and t.src == cons.state:
            return f"{prefix} : the head of the queue syncs and leads"
        if t.action is Action.RECEIVE and t.src == cons.state:
            return f"{prefix} : a lower candidate yields and follows"
        if t.action is Action.RECEIVE:
            return f"{prefix} : joins the round as a follower"
    if cons and t.label == cons.path:
        what = cons.path.replace("_", " ")
        if t.action is Action.SEND and t.src == cons.winner and cons.release:
            return f"{prefix} : the leader sends the {what} and holds the round until it sends {cons.release}"
        if t.action is Action.SEND and t.src == cons.winner:
            return f"{prefix} : the leader sends the {what}; the queue's head moves on"
        if t.action is Action.RECEIVE and t.src == cons.follower:
            return f"{prefix} : the leader's {what} arrives"
    if cons and t.label == cons.release:
        if t.action is Action.SEND:
            return f"{prefix} : the leader releases the round; every other robot receives"
        return f"{prefix} : the leader's release arrives"
    if t.action is Action.SEND:
        return f"{prefix} : {'every other robot receives' if broadcast else 'exactly one robot receives'}"
    return f"{prefix} : {'from a broadcast' if broadcast else 'from one sender'}"


def to_yaml(spec: Spec) -> str:
    """The spec as a document in the style of ``robots/specs/paper_flawed.yaml``; deterministic."""
    out = [f"name: {_scalar(spec.name)}"]
    if spec.description:
        out.append(f"description: {_scalar(spec.description)}")
    out += [
        f"robots: {spec.robots}",
        f"initial: {_scalar(spec.initial)}",
        f"states: {_flow(spec.states)}",
    ]
    if spec.channels:
        out.append("channels: {" + ", ".join(f"{_scalar(c)}: {k.value}" for c, k in spec.channels.items()) + "}")
    if spec.transitions:
        _, events, channels = _paper_names(spec)
        out.append("transitions:")
        rows = [
            f"  - {{from: {_scalar(t.src)}, {t.action.value}: {_scalar(t.label)}, to: {_scalar(t.dst)}}}"
            for t in spec.transitions
        ]
        width = max(len(r) for r in rows) + 2
        out += [
            f"{r.ljust(width)}# {_reading(spec, t, events, channels)}"
            for r, t in zip(rows, spec.transitions, strict=True)
        ]
    else:
        out.append("transitions: []")
    if spec.invariants:
        out.append("invariants:")
        out += [f"  - {{name: {_scalar(i.name)}, at_most: {i.at_most}, of: {_flow(i.of)}}}" for i in spec.invariants]
    if spec.progress:
        out.append(f"progress: {_flow(spec.progress)}")
    cons = spec.consensus
    if cons:
        out += [
            "# Consensus on the circular priority queue (Alg. 2): a robot that fires the trigger is a",
            "# candidate; the head of the queue syncs and becomes the winner, every other robot follows",
            "# and waits for the winner's message on the path channel; the head moves on with it.",
            *(
                [
                    f"# Held rounds: the round lasts until the winner sends {cons.release}, which every follower",
                    "# waits for where the path led it; a robot that restarts learns from the swarm what is held.",
                ]
                if cons.release
                else []
            ),
            "consensus: {"
            + ", ".join(
                f"{key}: {_scalar(getattr(cons, key))}"
                for key in (*_CONSENSUS_KEYS, *_CONSENSUS_OPTIONAL)
                if getattr(cons, key)
            )
            + "}",
        ]
    if spec.timing:
        out.append('# Substrate profiles in milliseconds, as [mean, delta] per transition "from->to".')
        if cons and any(key.endswith(f"->{cons.state}") for table in spec.timing.values() for key in table):
            out.append(
                f'# "...->{cons.state}" is the time until the robot fires {cons.trigger}: the time to reach the '
                "decision point."
            )
        out.append("timing:")
        for profile, table in spec.timing.items():
            if not table:
                out.append(f"  {_scalar(profile)}: {{}}")
                continue
            out.append(f"  {_scalar(profile)}:")
            out += [f'    "{key}": [{_number(m)}, {_number(d)}]' for key, (m, d) in table.items()]
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- CSP


def _paper_names(spec: Spec) -> tuple[dict[str, str], dict[str, str], dict[str, str]]:
    """Process, event and channel names of the paper where the spec has the paper's states, events, roles."""
    present = set(spec.states)
    processes = {s: n for s, n in PAPER_PROCESSES.items() if s in present}
    channels = {c: n for c, n in PAPER_CHANNELS.items() if c in spec.channels}
    cons = spec.consensus
    if cons is not None:
        roles = {cons.state: "C", cons.follower: "C_s", cons.winner: "P", cons.follows_to(spec): "F"}
        for state, name in roles.items():
            if state != spec.initial:
                processes = {s: n for s, n in processes.items() if n != name and s != state}
                processes[state] = name
        channels = {c: n for c, n in channels.items() if n not in ("c", "s") and c not in (cons.path, cons.sync)}
        channels.update({cons.path: "c", cons.sync: "s"})
    processes = {s: n for s, n in processes.items() if n != "R" or s == spec.initial}
    for c in spec.channels:  # a channel left with its own name must not read like a renamed one
        if c not in channels and c in channels.values():
            channels[c] = _fresh(c, [*spec.channels, *channels.values()])
    # Every event gets its name here, so none can read like a channel or the queue guard (m).
    taken = {*(channels.get(c, c) for c in spec.channels), *(("m",) if cons else ())}
    events = {e: n for e, n in PAPER_EVENTS.items() if e in spec.events and n not in taken}
    taken |= set(events.values())
    for e in spec.events:
        if e not in events:
            events[e] = next(n for n in _abbreviations(e) if n not in taken)
            taken.add(events[e])
    return processes, events, channels


def _abbreviations(name: str) -> Iterable[str]:
    """First letter, first letters of later words, longer prefixes, then the first letter numbered."""
    words = [w for w in name.lower().split("_") if w] or [name.lower()]
    flat = "".join(words)
    yield from dict.fromkeys([words[0][0], *(w[0] for w in words[1:]), *(flat[:n] for n in range(2, len(flat) + 1))])
    n = 2
    while True:
        yield f"{words[0][0]}{n}"
        n += 1


def corrected_equations(spec: Spec) -> str:
    """The repaired robot as CSP equations in the paper's names: Eq. (3), made correct.

    The consensus state is ``C``, the follower waiting for the path ``C_s``, the winner
    ``P`` and where the path leads ``F``; the path channel is ``c`` and the sync channel
    ``s`` (the paper's ``c!s`` on the same channel ``c`` cannot be said here: one name,
    one channel).  States and events of the paper's design keep the names of Eq. (2).
    """
    processes, events, channels = _paper_names(spec)
    return csp_equations(spec, process_names=processes, event_names=events, channel_names=channels)
