"""Checks on counterexamples that several test modules make."""

from __future__ import annotations

from swarmrt.core.spec import Spec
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
