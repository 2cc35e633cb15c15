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
* ``_view``     -- :class:`View`: what the operator chose to look at, changed by key presses.
* ``_history``  -- :class:`History`: the event log, each robot's states over time, the illegal intervals.
* ``_timeline`` -- the state timeline, the event log and the help screen, drawn.
* ``_beats``    -- the robots' heartbeats as kept: the link matrix and the faults in force.

"""

from __future__ import annotations

from swarmrt.ops.dashboard._history import History
from swarmrt.ops.dashboard._model import DEFAULT_GOAL, DEFAULT_HALF, Model
from swarmrt.ops.dashboard._render import FOOTER, arena_map, render, sparkline
from swarmrt.ops.dashboard._snapshot import (
    CommandRow,
    FaultRow,
    InvariantStatus,
    LinkCell,
    LogRow,
    RobotRow,
    RobotStats,
    RoundRow,
    Snapshot,
    VerdictRow,
    WorldView,
)
from swarmrt.ops.dashboard._timeline import log_rows, state_at, timeline_lines
from swarmrt.ops.dashboard._view import FILTERS, SPEEDS, View, decode

__all__ = [
    "DEFAULT_GOAL",
    "DEFAULT_HALF",
    "FILTERS",
    "FOOTER",
    "SPEEDS",
    "CommandRow",
    "FaultRow",
    "History",
    "InvariantStatus",
    "LinkCell",
    "LogRow",
    "Model",
    "RobotRow",
    "RobotStats",
    "RoundRow",
    "Snapshot",
    "VerdictRow",
    "View",
    "WorldView",
    "arena_map",
    "decode",
    "log_rows",
    "render",
    "sparkline",
    "state_at",
    "timeline_lines",
]
