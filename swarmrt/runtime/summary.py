"""What a run leaves behind, typed: its summary (``summary.json``).

``swarmrt up`` (:class:`swarmrt.runtime.launch.Swarm`) writes it into the run directory, beside
its process table ``run.json`` (:mod:`swarmrt.runtime.run_info`); the campaign, the scenario
runner and the tests read them back.  The JSON layout is the contract, so :class:`RunSummary`
reads and writes exactly it:
``from_dict(to_dict())`` is the identity and ``to_json`` writes the bytes the launcher always
wrote.  Reading a file that is not such a summary fails with one line naming the file and the
key path of the first thing wrong (``summary.json: exits[1].t_s: expected a number, found 'x'``).

:class:`RunCounts` is the part that the supervisor counts -- rounds, illegal episodes,
disagreements, faults seen, timing -- and that the simulator's summary
(:meth:`swarmrt.runtime.monitor.Monitor.summary`) holds in the same keys; the judging rules
(:mod:`swarmrt.runtime.judge`) read nothing else.

:func:`read_run_files` gathers what the processes of a run wrote (the supervisor's
``report.json``, each robot's ``robot-<i>.json``, the world's ``world.json``, the MCAP
recordings) into the parts of a summary the launcher does not know itself.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarmrt.core.errors import UsageError
from swarmrt.runtime._json_shapes import OBJECTS, Shape, check, load_object, no_other_keys, take, write_atomically

__all__ = ["RunCounts", "RunFiles", "RunSummary", "read_run_files"]

_COUNT_SHAPES: dict[str, Shape] = {
    "rounds_completed": "int",
    "illegal_meta_states": "int",
    "consensus_disagreements": "int",
    "stalls": "int",
    "crashes": "int",
    "rejoins": "int",
    "resyncs": "int",
    "illegal_intervals": OBJECTS,
    "verdict_delay_ms": "object",
    "timing": "object",
}


@dataclass(frozen=True)
class RunCounts:
    """What the supervisor counted over a run, in the keys of its report and of every summary.

    ``rounds_completed`` are the consensus rounds that completed, ``illegal_meta_states`` the
    episodes of an illegal meta-state (each of ``illegal_intervals`` is one: invariant, robots,
    meta-state, duration), ``consensus_disagreements`` the disagreement verdicts (two masters, a
    foreign path, a queue regression, a round without a master); ``stalls``, ``crashes``,
    ``rejoins`` and ``resyncs`` count those verdicts; ``verdict_delay_ms`` holds the verdict
    delay's percentiles and ``timing`` the per-transition times (``"from->to"`` ->
    ``n``, ``mean_ms``, ``std_ms``).
    """

    rounds_completed: int
    illegal_meta_states: int
    consensus_disagreements: int
    stalls: int
    crashes: int
    rejoins: int
    resyncs: int
    illegal_intervals: Sequence[Mapping[str, Any]] = ()
    verdict_delay_ms: Mapping[str, Any] = field(default_factory=dict)
    timing: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, obj: Mapping[str, Any], where: str) -> RunCounts:
        """The counts in ``obj`` (a summary, a report or the simulator's summary; other keys are ignored).

        ``where`` names the source in the one-line error for a missing or malformed key.
        """
        return cls(**take(obj, _COUNT_SHAPES, where))

    @classmethod
    def from_report(cls, report: Mapping[str, Any]) -> RunCounts:
        """The counts of a supervisor's ``report.json`` as the launcher takes them: a missing key counts 0."""
        return cls(
            rounds_completed=report.get("rounds_completed", 0),
            illegal_meta_states=report.get("illegal_meta_states", 0),
            consensus_disagreements=report.get("consensus_disagreements", 0),
            stalls=report.get("stalls", 0),
            crashes=report.get("crashes", 0),
            rejoins=report.get("rejoins", 0),
            resyncs=report.get("resyncs", 0),
            illegal_intervals=report.get("illegal_intervals", []),
            verdict_delay_ms=report.get("verdict_delay_ms", {}),
            timing=report.get("timing", {}),
        )


_SUMMARY_SHAPES: dict[str, Shape] = {
    "design": "str",
    "substrate": "str",
    "robots": "int",
    "seed": "int",
    "duration_s": "number",
    **{k: _COUNT_SHAPES[k] for k in ("rounds_completed", "illegal_meta_states", "consensus_disagreements")},
    **{k: _COUNT_SHAPES[k] for k in ("stalls", "crashes", "rejoins", "resyncs")},
    "messages_sent": "int",
    "messages_rejected": "int",
    **{k: _COUNT_SHAPES[k] for k in ("illegal_intervals", "verdict_delay_ms", "timing")},
    "robot_stats": OBJECTS,
    "run_dir": "str",
    "report": "str",
    "recordings": ("list", "str"),
    "stopped_by": ("dict", "str"),
    "exits": OBJECTS,
    "process_faults": OBJECTS,
    "interrupted": "bool",
    "ended_by": "str",
    "tls": ("optional", "object"),
    "world": "object",
    "video": ("optional", "str"),
}
_SUMMARY_OPTIONAL: dict[str, Shape] = {"report_error": "str", "recovered_recordings": ("list", "str")}


@dataclass(frozen=True)
class RunSummary:
    """A run's summary, as ``swarmrt up`` writes it to ``summary.json`` and :meth:`Swarm.run` returns it.

    What ran: ``design``, ``substrate``, ``robots``, ``seed``, ``duration_s``.  What the supervisor
    counted: ``counts`` (:class:`RunCounts`).  What the robots counted: ``messages_sent`` and
    ``messages_rejected`` (the supervisor's rejections included), each robot's own report in
    ``robot_stats``.  Where it is: ``run_dir``, the supervisor's ``report``, the MCAP
    ``recordings``.  How the processes ended: ``stopped_by`` (process name -> the signal that
    stopped it, ``exited``, or how it died), ``exits`` (robots that ended while the swarm ran, not
    by the launcher), ``process_faults`` (the kills, stops and restarts carried out).  How the run
    ended: ``interrupted`` and ``ended_by`` (``duration``, a signal's name, ``cancelled`` or
    ``error: ...``).  ``tls`` is run.json's TLS record (None on plain TCP), ``world`` the world
    server's report (empty without the world), ``video`` the MP4's path (or None).
    ``report_error`` says why the supervisor's report was missing (None: it was there) and
    ``recovered_recordings`` names the recordings of dead processes that could not simply be
    finished; the file holds either key only when it says something.
    """

    design: str
    substrate: str
    robots: int
    seed: int
    duration_s: float
    counts: RunCounts
    messages_sent: int
    messages_rejected: int
    robot_stats: Sequence[Mapping[str, Any]]
    run_dir: str
    report: str
    recordings: Sequence[str]
    stopped_by: Mapping[str, str]
    exits: Sequence[Mapping[str, Any]]
    process_faults: Sequence[Mapping[str, Any]]
    interrupted: bool
    ended_by: str
    tls: Mapping[str, Any] | None
    world: Mapping[str, Any]
    video: str | None
    report_error: str | None = None
    recovered_recordings: Sequence[str] = ()

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any], where: str = "summary") -> RunSummary:
        """The summary that ``obj`` (a parsed ``summary.json``) holds; ``where`` names it in errors.

        Every key of the layout must be there with a value of its type, and no other key; the
        first that is not is one line: ``where: key.path: expected ..., found ...``.
        """
        no_other_keys(obj, [*_SUMMARY_SHAPES, *_SUMMARY_OPTIONAL], where, "a run's summary")
        values = take(obj, _SUMMARY_SHAPES, where)
        for key, shape in _SUMMARY_OPTIONAL.items():
            if key in obj:
                check(obj[key], shape, key, where)
                values[key] = obj[key]
        counts = RunCounts(**{k: values.pop(k) for k in _COUNT_SHAPES})
        return cls(counts=counts, **values)

    @classmethod
    def from_json(cls, path: str | Path) -> RunSummary:
        """Read ``summary.json`` at ``path``; a malformed file is one line naming it and the key path."""
        return cls.from_dict(load_object(path), str(path))

    def to_dict(self) -> dict[str, Any]:
        """The summary in ``summary.json``'s layout, keys in the file's order (fresh lists and dicts)."""
        c = self.counts
        out: dict[str, Any] = {
            "design": self.design,
            "substrate": self.substrate,
            "robots": self.robots,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "rounds_completed": c.rounds_completed,
            "illegal_meta_states": c.illegal_meta_states,
            "consensus_disagreements": c.consensus_disagreements,
            "stalls": c.stalls,
            "crashes": c.crashes,
            "rejoins": c.rejoins,
            "resyncs": c.resyncs,
            "messages_sent": self.messages_sent,
            "messages_rejected": self.messages_rejected,
            "illegal_intervals": [dict(iv) for iv in c.illegal_intervals],
            "verdict_delay_ms": dict(c.verdict_delay_ms),
            "timing": dict(c.timing),
            "robot_stats": [dict(s) for s in self.robot_stats],
            "run_dir": self.run_dir,
            "report": self.report,
            "recordings": list(self.recordings),
            "stopped_by": dict(self.stopped_by),
            "exits": [dict(e) for e in self.exits],
            "process_faults": [dict(f) for f in self.process_faults],
            "interrupted": self.interrupted,
            "ended_by": self.ended_by,
            "tls": dict(self.tls) if self.tls is not None else None,
            "world": dict(self.world),
            "video": self.video,
        }
        if self.report_error is not None:
            out["report_error"] = self.report_error
        if self.recovered_recordings:
            out["recovered_recordings"] = list(self.recovered_recordings)
        return out

    def to_json(self, path: str | Path) -> None:
        """Write the summary to ``path`` (indented JSON, through ``<stem>.tmp`` so no reader sees half of it)."""
        p = Path(path)
        write_atomically(p, p.with_suffix(".tmp"), self.to_dict())


@dataclass(frozen=True)
class RunFiles:
    """What a run's processes wrote into its directory, gathered for its summary (:func:`read_run_files`).

    ``report`` is the supervisor's ``report.json`` path and ``counts`` what it counted;
    ``messages_sent`` and ``messages_rejected`` add up the robots' counters (and the
    supervisor's rejections); ``robot_stats`` are the robots' reports; ``recordings`` the MCAP
    files; ``world`` the world server's report with each episode's duration (empty without the
    world, an ``error`` when it wrote none).
    """

    report: str
    counts: RunCounts
    messages_sent: int
    messages_rejected: int
    robot_stats: Sequence[Mapping[str, Any]]
    recordings: Sequence[str]
    world: Mapping[str, Any]


def read_run_files(
    run_dir: Path,
    *,
    world: bool,
    start_at_ns: int,
    log_tail: Callable[[str], str],
    require_report: bool = True,
) -> RunFiles:
    """Gather the reports in ``run_dir`` (the supervisor's, the robots', the world's with ``world``).

    Without the supervisor's report, raise :class:`UsageError` (naming the file and the tail of
    its log, ``log_tail("supervisor")``) if ``require_report``, else count from zeros.  The
    world's episodes are timed from ``start_at_ns``, the swarm's start.
    """
    report_path = run_dir / "report.json"
    try:
        report: dict[str, Any] = json.loads(report_path.read_text())
    except (OSError, ValueError):
        if require_report:
            raise UsageError(
                f"{report_path}: the supervisor wrote no report; its log says: {log_tail('supervisor')}"
            ) from None
        report = {}
    sent = rejected = 0
    robot_stats = []
    for path in sorted(run_dir.glob("robot-*.json")):
        try:
            s = json.loads(path.read_text())
        except ValueError:
            continue
        robot_stats.append(s)
        sent += int(s.get("stats", {}).get("sent", 0))
        rejected += sum(int(v) for v in s.get("rejected", {}).values())
    rejected += sum(int(v) for v in report.get("rejected", {}).values())
    recordings = sorted(str(p) for p in run_dir.glob("*.mcap"))
    world_report: dict[str, Any] = {}
    if world:
        try:
            world_report = json.loads((run_dir / "world.json").read_text())
        except (OSError, ValueError):
            world_report = {"error": f"no world report; its log says: {log_tail('world')}"}
        else:  # each episode's duration, the first counted from the swarm's start
            offset = (int(world_report.get("started_wall_ns", 0)) - start_at_ns) / 1e9
            ends = [offset + float(t) for t in world_report.get("episode_end_wall_s", [])]
            world_report["episode_s"] = [round(b - a, 3) for a, b in zip([0.0, *ends], ends, strict=False)]
    return RunFiles(
        report=str(report_path),
        counts=RunCounts.from_report(report),
        messages_sent=sent,
        messages_rejected=rejected,
        robot_stats=robot_stats,
        recordings=recordings,
        world=world_report,
    )
