"""The abstract environment: a seeded stochastic model of the world, for runs without physics.

The robot's FSM has internal events whose timing the world decides -- when a
robot *locates* the object, what its *detection* says, when the *transport* is
done.  Until the pymunk world exists (and for runs that do not need it) this
module decides them: each event name has a duration distribution and a weight,
so from a state with several internal events (``detect`` / ``reject``) the
environment picks the outcome by weight, and says how long the world takes for
it.  Where the substrate's timing matrix T has a row for the transition, the
robot's compute time comes from T instead (see :mod:`swarmrt.runtime.substrate`).

The swarm searches for one object at a time, as in the paper's mission.
Objects appear on a schedule that every robot derives from the swarm seed
alone, so all robots agree on it without talking: object e is in the arena
from its appearance on, and the next one appears a gap later.  A robot that
searches (``locate``) while an object it has not yet dealt with is out sees it
after a short personal delay; otherwise it sees the next one.  So robots tend
to find each object at nearly the same time -- the race of the flawed design.

Everything else is drawn from a ``random.Random`` seeded by ``(seed, robot)``,
so a run replays from its seed.  Robots stand still on a circle of radius 1 m
around the arena centre (all within infrared range); the path a master
computes is ``k`` approach points evenly spaced around the object, the
symmetric pattern of the paper, rotated by the round.
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Transition
from swarmrt.runtime.substrate import Geometry

__all__ = ["AbstractEnvironment", "EnvModel", "Environment", "ObjectSchedule", "Pose", "parse_env_overrides"]

Pose = tuple[float, float, float]  # x (m), y (m), heading (rad)


def _default_events() -> dict[str, tuple[float, float]]:
    # locate: the delay from the moment an object is out (or the robot starts looking) until this robot sees it
    return {"locate": (300.0, 200.0), "transported": (2500.0, 500.0)}


def _default_weights() -> dict[str, float]:
    return {"detect": 0.75, "reject": 0.25}


@dataclass(frozen=True)
class EnvModel:
    """Durations (ms, mean and standard deviation, lognormal) and weights of internal events."""

    events: Mapping[str, tuple[float, float]] = field(default_factory=_default_events)
    weights: Mapping[str, float] = field(default_factory=_default_weights)
    default_ms: tuple[float, float] = (300.0, 100.0)  # an event the model does not name
    object_gap_ms: tuple[float, float] = (5000.0, 1500.0)  # between the appearances of two objects
    locate_event: str = "locate"  # the event that means "sees the object"
    radius_m: float = 1.0  # robots stand on this circle
    speed: float = 1.0  # time-lapse: every duration is divided by it

    def duration_ms(self, event: str) -> tuple[float, float]:
        """The mean and standard deviation (ms) of ``event``'s duration."""
        return self.events.get(event, self.default_ms)

    def weight(self, event: str) -> float:
        """How likely ``event`` is against the other events enabled with it (1.0 when not named)."""
        return self.weights.get(event, 1.0)


_PAIRS = ("default_ms", "object_gap_ms")  # EnvModel fields that are (mean, std) in ms
_NUMBERS = ("radius_m", "speed")  # EnvModel fields that are positive numbers


def parse_env_overrides(model: EnvModel, items: Sequence[str], flag: str = "--env") -> EnvModel:
    """Apply ``EVENT=MEAN,STD`` (ms), ``weight.EVENT=W``, ``object_gap_ms=MEAN,STD``, ``radius_m=R``, ``speed=S``."""
    events = dict(model.events)
    weights = dict(model.weights)
    changes: dict[str, Any] = {}
    for item in items:
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not key:
            raise UsageError(f"{flag} {item!r}: expected KEY=VALUE, e.g. locate=300,200 or weight.reject=0.5")
        if key.startswith("weight."):
            weights[key[len("weight.") :]] = _number(flag, item, value, "a weight >= 0", lo=0.0)
        elif key in _NUMBERS:
            changes[key] = _number(flag, item, value, "a number > 0", lo=0.0, strict=True)
        else:
            parts = value.split(",")
            if len(parts) != 2:
                raise UsageError(f"{flag} {item!r}: {key} needs MEAN,STD in ms, e.g. {key}=300,200")
            pair = tuple(_number(flag, item, p, "MEAN,STD in ms, each >= 0", lo=0.0) for p in parts)
            if key in _PAIRS:
                changes[key] = pair
            else:
                events[key] = (pair[0], pair[1])
    return replace(model, events=events, weights=weights, **changes)


def _number(flag: str, item: str, text: str, what: str, *, lo: float, strict: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v) or v < lo or (strict and v == lo):
        raise UsageError(f"{flag} {item!r}: expected {what}, found {text.strip()!r}")
    return v


def lognormal_ms(rng: random.Random, mean: float, std: float) -> float:
    """A positive sample with the given mean and standard deviation (ms)."""
    if mean <= 0:
        return 0.0
    if std <= 0:
        return mean
    sigma2 = math.log1p((std / mean) ** 2)
    return rng.lognormvariate(math.log(mean) - sigma2 / 2, math.sqrt(sigma2))


class Environment(Protocol):
    """What a robot node asks of its world (the abstract model here, the pymunk world in ``robots.world_env``)."""

    def choose(self, options: Sequence[Transition]) -> Transition | None:
        """Which internal event happens next in this state; None when the world will trigger one itself."""
        ...

    def delay(self, event: str, now: float = 0.0) -> float:
        """Seconds until the world produces ``event`` (used when T has no row for it)."""
        ...

    def peer(self) -> int:
        """A peer for a unicast send on a plain channel."""
        ...

    def path_for(self, round_: int, master: int) -> Hashable:
        """The path a master computes and sends."""
        ...

    def geometry(self, src: int, dst: int) -> Geometry | None:
        """Where sender ``src`` and receiver ``dst`` stand, for the link's range and cone (None: unknown)."""
        ...

    def moved(self, state: str, master: int, path: Hashable) -> None:
        """The robot entered ``state``, following ``master``'s ``path`` (-1 and None when it follows none)."""
        ...


class ObjectSchedule:
    """When each object appears (seconds since the swarm started), drawn lazily from a seeded stream.

    Object 0 is out at 0 s and object e + 1 a lognormal gap after object e, so the e-th appearance
    is the sum of e draws: the schedule cannot jump ahead, it is drawn up to the time asked for.
    It keeps only the last :attr:`KEEP` appearances (a robot never looks further back than the
    object it saw last), so its memory is bounded however long the swarm runs, and one question
    may draw at most :attr:`MAX_DRAWS` appearances: a time that needs more (a start time decades
    ago, a gap of microseconds) is a :class:`UsageError` saying so, not minutes of work and
    gigabytes of floats.

    ``rng`` is the seeded stream the gaps are drawn from (the same seed in every robot, so they
    share one schedule), and ``model`` gives the gaps' mean and standard deviation.
    """

    KEEP = 4096
    MAX_DRAWS = 250_000  # at the default gap: two weeks; about 0.5 s of drawing

    def __init__(self, rng: random.Random, model: EnvModel) -> None:
        self._rng = rng
        self._model = model
        self._first = 0  # the index of _times[0]
        self._times: list[float] = [0.0]

    def _draw(self, *, until_time: float = -math.inf, until_index: int = -1) -> None:
        gap_mean, gap_std = self._model.object_gap_ms
        last = self._first + len(self._times) - 1
        budget = self.MAX_DRAWS
        while self._times[-1] <= until_time or last < until_index:
            if budget == 0:
                where = f"t = {until_time:.6g} s" if until_time > -math.inf else f"object {until_index}"
                raise UsageError(
                    f"the object schedule: reaching {where} since the swarm's start needs more than "
                    f"{self.MAX_DRAWS} object appearances (object_gap_ms={gap_mean:g},{gap_std:g}, "
                    f"speed={self._model.speed:g}); is the start time right?"
                )
            budget -= 1
            gap = max(0.5, lognormal_ms(self._rng, gap_mean, gap_std)) / 1000.0 / self._model.speed
            self._times.append(self._times[-1] + gap)
            last += 1
            if len(self._times) > 2 * self.KEEP:
                drop = len(self._times) - self.KEEP
                del self._times[:drop]
                self._first += drop

    def index_at(self, t: float) -> int:
        """The index of the object that is out at time ``t`` (the last to appear at or before it)."""
        self._draw(until_time=t)
        i = bisect.bisect_right(self._times, t) - 1
        return self._first + max(0, i)

    def time_of(self, e: int) -> float:
        """When object ``e`` appears (``e`` no older than the last :attr:`KEEP` drawn)."""
        self._draw(until_index=e)
        return self._times[max(0, e - self._first)]


class AbstractEnvironment:
    """One robot's view of the abstract world (seeded by the swarm seed and the robot id).

    ``seed`` is the swarm's seed, ``me`` the robot's id among ``robots`` robots, and ``model``
    the durations and weights of the internal events (default: :class:`EnvModel`'s).
    """

    def __init__(self, seed: int, me: int, robots: int, model: EnvModel | None = None) -> None:
        self.seed = seed
        self.me = me
        self.k = robots
        self.model = model or EnvModel()
        self.rng = random.Random(f"{seed}/{me}/environment")
        self.schedule = ObjectSchedule(random.Random(f"{seed}/objects"), self.model)  # the same in every robot
        self.seen = -1  # the last object this robot has located

    def moved(self, state: str, master: int, path: Hashable) -> None:
        """The robot entered ``state`` (with the path it follows, if any).  The abstract world needs nothing."""

    def geometry(self, src: int, dst: int) -> Geometry:
        """Where sender and receiver stand, for the infrared link's range and cone."""
        return Geometry(self.pose(src), self.pose(dst))

    def choose(self, options: Sequence[Transition]) -> Transition | None:
        """The internal event the world makes happen next, among those enabled in a state."""
        if len(options) == 1:
            return options[0]
        weights = [self.model.weight(t.label) for t in options]
        if sum(weights) <= 0:
            weights = [1.0] * len(options)
        return self.rng.choices(list(options), weights=weights)[0]

    def delay(self, event: str, now: float = 0.0) -> float:
        """Seconds from ``now`` (since the swarm started) until the world produces ``event``."""
        mean, std = self.model.duration_ms(event)
        sample = lognormal_ms(self.rng, mean, std) / 1000.0 / self.model.speed
        if event != self.model.locate_event:
            return sample
        e = max(self.schedule.index_at(now), self.seen + 1)
        self.seen = e
        return max(now, self.schedule.time_of(e)) + sample - now

    def peer(self) -> int:
        """A peer for a unicast send on a plain channel."""
        return self.rng.choice([j for j in range(self.k) if j != self.me])

    def pose(self, robot: int) -> Pose:
        """Where ``robot`` stands: evenly spaced on the model's circle, facing its centre."""
        a = 2 * math.pi * robot / max(1, self.k)
        r = self.model.radius_m
        return (r * math.cos(a), r * math.sin(a), a + math.pi)  # facing the centre

    def path_for(self, round_: int, master: int) -> tuple[tuple[float, float], ...]:
        """The master's path: k approach points evenly spaced around the object, rotated by the round."""
        rng = random.Random(f"{self.seed}/path/{round_}/{master}")
        cx, cy = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)
        phase = rng.uniform(0, 2 * math.pi)
        return tuple(
            (
                round(cx + 0.3 * math.cos(phase + 2 * math.pi * i / self.k), 3),
                round(cy + 0.3 * math.sin(phase + 2 * math.pi * i / self.k), 3),
            )
            for i in range(self.k)
        )
