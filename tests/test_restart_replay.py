"""A restart does not reopen the replay windows, and keeps what the checker's crash model keeps.

The runtime side on the in-memory bus and a virtual clock; ``tests/test_e2e_restart.py`` makes the
same claims against real robot processes over Zenoh.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from robots.process import FileStore
from swarmrt.core.consensus import Durable, Kind
from swarmrt.core.executor import Executor
from swarmrt.core.hlc import Hlc
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import MemoryTransport, keys
from swarmrt.runtime.durable import MemoryStore, Saved, next_epoch
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.localswarm import LocalSwarm
from swarmrt.verify.asyncsem import AsyncOptions, AsyncSystem, Down
from swarmrt.wire import BROADCAST, Opener, Rejected, Sealer, generate_key

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
CORRECTED = load_spec(SPECS / "paper_corrected.yaml")
KEY = generate_key(random.Random(5))
SWARM = "replay"
PLAIN = {"channel": "c", "data": None}


def frames(sender: int, walls: list[int], epoch: int = 7) -> list[bytes]:
    s = Sealer(KEY, SWARM, sender, epoch)
    return [s.seal(BROADCAST, Kind.PLAIN, 0, Hlc(w, 0), PLAIN) for w in walls]


class Horizon:
    """A receiver's durable record, reduced to its horizon: what survives its crash."""

    def __init__(self) -> None:
        self.saved = 0
        self.saves: list[int] = []
        self.fail = False

    def reserve(self, h: int) -> None:
        if self.fail:
            raise OSError("disk full")
        self.saves.append(h)
        self.saved = h

    def opener(self, boot_ns: int = 0, lease_ns: int = 500) -> Opener:
        o = Opener(KEY, SWARM, 3)
        o.resume(max(self.saved, boot_ns), self.saved, lease_ns, self.reserve)
        return o


def test_a_new_incarnation_refuses_every_frame_an_earlier_one_accepted() -> None:
    rng = random.Random(3)
    disk = Horizon()
    first = disk.opener()
    sent = {s: frames(s, sorted(rng.randrange(1000, 9000) for _ in range(60))) for s in (0, 2)}
    accepted = []
    for s in (0, 2):
        for f in sent[s]:
            first.open(f)
            accepted.append(f)
    again = disk.opener()  # the restart: fresh windows, the durable horizon
    for f in accepted:
        with pytest.raises(Rejected) as e:
            again.open(f)
        assert e.value.reason == "replay"
        assert "before this incarnation's floor" in e.value.detail
    assert again.rejected["replay"] == len(accepted)
    assert again.accepted == 0
    # a frame stamped past the horizon (sent after the restart) is accepted, in the old epoch or a new one
    h = disk.saved
    assert again.open(frames(0, [h])[0]).hlc.wall == h
    assert again.open(frames(2, [h + 1], epoch=8)[0]).sender == 2
    assert disk.saved == h + 500  # the first moved the horizon past itself before it counted


def test_the_horizon_is_durable_before_a_frame_counts_as_accepted_and_costs_a_write_per_lease() -> None:
    disk = Horizon()
    o = disk.opener(lease_ns=500)
    for f in frames(0, list(range(1000, 3000, 10))):  # 2000 ns of stamps, 200 frames
        o.open(f)
    assert o.accepted == 200
    assert len(disk.saves) == 4
    assert disk.saves == sorted(disk.saves)  # one per 500 ns of stamps
    assert disk.saved > 2990
    disk.fail = True
    late = frames(1, [disk.saved + 5])[0]
    with pytest.raises(OSError):
        o.open(late)
    assert o.accepted == 200  # not accepted: a later incarnation could not refuse it
    disk.fail = False
    assert o.open(late).sender == 1  # and not recorded as seen either


def test_the_floor_may_not_be_below_the_durable_horizon() -> None:
    with pytest.raises(ValueError, match="below the durable horizon"):
        Opener(KEY, SWARM, 3).resume(5, 6, 1, lambda h: None)


def test_a_restarted_robot_rejects_replays_of_what_was_sent_to_it_before_its_crash() -> None:
    s = LocalSwarm(CORRECTED, load_profile("physical", CORRECTED), seed=2)
    s.start()
    tap = MemoryTransport(s.bus, s.swarm)
    reader = Opener(s.key, s.swarm, s.k)
    captured: list[tuple[str, bytes]] = []

    def capture(key: str, payload: bytes) -> None:
        if s.clock.now() < 19.5 and reader.open(payload).sender != 1:
            captured.append((key, payload))

    tap.subscribe(keys.msg(1), capture)
    tap.subscribe(keys.BCAST, capture)
    s.at(20.0, lambda: s.crash(1))

    def restart() -> None:
        s.boot(1)

    s.at(21.5, restart)
    s.run_for(23.0)
    assert len(captured) >= 5, "too little traffic to robot 1 before its crash"
    # some were stamped less than the skew bound before the new boot: only the durable horizon refuses those
    boot_floor = s.clock.wall_ns() - round((23.0 - 21.5) * 1e9) - 5_000_000_000
    assert any(Opener(s.key, s.swarm, s.k).open(f).hlc.wall >= boot_floor for _, f in captured)
    node = s.nodes[1]
    assert node is not None
    assert node.restarts == 1
    rejected = node.opener.rejected["replay"]
    for key, payload in captured:
        tap.publish(key, payload)
    s.run_for(2.0)
    assert node.opener.rejected["replay"] - rejected == len(captured)
    assert s.nodes[0] is not None
    assert s.nodes[0].opener.rejected["replay"] >= len(captured) - len([k for k, _ in captured if k == keys.msg(1)])
    summary = s.finish()
    assert summary["consensus_disagreements"] == 0
    assert summary["illegal_meta_states"] == 0
    assert summary["rejoins"] == 1


def test_the_epoch_grows_across_restarts_even_when_the_clock_steps_back() -> None:
    assert next_epoch(None, 100) == 100
    assert next_epoch(Saved(Durable(), 0, epoch=500), 100) == 501
    assert next_epoch(Saved(Durable(), 0, epoch=50), 100) == 100
    s = LocalSwarm(CORRECTED, load_profile("simulation", CORRECTED), robots=2, seed=1)
    s.stores[0].saved = Saved(Durable(), 0, epoch=10**9)
    with pytest.raises(ValueError, match="epoch 1 is not above the last incarnation's 1000000000"):
        s.boot(0)


def test_the_durable_file_keeps_epoch_and_horizon_and_reads_records_without_them(tmp_path: Path) -> None:
    store = FileStore(tmp_path / "r.durable")
    want = Saved(Durable(round=3, promised=(3, 1), led=2), 4, epoch=17, horizon_ns=1_700_000_000_123_456_789)
    store.save(want)
    store.close()
    assert FileStore(tmp_path / "r.durable").load() == want
    from swarmrt.runtime.durable import saved_from_obj, saved_to_obj

    old = {k: v for k, v in saved_to_obj(want).items() if k not in ("epoch", "horizon_ns")}
    assert saved_from_obj(old) == Saved(want.durable, 4)


# ------------------------------------------------------------------ the crash model


def test_a_crash_keeps_the_same_record_in_the_checker_and_in_the_runtime() -> None:
    """The checker's crash keeps ``core.durable``; the runtime's store holds it at every instant."""
    system = AsyncSystem(CORRECTED, 2, AsyncOptions(rounds=1, crash=1, symmetry=False))
    start = system.initial_state()
    seen, todo, crashes = {start}, [start], 0
    while todo and len(seen) < 5000:
        g = todo.pop()
        for step, nxt in system.successors(g):
            if step.kind == "crash":
                slot = g.robots[step.robot]
                assert not isinstance(slot, Down)
                assert slot.core is not None
                assert nxt.robots[step.robot] == Down(slot.core.durable)
                crashes += slot.core.durable.promised is not None  # a crash with something to keep
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    assert crashes >= 10

    # the runtime: what the store holds is the core's durable record, whenever a crash may strike
    s = LocalSwarm(CORRECTED, load_profile("physical", CORRECTED), seed=5)
    s.start()
    promised = 0
    for _ in range(400):
        s.run_for(0.05)
        for i, node in enumerate(s.nodes):
            assert node is not None
            assert node.robot.core is not None
            saved = s.stores[i].saved
            assert saved is not None, (i, s.clock.now())
            assert saved.durable == node.robot.core.durable, (i, s.clock.now())
            assert saved.restarts == node.restarts
            assert saved.epoch == node.sealer.epoch
            promised += saved.durable.promised is not None
    assert promised > 0

    # and a restart from it is the checker's restart: the executor's, from that record alone
    ex = Executor(CORRECTED, s.k)
    record = s.stores[1].saved
    assert record is not None
    lone = LocalSwarm(CORRECTED, load_profile("physical", CORRECTED), seed=5)
    lone.stores[1] = MemoryStore()
    lone.stores[1].saved = record
    lone.epochs[1] = record.epoch  # the next boot seals under the one above it
    node = lone.boot(1)
    assert node.robot == ex.restart(1, record.durable)[0]
