"""The deliberately broken consensus protocols, beside the correct one, to show that the checker catches them.

:class:`~swarmrt.core.consensus.Core` runs the protocol; at the few points where a broken
variant (:class:`~swarmrt.core.consensus.Variant`) deviates, it asks its variant's
:class:`Rules`.  :class:`Rules` itself is the correct protocol's choice at each point, and
each broken variant is a subclass that overrides only where it deviates:

* ``ack-twice`` (:class:`AckTwice`) -- ack every ``SYNC`` and ``ACCEPT`` as if it were the
  first of the round, refusing none and reporting no accepted value: two masters get acks;
* ``amnesia`` (:class:`Amnesia`) -- forget promises and accepts on restart;
* ``ignore-accepted`` (:class:`IgnoreAccepted`) -- always propose yourself, ignoring the
  values accepted so far;
* ``minority`` (:class:`Minority`) -- decide on half the swarm instead of a majority.

Nothing here imports the consensus module: the rules see only the values they choose between.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    from swarmrt.core._consensus_values import Ballot, Durable

__all__ = ["RULES", "AckTwice", "Amnesia", "IgnoreAccepted", "Minority", "Rules"]


class Rules:
    """The correct protocol's choice at each point where a broken variant deviates."""

    variant: ClassVar[str] = "correct"  # the value of the Variant these rules are

    def kept(self, durable: Durable) -> Durable:
        """What a restarted robot keeps of its durable record ``durable``: all of it."""
        return durable

    def quorum(self, k: int, majority: int) -> int:
        """How many votes (its own included) a candidate of a swarm of ``k`` needs: a ``majority``."""
        return majority

    def refuses(self, promised: Ballot, ballot: Ballot) -> bool:
        """Does an acceptor that ``promised`` a ballot in the round refuse (``NACK``) ``SYNC``/``ACCEPT`` of ``ballot``?

        Only a lower ballot: one equal to the promise is a retransmission, answered again.
        """
        return ballot < promised

    def reported(self, accepted: tuple[Ballot, int] | None) -> tuple[Ballot, int] | None:
        """What an ``ACK`` reports of the value its sender ``accepted`` in the round: that value."""
        return accepted

    def proposal(self, best: tuple[Ballot, int] | None, me: int) -> int:
        """The master a candidate ``me`` proposes: the one accepted under the ``best`` ballot acked, else itself."""
        return best[1] if best is not None else me


class AckTwice(Rules):
    """Ack every ``SYNC`` and ``ACCEPT`` as if it were the first of the round: two masters get acks."""

    variant: ClassVar[str] = "ack-twice"

    def refuses(self, promised: Ballot, ballot: Ballot) -> bool:
        """Never: a lower ballot is acked too."""
        return False

    def reported(self, accepted: tuple[Ballot, int] | None) -> tuple[Ballot, int] | None:
        """Nothing: the ``ACK`` says no value was accepted."""
        return None


class Amnesia(Rules):
    """Forget promises and accepts on restart: a robot may promise twice, and two masters be elected."""

    variant: ClassVar[str] = "amnesia"

    def kept(self, durable: Durable) -> Durable:
        """The round, and the last round led with its path; no promise, no accepted value."""
        return replace(durable, promised=None, accepted=None)


class IgnoreAccepted(Rules):
    """Always propose yourself, ignoring the values accepted so far."""

    variant: ClassVar[str] = "ignore-accepted"

    def proposal(self, best: tuple[Ballot, int] | None, me: int) -> int:
        """The candidate itself, whatever was accepted."""
        return me


class Minority(Rules):
    """Decide on half the swarm instead of a majority: two disjoint halves elect two masters."""

    variant: ClassVar[str] = "minority"

    def quorum(self, k: int, majority: int) -> int:
        """Half of ``k`` (a majority when ``k`` is 2 or less)."""
        return k // 2 if k > 2 else majority


# Every variant's rules, by the value of its Variant.
RULES: dict[str, Rules] = {r.variant: r for r in (Rules(), AckTwice(), Amnesia(), IgnoreAccepted(), Minority())}
