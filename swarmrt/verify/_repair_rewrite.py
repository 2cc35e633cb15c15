"""Alg. 2: the rewrite that puts consensus on the trigger, the release of a held round, and the timing carried over.

:func:`_rewrite` turns ``X --e--> W`` into the consensus state, its sync and the
follower's wait for the path (see :mod:`swarmrt.verify.repair`); :func:`_release` finds
the message that ends a held round; :func:`_retime` carries each timing entry to the
transitions that replace it.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping, Sequence

from swarmrt.core.spec import Action, ChannelKind, ConsensusBlock, Spec, Transition
from swarmrt.verify._repair_trigger import RepairError, TriggerReport, _states

__all__: list[str] = []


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
