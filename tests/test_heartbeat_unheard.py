"""A heartbeat no one listens to is not built, and nothing else changes: the same seqs, stamps and records.

In the simulator the robots trust tokens alone (no presence timeout), so nothing subscribes to
their heartbeats; building one names every peer's link, which at k robots cost O(k) per robot per
second for nothing.  A listener on the heartbeats' keys must see every beat, and a run with one
must be the run without it.
"""

from __future__ import annotations

from swarmrt.core.consensus import Kind
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import MemoryTransport, keys
from swarmrt.lab.designs import PAPER_CORRECTED
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.localswarm import LocalSwarm
from swarmrt.wire import Opener

SPEC = load_spec(PAPER_CORRECTED)


def run(listen: bool) -> tuple[list[dict[str, object]], list[tuple[int, int]]]:
    s = LocalSwarm(SPEC, load_profile("physical", SPEC), robots=4, seed=3)
    beats: list[tuple[int, int]] = []
    if listen:
        opener = Opener(s.key, s.swarm, s.k)

        def beat(key: str, payload: bytes) -> None:
            env = opener.open(payload)
            assert env.kind is Kind.STATS
            beats.append((env.sender, env.seq))

        MemoryTransport(s.bus, s.swarm).subscribe(keys.ALL_STATS, beat)
    s.start()
    s.run_for(6.0)
    return s.records, beats


def test_an_unheard_heartbeat_changes_nothing_but_its_cost() -> None:
    quiet, none = run(listen=False)
    heard, beats = run(listen=True)
    assert none == []
    assert quiet == heard  # every transition: its seq, its HLC stamp, its step
    assert len(beats) >= 4 * 5  # about one a second from each robot
    for robot in range(4):  # the beats took seqs that no transition of the quiet run took: it skipped them
        seqs = {int(r["seq"]) for r in quiet if r["robot"] == robot}
        mine = [q for r, q in beats if r == robot]
        assert mine
        assert not seqs & set(mine)
