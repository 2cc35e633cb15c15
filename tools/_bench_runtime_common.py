"""What the runtime benchmark's items share: its constants, its table, and helpers over processes.

The table (:func:`say`, :func:`row`) goes to stdout, or to stderr with ``--json``
(:func:`output_to`); the helpers read a process's memory and CPU from ``/proc``, watch a
robot's stats file, time ``fsync``, and join or leave out robots of a launched swarm.
The items are in ``tools/_bench_runtime_*.py``; the entry point is ``tools/bench_runtime.py``.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport

__all__ = [
    "CLK_TCK",
    "CORRECTED",
    "FLAWED",
    "ITEMS",
    "ROOT",
    "SPECS",
    "ZERO_DELAY",
    "Counter",
    "StatsWatcher",
    "SwarmWithout",
    "cpu_s",
    "fmt",
    "fsync_cost",
    "loadavg",
    "mesh_observer",
    "output_to",
    "pct",
    "r3",
    "ratio",
    "row",
    "rss_mb",
    "say",
    "wait_for",
]

ROOT = Path(__file__).resolve().parent.parent

SPECS = ROOT / "robots" / "specs"
CORRECTED = str(SPECS / "paper_corrected.yaml")
FLAWED = str(SPECS / "paper_flawed.yaml")
ZERO_DELAY = ["latency_s=0", "jitter_s=0", "tail_prob=0", "stall_rate_hz=0"]
ITEMS = ("baseline", "consensus", "throughput", "supervisor", "detect", "scale")
CLK_TCK = os.sysconf("SC_CLK_TCK")

_out: IO[str] = sys.stdout


def output_to(stream: IO[str]) -> None:
    """Print the table (:func:`say`, :func:`row`) to ``stream`` from now on (``--json``: stderr)."""
    global _out
    _out = stream


def say(text: str = "") -> None:
    """Print a line of the table."""
    print(text, file=_out, flush=True)


def row(item: str, metric: str, value: str, note: str = "") -> None:
    """Print one figure of the table: its ``item``, what it is (``metric``), its ``value`` and a ``note``."""
    say(f"  {item:<11} {metric:<40} {value:>16}  {note}")


# ---------------------------------------------------------------------------------------------- helpers


def pct(values: list[float], q: float) -> float | None:
    """Nearest-rank percentile (None for no values)."""
    if not values:
        return None
    s = sorted(values)
    return s[max(0, min(len(s) - 1, int(-(-q * len(s) // 1)) - 1))]


def r3(x: float | None) -> float | None:
    """``x`` rounded to 3 decimals (None stays None)."""
    return None if x is None else round(x, 3)


def fmt(x: float | None, unit: str = "ms", digits: int = 3) -> str:
    """``x`` for the table, with ``digits`` decimals and its ``unit``; ``-`` for None."""
    return "-" if x is None else f"{x:.{digits}f} {unit}".strip()


def ratio(x: float | None, base: float | None) -> float | None:
    """``x / base`` to 2 decimals (None when either is missing, or ``base`` is 0)."""
    return None if x is None or not base else round(x / base, 2)


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MB (VmRSS), None when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """utime + stime of ``pid`` in seconds, None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def loadavg() -> list[float]:
    """The machine's load averages over 1, 5 and 15 minutes, to 2 decimals."""
    return [round(x, 2) for x in os.getloadavg()]


class StatsWatcher:
    """Polls a robot's stats file (rewritten once a second) and keeps each new version with its mtime (ns).

    ``path`` is the stats file; a context manager: the polling thread runs inside the ``with``.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.seen: list[tuple[int, dict[str, Any]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> StatsWatcher:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def _run(self) -> None:
        last = None
        while not self._stop.wait(0.01):
            try:
                mtime = self.path.stat().st_mtime_ns
                if mtime == last:
                    continue
                data = json.loads(self.path.read_text())
            except (OSError, ValueError):
                continue
            last = mtime
            self.seen.append((mtime, data))

    def between(self, t0_ns: int, t1_ns: int) -> tuple[tuple[int, dict[str, Any]], tuple[int, dict[str, Any]]] | None:
        """The first and the last version written within [t0_ns, t1_ns], if there are two."""
        inside = [v for v in list(self.seen) if t0_ns <= v[0] <= t1_ns]
        return (inside[0], inside[-1]) if len(inside) >= 2 else None


def fsync_cost(directory: Path, n: int = 100) -> dict[str, Any]:
    """p50/p99 of a small write + fsync (the transition log) and of write + fsync + rename (the durable record)."""
    append: list[float] = []
    replace: list[float] = []
    log = directory / "fsync-probe.log"
    with open(log, "ab") as f:
        for _ in range(n):
            t = time.perf_counter_ns()
            f.write(b"x" * 200)
            f.flush()
            os.fsync(f.fileno())
            append.append((time.perf_counter_ns() - t) / 1e6)
    target, tmp = directory / "fsync-probe.durable", directory / "fsync-probe.tmp"
    for _ in range(n):
        t = time.perf_counter_ns()
        with open(tmp, "wb") as g:
            g.write(b"y" * 60)
            g.flush()
            os.fsync(g.fileno())
        os.replace(tmp, target)
        replace.append((time.perf_counter_ns() - t) / 1e6)
    for p in (log, target):
        with contextlib.suppress(OSError):
            p.unlink()
    return {
        "append_fsync_p50_ms": r3(pct(append, 0.5)),
        "append_fsync_p99_ms": r3(pct(append, 0.99)),
        "durable_write_p50_ms": r3(pct(replace, 0.5)),
        "durable_write_p99_ms": r3(pct(replace, 0.99)),
    }


def wait_for(cond: Callable[[], bool], timeout: float, step: float = 0.01) -> bool:
    """Poll ``cond`` every ``step`` seconds for up to ``timeout``: whether it came true."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()


class Counter:
    """A thread-safe counter for Zenoh callbacks."""

    def __init__(self) -> None:
        self.n = 0
        self._lock = threading.Lock()

    def add(self, *_: object) -> None:
        """Count one (a callback's arguments are ignored)."""
        with self._lock:
            self.n += 1


def mesh_observer(s: Swarm, skip: frozenset[int] = frozenset()) -> ZenohTransport:
    """A session of our own in the swarm's mesh: it connects to every running process's endpoint."""
    assert s.ports is not None
    eps = tuple(f"tcp/127.0.0.1:{p}" for i, p in enumerate(s.ports) if i not in skip)
    return ZenohTransport(s.swarm, ZenohOptions(connect=eps))


class SwarmWithout(Swarm):
    """A launcher swarm in which some robots are never started (their ids stay free for this process).

    ``opts`` are the launcher's options; ``absent`` the ids of the robots not to start.
    """

    def __init__(self, opts: UpOptions, absent: set[int]) -> None:
        super().__init__(opts)
        self.absent = {f"robot-{i}" for i in absent}

    def _spawn(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        if name in self.absent:
            return None  # type: ignore[return-value]  # start() does not use the result
        return super()._spawn(name, cmd)
