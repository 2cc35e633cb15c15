"""The async checker runs the real consensus core under lossy networks, crashes and partitions."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmrt.asynccheck import AsyncCounterexample, check_async
from swarmrt.asyncsem import FOLLOWS_MASTER, ONE_MASTER, AsyncOptions, AsyncSystem
from swarmrt.consensus import Variant
from swarmrt.executor import Robot
from swarmrt.spec import load_spec
from swarmrt.timeline import render_result

ROOT = Path(__file__).resolve().parent.parent
FLAWED = load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml")
CORRECTED = load_spec(ROOT / "robots" / "specs" / "paper_corrected.yaml")


def test_flawed_design_races_under_async_semantics_too() -> None:
    r = check_async(FLAWED, robots=2)
    viol = r.violations["one-path-finder"]
    assert isinstance(viol, AsyncCounterexample)
    assert viol.final().robots[0].state == viol.final().robots[1].state == FLAWED.states.index("path_finding")
    assert "one-master-per-round" not in r.violations  # no consensus block, no built-in consensus verdicts


@pytest.mark.parametrize(
    "options",
    [
        AsyncOptions(rounds=2),
        AsyncOptions(rounds=1, loss=True, dup=True, reorder=True),
        AsyncOptions(rounds=1, crash=1),
        AsyncOptions(rounds=1, partition=1),
    ],
    ids=["reliable", "loss-dup-reorder", "crash", "partition"],
)
def test_corrected_design_is_clean_at_k2(options: AsyncOptions) -> None:
    r = check_async(CORRECTED, robots=2, options=options)
    assert r.clean, render_result(r)
    assert r.extra["complete"]
    assert set(r.violations) == {"one-path-finder", ONE_MASTER, FOLLOWS_MASTER}
    print(f"k=2 {options.describe()}: {r.states} states, {r.transitions} transitions, {r.seconds:.1f} s")


def test_corrected_design_k3_reliable_and_lossy_bounded() -> None:
    opts = AsyncOptions(rounds=1, loss=True, dup=True, reorder=True, crash=1, partition=1, max_states=30000)
    r = check_async(CORRECTED, robots=3, options=opts)
    assert r.clean, render_result(r)
    print(f"k=3 {opts.describe()}: {r.states} states (bounded search), {r.seconds:.1f} s")


def test_symmetry_on_and_off_agree_and_rotation_merges_rounds() -> None:
    # with unbounded rounds (only the lag bounds them) round r+1 is round r with the ring turned
    on = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=0))
    off = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=0, symmetry=False))
    assert on.verdicts() == off.verdicts()
    assert on.states < off.states


@pytest.mark.parametrize(
    ("variant", "robots", "options", "verdict"),
    [
        (Variant.ACK_TWICE, 2, AsyncOptions(rounds=1, reorder=True), ONE_MASTER),
        (Variant.IGNORE_ACCEPTED, 2, AsyncOptions(rounds=1, reorder=True), ONE_MASTER),
        (Variant.MINORITY, 3, AsyncOptions(rounds=1, max_states=20000), ONE_MASTER),
        # forgetting its promises on restart breaks safety only with three robots and more
        # (the stateful tests show that); with two, the amnesic robot stalls the round
        (Variant.AMNESIA, 2, AsyncOptions(rounds=1, crash=1), "livelock"),
    ],
)
def test_broken_protocols_are_caught_with_a_timeline(
    variant: Variant, robots: int, options: AsyncOptions, verdict: str
) -> None:
    import dataclasses

    r = check_async(CORRECTED, robots=robots, options=dataclasses.replace(options, variant=variant))
    good = check_async(CORRECTED, robots=robots, options=options)
    assert good.clean, render_result(good)
    cx = r.livelock if verdict == "livelock" else r.violations[verdict]
    assert isinstance(cx, AsyncCounterexample), render_result(r)
    text = render_result(r)
    assert "in flight after the step" in text
    assert cx.steps
    if verdict != "livelock":
        assert f"FAIL  invariant {verdict}" in text
        assert cx.final().bad == verdict
    else:
        assert "FAIL  livelock" in text


def test_counterexample_replays_in_robot_ids() -> None:
    r = check_async(FLAWED, robots=3)
    cx = r.violations["one-path-finder"]
    assert isinstance(cx, AsyncCounterexample)
    system = AsyncSystem(FLAWED, 3)
    state = system.initial_state()
    for step, reached in cx.steps:
        assert (step, reached) in list(system.successors(state))
        state = reached
    assert sum(isinstance(s, Robot) and FLAWED.states[s.state] == "path_finding" for s in state.robots) == 2


# ---------------------------------------------------------------------- message pools (safety only)


def _robots_view(system: AsyncSystem, g: object) -> tuple[object, ...]:
    """A state without its links, in the normal form its robots alone give (links may hold older rounds)."""
    k = system.k
    bare, _ = system.canonical(g._replace(links=((),) * (k * k)))  # type: ignore[attr-defined]
    assert bare is not None
    return (bare.robots, bare.ghost, bare.bad, bare.cut, bare.crashes, bare.partitions, bare.limit)


@pytest.mark.parametrize("faults", [{}, {"partition": 1}], ids=["links", "partition"])
def test_message_pools_reach_every_state_the_lossy_duplicating_reordering_links_reach(faults: dict[str, int]) -> None:
    from swarmrt.checker import explore

    explicit = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, loss=True, dup=True, reorder=True, **faults))
    pooled = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, **faults))
    e, p = explore(explicit), explore(pooled)
    assert e.frontier < 0 and p.frontier < 0  # both complete
    seen_e = {_robots_view(explicit, g) for g in e.order}
    seen_p = {_robots_view(pooled, g) for g in p.order}
    assert seen_e <= seen_p  # every robot configuration of the bounded lossy links is reached with pools
    assert len(p.order) < len(e.order)  # in fewer states


def test_message_pools_judge_safety_only_and_still_catch_two_masters() -> None:
    ok = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True))
    assert ok.extra["complete"] and ok.extra["liveness_judged"] is False
    assert ok.deadlock is None and ok.livelock is None and not any(ok.violations.values())
    text = render_result(ok)
    assert "skip  deadlock: not judged with message pools" in text and "skip  livelock" in text
    assert "message pools (unbounded links; safety only)" in text
    for variant in (Variant.ACK_TWICE, Variant.IGNORE_ACCEPTED):
        bad = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant))
        cx = bad.violations[ONE_MASTER]
        assert isinstance(cx, AsyncCounterexample), variant
        assert "FAIL  invariant one-master-per-round (built in): violated" in render_result(bad)
