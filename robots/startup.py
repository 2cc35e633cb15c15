"""A robot process's start-up: which start times it accepts, and how it honours a signal in every phase.

A robot's ``--start-at`` is the swarm's agreed start (wall time, ns since the
epoch).  The environment's object schedule is drawn from that start up to the
present (:class:`swarmrt.runtime.environment.ObjectSchedule`), so a start decades ago
(``--start-at 1``) or a time in seconds instead of nanoseconds would make the
robot draw hundreds of millions of appearances before its first move.  A start
in the past is legitimate -- a robot restarted into a running swarm keeps the
swarm's start -- but only within :data:`MAX_START_AGE_S`; a start more than
:data:`MAX_START_LEAD_S` ahead would leave the robot idle for hours and is
refused as well.  :func:`check_start_at` is pure, its clock a parameter.

:class:`StopSignals` makes SIGINT, SIGTERM and SIGHUP end the process in every
phase.  While it starts up (loading the spec, opening the Zenoh session, the
durable record, the world's link) a signal raises :class:`Interrupted`, which
unwinds start-up, closes what was opened so far and exits 128 + the signal
number.  Once the robot runs, the first signal asks the event loop for a clean
stop (the transition log gets its footer, the liveliness token goes); should
that stop not come -- a callback stuck in a long computation -- a second
signal raises :class:`Interrupted` wherever the process is.
"""

from __future__ import annotations

import logging
import signal
import time
from collections.abc import Callable
from types import FrameType

from swarmrt.core.errors import UsageError

__all__ = ["MAX_START_AGE_S", "MAX_START_LEAD_S", "Interrupted", "StopSignals", "check_start_at"]

MAX_START_AGE_S = 24 * 3600.0  # a robot restarted into a swarm that has run for up to a day
MAX_START_LEAD_S = 3600.0
log = logging.getLogger("robots")
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _span(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.1f} s"


def check_start_at(start_at_ns: int, now_ns: int) -> int:
    """``start_at_ns`` if it is 0 (start now) or within the accepted window around ``now_ns``, else UsageError."""
    if start_at_ns == 0:
        return 0
    flag = f"--start-at {start_at_ns}"
    if start_at_ns < 0:
        raise UsageError(f"{flag}: expected 0 (start now) or a wall time in ns since the epoch")
    when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(start_at_ns / 1e9))
    age = (now_ns - start_at_ns) / 1e9
    window = (
        f"a swarm's start must lie within the last {_span(MAX_START_AGE_S)} (a restarted robot rejoins a "
        f"running swarm) and at most {_span(MAX_START_LEAD_S)} ahead; 0 starts now"
    )
    hint = ""
    if abs(now_ns - start_at_ns * 1_000_000_000) / 1e9 <= MAX_START_AGE_S:
        hint = " (it reads as seconds; the flag takes nanoseconds)"
    if age > MAX_START_AGE_S:
        raise UsageError(f"{flag}: {when}, {_span(age)} ago{hint}; {window}")
    if -age > MAX_START_LEAD_S:
        raise UsageError(f"{flag}: {when}, {_span(-age)} ahead; {window}")
    return start_at_ns


class Interrupted(BaseException):
    """A stop signal that ends the process where it is (not an ``Exception``: no handler on the way keeps it).

    ``signum`` is the signal received; the process exits with 128 + ``signum``.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        """The signal's name (``SIGTERM``), for the line that says why the robot stopped."""
        return signal.Signals(self.signum).name


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP: raise :class:`Interrupted` during start-up, ask for a clean stop once running."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._stop: Callable[[], None] | None = None
        self._undo: list[Callable[[], None]] = []

    @property
    def phase(self) -> str:
        """``starting`` until :meth:`running`, then ``running``."""
        return "starting" if self._stop is None else "running"

    def install(self) -> None:
        """Take over the three signals; call it first, so that no phase of start-up is left unguarded."""
        for sig in SIGNALS:
            signal.signal(sig, self._on_signal)

    def on_abort(self, fn: Callable[[], None]) -> None:
        """Call ``fn`` (e.g. close a session opened so far) if start-up is interrupted."""
        self._undo.append(fn)

    def running(self, stop: Callable[[], None]) -> None:
        """Start-up is over: the first signal calls ``stop`` (thread-safe, returns at once), a further one raises.

        From here on the caller's own clean-up (a ``finally``) takes over from :meth:`on_abort`'s.
        """
        self._undo.clear()
        self._stop = stop

    def abort(self) -> None:
        """Undo start-up, newest first (after :class:`Interrupted`, or an error during start-up)."""
        while self._undo:
            fn = self._undo.pop()
            try:
                fn()
            except Exception as e:  # best effort on the way out: said, not raised over the signal's report
                log.warning("while stopping: %s failed: %s", getattr(fn, "__qualname__", fn), e)

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.received.append(signum)
        if self._stop is not None and len(self.received) == 1:
            self._stop()
            return
        raise Interrupted(signum)
