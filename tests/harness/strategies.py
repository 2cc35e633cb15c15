"""Hypothesis strategies for random, valid swarm specs.

``specs()`` draws a spec document (2..5 states, 0..2 channels of random kinds,
1..8 distinct transitions mixing event/send/receive, 0..2 invariants, 0..2
progress labels, 1..4 robots; the bounds are parameters, and ``min_channels``
/ ``min_transitions`` steer towards richer specs), dumps it to YAML and loads
it through the real :func:`swarmrt.core.spec.parse_spec`, so every example is a
spec the loader accepts.
Unreachable states are legal (the loader warns); the warning is silenced here.

State names come from a pool that includes Promela keywords and names that
collide with the exporter's own identifiers, to keep exports honest.

    from harness.strategies import dump_spec, specs

    @given(specs(), st.integers(2, 4))
    def test_something(spec: Spec, k: int) -> None: ...
"""

from __future__ import annotations

import warnings
from typing import Any

import yaml
from hypothesis import strategies as st

from swarmrt.core.spec import Spec, SpecWarning, parse_spec

__all__ = ["dump_spec", "spec_documents", "specs"]

# Promela keywords, SPIN/pan identifiers and the exporter's own names are all fine as state names.
STATE_NAMES = ("idle", "busy", "do", "od", "skip", "init", "robot", "swarm", "S_idle", "now", "true", "timeout", "_x")
EVENT_NAMES = ("go", "stop", "tick")
CHANNEL_NAMES = ("c", "path")


@st.composite
def spec_documents(
    draw: st.DrawFn,
    max_states: int = 5,
    max_channels: int = 2,
    max_transitions: int = 8,
    max_invariants: int = 2,
    max_robots: int = 4,
    min_channels: int = 0,
    min_transitions: int = 1,
) -> dict[str, Any]:
    """A valid spec document as plain values, ready for ``yaml.safe_dump``."""
    states: list[str] = draw(st.lists(st.sampled_from(STATE_NAMES), min_size=2, max_size=max_states, unique=True))
    names = list(CHANNEL_NAMES[: draw(st.sampled_from(range(min_channels, min(max_channels, len(CHANNEL_NAMES)) + 1)))])
    channels = {c: draw(st.sampled_from(["broadcast", "unicast"])) for c in names}
    actions = ["event", "event", "send", "receive"] if channels else ["event"]
    initial = draw(st.sampled_from(states[:1] * len(states) + states))  # mostly the first
    # Grow the table mostly from states already reached, so that most of it is live.
    size = draw(st.sampled_from(range(min_transitions, max_transitions + 1)))
    reached = [initial]
    rows: list[tuple[str, str, str, str]] = []
    for _ in range(size):
        src = draw(st.sampled_from(reached if draw(st.integers(0, 3)) else states))
        action = draw(st.sampled_from(actions))
        label = draw(st.sampled_from(EVENT_NAMES if action == "event" else names))
        dst = draw(st.sampled_from(states))
        if (src, action, label, dst) not in rows:
            rows.append((src, action, label, dst))
            reached += [dst] if dst not in reached else []
    # A send nobody can receive is dull: usually give it a receiver waiting in a reached state.
    for c in names:
        sent = any(a == "send" and lab == c for _, a, lab, _ in rows)
        heard = any(a == "receive" and lab == c for _, a, lab, _ in rows)
        if sent and not heard and len(rows) < max_transitions and draw(st.integers(0, 3)):
            rows.append((draw(st.sampled_from(reached)), "receive", c, draw(st.sampled_from(states))))
        # ... and sometimes a second way to receive it from the same state (receivers' choices multiply).
        heard_at = [src for src, a, lab, _ in rows if a == "receive" and lab == c]
        if heard_at and len(rows) < max_transitions and not draw(st.integers(0, 2)):
            twin = (heard_at[0], "receive", c, draw(st.sampled_from(states)))
            rows += [twin] if twin not in rows else []
    transitions = [{"from": src, action: label, "to": dst} for src, action, label, dst in rows]
    invariants = [
        {
            "name": f"inv{n}",
            "at_most": draw(st.integers(0, 3)),
            "of": draw(st.lists(st.sampled_from(states), min_size=1, max_size=len(states), unique=True)),
        }
        for n in range(draw(st.sampled_from(range(max_invariants + 1))))
    ]
    labels = sorted({label for _, action, label, _ in rows if action != "receive"})
    progress = draw(st.lists(st.sampled_from(labels), max_size=2, unique=True)) if labels else []
    doc: dict[str, Any] = {
        "name": "random",
        "robots": draw(st.integers(1, max_robots)),
        "initial": initial,
        "states": states,
        "transitions": transitions,
    }
    if channels:
        doc["channels"] = channels
    if invariants:
        doc["invariants"] = invariants
    if progress:
        doc["progress"] = progress
    return doc


def _load(doc: dict[str, Any]) -> Spec:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SpecWarning)
        return parse_spec(yaml.safe_dump(doc, sort_keys=False), file="<hypothesis>")


def specs(
    max_states: int = 5,
    max_channels: int = 2,
    max_transitions: int = 8,
    max_invariants: int = 2,
    max_robots: int = 4,
    min_channels: int = 0,
    min_transitions: int = 1,
) -> st.SearchStrategy[Spec]:
    """Random valid specs, loaded through :func:`parse_spec`."""
    docs = spec_documents(
        max_states, max_channels, max_transitions, max_invariants, max_robots, min_channels, min_transitions
    )
    return docs.map(_load)


def dump_spec(spec: Spec) -> str:
    """The spec back as a YAML document (without timing), for failure messages."""
    doc: dict[str, Any] = {
        "name": spec.name,
        "robots": spec.robots,
        "initial": spec.initial,
        "states": list(spec.states),
        "channels": {c: k.value for c, k in spec.channels.items()},
        "transitions": [{"from": t.src, t.action.value: t.label, "to": t.dst} for t in spec.transitions],
        "invariants": [{"name": i.name, "at_most": i.at_most, "of": list(i.of)} for i in spec.invariants],
        "progress": list(spec.progress),
    }
    text: str = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    return text
