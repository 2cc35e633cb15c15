"""The consensus core's fast ``replace`` builds what :func:`dataclasses.replace` builds, and refuses what it refuses."""

from __future__ import annotations

import dataclasses
import random

import pytest

from swarmrt.core._evolve import replace
from swarmrt.core.consensus import Core, Durable, Phase


def cores(n: int) -> list[Core]:
    rng = random.Random(5)
    out = []
    for _ in range(n):
        durable = Durable(promised=(rng.randrange(4), rng.randrange(3)), accepted=None)
        out.append(
            Core(
                me=rng.randrange(3),
                k=3,
                durable=durable,
                round=rng.randrange(5),
                phase=rng.choice(list(Phase)),
                votes=frozenset(rng.sample(range(3), rng.randrange(4))),
                down=frozenset(rng.sample(range(3), rng.randrange(2))),
            )
        )
    return out


def test_the_same_object_as_dataclasses_replace() -> None:
    rng = random.Random(6)
    for core in cores(50):
        changes = rng.choice(
            [
                {},
                {"phase": Phase.IDLE},
                {"votes": core.votes | {2}, "best": None},
                {"round": core.round + 1, "candidate": True, "ballot": (1, 2)},
                {"durable": dataclasses.replace(core.durable, promised=(9, 9))},
            ]
        )
        fast, slow = replace(core, **changes), dataclasses.replace(core, **changes)
        assert type(fast) is Core
        assert fast == slow
        assert hash(fast) == hash(slow)
        assert {f.name: getattr(fast, f.name) for f in dataclasses.fields(Core)} == {
            f.name: getattr(slow, f.name) for f in dataclasses.fields(Core)
        }
        assert fast.variant is slow.variant
        assert fast.hold == slow.hold
        assert fast.__dict__ == slow.__dict__
    d = Durable()
    assert replace(d, promised=(1, 1)) == dataclasses.replace(d, promised=(1, 1))


def test_what_it_refuses() -> None:
    core = cores(1)[0]
    with pytest.raises(TypeError, match="no field nonsense"):
        replace(core, nonsense=1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        replace(core, round=2).round = 3  # type: ignore[misc]

    @dataclasses.dataclass
    class Loose:
        x: int = 0

    @dataclasses.dataclass(frozen=True)
    class Checked:
        x: int = 0

        def __post_init__(self) -> None:
            pass

    for obj in (Loose(), Checked()):
        with pytest.raises(TypeError, match=r"use dataclasses\.replace|not a frozen dataclass"):
            replace(obj, x=1)
