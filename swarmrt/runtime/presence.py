"""Presence that an outsider cannot fake: liveliness tokens backed by sealed frames.

A Zenoh liveliness token is a key anyone on the network may declare; Zenoh
aggregates the tokens on one key, so a forged ``robot/1/alive`` held by an
outsider keeps the key alive after robot 1 is killed, and no DELETE ever comes.
Frames, on the other hand, are sealed with the swarm key
(:mod:`swarmrt.wire`): only a process that holds it can make robot 1's.

:class:`PresenceTracker` (pure: no I/O, time passed in) therefore judges a robot
**up** only while both hold:

* its liveliness token is present (the token's loss is the fast signal: a killed
  process's token goes within milliseconds), and
* a sealed frame from it (a transition, a CLOCK pulse, a heartbeat, a protocol
  message -- any frame its receiver opened and checked) arrived less than
  ``timeout_s`` ago.

A robot is **down** as soon as its token goes (``token-lost``) *or* its sealed
frames stop for ``timeout_s`` (``silent``: what bounds how long a forged token
hides a crash), or when its frames come from a newer incarnation (a higher
epoch) while it was up (``restarted``: the incarnation that was up is gone; it
is reported down, then up again).  A token for a robot that never sent a sealed
frame (an outsider's, or a robot still waiting for the supervisor) counts for
nothing until such a frame arrives: it is counted (``unproven-token``) and
logged at INFO (every robot's token precedes its first frame at a start).  A
token whose key is not exactly ``robot/<n>/alive`` with ``n`` in ``0..k-1`` is
rejected (``bad-key``, each sample), counted and rate-logged; nothing here
raises on any key.

What a forger can still do, and why it is bounded:

* hide a crash for at most ``timeout_s`` (the frames stop);
* nothing with a replayed frame at a receiver that saw it (the opener's replay
  window rejects it); at a receiver started *after* it recorded frames, each
  recorded frame counts once, so it can keep a dead robot up there for as long
  as the traffic it recorded, never for longer;
* not make a live robot look dead through liveliness: while the real token is
  declared, Zenoh reports the key alive whatever else is declared or withdrawn
  on it (checked on real sessions: ``tests/test_presence.py``).

``timeout_s = 0`` trusts tokens alone (the in-memory bus of the simulator, which
has no outsiders): up and down follow the token, keys are still parsed strictly.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass

from swarmrt.core.ratelog import RateLog
from swarmrt.core.transport import keys

__all__ = ["REASONS", "Change", "PresenceTracker"]

log = logging.getLogger("swarmrt.runtime.presence")

REASONS: tuple[str, ...] = ("bad-key", "unproven-token", "silent", "restarted", "token-lost")


@dataclass(frozen=True)
class Change:
    """Robot ``robot`` is now seen ``up`` (or down), because of ``why`` (see the module docstring)."""

    robot: int
    up: bool
    why: str  # "proven" | "token" | "token-lost" | "silent" | "restarted"


class _Robot:
    __slots__ = ("epoch", "last", "token", "up")

    def __init__(self) -> None:
        self.token = False
        self.up = False
        self.last: float | None = None  # arrival of the latest sealed frame of the current epoch
        self.epoch: int | None = None


class PresenceTracker:
    """Who is up among robots ``0..robots-1``, from tokens and sealed frames; see the module docstring.

    ``timeout_s`` is how long a robot's sealed frames may stop before it is down (0: tokens alone
    decide); ``who`` names the owner in log lines; ``ratelog`` is where rejected keys are logged.
    """

    def __init__(self, robots: int, timeout_s: float, *, who: str = "", ratelog: RateLog | None = None) -> None:
        if isinstance(robots, bool) or not isinstance(robots, int) or robots < 1:
            raise ValueError(f"robots must be an int >= 1, got {robots!r}")
        if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s >= 0):
            raise ValueError(f"timeout_s must be a finite number >= 0, got {timeout_s!r}")
        self.k = robots
        self.timeout_s = float(timeout_s)
        self.who = who or "presence"
        self.log = ratelog if ratelog is not None else RateLog(log)
        self.counts: Counter[str] = Counter()
        self._r = [_Robot() for _ in range(robots)]

    # ------------------------------------------------------------------ inputs

    def token(self, key: str, alive: bool, now: float) -> list[Change]:
        """A liveliness sample on ``key`` (relative): the token appeared (``alive``) or vanished."""
        robot = keys.robot_of(key, self.k) if isinstance(key, str) and key.endswith("/alive") else None
        if robot is None:
            self.counts["bad-key"] += 1
            self.log.warning(
                "bad-key",
                "%s: ignored a liveliness sample on %r: not robot/<n>/alive with n in 0..%d",
                self.who,
                _clip(key),
                self.k - 1,
            )
            return []
        r = self._r[robot]
        was = r.token
        r.token = bool(alive)
        if not alive:
            return self._down(robot, "token-lost") if r.up else []
        if was:
            return []
        if self.timeout_s == 0 or self._fresh(r, now):
            return self._up(robot, "token" if self.timeout_s == 0 else "proven")
        self.counts["unproven-token"] += 1
        n = self.counts["unproven-token"]
        if n <= 10 or n % 100 == 0:  # info: a robot's token comes before its first frame at every start
            log.info(
                "%s: liveliness token of robot %d, but no sealed frame from it yet: not counted as up (%d such)",
                self.who,
                robot,
                n,
            )
        return []

    def sealed(self, robot: int, epoch: int, now: float) -> list[Change]:
        """A frame from ``robot`` in incarnation ``epoch`` was opened and checked (sealed with the swarm key)."""
        if isinstance(robot, bool) or not isinstance(robot, int) or not 0 <= robot < self.k:
            return []  # the opener names its senders; anything else is not a robot of ours
        r = self._r[robot]
        out: list[Change] = []
        if r.epoch is not None and epoch < r.epoch:
            return out  # an older incarnation's frame (the opener rejects those anyway)
        if r.epoch is not None and epoch > r.epoch and r.up:
            out += self._down(robot, "restarted")
        r.epoch = epoch
        r.last = now
        if r.token and not r.up:
            out += self._up(robot, "proven")
        return out

    def expire(self, now: float) -> list[Change]:
        """Robots up whose sealed frames stopped ``timeout_s`` ago or more: now down (``silent``)."""
        if self.timeout_s == 0:
            return []
        out: list[Change] = []
        for robot, r in enumerate(self._r):
            if r.up and not self._fresh(r, now):
                self.log.warning(
                    "silent",
                    "%s: robot %d sent no sealed frame for %.1f s although its liveliness token is there: seen down",
                    self.who,
                    robot,
                    self.timeout_s,
                )
                out += self._down(robot, "silent")
        return out

    # ------------------------------------------------------------------ queries

    def is_up(self, robot: int) -> bool:
        """Whether ``robot`` is up now."""
        return 0 <= robot < self.k and self._r[robot].up

    def up(self) -> frozenset[int]:
        """The robots up now."""
        return frozenset(i for i, r in enumerate(self._r) if r.up)

    def next_expiry(self) -> float | None:
        """When :meth:`expire` may next report something (None: nothing can expire now)."""
        if self.timeout_s == 0:
            return None
        due = [r.last + self.timeout_s for r in self._r if r.up and r.last is not None]
        return min(due) if due else None

    # ------------------------------------------------------------------ internals

    def _fresh(self, r: _Robot, now: float) -> bool:
        return r.last is not None and now - r.last < self.timeout_s

    def _up(self, robot: int, why: str) -> list[Change]:
        self._r[robot].up = True
        return [Change(robot, True, why)]

    def _down(self, robot: int, why: str) -> list[Change]:
        self._r[robot].up = False
        self.counts[why] += 1
        return [Change(robot, False, why)]


def _clip(key: object, limit: int = 80) -> str:
    text = key if isinstance(key, str) else repr(key)
    return text if len(text) <= limit else text[: limit - 3] + "..."
