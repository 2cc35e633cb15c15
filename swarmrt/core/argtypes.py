"""The value types of every command line, and the parser they share.

Each program (``swarmrt``, ``swarmrt supervise``, ``python -m robots``, the
tools) used to pass ``type=float`` or ``type=int`` and check, or forget to
check, the value later: ``--stall-s nan`` reached ``int(nan)`` as a traceback,
``--duration -1`` ran silently.  Here each kind of value is checked once, at
parse time, so a bad one is a usage error naming the flag and a short quote of
the value, before anything starts:

* :func:`count`, :func:`positive` -- whole numbers with an upper bound;
* :func:`seconds`, :func:`milliseconds` -- finite, >= 0 (or > 0), bounded;
* :func:`robots`, :func:`robot_id`, :func:`seed` -- a swarm size, an id, a seed;
* :func:`log_level`, :func:`choice` -- one of a few words, in any case;
* :func:`swarm_name` -- a swarm id: a Zenoh key chunk and a file name;
* :func:`output_dir` -- a directory that exists or can be created, and written;
* :func:`scheduler_address` -- a Dask scheduler's ``tcp://HOST:PORT``.

:class:`Parser` prints a usage error as one line that leads with the flag and
the value and ends with a hint (``(see `prog --help`)``), never the whole usage
block; :func:`one_line` keeps any error line short however long the bad value.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from swarmrt.core.errors import UsageError

T = TypeVar("T")

__all__ = [
    "MAX_COUNT",
    "MAX_ROBOTS",
    "MAX_SECONDS",
    "Parser",
    "choice",
    "count",
    "log_level",
    "lookup",
    "milliseconds",
    "one_line",
    "output_dir",
    "positive",
    "quote",
    "robot_id",
    "robots",
    "scheduler_address",
    "seconds",
    "seed",
    "swarm_name",
    "typed",
]

MAX_COUNT = 10**9  # more trials, seeds or states than any run can get through
MAX_ROBOTS = 1000  # as many as a spec may declare (swarmrt.core.spec.MAX_ROBOTS)
MAX_SECONDS = 10**7  # about 116 days: as nanoseconds still a 64-bit integer
MAX_SEED = 2**63 - 1
MAX_NAME = 64
MAX_LINE = 300  # characters of a usage error line
SHOW = 40  # characters of a bad value an error quotes
LONG_WORD = 200  # a longer word of an error line (a file's path may be long) is cut to KEEP characters
KEEP = 120
MAX_ERROR = 600  # characters of an error line, after the cuts
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
# a host name (labels of letters, digits and '-'), an IPv4 address, or an IPv6 address in brackets
_ADDRESS = re.compile(
    r"tcp://(?P<host>[A-Za-z0-9](?:[A-Za-z0-9.-]{0,251}[A-Za-z0-9])?|\[[0-9A-Fa-f:.]{2,45}\]):(?P<port>[0-9]{1,5})"
)


def quote(value: str) -> str:
    """``repr(value)``, cut to a short prefix: an error line quotes a 10 MB argument as a few words."""
    text = repr(value)
    return text if len(text) <= SHOW else f"{text[:SHOW]}... ({len(value)} characters)"


# What each value type is, for the command-line tests: which hostile values it must refuse.
KINDS: dict[Callable[[str], Any], str] = {}


def typed(kind: str, parse: Callable[[str], T]) -> Callable[[str], T]:
    """Record ``parse`` as a value type of ``kind`` (number, word, name, dir) and return it."""
    KINDS[parse] = kind
    return parse


def _fail(message: str) -> NoReturn:
    raise argparse.ArgumentTypeError(message)


def _whole(value: str, what: str) -> int:
    """The whole number ``value`` spells; one of more than 19 digits comes back as +-10**20 (out of every range)."""
    text = value.strip()
    if not re.fullmatch(r"[+-]?[0-9]+", text):
        _fail(f"expected {what}")
    if len(text.lstrip("+-")) > 19:  # int() of 5,000 digits raises; no bound here is that large
        return -(10**20) if text.startswith("-") else 10**20
    return int(text)


def count(maximum: int = MAX_COUNT) -> Callable[[str], int]:
    """A whole number from 0 to ``maximum``."""

    def parse(value: str) -> int:
        n = _whole(value, "a whole number")
        if not 0 <= n <= maximum:
            _fail(f"expected a whole number from 0 to {maximum}")
        return n

    parse.__name__ = "count"
    return typed("number", parse)


def positive(maximum: int = MAX_COUNT) -> Callable[[str], int]:
    """A whole number from 1 to ``maximum``."""

    def parse(value: str) -> int:
        n = _whole(value, "a whole number")
        if not 1 <= n <= maximum:
            _fail(f"expected a whole number from 1 to {maximum}")
        return n

    parse.__name__ = "positive"
    return typed("number", parse)


def _number(value: str, unit: str, *, strict: bool, maximum: float) -> float:
    try:
        x = float(value)
    except ValueError:
        _fail(f"expected a number of {unit}")
    low = "> 0" if strict else ">= 0"
    if not math.isfinite(x) or x < 0 or (strict and x == 0):
        _fail(f"expected a number of {unit} {low}")
    if x > maximum:
        _fail(f"expected at most {maximum:g} {unit}")
    return x


def _short(value: str) -> str:
    """A number as the user wrote it (it parsed, so it is one short word unless padded)."""
    text = value.strip()
    return text if len(text) <= SHOW and text.isprintable() else quote(value)


def seconds(*, strict: bool = False, maximum: float = MAX_SECONDS) -> Callable[[str], float]:
    """Finite seconds, >= 0 (``strict``: > 0), at most ``maximum``; nan and inf never pass."""

    def parse(value: str) -> float:
        return _number(value, "seconds", strict=strict, maximum=maximum)

    parse.__name__ = "seconds"
    return typed("number", parse)


def gigabytes(*, maximum: float = 1e6) -> Callable[[str], float]:
    """Finite gigabytes, > 0, at most ``maximum``."""

    def parse(value: str) -> float:
        return _number(value, "GB", strict=True, maximum=maximum)

    parse.__name__ = "gigabytes"
    return typed("number", parse)


def milliseconds(*, strict: bool = False, maximum: float = MAX_SECONDS * 1000.0) -> Callable[[str], float]:
    """Finite milliseconds, >= 0 (``strict``: > 0), at most ``maximum``."""

    def parse(value: str) -> float:
        return _number(value, "milliseconds", strict=strict, maximum=maximum)

    parse.__name__ = "milliseconds"
    return typed("number", parse)


def robots(value: str) -> int:
    """A swarm size: 1 to :data:`MAX_ROBOTS` (commands that need two say so themselves)."""
    k = _whole(value, "a number of robots")
    if k < 1:
        _fail("expected at least 1 robot")
    if k > MAX_ROBOTS:
        _fail(f"expected at most {MAX_ROBOTS} robots")
    return k


def robot_id(value: str) -> int:
    """A robot's id: 0 to :data:`MAX_ROBOTS` - 1 (the swarm's own size is checked once it is known)."""
    i = _whole(value, "a robot id")
    if not 0 <= i < MAX_ROBOTS:
        _fail(f"expected a robot id from 0 to {MAX_ROBOTS - 1}")
    return i


def seed(value: str) -> int:
    """A seed: a whole number from 0 to 2**63 - 1 (every generator of the project takes it)."""
    s = _whole(value, "a whole number as the seed")
    if not 0 <= s <= MAX_SEED:
        _fail(f"expected a seed from 0 to {MAX_SEED}")
    return s


def choice(*words: str) -> Callable[[str], str]:
    """One of ``words``, in any case and with spaces around; returned as written in ``words``."""
    table = {w.lower(): w for w in words}

    def parse(value: str) -> str:
        word = table.get(value.strip().lower())
        if word is None:
            _fail(f"expected {', '.join(words[:-1])} or {words[-1]}")
        return word

    parse.__name__ = "choice"
    return typed("word", parse)


log_level = choice(*LOG_LEVELS)
log_level.__doc__ = "A logging level name (DEBUG, INFO, WARNING, ERROR or CRITICAL), in any case."


def swarm_name(value: str) -> str:
    """A swarm id: it is a chunk of every Zenoh key (``swarm/<id>/...``) and part of a directory name."""
    if not value or len(value) > MAX_NAME or not _NAME.fullmatch(value):
        _fail(
            f"expected a swarm id of 1 to {MAX_NAME} letters, digits, '_', '-' and '.' (not starting with '.' or '-')"
        )
    return value


def output_dir(value: str) -> str:
    """A directory to write into: it exists and takes a file, or it can be created (it is then removed again).

    The probe creates what is missing and removes it, so that a path under
    ``/proc``, a file where a directory goes or a name too long for the file
    system fails here, as a usage error, and not after processes started.
    """
    if not value or "\0" in value:
        _fail("expected a directory")
    path = Path(value)
    created: list[Path] = []
    try:
        missing = [p for p in (path, *path.parents) if not p.exists()]
        for p in reversed(missing):
            p.mkdir()
            created.append(p)
        if not path.is_dir():
            _fail("not a directory")
        probe = path / f".swarmrt-probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        _fail(f"cannot write to this directory: {exc.strerror or exc}")
    except ValueError as exc:  # e.g. an embedded NUL that os refuses
        _fail(f"cannot use this directory: {exc}")
    finally:
        for p in reversed(created):
            with contextlib.suppress(OSError):
                p.rmdir()
    return value


def scheduler_address(value: str) -> str:
    """A running Dask scheduler's address, ``tcp://HOST:PORT`` (port 1 to 65535); whether it answers is seen later."""
    match = _ADDRESS.fullmatch(value)
    if match is None or not 1 <= int(match["port"]) <= 65535:
        _fail("expected a scheduler address tcp://HOST:PORT (as `dask scheduler` prints it), port 1 to 65535")
    return value


typed("number", robots)
typed("number", robot_id)
typed("number", seed)
typed("name", swarm_name)
typed("dir", output_dir)
typed("word", scheduler_address)


def one_line(error: object) -> str:
    """An error message as one line of bounded length: every long word (a 5,000-character path) cut short.

    The programs print a :class:`~swarmrt.core.errors.SwarmError` through this, so a
    bad value quoted whole by whatever refused it still yields one short line,
    with the words around it (what was expected, where) intact.
    """
    words = []
    for word in str(error).split():
        words.append(word if len(word) <= LONG_WORD else f"{word[:KEEP]}...({len(word)} characters)")
    line = " ".join(words)
    return line if len(line) <= MAX_ERROR else line[:MAX_ERROR] + "..."


def shown(value: str) -> str:
    """A value as an error line leads with it: a number as typed (``-3``), anything else quoted (``'x'``)."""
    text = value.strip()
    try:
        float(text)
    except ValueError:
        return quote(value)
    return text if len(text) <= SHOW and text.isascii() and text.isprintable() else quote(value)


def _name_of(action: argparse.Action) -> str:
    return "/".join(action.option_strings) or str(action.metavar or action.dest)


def exit_code(exc: SystemExit) -> int:
    """The exit code a :class:`SystemExit` of argparse carries (2: a usage error, 0: ``--help``)."""
    return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line, ``prog: error: --flag VALUE: why (see --help)``.

    argparse prints the whole usage block before its error; with a dozen flags
    that buries the one line that matters, and an invalid choice of 10 MB is
    echoed whole.  Here the line leads with the flag and a short quote of the
    value, as every other error of the project does (``--duration -3: ...``).  A flag is
    never taken from a prefix of its name: a mistyped flag is an error, not another flag.

    ``args`` and ``kwargs`` are ``ArgumentParser``'s; ``who`` is how error lines name the program
    (default: ``prog``).
    """

    def __init__(self, *args: Any, who: str | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)  # `--robot 3` is an error, not a silent `--robots 3`
        super().__init__(*args, **kwargs)
        self.who = who or self.prog  # how the program's error lines name it (the world server: "world")

    def _get_value(self, action: argparse.Action, arg_string: str) -> Any:
        try:
            return super()._get_value(action, arg_string)
        except argparse.ArgumentError as exc:
            raise argparse.ArgumentError(None, f"{_name_of(action)} {shown(arg_string)}: {exc.message}") from None

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        if action.choices is not None and value not in action.choices:
            known = ", ".join(map(str, action.choices))
            shown_value = shown(value) if isinstance(value, str) else repr(value)
            raise argparse.ArgumentError(None, f"{_name_of(action)} {shown_value}: expected one of {known}")

    def error(self, message: str) -> NoReturn:
        """Exit 2 with the usage error as one line and a hint to ``--help``, not the usage block."""
        line = one_line(message)
        if len(line) > MAX_LINE:
            line = line[:MAX_LINE] + "..."
        self.exit(2, f"{self.who}: error: {line} (see `{self.prog} --help`)\n")


def lookup(test: Callable[[], bool], what: str) -> bool:
    """``test()``, a path's ``is_file`` or ``is_dir``; a name no lookup takes is one line, ``what (why)``.

    A name too long for the system, or one with a NUL in it, makes the lookup itself raise
    (OSError, ValueError) where a missing file only makes it false: that is a
    :class:`~swarmrt.core.errors.UsageError` here, never a traceback.
    """
    try:
        return test()
    except (OSError, ValueError) as e:
        raise UsageError(f"{what} ({one_line(getattr(e, 'strerror', None) or e)})") from None
