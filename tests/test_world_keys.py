"""The world's key parser is as strict as the swarm's: a key anyone may choose never ends a process."""

from __future__ import annotations

import pytest

from swarmrt.runtime.router import router_config
from swarmrt.runtime.zenoh_transport import RX_MAX_MESSAGE
from world.protocol import wkeys


@pytest.mark.parametrize("segment", ["²", "01", "-1", "1.0", "", " 1", "9" * 5000, "١"])
def test_a_robot_segment_that_is_not_a_plain_id_names_no_robot(segment: str) -> None:
    assert wkeys.robot_of(f"world/cmd/{segment}") is None
    assert wkeys.robot_of(f"world/frame/{segment}") is None


def test_plain_ids_are_read() -> None:
    assert wkeys.robot_of("world/cmd/0") == 0
    assert wkeys.robot_of("world/frame/12") == 12
    assert wkeys.robot_of("world/other/1") is None


def test_the_router_discards_oversized_messages_as_every_session_does() -> None:
    config = router_config(["tcp/127.0.0.1:7447"])
    assert int(config.get_json("transport/link/rx/max_message_size")) == RX_MAX_MESSAGE
