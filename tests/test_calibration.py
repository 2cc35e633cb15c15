"""The world calibration of the abstract environment: what is stored, where it came from, how it is read."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmrt.core.errors import SpecError
from swarmrt.runtime.calibration import CALIBRATION, calibrated_env, load_calibration
from swarmrt.runtime.environment import EnvModel


def test_the_committed_calibration_says_where_it_came_from() -> None:
    doc = load_calibration()
    source = doc["source"]
    assert source["command"].startswith("python tools/calibrate_env.py")
    assert len(str(source["commit"]).split("+")[0]) == 40
    assert source["seeds"].startswith("1..")
    for sub in ("simulation", "physical"):
        search = doc[sub]["search"]
        assert search["time_to_find"]["n"] > 0
        assert doc[sub]["env"]["locate"] == [search["time_to_find"]["mean_ms"], search["time_to_find"]["std_ms"]]
        assert doc[sub]["mission"]["episodes"] >= doc[sub]["mission"]["illegal_episodes"]


@pytest.mark.parametrize("substrate", ["simulation", "physical"])
def test_calibrated_env_takes_the_measured_timing(substrate: str) -> None:
    env = calibrated_env(substrate)
    stored = load_calibration()[substrate]["env"]
    assert env.duration_ms("locate") == tuple(stored["locate"])
    assert env.duration_ms("transported") == tuple(stored["transported"])
    assert env.object_gap_ms == tuple(stored["object_gap_ms"])
    assert env.weight("detect") == stored["weights"]["detect"]
    assert env.default_ms == EnvModel().default_ms  # what the world did not measure stays as it was


def test_a_missing_or_foreign_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="cannot read"):
        load_calibration(tmp_path / "none.yaml")
    other = tmp_path / "other.yaml"
    other.write_text("simulation: {env: {}}\n", encoding="utf-8")
    with pytest.raises(SpecError, match="source"):
        load_calibration(other)
    other.write_text("source: {command: x}\n", encoding="utf-8")
    with pytest.raises(SpecError, match="no calibration for substrate"):
        calibrated_env("physical", other)
    assert CALIBRATION.name == "world_env.yaml"
