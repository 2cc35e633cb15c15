"""The log of ``swarmrt router``: the sessions it accepts and closes, and the TLS sessions it refuses.

* Accepted and closed sessions come from Zenoh's link events
  (``session.info.declare_link_events_listener``): :func:`link_line` tells one.
* A TLS session refused at the handshake never becomes a link: only Zenoh's Rust log
  tells it, as a warning of ``zenoh_link_tls`` on the process's stdout.
  :class:`ZenohLog` reads that stdout through a pipe (everything else passes through
  unchanged) and :func:`tls_refusal` turns such a warning into one line saying what
  was refused and why.
"""

from __future__ import annotations

import os
import re
import sys
import threading
from collections.abc import Callable
from types import TracebackType

__all__ = ["LOG_FILTER", "ZenohLog", "link_line", "tls_refusal"]

LOG_FILTER = "zenoh_link_tls=warn"  # Zenoh's log, cut to the TLS links' warnings: the refusals

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_TLS_WARNING = re.compile(r"\bWARN\b.*?\bzenoh_link_tls::\w+: (?P<msg>.*)$")
# Zenoh adds this to every failed accept, whatever the cause: it misleads for a refused certificate
_HINT = re.compile(r"\s*Hint: increase the system open file limit\.?")
_SOURCE = re.compile(r"\s+at \S+\.rs:\d+\.?")


def link_line(opened: bool, zid: str, remote: str, name: str | None) -> str:
    """One line for a session accepted (``opened``) or closed: the client's Zenoh id, its address, its name.

    ``name`` is what the client's certificate names (Zenoh's ``auth_identifier``: under mutual
    TLS the certificate's common name), or None.
    """
    who = f"{zid} from {remote}" + (f" (certificate of {name})" if name else "")
    return f"swarmrt router: {'accepted' if opened else 'closed'} a session: {who}"


def tls_refusal(log_line: str) -> str | None:
    """The line for a Zenoh log line that warns of a refused TLS session; None for any other line."""
    m = _TLS_WARNING.search(_ANSI.sub("", log_line).rstrip())
    if m is None:
        return None
    msg = _SOURCE.sub("", _HINT.sub("", m.group("msg"))).strip().rstrip(".")
    if msg == "peer sent no certificates":
        why = "the client showed no certificate, and mutual TLS (--mtls) demands one"
    elif msg.startswith("invalid peer certificate"):
        detail = msg.partition(":")[2].strip() or msg
        why = f"the client's certificate is not signed by the CA this router trusts (--tls-root-ca): {detail}"
    elif msg.startswith("received fatal alert"):
        alert = msg.partition(":")[2].strip() or msg
        why = f"the client refused this router's certificate (TLS alert {alert}): it trusts another CA"
    else:
        why = msg
    return f"swarmrt router: refused a TLS session: {why}"


class ZenohLog:
    """This process's stdout (fd 1, where Zenoh's Rust log writes) read through a pipe while in use.

    Each line that :func:`tls_refusal` recognises is written as its line; every other line
    is written unchanged, to the stdout the process had.  Leaving the context puts fd 1
    back, which closes the pipe, and waits (at most ``join_s`` seconds) for the last lines.

    Args:
        tell: a Zenoh log line to the line to write instead (None: write it as it is).
        join_s: the longest wait, on leaving, for the reader to pass on the last lines.
    """

    def __init__(self, tell: Callable[[str], str | None] = tls_refusal, join_s: float = 5.0) -> None:
        self.tell, self.join_s = tell, join_s
        self._saved = -1
        self._thread: threading.Thread | None = None

    def __enter__(self) -> ZenohLog:
        """Put a pipe in the place of fd 1 and start reading it."""
        sys.stdout.flush()
        self._saved = os.dup(1)
        read, write = os.pipe()
        os.dup2(write, 1)
        os.close(write)  # fd 1 alone holds the write end: putting fd 1 back ends the reader
        source = os.fdopen(read, "r", encoding="utf-8", errors="replace")
        sink = os.fdopen(os.dup(self._saved), "w", encoding="utf-8")

        def pump() -> None:
            with source, sink:
                for line in source:
                    told = self.tell(line)
                    sink.write(told + "\n" if told is not None else line)
                    sink.flush()

        self._thread = threading.Thread(target=pump, name="zenoh-log", daemon=True)
        self._thread.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        """Put fd 1 back and let the reader pass on what is left in the pipe."""
        sys.stdout.flush()
        os.dup2(self._saved, 1)
        os.close(self._saved)
        if self._thread is not None:
            self._thread.join(timeout=self.join_s)
