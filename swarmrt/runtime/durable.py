"""A robot's durable record: what survives a crash, and the store that keeps it.

:class:`Saved` is the record (the consensus core's :class:`swarmrt.core.consensus.Durable`, the
incarnation number, the sealing epoch and the replay horizon), a :class:`DurableStore` keeps it
(:class:`MemoryStore` here, :class:`robots.process.FileStore` in the robot process), and
:func:`saved_to_obj` / :func:`saved_from_obj` turn it into plain data and back.
:class:`swarmrt.runtime.node.RobotNode` saves it before the sends that rely on it and resumes
from it after a restart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from swarmrt.core.consensus import Durable

__all__ = [
    "DurableStore",
    "MemoryStore",
    "Saved",
    "next_epoch",
    "saved_from_obj",
    "saved_to_obj",
]


@dataclass(frozen=True)
class Saved:
    """What survives a crash: all a restarted robot knows of its earlier incarnations.

    * ``durable`` -- the consensus core's record (:class:`swarmrt.core.consensus.Durable`: round,
      promise, accepted ballot, the round it led and its path), saved at every ``Persist`` before
      the sends that rely on it.  It is exactly what the checker's crash model keeps
      (:mod:`swarmrt.verify.asyncsem`: a crashed robot is ``Down(durable)`` and restarts through
      :meth:`swarmrt.core.executor.Executor.restart` from it); everything else of the core, the FSM
      state, timers, mailboxes and faults in force is volatile, there and here.
    * ``restarts`` -- how many times it restarted (its incarnation number, on every transition).
    * ``epoch`` -- the epoch its frames were sealed under.  The next incarnation seals under a
      higher one (:func:`next_epoch`), so the peers' replay windows, which refuse an epoch below
      the highest seen, never refuse its frames as stale, even when the wall clock stepped back.
    * ``horizon_ns`` -- every frame the robot ever accepted was stamped (HLC wall) below it
      (:meth:`swarmrt.wire.Opener.resume`): the next incarnation refuses anything stamped
      below it as a replay, so a restart does not reopen the replay windows.

    The last two are below the checker's model, which takes the channels as authenticated and
    free of replays; they are what makes that assumption hold across a restart.  All four are as
    durable as the store makes them (:class:`robots.process.FileStore`: past a SIGKILL, and past a
    power loss with ``--fsync``).
    """

    durable: Durable
    restarts: int
    epoch: int = 0
    horizon_ns: int = 0


def next_epoch(saved: Saved | None, wall_ns: int) -> int:
    """The epoch of a new incarnation: its boot time, and above the last incarnation's in any case."""
    return wall_ns if saved is None else max(wall_ns, saved.epoch + 1)


class DurableStore(Protocol):
    """Where a robot keeps its :class:`Saved` record across a crash."""

    def load(self) -> Saved | None:
        """The last record saved, or None when there is none (a first boot)."""
        ...

    def save(self, saved: Saved) -> None:
        """Durably, before returning."""
        ...


class MemoryStore:
    """A :class:`DurableStore` in memory (simulator and tests): survives a node, not the process."""

    def __init__(self) -> None:
        self.saved: Saved | None = None

    def load(self) -> Saved | None:
        """The last record saved, or None."""
        return self.saved

    def save(self, saved: Saved) -> None:
        """Keep ``saved`` as the last record."""
        self.saved = saved


# ---------------------------------------------------------------------- the durable record as plain data


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list | tuple) else v


def saved_to_obj(saved: Saved) -> dict[str, Any]:
    """``saved`` as plain data (lists, ints, None), for a serialiser such as msgpack."""
    d = saved.durable
    return {
        "round": d.round,
        "promised": list(d.promised) if d.promised else None,
        "accepted": [list(d.accepted[0]), d.accepted[1]] if d.accepted else None,
        "led": d.led,
        "path": d.path,
        "restarts": saved.restarts,
        "epoch": saved.epoch,
        "horizon_ns": saved.horizon_ns,
    }


def saved_from_obj(obj: Any) -> Saved:
    """Inverse of :func:`saved_to_obj`; raises ValueError on anything else."""
    try:
        promised = obj["promised"]
        accepted = obj["accepted"]
        durable = Durable(
            round=int(obj["round"]),
            promised=(int(promised[0]), int(promised[1])) if promised is not None else None,
            accepted=((int(accepted[0][0]), int(accepted[0][1])), int(accepted[1])) if accepted is not None else None,
            led=int(obj["led"]),
            path=_tuples(obj["path"]),
        )
        # a record from before epochs and horizons were kept: neither known (0), as on a first boot
        return Saved(durable, int(obj["restarts"]), int(obj.get("epoch", 0)), int(obj.get("horizon_ns", 0)))
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as e:
        raise ValueError(f"not a durable record: {e}") from None
