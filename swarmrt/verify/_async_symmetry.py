"""Symmetry: rounds shifted so the oldest in play is 0, and robot ids rotated with them.

Round r's queue starts at robot r mod k, so shifting every round by one and renaming
robot i as i-1 is an exact symmetry, the rotation of the ring; each value renames
itself (:mod:`swarmrt.core.renaming`).  :meth:`_Symmetry.canonical` takes a state to its
normal form; :func:`_renamed` and :func:`rename_step` apply a renaming to a state and a
step (a counterexample is replayed in the robots' own ids with them).
"""

from __future__ import annotations

from dataclasses import replace

from swarmrt.core.consensus import Durable, Msg
from swarmrt.core.executor import ChanMsg
from swarmrt.core.renaming import Renaming
from swarmrt.verify._async_base import _AsyncBase
from swarmrt.verify._async_state import AsyncStep, Budget, Down, GState, Message, Slot, _sorted

__all__ = ["rename_step"]


class _Symmetry(_AsyncBase):
    """The normal form of a state under the round shift and the ring's rotation."""

    def canonical(self, g: GState) -> tuple[GState | None, int]:
        """Shift rounds so the oldest in play is 0 (and rotate ids with it); None past max_lag.

        Returns the normal form and the shift applied (ids rotate by shift mod k).
        """
        low, top = -1, -1  # the oldest round of a robot, and the newest of a live one
        for slot in g.robots:
            if isinstance(slot, Down):
                r = slot.durable.round
            elif slot.core is None:
                r = 0
            else:
                r = slot.core.round
                top = max(top, r)
            low = r if low < 0 else min(low, r)
        if top < 0:
            return g, 0  # no consensus: nothing carries a round
        if low == 0:  # the common case: nothing to shift, and no ghost round below 0
            return (None, 0) if top > self.options.max_lag else (g, 0)
        # Every round of a normal form is >= 0 and a step makes no round below one it read,
        # so only when every robot is past round 0 may a message hold the oldest round.
        low = _oldest(g.links, low)
        if top - low > self.options.max_lag:
            return None, 0
        k = self.k
        ghost = tuple(x for x in g.ghost if x[0] >= low)
        if ghost != g.ghost:
            g = g._replace(ghost=ghost)
        shift = low if self.options.symmetry else low - low % k
        if shift == 0:
            return g, 0
        return _renamed(g, shift, shift % k, k, self.options.reorder), shift


def _oldest(links: tuple[tuple[Message, ...], ...], low: int) -> int:
    """The oldest round among ``low`` and the messages' (none is below 0: stop at the first 0)."""
    for link in links:
        for m in link:
            if isinstance(m, Msg) and m.round < low:
                low = m.round
                if low == 0:
                    return 0
    return low


def _renamed(g: GState, shift: int, rot: int, k: int, unordered: bool = False) -> GState:
    """``g`` renamed by the symmetry (``shift``, ``rot``): each value renames itself (:mod:`swarmrt.core.renaming`)."""
    rn = Renaming(shift, rot, k)
    robots: list[Slot] = [Down(Durable())] * k
    for i, s in enumerate(g.robots):
        j = rn.robot(i)
        if isinstance(s, Down):
            robots[j] = Down(s.durable.renamed(rn))
        else:
            robots[j] = s if s.core is None else s._replace(core=s.core.renamed(rn))
    links: list[tuple[Message, ...]] = [()] * (k * k)
    for a in range(k):
        for b in range(k):
            link = g.links[a * k + b]
            if link:
                moved = tuple(m.renamed(rn) for m in link)
                links[rn.robot(a) * k + rn.robot(b)] = _sorted(moved) if unordered else moved
    cut = 0
    if g.cut:
        side = [i for i in range(k) if (g.cut >> i) & 1]
        cut = sum(1 << rn.robot(i) for i in side)
        if not cut & 1:
            cut = ((1 << k) - 1) ^ cut
    ghost = tuple(sorted((r - shift, rn.robot(m)) for r, m in g.ghost if r - shift >= 0))
    limit = g.limit - shift if g.limit >= 0 else g.limit
    local = g.local
    if local and rot:
        turned: list[Budget] = list(local)
        for i, budget in enumerate(local):
            noticed = [0] * k
            for peer in range(k):
                noticed[rn.robot(peer)] = budget.noticed[peer]
            turned[rn.robot(i)] = budget._replace(noticed=tuple(noticed))
        local = tuple(turned)
    return GState(tuple(robots), tuple(links), cut, g.crashes, g.partitions, ghost, g.bad, limit, local)


def rename_step(step: AsyncStep, shift: int, rot: int, k: int) -> AsyncStep:
    """The same step, seen in a state whose rounds were shifted and ids rotated."""
    rn = Renaming(shift, rot, k)
    detail = step.detail
    if isinstance(detail, Msg | ChanMsg):
        detail = detail.renamed(rn)
    elif isinstance(detail, tuple) and detail and isinstance(detail[0], ChanMsg):
        detail = (detail[0].renamed(rn), detail[1])
    elif step.kind in ("partition", "heal") and isinstance(detail, int):
        detail = sum(1 << rn.robot(i) for i in range(k) if (detail >> i) & 1)
    moved = tuple((rn.robot(i), replace(m, round=m.round - shift if m.round >= 0 else m.round)) for i, m in step.moved)
    return step._replace(robot=rn.robot(step.robot), other=rn.robot(step.other), detail=detail, moved=moved)
