"""The dashboard's rendering: a :class:`Snapshot` drawn with rich, one pure function per panel."""

from __future__ import annotations

import math
from collections.abc import Sequence

from rich.console import Console, ConsoleOptions, Group, JustifyMethod, RenderableType, RenderResult
from rich.layout import Layout
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from swarmrt.core.consensus import queue
from swarmrt.ops.dashboard._snapshot import LinkCell, RobotRow, Snapshot, WorldView
from swarmrt.ops.dashboard._timeline import events_panel, help_panel, timeline_panel
from swarmrt.ops.dashboard._view import View

__all__ = ["FOOTER", "arena_map", "render", "sparkline"]

FOOTER = "q quit · p pause · 0-9 select · f filter · ↑↓ scroll · ←→ time · ? help"
SPARK = "▁▂▃▄▅▆▇█"
MAP_W = 36  # mini-map interior, in characters (a character is about twice as tall as wide)
MAP_H = 14
SIDE_W = MAP_W + 6  # the right-hand column (the arena with its border, in a panel), the faults
GOAL_CHAR = "░"
DECOY_CHAR = "o"
TARGET_CHAR = "T"
LOSS_RED = 0.20  # a link cell is red from this loss fraction on
LOSS_YELLOW = 0.05


def sparkline(values: Sequence[int | float], top: float | None = None) -> str:
    """``values`` as unicode bars, scaled to ``top`` (default: their maximum); zero is a space."""
    peak = top if top is not None else max(values, default=0)
    if peak <= 0:
        return " " * len(values)
    out = []
    for v in values:
        if v <= 0:
            out.append(" ")
        else:
            out.append(SPARK[min(len(SPARK) - 1, int(v / peak * (len(SPARK) - 1) + 0.5))])
    return "".join(out)


def arena_map(world: WorldView, width: int = MAP_W, height: int = MAP_H) -> list[str]:
    """The arena from above, border included: robots as digits, target ``T``, decoys ``o``, goal ``░``."""
    h = world.half
    grid = [[" "] * width for _ in range(height)]

    def cell(x: float, y: float) -> tuple[int, int]:
        col = int((x + h) / (2 * h) * width)
        row = int((h - y) / (2 * h) * height)
        return min(max(row, 0), height - 1), min(max(col, 0), width - 1)

    x0, y0, x1, y1 = world.goal
    (r_top, c_left), (r_bot, c_right) = cell(x0, y1), cell(x1, y0)
    for row in range(r_top, r_bot + 1):
        for col in range(c_left, c_right + 1):
            grid[row][col] = GOAL_CHAR
    for x, y, _ in world.decoys:
        row, col = cell(x, y)
        grid[row][col] = DECOY_CHAR
    if world.target is not None:
        row, col = cell(world.target[0], world.target[1])
        grid[row][col] = TARGET_CHAR
    for i, (x, y, _) in enumerate(world.robots):
        row, col = cell(x, y)
        grid[row][col] = str(i % 10)
    border = "+" + "-" * width + "+"
    return [border, *("|" + "".join(line) + "|" for line in grid), border]


def _secs(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}s"


def _span(seconds: float) -> str:
    """A duration: ``21.6 ms`` below a second, ``3.2s`` from there."""
    return f"{seconds * 1000:.1f} ms" if seconds < 1 else f"{seconds:.1f}s"


def _rel(snap: Snapshot, t: float | None) -> str:
    return "-" if t is None else f"{t - snap.t0:.2f}s"


_STATUS_STYLE = {"alive": "green", "crashed": "bold red", "stopped": "yellow", "unknown": "dim"}
_ROLE_STYLE = {"master": "bold magenta", "follower": "cyan", "candidate": "yellow"}


def _robots_table(snap: Snapshot, selected: int | None) -> Table:
    t = Table(title="robots", expand=True, title_justify="left")
    columns: tuple[tuple[str, JustifyMethod], ...] = (
        ("id", "right"),
        ("state", "left"),
        ("in state", "right"),
        ("round", "right"),
        ("role", "left"),
        ("queue", "right"),
        ("pose (x, y, θ)", "right"),
        ("sent/recv", "right"),
        ("status", "left"),
        ("last seen", "right"),
    )
    for name, justify in columns:
        t.add_column(name, justify=justify)
    for r in snap.robots:
        pose = "-" if r.pose is None else f"{r.pose[0]:+.2f} {r.pose[1]:+.2f} {math.degrees(r.pose[2]):+4.0f}°"
        msgs = "-" if r.stats is None else f"{r.stats.sent}/{r.stats.received}"
        ago = "-" if r.last_seen is None else f"{max(0.0, snap.now - r.last_seen):.1f}s ago"
        t.add_row(
            str(r.id),
            r.state if r.known and r.state else f"{r.state}?" if r.state else "?",
            _secs(r.in_state_s),
            "-" if r.round is None else str(r.round),
            Text(r.role, style=_ROLE_STYLE.get(r.role, "")),
            "-" if r.queue_pos is None else str(r.queue_pos),
            pose,
            msgs,
            Text(r.status, style=_STATUS_STYLE.get(r.status, "")),
            ago,
            style="reverse" if r.id == selected else None,
        )
    return t


def _meta_text(snap: Snapshot) -> str:
    """``(idle, ?, ✗)``: each robot's state; ``?`` unknown, ``✗`` stopped (out of the swarm)."""
    return ", ".join("?" if i in snap.unknown else "✗" if s is None else s for i, s in enumerate(snap.meta))


def _meta_panel(snap: Snapshot) -> Panel:
    meta = _meta_text(snap)
    lines: list[Text] = []
    if snap.ended is not None:
        spans = [(a, snap.ended if b is None else min(b, snap.ended)) for a, b in snap.illegal]
        seen = (
            f"the meta-state was seen illegal {len(spans)} time{'s' if len(spans) != 1 else ''}, "
            f"{_span(sum(b - a for a, b in spans))} in all"
            if spans
            else "the meta-state was never seen illegal"
        )
        lines.append(Text(f"RUN ENDED at {snap.ended - snap.t0:.1f}s: {seen}", style="bold white on blue"))
        lines.append(Text(f"last meta-state ({meta}) · the supervisor's verdicts below", style="dim"))
        return Panel(Group(*lines), title="meta-state", title_align="left")
    if snap.unknown and not snap.broken:
        who = ", ".join(map(str, snap.unknown))
        robots = f"robot {who}'s state is" if len(snap.unknown) == 1 else f"robots {who}' states are"
        names = ", ".join(inv.name for inv in snap.invariants) or "no invariants"
        verb = "holds" if len(snap.invariants) == 1 else "hold"
        text = f"UNKNOWN ({meta}): {robots} unknown (never heard of, or down without a stop); "
        lines.append(Text(text + f"among the others {names} {verb}", style="bold black on yellow"))
        return Panel(Group(*lines), title="meta-state", title_align="left")
    if not snap.invariants:
        lines.append(Text(f"({meta}): no invariants in this design", style="bold"))
    elif snap.legal:
        names = ", ".join(inv.name for inv in snap.invariants)
        verb = "holds" if len(snap.invariants) == 1 else "hold"
        lines.append(Text(f"LEGAL ({meta}): {names} {verb}", style="bold green"))
    else:
        for inv in snap.broken:
            robots = ", ".join(map(str, inv.robots))
            of = ", ".join(inv.of)
            text = f"ILLEGAL ({meta}): {inv.name} broken by robots {robots} in {{{of}}}, at most {inv.at_most}"
            if snap.unknown:
                text += f" (and {len(snap.unknown)} robot{'s' if len(snap.unknown) > 1 else ''} unknown)"
            lines.append(Text(text, style="bold white on red"))
        for inv in snap.invariants:
            if inv.legal:
                lines.append(Text(f"{inv.name} holds", style="green"))
    return Panel(Group(*lines), title="meta-state", title_align="left")


_BAD_VERDICTS = frozenset({"illegal-meta-state", "two-masters", "foreign-path", "queue-regression", "crash"})
_WARN_VERDICTS = frozenset({"stall", "unconfirmed-path", "round-without-master", "lost-event", "bad-event"})


def _verdicts_panel(snap: Snapshot) -> Panel:
    lines: list[Text] = []
    if not snap.verdicts:
        lines.append(Text("(none)" if snap.ended is not None else "(none yet)", style="dim"))
    for v in snap.verdicts:
        style = "red" if v.verdict in _BAD_VERDICTS else ("yellow" if v.verdict in _WARN_VERDICTS else "")
        lines.append(
            Text(f"{_rel(snap, v.at):>7} {v.verdict}: {v.text}", style=style, no_wrap=True, overflow="ellipsis")
        )
    return Panel(Group(*lines), title="verdicts", title_align="left")


def _rounds_table(snap: Snapshot) -> RenderableType:
    if not snap.has_consensus:
        return Panel(Text("no consensus block in this design", style="dim"), title="consensus", title_align="left")
    t = Table(title="consensus rounds", expand=True, title_justify="left")
    for name in ("round", "master", "started", "decided", "duration", f"{snap.path_channel} sent"):
        t.add_column(name, justify="right")
    for rd in snap.rounds:
        dur = rd.duration
        t.add_row(
            str(rd.round),
            "?" if rd.master is None else str(rd.master),
            _rel(snap, rd.started),
            _rel(snap, rd.decided),
            "-" if dur is None else f"{dur * 1000:.0f} ms",
            _rel(snap, rd.path_sent),
        )
    if not snap.rounds:
        t.add_row("-", "-", "-", "-", "-", "-")
    return t


def _map_panel(snap: Snapshot) -> Panel:
    w = snap.world
    if w is None:
        return Panel(Text("no world: no world/state seen", style="dim"), title="arena", title_align="left")
    body = Text("\n".join(arena_map(w)))
    for ch, style in ((TARGET_CHAR, "bold red"), (GOAL_CHAR, "green"), (DECOY_CHAR, "blue")):
        body.highlight_words([ch], style=style)
    title = f"arena · episode {w.episode} · t {w.time:.1f}s" + (" · in goal" if w.in_goal else "")
    return Panel(body, title=title, title_align="left", expand=False)


def _recent_rate(counts: Sequence[int], bucket_s: float, n: int = 5) -> float:
    """Messages per second over the last ``n`` buckets (the current one is still filling)."""
    recent = counts[-n:]
    return sum(recent) / (len(recent) * bucket_s) if recent else 0.0


def _link_text(cell: LinkCell | None, diagonal: bool) -> Text:
    """``4ms 0%``: the mean delay and the loss; ``·`` without traffic, ``—`` on the diagonal."""
    if diagonal:
        return Text("—", style="dim")
    loss = None if cell is None else cell.loss
    if cell is None or loss is None:
        return Text("·", style="dim")
    delay = "-" if cell.delay_ms is None else f"{cell.delay_ms:.0f}ms"
    style = "red" if loss >= LOSS_RED else ("yellow" if loss >= LOSS_YELLOW else "")
    if cell.stale:
        style = f"{style} dim".strip()
    return Text(f"{delay} {loss:.0%}", style=style)


def _network_panel(snap: Snapshot) -> Panel:
    """Per robot: its message rates (sparklines) and, as a sender, its row of the link matrix."""
    width = len(next(iter(snap.rates_out.values()), ()))
    t = Table.grid(padding=(0, 1))
    t.add_column(justify="right", no_wrap=True)
    t.add_column(no_wrap=True, min_width=width)
    t.add_column(justify="right", no_wrap=True)
    t.add_column(no_wrap=True, min_width=width)
    t.add_column(justify="right", no_wrap=True)
    t.add_column(no_wrap=True)  # the rule between the rates and the matrix
    for _ in range(snap.k):
        t.add_column(justify="right", no_wrap=True)
    top = max((max(v, default=0) for v in (*snap.rates_out.values(), *snap.rates_in.values())), default=0)
    rule = Text("│", style="dim")
    t.add_row(
        Text("id", style="bold"),
        Text("out", style="bold"),
        "",
        Text("in", style="bold"),
        "",
        rule,
        *(Text(f"to {j}", style="bold") for j in range(snap.k)),
    )
    for i in range(snap.k):
        out = snap.rates_out.get(i, ())
        inn = snap.rates_in.get(i, ())
        t.add_row(
            str(i),
            Text(sparkline(out, top), style="magenta"),
            f"{_recent_rate(out, snap.bucket_s):.1f}/s",
            Text(sparkline(inn, top), style="cyan"),
            f"{_recent_rate(inn, snap.bucket_s):.1f}/s",
            rule,
            *(_link_text(snap.link(i, j), i == j) for j in range(snap.k)),
        )
    span = width * snap.bucket_s
    return Panel(
        t,
        title=f"network · msgs seen on the bus per {snap.bucket_s:g}s, last {span:g}s",
        title_align="left",
        subtitle=f"links row → column: delay, loss · last {snap.link_window_s:g}s",
        subtitle_align="right",
        expand=False,
    )


def _faults_panel(snap: Snapshot) -> Panel:
    """The faults in force (from the robots' heartbeats), the skewed clocks, the last commands seen."""
    lines: list[RenderableType] = []
    if not snap.faults:
        lines.append(Text("none", style="dim"))
    else:
        t = Table.grid(padding=(0, 1), expand=True)
        t.add_column(ratio=1)
        t.add_column(justify="right", no_wrap=True)
        t.add_column(no_wrap=True)
        t.add_row(*(Text(h, style="dim") for h in ("in force", "left", "robots")))
        for f in snap.faults:
            robots = "all" if len(f.robots) == snap.k > 1 else ",".join(map(str, f.robots))
            t.add_row(
                Text.assemble((f.id, "bold"), " ", (f.text, "yellow")),
                "∞" if f.left_s is None else f"{f.left_s:.1f}s",
                robots,
            )
        lines.append(t)
    for r in snap.skewed:
        assert r.stats is not None
        lines.append(Text(f"robot {r.id} clock {r.stats.skew_ms:+.0f} ms", style="yellow"))
    if snap.commands:
        lines.append(Text("commands seen", style="dim"))
    for c in snap.commands:
        age = max(0.0, snap.now - c.at)
        lines.append(Text(f"{age:.1f}s ago {c.text}", no_wrap=True, overflow="ellipsis"))
    title = f"faults · {len(snap.faults)} in force" if snap.faults else "faults"
    return Panel(Group(*lines), title=title, title_align="left")


def _detail_panel(snap: Snapshot, r: RobotRow) -> Panel:
    q = "-" if r.round is None else " ".join(map(str, queue(r.round, snap.k)))
    pose = "-" if r.pose is None else f"{r.pose[0]:+.3f}, {r.pose[1]:+.3f} m, {math.degrees(r.pose[2]):+.1f}°"
    lines = [
        f"state {r.state or '?'} for {_secs(r.in_state_s)}",
        f"last event {r.label or '-'}",
        f"round {'-' if r.round is None else r.round} · role {r.role}",
        f"queue position {'-' if r.queue_pos is None else r.queue_pos} of [{q}]",
        f"pose {pose}",
        f"{r.status} · restarts {r.restarts} · seen at {_rel(snap, r.last_seen)}",
    ]
    st = r.stats
    if st is None:
        lines.append("no heartbeat yet")
    else:
        ago = max(0.0, snap.now - st.at)
        lines.append(f"heartbeat {ago:.1f}s ago{', stale' if st.stale else ''} · {st.state}")
        lines.append(f"clock {st.skew_ms:+.0f} ms · rejected {st.rejected}")
        lines.append(f"its own: sent {st.sent} · received {st.received}")
    return Panel(Text("\n".join(lines)), title=f"robot {r.id}", title_align="left", width=SIDE_W)


def render(snap: Snapshot, view: View | None = None, *, height: int | None = None, mode: str = "") -> RenderableType:
    """The whole dashboard for ``snap`` as ``view`` (default: nothing selected) chooses, top to bottom.

    Below the robots and the meta-state, the left column holds the state timeline, the event
    log, the verdicts, the network panel (rates and the link matrix) and the consensus rounds;
    the right one the arena -- or the selected robot's detail in its place -- and the faults.
    ``view.help`` shows the help screen instead.  ``mode`` is said in the header (a replay's
    position and speed).  With ``height`` (a terminal's) the frame is exactly that tall: what
    does not fit is cut from the bottom of the columns (the oldest rounds, the last commands)
    and the footer stays on the last line.  Without it, the frame is as tall as it needs.
    """
    view = view or View()
    swarm_t = "-" if snap.swarm_t is None else f"{snap.swarm_t:.1f}s"
    head = Text.assemble(
        ("swarmrt dash", "bold"),
        (f" · {mode}", "bold cyan") if mode else "",
        f" · design {snap.design}",
        f" · swarm {snap.swarm}" if snap.swarm else "",
        f" · k={snap.k} · swarm t={swarm_t} · transitions {snap.transitions}",
        f" · rejected {snap.rejected}" if snap.rejected else "",
        f" · ignored {snap.ignored}" if snap.ignored else "",
        f" · bad keys {snap.bad_keys}" if snap.bad_keys else "",
        f" · errors {snap.errors}" if snap.errors else "",
    )
    selected = view.selected
    robot = snap.robot(selected) if selected is not None else None
    footer = Text(FOOTER, style="dim")
    if view.paused:
        footer = Text.assemble(("PAUSED", "bold black on yellow"), " ", footer)
    if view.help:
        body: RenderableType = Group(head, help_panel(view.speed is not None))
    else:
        columns = Table.grid(expand=True, padding=(0, 1))
        columns.add_column(ratio=1)
        columns.add_column(max_width=SIDE_W)
        columns.add_row(
            Group(
                timeline_panel(snap, view),
                events_panel(snap, view),
                _verdicts_panel(snap),
                _network_panel(snap),
                _rounds_table(snap),
            ),
            Group(_map_panel(snap) if robot is None else _detail_panel(snap, robot), _faults_panel(snap)),
        )
        body = Group(head, _robots_table(snap, selected), _meta_panel(snap), columns)
    if height is None:
        return Group(body, footer)
    frame = Layout()
    frame.split_column(Layout(body, name="body"), Layout(footer, name="footer", size=1))
    return _Sized(frame, max(2, height))


class _Sized:
    """``renderable`` drawn exactly ``height`` lines tall (a :class:`Layout` fills the height it is given)."""

    def __init__(self, renderable: RenderableType, height: int) -> None:
        self.renderable = renderable
        self.height = height

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        yield from console.render(self.renderable, options.update(height=self.height))
