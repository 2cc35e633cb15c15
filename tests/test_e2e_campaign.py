"""Cross-validation of the campaign's engines: live swarms (real processes over Zenoh) vs the simulator.

The flawed design on the physical substrate, with the paper's timing deltas scaled by 0.1
(``dt_scale``: robots finish detection close together, so the race shows often -- about a
quarter of 6 s trials in the simulator), run as a handful of live swarms and, on the same
seeds and the same profile, in the simulator (which also runs 60 seeds, to show the race is
common there).  The two incidences of illegal meta-states on the same seeds must agree within
their Wilson 95 % intervals, and seed by seed the live swarm
mostly meets the race exactly when the simulator does (all but at most two of the live seeds).
The parameters reach the robot processes as substrate overrides, which the live transition
times confirm.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from swarmrt.cli.commands import main as swarmrt_main
from swarmrt.core.spec import load_spec
from swarmrt.lab.campaign import design_path, live_trial, scaled_profile, sim_trial
from swarmrt.lab.stats import Running, TrialResult, agree, incidence, timing_table
from swarmrt.runtime.substrate import load_profile

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

SEED = 15
LIVE_TRIALS = 8
SIM_TRIALS = 60
DURATION = 6.0
PARAMS = {"dt_scale": 0.1}


def test_live_and_sim_incidences_agree(tmp_path: Path) -> None:
    spec = load_spec(design_path("flawed"))
    profile = scaled_profile(load_profile("physical", spec), **PARAMS)
    sim = [sim_trial(spec, profile, s, DURATION, PARAMS, design="flawed") for s in range(SEED, SEED + SIM_TRIALS)]
    t0 = time.monotonic()
    live: list[TrialResult] = []
    for s in range(SEED, SEED + LIVE_TRIALS):
        live.append(
            live_trial(
                design_path("flawed"), "physical", s, DURATION, PARAMS, design="flawed", run_dir=tmp_path / f"{s}"
            )
        )
    wall = time.monotonic() - t0
    assert wall < LIVE_TRIALS * (DURATION + 8)

    rows = {r.engine: r for r in incidence([*sim, *live], by=("design", "substrate", "engine"))}
    live_seeds = {r.seed for r in live}
    paired = incidence([r for r in sim if r.seed in live_seeds], by=("design", "substrate", "engine"))[0]
    for r in (*rows.values(), paired):
        print(f"{r.engine}: {r.illegal_trials}/{r.trials} illegal, 95 % CI [{r.low:.3f}, {r.high:.3f}]")
    assert rows["sim"].trials == SIM_TRIALS
    assert rows["live"].trials == LIVE_TRIALS
    assert rows["sim"].illegal_trials >= 5, rows["sim"]  # meaningful: the race shows in the simulator
    # the same seeds and profile in both engines (a paired design): the incidences agree within their intervals
    assert agree(rows["live"], paired), (rows["live"], paired)

    # paired: a live swarm mostly meets the race exactly when the simulator does on the same seed
    by_seed = {r.seed: r.illegal > 0 for r in sim}
    same = sum(by_seed[r.seed] == (r.illegal > 0) for r in live)
    print(f"paired: live and sim agree on {same}/{LIVE_TRIALS} seeds")
    assert same >= LIVE_TRIALS - 2

    for r in live:
        assert r.engine == "live"
        assert r.rounds > 0
        assert r.disagreements == 0
        for key, (n, mean, _std) in r.timing.items():  # the robots' own records give the supervisor's samples
            acc = Running.from_samples(r.samples.get(key, []))
            assert acc.n == n, (r.seed, key)
            assert acc.mean == pytest.approx(mean, rel=1e-6, abs=1e-3)
        assert (tmp_path / f"{r.seed}" / "report.json").is_file()

    # dt_scale reached the robot processes: detection takes the paper's mean with a tenth of its spread
    table = {(t.engine, t.transition): t for t in timing_table([*sim, *live], by=("engine",))}
    for engine in ("sim", "live"):
        row = table[(engine, "detection->path_finding")]
        assert row.mean_ms == pytest.approx(1588.6, rel=0.25), row
        assert row.std_ms < 0.3 * 1390.8, row


def test_cli_live_engine(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c"
    args = ["campaign", "--designs", "corrected", "--substrates", "physical", "--trials", "1"]
    code = swarmrt_main([*args, "--duration", "3", "--engine", "live", "--seed", "2", "--out", str(out), "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "corrected: 0/1 on physical" in printed
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["engine"] == "live"
    assert meta["seeds"] == [2]
    assert "live" in (out / "incidence.csv").read_text()
