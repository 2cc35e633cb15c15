"""A robot's trace: every input its executor took and every message it sent, as plain records.

The transition channel of a robot's recording (:mod:`swarmrt.runtime.recording`) says where the
FSM went; it does not say why.  To check a run against the model (:mod:`swarmrt.runtime.conform`)
the recording also needs what drove the :class:`swarmrt.core.executor.Executor`: each input, in
the robot's order, on the channel :data:`TRACE_TOPIC`.  Each record has a ``kind``:

* ``run`` -- first, written by the robot process: the spec file (path and SHA-256), the swarm's
  size, the consensus variant, the robot's id and its incarnation;
* ``start`` -- the node resumed: the durable record it loaded (None on a first boot), its
  restart count and its sealing epoch;
* ``fire``, ``send_plain``, ``receive``, ``path``, ``release`` -- the robot's own work;
* ``deliver`` -- a consensus message given to the core: who sent it, under which epoch and seq
  (the frame's identity), which copy of it (an injected duplicate is copy 1 and up), and the message;
* ``timer``, ``peer`` -- a timer of the core fired; the failure detector's word on a peer;
* ``send`` -- a frame the robot sealed for a consensus or plain message: its seq and content.

Every record carries ``wall_ns``.  An input's record precedes, in the file, the transitions and
sends it caused, so the file order is the robot's order.  The recording of a robot from before
this channel existed has none: it is read as it was, and cannot be checked.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

from swarmrt.core.consensus import Durable, Kind, Msg

__all__ = [
    "TRACE_SCHEMA",
    "TRACE_TOPIC",
    "durable_from_obj",
    "durable_to_obj",
    "hashable",
    "msg_from_obj",
    "msg_to_obj",
    "plain",
]

TRACE_TOPIC = "/robot/trace"
TRACE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "swarmrt.Trace",
    "description": "One input a robot's executor took, or one message it sent (swarmrt.runtime.trace).",
    "type": "object",
    "properties": {
        "kind": {
            "type": "string",
            "description": "run, start, fire, send_plain, receive, path, release, deliver, timer, peer or send",
        },
        "wall_ns": {"type": "integer", "description": "wall-clock time of the record, ns since the epoch"},
    },
    "required": ["kind", "wall_ns"],
    "additionalProperties": True,
}


def plain(v: Any) -> Any:
    """``v`` as JSON keeps it: tuples become lists (so a value and its recorded form compare equal)."""
    if isinstance(v, list | tuple):
        return [plain(x) for x in v]
    return v


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list | tuple) else v


def hashable(v: Any) -> Hashable:
    """A recorded value back as the executor holds it: lists become tuples."""
    return _tuples(v)  # type: ignore[no-any-return]


def msg_to_obj(msg: Msg) -> dict[str, Any]:
    """A consensus message as plain data."""
    return {
        "kind": msg.kind.name,
        "src": msg.src,
        "dst": msg.dst,
        "round": msg.round,
        "ballot": list(msg.ballot),
        "master": msg.master,
        "path": plain(msg.path),
        "extra_ballot": list(msg.extra_ballot),
        "last_round": msg.last_round,
        "last_master": msg.last_master,
        "restarted": msg.restarted,
    }


def msg_from_obj(obj: Any) -> Msg:
    """Inverse of :func:`msg_to_obj`; raises ValueError on anything else."""
    try:
        ballot, extra = obj["ballot"], obj["extra_ballot"]
        return Msg(
            Kind[str(obj["kind"])],
            int(obj["src"]),
            int(obj["dst"]),
            int(obj["round"]),
            (int(ballot[0]), int(ballot[1])),
            int(obj["master"]),
            hashable(obj["path"]),
            (int(extra[0]), int(extra[1])),
            int(obj["last_round"]),
            int(obj["last_master"]),
            bool(obj["restarted"]),
        )
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise ValueError(f"not a consensus message: {e!r}") from None


def durable_to_obj(d: Durable) -> dict[str, Any]:
    """The consensus core's durable record as plain data."""
    return {
        "round": d.round,
        "promised": list(d.promised) if d.promised else None,
        "accepted": [list(d.accepted[0]), d.accepted[1]] if d.accepted else None,
        "led": d.led,
        "path": plain(d.path),
    }


def durable_from_obj(obj: Any) -> Durable:
    """Inverse of :func:`durable_to_obj`; raises ValueError on anything else."""
    try:
        promised, accepted = obj["promised"], obj["accepted"]
        return Durable(
            round=int(obj["round"]),
            promised=(int(promised[0]), int(promised[1])) if promised is not None else None,
            accepted=((int(accepted[0][0]), int(accepted[0][1])), int(accepted[1])) if accepted is not None else None,
            led=int(obj["led"]),
            path=hashable(obj["path"]),
        )
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise ValueError(f"not a durable record: {e!r}") from None
