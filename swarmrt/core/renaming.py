"""Renaming by a symmetry of the swarm: rounds shifted down, robot ids rotated on the ring.

Round r's priority queue starts at robot ``r mod k``, so shifting every round by ``s`` and
rotating every robot id by ``s mod k`` maps runs of the swarm to runs of the swarm.  The
async checker (:mod:`swarmrt.verify.asyncsem`) stores one state per such class.  Every
type that carries robot ids or rounds renames itself with a :class:`Renaming` (a
``renamed`` method beside its fields), and a table beside it says what each field holds
(:data:`ROLES`), so that a test can walk the fields and a new one cannot be forgotten.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

__all__ = ["ROLES", "Renaming"]

# What a field holds, for the tables beside the types (``*_FIELDS``):
ROLES = {
    "robot": "a robot id (negative: none), rotated",
    "robots": "a set of robot ids, each rotated",
    "round": "a round number, shifted",
    "record": "a round a record points back to (negative: none), shifted and clamped at none",
    "path": "a path: a robot id when it is an int (the checker's stand-in paths), else kept",
    "nested": "a value of a type that renames itself",
    "composite": "a tuple of the above, renamed part by part in the type's renamed()",
    "kept": "the same in every renamed state (no id and no round in it, or a relative one)",
}


@dataclass(frozen=True, slots=True)
class Renaming:
    """Shift rounds down by ``shift`` and rotate robot ids by ``rot`` on a ring of ``k``."""

    shift: int
    rot: int
    k: int

    def robot(self, i: int) -> int:
        """A robot id rotated on the ring; a negative id (none) stays as it is."""
        return i if i < 0 else (i - self.rot) % self.k

    def robots(self, ids: frozenset[int]) -> frozenset[int]:
        """A set of robot ids, each rotated."""
        return frozenset(self.robot(i) for i in ids)

    def round(self, r: int) -> int:
        """A round number, shifted down by ``shift``."""
        return r - self.shift

    def record(self, r: int) -> int:
        """A round a record points back to, shifted and clamped at -1 (no record); none (negative) is kept."""
        return max(r - self.shift, -1) if r >= 0 else r

    def path(self, p: Hashable) -> Hashable:
        """A path: the checker's stand-in paths are robot ids and rotate; real paths are kept."""
        return self.robot(p) if isinstance(p, int) else p
