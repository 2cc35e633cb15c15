"""``swarmrt campaign`` with the sim engine: files, numbers, determinism, profiles, usage errors."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import pytest

from swarmrt.cli.commands import main as swarmrt_main
from swarmrt.core.errors import UsageError
from swarmrt.core.spec import load_spec
from swarmrt.lab.campaign import (
    SWEEP_GRID,
    design_path,
    plan,
    run_task,
    scale_overrides,
    scaled_profile,
    transition_samples,
)
from swarmrt.lab.campaign_runner import run_all, verdict
from swarmrt.lab.records import read_csv, read_json, write_csv
from swarmrt.lab.stats import IncidenceRow, Running, TimingRow, TrialResult
from swarmrt.runtime.cluster import DaskRunner
from swarmrt.runtime.substrate import IrLink, WifiLink, load_profile

TRIALS = 8
SEED = 10  # seeds 10..17: seed 15 shows the flawed race on the physical substrate
DURATION = 6.0
ARGS = ["--trials", str(TRIALS), "--duration", str(DURATION), "--seed", str(SEED), "--quiet"]

FILES = [
    "trials.csv",
    "table1.csv",
    "incidence.csv",
    "incidence.json",
    "timing_histograms.png",
    "incidence.png",
    "sweep.csv",
    "sweep_dt.png",
    "sweep_latency.png",
    "campaign.json",
]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("campaign") / "out"
    code = swarmrt_main(["campaign", *ARGS, "--sweep", "dt,latency", "--out", str(out)])
    assert code == 0
    return out, ""


def _baseline(rows: list[TrialResult]) -> list[TrialResult]:
    return [r for r in rows if not r.params]


def _without_wall(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(fh)]


def test_writes_every_file_and_they_parse(campaign: tuple[Path, str]) -> None:
    out, _ = campaign
    for name in FILES:
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name
    trials = read_csv(out / "trials.csv", TrialResult)
    cells = 4 * (1 + sum(len(v) for v in SWEEP_GRID.values()))
    assert len(trials) == cells * TRIALS
    assert {r.seed for r in trials} == set(range(SEED, SEED + TRIALS))
    assert {r.engine for r in trials} == {"sim"}
    assert {r.robots for r in trials} == {3}  # the specs' swarm
    table = read_csv(out / "table1.csv", TimingRow)
    assert table
    assert all(not r.params for r in table)
    row = next(
        r
        for r in table
        if r.design == "flawed" and r.substrate == "physical" and r.transition.startswith("path_finding")
    )
    assert row.paper_mean_ms == pytest.approx(116.1)
    assert read_csv(out / "incidence.csv", IncidenceRow) == read_json(out / "incidence.json", IncidenceRow)
    sweep = read_csv(out / "sweep.csv", IncidenceRow)
    assert {tuple(r.params) for r in sweep} == {("dt_scale",), ("latency_ms",)}
    assert len(sweep) == 4 * sum(len(v) for v in SWEEP_GRID.values())
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["seeds"] == list(range(SEED, SEED + TRIALS))
    assert meta["command"].startswith(f"swarmrt campaign --trials {TRIALS}")
    assert meta["git_commit"] == "unknown" or len(meta["git_commit"]) == 40
    assert meta["versions"]["swarmrt"]
    assert (out / "incidence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_incidence_corrected_clean_flawed_races(campaign: tuple[Path, str]) -> None:
    out, _ = campaign
    rows = {(r.design, r.substrate): r for r in read_csv(out / "incidence.csv", IncidenceRow)}
    assert set(rows) == {(d, s) for d in ("flawed", "corrected") for s in ("simulation", "physical")}
    for s in ("simulation", "physical"):
        assert rows[("corrected", s)].illegal_trials == 0
        assert rows[("corrected", s)].trials == TRIALS
    assert rows[("flawed", "physical")].illegal_trials > 0
    trials = read_csv(out / "trials.csv", TrialResult)
    assert all(r.illegal == 0 and r.disagreements == 0 for r in trials if r.design == "corrected")
    text = verdict(list(rows.values()))
    assert f"corrected: 0/{TRIALS} on both substrates" in text
    assert "flawed: illegal meta-states in" in text


def test_samples_match_the_summary_timing(campaign: tuple[Path, str]) -> None:
    out, _ = campaign
    trials = _baseline(read_csv(out / "trials.csv", TrialResult))
    checked = 0
    for r in trials:
        assert set(r.samples) == {k for k, (n, _, _) in r.timing.items() if n > 0}
        for key, (n, mean, std) in r.timing.items():
            acc = Running.from_samples(r.samples[key])
            assert acc.n == n, (r.seed, key)
            assert acc.mean == pytest.approx(mean, rel=1e-9, abs=1e-6)
            assert acc.std == pytest.approx(std, rel=1e-6, abs=1e-6)
            checked += 1
    assert checked > 50


def test_same_seed_same_trials(
    campaign: tuple[Path, str], tmp_path: Path, local_runner: DaskRunner, capsys: pytest.CaptureFixture[str]
) -> None:
    """Dask workers give the rows the serial campaign wrote (wall time aside), with a heartbeat on stderr."""
    out, _ = campaign
    tasks = plan(["flawed", "corrected"], ["simulation", "physical"], TRIALS, seed=SEED, duration=DURATION)
    write_csv(tmp_path / "again.csv", run_all(tasks, local_runner, quiet=True, progress=1e-6), TrialResult)
    beats = [line for line in capsys.readouterr().err.splitlines() if line.startswith("campaign: ")]
    assert beats  # at most one a microsecond: one after nearly every trial
    assert beats[-1].startswith(f"campaign: {len(tasks)}/{len(tasks)} trials, "), beats
    first = [r for r in _without_wall(out / "trials.csv") if not any(r[k] for k in r if k.startswith("params."))]
    for row in first:
        for k in [k for k in row if k.startswith("params.")]:
            del row[k]
    assert first == _without_wall(tmp_path / "again.csv")


def test_scaled_profile() -> None:
    spec = load_spec(design_path("flawed"))
    wifi = load_profile("physical", spec)
    s = scaled_profile(wifi, dt_scale=0.1, latency_ms=32)
    assert isinstance(s.link, WifiLink)
    assert isinstance(wifi.link, WifiLink)
    for key, (mean, delta) in wifi.timing.items():
        assert s.timing[key] == (mean, pytest.approx(delta * 0.1))
    assert s.link.latency_s == pytest.approx(0.032)
    assert s.link.jitter_s / s.link.latency_s == pytest.approx(wifi.link.jitter_s / wifi.link.latency_s)
    assert s.link.stall_rate_hz == wifi.link.stall_rate_hz
    assert load_profile("physical", spec, scale_overrides(wifi, dt_scale=0.1, latency_ms=32)) == s
    ir = load_profile("simulation", spec)
    t = scaled_profile(ir, latency_ms=8)
    assert isinstance(t.link, IrLink)
    assert t.link.base_latency_s == pytest.approx(0.008)
    assert dict(t.timing) == dict(ir.timing)
    assert load_profile("simulation", spec, scale_overrides(ir, latency_ms=8)) == t
    assert scaled_profile(ir) == ir
    assert scale_overrides(ir) == []
    for bad in (0.0, -1.0, math.inf):
        with pytest.raises(UsageError, match="dt_scale"):
            scaled_profile(ir, dt_scale=bad)


def test_sweep_tasks_change_the_runs() -> None:
    tasks = plan(["flawed"], ["physical"], 1, seed=15, duration=5, sweep=["dt"])
    assert [t.params for t in tasks] == [{}, *({"dt_scale": v} for v in SWEEP_GRID["dt_scale"])]
    narrow, wide = run_task(tasks[1]), run_task(tasks[-1])
    assert narrow.params == {"dt_scale": 0.1}
    assert wide.params == {"dt_scale": 10.0}
    assert narrow.samples != wide.samples


def test_transition_samples_rules() -> None:
    def rec(robot: int, src: str, dst: str, label: str, ms: float, step: int, restarts: int = 0) -> dict[str, Any]:
        return {
            "robot": robot,
            "src": src,
            "dst": dst,
            "label": label,
            "hlc": [int(ms * 1e6), 0],
            "step": step,
            "restarts": restarts,
        }

    records = [
        rec(0, "idle", "idle", "boot", 0, 0),
        rec(0, "idle", "a", "go", 10, 1),
        rec(0, "a", "b", "go", 25, 2),
        rec(0, "b", "c", "go", 40, 4),  # a step was lost: no sample
        rec(0, "c", "d", "go", 41, 5),
        rec(0, "d", "d", "resync", 50, 6),  # pseudo: never a sample, the clock keeps running
        rec(1, "a", "b", "go", 5, 3),  # no entry seen for robot 1
        rec(1, "b", "idle", "go", 9, 4),
        rec(0, "idle", "idle", "boot", 100, 0, restarts=1),
        rec(0, "idle", "a", "go", 103, 1, restarts=1),
    ]
    assert transition_samples(records) == {
        "a->b": [15.0],
        "b->idle": [4.0],
        "c->d": [1.0],
        "idle->a": [10.0, 3.0],
    }


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--designs", "flawed,bogus"), ("--substrates", "mars"), ("--engine", "warp"), ("--sweep", "gravity")],
)
def test_bad_arguments_exit_2_naming_them(
    flag: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = swarmrt_main(["campaign", flag, value, "--trials", "1", "--duration", "1", "--out", str(tmp_path / "x")])
    assert code == 2
    err = capsys.readouterr().err
    assert repr(value.split(",")[-1]) in err, err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args", [["--trials", "0"], ["--jobs", "0"], ["--duration", "0"]])
def test_bad_numbers_exit_2(args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert swarmrt_main(["campaign", *args, "--out", str(tmp_path / "x")]) == 2
    assert args[0] in capsys.readouterr().err


def test_robots_sizes_every_trial_and_is_recorded(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "k5"
    args = ["--designs", "corrected", "--substrates", "physical", "--trials", "2", "--duration", "3", "--quiet"]
    assert swarmrt_main(["campaign", *args, "--robots", "5", "--out", str(out)]) == 0
    assert "campaign: 2 trials of 5 robots (2 seeds 1..2 per cell)" in capsys.readouterr().out
    trials = read_csv(out / "trials.csv", TrialResult)
    assert [r.robots for r in trials] == [5, 5]  # actual before --robots: every trial ran the spec's 3
    assert json.loads((out / "campaign.json").read_text())["robots"] == 5
    # the same seeds at k=3 are other runs (more robots make other rounds)
    assert swarmrt_main(["campaign", *args, "--out", str(tmp_path / "k3")]) == 0
    assert [r.robots for r in read_csv(tmp_path / "k3" / "trials.csv", TrialResult)] == [3, 3]
    tasks = plan(["corrected"], ["physical"], 1, robots=7)
    assert [t.robots for t in tasks] == [7]
    assert run_task(dataclasses.replace(tasks[0], duration=1.0)).robots == 7


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--robots", "1"], "--robots 1: expected 2 to 1000 robots"),
        (["--robots", "1001"], "--robots"),
        (["--robots", "ten"], "--robots"),
        (["--robots", "65", "--world"], "--robots 65 with the world: the world server takes at most 64 robots"),
    ],
)
def test_bad_robots_exit_2_in_one_line(
    args: list[str], fragment: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert swarmrt_main(["campaign", *args, "--trials", "1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert fragment in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_design_by_path(tmp_path: Path) -> None:
    path = design_path("corrected")
    tasks = plan([str(path)], ["simulation"], 2, duration=2)
    assert [t.design for t in tasks] == ["paper_corrected", "paper_corrected"]
    assert [t.seed for t in tasks] == [1, 2]
    with pytest.raises(UsageError, match=r"nowhere\.yaml"):
        plan([str(tmp_path / "nowhere.yaml")], ["simulation"], 1)
