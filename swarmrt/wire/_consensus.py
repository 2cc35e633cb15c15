"""Consensus messages in envelopes: the body of a :class:`~swarmrt.core.consensus.Msg`, and the message back."""

from __future__ import annotations

from typing import Any

from swarmrt.core.consensus import Kind, Msg
from swarmrt.wire._envelope import CONSENSUS_KINDS, Envelope

__all__ = [
    "consensus_body",
    "to_consensus",
]


def consensus_body(msg: Msg) -> dict[str, Any]:
    """The body of a consensus message (its kind, round and ids go in the envelope)."""
    return {
        "ballot": tuple(msg.ballot),
        "master": msg.master,
        "path": msg.path,
        "extra_ballot": tuple(msg.extra_ballot),
        "last_round": msg.last_round,
        "last_master": msg.last_master,
        "restarted": msg.restarted,
    }


# an envelope's kind -> the kind of the consensus message it carries (the same member, for a consensus kind)
_TO_KIND: dict[Kind, Kind] = {k: k for k in CONSENSUS_KINDS}


def to_consensus(env: Envelope) -> Msg:
    """The :class:`swarmrt.core.consensus.Msg` an envelope of a consensus kind carries."""
    kind = _TO_KIND.get(env.kind)
    if kind is None:
        raise ValueError(f"a {env.kind.name} envelope carries no consensus message")
    b = env.body
    ballot, extra = b["ballot"], b["extra_ballot"]
    return Msg(
        kind,
        env.sender,
        env.receiver,
        env.round,
        (ballot[0], ballot[1]),
        b["master"],
        b["path"],
        (extra[0], extra[1]),
        b["last_round"],
        b["last_master"],
        b["restarted"],
    )
