"""The spec contract: one robot FSM, written once in YAML, loaded into frozen values.

A document names the robot's states, its initial state, its channels and its
transitions.  Each transition carries exactly one action:

* ``event: NAME``   -- internal to the robot, hidden in the CSP view;
* ``send: CHANNEL`` -- ``c!x`` in CSP; on a broadcast channel every other robot
  must take a ``receive`` at the same time, on a unicast channel exactly one;
* ``receive: CHANNEL`` -- ``c?x``; never fires alone.

``invariants`` say which meta-states are illegal (``at_most: N, of: [states]``),
``progress`` names the labels whose occurrence means the swarm got something done,
and ``timing`` holds substrate profiles (Table I of the paper): for each profile a
map ``"from->to": [mean_ms, delta_ms]``.

Loading validates everything and raises :class:`SpecError` naming the file, the
line, the key path and the bad value.  Nothing here does I/O except
:func:`load_spec`, which reads the file it is given.
"""

from __future__ import annotations

from swarmrt.core.spec._model import (
    Action,
    ChannelKind,
    ConsensusBlock,
    Invariant,
    Spec,
    SpecWarning,
    Transition,
    unreachable_states,
)
from swarmrt.core.spec._parse import MAX_AT_MOST, MAX_LABEL, MAX_NAME, MAX_ROBOTS, load_spec, parse_spec, read_text

__all__ = [
    "MAX_AT_MOST",
    "MAX_LABEL",
    "MAX_NAME",
    "MAX_ROBOTS",
    "Action",
    "ChannelKind",
    "ConsensusBlock",
    "Invariant",
    "Spec",
    "SpecWarning",
    "Transition",
    "load_spec",
    "parse_spec",
    "read_text",
    "unreachable_states",
]
