"""Checks that several test modules make: on counterexamples, and on the runs end-to-end tests leave."""

from __future__ import annotations

from pathlib import Path

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Spec
from swarmrt.runtime.conform import check, load_run
from swarmrt.verify.checker import Counterexample
from swarmrt.verify.semantics import ConcreteSystem


def assert_valid_run(spec: Spec, k: int, cx: Counterexample) -> None:
    """Every step of the counterexample is a step of the unreduced k-robot system."""
    system = ConcreteSystem(spec, k)
    meta = system.initial_state()
    assert cx.initial == meta
    for step, reached in cx.steps + cx.loop:
        options = {(s, n) for s, n in system.successors(meta)}
        assert (step, reached) in options, f"{step} from {meta} is not a step of the concrete system"
        meta = reached


def assert_runs_conform(root: Path, limit: int = 64) -> int:
    """Every run directory under ``root`` (one with a ``run.json`` and robot recordings) conforms to the model.

    That is ``swarmrt conform`` on each (:mod:`swarmrt.runtime.conform`), in process; a failure or a
    recording that cannot be checked fails the caller with the first unexplained event.  At most
    ``limit`` runs are checked; returns how many were.
    """
    checked = 0
    for info in sorted(root.rglob("run.json"))[:limit]:
        run_dir = info.parent
        if not any(run_dir.glob("robot-*.mcap")):
            continue
        try:
            run = load_run(run_dir)
        except UsageError as e:
            raise AssertionError(f"swarmrt conform {run_dir}: {e}") from None
        result = check(run.spec, run.k, run.variant, run.robots)
        assert result.failure is None, f"swarmrt conform {run_dir}: {result.failure.text(run.t0_ns)}"
        checked += 1
    return checked
