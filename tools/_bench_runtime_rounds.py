"""The runtime benchmark's items over the mesh: the Zenoh baseline, one consensus round, throughput.

``baseline``, ``consensus`` and ``throughput`` of ``tools/bench_runtime.py`` (its docstring
says what each measures).
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from pathlib import Path
from typing import Any

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import HlcClock
from swarmrt.core.transport import keys
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.recording import TRANSITION_TOPIC, read_records
from swarmrt.runtime.zenoh_transport import ZenohTransport
from swarmrt.wire import Opener, Rejected, Sealer, load_key
from tools._bench_runtime_common import (
    CORRECTED,
    ZERO_DELAY,
    Counter,
    StatsWatcher,
    SwarmWithout,
    cpu_s,
    fmt,
    fsync_cost,
    mesh_observer,
    pct,
    r3,
    ratio,
    row,
    wait_for,
)
from tools.bench_zenoh import measure_round, measure_rtt, measure_sealed_rtt

__all__ = [
    "RESYNC_BODY",
    "bench_baseline",
    "bench_consensus",
    "bench_throughput",
    "in_process_open_rate",
    "rounds_from_logs",
]


# ---------------------------------------------------------------------------------------------- 1 baseline


def bench_baseline(quick: bool) -> dict[str, Any]:
    """The raw and the sealed Zenoh round trips, and a round's message pattern in bare Zenoh (shorter if ``quick``)."""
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
    """Consensus rounds of 3 robots with zero link delay, at ``speed``, against the round trips measured first.

    The run directory goes under ``base``; ``quick`` runs 10 s instead of 20.  ``rtt_p50`` is the raw round
    trip and ``sealed_p50`` the sealed one (two of them: the floor under a round).
    """
    duration = 10.0 if quick else 20.0
    sub = [*ZERO_DELAY] + ([f"speed={speed:g}"] if speed != 1 else [])
    s = Swarm(
        UpOptions(
            spec=CORRECTED, robots=3, substrate="physical", duration=duration, sub=sub, run_dir=str(base / "consensus")
        )
    )
    s.run()  # start, run, and stop by pid in its own finally
    assert s.result is not None  # run() returned: its summary is written
    counts = s.result.counts
    t = counts.timing.get("consensus->path_finding", {})
    won = rounds_from_logs(s.run_dir)
    lat = [w["ms"] for w in won]
    hops = [w["first_hop_ms"] for w in won if w["first_hop_ms"] is not None]
    fs = fsync_cost(s.run_dir)
    res: dict[str, Any] = {
        "robots": 3,
        "duration_s": duration,
        "sub": sub,
        "rounds_completed": counts.rounds_completed,
        "illegal_meta_states": counts.illegal_meta_states,
        "consensus_disagreements": counts.consensus_disagreements,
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
        f"{counts.rounds_completed} / {counts.illegal_meta_states} / {counts.consensus_disagreements}",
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
    """Messages handled per second by robot 0: this process, as robot 3, keeps ``window`` lookups in flight.

    The run directory goes under ``base``; ``quick`` measures 3 s instead of 5.
    """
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
    """Frames opened and checked per second in this process: ``n`` RESYNCs sealed by ``me`` with ``key``."""
    sealer = Sealer(key, swarm, me, time.time_ns())
    hlc = HlcClock(time.time_ns)
    frames = [sealer.seal(0, Kind.RESYNC, 0, hlc.now(), RESYNC_BODY) for _ in range(n)]
    opener = Opener(key, swarm, k, now_ns=time.time_ns)
    t = time.perf_counter()
    for f in frames:
        opener.open(f)
    return round(n / (time.perf_counter() - t))
