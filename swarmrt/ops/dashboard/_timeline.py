"""The panels of the recent past: the per-robot state timeline, the event log and the help screen (pure).

The timeline has one lane per FSM state, in the spec's order, and a last lane ``?`` for the
time a robot's state was unknown (down without a stop).  Each column is a slice of time; a
robot's digit marks the lane of the state it was in at that slice's middle (``*`` when
several robots share it), and the columns in which the meta-state was illegal are drawn on
red.  Times are seconds from the snapshot's ``t0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from rich.console import Console, ConsoleOptions, Group, RenderResult
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from swarmrt.ops.dashboard._snapshot import LogRow, Snapshot
from swarmrt.ops.dashboard._view import HELP, View

__all__ = ["UNKNOWN_LANE", "events_panel", "help_panel", "log_rows", "state_at", "timeline_lines", "timeline_panel"]

UNKNOWN_LANE = "?"
LOG_ROWS = 8  # rows the event log shows
ILLEGAL_STYLE = "on red"
_KIND_STYLE = {"state": "", "verdict": "yellow", "presence": "cyan", "fault": "magenta", "run": "bold"}


def state_at(lane: Sequence[tuple[float, str | None]], t: float) -> tuple[bool, str | None]:
    """Where a lane was at ``t``: ``(False, None)`` before its first entry, else ``(True, state)`` (None: unknown)."""
    found: tuple[bool, str | None] = (False, None)
    for since, state in lane:
        if since > t:
            break
        found = (True, state)
    return found


def _illegal_in(snap: Snapshot, lo: float, hi: float) -> bool:
    """Was the meta-state illegal at some time in ``[lo, hi)`` (so an interval shorter than a column shows)?"""
    return any(a < hi and (snap.now if b is None else b) > lo for a, b in snap.illegal)


def timeline_span(snap: Snapshot, view: View) -> float:
    """The seconds the timeline spans: the view's, or all of an ended run that is shorter."""
    if snap.ended is not None and view.back_s == 0:
        return max(1.0, min(view.span_s, snap.ended - snap.t0))
    return view.span_s


def timeline_end(snap: Snapshot, view: View) -> float:
    """The time the timeline ends at: now (or the run's end), ``view.back_s`` earlier; it never starts before ``t0``."""
    end = snap.now if snap.ended is None else min(snap.now, snap.ended)
    return max(snap.t0 + view.span_s, end - view.back_s)


def timeline_lines(snap: Snapshot, width: int, view: View) -> list[Text]:
    """The timeline ``width`` characters wide: a line per lane, then the time axis.

    Only the selected robot's lanes are drawn when one is selected, every robot's otherwise.
    """
    lanes = (*snap.states, UNKNOWN_LANE)
    label_w = max(len(s) for s in lanes) + 1
    cols = max(8, width - label_w)
    span = timeline_span(snap, view)
    end = timeline_end(snap, replace(view, span_s=span))
    start = end - span
    dt = span / cols
    robots = (
        [view.selected] if view.selected is not None and view.selected < len(snap.lanes) else range(len(snap.lanes))
    )
    marks: list[list[str]] = [[" "] * cols for _ in lanes]
    red = [False] * cols
    for c in range(cols):
        t = start + (c + 0.5) * dt
        red[c] = start + c * dt <= snap.now and _illegal_in(snap, start + c * dt, start + (c + 1) * dt)
        for i in robots:
            seen, state = state_at(snap.lanes[i], t)
            if not seen or t > snap.now:
                continue
            row = lanes.index(state) if state in snap.states else len(lanes) - 1
            marks[row][c] = str(i % 10) if marks[row][c] == " " else "*"
    out: list[Text] = []
    for row, name in enumerate(lanes):
        line = Text(name.rjust(label_w - 1) + " ", style="dim" if name == UNKNOWN_LANE else "")
        for c in range(cols):
            ch = marks[row][c]
            style = ILLEGAL_STYLE if red[c] else ("bold" if ch != " " else "")
            line.append(ch if ch != " " or not red[c] else " ", style=style)
        out.append(line)
    left, right = f"{start - snap.t0:.0f}s", f"{end - snap.t0:.0f}s"
    axis = " " * label_w + left + " " * max(1, cols - len(left) - len(right)) + right
    out.append(Text(axis, style="dim"))
    return out


class _Timeline:
    """The timeline as a renderable: drawn as wide as it is given."""

    def __init__(self, snap: Snapshot, view: View) -> None:
        self.snap = snap
        self.view = view

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        yield Group(*timeline_lines(self.snap, options.max_width, self.view))


def timeline_panel(snap: Snapshot, view: View) -> Panel:
    """The state timeline in a panel, titled with whose lanes it draws and whether it follows now."""
    who = "every robot" if view.selected is None else f"robot {view.selected}"
    where = "" if view.back_s == 0 else f" · {view.back_s:g}s back (G: now)"
    title = f"timeline · {who} · last {timeline_span(snap, view):.3g}s{where} · red: illegal meta-state"
    if not snap.states:
        return Panel(Text("no states", style="dim"), title=title, title_align="left")
    return Panel(_Timeline(snap, view), title=title, title_align="left")


def log_rows(snap: Snapshot, view: View, rows: int = LOG_ROWS) -> tuple[list[LogRow], int, int]:
    """The event log's rows to show, with how many (filtered) rows are older and newer than them.

    The filter keeps one kind (``view.filter``, ``all``: every kind) and, with a robot selected,
    that robot's rows and the swarm's (those about no one robot).
    """
    kept = [
        r
        for r in snap.log
        if (view.filter == "all" or r.kind == view.filter)
        and (view.selected is None or r.robot is None or r.robot == view.selected)
    ]
    scroll = min(view.scroll, max(0, len(kept) - rows))
    end = len(kept) - scroll
    start = max(0, end - rows)
    return kept[start:end], start, scroll


def events_panel(snap: Snapshot, view: View, rows: int = LOG_ROWS) -> Panel:
    """The event log: the newest rows (or, scrolled, older ones), each with its time from ``t0``."""
    shown, older, newer = log_rows(snap, view, rows)
    lines: list[Text] = []
    if not shown:
        lines.append(Text("(none yet)" if not snap.log else "(none match the filter)", style="dim"))
    for r in shown:
        style = "bold red" if r.bad else _KIND_STYLE.get(r.kind, "")
        lines.append(
            Text(f"{r.at - snap.t0:>7.2f}s {r.kind:<8} {r.text}", style=style, no_wrap=True, overflow="ellipsis")
        )
    parts = ["events", f"filter {view.filter}"]
    if view.selected is not None:
        parts.append(f"robot {view.selected}")
    if newer:
        parts.append(f"↓ {newer} newer (G: follow)")
    sub = f"{older} older" if older else None
    return Panel(Group(*lines), title=" · ".join(parts), title_align="left", subtitle=sub, subtitle_align="right")


def help_panel(replay: bool) -> Panel:
    """The help screen: every key and what it does."""
    t = Table.grid(padding=(0, 2))
    t.add_column(style="bold", no_wrap=True)
    t.add_column()
    for key, what in HELP:
        if key.startswith("+") and not replay:
            what = "(in a replay: faster / slower)"
        t.add_row(key, what)
    notes = Text(
        "\nThe meta-state is UNKNOWN while any robot's state is unknown (down without a stop: crashed, "
        "or cut off by a partition), ILLEGAL when the robots that are known already break an invariant, "
        "and ENDED once the run is over. Times are seconds from the run's start; swarm t is the newest "
        "HLC stamp on the robots' frames. sent/recv are each robot's own counters (its heartbeat), "
        "since it last started.",
        style="dim",
    )
    return Panel(Group(t, notes), title="help · ? or Esc closes", title_align="left")
