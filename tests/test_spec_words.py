"""A user's design is spoken of in its own words: channel and event names from the spec, warnings for defaults.

The paper's designs keep the paper's words (``path``, Table I); the charging dock
(``tests/designs/charging_dock_consensus.yaml``: consensus on ``claim``, the
winner announces on ``dock``, no ``timing:`` block) gets its own.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import load_spec
from swarmrt.lab.campaign import is_paper_design, plan, untimed_warnings
from swarmrt.ops.dashboard import Model, render
from swarmrt.runtime.environment import EnvModel, parse_env_overrides
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.monitor import Event, Monitor
from swarmrt.runtime.substrate import load_profile
from swarmrt.runtime.timings import untimed, untimed_warning
from swarmrt.verify.asynccheck import describe_step
from swarmrt.verify.asyncsem import AsyncStep

ROOT = Path(__file__).resolve().parent.parent
DOCK = ROOT / "tests" / "designs" / "charging_dock_consensus.yaml"
SPECS = ROOT / "robots" / "specs"
PAPER = (SPECS / "paper_flawed.yaml", SPECS / "paper_corrected.yaml")


def swarmrt(*args: str | Path, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmrt", *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_the_masters_send_is_named_after_the_specs_path_channel() -> None:
    step = AsyncStep("path", 0)
    assert describe_step(step, path="dock") == "sends its dock"
    assert describe_step(step) == "sends its path"  # the paper's words, unchanged


@pytest.mark.parametrize(("spec", "column"), [(DOCK, "dock sent"), (PAPER[1], "path sent")])
def test_the_dashboards_rounds_table_names_the_path_channel(spec: Path, column: str) -> None:
    snap = Model(load_spec(spec), 2, swarm="words").snapshot(1_700_000_000.0)
    assert snap.path_channel == column.split()[0]
    console = Console(record=True, width=140)
    console.print(render(snap))
    text = console.export_text()
    assert column in text
    if column != "path sent":
        assert "path sent" not in text


def test_events_on_the_default_time_are_named_and_the_papers_have_none() -> None:
    dock = load_spec(DOCK)
    physical = load_profile("physical", dock)
    assert [t.label for t in untimed(dock, physical, EnvModel())] == ["battery_low", "claim", "charged"]
    timed = parse_env_overrides(EnvModel(), ["charged=4000,500", "claim=50,10"])
    line = untimed_warning(dock, physical, timed)
    assert line is not None
    assert line.startswith(f"{dock.source}: charging-dock-consensus: battery_low ")
    assert "(working->low_battery) has no timing: entry in substrate profile 'physical'" in line
    assert "default 300 ± 100 ms" in line
    assert "--sub 'timing.working->low_battery=MEAN,DELTA'" in line
    assert "--sub" not in (untimed_warning(dock, physical, timed, sub_flag=False) or "")
    every = parse_env_overrides(EnvModel(), ["battery_low=1000,10", "claim=50,10", "charged=4000,500"])
    assert untimed_warning(dock, physical, every) is None
    for path in PAPER:
        spec = load_spec(path)
        for sub in ("simulation", "physical"):
            assert untimed_warning(spec, load_profile(sub, spec), EnvModel()) is None, (path, sub)


def test_up_names_the_untimed_events_before_it_starts_anything(tmp_path: Path) -> None:
    swarm = Swarm(UpOptions(spec=str(DOCK), run_dir=str(tmp_path / "run"), env=["charged=4000,500"]))
    assert len(swarm.warnings) == 1
    assert "battery_low (working->low_battery), claim" in swarm.warnings[0]
    assert "charged" not in swarm.warnings[0]
    paper = Swarm(UpOptions(spec=str(PAPER[1]), run_dir=str(tmp_path / "paper")))
    assert paper.warnings == []
    world = Swarm(UpOptions(spec=str(DOCK), run_dir=str(tmp_path / "world"), world=True, substrate="simulation"))
    assert len(world.warnings) == 1
    assert "substrate profile 'simulation'" in world.warnings[0]


def test_a_users_design_runs_as_real_processes_and_up_warns_first(tmp_path: Path) -> None:
    """Real processes over Zenoh on loopback, 4 s: the warning comes before the run, and rounds complete."""
    run = swarmrt(
        "up", "--spec", DOCK, "--robots", "2", "--duration", "4", "--env", "charged=1500,200",
        "--run-dir", tmp_path / "run", "--json",
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stderr.startswith("swarmrt: warning: ")
    assert "battery_low (working->low_battery), claim" in run.stderr
    summary = json.loads(run.stdout)
    assert summary["design"] == "charging-dock-consensus", summary
    assert summary["rounds_completed"] >= 1, summary
    assert summary["messages_rejected"] == 0  # (no claim on safety: this design's repair is the unsafe one)


def test_campaign_takes_env_and_checks_it() -> None:
    tasks = plan([str(DOCK)], ["physical"], 2, duration=5, env=["charged=4000,500"])
    assert {t.env for t in tasks} == {("charged=4000,500",)}
    assert [line.split(": ")[2].split(" (")[0] for line in untimed_warnings(tasks)] == ["battery_low"]
    assert "--sub" not in untimed_warnings(tasks)[0]  # a campaign has no --sub to offer
    with pytest.raises(UsageError, match="--env 'charged=soon'"):
        plan([str(DOCK)], ["physical"], 1, env=["charged=soon"])
    assert is_paper_design("flawed")
    assert is_paper_design(str(PAPER[1]))
    assert not is_paper_design(str(DOCK))


def test_a_campaign_of_a_users_design_speaks_of_its_spec(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    run = swarmrt(
        "campaign", "--designs", DOCK, "--substrates", "physical", "--trials", "2", "--engine", "sim",
        "--duration", "8", "--env", "charged=4000,500", "--out", out, "--quiet",
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "swarmrt campaign: warning: " in run.stderr
    assert "battery_low (working->low_battery), claim" in run.stderr
    assert "charged (" not in run.stderr
    assert "beside each spec's timing: rows" in run.stdout
    assert "spec timing (ms)" in run.stdout
    assert "paper" not in run.stdout.replace("(the paper's, for its designs)", "")
    charging = next(ln for ln in run.stdout.splitlines() if "charging->leaving" in ln)
    mean = float(charging.split()[-5])  # the --env duration reached the robots: 4000 ms, not the 300 ms default
    assert 2500 < mean < 6000, charging
    assert json.loads((out / "campaign.json").read_text())["env"] == ["charged=4000,500"]


def test_a_campaign_of_the_papers_design_keeps_the_papers_words(tmp_path: Path) -> None:
    run = swarmrt(
        "campaign", "--designs", "flawed", "--substrates", "physical", "--trials", "1", "--engine", "sim",
        "--duration", "4", "--out", tmp_path / "camp", "--quiet",
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Table I: transition times (baseline trials) beside the paper's" in run.stdout
    assert "paper (ms)" in run.stdout
    assert "warning" not in run.stderr


def test_the_supervisors_verdicts_name_the_specs_path_channel() -> None:
    """A follower takes a dock announcement no master of its round sent: the verdict speaks of the dock."""
    ms = 1_000_000
    mon = Monitor(load_spec(DOCK), 2, grace_ns=100 * ms)
    events = [
        Event(0, "working", "working", "boot", 0, (0, 0), 0, 0),
        Event(1, "working", "working", "boot", 0, (0, 0), 0, 0),
        Event(1, "working", "awaiting_dock", "sync?", 0, (1 * ms, 0), 1, 0),
        Event(1, "awaiting_dock", "dock_busy", "dock?", 0, (2 * ms, 0), 2, 0, 0, "A"),
    ]
    for e in events:
        mon.submit(e)
    out = mon.tick(10**12) + mon.finish(10**12)
    texts = [v.text for v in out if v.verdict == "unconfirmed-path"]
    assert len(texts) == 1, out
    assert "follows robot 0's dock, but no master's dock of that round" in texts[0], out
