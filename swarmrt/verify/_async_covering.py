"""The covering search's view of a pooled state: the pools, and the crashes left, as bits.

A pooled state is split (:meth:`_PoolBits.split`) into what the covering search of
:mod:`swarmrt.verify.covering` compares exactly and a set of bits that only ever
helps: one bit per (link, message) the system has met, and one per crash a robot
may still perform.  :meth:`_PoolBits.with_pools` puts the bits back into links.
"""

from __future__ import annotations

from typing import Any

from swarmrt.core.consensus import Msg
from swarmrt.core.executor import ChanMsg
from swarmrt.verify._async_base import _AsyncBase
from swarmrt.verify._async_state import Budget, GState, Message, _sorted

__all__ = ["LINKS_CACHED"]

LINKS_CACHED = 1_000_000  # links whose messages' bits are kept (likewise)


class _PoolBits(_AsyncBase):
    """The bit encoding of pools and crashes left, with its caches."""

    _bit: dict[tuple[int, Message | tuple[int, int]], int]
    _messages: list[tuple[int, Message | tuple[int, int]]]
    _link_bits: dict[tuple[int, tuple[Message, ...]], int]
    _spare: dict[tuple[Budget, ...], tuple[tuple[Budget, ...], int]]

    def split(self, g: GState) -> tuple[tuple[Any, ...], int]:
        """With pools (for :func:`~.covering.explore_covering`): the state without its pools, and the pools.

        The pooled semantics is monotone: a state whose pools hold more messages has
        every run of one with fewer, and the verdicts read no pool.  So does a state
        whose robots have more crashes left: a crash a robot may still do is one it
        may also never do, and a robot that may still crash prunes nothing it
        ignores, so its pools only hold more.  The rest is the state's fields but
        ``links``, with the crashes left out; the pools are a set of bits, one per
        (link, message) this system has met, and one per crash left (n crashes as n
        bits, so that fewer is a subset).  See :mod:`swarmrt.verify.covering`.
        """
        bits = 0
        masks = self._link_bits
        for at, link in enumerate(g.links):
            if link:
                mask = masks.get((at, link))
                if mask is None:
                    mask = self._bits_of(at, link)
                bits |= mask
        local = g.local
        if local:
            spare = self._spare.get(local)
            if spare is None:
                spare = self._spare_bits(local)
            local, more = spare
            bits |= more
        return (g.robots, g.cut, g.crashes, g.partitions, g.ghost, g.bad, g.limit, local), bits

    def _spare_bits(self, local: tuple[Budget, ...]) -> tuple[tuple[Budget, ...], int]:
        """The budgets without their crashes left, and those as bits."""
        if len(self._spare) >= LINKS_CACHED:
            self._spare.clear()
        bits = 0
        for i, budget in enumerate(local):
            for unit in range(budget.crashes):
                token = (-1, (i, unit))
                bit = self._bit.get(token)
                if bit is None:
                    bit = self._bit[token] = len(self._messages)
                    self._messages.append(token)
                bits |= 1 << bit
        rest = tuple(b._replace(crashes=0) for b in local)
        self._spare[local] = (rest, bits)
        return rest, bits

    def _bits_of(self, at: int, link: tuple[Message, ...]) -> int:
        if len(self._link_bits) >= LINKS_CACHED:
            self._link_bits.clear()
        mask = 0
        for m in link:
            bit = self._bit.get((at, m))
            if bit is None:
                bit = self._bit[(at, m)] = len(self._messages)
                self._messages.append((at, m))
            mask |= 1 << bit
        self._link_bits[(at, link)] = mask
        return mask

    def with_pools(self, g: GState, pools: int) -> GState:
        """``g`` with the messages of ``pools`` in its links (the closure of :mod:`swarmrt.verify.covering`).

        Its crashes left stay: the closure takes steps that only add to the pools, and no
        step adds a crash to a budget.
        """
        links: list[list[Message]] = [[] for _ in g.links]
        while pools:
            low = pools & -pools
            at, m = self._messages[low.bit_length() - 1]
            if at >= 0:
                assert isinstance(m, Msg | ChanMsg)
                links[at].append(m)
            pools ^= low
        return g._replace(links=tuple(_sorted(tuple(link)) for link in links))
