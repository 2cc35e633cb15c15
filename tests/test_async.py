"""The async checker runs the real consensus core under lossy networks, crashes and partitions."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.consensus import Msg, Variant
from swarmrt.core.executor import Robot
from swarmrt.core.spec import Spec, load_spec
from swarmrt.verify.asynccheck import AsyncCounterexample, check_async
from swarmrt.verify.asyncsem import FOLLOWS_MASTER, ONE_MASTER, AsyncOptions, AsyncSystem, Down, GState
from swarmrt.verify.timeline import render_result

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
        # with three, the pooled search finds the two masters (its first at the 7,857th state stored),
        # with the perfect failure detector: every robot sees the crash and the restart at once
        (Variant.AMNESIA, 3, AsyncOptions(rounds=1, pool=True, crash=1, max_states=9000), ONE_MASTER),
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
        assert verdict in cx.final().bad
    else:
        assert "FAIL  livelock" in text
    if variant is Variant.AMNESIA and verdict != "livelock":
        assert {"crash", "restart"} <= {step.kind for step, _ in cx.steps}  # it forgot across the restart
        assert "go down" in text
        assert "come back" in text  # each peer's view of it, in the same rows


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


def _covers(explicit: GState, pooled: GState, k: int) -> bool:
    """The same robots, and every message on its way in ``explicit`` is in ``pooled``'s pool."""
    return explicit.robots == pooled.robots and all(
        set(explicit.links[x]) <= set(pooled.links[x]) for x in range(k * k)
    )


def _pooled_step(
    system: AsyncSystem, g: GState, robot: int, kind: str, other: int = -1, detail: object = None
) -> GState:
    for step, nxt in system._robot_steps(g, robot):
        if nxt is not None and step.kind == kind and step.other == other and (detail is None or step.detail == detail):
            return nxt
    raise AssertionError(f"robot {robot} has no pooled step {kind} {other} {detail} in {g}")


def _simulate(explicit: AsyncSystem, pooled: AsyncSystem, victim: int, pairs: int = 400_000) -> tuple[int, int, int]:
    """Walk every run of ``explicit`` (raw states, no normal form) beside a run of ``pooled`` that covers it.

    The pooled run starts with ``victim`` the robot that may crash; the explicit runs where
    another crashes are left out.  Each explicit step is matched by the pooled steps that do
    the same: a delivery by a delivery from the pool, a loss by nothing, a crash or a restart
    by the same (with the late detector: by the victim's crash and each robot that was told
    suspecting it, by the victim's restart and the trust restored), a partition or a heal by
    the same.  Returns the number
    of state pairs walked (breadth first; with ``pairs`` the walk stops there, else it must
    end before), how many of them are across a partition, and how many of those with a robot down.
    """
    k = explicit.k
    e0, p0 = explicit.initial_state(), pooled.initial_state()
    if not p0.local:
        p0 = p0._replace(local=pooled._budgets([explicit.options.crash * (i == victim) for i in range(k)]))
    seen = {(e0, p0)}
    todo = deque(seen)
    while todo:
        e, p = todo.popleft()
        if len(seen) >= pairs:
            assert pairs < 400_000, "the walk did not end"
            break
        for step, e2 in explicit._raw_successors(e):
            if e2 is None or (step.kind == "crash" and step.robot != victim):
                continue
            q = p
            told = [j for j in range(k) if j != step.robot and isinstance(e2.robots[j], Robot)]
            if step.kind in ("crash", "restart") and pooled.options.detector == "perfect":
                same = [nxt for s2, nxt in pooled._seen_faults(q) if (s2.kind, s2.robot) == (step.kind, step.robot)]
                assert len(same) == 1, (step, q)
                assert same[0] is not None, (step, q)
                q = same[0]
            elif step.kind == "crash":
                q = _pooled_step(pooled, q, step.robot, "crash")
                for j in told:
                    if step.robot not in q.robots[j].core.down:  # type: ignore[union-attr]
                        q = _pooled_step(pooled, q, j, "suspect", step.robot)
            elif step.kind == "restart":
                q = _pooled_step(pooled, q, step.robot, "restart")
                for j in told:
                    if step.robot in q.robots[j].core.down and step.robot not in e2.robots[j].core.down:  # type: ignore[union-attr]
                        q = _pooled_step(pooled, q, j, "trust", step.robot)
            elif step.kind in ("partition", "heal"):
                same = [nxt for s2, nxt in pooled._network_steps(q) if (s2.kind, s2.detail) == (step.kind, step.detail)]
                assert len(same) == 1, (step, q)
                assert same[0] is not None, (step, q)
                q = same[0]
            elif step.kind == "lose" or _covers(e2, p, k):
                pass  # nothing to do: the pools already hold what this step sent
            elif step.kind in ("deliver", "dup"):
                q = _pooled_step(pooled, p, step.robot, "dup", step.other, step.detail)
            else:
                q = _pooled_step(pooled, p, step.robot, step.kind, step.other, step.detail)
            assert _covers(e2, q, k), (step, e, p)
            if (e2, q) not in seen:
                seen.add((e2, q))
                todo.append((e2, q))
    return len(seen), sum(1 for e, _ in seen if e.cut), sum(1 for e, _ in seen if e.cut and Down in map(type, e.robots))


@pytest.mark.parametrize(
    ("links", "faults"),
    [
        ({"loss": True, "dup": True, "reorder": True}, {}),
        ({"loss": True}, {"partition": 1}),
        ({}, {"crash": 1}),
        ({}, {"crash": 1, "detector": "late"}),
    ],
    ids=["lossy-links", "partition", "crash", "crash-late-detector"],
)
def test_every_run_of_the_explicit_links_crashes_and_partitions_is_a_run_with_pools(
    links: dict[str, bool], faults: dict[str, Any]
) -> None:
    explicit = AsyncSystem(
        CORRECTED,
        2,
        AsyncOptions(rounds=1, **links, crash=faults.get("crash", 0), partition=faults.get("partition", 0)),
    )
    pooled = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, fold=False, **faults))
    for victim in range(2) if faults.get("crash") else [0]:
        walked, across, _ = _simulate(explicit, pooled, victim)
        assert walked > 1000
        assert across > 100 or not faults.get("partition")


def test_every_run_with_a_crash_and_a_partition_is_a_run_with_pools() -> None:
    """A robot crashes or restarts behind a partition: the other side sees it at the heal (the first 60,000 pairs)."""
    explicit = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, crash=1, partition=1))
    pooled = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, fold=False, crash=1, partition=1))
    for victim in range(2):
        walked, across, down = _simulate(explicit, pooled, victim, pairs=25_000)
        assert walked >= 25_000, (across, down)
        assert across > 3000, (across, down)
        assert down > 300, (across, down)


def test_every_run_of_three_robots_with_a_partition_is_a_run_with_pools() -> None:
    """At k=3 a partition has three cuts: the pooled run takes the explicit run's."""
    explicit = AsyncSystem(CORRECTED, 3, AsyncOptions(rounds=1, loss=True, partition=1))
    pooled = AsyncSystem(CORRECTED, 3, AsyncOptions(rounds=1, pool=True, partition=1, fold=False))
    walked, across, _ = _simulate(explicit, pooled, 0, pairs=15_000)
    assert walked >= 15_000
    assert across > 2000


def _uncached_steps(system: AsyncSystem, g: GState, i: int) -> list[tuple[object, GState]]:
    """Robot i's pooled steps computed afresh, every changed link pruned whole by its receiver (no cache)."""
    k, out = system.k, []
    for step, raw in system._local_steps(g, i):
        assert raw is not None
        links = list(raw.links)
        for at in range(k * k):
            j, slot = at % k, raw.robots[at % k]
            core = slot.core if isinstance(slot, Robot) else None
            if j != i and links[at] is not g.links[at] and core is not None and not raw.local[j].crashes:
                links[at] = tuple(m for m in links[at] if not (isinstance(m, Msg) and core.ignores(m)))
        out.append((step, raw._replace(links=tuple(links))))
    return out


@pytest.mark.parametrize(
    ("spec", "k", "faults"),
    [
        (CORRECTED, 2, {"crash": 1, "partition": 1}),
        (CORRECTED, 3, {"partition": 1}),
        (FLAWED, 3, {"crash": 1, "detector": "late"}),
    ],
)
def test_cached_robot_moves_are_the_moves_computed_afresh(
    spec: Spec, k: int, faults: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The cache of each robot's moves by context is a pure cache, and pruning only what a send added is enough."""
    from swarmrt.verify import _async_pools
    from swarmrt.verify.covering import explore_covering

    monkeypatch.setattr(_async_pools, "MOVES_CACHED", 500)  # the cache fills and starts again many times
    system = AsyncSystem(spec, k, AsyncOptions(rounds=1, pool=True, **faults))  # type: ignore[arg-type]
    graph, _ = explore_covering(system, max_states=3000)
    checked = 0
    for g in graph.order:
        if not g.local:
            continue
        for i in range(k):
            cached = list(system._robot_steps(g, i))
            assert cached == _uncached_steps(system, g, i), (g, i)
            checked += len(cached)
    assert checked > 1500
    assert len(graph.order) == 3000 or graph.frontier < 0


def test_a_partition_cuts_the_pools_until_the_heal_and_every_robot_sees_it_at_once() -> None:
    """A partition is a step of the network, as on the explicit links.

    With the late detector a crash notice is each robot's own step.
    """
    system = AsyncSystem(
        CORRECTED, 3, AsyncOptions(rounds=1, pool=True, partition=1, crash=1, fold=False, detector="late")
    )
    g = next(nxt for step, nxt in system.successors(system.initial_state()) if step.detail == (1, 0, 0))  # 0 may crash
    for _ in range(5):  # robot 0 detects the object and stands: a SYNC to robots 1 and 2
        g = _pooled_step(system, g, 0, "event")
        if g.links[1]:
            break
    assert any(isinstance(m, Msg) and m.kind.name == "SYNC" for m in g.links[1] + g.links[2])

    def hears(state: GState, robot: int, src: int) -> bool:
        return any(
            s.kind == "dup" and s.other == src for s, nxt in system._robot_steps(state, robot) if nxt is not None
        )

    def steps(state: GState, robot: int, kind: str) -> set[int]:
        return {s.other for s, nxt in system._robot_steps(state, robot) if s.kind == kind and nxt is not None}

    cuts = {s.detail: nxt for s, nxt in system._network_steps(g)}
    assert set(cuts) == {0b001, 0b011, 0b101}  # every cut; robot 0's side is the mask
    cut = cuts[0b011]  # {0, 1} | {2}
    assert cut is not None
    assert cut.links == g.links  # the pools keep what crosses: it may arrive after the heal
    assert [set(r.core.down) for r in cut.robots] == [{2}, {2}, {0, 1}]  # type: ignore[union-attr]
    assert hears(cut, 1, 0)
    assert not hears(cut, 2, 0)
    assert steps(cut, 2, "trust") == set()  # the heal tells it, not its own pace
    assert [s.kind for s, _ in system._network_steps(cut)] == ["heal"]
    healed = next(nxt for _, nxt in system._network_steps(cut))
    assert healed is not None
    assert healed.cut == 0
    assert all(not r.core.down for r in healed.robots)  # type: ignore[union-attr]
    assert hears(healed, 2, 0)
    assert list(system._network_steps(healed)) == []  # one partition only
    crashed = _pooled_step(system, g, 0, "crash")
    assert steps(crashed, 1, "suspect") == {0} == steps(crashed, 2, "suspect")  # each notices when it likes
    noticed = _pooled_step(system, crashed, 1, "suspect", 0, "crashed")
    assert hears(noticed, 1, 0)
    assert steps(noticed, 1, "trust") == {0}  # a crashed peer's late messages may arrive


def test_with_the_perfect_detector_every_robot_that_can_see_a_crash_or_restart_sees_it_at_once() -> None:
    system = AsyncSystem(CORRECTED, 3, AsyncOptions(rounds=1, pool=True, partition=1, crash=1, fold=False))
    assert system.options.detector == "perfect"
    g = next(nxt for step, nxt in system.successors(system.initial_state()) if step.detail == (0, 0, 1))  # 2 may crash
    for _ in range(5):  # robot 0 detects the object and stands: a SYNC to robots 1 and 2
        g = _pooled_step(system, g, 0, "event")
        if g.links[1]:
            break

    def kinds(state: GState) -> set[tuple[str, int]]:
        return {(s.kind, s.robot) for s, nxt in system.successors(state)}

    def downs(state: GState) -> list[set[int] | None]:
        return [set(r.core.down) if isinstance(r, Robot) and r.core else None for r in state.robots]

    assert ("crash", 2) in kinds(g)
    assert ("crash", 0) not in kinds(g)  # robot 2's budget
    assert not any(kind in ("suspect", "trust") for kind, _ in kinds(g))
    crash = [nxt for s, nxt in system._seen_faults(g) if s.kind == "crash"]
    assert len(crash) == 1
    assert crash[0] is not None
    crashed = crash[0]
    assert downs(crashed) == [{2}, {2}, None]  # seen by both at once
    assert crashed.links[2] == g.links[2]  # the pool keeps what was on its way to robot 2
    assert ("crash", 2) not in kinds(crashed)
    assert ("restart", 2) in kinds(crashed)
    restarted = next(nxt for s, nxt in system._seen_faults(crashed) if s.kind == "restart")
    assert restarted is not None
    assert downs(restarted) == [set(), set(), set()]
    # behind a partition: robot 0 is cut off from robot 2, sees its crash at the cut and, after the heal, its restart
    cut = next(nxt for s, nxt in system._network_steps(g) if s.detail == 0b011)  # {0, 1} | {2}
    assert cut is not None
    assert downs(cut) == [{2}, {2}, {0, 1}]
    down = next(nxt for s, nxt in system._seen_faults(cut) if s.kind == "crash")
    healed = next(nxt for s, nxt in system._network_steps(down) if s.kind == "heal")  # type: ignore[arg-type]
    assert healed is not None
    assert downs(healed) == [{2}, {2}, None]  # the heal brings no crashed robot back
    back = next(nxt for s, nxt in system._seen_faults(healed) if s.kind == "restart")
    assert back is not None
    assert downs(back) == [set(), set(), set()]


def test_a_late_failure_detector_needs_pools() -> None:
    with pytest.raises(ValueError, match="late failure detector needs pools"):
        AsyncOptions(crash=1, detector="late")
    with pytest.raises(ValueError, match="detector 'eventual'"):
        AsyncOptions(pool=True, detector="eventual")


def _views(order: list[GState]) -> set[object]:
    """What any safety verdict can read: every robot's FSM state (or down), and the violations seen."""
    return {(tuple(r.state if isinstance(r, Robot) else -1 for r in g.robots), g.bad) for g in order}


@pytest.mark.parametrize(
    ("spec", "k", "faults"),
    [(CORRECTED, 2, {}), (CORRECTED, 2, {"partition": 1}), (FLAWED, 3, {}), (FLAWED, 2, {"crash": 1})],
)
def test_the_covering_search_reaches_every_meta_state_of_the_full_graph_in_fewer_states(
    spec: Spec, k: int, faults: dict[str, int]
) -> None:
    from swarmrt.verify.checker import explore
    from swarmrt.verify.covering import explore_covering

    covering = AsyncSystem(spec, k, AsyncOptions(rounds=1, pool=True, **faults))  # type: ignore[arg-type]
    full = AsyncSystem(spec, k, AsyncOptions(rounds=1, pool=True, reduce=False, **faults))  # type: ignore[arg-type]
    c, stats = explore_covering(covering)
    f = explore(full)
    assert c.frontier < 0
    assert f.frontier < 0
    assert _views(c.order) == _views(f.order)
    assert len(c.order) < len(f.order)
    assert stats.covered > 0
    assert stats.closure_steps > 0 or not spec.consensus  # the flawed design has no timers to retransmit


def test_every_state_the_covering_search_stores_is_reached_by_its_run() -> None:
    """A stored state is a closure: its step and closure steps, replayed, reach it (so counterexamples are real)."""
    from swarmrt.verify.covering import explore_covering, run_to

    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, crash=1))
    graph, _ = explore_covering(system, max_states=400)
    for i in range(0, len(graph.order), 7):
        run = system.replay(*run_to(graph, i))
        last = run[-1][1] if run else system.initial_state()
        assert system.canonical(system.folded(last))[0] == graph.order[i]


def _fewer(big: GState, messages: bool) -> Iterator[GState]:
    """``big`` with one message fewer in a pool (if ``messages``), or one crash fewer left to a robot."""
    for at, link in enumerate(big.links if messages else ()):
        for m in link[:2]:
            fewer = list(big.links)
            fewer[at] = tuple(x for x in link if x != m)
            yield big._replace(links=tuple(fewer))
    for i, budget in enumerate(big.local):
        if budget.crashes:
            yield big._replace(local=(*big.local[:i], budget._replace(crashes=budget.crashes - 1), *big.local[i + 1 :]))


def test_more_messages_in_the_pools_and_more_crashes_left_allow_every_step_of_fewer() -> None:
    """M1 of swarmrt.verify.covering on the real semantics: take a message or a crash away, and each step is matched or
    covered."""
    from swarmrt.verify.covering import covers, explore_covering

    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, crash=1, partition=1))
    graph, _ = explore_covering(system, max_states=600)
    # and the states of a search without crashes, each robot in turn given one to spare
    spared = explore_covering(AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, partition=1)))[0]
    more = [g._replace(local=system._budgets(share)) for g in spared.order[::3] for share in ((1, 0), (0, 1))]
    checked, budgets = 0, 0
    for n, big in enumerate(graph.order[1::5] + more):
        bigger = [system.split(h) for _, h in system.successors(big)] + [system.split(big)]
        for small in _fewer(big, messages=n % 2 == 0):
            key, pools = system.split(small)
            assert any(k2 == key and covers(p2, pools) for k2, p2 in bigger[-1:]), "big covers small"
            budgets += small.links == big.links
            for _, h in system.successors(small):
                key, pools = system.split(h)
                assert any(k2 == key and covers(p2, pools) for k2, p2 in bigger), (small, h)
                checked += 1
    assert checked > 1000
    assert budgets > 500


def test_the_covering_search_keeps_the_safety_verdicts() -> None:
    for variant in (Variant.CORRECT, Variant.ACK_TWICE, Variant.IGNORE_ACCEPTED):
        on = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant))
        off = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant, reduce=False))
        assert on.verdicts() == off.verdicts(), variant
        assert on.states < off.states
        assert on.extra["covering"]["covered_states"] > 0
        assert "covering" not in off.extra
    text = render_result(on)
    assert "covering search:" in text
    assert "counterexample: invariant one-master-per-round" in text
    assert "shortest counterexample" not in text  # the covering search is depth first


def test_message_pools_judge_safety_only_and_still_catch_two_masters() -> None:
    ok = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True))
    assert ok.extra["complete"]
    assert ok.extra["liveness_judged"] is False
    assert ok.deadlock is None
    assert ok.livelock is None
    assert not any(ok.violations.values())
    text = render_result(ok)
    assert "skip  deadlock: not judged with message pools" in text
    assert "skip  livelock" in text
    assert "message pools (unbounded links; safety only)" in text
    for variant in (Variant.ACK_TWICE, Variant.IGNORE_ACCEPTED):
        bad = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant))
        cx = bad.violations[ONE_MASTER]
        assert isinstance(cx, AsyncCounterexample), variant
        assert "FAIL  invariant one-master-per-round (built in): violated" in render_result(bad)
