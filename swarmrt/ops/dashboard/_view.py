"""What the operator chose to look at: a value, changed by key presses, that :func:`render` draws with.

:class:`View` is pure: :meth:`View.key` returns the view after one key, so the keys are tested
without a terminal.  :func:`decode` turns the bytes a terminal sends (arrow keys are escape
sequences) into key names.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["FILTERS", "HELP", "SPEEDS", "View", "decode"]

FILTERS = ("all", "state", "verdict", "presence", "fault")  # the event log's filters, in the order f cycles
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)  # a replay's speeds, + and - step through them
PAGE = 10  # rows PgUp and PgDn move the event log by
STEP = 0.25  # of the timeline's span, which h and l (the arrows) move it by

HELP: tuple[tuple[str, str], ...] = (
    ("q", "quit"),
    ("p, space", "pause the picture (the model keeps up underneath)"),
    ("0-9", "select a robot: its detail, its lanes and its events (again: deselect)"),
    ("f", "filter the event log: " + " → ".join(FILTERS)),
    ("k ↑ / j ↓", "scroll the event log back / forward (PgUp, PgDn: a page)"),
    ("h ← / l →", "move the timeline back / forward in time"),
    ("G, End", "follow the newest again (log and timeline)"),
    ("+ / -", "replay only: faster / slower"),
    ("?, Esc", "this help / close it"),
)

_SEQUENCES = {
    "\x1b[A": "up",
    "\x1b[B": "down",
    "\x1b[C": "right",
    "\x1b[D": "left",
    "\x1b[5~": "pgup",
    "\x1b[6~": "pgdn",
    "\x1b[F": "end",
    "\x1b[4~": "end",
    "\x1bOA": "up",
    "\x1bOB": "down",
    "\x1bOC": "right",
    "\x1bOD": "left",
}


def decode(data: str) -> list[str]:
    """The keys in ``data``: single characters as they are, arrows and pages by name, a lone escape as ``esc``.

    An escape sequence this does not know is dropped whole (up to its final letter or ``~``).
    """
    keys: list[str] = []
    i = 0
    while i < len(data):
        if data[i] != "\x1b":
            keys.append(data[i])
            i += 1
            continue
        for seq, name in _SEQUENCES.items():
            if data.startswith(seq, i):
                keys.append(name)
                i += len(seq)
                break
        else:
            if i + 1 >= len(data) or data[i + 1] not in "[O":
                keys.append("esc")
                i += 1
                continue
            j = i + 2
            while j < len(data) and not (data[j].isalpha() or data[j] == "~"):
                j += 1
            i = j + 1
    return keys


@dataclass(frozen=True)
class View:
    """The operator's choices: the robot selected, paused or not, help shown, the log's filter and scroll.

    ``scroll`` is how many (filtered) rows back from the newest the event log ends, 0 following
    the newest; ``back_s`` how many seconds before now the timeline ends, 0 following now;
    ``span_s`` the seconds the timeline spans.  ``speed`` is a replay's speed (None: live).
    ``quit`` is set by ``q``.
    """

    selected: int | None = None
    paused: bool = False
    help: bool = False
    filter: str = "all"
    scroll: int = 0
    back_s: float = 0.0
    span_s: float = 60.0
    speed: float | None = None
    quit: bool = False

    def key(self, key: str, k: int) -> View:
        """The view after ``key`` (a character or a name from :func:`decode`), in a swarm of ``k`` robots."""
        if key in ("q", "Q"):
            return replace(self, quit=True)
        if key == "?":
            return replace(self, help=not self.help)
        if key == "esc":
            return replace(self, help=False)
        if key in ("p", "P", " "):
            return replace(self, paused=not self.paused)
        if key.isdigit() and len(key) == 1:
            n = int(key)
            if n >= k:
                return self
            return replace(self, selected=None if self.selected == n else n, scroll=0)
        if key == "f":
            return replace(self, filter=FILTERS[(FILTERS.index(self.filter) + 1) % len(FILTERS)], scroll=0)
        moves = {"k": 1, "up": 1, "j": -1, "down": -1, "pgup": PAGE, "pgdn": -PAGE}
        if key in moves:
            return replace(self, scroll=max(0, self.scroll + moves[key]))
        if key in ("h", "left"):
            return replace(self, back_s=self.back_s + STEP * self.span_s)
        if key in ("l", "right"):
            return replace(self, back_s=max(0.0, self.back_s - STEP * self.span_s))
        if key in ("G", "end"):
            return replace(self, scroll=0, back_s=0.0)
        if key in ("+", "=", "-") and self.speed is not None:
            return replace(self, speed=_step(self.speed, 1 if key != "-" else -1))
        return self


def _step(speed: float, by: int) -> float:
    """The next speed of :data:`SPEEDS` above (``by`` 1) or below (-1) ``speed``, clamped to the ends."""
    if by > 0:
        return next((s for s in SPEEDS if s > speed), SPEEDS[-1])
    return next((s for s in reversed(SPEEDS) if s < speed), SPEEDS[0])
