"""Symmetry renaming (:mod:`swarmrt.core.renaming`): every field of every renamed type is accounted for.

The async checker stores one state per class of states equal up to a round shift and a ring
rotation of the ids.  A field holding an id or a round that its type's ``renamed()`` forgot
would merge states that are not symmetric, silently.  So each type has a table of what its
fields hold, and these tests walk the fields: a new field fails here until it is classified,
and each classified field is checked to be renamed as its role says.
"""

from __future__ import annotations

import dataclasses

import pytest

from swarmrt.core.consensus import CORE_FIELDS, DURABLE_FIELDS, MSG_FIELDS, Core, Durable, Kind, Msg, Phase
from swarmrt.core.executor import CHANMSG_FIELDS, ChanMsg
from swarmrt.core.renaming import ROLES, Renaming

RN = Renaming(shift=2, rot=2, k=5)


def _fields(tp: type) -> set[str]:
    if dataclasses.is_dataclass(tp):
        return {f.name for f in dataclasses.fields(tp)}
    return set(tp._fields)  # type: ignore[attr-defined]  # a NamedTuple


@pytest.mark.parametrize(
    ("tp", "table"),
    [(Msg, MSG_FIELDS), (Durable, DURABLE_FIELDS), (Core, CORE_FIELDS), (ChanMsg, CHANMSG_FIELDS)],
    ids=lambda x: getattr(x, "__name__", ""),
)
def test_every_field_has_a_role(tp: type, table: dict[str, str]) -> None:
    assert _fields(tp) == set(table), "classify the new field in the table beside the type"
    assert set(table.values()) <= set(ROLES)


def _check(before: object, after: object, table: dict[str, str]) -> None:
    for name, role in table.items():
        a, b = getattr(before, name), getattr(after, name)
        if role == "robot":
            assert b == RN.robot(a), name
        elif role == "robots":
            assert b == frozenset(RN.robot(i) for i in a), name
        elif role == "round":
            assert b == a - RN.shift, name
        elif role == "record":
            assert b == (max(a - RN.shift, -1) if a >= 0 else a), name
        elif role == "path":
            assert b == (RN.robot(a) if isinstance(a, int) else a), name
        elif role == "kept":
            assert b == a, name


def test_messages_are_renamed_field_by_field() -> None:
    m = Msg(Kind.STATUS, 1, 3, 7, (2, 1), master=4, path=3, extra_ballot=(1, 0), last_round=6, last_master=0)
    _check(m, m.renamed(RN), MSG_FIELDS)
    c = ChanMsg("path", 4, 0)
    _check(c, c.renamed(RN), CHANMSG_FIELDS)


def test_records_and_cores_are_renamed_field_by_field() -> None:
    d = Durable(round=5, promised=(1, 2), accepted=((1, 2), 3), led=4, path=("p", 1))
    rd = d.renamed(RN)
    _check(d, rd, DURABLE_FIELDS)
    assert rd.accepted == ((1, 2), RN.robot(3))
    core = Core(
        me=1, k=5, durable=d, round=6, phase=Phase.PREPARING, candidate=True, ballot=(1, 2),
        votes=frozenset({1, 3}), best=((1, 2), 4), proposal=2, master=0, waiting_on=3,
        down=frozenset({4}), last=(5, 2, 2), heard=frozenset({0, 2}),
    )  # fmt: skip
    rc = core.renamed(RN)
    _check(core, rc, CORE_FIELDS)
    assert rc.durable == rd
    assert rc.best == ((1, 2), RN.robot(4))
    assert rc.last == (3, RN.robot(2), RN.robot(2))


def test_the_identity_renaming_changes_nothing() -> None:
    same = Renaming(0, 0, 5)
    m = Msg(Kind.ACK, 0, 2, 3, master=1, path=4, last_round=2, last_master=1)
    assert m.renamed(same) == m
    d = Durable(round=3, accepted=((0, 1), 2), led=2, path=1)
    assert d.renamed(same) == d
