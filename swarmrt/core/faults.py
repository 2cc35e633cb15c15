"""Injected faults: what an operator can do to a running swarm's network and clocks, as pure values.

``swarmrt inject`` (and a scenario's timeline) sends a fault to the robots as a
sealed ``FAULT`` envelope on ``fault/net``; every robot's node keeps a
:class:`FaultSet` and runs each message it receives through it, after the
substrate emulation (:mod:`swarmrt.runtime.substrate`) decided when the message would
arrive.  Process faults (kill, stop, cont, restart) are not here: they are
signals on the launcher's pids.

==============  =============================================================================
fault           effect at each robot, on the messages it receives
==============  =============================================================================
``partition``   groups of robots, e.g. ``0,1|2``: a message between groups is dropped; the
                peers across the partition are *seen down* (as liveliness would show on a
                real network) until it heals.  Robots named in no group form one more group.
``loss P``      each message is dropped with probability P
``delay MS±J``  each message arrives MS ms later, plus or minus up to J ms (uniform), so a
                jitter larger than the gaps between messages reorders them, as netem does
``dup P``       each message is delivered twice with probability P (the copy 0..10 ms later)
``reorder P``   each message is held back 50 ms with probability P, so later ones overtake it
``skew MS``     the robot's own clock (its HLC's physical part) runs MS ms off; only the
                robot named by the command applies it
==============  =============================================================================

A fault may be limited to the links of some robots (``robots``: messages from or
to them) and to a duration (``for_s``; None: until healed).  Each fault has an
id; ``heal`` removes one id, every fault of one kind, or all of them.  Faults
of different kinds compose: partition first, then loss, then duplication, then
delay and reordering per copy.

A command is the envelope body ``{"action": ACTION, "args": {...}}`` of
:func:`command` (action ``set`` or ``heal``); :func:`parse_command` is its strict
inverse and raises :class:`FaultError` naming the key and the value.  The
command-line syntax (``0,1|2``, ``200±50``, ``50%``) is parsed by
:func:`parse_groups`, :func:`parse_delay` and :func:`parse_prob`.

Randomness comes from the caller's :class:`random.Random` (each node seeds its
own from the swarm seed and its id) and every draw consumes a fixed number of
variates per message and fault, so a run replays from its seed.  Times are
seconds on the caller's clock.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from swarmrt.core.errors import UsageError

__all__ = [
    "KINDS",
    "NET_KINDS",
    "Fault",
    "FaultError",
    "FaultSet",
    "Heal",
    "command",
    "parse_command",
    "parse_delay",
    "parse_groups",
    "parse_prob",
    "parse_robots",
]

NET_KINDS = ("partition", "loss", "delay", "dup", "reorder")
KINDS = (*NET_KINDS, "skew")
REORDER_HOLD_S = 0.05  # how long a reordered message is held back
DUP_SPREAD_S = 0.01  # a duplicate arrives up to this long after the original
MAX_DELAY_MS = 600_000.0
MAX_SKEW_MS = 3_600_000.0
ID_RE = re.compile(r"[A-Za-z0-9_.:-]{1,64}")


class FaultError(UsageError):
    """A fault command or its command-line form is not valid (the message names what and where)."""


# --------------------------------------------------------------------------- values


@dataclass(frozen=True)
class Fault:
    """One fault: its ``kind`` (see :data:`KINDS`) and the parameters that kind uses."""

    id: str  # names it for a later heal, and replaces a fault set earlier under the same id
    kind: str
    groups: tuple[frozenset[int], ...] = ()  # partition
    p: float = 0.0  # loss, dup, reorder
    ms: float = 0.0  # delay, skew
    jitter_ms: float = 0.0  # delay
    robots: frozenset[int] | None = None  # only the links of these robots (None: all); skew: the robot
    for_s: float | None = None  # None: until healed

    def __post_init__(self) -> None:
        where = f"fault {self.id!r}"
        if not ID_RE.fullmatch(self.id):
            raise FaultError(f"{where}: id: must be 1..64 characters of A-Z a-z 0-9 _ . : -")
        if self.robots is not None and not self.robots:
            raise FaultError(f"{where}: robots: an empty set of robots (leave it out for every link)")
        if self.kind not in KINDS:
            raise FaultError(f"{where}: unknown kind {self.kind!r} (known: {', '.join(KINDS)})")
        if self.kind == "partition":
            if len(self.groups) < 1 or any(not g for g in self.groups):
                raise FaultError(f"{where}: a partition needs non-empty groups, e.g. 0,1|2")
            seen: set[int] = set()
            for g in self.groups:
                if seen & g:
                    raise FaultError(f"{where}: robot {min(seen & g)} is in two groups")
                seen |= g
        if self.kind in ("loss", "dup", "reorder") and not (0.0 <= self.p <= 1.0):
            raise FaultError(f"{where}: p: the {self.kind} probability {self.p!r} is not in [0, 1]")
        if self.kind == "delay" and not (0.0 <= self.ms <= MAX_DELAY_MS and 0.0 <= self.jitter_ms <= MAX_DELAY_MS):
            raise FaultError(
                f"{where}: ms, jitter_ms: delay {self.ms!r}±{self.jitter_ms!r} ms must be within 0..{MAX_DELAY_MS:g} ms"
            )
        if self.kind == "skew":
            if not (-MAX_SKEW_MS <= self.ms <= MAX_SKEW_MS):
                raise FaultError(f"{where}: ms: skew {self.ms!r} ms must be within ±{MAX_SKEW_MS:g} ms")
            if self.robots is None or len(self.robots) != 1:
                raise FaultError(f"{where}: robots: a skew applies to exactly one robot")
        if self.for_s is not None and not (math.isfinite(self.for_s) and self.for_s > 0):
            raise FaultError(f"{where}: for_s: {self.for_s!r} s must be a positive number of seconds")

    def touches(self, src: int, dst: int) -> bool:
        """Does this fault apply to a message from ``src`` to ``dst``?"""
        return self.robots is None or src in self.robots or dst in self.robots

    def group_of(self, robot: int) -> int:
        """The index of the partition group ``robot`` is in; two robots talk only within one group."""
        for i, g in enumerate(self.groups):
            if robot in g:
                return i
        return len(self.groups)  # the robots named nowhere form one more group

    def text(self) -> str:
        """A one-line description, e.g. ``loss 50% on robot 1's links for 5 s``."""
        if self.kind == "partition":
            what = "partition " + "|".join(",".join(str(r) for r in sorted(g)) for g in self.groups)
        elif self.kind == "delay":
            what = f"delay {self.ms:g}±{self.jitter_ms:g} ms"
        elif self.kind == "skew":
            what = f"skew robot {min(self.robots or {0})} {self.ms:+g} ms"
        else:
            what = f"{self.kind} {self.p * 100:g}%"
        if self.kind not in ("partition", "skew"):
            if self.robots is None:
                what += " on all links"
            else:
                what += " on the links of robot" + ("s " if len(self.robots) > 1 else " ")
                what += ",".join(str(r) for r in sorted(self.robots))
        if self.for_s is not None:
            what += f" for {self.for_s:g} s"
        return what


@dataclass(frozen=True)
class Heal:
    """Remove faults: the one with ``id``, else every one of ``kind``, else all of them."""

    id: str | None = None
    kind: str | None = None

    def matches(self, f: Fault) -> bool:
        """Does this heal remove ``f``?"""
        if self.id is not None:
            return f.id == self.id
        return self.kind is None or f.kind == self.kind

    def text(self) -> str:
        """A one-line description, e.g. ``heal loss``."""
        return f"heal {self.id or self.kind or 'all'}"


# --------------------------------------------------------------------------- the wire form


def command(item: Fault | Heal) -> dict[str, Any]:
    """The FAULT envelope body for ``item``."""
    if isinstance(item, Heal):
        return {"action": "heal", "args": {"id": item.id, "kind": item.kind}}
    args: dict[str, Any] = {"id": item.id, "kind": item.kind, "for_s": item.for_s}
    if item.robots is not None:
        args["robots"] = ",".join(str(r) for r in sorted(item.robots))
    if item.kind == "partition":
        args["groups"] = "|".join(",".join(str(r) for r in sorted(g)) for g in item.groups)
    elif item.kind == "delay":
        args["ms"] = float(item.ms)
        args["jitter_ms"] = float(item.jitter_ms)
    elif item.kind == "skew":
        args["ms"] = float(item.ms)
    else:
        args["p"] = float(item.p)
    return {"action": "set", "args": args}


_ARGS: dict[str, frozenset[str]] = {
    "partition": frozenset({"id", "kind", "for_s", "robots", "groups"}),
    "delay": frozenset({"id", "kind", "for_s", "robots", "ms", "jitter_ms"}),
    "skew": frozenset({"id", "kind", "for_s", "robots", "ms"}),
    "loss": frozenset({"id", "kind", "for_s", "robots", "p"}),
    "dup": frozenset({"id", "kind", "for_s", "robots", "p"}),
    "reorder": frozenset({"id", "kind", "for_s", "robots", "p"}),
}


def _num(args: Mapping[str, Any], key: str, where: str) -> float:
    v = args.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise FaultError(f"{where}.{key}: expected a finite number, found {v!r}")
    return float(v)


def parse_command(action: str, args: Mapping[str, Any], robots: int, where: str = "fault") -> Fault | Heal:
    """The inverse of :func:`command`, for a swarm of ``robots``; :class:`FaultError` names what is wrong."""
    if action == "heal":
        extra = set(args) - {"id", "kind"}
        if extra:
            raise FaultError(f"{where}: heal takes id and kind, not {', '.join(sorted(extra))}")
        fid, kind = args.get("id"), args.get("kind")
        if fid is not None and (not isinstance(fid, str) or not ID_RE.fullmatch(fid)):
            raise FaultError(f"{where}.id: {fid!r} is not a fault id")
        if kind is not None and kind not in KINDS:
            raise FaultError(f"{where}.kind: unknown kind {kind!r} (known: {', '.join(KINDS)})")
        return Heal(fid, kind)
    if action != "set":
        raise FaultError(f"{where}: unknown action {action!r} (known: set, heal)")
    kind = args.get("kind")
    if not isinstance(kind, str) or kind not in _ARGS:
        raise FaultError(f"{where}.kind: unknown kind {kind!r} (known: {', '.join(KINDS)})")
    extra = set(args) - _ARGS[kind]
    if extra:
        raise FaultError(f"{where}: {kind} does not take {', '.join(sorted(extra))}")
    fid = args.get("id")
    if not isinstance(fid, str):
        raise FaultError(f"{where}.id: expected a fault id, found {fid!r}")
    for_s = args.get("for_s")
    if for_s is not None:
        for_s = _num(args, "for_s", where)
    sel = args.get("robots")
    chosen = None if sel is None else parse_robots(sel, robots, f"{where}.robots")
    kw: dict[str, Any] = {"id": fid, "kind": kind, "for_s": for_s, "robots": chosen}
    if kind == "partition":
        g = args.get("groups")
        if not isinstance(g, str):
            raise FaultError(f"{where}.groups: expected text like 0,1|2, found {g!r}")
        kw["groups"] = parse_groups(g, robots, f"{where}.groups")
    elif kind == "delay":
        kw["ms"] = _num(args, "ms", where)
        kw["jitter_ms"] = _num(args, "jitter_ms", where)
    elif kind == "skew":
        kw["ms"] = _num(args, "ms", where)
    else:
        kw["p"] = _num(args, "p", where)
    try:
        return Fault(**kw)
    except FaultError as e:
        raise FaultError(f"{where}: {e}") from None


# --------------------------------------------------------------------------- command-line syntax


def parse_robots(text: object, robots: int, where: str) -> frozenset[int]:
    """``0,2`` -> {0, 2}; every id must be a robot of a swarm of ``robots``, and ``where`` heads the error."""
    if not isinstance(text, str) or not text.strip():
        raise FaultError(f"{where}: expected robot ids like 0,2, found {text!r}")
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not (part.isascii() and part.isdigit()):
            raise FaultError(f"{where}: {part!r} in {text!r} is not a robot id")
        r = int(part)
        if r >= robots:
            raise FaultError(f"{where}: robot {r} in {text!r} is not in a swarm of {robots} (ids 0..{robots - 1})")
        out.add(r)
    return frozenset(out)


def parse_groups(text: str, robots: int, where: str = "partition") -> tuple[frozenset[int], ...]:
    """``0,1|2`` -> ({0, 1}, {2}); every id must be a robot of the swarm, and in one group only."""
    groups = tuple(parse_robots(part, robots, where) for part in text.split("|"))
    seen: set[int] = set()
    for g in groups:
        if seen & g:
            raise FaultError(f"{where}: robot {min(seen & g)} is in two groups of {text!r}")
        seen |= g
    if len(groups) < 2 and seen == set(range(robots)):
        raise FaultError(f"{where}: {text!r} puts every robot in one group, which partitions nothing")
    return groups


_DELAY_RE = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?)\s*(?:(?:±|\+-|\+/-)\s*([0-9]+(?:\.[0-9]*)?))?\s*(?:ms)?\s*")


def parse_delay(text: str, where: str = "delay") -> tuple[float, float]:
    """``200``, ``200ms``, ``200±50``, ``200+-50`` -> (200.0, 50.0) in ms."""
    m = _DELAY_RE.fullmatch(text)
    if not m:
        raise FaultError(f"{where}: {text!r} is not a delay like 200 or 200±50 (ms)")
    ms, jitter = float(m.group(1)), float(m.group(2) or 0.0)
    if ms > MAX_DELAY_MS or jitter > MAX_DELAY_MS:
        raise FaultError(f"{where}: {text!r} is more than {MAX_DELAY_MS:g} ms")
    return ms, jitter


def parse_prob(text: str, where: str = "probability") -> float:
    """``0.5`` or ``50%`` -> 0.5."""
    t = text.strip()
    try:
        p = float(t[:-1]) / 100.0 if t.endswith("%") else float(t)
    except ValueError:
        raise FaultError(f"{where}: {text!r} is not a probability like 0.5 or 50%") from None
    if not (0.0 <= p <= 1.0):
        raise FaultError(f"{where}: {text!r} is not within 0..1 (0%..100%)")
    return p


# --------------------------------------------------------------------------- the faults in force at one robot


@dataclass
class _Active:
    fault: Fault
    until: float  # math.inf: until healed


@dataclass
class FaultSet:
    """The faults in force at robot ``me`` of ``robots``, and what they do to each message it receives."""

    me: int
    robots: int
    rng: random.Random  # the caller's; each message draws a fixed number of variates, so a run replays
    _active: dict[str, _Active] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(("partition", "loss"), 0))  # by cause
    duplicated: int = 0  # extra copies delivered

    def apply(self, item: Fault | Heal, now: float) -> list[Fault]:
        """Set a fault (replacing another with the same id) or heal some; returns the faults that ended.

        Setting the very fault in force under its id again changes nothing (a retransmitted command keeps
        the end of the first), so an operator's tool may resend a command until every robot confirms it.
        """
        self.expire(now)
        if isinstance(item, Heal):
            gone = [a.fault for a in self._active.values() if item.matches(a.fault)]
            for f in gone:
                del self._active[f.id]
            return gone
        if item.kind == "skew" and self.me not in (item.robots or ()):
            old = self._active.pop(item.id, None)  # the id may have named a skew of this robot before
            return [old.fault] if old else []
        current = self._active.get(item.id)
        if current is not None and current.fault == item:
            return []  # a retransmission of a command in force: it keeps its end
        old = self._active.pop(item.id, None)
        until = now + item.for_s if item.for_s is not None else math.inf
        self._active[item.id] = _Active(item, until)
        return [old.fault] if old else []

    def expire(self, now: float) -> list[Fault]:
        """Forget the faults whose time is up; returns them."""
        gone = [a.fault for a in self._active.values() if a.until <= now]
        for f in gone:
            del self._active[f.id]
        return gone

    def next_expiry(self) -> float | None:
        """When the next fault with a duration ends (None: none has one), so a node can set a timer."""
        ends = [a.until for a in self._active.values() if a.until < math.inf]
        return min(ends) if ends else None

    def active(self, now: float) -> list[tuple[Fault, float | None]]:
        """The faults in force and the seconds each has left (None: until healed), in id order."""
        return [
            (a.fault, None if a.until == math.inf else max(0.0, a.until - now))
            for _, a in sorted(self._active.items())
            if a.until > now
        ]

    def _live(self, now: float, kind: str) -> Iterable[Fault]:
        return (a.fault for a in self._active.values() if a.fault.kind == kind and a.until > now)

    def reachable(self, peer: int, now: float) -> bool:
        """False while a partition separates ``peer`` from this robot."""
        return all(f.group_of(peer) == f.group_of(self.me) for f in self._live(now, "partition"))

    def skew_ms(self, now: float) -> float:
        """How far this robot's clock runs off now, in ms: the sum of the skews in force."""
        return sum(f.ms for f in self._live(now, "skew"))

    def route(self, src: int, now: float) -> tuple[tuple[float, ...], str | None]:
        """The extra delays (s) of the copies of a message from ``src`` that arrive, and why none does.

        ``((0.0,), None)`` when no fault touches it; ``((), "partition" | "loss")`` when it is dropped.
        """
        if not self._active:
            return (0.0,), None
        if not self.reachable(src, now):
            self.dropped["partition"] += 1
            return (), "partition"
        rng = self.rng
        copies = 1
        for f in sorted(self._live(now, "loss"), key=lambda f: f.id):
            if f.touches(src, self.me) and rng.random() < f.p:
                self.dropped["loss"] += 1
                return (), "loss"
        extra = [0.0]
        for f in sorted(self._live(now, "dup"), key=lambda f: f.id):
            u, spread = rng.random(), rng.random()
            if f.touches(src, self.me) and u < f.p:
                copies += 1
                extra.append(spread * DUP_SPREAD_S)
        if copies > 1:
            self.duplicated += copies - 1
        out = []
        for base in extra:
            d = base
            for f in sorted(self._live(now, "delay"), key=lambda f: f.id):
                u = rng.random()
                if f.touches(src, self.me):
                    d += max(0.0, f.ms + (2.0 * u - 1.0) * f.jitter_ms) / 1000.0
            for f in sorted(self._live(now, "reorder"), key=lambda f: f.id):
                u = rng.random()
                if f.touches(src, self.me) and u < f.p:
                    d += REORDER_HOLD_S
            out.append(d)
        return tuple(out), None
