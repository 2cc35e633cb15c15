"""A spec written back as YAML, with each transition's reading, and the repaired robot in the paper's names.

:func:`to_yaml` writes a document :func:`~swarmrt.core.spec.parse_spec` loads to an
equal spec, in the style of ``robots/specs/paper_flawed.yaml``; :func:`corrected_equations`
prints the robot as CSP equations in the names of the paper's Eq. (2) and (3).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

import yaml

from swarmrt.core.spec import Action, ChannelKind, Spec, Transition
from swarmrt.verify._repair_rewrite import _fresh
from swarmrt.verify.csp import csp_equations

__all__ = ["PAPER_CHANNELS", "PAPER_EVENTS", "PAPER_PROCESSES", "corrected_equations", "to_yaml"]

# Names of Eq. (2)/(3) of the paper, used where the spec has these states and events.
PAPER_PROCESSES = {"idle": "R", "path_finding": "P", "path_following": "F"}
PAPER_EVENTS = {"locate": "l", "detect": "d", "reject": "¬d", "transported": "t"}
PAPER_CHANNELS = {"path": "c"}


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
