"""The live dashboard's pure core: a model of a running swarm and its rendering with rich.

``swarmrt dash`` (:mod:`swarmrt.ops.dash`) subscribes to a swarm's transitions, liveliness
tokens, verdicts, protocol messages, the robots' heartbeats (``STATS``), the
operator's fault commands and the world's state, and feeds them to a
:class:`Model`; a few times a second it takes a :class:`Snapshot` and draws it
with :func:`render`.  Nothing here does I/O or reads a clock: every input carries
its time (``now``, seconds on any one clock, e.g. the wall clock), so a test feeds
sealed envelopes and compares the text.

* ``_model``    -- :class:`Model`: the state folded from the swarm's messages (what it derives is told there).
* ``_snapshot`` -- :class:`Snapshot` and its rows: the frozen picture of one moment.
* ``_render``   -- :func:`render`: the snapshot drawn with rich, one pure function per panel.
"""

from __future__ import annotations

from swarmrt.ops.dashboard._model import DEFAULT_GOAL, DEFAULT_HALF, Model
from swarmrt.ops.dashboard._render import FOOTER, arena_map, render, sparkline
from swarmrt.ops.dashboard._snapshot import (
    CommandRow,
    FaultRow,
    InvariantStatus,
    LinkCell,
    RobotRow,
    RobotStats,
    RoundRow,
    Snapshot,
    VerdictRow,
    WorldView,
)

__all__ = [
    "DEFAULT_GOAL",
    "DEFAULT_HALF",
    "FOOTER",
    "CommandRow",
    "FaultRow",
    "InvariantStatus",
    "LinkCell",
    "Model",
    "RobotRow",
    "RobotStats",
    "RoundRow",
    "Snapshot",
    "VerdictRow",
    "WorldView",
    "arena_map",
    "render",
    "sparkline",
]
