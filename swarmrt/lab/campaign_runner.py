"""``swarmrt campaign``: many seeded trials per design x substrate, Table I and the incidence of illegal states.

    swarmrt campaign --trials 40                                  # both designs, both substrates, sim engine
    swarmrt campaign --trials 200 --duration 30 --sweep dt,latency --jobs 2
    swarmrt campaign --trials 2000 --cluster tcp://10.0.0.5:8786    # on a running Dask scheduler's workers
    swarmrt campaign --designs flawed --substrates physical --trials 6 --duration 6 --engine live

Every (design, substrate) cell runs the same seeds ``--seed .. --seed + trials - 1``
(:mod:`swarmrt.lab.campaign`); ``--engine sim`` runs them in the deterministic simulator
(on ``--jobs`` worker processes of a local Dask cluster, or on the workers of the running
scheduler ``--cluster`` names), ``--engine live`` as real processes over Zenoh on loopback,
one swarm at a time, here.  ``--sweep`` adds, with the sim engine, the cells of every value of
the swept parameters (``dt``: the paper's deltas times 0.1 .. 10; ``latency``: the
one-way link latency 0.5 .. 128 ms).

Written to ``--out`` (default ``campaign/<stamp>``): ``trials.csv`` (every trial),
``table1.csv`` (transition times beside the paper's, baseline trials only),
``incidence.csv`` / ``incidence.json`` (Wilson 95 % intervals), ``timing_histograms.png``,
``incidence.png``, with ``--sweep`` ``sweep.csv`` and ``sweep_dt.png`` / ``sweep_latency.png``,
and ``campaign.json`` (the command, the seeds, the git commit, the versions).

Exit 0: the campaign ran (whatever it found); 2: a usage error (it names the bad argument).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.metadata
import logging
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeRemainingColumn

from swarmrt.core import argtypes
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.heartbeat import HEARTBEAT_S, Heartbeat, heartbeat_every
from swarmrt.core.spec import load_spec
from swarmrt.core.units import InProcess, Runner
from swarmrt.lab.campaign import (
    DESIGNS,
    ENGINES,
    SUBSTRATES,
    SWEEP_GRID,
    SWEEP_NAMES,
    Task,
    design_path,
    is_paper_design,
    plan,
    run_task,
    trial_seeds,
    untimed_warnings,
)
from swarmrt.lab.records import write_csv, write_json
from swarmrt.lab.stats import (
    IncidenceRow,
    TimingRow,
    TrialResult,
    incidence,
    render_incidence,
    render_timing_table,
    timing_table,
)
from swarmrt.runtime.cluster import open_runner

__all__ = ["main", "parser", "run", "verdict"]


def _xlabels(paper: bool) -> dict[str, str]:
    """Axis labels of the sweep plots: the deltas scaled are the paper's only for the paper's designs."""
    return {
        "dt_scale": "timing spread (x paper delta)" if paper else "timing spread (x the spec's timing: deltas)",
        "latency_ms": "link latency (ms)",
    }


MAX_JOBS = 256  # worker processes


def parser() -> argparse.ArgumentParser:
    """The parser of ``swarmrt campaign``."""
    p = argtypes.Parser(
        prog="swarmrt campaign",
        description="Seeded trials per design x substrate: Table I and the incidence of illegal meta-states.",
    )
    p.add_argument("--designs", default=",".join(DESIGNS), help="comma-separated: flawed, corrected or spec files")
    p.add_argument("--substrates", default=",".join(SUBSTRATES), help="comma-separated: simulation, physical")
    p.add_argument("--trials", type=argtypes.positive(), default=40, help="trials (seeds) per cell (default 40)")
    p.add_argument(
        "--engine",
        default="sim",
        choices=ENGINES,
        help="sim (deterministic simulator, default) or live (real processes)",
    )
    p.add_argument(
        "--duration",
        type=argtypes.seconds(strict=True),
        default=30.0,
        help="seconds of swarm time per trial (default 30)",
    )
    p.add_argument(
        "--robots",
        "-k",
        type=argtypes.robots,
        help="robots per swarm, 2 to 1000 (at most 64 with --world; default: each spec's)",
    )
    p.add_argument("--world", action="store_true", help="run the pymunk world too (much slower)")
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override the environment, as `swarmrt up --env` (e.g. charged=4000,500 or weight.reject=0.5)",
    )
    p.add_argument("--sweep", default="", help="comma-separated: dt, latency (sim engine)")
    p.add_argument("--seed", type=argtypes.seed, default=1, help="the first trial seed (default 1)")
    p.add_argument("--out", type=argtypes.output_dir, help="output directory (default campaign/<stamp>)")
    p.add_argument(
        "--jobs",
        type=argtypes.positive(MAX_JOBS),
        help="worker processes of a local Dask cluster for the sim engine (default 1: none)",
    )
    p.add_argument(
        "--cluster",
        type=argtypes.scheduler_address,
        metavar="tcp://HOST:PORT",
        help="run the sim engine's trials on the workers of a running Dask scheduler",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--progress",
        type=argtypes.seconds(),
        metavar="S",
        help=f"a line on stderr every S seconds: trials done, trials/s, memory, seconds (default {HEARTBEAT_S:g} "
        "where no progress bar is drawn: off a terminal or with --quiet; 0: none)",
    )
    return p


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    """``swarmrt campaign`` on ``argv`` (default: the process's arguments); returns its exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    ns = parser().parse_args(args)
    logging.basicConfig(level=logging.ERROR)
    try:
        return run(ns, args)
    except SwarmError as e:
        print(f"swarmrt campaign: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2


# --------------------------------------------------------------------------- running


def _execute(tasks: Sequence[Task], runner: Runner) -> Iterator[tuple[int, TrialResult]]:
    """(index, result) of every task: live ones here one by one, sim ones by ``runner``, as they complete."""
    live = [(i, t) for i, t in enumerate(tasks) if t.engine == "live"]
    sim = [(i, t) for i, t in enumerate(tasks) if t.engine != "live"]
    for i, t in live:
        yield i, run_task(t)
    chunk = max(1, min(16, len(sim) // (runner.workers * 8)))  # short trials go to a worker a few at a time
    for n, r in runner.run(
        run_task, [t for _, t in sim], name=lambda n: f"trial {_trial_name(sim[n][1])}", chunk=chunk
    ):
        yield sim[n][0], r


def _trial_name(t: Task) -> str:
    return f"{_cell_name(t)} seed {t.seed}"


def _cell_name(t: Task) -> str:
    extra = ", ".join(f"{k}={v:g}" for k, v in sorted(t.params.items()))
    return f"{t.design} / {t.substrate}" + (f" ({extra})" if extra else "") + f" [{t.engine}]"


def run_all(
    tasks: Sequence[Task], runner: Runner | None = None, quiet: bool = False, progress: float | None = None
) -> list[TrialResult]:
    """Every task's result, in task order, with one progress bar per cell; ``runner`` runs the sim trials.

    ``progress`` is the ``--progress`` flag: the seconds between two heartbeat lines on stderr
    (None: the default of :func:`~swarmrt.core.heartbeat.heartbeat_every`; 0: none).
    """
    runner = runner or InProcess()
    results: list[TrialResult | None] = [None] * len(tasks)
    console = Console(stderr=True)
    every = heartbeat_every(progress, bar=console.is_terminal and not quiet)
    beat = Heartbeat(sys.stderr, every, time.monotonic, "campaign", "trials", len(tasks)) if every > 0 else None
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet,
        transient=len({t.cell for t in tasks}) > 12,
    ) as bar:
        cells: dict[tuple[Any, ...], TaskID] = {}
        for t in tasks:
            key = (*t.cell, t.engine)
            if key not in cells:
                total = sum(1 for u in tasks if (*u.cell, u.engine) == key)
                cells[key] = bar.add_task(_cell_name(t), total=total)
        for n, (i, r) in enumerate(_execute(tasks, runner), 1):
            results[i] = r
            t = tasks[i]
            bar.advance(cells[(*t.cell, t.engine)])
            if beat is not None:
                beat(n)
    done = [r for r in results if r is not None]
    if len(done) != len(tasks):
        raise RuntimeError(f"{len(tasks) - len(done)} trial(s) produced no result")
    return done


# --------------------------------------------------------------------------- reporting


def _pct(x: float) -> str:
    return f"{100 * x:.1f}".rstrip("0").rstrip(".")


def _ci(r: IncidenceRow) -> str:
    return f"95 % CI {_pct(r.low)}-{_pct(r.high)} %"


def verdict(rows: Sequence[IncidenceRow]) -> str:
    """One paragraph: per design the incidence on each substrate, and whether the paper's claim holds."""
    parts: list[str] = []
    by_design: dict[tuple[str, str], list[IncidenceRow]] = {}
    for r in rows:
        by_design.setdefault((r.design, r.engine), []).append(r)
    engines = {r.engine for r in rows}
    for (design, engine), group in by_design.items():
        name = design if len(engines) == 1 else f"{design} ({engine} engine)"
        if all(r.illegal_trials == 0 for r in group):
            ns = {r.trials for r in group}
            highs = max(r.high for r in group)
            where = "on both substrates" if len(group) == 2 else "on " + ", ".join(r.substrate for r in group)
            count = f"0/{ns.pop()}" if len(ns) == 1 else "0"
            parts.append(f"{name}: {count} {where} (95 % CI 0-{_pct(highs)} %)")
            continue
        cells = [
            f"{r.illegal_trials}/{r.trials} {r.substrate} trials ({_pct(r.estimate)} %, {_ci(r)})"
            for r in sorted(group, key=lambda r: r.substrate != "physical")
        ]
        parts.append(f"{name}: illegal meta-states in " + " and ".join(cells))
    text = "; ".join(parts) + "."
    claims = []
    for engine in sorted(engines):
        flawed = {r.substrate: r for r in rows if r.engine == engine and r.design == "flawed"}
        corrected = [r for r in rows if r.engine == engine and r.design == "corrected"]
        if corrected:
            clean = all(r.illegal_trials == 0 for r in corrected)
            claims.append(
                "the corrected design never reached an illegal meta-state"
                if clean
                else "the corrected design DID reach an illegal meta-state (a safety violation)"
            )
        if flawed:
            hit = [s for s, r in flawed.items() if r.illegal_trials > 0]
            claims.append(
                f"the flawed design reached one on {len(hit)} of {len(flawed)} substrate(s)"
                + (f" ({', '.join(hit)})" if hit else "")
            )
            if "physical" in flawed and "simulation" in flawed:
                p, s = flawed["physical"], flawed["simulation"]
                rel = (
                    "more often on physical than on simulation"
                    if p.estimate > s.estimate
                    else "less often on physical than on simulation"
                    if p.estimate < s.estimate
                    else "as often on physical as on simulation"
                )
                overlap = p.low <= s.high and s.low <= p.high
                claims.append(
                    rel
                    + (" (the intervals overlap)" if overlap else " (the intervals do not overlap)")
                    + (", as in the paper" if rel.startswith("more") else "; the paper reports more often on physical")
                )
    if claims:
        joined = "; ".join(claims)
        text += " " + joined[0].upper() + joined[1:] + "."
    return text


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=Path(__file__).resolve().parent,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _git_commit() -> tuple[str, bool | None]:
    """``git rev-parse HEAD`` (or "unknown") and whether the working tree differs from it."""
    head = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain")
    return (head or "unknown", None if status is None else bool(status))


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("swarmrt", "eclipse-zenoh", "matplotlib", "numpy", "rich", "pymunk", "mcap"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _paper(designs: Sequence[str]) -> dict[str, dict[str, dict[str, tuple[float, float]]]]:
    """Per design label: the spec's Table I rows (substrate -> transition -> (mean, delta))."""
    out: dict[str, dict[str, dict[str, tuple[float, float]]]] = {}
    for d in designs:
        spec = load_spec(design_path(d))
        out[d] = {s: dict(rows) for s, rows in spec.timing.items()}
    return out


def write_outputs(
    out: Path, results: Sequence[TrialResult], tasks: Sequence[Task], papers: Mapping[str, Any], paper: bool = True
) -> dict[str, Any]:
    """Every file of the campaign; returns the tables the terminal shows."""
    from swarmrt.lab.plots import incidence_bars, sweep_plot, timing_histograms

    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "trials.csv", results, TrialResult)
    baseline = [r for r in results if not r.params]
    table: list[TimingRow] = []
    for design, paper in papers.items():
        table.extend(
            timing_table([r for r in baseline if r.design == design], paper, by=("design", "substrate", "engine"))
        )
    write_csv(out / "table1.csv", table, TimingRow)
    rows = incidence(baseline, by=("design", "substrate", "engine"))
    write_csv(out / "incidence.csv", rows, IncidenceRow)
    write_json(out / "incidence.json", rows)
    merged: dict[str, dict[str, tuple[float, float]]] = {}
    for paper in papers.values():
        for sub, trs in paper.items():
            for key, row in trs.items():
                merged.setdefault(sub, {}).setdefault(key, row)
    files = ["trials.csv", "table1.csv", "incidence.csv", "incidence.json"]
    # the histograms show Table I's transitions (all of them when the specs give no table)
    shown = [
        dataclasses.replace(r, samples={k: v for k, v in r.samples.items() if k in merged.get(r.substrate, {})})
        for r in baseline
    ]
    timing_histograms(shown if any(r.samples for r in shown) else baseline, out / "timing_histograms.png", merged)
    incidence_bars(rows, out / "incidence.png")
    files += ["timing_histograms.png", "incidence.png"]
    sweep_rows: list[IncidenceRow] = []
    for name, param in SWEEP_NAMES.items():
        chosen = [r for r in results if param in r.params]
        if not chosen:
            continue
        prow = incidence(chosen, by=("design", "substrate", param))
        sweep_rows.extend(prow)
        sweep_plot(prow, param, out / f"sweep_{name}.png", _xlabels(paper)[param], log_x=True)
        files.append(f"sweep_{name}.png")
    if sweep_rows:
        write_csv(out / "sweep.csv", sweep_rows, IncidenceRow)
        files.append("sweep.csv")
    return {"table": table, "incidence": rows, "sweep": sweep_rows, "files": files}


def run(ns: argparse.Namespace, argv: Sequence[str] = ()) -> int:
    """Run the campaign the parsed flags ``ns`` describe, and report it; ``argv`` is quoted as its command."""
    designs = _names(ns.designs)
    substrates = _names(ns.substrates)
    sweep = _names(ns.sweep)
    if ns.engine not in ENGINES:
        raise UsageError(f"unknown engine {ns.engine!r}: expected {' or '.join(ENGINES)}")
    if ns.jobs is not None and ns.jobs < 1:
        raise UsageError(f"--jobs {ns.jobs}: expected at least 1")
    if ns.jobs is not None and ns.cluster is not None:
        raise UsageError(f"--jobs {ns.jobs} means nothing with --cluster: the cluster's workers run the trials")
    tasks = plan(
        designs,
        substrates,
        ns.trials,
        seed=ns.seed,
        duration=ns.duration,
        engine=ns.engine,
        sweep=sweep,
        world=ns.world,
        env=ns.env,
        robots=ns.robots,
    )
    for line in untimed_warnings(tasks):
        print(f"swarmrt campaign: warning: {line}", file=sys.stderr, flush=True)
    paper = all(is_paper_design(d) for d in designs)
    labels = list(dict.fromkeys(t.design for t in tasks))
    papers = _paper(designs)
    papers = {label: papers[d] for label, d in zip(labels, designs, strict=True)}
    out = Path(ns.out) if ns.out else Path("campaign") / time.strftime("%Y%m%d-%H%M%S")
    try:  # before the trials, so that a directory that cannot be made costs no results
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {argtypes.quote(str(out))}: cannot create it ({e.strerror})") from None
    t0 = time.perf_counter()
    sim = any(t.engine != "live" for t in tasks)  # live trials run here: no cluster for them
    with open_runner(ns.jobs or 1, ns.cluster) if sim else contextlib.nullcontext(InProcess()) as runner:
        results = run_all(tasks, runner, ns.quiet, ns.progress)
    wall = time.perf_counter() - t0
    shown = write_outputs(out, results, tasks, papers, paper)
    command = "swarmrt campaign " + shlex.join(argv) if argv else "swarmrt campaign"
    commit, dirty = _git_commit()
    meta = {
        "command": command,
        "designs": designs,
        "substrates": substrates,
        "engine": ns.engine,
        "trials": ns.trials,
        "duration_s": ns.duration,
        "robots": ns.robots,  # None: each spec's
        "world": ns.world,
        "env": ns.env,
        "sweep": {SWEEP_NAMES[s]: list(SWEEP_GRID[SWEEP_NAMES[s]]) for s in sweep},
        "seeds": trial_seeds(ns.seed, ns.trials),
        "jobs": ns.jobs or 1,
        "cluster": ns.cluster,
        "trial_count": len(results),
        "wall_s": round(wall, 3),
        "git_commit": commit,
        "git_dirty": dirty,
        "versions": _versions(),
        "files": [*shown["files"], "campaign.json"],
    }
    write_json(out / "campaign.json", meta)
    sim_s = sum(t.duration for t in tasks)
    size = f" of {ns.robots} robots" if ns.robots else ""
    print(
        f"campaign: {len(results)} trials{size} ({ns.trials} seeds {ns.seed}..{ns.seed + ns.trials - 1} per cell), "
        f"{sim_s:.0f} s of swarm time in {wall:.1f} s; files in {out}/"
    )
    if paper:
        print("\nTable I: transition times (baseline trials) beside the paper's")
    else:
        print("\nTransition times (baseline trials) beside each spec's timing: rows (the paper's, for its designs)")
    print(render_timing_table(shown["table"], "paper" if paper else "spec timing"))
    print("Incidence of illegal meta-states (trials with at least one), Wilson 95 % intervals")
    print(render_incidence(shown["incidence"]))
    if shown["sweep"]:
        print("Sweeps (sim engine)")
        print(render_incidence(shown["sweep"]))
    print(verdict(shown["incidence"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
