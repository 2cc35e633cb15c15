"""The values of the async semantics: its options, its global states, its steps, and the links' normal form.

What :class:`~swarmrt.verify.asyncsem.AsyncSystem` explores is made of these: a
:class:`GState` holds each robot's slot (a :class:`~swarmrt.core.executor.Robot`, or
:class:`Down` with its durable record), one link per ordered pair of robots, and the
fault budgets; an :class:`AsyncStep` says what moved from one to the next.  All are
immutable and hashable: the search stores them.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from swarmrt.core.consensus import Durable, Msg, Variant
from swarmrt.core.executor import ChanMsg, Moved, Robot

__all__ = [
    "DETECTORS",
    "FOLLOWS_MASTER",
    "ONE_MASTER",
    "AsyncOptions",
    "AsyncStep",
    "Budget",
    "Down",
    "GState",
    "Message",
    "Move",
    "Slot",
    "describe_share",
]

ONE_MASTER = "one-master-per-round"
DETECTORS = ("perfect", "late")
FOLLOWS_MASTER = "follower-follows-its-master"


@dataclass(frozen=True)
class AsyncOptions:
    """What the network may do to the robots' messages, which faults happen, and the bounds of the search.

    Every field is a keyword of the constructor; the defaults are reliable FIFO links.
    A pooled search (``pool``) turns ``loss``, ``dup`` and ``reorder`` on, and refuses
    ``max_in_flight``; the late ``detector`` and a ``share`` need pools.

    Raises:
        ValueError: the options contradict each other (an unknown detector, a share that
            does not add up to ``crash``, a late detector or ``max_in_flight`` where it
            does not apply).
    """

    loss: bool = False  # any message may vanish
    dup: bool = False  # a delivered message may stay behind, to arrive again
    reorder: bool = False  # any message of a link may arrive first, not only the oldest
    crash: int = 0  # crashes (each followed, some time later, by a restart) a run may have
    partition: int = 0  # partitions (each healed later) a run may have
    channel_bound: int = 2  # messages per explicit link (a send into a full link is lost, or not explored)
    max_lag: int = 2  # live robots are at most this many rounds apart
    rounds: int = 2  # consensus rounds a run may start (0: unbounded)
    max_in_flight: int = 0  # messages in flight at once (0: unbounded)
    max_states: int = 0  # stop expanding after this many states (0: exhaustive)
    symmetry: bool = True  # rotate robot ids with the round shift (the ring's symmetry)
    variant: Variant = Variant.CORRECT  # the consensus core's variant (a flawed one, to find what it breaks)
    pool: bool = False  # links as sets of every usable message sent (loss + dup + reorder; safety only)
    reduce: bool = True  # with pools: closures and covering (swarmrt.verify.covering) rather than every state
    fold: bool = True  # with pools: one state for each robot's invisible local cycles (see LocalCycles)
    detector: str = "perfect"  # with pools: "perfect" (a crash or restart is seen at once) or "late" (see below)
    share: tuple[int, ...] = ()  # with pools: only this way of sharing out the crashes at the root (() = every way)

    def __post_init__(self) -> None:
        if self.detector not in DETECTORS:
            raise ValueError(f"detector {self.detector!r}: expected one of {', '.join(DETECTORS)}")
        if self.detector == "late" and not self.pool:
            raise ValueError(
                "the late failure detector needs pools: on the explicit links every robot sees a crash at once"
            )
        if self.share and not (self.pool and self.crash):
            raise ValueError(f"share {self.share}: a sharing-out of the crashes needs pools and crash > 0")
        if self.share and (min(self.share) < 0 or sum(self.share) != self.crash):
            raise ValueError(f"share {self.share}: expected crashes per robot, >= 0, that add up to crash={self.crash}")
        if self.pool and self.max_in_flight:
            raise ValueError("max_in_flight cuts the bigger pools: with pools a search must keep every message")
        if self.pool and not (self.loss and self.dup and self.reorder):
            object.__setattr__(self, "loss", True)
            object.__setattr__(self, "dup", True)
            object.__setattr__(self, "reorder", True)

    def describe(self) -> str:
        """The network and its faults in words, as the output of a check names them."""
        if self.pool:
            faults = ["loss, dup and reorder as message pools (unbounded links; safety only)"]
            if self.crash:
                faults.append(f"crash+restart {self.crash} (messages kept, {self.detector} failure detector)")
            if self.share:
                faults.append(f"only {describe_share(self.share)} may crash")
            if self.partition:
                faults.append(f"partition {self.partition}")
            if self.reduce:
                faults.append("covering search")
            if self.fold:
                faults.append("local cycles folded")
            return ", ".join(faults)
        faults = [n for n in ("loss", "dup", "reorder") if getattr(self, n)]
        if self.crash:
            faults.append(f"crash+restart {self.crash}")
        if self.partition:
            faults.append(f"partition {self.partition}")
        return ", ".join(faults) or "reliable FIFO links"


class Down(NamedTuple):
    """A crashed robot's slot: all it keeps is its core's ``durable`` record, which it restarts from."""

    durable: Durable


Slot = Robot | Down
Message = Msg | ChanMsg


class Budget(NamedTuple):
    """With pools, the crashes one robot may still perform itself, and those of its peers it noticed."""

    crashes: int  # crashes left
    crashed: int  # how often it crashed (its peers may notice each)
    noticed: tuple[int, ...]  # per peer: how many of its crashes this robot noticed (late detector; else 0s)


class GState(NamedTuple):
    """A global state of the async semantics: the robots, the links, the faults so far, and the ghost record."""

    robots: tuple[Slot, ...]  # each robot's slot: up (its Robot) or down (Down)
    links: tuple[tuple[Message, ...], ...]  # index src * k + dst
    cut: int  # bitmask of one side of the partition, 0 when none
    crashes: int  # crashes so far
    partitions: int  # partitions so far
    ghost: tuple[tuple[int, int], ...]  # every (round, master) decided so far, rounds still in play, sorted
    bad: tuple[str, ...]  # the safety violations seen on the way here, sorted
    limit: int  # robots may trigger rounds below this one (-1: no limit)
    local: tuple[Budget, ...] = ()  # with pools: each robot's own fault budget (() at the root: not chosen yet)


class AsyncStep(NamedTuple):
    """One step of the async semantics: who took it, of what kind, and the FSM transitions it caused."""

    kind: str  # event, send, path, release, deliver, dup, lose, timeout, crash, restart, partition, heal, suspect,
    # trust, faults
    robot: int  # the actor (-1 for the network)
    other: int = -1  # the sender of a delivered message, the receiver of a unicast send
    detail: Hashable = None  # the transition, the message, the timer, the partition mask
    moved: tuple[tuple[int, Moved], ...] = ()  # FSM transitions this step caused
    start: int = -1  # with folded local cycles: the FSM state on the cycle the robot took the step from


Move = tuple[
    Slot,  # robot i's new slot
    Budget,  # and fault budget
    tuple[tuple[int, tuple[Message, ...], tuple[Message, ...]], ...],  # (link index, its messages, those added)
    tuple[tuple[int, int], ...],  # the ghost record after the move
    tuple[str, ...],  # the violations seen after it
]


def describe_share(share: Sequence[int]) -> str:
    """Who may crash how often, as in "robot 0 1x, robot 2 1x" ("nobody" when none)."""
    return ", ".join(f"robot {i} {n}x" for i, n in enumerate(share) if n) or "nobody"


def _msg_key(m: Message) -> tuple[Any, ...]:
    if isinstance(m, ChanMsg):
        return (0, m.channel, m.src, m.dst)
    return (1, m.kind, m.src, m.dst, m.round, m.ballot, m.master, m.extra_ballot, m.last_round, m.last_master,
            -2 if m.path is None else m.path, m.restarted)  # fmt: skip


def _sorted(link: tuple[Message, ...]) -> tuple[Message, ...]:
    """A link in its normal form when messages may overtake each other: its order then means nothing."""
    return tuple(sorted(link, key=_msg_key))


def _put(items: tuple[Any, ...], at: int, value: Any) -> tuple[Any, ...]:
    return (*items[:at], value, *items[at + 1 :])


def _compositions(total: int, parts: int) -> list[tuple[int, ...]]:
    """Every way to share ``total`` out among ``parts`` (in order)."""
    if parts == 1:
        return [(total,)]
    return [(first, *rest) for first in range(total, -1, -1) for rest in _compositions(total - first, parts - 1)]


def _remove(links: tuple[tuple[Message, ...], ...], at: int, msg: Message) -> tuple[tuple[Message, ...], ...]:
    link = list(links[at])
    link.remove(msg)
    out = list(links)
    out[at] = tuple(link)
    return tuple(out)
