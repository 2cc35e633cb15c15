"""End to end in the world: a pymunk world server, 3 robot processes and the supervisor over Zenoh.

The corrected design carries out the whole mission -- search, identify, agree on a path finder,
converge on the object in the symmetric pattern and push it into the goal -- within a bounded time.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from swarmrt.runtime.launch import Swarm, UpOptions

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

CORRECTED = str(Path(__file__).resolve().parent.parent / "robots" / "specs" / "paper_corrected.yaml")


def test_corrected_swarm_completes_an_episode_in_the_world(tmp_path):
    video = tmp_path / "run.mp4"
    # seed 1: the object is first pushed home about 30 s in (measured); 75 s leaves room on a slow machine
    opts = UpOptions(
        spec=CORRECTED,
        substrate="simulation",
        seed=1,
        duration=75,
        world=True,
        record_video=str(video),
        run_dir=str(tmp_path / "run"),
    )
    summary = Swarm(opts).run()
    world = summary["world"]
    assert world.get("episodes", 0) >= 1, (world, summary["timing"])
    assert summary["illegal_meta_states"] == 0
    assert summary["consensus_disagreements"] == 0
    assert summary["rounds_completed"] >= 1
    assert all(d > 0 for d in world["episode_s"])
    # every robot's log shows it followed a path and saw the object home
    logs = [p for p in summary["recordings"] if Path(p).name.startswith("robot-")]
    from swarmrt.runtime.recording import TRANSITION_TOPIC, read_records

    for log in logs:
        labels = [r["label"] for topic, r, _ in read_records(log) if topic == TRANSITION_TOPIC]
        assert "transported" in labels, (log, labels)
    cap = cv2.VideoCapture(str(video))
    try:
        assert cap.get(cv2.CAP_PROP_FRAME_COUNT) >= 100
    finally:
        cap.release()
