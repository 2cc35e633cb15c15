"""The runtime benchmark: real robot and supervisor processes over Zenoh on loopback, against a Zenoh baseline.

Run by hand: ``python tools/bench_runtime.py [--quick] [--only ITEM[,ITEM]] [--json] [--keep]``.

Every figure is measured in this run; latencies are also given as a ratio of
the raw Zenoh round trip measured first (:func:`tools.bench_zenoh.measure_rtt`).
Items (``--only`` takes their names; the baseline always runs):

``baseline``    raw Zenoh round trip between two processes (ping-pong through a queue), p50 / p99; and the
                sealed round trip (:func:`tools.bench_zenoh.measure_sealed_rtt`): a sealed SYNC opened on a
                robot's event loop and answered with a sealed ACK -- two message hops of the runtime's own
                code, no protocol step, durable write or transition.  A consensus round is four hops, so two
                sealed round trips are the floor under it; and the round's message pattern in bare Zenoh
                (:func:`tools.bench_zenoh.measure_round`: 3 processes, a broadcast answered by two, twice),
                after 100 ms of quiet as a round comes after the robots' own work, and back to back.
``consensus``   one consensus round (phase 1 + phase 2) with zero emulated link delay: the corrected
                design, 3 robots, physical profile with ``latency_s=0 jitter_s=0 tail_prob=0
                stall_rate_hz=0`` and ``speed=4`` (``--consensus-speed``: the environment and the timing
                rows run faster, for more rounds in 20 s; a round itself is message-driven); the
                supervisor's ``consensus->path_finding`` timing and, from the robots' MCAP logs, per round
                the HLC of ``detect`` (into consensus) to ``sync!`` (into path_finding), and of the first
                hop (detect to a peer's ``sync?``).  Also the cost of one fsync in the run directory: what a
                robot started with ``--fsync`` pays at each write of its transition log and its durable record,
                to survive a power loss (by default both are written to the kernel only, which survives a killed
                process).
``throughput``  protocol messages handled per second by one robot process: a corrected-design swarm of
                4 in which robot 3 is not started; this process joins the mesh as robot 3 and keeps a
                bounded number of restarted-robot RESYNC lookups in flight to robot 0, which opens,
                checks and answers each with a STATUS (counted here and in robot 0's stats file).
``supervisor``  the supervisor's verdict delay (decoded -> applied) at 8 robots x 100 transitions/s: only
                the supervisor process runs; this process publishes sealed TRANSITION envelopes walking
                valid cycles of the flawed design, with liveliness tokens, staggered so that at most one
                robot is in path_finding; with the default 5 ms reorder window and hold (each
                transition waits until every robot's stream is past it), with the window alone, and
                with a 1 ms window, each twice (``--supervisor-repeats``), with the supervisor's queue
                before decoding (its recorded arrival time minus the HLC wall) to tell a busy loop from
                the window.
``detect``      how long the supervisor takes to see a killed robot (SIGKILL, 5 times: restarted from its durable
                record and back in the swarm in between; the median) and a frozen one (SIGSTOP,
                bounded by the Zenoh link lease): the ``crash`` verdict's start HLC in supervisor.mcap
                against the wall time just before ``os.kill``; for the killed one also when ``wait`` returned
                (the kernel tears the process down, closing its sockets -- which is how its peers see it go
                -- near the end, just before it reports the exit).
``scale``       the largest stable swarm: the corrected design on the physical profile with K robots
                (8, 16, 32), resident memory and CPU of every process, machine load.

Everything is bounded in time and every process started is stopped by pid in a
``finally``.  Run directories go to a fresh temporary directory (removed at the
end unless ``--keep``) or under ``--run-dir``.  Exit status 0.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarmrt.core.consensus import Kind  # noqa: E402
from swarmrt.core.hlc import HlcClock  # noqa: E402 -- runnable as a script from a checkout
from swarmrt.core.transport import keys  # noqa: E402
from swarmrt.runtime.launch import Swarm, UpOptions, stop_process  # noqa: E402
from swarmrt.runtime.recording import TRANSITION_TOPIC, VERDICT_TOPIC, read_records  # noqa: E402
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport, free_tcp_ports  # noqa: E402
from swarmrt.wire import BROADCAST, Opener, Rejected, Sealer, load_key  # noqa: E402
from tools.bench_zenoh import measure_round, measure_rtt, measure_sealed_rtt  # noqa: E402

SPECS = ROOT / "robots" / "specs"
CORRECTED = str(SPECS / "paper_corrected.yaml")
FLAWED = str(SPECS / "paper_flawed.yaml")
ZERO_DELAY = ["latency_s=0", "jitter_s=0", "tail_prob=0", "stall_rate_hz=0"]
ITEMS = ("baseline", "consensus", "throughput", "supervisor", "detect", "scale")
CLK_TCK = os.sysconf("SC_CLK_TCK")

_out: IO[str] = sys.stdout


def say(text: str = "") -> None:
    print(text, file=_out, flush=True)


def row(item: str, metric: str, value: str, note: str = "") -> None:
    say(f"  {item:<11} {metric:<40} {value:>16}  {note}")


# ---------------------------------------------------------------------------------------------- helpers


def pct(values: list[float], q: float) -> float | None:
    """Nearest-rank percentile (None for no values)."""
    if not values:
        return None
    s = sorted(values)
    return s[max(0, min(len(s) - 1, int(-(-q * len(s) // 1)) - 1))]


def r3(x: float | None) -> float | None:
    return None if x is None else round(x, 3)


def fmt(x: float | None, unit: str = "ms", digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f} {unit}".strip()


def ratio(x: float | None, base: float | None) -> float | None:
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
    return [round(x, 2) for x in os.getloadavg()]


class StatsWatcher:
    """Polls a robot's stats file (rewritten once a second) and keeps each new version with its mtime (ns)."""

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
        with self._lock:
            self.n += 1


def mesh_observer(s: Swarm, skip: frozenset[int] = frozenset()) -> ZenohTransport:
    """A session of our own in the swarm's mesh: it connects to every running process's endpoint."""
    assert s.ports is not None
    eps = tuple(f"tcp/127.0.0.1:{p}" for i, p in enumerate(s.ports) if i not in skip)
    return ZenohTransport(s.swarm, ZenohOptions(connect=eps))


class SwarmWithout(Swarm):
    """A launcher swarm in which some robots are never started (their ids stay free for this process)."""

    def __init__(self, opts: UpOptions, absent: set[int]) -> None:
        super().__init__(opts)
        self.absent = {f"robot-{i}" for i in absent}

    def _spawn(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        if name in self.absent:
            return None  # type: ignore[return-value]  # start() does not use the result
        return super()._spawn(name, cmd)


# ---------------------------------------------------------------------------------------------- 1 baseline


def bench_baseline(quick: bool) -> dict[str, Any]:
    r = measure_rtt(n=500 if quick else 2000, warmup=100 if quick else 200, time_limit=30.0)
    row("baseline", f"zenoh raw round trip p50 (n={r['n']})", fmt(r["p50_ms"]))
    row("baseline", "zenoh raw round trip p99", fmt(r["p99_ms"]))
    sealed = measure_sealed_rtt(n=500 if quick else 2000, warmup=100 if quick else 200, time_limit=30.0)
    r["sealed"] = sealed
    row(
        "baseline",
        f"sealed round trip SYNC -> ACK p50 (n={sealed['n']})",
        fmt(sealed["p50_ms"]),
        f"x{ratio(sealed['p50_ms'], r['p50_ms'])} RTT; two hops of the runtime's code, no protocol step",
    )
    row("baseline", "sealed round trip p99", fmt(sealed["p99_ms"]))
    rnd = measure_round(n=30 if quick else 60, idle_s=0.1, time_limit=60.0)
    r["bare_round"] = rnd
    row(
        "baseline",
        "bare Zenoh 4-hop round, 3 procs, p50",
        fmt(rnd["p50_ms"]),
        f"x{ratio(rnd['p50_ms'], r['p50_ms'])} RTT after {rnd['idle_ms']:g} ms idle; "
        f"back to back {fmt(rnd['hot_p50_ms'])} (x{ratio(rnd['hot_p50_ms'], r['p50_ms'])})",
    )
    return r


# ---------------------------------------------------------------------------------------------- 2 consensus


def rounds_from_logs(run_dir: Path) -> list[dict[str, Any]]:
    """Each round won straight from ``detect``: the winner's detect (into consensus) to its move into path_finding.

    ``first_hop_ms`` is detect to the first other robot's ``sync?`` of that round (the SYNC reached it and it
    persisted its promise): one message hop of the four on the way (SYNC, ACK, ACCEPT, ACCEPTED).
    """
    per_robot: dict[int, list[dict[str, Any]]] = {}
    for path in sorted(run_dir.glob("robot-*.mcap")):
        for topic, r, _ in read_records(path):
            if topic == TRANSITION_TOPIC:
                per_robot.setdefault(int(r["robot"]), []).append(r)
    joins: dict[int, list[int]] = {}
    for recs in per_robot.values():
        for r in recs:
            if r["label"] == "sync?":
                joins.setdefault(int(r["round"]), []).append(int(r["hlc"][0]))
    out: list[dict[str, Any]] = []
    for robot, recs in per_robot.items():
        for a, b in itertools.pairwise(recs):
            if a["label"] != "detect" or a["dst"] != "consensus":
                continue
            if (b["src"], b["dst"]) != ("consensus", "path_finding"):
                continue
            t0, t1 = int(a["hlc"][0]), int(b["hlc"][0])
            hop = [t for t in joins.get(int(b["round"]), []) if t0 <= t <= t1]
            out.append(
                {
                    "robot": robot,
                    "round": b["round"],
                    "label": b["label"],
                    "ms": (t1 - t0) / 1e6,
                    "first_hop_ms": (min(hop) - t0) / 1e6 if hop else None,
                }
            )
    return sorted(out, key=lambda x: x["round"])


def bench_consensus(
    base: Path, quick: bool, rtt_p50: float | None, speed: float, sealed_p50: float | None = None
) -> dict[str, Any]:
    duration = 10.0 if quick else 20.0
    sub = [*ZERO_DELAY] + ([f"speed={speed:g}"] if speed != 1 else [])
    s = Swarm(
        UpOptions(
            spec=CORRECTED, robots=3, substrate="physical", duration=duration, sub=sub, run_dir=str(base / "consensus")
        )
    )
    summary = s.run()  # start, run, and stop by pid in its own finally
    t = summary["timing"].get("consensus->path_finding", {})
    won = rounds_from_logs(s.run_dir)
    lat = [w["ms"] for w in won]
    hops = [w["first_hop_ms"] for w in won if w["first_hop_ms"] is not None]
    fs = fsync_cost(s.run_dir)
    res: dict[str, Any] = {
        "robots": 3,
        "duration_s": duration,
        "sub": sub,
        "rounds_completed": summary["rounds_completed"],
        "illegal_meta_states": summary["illegal_meta_states"],
        "consensus_disagreements": summary["consensus_disagreements"],
        "supervisor_timing": {"n": t.get("n", 0), "mean_ms": r3(t.get("mean_ms")), "std_ms": r3(t.get("std_ms"))},
        "rounds_from_logs": {
            "n": len(lat),
            "p50_ms": r3(pct(lat, 0.5)),
            "p99_ms": r3(pct(lat, 0.99)),
            "min_ms": r3(min(lat) if lat else None),
            "max_ms": r3(max(lat) if lat else None),
            "each_ms": [round(x, 3) for x in lat],
        },
        "first_hop_p50_ms": r3(pct(hops, 0.5)),
        "first_hop_n": len(hops),
        "ratio_mean_to_rtt_p50": ratio(t.get("mean_ms"), rtt_p50),
        "ratio_p50_to_rtt_p50": ratio(pct(lat, 0.5), rtt_p50),
        "floor_ms": r3(2 * sealed_p50) if sealed_p50 else None,
        "ratio_mean_to_floor": ratio(t.get("mean_ms"), 2 * sealed_p50 if sealed_p50 else None),
        "target": "mean within 3 raw round trips",
        "fsync": fs,
        "run_dir": str(s.run_dir),
    }
    n = t.get("n", 0)
    row(
        "consensus",
        f"round (supervisor timing, n={n}) mean",
        fmt(t.get("mean_ms")),
        f"x{res['ratio_mean_to_rtt_p50']} RTT",
    )
    row("consensus", f"round (MCAP, n={len(lat)}) p50", fmt(pct(lat, 0.5)), f"x{res['ratio_p50_to_rtt_p50']} RTT")
    row("consensus", "round (MCAP) p99 / min", f"{fmt(pct(lat, 0.99))} / {fmt(min(lat) if lat else None)}")
    row(
        "consensus",
        f"first hop (detect -> a peer's sync?, n={len(hops)}) p50",
        fmt(pct(hops, 0.5)),
        f"x{ratio(pct(hops, 0.5), rtt_p50)} RTT",
    )
    row(
        "consensus",
        "floor: 4 hops = 2 sealed round trips",
        fmt(res["floor_ms"]),
        f"x{ratio(res['floor_ms'], rtt_p50)} RTT; the round's mean is x{res['ratio_mean_to_floor']} the floor",
    )
    row(
        "consensus",
        "rounds / illegal / disagreements",
        f"{summary['rounds_completed']} / {summary['illegal_meta_states']} / {summary['consensus_disagreements']}",
    )
    row(
        "consensus",
        "fsync p50: log append / durable record",
        f"{fs['append_fsync_p50_ms']} / {fs['durable_write_p50_ms']} ms",
    )
    return res


# ---------------------------------------------------------------------------------------------- 3 throughput


RESYNC_BODY = {
    "ballot": (-1, -1),
    "master": -1,
    "path": None,
    "extra_ballot": (-1, -1),
    "last_round": -1,
    "last_master": -1,
    "restarted": True,  # a restarted robot's lookup: always answered with a STATUS
}


def bench_throughput(base: Path, quick: bool, window: int = 256) -> dict[str, Any]:
    k, me, target = 4, 3, 0  # robot 3 is never started: this process speaks for it
    measure_s = 3.0 if quick else 5.0
    opts = UpOptions(
        spec=CORRECTED, robots=k, substrate="physical", duration=0, sub=[*ZERO_DELAY], run_dir=str(base / "throughput")
    )
    s = SwarmWithout(opts, {me})
    bus: ZenohTransport | None = None
    try:
        s.start()
        s.wait_started()
        key = load_key(s.key_file, os.environ)
        bus = mesh_observer(s, skip=frozenset({me + getattr(s, "first_robot", 1)}))  # robot 3's own port
        answers = Counter()
        first: list[bytes] = []

        def on_answer(_key: str, payload: bytes) -> None:
            if len(first) < 5:
                first.append(payload)
            answers.add()

        target_up = threading.Event()
        bus.subscribe(keys.msg(me), on_answer)
        bus.watch_presence(keys.alive(target), lambda _k, up: target_up.set() if up else None)
        if not target_up.wait(15.0):
            raise TimeoutError(f"robot {target} never came alive")
        sealer = Sealer(key, s.swarm, me, time.time_ns())
        hlc = HlcClock(time.time_ns)
        sent = 0

        def flood(seconds: float) -> None:
            nonlocal sent
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if sent - answers.n < window:
                    bus.publish(keys.msg(target), sealer.seal(target, Kind.RESYNC, 0, hlc.now(), RESYNC_BODY))
                    sent += 1
                else:
                    time.sleep(0.0005)

        # the handshake: robot 0's subscription is known here once its token is, but make sure it answers
        deadline = time.monotonic() + 10
        while answers.n == 0 and time.monotonic() < deadline:
            flood(0.05)
        if answers.n == 0:
            raise TimeoutError(f"robot {target} did not answer a RESYNC")
        flood(1.0)  # warm up
        pid = s.procs[f"robot-{target}"].pid
        stats_path = s.run_dir / f"robot-{target}.json"
        with StatsWatcher(stats_path) as watcher:
            w0 = time.time_ns()
            a0, sent0, c0, t0 = answers.n, sent, cpu_s(pid), time.monotonic()
            flood(measure_s)
            a1, sent1, c1, t1 = answers.n, sent, cpu_s(pid), time.monotonic()
            w1 = time.time_ns()
        pair = watcher.between(w0, w1)
        wait_for(lambda: answers.n >= sent, 2.0)
        wall = t1 - t0
        res: dict[str, Any] = {
            "robots": k,
            "message": "RESYNC (restarted) -> robot 0, answered with a STATUS",
            "in_flight_window": window,
            "seconds": round(wall, 3),
            "sent_per_s": round((sent1 - sent0) / wall),
            "answered_per_s": round((a1 - a0) / wall),
            "answered_total": answers.n,
            "sent_total": sent,
            "robot_cpu_cores": r3((c1 - c0) / wall) if c0 is not None and c1 is not None else None,
        }
        if pair is not None:
            (m0, s0), (m1, s1) = pair
            dt = (m1 - m0) / 1e9
            g0, g1 = s0.get("stats", {}), s1.get("stats", {})
            res["robot0_stats"] = {
                "window_s": round(dt, 3),
                "received_per_s": round((g1.get("received", 0) - g0.get("received", 0)) / dt) if dt > 0 else None,
                "sent_per_s": round((g1.get("sent", 0) - g0.get("sent", 0)) / dt) if dt > 0 else None,
                "rejected": s1.get("rejected", {}),
                "rejected_count": g1.get("rejected", 0),
            }
        if first:
            opener = Opener(key, s.swarm, k)
            try:
                env = opener.open(first[0])
                res["answer_kind"] = env.kind.name
            except Rejected as r:
                res["answer_kind"] = f"rejected: {r.reason}"
        # the same work in this process, for scale: open + check one frame (no transport, no event loop)
        res["in_process_open_per_s"] = in_process_open_rate(key, s.swarm, k, me)
    finally:
        if bus is not None:
            bus.close()
        s.stop()
    row(
        "throughput",
        "messages handled by robot 0 (answers/s)",
        f"{res['answered_per_s']:,}/s",
        f"robot CPU {res['robot_cpu_cores']} cores",
    )
    if "robot0_stats" in res:
        rs = res["robot0_stats"]
        row(
            "throughput",
            "robot 0 stats: received/s, sent/s",
            f"{rs['received_per_s']:,} / {rs['sent_per_s']:,}",
            f"rejected {rs['rejected_count']}",
        )
    row("throughput", "Opener.open alone (in process)", f"{res['in_process_open_per_s']:,}/s")
    return res


def in_process_open_rate(key: bytes, swarm: str, k: int, me: int, n: int = 20000) -> int:
    sealer = Sealer(key, swarm, me, time.time_ns())
    hlc = HlcClock(time.time_ns)
    frames = [sealer.seal(0, Kind.RESYNC, 0, hlc.now(), RESYNC_BODY) for _ in range(n)]
    opener = Opener(key, swarm, k, now_ns=time.time_ns)
    t = time.perf_counter()
    for f in frames:
        opener.open(f)
    return round(n / (time.perf_counter() - t))


# ---------------------------------------------------------------------------------------------- 4 supervisor


def walk(robot: int, k: int) -> Iterator[tuple[str, str, str, int, Any]]:
    """Robot ``robot``'s transitions of the flawed design, one per tick: (src, dst, label, master, path).

    idle -locate-> detection -reject-> idle, ..., and in its own slot of ticks
    (``3*robot, 3*robot+1`` modulo ``3*k``) detection -detect-> path_finding -path!-> path_following
    -transported-> idle: the slots never overlap, so at most one robot is in path_finding.
    """
    state, tick, period = "idle", 0, 3 * k
    move: tuple[str, str, str, int, Any]
    yield ("idle", "idle", "boot", -1, None)
    while True:
        tick += 1
        if state == "idle":
            move = ("idle", "detection", "locate", -1, None)
        elif state == "detection":
            mine = tick % period in (3 * robot, 3 * robot + 1)
            move = ("detection", "path_finding", "detect", -1, None)
            if not mine:
                move = ("detection", "idle", "reject", -1, None)
        elif state == "path_finding":
            move = ("path_finding", "path_following", "path!", robot, (robot, tick))
        else:
            move = ("path_following", "idle", "transported", -1, None)
        state = move[1]
        yield move


def bench_supervisor_once(
    base: Path,
    window_ms: float,
    seconds: float,
    k: int = 8,
    rate: float = 100.0,
    run: int = 0,
    hold_ms: float = UpOptions.hold_ms,
) -> dict[str, Any]:
    name = f"supervisor-w{window_ms:g}-h{hold_ms:g}-{run + 1}"
    opts = UpOptions(
        spec=FLAWED, robots=k, substrate="physical", run_dir=str(base / name), window_ms=window_ms, hold_ms=hold_ms
    )
    s = Swarm(opts)
    s.ports = free_tcp_ports(k + 1)
    cmd = s.supervisor_cmd()
    logf = open(s.run_dir / "supervisor.log", "ab")  # noqa: SIM115 - closed in finally
    sup: subprocess.Popen[bytes] | None = None
    bus: ZenohTransport | None = None
    stats: dict[str, Any] = {}
    try:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        sup = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        key = load_key(s.key_file, os.environ)
        bus = ZenohTransport(s.swarm, ZenohOptions(connect=(f"tcp/127.0.0.1:{s.ports[0]}",)))
        up = threading.Event()
        bus.watch_presence(keys.SUPERVISOR_ALIVE, lambda _k, alive: up.set() if alive else None)
        if not up.wait(15.0):
            raise TimeoutError("the supervisor did not come up")
        for n in range(k):
            bus.declare_presence(keys.alive(n))
        sealers = [Sealer(key, s.swarm, n, time.time_ns()) for n in range(k)]
        clocks = [HlcClock(time.time_ns) for _ in range(k)]
        walks = [walk(n, k) for n in range(k)]
        steps = [0] * k

        def publish(n: int, move: tuple[str, str, str, int, Any]) -> None:
            src, dst, label, master, path = move
            body = {
                "src": src,
                "dst": dst,
                "label": label,
                "master": master,
                "path": path,
                "restarts": 0,
                "step": steps[n],
            }
            frame = sealers[n].seal(BROADCAST, Kind.TRANSITION, -1, clocks[n].now(), body)
            bus.publish(keys.state(n), frame)
            steps[n] += 1

        time.sleep(0.2)  # let the tokens reach it
        tick_s, stagger = 1.0 / rate, 1.0 / rate / k
        ticks = int(seconds * rate)
        late: list[float] = []
        c0, t_start = cpu_s(sup.pid), time.monotonic()
        for t in range(ticks + 1):
            for n in range(k):
                at = t_start + t * tick_s + n * stagger
                d = at - time.monotonic()
                if d > 0:
                    time.sleep(d)
                else:
                    late.append(-d * 1000)
                publish(n, next(walks[n]))
        wall = time.monotonic() - t_start
        c1 = cpu_s(sup.pid)
        for n in range(k):  # a clean shutdown of each robot: the liveliness loss is then no crash
            publish(n, ("idle", "idle", "stop", -1, None))
        stats = {
            "published": sum(steps),
            "publish_rate_per_s": round(sum(steps) / wall),
            "late_publishes": len(late),
            "late_max_ms": r3(max(late) if late else 0.0),
            "supervisor_cpu_cores": r3((c1 - c0) / wall) if c0 is not None and c1 is not None else None,
        }
        time.sleep(0.3)
    finally:
        if sup is not None:
            s.stopped_by["supervisor"] = stop_process(sup, grace=10.0)
        if bus is not None:
            bus.close()
        logf.close()
    report = json.loads((s.run_dir / "report.json").read_text())
    lag = arrival_lag(s.run_dir)
    d = report.get("verdict_delay_ms", {})
    return {
        "window_ms": window_ms,
        "hold_ms": hold_ms,
        "robots": k,
        "rate_per_robot": rate,
        "seconds": seconds,
        **stats,
        "verdict_delay_ms": {key: r3(v) if key != "n" else v for key, v in d.items()},
        "arrival_lag_ms": lag,
        "events": report.get("events"),
        "illegal_meta_states": report.get("illegal_meta_states"),
        "lost_events": report.get("lost_events"),
        "bad_events": report.get("bad_events"),
        "rejected": report.get("rejected"),
        "crashes": report.get("crashes"),
        "stopped_by": s.stopped_by.get("supervisor"),
        "target": "p99 < 10 ms with the window alone; the hold adds up to one period of the slowest stream",
    }


def arrival_lag(run_dir: Path) -> dict[str, Any]:
    """Publication (HLC wall) to decoding by the supervisor's loop, from its recorded transitions: its queue."""
    lag = [
        (r["wall_ns"] - r["hlc"][0]) / 1e6
        for topic, r, _ in read_records(run_dir / "supervisor.mcap")
        if topic == TRANSITION_TOPIC
    ]
    return {"p50": r3(pct(lag, 0.5)), "p99": r3(pct(lag, 0.99)), "max": r3(max(lag) if lag else None), "n": len(lag)}


def bench_supervisor(base: Path, quick: bool, repeats: int) -> dict[str, Any]:
    """Each setting ``repeats`` times, alternating: the p99 depends on the disk's fsync latency of the moment.

    The settings: the default (5 ms window, each transition held until every robot's stream is past
    it, 2 s at most), the window alone (no hold: the baseline), and a 1 ms window with the hold.
    """
    seconds = 4.0 if quick else 10.0
    out: dict[str, Any] = {}
    for rep in range(repeats):
        for w, h in ((5.0, UpOptions.hold_ms), (5.0, 0.0), (1.0, UpOptions.hold_ms)):
            r = bench_supervisor_once(base, w, seconds, run=rep, hold_ms=h)
            runs = out.setdefault(f"window_{w:g}ms_hold_{h:g}ms", {"runs": []})
            runs["runs"].append(r)
            p99s = [x["verdict_delay_ms"].get("p99") for x in runs["runs"]]
            runs["p99_ms_each"] = p99s
            runs["p99_ms_worst"] = max((x for x in p99s if x is not None), default=None)
            d = r["verdict_delay_ms"]
            row(
                "supervisor",
                f"window {w:g} ms, hold {h:g} ms (run {rep + 1}): verdict delay p50 / p99",
                f"{fmt(d.get('p50'))} / {fmt(d.get('p99'))}",
                f"max {fmt(d.get('max'))}, n={d.get('n')}; queue before decoding p99 "
                f"{fmt(r['arrival_lag_ms']['p99'])}; illegal {r['illegal_meta_states']}, lost {r['lost_events']}, "
                f"{r['publish_rate_per_s']}/s published, supervisor CPU {r['supervisor_cpu_cores']} cores",
            )
    return out


# ---------------------------------------------------------------------------------------------- 5 detect


def crash_verdicts(run_dir: Path, robot: int) -> list[dict[str, Any]]:
    """The ``crash`` verdicts about ``robot`` in supervisor.mcap, in order, with each record's log time."""
    try:
        recs = read_records(run_dir / "supervisor.mcap")
    except Exception:
        return []
    return [
        {**r, "log_ns": log_ns}
        for topic, r, log_ns in recs
        if topic == VERDICT_TOPIC and r.get("verdict") == "crash" and list(r.get("robots", [])) == [robot]
    ]


def crash_verdict(run_dir: Path, robot: int, nth: int = 0) -> dict[str, Any] | None:
    """The ``nth`` (from 0) ``crash`` verdict about ``robot``, or None."""
    found = crash_verdicts(run_dir, robot)
    return found[nth] if len(found) > nth else None


def bench_detect(base: Path, quick: bool, kills: int = 5) -> dict[str, Any]:
    """Robot 1 is killed ``kills`` times (restarted, and back in the swarm, in between); robot 2 is frozen once."""
    s = Swarm(UpOptions(spec=CORRECTED, robots=3, substrate="physical", duration=0, run_dir=str(base / "detect")))
    res: dict[str, Any] = {"lease_ms": 1000}
    frozen_pid: int | None = None
    kills = 2 if quick else kills
    try:
        s.start()
        s.wait_started()
        time.sleep(1.0 if quick else 2.0)
        samples: list[dict[str, Any]] = []
        for what, robot, sig, times in (("killed", 1, signal.SIGKILL, kills), ("frozen", 2, signal.SIGSTOP, 1)):
            for nth in range(times):
                p = s.procs[f"robot-{robot}"]
                t0 = time.time_ns()
                os.kill(p.pid, sig)
                reaped_ms = None
                if sig == signal.SIGSTOP:
                    frozen_pid = p.pid
                else:
                    p.wait(timeout=10)
                    reaped_ms = r3((time.time_ns() - t0) / 1e6)  # the kernel closed its sockets on the way
                    s.stopped_by[f"robot-{robot}"] = "SIGKILL"
                v = None
                deadline = time.monotonic() + 5.0
                while v is None and time.monotonic() < deadline:
                    time.sleep(0.02)
                    v = crash_verdict(s.run_dir, robot, nth)
                sample = {
                    "robot": robot,
                    "signal": signal.Signals(sig).name,
                    "seen_ms": r3((v["start"][0] - t0) / 1e6) if v else None,
                    "verdict_logged_ms": r3((v["log_ns"] - t0) / 1e6) if v else None,
                    "reaped_ms": reaped_ms,
                }
                if sig == signal.SIGSTOP:
                    os.kill(p.pid, signal.SIGCONT)
                    frozen_pid = None
                    res[what] = sample
                    continue
                samples.append(sample)
                if nth + 1 < times:  # back from its durable record, rejoined and settled, before the next kill
                    s.restart(robot)
                    time.sleep(3.0)
        seen = [x["seen_ms"] for x in samples if x["seen_ms"] is not None]
        reaped = [x["reaped_ms"] for x in samples if x["reaped_ms"] is not None]
        res["killed"] = {
            **samples[0],
            "kills": len(samples),
            "seen_ms": r3(statistics.median(seen)) if seen else None,
            "seen_ms_each": seen,
            "reaped_ms": r3(statistics.median(reaped)) if reaped else None,
            "verdict_logged_ms": r3(
                statistics.median([x["verdict_logged_ms"] for x in samples if x["verdict_logged_ms"] is not None])
            )
            if seen
            else None,
        }
        res["target"] = "killed within 5 ms; frozen bounded by the lease"
    finally:
        if frozen_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(frozen_pid, signal.SIGCONT)
        s.stop()
    for what in ("killed", "frozen"):
        r = res.get(what, {})
        many = f" (median of {r['kills']})" if r.get("kills", 1) > 1 else ""
        row(
            "detect",
            f"{what} robot ({r.get('signal')}) seen{many}",
            fmt(r.get("seen_ms")),
            f"verdict logged at {fmt(r.get('verdict_logged_ms'))}"
            + (f"; process reaped at {fmt(r.get('reaped_ms'))}" if r.get("reaped_ms") is not None else "")
            + (f"; each {r['seen_ms_each']}" if many else ""),
        )
    return res


# ---------------------------------------------------------------------------------------------- 6 scale


def boot_offsets(run_dir: Path, start_at_ns: int) -> list[float]:
    """Per robot, its boot transition's wall time minus the agreed start time, ms (> 0: it booted late)."""
    out = []
    for path in sorted(run_dir.glob("robot-*.mcap")):
        recs = read_records(path)
        if recs:
            out.append((recs[0][1]["wall_ns"] - start_at_ns) / 1e6)
    return out


def bench_scale_once(base: Path, k: int, duration: float) -> dict[str, Any]:
    s = Swarm(
        UpOptions(spec=CORRECTED, robots=k, substrate="physical", duration=duration, run_dir=str(base / f"scale-{k}"))
    )
    rss: dict[str, list[float]] = {}
    cpu_first: dict[str, float] = {}
    cpu_last: dict[str, float] = {}
    loads: list[list[float]] = []
    alive_at_end = False
    dead: list[str] = []
    t_spawn = t_ready = t_end = 0.0
    startup_cpu = 0.0

    def sample() -> None:
        for name, p in s.procs.items():
            m, c = rss_mb(p.pid), cpu_s(p.pid)
            if m is not None:
                rss.setdefault(name, []).append(m)
            if c is not None:
                cpu_first.setdefault(name, c)
                cpu_last[name] = c
        loads.append(loadavg())

    try:
        t_spawn = time.monotonic()
        s.start()
        s.wait_started(timeout=60)
        t_ready = time.monotonic()
        for name, p in s.procs.items():
            c = cpu_s(p.pid)
            if c is not None:
                cpu_first[name] = c
        startup_cpu = sum(cpu_first.values())
        end = t_ready + duration
        next_sample = t_ready + 1.0
        while time.monotonic() < end:
            dead = [n for n, p in s.procs.items() if p.poll() is not None]
            if dead:
                break
            if time.monotonic() >= next_sample:
                sample()
                next_sample += max(2.0, duration / 5)
            time.sleep(0.1)
        sample()
        t_end = time.monotonic()
        dead = [n for n, p in s.procs.items() if p.poll() is not None]
        alive_at_end = not dead
    finally:
        s.stop()
    summary = s.summary()
    boots = boot_offsets(s.run_dir, s.start_at_ns)
    robots_rss = [max(v) for n, v in rss.items() if n.startswith("robot-")]
    robots_mean = [statistics.fmean(v) for n, v in rss.items() if n.startswith("robot-")]
    wall = t_end - t_ready
    used = sum(cpu_last[n] - cpu_first.get(n, cpu_last[n]) for n in cpu_last)
    robot_cpu = [cpu_last[n] - cpu_first.get(n, cpu_last[n]) for n in cpu_last if n.startswith("robot-")]
    stable = (
        alive_at_end
        and summary["rounds_completed"] >= 1
        and summary["illegal_meta_states"] == 0
        and summary["consensus_disagreements"] == 0
        and summary["stalls"] == 0
    )
    return {
        "robots": k,
        "duration_s": duration,
        "start_delay_s": round(1.5 + 0.15 * k, 2),
        "stable": stable,
        "all_alive": alive_at_end,
        "dead": dead,
        "rounds_completed": summary["rounds_completed"],
        "illegal_meta_states": summary["illegal_meta_states"],
        "consensus_disagreements": summary["consensus_disagreements"],
        "stalls": summary["stalls"],
        "crashes": summary["crashes"],
        "lost_events": json.loads(Path(summary["report"]).read_text()).get("lost_events"),
        "messages_sent": summary["messages_sent"],
        "messages_rejected": summary["messages_rejected"],
        "verdict_delay_ms": summary["verdict_delay_ms"],
        "robot_rss_max_mb": r3(max(robots_rss) if robots_rss else None),
        "robot_rss_mean_mb": r3(statistics.fmean(robots_mean) if robots_mean else None),
        "supervisor_rss_max_mb": r3(max(rss.get("supervisor", [0.0]))),
        "total_rss_mb": r3(sum(max(v) for v in rss.values())),
        "cpu_cores": r3(used / wall) if wall > 0 else None,
        "robot_cpu_cores_max": r3(max(robot_cpu) / wall if robot_cpu and wall > 0 else None),
        "cpu_cores_incl_startup": r3((used + startup_cpu) / (t_end - t_spawn)) if t_end > t_spawn else None,
        "startup_cpu_s": r3(startup_cpu),
        "startup_wall_s": r3(t_ready - t_spawn),
        "loadavg": loads[-1] if loads else None,
        "loadavg_max_1m": max((x[0] for x in loads), default=None),
        "samples": len(loads),
        "booted_after_start": sum(1 for b in boots if b > 0),
        "last_boot_after_start_ms": r3(max(boots) if boots else None),
        "stopped_by": summary["stopped_by"].get("supervisor"),
    }


def bench_scale(base: Path, quick: bool) -> dict[str, Any]:
    sizes = (8,) if quick else (8, 16, 32)
    duration = 10.0 if quick else 20.0
    out: dict[str, Any] = {"cores": os.cpu_count(), "runs": []}
    for k in sizes:
        r = bench_scale_once(base, k, duration)
        out["runs"].append(r)
        row(
            "scale",
            f"K={k}: stable / rounds / illegal / stalls",
            f"{'yes' if r['stable'] else 'NO'} / {r['rounds_completed']} / {r['illegal_meta_states']} / {r['stalls']}",
            f"disagreements {r['consensus_disagreements']}, crashes {r['crashes']}",
        )
        row(
            "scale",
            f"K={k}: robot RSS max / mean",
            f"{fmt(r['robot_rss_max_mb'], 'MB', 1)} / {fmt(r['robot_rss_mean_mb'], 'MB', 1)}",
            f"supervisor {fmt(r['supervisor_rss_max_mb'], 'MB', 1)}",
        )
        row(
            "scale",
            f"K={k}: CPU (cores, steady) / load 1m",
            f"{r['cpu_cores']} / {r['loadavg_max_1m']}",
            f"start: {r['startup_cpu_s']} CPU-s in {r['startup_wall_s']} s, "
            f"{r['booted_after_start']} robot(s) booted after the start time",
        )
    stable = [r["robots"] for r in out["runs"] if r["stable"]]
    out["largest_stable"] = max(stable) if stable else None
    return out


# ---------------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    global _out
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print one JSON object at the end (the table goes to stderr)")
    p.add_argument("--quick", action="store_true", help="shorter runs, K = 8 only")
    p.add_argument(
        "--only", default="", help=f"comma-separated subset of {', '.join(ITEMS)} (the baseline always runs)"
    )
    p.add_argument("--run-dir", default="", help="where the run directories go (default: a temporary directory)")
    p.add_argument("--keep", action="store_true", help="keep the run directories")
    p.add_argument(
        "--consensus-speed",
        type=float,
        default=4.0,
        help="time-lapse (--sub speed=) of the consensus item, for more rounds in its 20 s "
        "(default 4; a round is message-driven and the link delay is 0)",
    )
    p.add_argument(
        "--supervisor-repeats",
        type=int,
        default=0,
        help="runs of each window in the supervisor item (default 2, quick 1)",
    )
    args = p.parse_args(argv)
    only = [x.strip() for x in args.only.split(",") if x.strip()] or list(ITEMS)
    unknown = [x for x in only if x not in ITEMS]
    if unknown:
        p.error(f"--only: unknown item(s) {', '.join(unknown)} (known: {', '.join(ITEMS)})")
    repeats = args.supervisor_repeats or (1 if args.quick else 2)
    if args.json:
        _out = sys.stderr
    base = Path(args.run_dir).resolve() if args.run_dir else Path(tempfile.mkdtemp(prefix="swarmrt-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"machine": {"cores": os.cpu_count(), "loadavg_start": loadavg()}}
    started = time.monotonic()
    say(f"swarmrt runtime benchmark ({'quick' if args.quick else 'full'}), {os.cpu_count()} cores, loopback")
    say(f"  {'item':<11} {'figure':<40} {'value':>16}  note")
    rtt_p50: float | None = None

    def run(name: str, fn: Callable[[], dict[str, Any]]) -> None:
        t = time.monotonic()
        try:
            results[name] = fn()
        except Exception as e:  # one item failing must not stop the others
            results[name] = {"error": f"{type(e).__name__}: {e}"}
            row(name, "ERROR", "", results[name]["error"][:200])
        results[name]["elapsed_s"] = round(time.monotonic() - t, 1)

    try:
        run("baseline", lambda: bench_baseline(args.quick))
        rtt_p50 = results["baseline"].get("p50_ms")
        if "consensus" in only:
            sealed_p50 = results["baseline"].get("sealed", {}).get("p50_ms")
            run("consensus", lambda: bench_consensus(base, args.quick, rtt_p50, args.consensus_speed, sealed_p50))
        if "throughput" in only:
            run("throughput", lambda: bench_throughput(base, args.quick))
        if "supervisor" in only:
            run("supervisor", lambda: bench_supervisor(base, args.quick, repeats))
        if "detect" in only:
            run("detect", lambda: bench_detect(base, args.quick))
        if "scale" in only:
            run("scale", lambda: bench_scale(base, args.quick))
    finally:
        results["elapsed_s"] = round(time.monotonic() - started, 1)
        results["machine"]["loadavg_end"] = loadavg()
        if args.keep or args.run_dir:
            results["run_dir"] = str(base)
        else:
            shutil.rmtree(base, ignore_errors=True)
    say(f"done in {results['elapsed_s']} s" + (f"; run directories in {base}" if "run_dir" in results else ""))
    if args.json:
        print(json.dumps(results, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
