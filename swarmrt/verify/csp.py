"""The robot FSM in CSP: equations as the paper prints them, and a CSPm script for FDR4.

Both views are pure functions of a :class:`~swarmrt.core.spec.Spec`; nothing here does I/O.

:func:`csp_equations` -- the paper's notation (Sec. II, Eq. (2))
    Each state is a process.  From one state, the robot's own ``event:`` transitions
    are an internal choice ``⊓``; sends ``c!x`` and receives ``c?x`` are offered to
    the other robots, so the internal group and every communication are combined by
    external choice ``□``.  Events are printed, as in Eq. (2), but a legend line says
    they are internal: hidden (``\\``) in the CSP view.  ``c`` is the channel's name
    and ``x`` the first letter of the spec's channel name (``path!p``, ``path?p``).
    The internal group comes first, then the communications in document order; a
    state with no transitions is ``STOP``.  Top-level alternatives are each put in
    parentheses, inlined bodies as a whole (``→`` binds tighter than ``⊓`` and ``□``).

    *Inlining*: a state gets no equation of its own, and its body is written in
    parentheses where it is entered, iff it is not the initial state, is not named
    in ``process_names``, has exactly one incoming transition, which is an
    ``event:`` from another state, and offers no send or receive itself (a state
    with a communication is a state of the CSP view).  Where such states form a
    cycle, the first one in ``states`` order keeps its equation.  (So ``detection``
    of the paper's flawed design lives inside ``R`` and ``path_finding``, which
    sends, is ``P``, as in Eq. (2).)

    *Names*: ``process_names`` / ``event_names`` / ``channel_names`` override; any
    state left is named, in order initial first then ``states`` order, by the first
    free one of: ``R`` (initial state only: the robot process, as in the paper); the
    first letter of its first ``_``-word; the first letter of each later word; the
    initials of all words; 2, 3, ... leading letters; first letter + 2, 3, ...
    Events are abbreviated the same way in lower case (without the ``R``).

    *Consensus*: with a ``consensus:`` block the candidate state's send of the sync
    is guarded, ``(m & sync!s → P)``, and a legend line says what ``m`` means: the
    robot is at the head of the circular priority queue among the candidates, and
    the queue rotates after each path sent by the winner (the csp semantics of
    :mod:`swarmrt.verify.semantics`).  The follower state is named ``C_s`` after the
    candidate ``C`` and the sync message ``s`` (unless ``process_names`` names it
    or it is the initial state); the guard is ``master``, ``m2``, ... when an
    event or a channel's message is already ``m``.

:func:`to_cspm` -- a script for FDR4 (the encoding is explained in its header; a
    consensus block adds a process QUEUE(h) for the queue, explained there too).
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable, Mapping

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Action, ChannelKind, ConsensusBlock, Spec, Transition

__all__ = ["csp_equations", "inlined_states", "to_cspm"]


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


# --------------------------------------------------------------------------- CSPm

_CSPM_RESERVED = frozenset(
    [
        # keywords
        "if",
        "then",
        "else",
        "let",
        "within",
        "channel",
        "datatype",
        "subtype",
        "nametype",
        "assert",
        "external",
        "transparent",
        "include",
        "module",
        "exports",
        "endmodule",
        "instance",
        "print",
        "true",
        "false",
        "True",
        "False",
        "not",
        "and",
        "or",
        # built-in processes, sets and functions of FDR4's prelude
        "STOP",
        "SKIP",
        "CHAOS",
        "RUN",
        "WAIT",
        "TSKIP",
        "TSTOP",
        "Int",
        "Bool",
        "Char",
        "Proc",
        "Events",
        "union",
        "inter",
        "diff",
        "Union",
        "Inter",
        "member",
        "card",
        "empty",
        "set",
        "Set",
        "Seq",
        "seq",
        "length",
        "null",
        "head",
        "tail",
        "concat",
        "elem",
        "error",
        "show",
        "chase",
        "chase_nocache",
        "deter",
        "failure_watchdog",
        "trace_watchdog",
        "loop",
        "prioritise",
        "prioritise_nocache",
        "prioritisepo",
        "mtransclose",
        "relational_image",
        "relational_inverse_image",
        "transpose",
        "explicate",
        "lazyenumerate",
        "diamond",
        "normal",
        "lazynorm",
        "sbisim",
        "tau_loop_factor",
        "model_compress",
        "wbisim",
        "dbisim",
        "emptyMap",
        "mapFromList",
        "mapLookup",
        "mapMember",
        "mapToList",
        "mapUpdate",
        "mapUpdateMultiple",
        "mapDelete",
        "Map",
        "extensions",
        "productions",
        "timed_priority",
        "tock",
    ]
)
# names the script defines itself or binds locally
_OWN = frozenset(
    [
        "Id",
        "ROBOT",
        "SWARM",
        "SWARM_HIDDEN",
        "SWARM_MON",
        "INTERNAL_EVENTS",
        "Internal",
        "Comm",
        "A",
        "i",
        "mon",
        "snd",
        "rcv",
        "ev",
    ]
)

# names a script with a consensus queue also defines or binds
_OWN_QUEUE = frozenset(["QUEUE", "Pos", "Behind", "h", "w"])

_HEADER = """\
-- CSPm model of the swarm spec {name!r} for k = {k} robots, generated by swarmrt.verify.csp.to_cspm.
{{- Encoding.
   * Robot i is ROBOT(i, mon), one sub-process ROBOT_<state>(i, mon) per FSM state.
     The robot's own events (internal choice |~|) are channel events e.i, private to
     robot i; its sends and receives are offered by external choice [].
   * Broadcast channel c: one event c.s per sender s, in the alphabet of every robot.
     Robot s sends with c.s; every other robot receives with [] snd : diff(Id, {{i}}) @ c.snd.
     In the alphabetised parallel || i : Id @ [A(i, mon)] ROBOT(i, mon) the event c.s
     needs all k robots at once: a send is enabled only if every other robot has an
     enabled receive on c (CSP multi-way synchronisation is exactly that semantics).
   * Unicast channel c: events c.s.r from sender s to receiver r, in the alphabets of
     s and r only, so exactly one receiver synchronises with the sender.
   * Messages carry the sender's id only; the payload is abstracted away.
   * Deadlock: SWARM :[deadlock free [F]] (a robot with no transitions is STOP).
   * Livelock: divergence of SWARM with all internal events hidden.  Caveat: with no
     fairness, ANY cycle of internal events counts, including a benign search loop
     (e.g. locate/reject repeated forever while no robot communicates), and FDR
     reports the first such cycle it finds; read it as "the swarm can run forever
     without communicating", not necessarily as a design error.
   * Invariant "at most N robots in states X": with mon = true, every robot in an X
     state also offers viol_<inv>.g0...gN (g0 < ... < gN its N+1 member ids, i among
     them) as a self-loop.  That event is in the alphabets of g0..gN only, so it can
     happen exactly when those N+1 robots are in X states at the same moment: an
     illegal meta-state is reachable iff SWARM_MON can perform a viol_<inv> event.
     The check is INV_<inv> = STOP [T= CHECK_<inv>, SWARM_MON with all else hidden.
     Counting "enter" events instead would lag behind multi-robot moves (a broadcast
     moves all robots in one event) and report illegal states that never exist.
     The self-loops do not change any other behaviour, and SWARM (mon = false),
     used for the deadlock and livelock checks, has none.
-}}
"""


_QUEUE_HEADER = """\
{{- Consensus: the circular priority queue ({state} -> {winner} / {follower}).
   * QUEUE(h) holds the head h of the queue (0 at first) and runs in parallel with the
     robots, synchronised with them on {{| {sync}, {path} |}}.  CSP processes share no
     variables, so the rule "only the highest-priority robot in {state} may send
     {sync}" is enforced jointly:
   * A queued sync carries the head: {sync}.i.h, for h in Id, is robot i's send of
     {sync} from {state}.  QUEUE(h) offers it only for its own h.
   * A robot j in {state} receives {sync}.snd.h only for h in Behind(j, snd), the heads
     for which snd comes before j in ring order h, h+1, ... (mod {k}) (Pos(h, r) is r's
     place in that order); robots in other states receive every {sync}.snd.h.  {sync}
     is broadcast, so all {k} robots take part in every {sync} event: {sync}.i.h happens
     exactly when i is in {state}, every other robot can receive, and no other robot
     in {state} is ahead of i -- i is the top candidate, as in swarmrt's csp semantics.
   * Every {path_event} (a send of {path} from {winner}) moves QUEUE to (h + 1) % {k}.{extra}
   * Caveats: the head is part of the state (as in swarmrt's csp meta-state), so
     the swarm has up to {k} times as many states as without the queue; the head
     value in {sync} events is bookkeeping, not part of the paper's message, and
     shows in FDR's counterexample traces; QUEUE never refuses {path} and refuses
     no {sync} that the rule allows, so SWARM deadlocks or diverges exactly when
     the queued swarm of swarmrt's csp semantics does.
-}}
"""


def _cspm_names(spec: Spec, inv_ids: Iterable[str]) -> dict[str, str]:
    taken = set(_CSPM_RESERVED) | set(_OWN) | {f"ROBOT_{s}" for s in spec.states}
    if spec.consensus is not None:
        taken |= _OWN_QUEUE
    for ident in inv_ids:
        taken |= {f"viol_{ident}", f"Viol_{ident}", f"INV_{ident}", f"CHECK_{ident}"}
    out: dict[str, str] = {}
    for name in [*spec.events, *spec.channels]:
        cand = name if name[0].isalpha() else f"u{name}"
        while cand in taken or re.fullmatch(r"g\d+", cand):
            cand += "_"
        out[name] = cand
        taken.add(cand)
    return out


def _invariant_ids(spec: Spec) -> list[str]:
    ids: list[str] = []
    for inv in spec.invariants:
        base = re.sub(r"[^A-Za-z0-9_]", "_", inv.name) or "inv"
        ident, n = base, 2
        while ident in ids:
            ident, n = f"{base}_{n}", n + 1
        ids.append(ident)
    return ids


def _union(parts: list[str]) -> str:
    if not parts:
        return "{}"
    return parts[0] if len(parts) == 1 else "Union({ " + ", ".join(parts) + " })"


def _queue_branch(spec: Spec, t: Transition, c: str, dst: str, k: int, *, free: bool, tagged: bool) -> str:
    """One send or receive on the consensus sync or path channel (see _QUEUE_HEADER)."""
    cons = spec.consensus
    assert cons is not None
    if t.label == cons.sync:
        if t.action is Action.SEND:
            return f"([] h : Id @ {c}.i.h -> {dst})" if _is_queued_sync(spec, t) else f"({c}.i.{k} -> {dst})"
        heads = "Behind(i, snd)" if t.src == cons.state else (f"{{0..{k}}}" if free else "Id")
        return f"([] snd : diff(Id, {{i}}) @ [] h : {heads} @ {c}.snd.h -> {dst})"
    if not tagged:
        return f"({c}.i -> {dst})" if t.action is Action.SEND else f"([] snd : diff(Id, {{i}}) @ {c}.snd -> {dst})"
    if t.action is Action.SEND:
        return f"({c}.i.{'true' if _rotates(spec, t) else 'false'} -> {dst})"
    return f"([] snd : diff(Id, {{i}}) @ [] w : Bool @ {c}.snd.w -> {dst})"


def to_cspm(spec: Spec, robots: int | None = None) -> str:
    """A CSPm script for FDR4: the k-robot swarm, deadlock, livelock and invariant checks."""
    k = spec.robots if robots is None else spec.with_robots(robots).robots
    inv_ids = _invariant_ids(spec)
    nm = _cspm_names(spec, inv_ids)
    out = [_HEADER.format(name=spec.name, k=k)]
    cons = spec.consensus
    # A sync sent from outside the candidate state is not queued: it carries the value k
    # instead of a head.  A path sent from outside the winner state does not rotate the
    # queue: then path events carry w = true for the winner's sends, false for the others.
    free = cons is not None and any(
        t.action is Action.SEND and t.label == cons.sync and not _is_queued_sync(spec, t) for t in spec.transitions
    )
    tagged = cons is not None and any(
        t.action is Action.SEND and t.label == cons.path and not _rotates(spec, t) for t in spec.transitions
    )
    if cons is not None:
        sync, path = nm[cons.sync], nm[cons.path]
        extra = ""
        if free:
            extra += (
                f"\n   * A send of {cons.sync} from another state is not queued: it is {sync}.i.{k}, which"
                "\n     QUEUE and every robot accept."
            )
        if tagged:
            extra += (
                f"\n   * {cons.path} is also sent from other states than {cons.winner}: {path}.s.w carries"
                f"\n     w = true for the sends from {cons.winner} (which rotate the queue), false otherwise."
            )
        out.append(
            _QUEUE_HEADER.format(
                state=cons.state,
                winner=cons.winner,
                follower=cons.follower,
                sync=sync,
                path=path,
                k=k,
                path_event=f"{path}.i.true" if tagged else f"{path}.i",
                extra=extra,
            )
        )
    renamed = [f"{a} as {b}" for a, b in nm.items() if a != b]
    if renamed:
        out.append(f"-- renamed to avoid CSPm reserved or generated names: {', '.join(renamed)}")
    out += [f"nametype Id = {{0..{k - 1}}}", ""]
    if spec.events:
        out.append("-- internal events: e.i is robot i's own event e (hidden in the CSP view)")
        out.append(f"channel {', '.join(nm[e] for e in spec.events)} : Id")
    for c, kind in spec.channels.items():
        if cons is not None and c == cons.sync:
            out.append(
                f"-- broadcast {c}: {nm[c]}.s.h = robot s sends while the queue's head is h, every other robot receives"
                + (f"; {nm[c]}.s.{k}: a send that is not queued" if free else "")
            )
            out.append(f"channel {nm[c]} : Id.{{0..{k}}}" if free else f"channel {nm[c]} : Id.Id")
        elif cons is not None and c == cons.path and tagged:
            out.append(
                f"-- broadcast {c}: {nm[c]}.s.w = robot s sends (w: from {cons.winner}), every other robot receives"
            )
            out.append(f"channel {nm[c]} : Id.Bool")
        elif kind is ChannelKind.BROADCAST:
            out.append(f"-- broadcast {c}: {nm[c]}.s = robot s sends, every other robot receives")
            out.append(f"channel {nm[c]} : Id")
        else:
            out.append(f"-- unicast {c}: {nm[c]}.s.r = robot s sends to robot r")
            out.append(f"channel {nm[c]} : Id.Id")
    checked: list[tuple[str, int, tuple[str, ...], str]] = []  # (ident, at_most, of, name)
    for inv, ident in zip(spec.invariants, inv_ids, strict=True):
        if inv.at_most >= k:
            out.append(f"-- invariant {inv.name!r} ({inv.describe()}) cannot be violated by {k} robots: not checked")
            continue
        fields = ".".join(["Id"] * (inv.at_most + 1))
        gs = [f"g{n}" for n in range(inv.at_most + 1)]
        out.append(
            f"-- invariant {inv.name!r}: viol_{ident}.{'.'.join(gs)} = robots {' < '.join(gs)} "
            f"at once in {{{', '.join(inv.of)}}}"
        )
        out.append(f"channel viol_{ident} : {fields}")
        checked.append((ident, inv.at_most, inv.of, inv.name))
    out.append("")

    out.append("Internal(i) = {" + ", ".join(f"{nm[e]}.i" for e in spec.events) + "}")
    comm = []
    for c, kind in spec.channels.items():
        if kind is ChannelKind.BROADCAST:
            comm.append(f"{{| {nm[c]} |}}")
        else:
            comm.append(f"{{ {nm[c]}.snd.rcv | snd <- Id, rcv <- Id, snd == i or rcv == i }}")
    out.append(f"Comm(i) = {_union(comm)}")
    for ident, at_most, _, _ in checked:
        gs = [f"g{n}" for n in range(at_most + 1)]
        stmts = [f"{g} <- Id" for g in gs] + [f"{a} < {b}" for a, b in itertools.pairwise(gs)]
        stmts.append(f"member(i, {{{', '.join(gs)}}})")
        out.append(f"Viol_{ident}(i) = {{ viol_{ident}.{'.'.join(gs)} | {', '.join(stmts)} }}")
    if checked:
        viols = _union([f"Viol_{ident}(i)" for ident, *_ in checked])
        out += [f"A(i, mon) = Union({{ Internal(i), Comm(i), if mon then {viols} else {{}} }})", ""]
    else:
        out += ["A(i, mon) = union(Internal(i), Comm(i))", ""]

    if cons is not None:
        sync, path = nm[cons.sync], nm[cons.path]
        behind = "{ h | h <- Id, Pos(h, snd) < Pos(h, i) }"
        out += [
            f"-- the consensus queue: Pos(h, r) is robot r's place in ring order h, h+1, ... (mod {k});",
            "-- Behind(i, snd): the heads for which robot snd comes before robot i",
            f"Pos(h, r) = (r + {k} - h) % {k}",
            f"Behind(i, snd) = union({behind}, {{{k}}})" if free else f"Behind(i, snd) = {behind}",
            "QUEUE(h) =",
            f"  ([] i : Id @ {sync}.i.h -> QUEUE(h)) []",
        ]
        if free:
            out.append(f"  ([] i : Id @ {sync}.i.{k} -> QUEUE(h)) []")
        if tagged:
            out += [
                f"  ([] i : Id @ {path}.i.true -> QUEUE((h + 1) % {k})) []",
                f"  ([] i : Id @ {path}.i.false -> QUEUE(h))",
                "",
            ]
        else:
            out += [f"  ([] i : Id @ {path}.i -> QUEUE((h + 1) % {k}))", ""]

    out += [f"ROBOT(i, mon) = ROBOT_{spec.initial}(i, mon)", ""]
    for s in spec.states:
        evs, comms = [], []
        for t in spec.outgoing(s):
            dst = f"ROBOT_{t.dst}(i, mon)"
            c = nm[t.label]
            if t.action is Action.EVENT:
                evs.append(f"({c}.i -> {dst})")
            elif cons is not None and t.label in (cons.sync, cons.path):
                comms.append(_queue_branch(spec, t, c, dst, k, free=free, tagged=tagged))
            elif spec.channels[t.label] is ChannelKind.BROADCAST:
                comms.append(
                    f"({c}.i -> {dst})" if t.action is Action.SEND else f"([] snd : diff(Id, {{i}}) @ {c}.snd -> {dst})"
                )
            else:
                comms.append(
                    f"([] rcv : diff(Id, {{i}}) @ {c}.i.rcv -> {dst})"
                    if t.action is Action.SEND
                    else f"([] snd : diff(Id, {{i}}) @ {c}.snd.i -> {dst})"
                )
        for ident, _, of, _ in checked:
            if s in of:
                comms.append(f"(mon & ([] ev : Viol_{ident}(i) @ ev -> ROBOT_{s}(i, mon)))")
        group = [evs[0] if len(evs) == 1 else "(" + " |~| ".join(evs) + ")"] if evs else []
        alts = group + comms or ["STOP"]
        out.append(f"ROBOT_{s}(i, mon) =")
        out += [f"  {a} []" for a in alts[:-1]] + [f"  {alts[-1]}", ""]

    hidden = _union([f"{{| {', '.join(nm[e] for e in spec.events)} |}}"] if spec.events else [])

    def swarm(mon: str) -> str:
        robots = f"|| i : Id @ [A(i, {mon})] ROBOT(i, {mon})"
        if cons is None:
            return robots
        return f"({robots}) [| {{| {nm[cons.sync]}, {nm[cons.path]} |}} |] QUEUE(0)"

    out += [
        f"SWARM = {swarm('false')}",
        "assert SWARM :[deadlock free [F]]",
        "",
        f"INTERNAL_EVENTS = {hidden}",
        "SWARM_HIDDEN = SWARM \\ INTERNAL_EVENTS",
        "assert SWARM_HIDDEN :[divergence free]",
    ]
    if checked:
        out += ["", f"SWARM_MON = {swarm('true')}"]
    for ident, at_most, of, name in checked:
        out += [
            "",
            f"-- {name!r}: at most {at_most} robot(s) in {{{', '.join(of)}}}; the only allowed trace over "
            f"{{| viol_{ident} |}} is <>",
            f"INV_{ident} = STOP",
            f"CHECK_{ident} = SWARM_MON \\ diff(Events, {{| viol_{ident} |}})",
            f"assert INV_{ident} [T= CHECK_{ident}",
        ]
    return "\n".join(out) + "\n"
