"""The robot FSM as CSP equations in the paper's notation, and the names they use.

:func:`csp_equations` and :func:`inlined_states` are described in :mod:`swarmrt.verify.csp`
(the notation, inlining, names, consensus).  :func:`_is_queued_sync` and
:func:`_rotates` read the consensus block's sync and path transitions, for the
CSPm export too.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Action, ConsensusBlock, Spec, Transition

__all__ = ["csp_equations", "inlined_states"]


# --------------------------------------------------------------------------- names


def inlined_states(spec: Spec, keep: Iterable[str] = ()) -> dict[str, str]:
    """Map each state printed inside another process to the state it is entered from."""
    kept = set(keep)
    pred: dict[str, str] = {}
    for s in spec.states:
        ins = [t for t in spec.transitions if t.dst == s]
        if s == spec.initial or s in kept or len(ins) != 1:
            continue
        if any(t.action is not Action.EVENT for t in spec.outgoing(s)):
            continue
        if ins[0].action is Action.EVENT and ins[0].src != s:
            pred[s] = ins[0].src
    while True:  # break cycles of inlining: the first state of a cycle keeps its equation
        for s in spec.states:
            seen = [s]
            p = pred.get(s)
            while p is not None and p in pred and p not in seen:
                seen.append(p)
                p = pred[p]
            if p is not None and p in seen:
                del pred[min(seen[seen.index(p) :], key=spec.states.index)]
                break
        else:
            return pred


def _host(state: str, inl: Mapping[str, str]) -> str:
    while state in inl:
        state = inl[state]
    return state


def _candidates(name: str, upper: bool) -> Iterable[str]:
    words = [w for w in name.split("_") if w] or [name]
    flat = name.replace("_", "") or name
    letters = [words[0][0], *(w[0] for w in words[1:])]
    if len(words) > 1:
        letters.append("".join(w[0] for w in words))
    yield from (x.upper() if upper else x.lower() for x in letters)
    for n in range(2, len(flat) + 1):
        yield flat[:n].capitalize() if upper else flat[:n].lower()
    n = 2
    while True:
        yield f"{words[0][0].upper() if upper else words[0][0].lower()}{n}"
        n += 1


def _assign(
    items: Iterable[str],
    given: Mapping[str, str],
    what: str,
    known: Iterable[str],
    *,
    upper: bool = False,
    preferred: Mapping[str, str] | None = None,
) -> dict[str, str]:
    known = list(known)
    for key, value in given.items():
        if key not in known:
            raise UsageError(f"{what} names: unknown {what} {key!r} (known: {', '.join(known) or 'none'})")
        if not isinstance(value, str) or not value.strip() or value in ("STOP", "SKIP"):
            raise UsageError(f"{what} names: expected a non-empty name for {key!r}, found {value!r}")
    values = list(given.values())
    dup = sorted({v for v in values if values.count(v) > 1})
    if dup:
        raise UsageError(f"{what} names: {dup[0]!r} is given to more than one {what}")
    out = dict(given)
    taken = set(values) | {"STOP", "SKIP"}
    for item in items:
        if item in out:
            continue
        first = (preferred or {}).get(item)
        for cand in itertools.chain([first] if first else [], _candidates(item, upper)):  # never runs out
            if cand not in taken:
                break
        out[item] = cand
        taken.add(cand)
    return out


# --------------------------------------------------------------------------- equations


def _msg(channel: str) -> str:
    """The message variable of ``channel``: its first letter, in lower case."""
    letters = [c for c in channel if c.isalpha()]
    return letters[0].lower() if letters else "x"


def _is_queued_sync(spec: Spec, t: Transition) -> bool:
    return spec.consensus is not None and spec.consensus.is_queued_sync(t)


def _rotates(spec: Spec, t: Transition) -> bool:
    return spec.consensus is not None and spec.consensus.rotates(t)


def _follower_name(names: Mapping[str, str], cons: ConsensusBlock) -> str:
    return f"{names[cons.state]}_{_msg(cons.sync)}"


def _guard_name(taken: Iterable[str]) -> str:
    """The name of the queue guard: ``m`` (the master of the round) unless an event or a message has it."""
    used = set(taken)
    return next(g for g in itertools.chain(["m", "master"], (f"m{n}" for n in itertools.count(2))) if g not in used)


def csp_equations(
    spec: Spec,
    *,
    process_names: Mapping[str, str] | None = None,
    event_names: Mapping[str, str] | None = None,
    channel_names: Mapping[str, str] | None = None,
    legend: bool = True,
) -> str:
    """The robot process as CSP equations in the paper's notation (see the module doc)."""
    given = dict(process_names or {})
    inl = inlined_states(spec, keep=given)
    eq_states = [spec.initial] + [s for s in spec.states if s != spec.initial and s not in inl]
    cons = spec.consensus
    names = _assign(
        [s for s in eq_states if cons is None or s != cons.follower or s == spec.initial],
        given,
        "state",
        spec.states,
        upper=True,
        preferred={spec.initial: "R"},
    )
    if cons is not None:  # the follower is C_s: the candidate C once the sync s has arrived
        follower = {cons.follower: _follower_name(names, cons)}
        names = _assign(eq_states, names, "state", spec.states, upper=True, preferred=follower)
    ev = _assign(spec.events, dict(event_names or {}), "event", spec.events)
    ch = dict(channel_names or {})
    _assign([], ch, "channel", spec.channels)
    ch = {c: ch.get(c, c) for c in spec.channels}
    guard = _guard_name([*ev.values(), *map(_msg, spec.channels)]) if cons is not None else ""

    def prefix(t: Transition) -> str:
        if t.action is Action.EVENT:
            return ev[t.label]
        text = f"{ch[t.label]}{'!' if t.action is Action.SEND else '?'}{_msg(t.label)}"
        return f"{guard} & {text}" if _is_queued_sync(spec, t) else text

    def body(state: str, nested: bool, path: tuple[str, ...]) -> str:
        outs = spec.outgoing(state)
        if not outs:
            return "STOP"
        branches: dict[bool, list[str]] = {True: [], False: []}
        for t in outs:
            if t.dst in inl and t.dst not in path:
                inner = body(t.dst, True, (*path, t.dst))
                target = inner if inner == "STOP" else f"({inner})"
            else:
                target = names[t.dst]
            text = f"{prefix(t)} → {target}"
            branches[t.action is Action.EVENT].append(text if nested else f"({text})")
        evs, comms = branches[True], branches[False]
        group = " ⊓ ".join(evs)
        if len(evs) > 1 and comms:
            group = f"({group})"
        return " □ ".join(([group] if evs else []) + comms)

    lines = [f"{names[s]} = {body(s, False, (s,))}" for s in eq_states]
    if not legend:
        return "\n".join(lines) + "\n"
    where = ", ".join(f"{names[s]}: {s}" for s in eq_states)
    where += "".join(f"; {s} is inlined in {names[_host(s, inl)]}" for s in spec.states if s in inl)
    lines += ["", f"where {where}"]
    if spec.events:
        lines.append("      " + ", ".join(f"{ev[e]}: {e}" for e in spec.events))
    for c, kind in spec.channels.items():
        m = _msg(c)
        lines.append(f"      {ch[c]}!{m} / {ch[c]}?{m}: send / receive on the {kind.value} channel {c}")
    if cons is not None:
        lines.append(
            f"      {guard}: the robot is at the head of the queue among the candidates in {names[cons.state]}"
            f" (the queue rotates after each {ch[cons.path]}!{_msg(cons.path)})"
        )
    if spec.events:
        hidden = ", ".join(ev[e] for e in spec.events)
        verb = "is" if len(spec.events) == 1 else "are"
        lines.append(f"events {hidden} {verb} internal: hidden (\\) in the CSP view")
    return "\n".join(lines) + "\n"
