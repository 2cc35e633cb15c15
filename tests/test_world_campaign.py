"""The world campaign of ``swarmrt paper --full``: its size from the Wilson interval, its plan, its wiring."""

from __future__ import annotations

import math

import pytest

from swarmrt.cli import commands as cli
from swarmrt.core.units import InProcess, Runner
from swarmrt.lab import world_campaign as wc
from swarmrt.lab.paper import PaperOptions, world_plan
from swarmrt.lab.stats import wilson


def test_full_size_is_the_fewest_runs_for_five_points_up_to_ten_percent() -> None:
    n = wc.FULL_TRIALS
    assert (wc.DESIGN_INCIDENCE, wc.HALF_WIDTH, n) == (0.10, 0.05, 136)
    for hits in range(1, math.floor(0.10 * n) + 1):  # every incidence above zero up to 10 %
        _, lo, hi = wilson(hits, n)
        assert (hi - lo) / 2 <= 0.05, hits
    _, lo, hi = wilson(math.floor(0.10 * (n - 1)), n - 1)  # one run fewer and 10 % is wider than +-5 points
    assert (hi - lo) / 2 > 0.05
    assert wc.trials_for_width(0.05) < n < wc.trials_for_width(0.15)
    with pytest.raises(ValueError, match="incidence"):
        wc.trials_for_width(0.0)


def test_the_plan_is_both_designs_on_both_substrates_on_the_campaigns_seeds() -> None:
    tasks = wc.plan(3, seed=1, duration=90.0)
    cells = [(t.design, t.substrate) for t in tasks]
    assert cells == [(d, s) for d in ("flawed", "corrected") for s in ("simulation", "physical") for _ in range(3)]
    assert [t.seed for t in tasks] == [1, 2, 3] * 4
    assert {t.duration for t in tasks} == {90.0}
    assert tasks[0].spec_path.endswith("paper_flawed.yaml")
    assert tasks[-1].spec_path.endswith("paper_corrected.yaml")


def test_paper_full_runs_the_sized_campaign_and_the_default_the_small_one() -> None:
    assert world_plan(PaperOptions(full=True)) == (wc.FULL_TRIALS, 1)
    assert world_plan(PaperOptions()) == (4, 15)
    assert world_plan(PaperOptions(world_trials=0)) is None


def test_full_with_world_trials_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["paper", "--full", "--world-trials", "3"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("swarmrt: error: paper: --world-trials 3 with --full"), line


def test_cells_count_runs_per_design_and_substrate() -> None:
    tasks = wc.plan(2)
    trials = [
        wc.WorldTrial(t, illegal=t.seed == 1 and t.design == "flawed", double=t.seed == 2, episodes=1, cpu_s=0.0)
        for t in tasks
    ]
    got = {(c.source, c.design, c.substrate): (c.hits, c.n) for c in wc.cells(trials)}
    assert got[("world", "flawed", "simulation")] == (1, 2)
    assert got[("world", "corrected", "physical")] == (0, 2)
    assert got[("world/object", "flawed", "physical")] == (1, 2)
    assert ("world/object", "corrected", "simulation") not in got


def test_workers_give_what_one_process_gives_in_plan_order(local_runner: Runner) -> None:
    tasks = wc.plan(1, seed=3, duration=4.0)[:2]

    def seen(trials: list[wc.WorldTrial]) -> list[tuple[object, ...]]:
        return [(t.task, t.illegal, t.double, t.episodes) for t in trials]

    calls: list[tuple[int, int]] = []
    two = wc.run_campaign(tasks, local_runner, lambda done, total: calls.append((done, total)))
    assert [t.task for t in two] == tasks
    assert seen(two) == seen(wc.run_campaign(tasks, InProcess()))
    assert calls == [(1, 2), (2, 2)]
    assert all(t.cpu_s > 0 for t in two)


def test_every_campaign_table_prints_its_intervals_width() -> None:
    from swarmrt.lab.claims import Cell
    from swarmrt.lab.paper_evidence import interval_columns

    assert interval_columns(Cell("world", "flawed", "simulation", 13, 136)).split() == ["5.7-15.7", "%", "+-5.0", "pt"]
    assert interval_columns(Cell("world", "flawed", "simulation", 0, 4)).split() == ["0.0-49.0", "%", "+-24.5", "pt"]
