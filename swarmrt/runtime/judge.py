"""The rules that judge a run: what counts as a safety violation, what as a liveness failure, what exit code.

Every tool that runs a swarm judges it by these rules, on the typed summaries of
:mod:`swarmrt.runtime.summary` or on the supervisor's verdict lines:

* ``swarmrt up`` -- :func:`safety_violated` (exit 1);
* ``swarmrt scenario`` -- :func:`safety_violated`, then the scenario's checks
  (:func:`scenario_failures`), then :func:`scenario_exit_code` and :func:`scenario_verdict`;
* ``swarmrt fuzz`` -- :func:`judge_sim_run`: the first safety verdict, else liveness once fair;
* ``swarmrt campaign`` -- a trial's counts are :class:`~swarmrt.runtime.summary.RunCounts`.

**Safety** is broken by the verdicts in :data:`SAFETY_VERDICTS`: an illegal meta-state or a
consensus disagreement (two masters, a foreign path, a queue regression, a round without a
master).  In a summary that is a non-zero ``illegal_meta_states`` or ``consensus_disagreements``.
Stalls, crashes, rejoins and the like are reported, never a violation: breaking robots is allowed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from swarmrt.runtime.monitor import DISAGREEMENTS
from swarmrt.runtime.summary import RunCounts, RunSummary

__all__ = [
    "EXIT_CHECKS_FAILED",
    "EXIT_SAFE",
    "EXIT_UNSAFE",
    "SAFETY_VERDICTS",
    "Judgement",
    "first_safety_violation",
    "is_safety_verdict",
    "judge_sim_run",
    "safety_violated",
    "scenario_exit_code",
    "scenario_failures",
    "scenario_verdict",
]

SAFETY_VERDICTS = frozenset({"illegal-meta-state", *DISAGREEMENTS})
"""The verdict kinds that are safety violations."""

EXIT_SAFE = 0
"""The exit code of a run that was safe and passed every check."""
EXIT_UNSAFE = 1
"""The exit code of a run that broke safety (whatever else it did)."""
EXIT_CHECKS_FAILED = 3
"""The exit code of a scenario run that was safe but failed one of its checks."""


def is_safety_verdict(kind: str) -> bool:
    """Whether a verdict of kind ``kind`` (``two-masters``, ``stall``, ...) is a safety violation."""
    return kind in SAFETY_VERDICTS


def safety_violated(run: RunSummary | RunCounts) -> bool:
    """Did the run reach an illegal meta-state or a consensus disagreement?"""
    counts = run.counts if isinstance(run, RunSummary) else run
    return bool(counts.illegal_meta_states or counts.consensus_disagreements)


def first_safety_violation(verdicts: Iterable[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The first of ``verdicts`` (verdict lines with ``verdict`` and ``text``) that breaks safety, or None."""
    return next((v for v in verdicts if is_safety_verdict(v["verdict"])), None)


@dataclass(frozen=True)
class Judgement:
    """A run's judgement: ``ok``, else ``why`` (the first safety verdict's kind, or ``liveness``) and ``detail``.

    ``detail`` is a sentence on what failed (``""`` when ``ok``).
    """

    ok: bool
    why: str = ""
    detail: str = ""


def judge_sim_run(
    verdicts: Iterable[Mapping[str, Any]],
    *,
    consensus: bool,
    fair: float,
    live_s: float,
    late_rounds: Callable[[], Sequence[str]],
    progressed: Callable[[], bool],
) -> Judgement:
    """Safe at every step and live once fair: the judgement of a simulated run under a fault schedule.

    Safety first: the first of ``verdicts`` that breaks it fails the run.  Then liveness from
    ``fair`` (the time the last fault ended): a design with ``consensus`` must complete every
    round within ``live_s`` (``late_rounds()`` lists those that did not), one without must show
    some progress within ``live_s`` (``progressed()``).  The two are asked only when needed.
    """
    bad = first_safety_violation(verdicts)
    if bad is not None:
        return Judgement(False, str(bad["verdict"]), str(bad["text"]))
    if consensus:
        late = late_rounds()
        if late:
            return Judgement(False, "liveness", f"a round did not complete within {live_s:g} s once fair: {late[0]}")
    elif not progressed():
        why = f"no progress within {live_s:g} s after the last fault ended at {fair:.2f} s"
        return Judgement(False, "liveness", why)
    return Judgement(True)


def scenario_failures(
    *,
    unfired: Iterable[str],
    last_fault_end: float,
    progress_t: Sequence[float],
    live_within_s: float | None,
    rounds: int,
    min_rounds: int,
    duration: float,
) -> tuple[list[str], dict[str, Any]]:
    """The checks of a scenario run that failed, one sentence each, and what was seen of its liveness.

    ``unfired`` describes each step whose trigger never came (``"f1 (kill robot 0 ...)"``); with
    ``live_within_s``, the first progress (of ``progress_t``, seconds into the run) must come
    within it of ``last_fault_end``; at least ``min_rounds`` of the run's ``rounds`` must have
    completed.  ``duration`` is the run's, for the sentence.
    """
    failures = [f"step {s} never fired" for s in unfired]
    heal = last_fault_end
    live: dict[str, Any] = {"last_fault_end_s": round(heal, 3)}
    if live_within_s is not None:
        after = [p for p in progress_t if p >= heal]
        first = min(after) if after else None
        live.update({"within_s": live_within_s, "first_progress_after_s": first})
        if first is None:
            failures.append(f"no progress after the last fault ended at {heal:.1f} s (run of {duration:g} s)")
        elif first - heal > live_within_s:
            failures.append(f"progress came {first - heal:.1f} s after the last fault, more than {live_within_s:g} s")
    if rounds < min_rounds:
        failures.append(f"{rounds} rounds completed, fewer than {min_rounds}")
    return failures, live


def scenario_exit_code(unsafe: bool, failures: Sequence[str]) -> int:
    """A scenario run's exit code: 1 unsafe, else 3 when a check failed, else 0."""
    return EXIT_UNSAFE if unsafe else (EXIT_CHECKS_FAILED if failures else EXIT_SAFE)


def scenario_verdict(unsafe: bool, failures: Sequence[str]) -> str:
    """A scenario run's judgement in words, as its last line says it."""
    return "SAFETY VIOLATED" if unsafe else ("checks failed" if failures else "safe, live, every check passed")
