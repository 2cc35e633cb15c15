"""The runtime benchmark's items on the supervisor: its verdict delay under load, and failure detection.

``supervisor`` and ``detect`` of ``tools/bench_runtime.py`` (its docstring says what each measures).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import statistics
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import HlcClock
from swarmrt.core.transport import keys
from swarmrt.runtime.launch import Swarm, UpOptions, stop_process
from swarmrt.runtime.recording import TRANSITION_TOPIC, VERDICT_TOPIC, read_records
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport, free_tcp_ports
from swarmrt.wire import BROADCAST, Sealer, load_key
from tools._bench_runtime_common import CORRECTED, FLAWED, cpu_s, fmt, pct, r3, row

__all__ = [
    "arrival_lag",
    "bench_detect",
    "bench_supervisor",
    "bench_supervisor_once",
    "crash_verdict",
    "crash_verdicts",
    "walk",
]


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
    """The supervisor alone, fed ``k`` robots' transitions at ``rate`` per robot for ``seconds``: its verdict delay.

    With a reorder window of ``window_ms`` and a hold of ``hold_ms``; the run directory (numbered by ``run``)
    goes under ``base``.
    """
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


def crash_verdict(run_dir: Path, robot: int, since_ns: int) -> dict[str, Any] | None:
    """The first ``crash`` verdict about ``robot`` that starts at or after ``since_ns`` (wall ns), or None.

    Matched by time, not by count: a restart can bring a crash verdict of its own (the
    restarted robot's token, then frames of a newer incarnation), so the nth verdict is not
    the nth kill's.
    """
    return next((v for v in crash_verdicts(run_dir, robot) if int(v["start"][0]) >= since_ns), None)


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
                    v = crash_verdict(s.run_dir, robot, t0)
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
