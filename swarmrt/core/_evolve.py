"""``replace`` for the consensus core's frozen dataclasses, without :func:`dataclasses.replace`'s cost.

:func:`dataclasses.replace` reads every field by name and calls ``__init__`` with all of them:
about 10 microseconds for :class:`swarmrt.core.consensus.Core` against 2 for this, and a step
replaces a core once or twice (some 72,000 times in 30 s of a swarm of 100, where this gained
4-9 % of the simulator's CPU time in three runs against ``dataclasses.replace``).  The core's dataclasses are
frozen, have no ``__post_init__``, no ``InitVar`` and no field outside ``__init__``, so a copy of
the instance's ``__dict__`` with the changes written over it is the same object ``replace`` would
build (tests/test_evolve.py checks it field for field).  Unknown field names are refused, as
``replace`` refuses them; the modules that import this import :func:`dataclasses.replace` for
mypy instead, so their calls keep its field and type checks.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

__all__ = ["replace"]

T = TypeVar("T")

_FIELDS: dict[type, frozenset[str]] = {}


def _fields_of(cls: type) -> frozenset[str]:
    names = _FIELDS.get(cls)
    if names is None:
        if not dataclasses.is_dataclass(cls) or not cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
            raise TypeError(f"{cls.__name__} is not a frozen dataclass")
        if hasattr(cls, "__post_init__") or hasattr(cls, "__slots__"):
            raise TypeError(f"{cls.__name__} has a __post_init__ or slots: use dataclasses.replace")
        fields = dataclasses.fields(cls)
        if any(not f.init for f in fields):
            raise TypeError(f"{cls.__name__} has a field outside __init__: use dataclasses.replace")
        names = _FIELDS[cls] = frozenset(f.name for f in fields)
    return names


def replace(obj: T, /, **changes: Any) -> T:
    """A copy of the frozen dataclass instance ``obj`` with ``changes``: what :func:`dataclasses.replace` returns."""
    cls = type(obj)
    if not changes.keys() <= _fields_of(cls):
        bad = sorted(set(changes) - _fields_of(cls))
        raise TypeError(f"{cls.__name__} has no field {', '.join(bad)}")
    new = object.__new__(cls)
    state = new.__dict__
    state.update(obj.__dict__)
    state.update(changes)
    return new
