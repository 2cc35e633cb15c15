"""The async checker runs the real consensus core under lossy networks, crashes and partitions."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import pytest

from swarmrt.asynccheck import AsyncCounterexample, check_async
from swarmrt.asyncsem import FOLLOWS_MASTER, ONE_MASTER, AsyncOptions, AsyncSystem, GState
from swarmrt.consensus import Msg, Variant
from swarmrt.executor import Robot
from swarmrt.spec import Spec, load_spec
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
        assert verdict in cx.final().bad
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


def _simulate(explicit: AsyncSystem, pooled: AsyncSystem, victim: int) -> int:
    """Walk every run of ``explicit`` (raw states, no normal form) beside a run of ``pooled`` that covers it.

    Each explicit step is matched by the pooled steps that do the same: a delivery by a
    delivery from the pool, a loss by nothing, a crash by the victim's crash and each
    robot that was told suspecting it, a partition by the suspicions it causes, a heal
    or a restart by the trust restored.  Returns the number of state pairs walked.
    """
    k = explicit.k
    e0, p0 = explicit.initial_state(), pooled.initial_state()
    if not p0.local:
        p0 = p0._replace(local=pooled._budgets([explicit.options.crash * (i == victim) for i in range(k)]))
    seen = {(e0, p0)}
    todo = deque(seen)
    while todo:
        e, p = todo.popleft()
        assert len(seen) < 400_000
        for step, e2 in explicit._raw_successors(e):
            if e2 is None or (step.kind == "crash" and step.robot != victim):
                continue
            q = p
            told = [j for j in range(k) if j != step.robot and isinstance(e2.robots[j], Robot)]
            if step.kind == "crash":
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
                mask = step.detail
                assert isinstance(mask, int)
                for a in range(k):
                    for b in range(k):
                        if a == b or (mask >> a) & 1 == (mask >> b) & 1 or not isinstance(q.robots[a], Robot):
                            continue
                        down = b in q.robots[a].core.down  # type: ignore[union-attr]
                        if step.kind == "partition" and not down:
                            q = _pooled_step(pooled, q, a, "suspect", b)
                        elif step.kind == "heal" and down and b not in e2.robots[a].core.down:  # type: ignore[union-attr]
                            q = _pooled_step(pooled, q, a, "trust", b)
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
    return len(seen)


@pytest.mark.parametrize(
    ("links", "faults"),
    [
        ({"loss": True, "dup": True, "reorder": True}, {}),
        ({"loss": True}, {"partition": 1}),
        ({}, {"crash": 1}),
    ],
    ids=["lossy-links", "partition", "crash"],
)
def test_every_run_of_the_explicit_links_crashes_and_partitions_is_a_run_with_pools(
    links: dict[str, bool], faults: dict[str, int]
) -> None:
    explicit = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, **links, **faults))  # type: ignore[arg-type]
    pooled = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, **faults))
    for victim in range(2) if faults.get("crash") else [0]:
        assert _simulate(explicit, pooled, victim) > 1000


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
    [(CORRECTED, 2, {"crash": 1, "partition": 1}), (CORRECTED, 3, {"partition": 1}), (FLAWED, 3, {"crash": 1})],
)
def test_cached_robot_moves_are_the_moves_computed_afresh(
    spec: Spec, k: int, faults: dict[str, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The cache of each robot's moves by context is a pure cache, and pruning only what a send added is enough."""
    from swarmrt import asyncsem
    from swarmrt.covering import explore_covering

    monkeypatch.setattr(asyncsem, "MOVES_CACHED", 500)  # the cache fills and starts again many times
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
    assert checked > 4000 and (len(graph.order) == 3000 or graph.frontier < 0)


def test_a_partition_lets_each_robot_suspect_each_peer_once_without_cause() -> None:
    system = AsyncSystem(CORRECTED, 3, AsyncOptions(rounds=1, pool=True, partition=1))
    g = system.initial_state()

    def suspects(state: GState, robot: int) -> set[int]:
        return {s.other for s, nxt in system._robot_steps(state, robot) if s.kind == "suspect" and nxt is not None}

    assert suspects(g, 0) == {1, 2}
    g = _pooled_step(system, g, 0, "suspect", 1)
    g = _pooled_step(system, g, 0, "trust", 1)
    assert suspects(g, 0) == {2}  # a partition cuts robot 0 from robot 1 once: the heal ends it
    g = _pooled_step(system, g, 0, "suspect", 2)
    assert suspects(g, 0) == set() and suspects(g, 1) == {0, 2}


def test_a_robot_hears_nothing_from_a_peer_it_suspects_without_cause_until_it_trusts_it_again() -> None:
    """Across a partition nothing arrives; a crashed peer's late messages still may (so the pools stay finite)."""
    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, partition=1, crash=1))
    g = next(nxt for step, nxt in system.successors(system.initial_state()) if step.detail == (1, 0))  # 0 may crash
    for _ in range(5):  # robot 0 detects the object and stands: a SYNC to robot 1
        g = _pooled_step(system, g, 0, "event")
        if g.links[1]:
            break
    assert any(isinstance(m, Msg) and m.kind.name == "SYNC" for m in g.links[1])

    def hears(state: GState) -> bool:
        return any(s.kind == "dup" and s.other == 0 for s, nxt in system._robot_steps(state, 1) if nxt is not None)

    assert hears(g)
    cut = _pooled_step(system, g, 1, "suspect", 0)
    assert not hears(cut) and cut.local[1].deaf == (True, False)
    assert hears(_pooled_step(system, cut, 1, "trust", 0))
    crashed = _pooled_step(system, g, 0, "crash")
    noticed = _pooled_step(system, crashed, 1, "suspect", 0, "crashed")
    assert hears(noticed) and noticed.local[1].deaf == (False, False)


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
    from swarmrt.checker import explore
    from swarmrt.covering import explore_covering

    covering = AsyncSystem(spec, k, AsyncOptions(rounds=1, pool=True, **faults))  # type: ignore[arg-type]
    full = AsyncSystem(spec, k, AsyncOptions(rounds=1, pool=True, reduce=False, **faults))  # type: ignore[arg-type]
    c, stats = explore_covering(covering)
    f = explore(full)
    assert c.frontier < 0 and f.frontier < 0
    assert _views(c.order) == _views(f.order)
    assert len(c.order) < len(f.order) and stats.covered > 0
    assert stats.closure_steps > 0 or not spec.consensus  # the flawed design has no timers to retransmit


def test_every_state_the_covering_search_stores_is_reached_by_its_run() -> None:
    """A stored state is a closure: its step and closure steps, replayed, reach it (so counterexamples are real)."""
    from swarmrt.checker import path_to
    from swarmrt.covering import explore_covering

    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, crash=1))
    graph, _ = explore_covering(system, max_states=400)
    for i in range(0, len(graph.order), 7):
        flat, closure = list(graph.via[0][1]), [True] * len(graph.via[0][1])
        for step, added in path_to(graph, i):
            flat += [step, *added]
            closure += [False] + [True] * len(added)
        run = system.replay(flat, closure)
        last = run[-1][1] if run else system.initial_state()
        assert system.canonical(last)[0] == graph.order[i]


def test_more_messages_in_the_pools_allow_every_step_of_fewer() -> None:
    """M1 of swarmrt.covering on the real semantics: drop one message, and each step is matched or covered."""
    from swarmrt.covering import _covers, explore_covering

    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, pool=True, crash=1, partition=1))
    graph, _ = explore_covering(system, max_states=600)
    checked = 0
    for big in graph.order[1::5]:
        for at, link in enumerate(big.links):
            for m in link[:2]:
                fewer = list(big.links)
                fewer[at] = tuple(x for x in link if x != m)
                small = big._replace(links=tuple(fewer))
                bigger = [system.split(h) for _, h in system.successors(big)] + [system.split(big)]
                for _, h in system.successors(small):
                    key, pools = system.split(h)
                    assert any(k2 == key and _covers(p2, pools) for k2, p2 in bigger), (small, h)
                    checked += 1
    assert checked > 1000


def test_the_covering_search_keeps_the_safety_verdicts() -> None:
    for variant in (Variant.CORRECT, Variant.ACK_TWICE, Variant.IGNORE_ACCEPTED):
        on = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant))
        off = check_async(CORRECTED, robots=2, options=AsyncOptions(rounds=1, pool=True, variant=variant, reduce=False))
        assert on.verdicts() == off.verdicts(), variant
        assert on.states < off.states
        assert on.extra["covering"]["covered_states"] > 0 and "covering" not in off.extra
    text = render_result(on)
    assert "covering search:" in text and "counterexample: invariant one-master-per-round" in text
    assert "shortest counterexample" not in text  # the covering search is depth first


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
