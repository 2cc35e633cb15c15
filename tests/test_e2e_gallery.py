"""End to end: every repaired design of the gallery, live, with a robot killed and restarted mid-run.

Each runs as a user runs it, ``python -m swarmrt scenario FILE``: a supervisor and three
robot processes over real Zenoh on loopback.  The scenario kills the winner where the
path led it (for a critical section: while it holds the resource) and, later, a
follower where the path led it (waiting for the release), each for 3 s; the robots
restart from their durable files.  The supervisor must see no illegal meta-state and
no consensus disagreement, and rounds must go on.  Every process is stopped by pid when
the run ends (the scenario runner's launcher does it; the test kills the runner's
process group if it overruns).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from swarmrt.core.spec import load_spec

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "robots" / "specs" / "examples"
REPAIRED = sorted(p.name.removesuffix(".repaired.yaml") for p in EXAMPLES.glob("*.repaired.yaml"))
DURATION_S = 20


def _kill(step: str, at: float, state: str) -> dict[str, object]:
    """Kill, for 3 s, the robot that enters ``state`` first after ``at`` s."""
    return {"id": step, "at": at, "when": {"enters": state}, "do": "kill", "robot": "$robot", "for": 3}


def _scenario(name: str, path: Path) -> None:
    spec = load_spec(EXAMPLES / f"{name}.repaired.yaml")
    cons = spec.consensus
    assert cons is not None
    doc = {
        "name": f"gallery-{name}",
        "about": "the winner killed where its result led it, later a follower where it waits; each back 3 s later",
        "swarm": {
            "spec": str(EXAMPLES / f"{name}.repaired.yaml"),
            "robots": 3,
            "substrate": "simulation",
            "duration": DURATION_S,
            "seed": 5,
        },
        "steps": [
            _kill("kill-winner", 2, cons.leads_to(spec)),
            _kill("kill-follower", 9, cons.follows_to(spec)),
        ],
        "checks": {"live_within_s": 10, "min_rounds": 2},
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")


@pytest.mark.parametrize("name", REPAIRED)
def test_repaired_design_has_no_illegal_meta_state_live_with_a_robot_killed_and_restarted(
    tmp_path: Path, name: str
) -> None:
    scenario = tmp_path / "scenario.yaml"
    _scenario(name, scenario)
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmrt", "scenario", str(scenario), "--run-dir", str(tmp_path / "run")],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = p.communicate(timeout=DURATION_S + 120)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate(timeout=10)
        pytest.fail(f"the scenario of {name} overran:\n{out[-3000:]}")
    assert p.returncode == 0, out[-4000:]
    report = json.loads((tmp_path / "run" / "scenario.json").read_text())
    assert not report["safety_violated"], out[-4000:]
    assert report["illegal_meta_states"] == 0, out[-4000:]
    assert report["consensus_disagreements"] == 0
    killed = [a for a in report["played"] if a.get("do") == "kill" and "outcome" in a]
    assert len(killed) >= 2, report["played"]  # both kills happened: the winner's and a follower's
    print(f"{name}: {out.strip().splitlines()[-2]}")
