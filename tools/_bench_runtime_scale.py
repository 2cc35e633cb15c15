"""The runtime benchmark's ``scale`` item: the largest stable swarm, with the memory and CPU it takes.

``scale`` of ``tools/bench_runtime.py`` (its docstring says what it measures).
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.recording import TRANSITION_TOPIC, read_records
from tools._bench_runtime_common import CORRECTED, cpu_s, fmt, loadavg, r3, row, rss_mb

__all__ = ["bench_scale", "bench_scale_once", "boot_offsets"]


# ---------------------------------------------------------------------------------------------- 6 scale


def boot_offsets(run_dir: Path, start_at_ns: int) -> list[float]:
    """Per robot, its boot transition's wall time minus the agreed start time, ms (> 0: it booted late)."""
    out = []
    for path in sorted(run_dir.glob("robot-*.mcap")):
        recs = [r for r in read_records(path) if r[0] == TRANSITION_TOPIC]  # not the trace (its header comes first)
        if recs:
            out.append((recs[0][1]["wall_ns"] - start_at_ns) / 1e6)
    return out


def bench_scale_once(base: Path, k: int, duration: float, substrate: str = "physical") -> dict[str, Any]:
    """A swarm of ``k`` robots on ``substrate`` for ``duration`` seconds (its run directory under ``base``):
    stable, and at what cost."""
    s = Swarm(
        UpOptions(spec=CORRECTED, robots=k, substrate=substrate, duration=duration, run_dir=str(base / f"scale-{k}"))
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
    summary = s.run_summary()
    counts = summary.counts
    boots = boot_offsets(s.run_dir, s.start_at_ns)
    robots_rss = [max(v) for n, v in rss.items() if n.startswith("robot-")]
    robots_mean = [statistics.fmean(v) for n, v in rss.items() if n.startswith("robot-")]
    wall = t_end - t_ready
    used = sum(cpu_last[n] - cpu_first.get(n, cpu_last[n]) for n in cpu_last)
    robot_cpu = [cpu_last[n] - cpu_first.get(n, cpu_last[n]) for n in cpu_last if n.startswith("robot-")]
    stable = (
        alive_at_end
        and counts.rounds_completed >= 1
        and counts.illegal_meta_states == 0
        and counts.consensus_disagreements == 0
        and counts.stalls == 0
    )
    return {
        "robots": k,
        "substrate": substrate,
        "duration_s": duration,
        "start_delay_s": round(1.5 + 0.15 * k, 2),
        "stable": stable,
        "all_alive": alive_at_end,
        "dead": dead,
        "rounds_completed": counts.rounds_completed,
        "illegal_meta_states": counts.illegal_meta_states,
        "consensus_disagreements": counts.consensus_disagreements,
        "stalls": counts.stalls,
        "crashes": counts.crashes,
        "lost_events": json.loads(Path(summary.report).read_text()).get("lost_events"),
        "messages_sent": summary.messages_sent,
        "messages_rejected": summary.messages_rejected,
        "verdict_delay_ms": dict(counts.verdict_delay_ms),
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
        "stopped_by": summary.stopped_by.get("supervisor"),
    }


def bench_scale(
    base: Path,
    quick: bool,
    sizes: tuple[int, ...] | None = None,
    substrate: str = "physical",
    duration: float | None = None,
) -> dict[str, Any]:
    """Swarms of ``sizes`` robots (default 8, 16 and 32; 8 only if ``quick``) on ``substrate`` for ``duration``
    seconds each (default 20, quick 10), run directories under ``base``: the largest stable one."""
    sizes = sizes or ((8,) if quick else (8, 16, 32))
    duration = duration or (10.0 if quick else 20.0)
    out: dict[str, Any] = {"cores": os.cpu_count(), "substrate": substrate, "runs": []}
    for k in sizes:
        r = bench_scale_once(base, k, duration, substrate)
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
