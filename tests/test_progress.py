"""Progress lines of a long search, on an injected clock."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from swarmrt.core.heartbeat import HEARTBEAT_S, Heartbeat, heartbeat_every
from swarmrt.core.spec import load_spec
from swarmrt.verify.checker import check
from swarmrt.verify.progress import EVERY, MemoryGuard, Progress, Reporter, SearchTooLarge, csp_bound, peak_memory

CORRECTED = Path(__file__).resolve().parent.parent / "robots" / "specs" / "paper_corrected.yaml"


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_line_at_most_every_period_with_the_last_figures() -> None:
    out, clock = io.StringIO(), Clock()
    reporter = Reporter(out, 10.0, clock)
    reporter(10, 4096)
    clock.now += 9.9
    reporter(20, 8192)
    assert out.getvalue() == ""  # not yet
    clock.now += 0.1
    reporter(30, 12288)
    clock.now += 5
    reporter(40, 16384)
    assert out.getvalue() == "searching: 30 states, 12,288 transitions, 10 s (3 states/s)\n"
    clock.now += 5
    assert reporter.line() == "40 states, 16,384 transitions, 20 s (2 states/s)"  # for an interrupted search


def test_a_period_must_be_positive() -> None:
    with pytest.raises(ValueError, match="a progress line every 0 s"):
        Reporter(io.StringIO(), 0, Clock())


def test_a_search_calls_its_hook_every_so_many_transitions() -> None:
    calls: list[tuple[int, int]] = []
    r = check(load_spec(CORRECTED), robots=6, symmetry=False, progress=lambda s, t: calls.append((s, t)))
    assert [t for _, t in calls] == [EVERY * n for n in range(1, r.transitions // EVERY + 1)]
    assert all(0 < s <= r.states for s, _ in calls)
    assert calls == sorted(calls)


def test_a_labelled_reporter_names_its_search() -> None:
    """Several searches at once (swarmrt check --jobs) each print lines that say which one they are."""
    out, clock = io.StringIO(), Clock()
    reporter = Reporter(out, 1.0, clock, "only robot 2 1x may crash")
    clock.now += 1
    reporter(5, 4096)
    assert out.getvalue() == "only robot 2 1x may crash: searching: 5 states, 4,096 transitions, 1 s (5 states/s)\n"


def test_a_reporter_told_the_memory_held_prints_it() -> None:
    """A search that runs for hours says how much memory it holds, so that one can tell whether it will fit."""
    out, clock = io.StringIO(), Clock()
    reporter = Reporter(out, 1.0, clock, memory=lambda: 3 * 2**30 + 2**29)
    clock.now += 2
    reporter(10, 4096)
    assert out.getvalue() == "searching: 10 states, 4,096 transitions, 2 s (5 states/s), 3.5 GB\n"
    assert peak_memory() > 2**20  # this process holds more than a MiB


def test_the_memory_guard_stops_a_search_past_its_budget_and_passes_the_figures_on() -> None:
    held = [100]
    told: list[tuple[int, int]] = []
    guard = MemoryGuard(1000, lambda: held[0], lambda s, t: told.append((s, t)))
    guard(10, 4096)
    held[0] = 1001
    with pytest.raises(SearchTooLarge) as stopped:
        guard(20, 8192)
    assert told == [(10, 4096), (20, 8192)]
    assert (stopped.value.states, stopped.value.transitions, stopped.value.held) == (20, 8192, 1001)
    assert "no verdict" in str(stopped.value)
    with pytest.raises(ValueError):
        MemoryGuard(0, lambda: 0)


def test_the_csp_bound_counts_the_counter_vectors_or_the_tuples() -> None:
    assert csp_bound(4, 3, symmetry=True) == 20  # C(6, 3): how many robots in each of 4 states
    assert csp_bound(4, 3, symmetry=False) == 64
    assert csp_bound(6, 1000, symmetry=False) == 6**1000  # exact, however large


def test_a_heartbeat_tells_units_done_rate_memory_and_seconds_at_most_every_period() -> None:
    """fuzz and campaign: a line per period of the injected clock, none for a run shorter than one."""
    out, clock = io.StringIO(), Clock()
    beat = Heartbeat(out, 10.0, clock, "fuzz", "seeds", total=1000, memory=lambda: 3 * 2**29)
    for done in range(1, 50):
        clock.now += 0.2  # 49 seeds in 9.8 s: still under one period
        beat(done)
    assert out.getvalue() == ""
    clock.now += 0.2
    beat(50)
    clock.now += 5
    beat(60)
    assert out.getvalue() == "fuzz: 50/1,000 seeds, 5.0 seeds/s, 1.5 GB, 10 s\n"
    clock.now += 5
    beat(70)
    assert out.getvalue().splitlines()[1] == "fuzz: 70/1,000 seeds, 3.5 seeds/s, 1.5 GB, 20 s"


def test_a_heartbeat_without_a_total_or_memory_says_only_what_it_knows() -> None:
    out, clock = io.StringIO(), Clock()
    beat = Heartbeat(out, 1.0, clock, "campaign", "trials", memory=None)
    clock.now += 4
    beat(2)
    assert out.getvalue() == "campaign: 2 trials, 0.5 trials/s, 4 s\n"
    with pytest.raises(ValueError, match="a heartbeat every 0 s"):
        Heartbeat(out, 0, clock, "campaign", "trials")


def test_the_default_period_holds_off_a_terminal_and_gives_way_to_a_drawn_bar() -> None:
    assert heartbeat_every(None) == HEARTBEAT_S  # off a terminal as on one: a search in a CI log beats too
    assert heartbeat_every(None, bar=True) == 0.0  # a live progress bar already shows the run
    assert heartbeat_every(2.5, bar=True) == 2.5  # asked for: given
    assert heartbeat_every(0.0) == 0.0  # --progress 0: none


def test_a_repair_certification_reports_each_of_its_searches() -> None:
    """Every search certify runs (csp per k, then async) gets a hook of its own, labelled."""
    from swarmrt.verify.certify import certify

    asked: list[str] = []
    seen: dict[str, int] = {}

    def progress(label: str) -> Progress:
        asked.append(label)
        return lambda states, transitions: seen.__setitem__(label, states)

    certify(load_spec(CORRECTED), max_robots=3, max_states=5_000, complete_cap=5_000, progress=progress)
    assert asked == ["csp k=2", "csp k=3", "async k=2", "async k=3"]
    assert "async k=3" in seen  # a search big enough to call its hook did
