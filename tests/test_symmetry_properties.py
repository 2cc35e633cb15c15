"""Property tests over random valid specs: the counter abstraction changes state counts, never verdicts."""

from __future__ import annotations

from harness.runs import assert_valid_run
from harness.strategies import specs
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmrt.core.spec import Spec
from swarmrt.verify.checker import check

SETTINGS = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@SETTINGS
@given(specs(), st.integers(1, 4))
def test_symmetry_on_and_off_agree(spec: Spec, k: int) -> None:
    full = check(spec, robots=k, symmetry=False)
    red = check(spec, robots=k, symmetry=True)
    assert full.verdicts() == red.verdicts()
    assert red.states <= full.states
    # orbits of the symmetric group: never fewer than full / k!
    fact = 1
    for i in range(2, k + 1):
        fact *= i
    assert red.states * fact >= full.states


@SETTINGS
@given(specs(), st.integers(1, 4))
def test_counterexamples_are_shortest_and_concrete_in_both(spec: Spec, k: int) -> None:
    full = check(spec, robots=k, symmetry=False)
    red = check(spec, robots=k, symmetry=True)
    pairs = [(full.deadlock, red.deadlock), (full.livelock, red.livelock)]
    pairs += [(full.violations[n], red.violations[n]) for n in full.violations]
    for a, b in pairs:
        assert (a is None) == (b is None)
        if a is None or b is None:
            continue
        assert_valid_run(spec, k, a)
        assert_valid_run(spec, k, b)
        # breadth-first in both: the quotient preserves distances from the (symmetric) initial state
        assert len(a.steps) == len(b.steps)
