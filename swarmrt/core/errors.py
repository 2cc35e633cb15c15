"""The one exception root of swarmrt and its subclasses.

Every user mistake surfaces as a :class:`SwarmError` whose message says what was
expected, what was found (repr) and where (file, line, key path, robot, round).
The CLI turns these into one line on stderr and exit code 2; a traceback means a
bug in swarmrt, never a mistake of the user.
"""

from __future__ import annotations


class SwarmError(Exception):
    """Root of every error swarmrt raises on purpose."""


class SpecError(SwarmError, ValueError):
    """A spec document is malformed: names the file, the key path and the value.

    ``message`` says what was expected and found; ``file``, ``line`` (None: not known)
    and ``path`` (the key path, e.g. ``transitions[2].send``) say where.  The text of
    the exception is ``file:line: path: message``.
    """

    def __init__(self, message: str, *, file: str = "<spec>", path: str = "", line: int | None = None) -> None:
        self.file = file
        self.path = path
        self.line = line
        self.detail = message
        where = file if line is None else f"{file}:{line}"
        key = f" {path}:" if path else ""
        super().__init__(f"{where}:{key} {message}")


class UsageError(SwarmError, ValueError):
    """A command-line argument is invalid."""
