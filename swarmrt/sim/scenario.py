"""Fault scenarios: a timeline of faults (or a seeded random nemesis) against a running swarm, and its checks.

A scenario file is YAML (``swarmrt/ops/scenarios/*.yaml`` are the classic ones)::

    name: master-killed-after-sync
    about: the master of a round crashes right after it sent SYNC, and comes back 3 s later
    swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 40, seed: 2}
    steps:
      - {at: 2, when: {enters: path_finding}, do: kill, robot: $robot, for: 3}
      - {at: 20, do: loss, p: 50%, for: 3, repeat: {every: 6, times: 2}}
    nemesis: {seed: 7, start: 5, until: 30, gap: [2, 6], max_for: 4, faults: [loss, delay, partition, kill]}
    checks: {live_within_s: 25}

``swarm`` holds the defaults of ``swarmrt up`` (command-line flags override
them).  A **step** does one thing (``do``) at ``at`` seconds after the robots'
FSMs start; with ``when: {enters: STATE[, robot: N]}`` it waits from ``at`` for
the first transition of a robot (robot N, or any) into STATE, ``$robot`` then
names that robot in the step, and ``after`` adds a delay.  ``for: S`` makes it
temporary: a network fault ends after S seconds, ``stop`` is followed by
``cont`` and ``kill`` by ``restart``.  ``repeat: {every: S, times: N}`` fires
it N times.  The actions and their keys:

=================  ========================================================================
``kill``           ``robot`` -- SIGKILL (a crash); with ``for``: restarted after it
``stop``/``cont``  ``robot`` -- SIGSTOP / SIGCONT (a frozen robot); ``stop`` with ``for``: continued
``restart``        ``robot`` -- start it again from its durable record (killing it first if it runs)
``partition``      ``groups: "0,1|2"`` or ``isolate: ROBOT`` (that robot alone against the rest)
``heal``           ``fault`` (a step's id) or ``kind`` (default: every network fault)
``loss``           ``p`` (0.5 or 50%), optional ``robots: "0,2"`` (their links only)
``delay``          ``ms`` (``200`` or ``"200±50"``), optional ``jitter``, ``robots``
``dup``            ``p``, optional ``robots``
``reorder``        ``p``, optional ``robots``
``skew``           ``robot``, ``ms`` (may be negative): that robot's HLC runs off
``pause-world``    ``for`` -- the world server hangs that long (runs with ``--world``)
=================  ========================================================================

The **nemesis** adds random steps, in the manner of Jepsen: from ``start`` to
``until`` seconds, one fault every ``gap`` ([min, max] seconds, uniform), each
lasting up to ``max_for`` seconds and always healed, drawn from ``faults`` with
parameters drawn too; everything comes from ``seed``, so one seed is one schedule.

The **checks** run at the end: safety always (no illegal meta-state and no
consensus disagreement, from the supervisor's report); ``live_within_s``: some
progress (a ``progress`` label of the spec) within that many seconds after the
last fault ended; ``min_rounds``: at least that many consensus rounds completed.

This module is pure: :func:`load_scenario` parses and checks (a
:class:`~swarmrt.core.errors.SpecError` names the file, the key path and the value);
:class:`Timeline` says which actions are due, given the time and the
transitions seen, and the runner (``swarmrt scenario``) carries them out.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from swarmrt.core.errors import SpecError
from swarmrt.core.faults import (
    ID_RE,
    KINDS,
    MAX_DELAY_MS,
    MAX_SKEW_MS,
    Fault,
    FaultError,
    Heal,
    parse_delay,
    parse_groups,
    parse_prob,
    parse_robots,
)

__all__ = [
    "ACTIONS",
    "Action",
    "Checks",
    "Scenario",
    "Step",
    "Timeline",
    "load_scenario",
    "nemesis_steps",
    "parse_scenario",
]

PROCESS_ACTIONS = ("kill", "stop", "cont", "restart")
NET_ACTIONS = ("partition", "heal", "loss", "delay", "dup", "reorder", "skew")
ACTIONS = (*PROCESS_ACTIONS, *NET_ACTIONS, "pause-world")
NEMESIS_FAULTS = ("loss", "delay", "dup", "reorder", "partition", "kill", "stop", "skew")
SWARM_KEYS = ("spec", "robots", "substrate", "duration", "seed", "variant", "world", "env", "sub")
MAX_STEPS = 10_000
ROBOT_VAR = "$robot"

_STEP_KEYS: dict[str, frozenset[str]] = {
    "kill": frozenset({"robot", "for"}),
    "stop": frozenset({"robot", "for"}),
    "cont": frozenset({"robot"}),
    "restart": frozenset({"robot"}),
    "partition": frozenset({"groups", "isolate", "for"}),
    "heal": frozenset({"fault", "kind"}),
    "loss": frozenset({"p", "robots", "for"}),
    "delay": frozenset({"ms", "jitter", "robots", "for"}),
    "dup": frozenset({"p", "robots", "for"}),
    "reorder": frozenset({"p", "robots", "for"}),
    "skew": frozenset({"robot", "ms", "for"}),
    "pause-world": frozenset({"for"}),
}
_COMMON = frozenset({"at", "do", "when", "after", "repeat", "id"})


@dataclass(frozen=True)
class Step:
    """One scheduled action: ``do`` with ``args`` at ``at`` s (after a ``when`` transition, if given)."""

    index: int  # its place in the file's list (``origin``), for error messages
    at: float
    do: str
    args: Mapping[str, Any]
    when_state: str | None = None  # wait from ``at`` for a robot to enter this state
    when_robot: int | None = None  # only this robot's transition counts (None: any robot's)
    after: float = 0.0
    for_s: float | None = None  # temporary: undone (or healed) after this long; None: for good
    id: str = ""  # names it for a ``heal`` and in reports
    origin: str = "steps"  # "steps" or "nemesis"

    def describe(self) -> str:
        """One line for reports, e.g. ``s0: kill(robot=$robot) for 3 s at 2 s when any robot enters path_finding``."""
        args = ", ".join(f"{k}={v}" for k, v in sorted(self.args.items()))
        when = ""
        if self.when_state:
            who = "any robot" if self.when_robot is None else f"robot {self.when_robot}"
            when = f" when {who} enters {self.when_state}" + (f" (+{self.after:g} s)" if self.after else "")
        dur = f" for {self.for_s:g} s" if self.for_s is not None else ""
        return f"{self.id}: {self.do}{'(' + args + ')' if args else ''}{dur} at {self.at:g} s{when}"


@dataclass(frozen=True)
class Checks:
    """What a run must show at the end besides safety, which is always checked."""

    live_within_s: float | None = None  # some progress within this long after the last fault ended
    min_rounds: int = 0  # at least this many consensus rounds completed


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file: its steps (the nemesis's drawn among them) and its checks."""

    name: str  # the file's ``name``, else its stem
    about: str  # one sentence on what it shows
    swarm: Mapping[str, Any]  # defaults for ``swarmrt up`` (see SWARM_KEYS)
    steps: tuple[Step, ...]
    checks: Checks
    path: str = ""  # where it was read from, for messages
    nemesis: Mapping[str, Any] | None = None  # the raw block, to draw it again for another swarm size

    def with_robots(self, robots: int) -> Scenario:
        """This scenario for a swarm of ``robots``: the nemesis drawn for that size, every robot id checked."""
        sc = self
        if self.nemesis is not None and "robots" not in self.nemesis:
            fixed = [s for s in self.steps if s.origin != "nemesis"]
            drawn = nemesis_steps(self.nemesis, f"{self.path or self.name}.nemesis", robots=robots)
            sc = replace(self, steps=(*fixed, *drawn))
        for s in sc.steps:
            _robot_ids(s, robots, f"{sc.path or sc.name}: {s.origin}[{s.index}]")
        return sc


@dataclass(frozen=True)
class Action:
    """What the runner must do now: ``do`` on ``robot`` (process faults) or ``item`` (network faults)."""

    step: Step  # the step it comes from
    do: str
    robot: int | None = None
    item: Fault | Heal | None = None
    for_s: float | None = None  # how long it lasts (the step's ``for``; None: for good)
    bound_robot: int | None = None  # the robot a ``when`` matched

    def describe(self) -> str:
        """One line for the runner's log, e.g. ``kill robot 1 for 3 s``."""
        if self.item is not None:
            return self.item.text()
        what = self.do if self.robot is None else f"{self.do} robot {self.robot}"
        return what + (f" for {self.for_s:g} s" if self.for_s is not None else "")


# --------------------------------------------------------------------------- parsing


def _err(where: str, msg: str) -> SpecError:
    return SpecError(f"{where}: {msg}")


def _number(v: object, where: str, lo: float = 0.0) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < lo:
        raise _err(where, f"expected a number >= {lo:g}, found {v!r}")
    return float(v)


def _positive(v: object, where: str) -> float:
    x = _number(v, where)
    if x <= 0:
        raise _err(where, f"expected a number > 0, found {v!r}")
    return x


def _robot_ref(v: object, where: str) -> int | str:
    if v == ROBOT_VAR:
        return ROBOT_VAR
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise _err(where, f"expected a robot id (an integer >= 0) or {ROBOT_VAR}, found {v!r}")
    return v


def _prob(v: object, where: str) -> float:
    if isinstance(v, str):
        try:
            return parse_prob(v, where)
        except FaultError as e:
            raise SpecError(str(e)) from None
    x = _number(v, where)
    if x > 1:
        raise _err(where, f"expected a probability in [0, 1] (or a percentage like 50%), found {v!r}")
    return x


def _step(raw: object, index: int, where: str, origin: str = "steps") -> list[Step]:
    if not isinstance(raw, Mapping):
        raise _err(where, f"expected a mapping like {{at: 5, do: kill, robot: 1}}, found {raw!r}")
    do = raw.get("do")
    if not isinstance(do, str) or do not in _STEP_KEYS:
        raise _err(f"{where}.do", f"unknown action {do!r} (known: {', '.join(ACTIONS)})")
    extra = set(raw) - _COMMON - _STEP_KEYS[do]
    if extra:
        allowed = ", ".join(sorted(_STEP_KEYS[do] | _COMMON))
        raise _err(where, f"{do} does not take {', '.join(sorted(map(str, extra)))} (it takes {allowed})")
    at = _number(raw.get("at", 0), f"{where}.at")
    after = _number(raw.get("after", 0), f"{where}.after")
    for_s = None if raw.get("for") is None else _positive(raw.get("for"), f"{where}.for")
    if do == "pause-world" and for_s is None:
        raise _err(where, "pause-world needs for: SECONDS")
    when_state: str | None = None
    when_robot: int | None = None
    when = raw.get("when")
    if when is not None:
        if not isinstance(when, Mapping) or set(when) - {"enters", "robot"} or not isinstance(when.get("enters"), str):
            raise _err(f"{where}.when", f"expected {{enters: STATE}} or {{enters: STATE, robot: N}}, found {when!r}")
        when_state = str(when["enters"])
        if when.get("robot") is not None:
            r = _robot_ref(when["robot"], f"{where}.when.robot")
            if isinstance(r, str):
                raise _err(f"{where}.when.robot", f"{ROBOT_VAR} is what `when` binds; name a robot here")
            when_robot = r
    args: dict[str, Any] = {}
    for key in sorted(_STEP_KEYS[do] - {"for"}):
        if key not in raw:
            continue
        v = raw[key]
        at_key = f"{where}.{key}"
        if key in ("robot", "isolate"):
            args[key] = _robot_ref(v, at_key)
        elif key == "p":
            args[key] = _prob(v, at_key)
        elif key == "ms":
            if do == "delay" and isinstance(v, str):
                try:
                    ms, jitter = parse_delay(v, at_key)
                except FaultError as e:
                    raise SpecError(str(e)) from None
                args["ms"] = ms
                if jitter:
                    args["jitter"] = jitter
            elif do == "skew":
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise _err(at_key, f"expected milliseconds (may be negative), found {v!r}")
                args["ms"] = float(v)
            else:
                args["ms"] = _number(v, at_key)
        elif key == "jitter":
            args["jitter"] = _number(v, at_key)
        elif key in ("groups", "robots", "fault", "kind"):
            if not isinstance(v, str | int) or isinstance(v, bool):
                raise _err(at_key, f"expected text, found {v!r}")
            args[key] = str(v)
            if key == "kind" and args[key] not in KINDS:
                raise _err(at_key, f"unknown kind {v!r} (known: {', '.join(KINDS)})")
            if key == "fault" and not ID_RE.fullmatch(args[key]):
                raise _err(at_key, f"{v!r} is not a step id")
    if do == "delay" and not (args.get("ms", 0.0) <= MAX_DELAY_MS and args.get("jitter", 0.0) <= MAX_DELAY_MS):
        raise _err(where, f"delay {args.get('ms')}±{args.get('jitter', 0)} ms: at most {MAX_DELAY_MS:g} ms each")
    if do == "skew" and abs(args.get("ms", 0.0)) > MAX_SKEW_MS:
        raise _err(f"{where}.ms", f"skew {args['ms']:g} ms: at most ±{MAX_SKEW_MS:g} ms")
    need = {
        "kill": ("robot",),
        "stop": ("robot",),
        "cont": ("robot",),
        "restart": ("robot",),
        "skew": ("robot", "ms"),
        "loss": ("p",),
        "dup": ("p",),
        "reorder": ("p",),
        "delay": ("ms",),
    }.get(do, ())
    for key in need:
        if key not in args:
            raise _err(where, f"{do} needs {key}")
    if do == "partition" and ("groups" in args) == ("isolate" in args):
        raise _err(where, 'partition needs exactly one of groups: "0,1|2" or isolate: ROBOT')
    if when_state is None and ROBOT_VAR in args.values():
        raise _err(where, f"{ROBOT_VAR} names the robot a `when` matched, and this step has no `when`")
    sid = raw.get("id", f"{'n' if origin == 'nemesis' else 's'}{index}")
    if not isinstance(sid, str | int) or isinstance(sid, bool) or not ID_RE.fullmatch(str(sid)):
        raise _err(f"{where}.id", f"expected a name of 1..64 characters of A-Z a-z 0-9 _ . : -, found {sid!r}")
    base = Step(index, at, do, args, when_state, when_robot, after, for_s, str(sid), origin)
    repeat = raw.get("repeat")
    if repeat is None:
        return [base]
    if not isinstance(repeat, Mapping) or set(repeat) != {"every", "times"}:
        raise _err(f"{where}.repeat", f"expected {{every: SECONDS, times: N}}, found {repeat!r}")
    every = _positive(repeat["every"], f"{where}.repeat.every")
    times = repeat["times"]
    if isinstance(times, bool) or not isinstance(times, int) or not 1 <= times <= 1000:
        raise _err(f"{where}.repeat.times", f"expected an integer in 1..1000, found {times!r}")
    if for_s is not None and for_s >= every:
        raise _err(where, f"for: {for_s:g} s must be shorter than repeat.every: {every:g} s")
    return [replace(base, at=at + i * every, id=f"{base.id}.{i}" if times > 1 else base.id) for i in range(times)]


def _robot_ids(s: Step, robots: int, where: str) -> None:
    for key in ("robot", "isolate"):
        v = s.args.get(key)
        if isinstance(v, int) and v >= robots:
            raise _err(f"{where}.{key}", f"robot {v} is not in a swarm of {robots} (ids 0..{robots - 1})")
    if s.when_robot is not None and s.when_robot >= robots:
        raise _err(f"{where}.when.robot", f"robot {s.when_robot} is not in a swarm of {robots}")
    try:
        if "groups" in s.args:
            parse_groups(str(s.args["groups"]), robots, f"{where}.groups")
        if "robots" in s.args:
            parse_robots(str(s.args["robots"]), robots, f"{where}.robots")
    except FaultError as e:
        raise SpecError(str(e)) from None


def _checks(raw: object, where: str) -> Checks:
    if raw is None:
        return Checks()
    if not isinstance(raw, Mapping) or set(raw) - {"live_within_s", "min_rounds", "safety"}:
        raise _err(where, f"expected {{live_within_s: S, min_rounds: N}}, found {raw!r}")
    if raw.get("safety", True) is not True:
        raise _err(f"{where}.safety", "safety is always checked (a run with a violation exits 1)")
    live = raw.get("live_within_s")
    rounds = raw.get("min_rounds", 0)
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
        raise _err(f"{where}.min_rounds", f"expected an integer >= 0, found {rounds!r}")
    return Checks(None if live is None else _positive(live, f"{where}.live_within_s"), rounds)


def parse_scenario(doc: object, where: str = "scenario") -> Scenario:
    """A scenario from its parsed YAML, checked key by key; ``where`` (the file) heads every error."""
    if not isinstance(doc, Mapping):
        raise _err(where, "expected a mapping with name, swarm, steps and/or nemesis, checks")
    unknown = set(doc) - {"name", "about", "swarm", "steps", "nemesis", "checks"}
    if unknown:
        raise _err(
            where,
            f"unknown key(s) {', '.join(sorted(map(str, unknown)))} (known: name, about, swarm, "
            "steps, nemesis, checks)",
        )
    name = doc.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise _err(f"{where}.name", f"expected a name, found {name!r}")
    about = doc.get("about", "")
    if not isinstance(about, str):
        raise _err(f"{where}.about", "expected text")
    swarm = doc.get("swarm") or {}
    if not isinstance(swarm, Mapping) or set(swarm) - set(SWARM_KEYS):
        raise _err(f"{where}.swarm", f"expected a mapping of {', '.join(SWARM_KEYS)}, found {swarm!r}")
    raw_steps = doc.get("steps") or []
    if not isinstance(raw_steps, list):
        raise _err(f"{where}.steps", "expected a list of steps")
    steps: list[Step] = []
    for i, raw in enumerate(raw_steps):
        steps += _step(raw, i, f"{where}.steps[{i}]")
    nemesis = doc.get("nemesis")
    if nemesis is not None:
        k = swarm.get("robots", 3)
        steps += nemesis_steps(nemesis, f"{where}.nemesis", robots=k if isinstance(k, int) and k >= 2 else 3)
    if not steps:
        raise _err(where, "no steps and no nemesis: nothing to inject")
    if len(steps) > MAX_STEPS:
        raise _err(where, f"{len(steps)} steps, at most {MAX_STEPS}")
    ids = [s.id for s in steps]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise _err(where, f"step id(s) {', '.join(dup)} used twice")
    return Scenario(
        name,
        about,
        dict(swarm),
        tuple(steps),
        _checks(doc.get("checks"), f"{where}.checks"),
        where,
        nemesis if isinstance(nemesis, Mapping) else None,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file; a missing, unreadable or invalid file raises a SpecError naming it."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise SpecError(f"{p}: no such scenario file") from None
    except OSError as e:
        raise SpecError(f"{p}: cannot read it ({e.strerror})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        raise SpecError(f"{p}:{at} not valid YAML ({getattr(e, 'problem', e)})") from None
    return parse_scenario(doc, str(p))


# --------------------------------------------------------------------------- the nemesis


def nemesis_steps(raw: object, where: str = "nemesis", robots: int = 3) -> list[Step]:
    """The random steps of a nemesis block; the same block (and seed) gives the same steps."""
    if not isinstance(raw, Mapping):
        raise _err(where, "expected a mapping with seed, start, until, gap, max_for, faults")
    unknown = set(raw) - {"seed", "start", "until", "gap", "max_for", "faults", "robots"}
    if unknown:
        raise _err(where, f"unknown key(s) {', '.join(sorted(map(str, unknown)))}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _err(f"{where}.seed", f"expected an integer, found {seed!r}")
    start = _number(raw.get("start", 5), f"{where}.start")
    until = _number(raw.get("until", start + 30), f"{where}.until")
    if until <= start:
        raise _err(f"{where}.until", f"{until:g} s must be after start {start:g} s")
    gap = raw.get("gap", [2, 6])
    if not isinstance(gap, list) or len(gap) != 2:
        raise _err(f"{where}.gap", f"expected [MIN, MAX] seconds, found {gap!r}")
    g0, g1 = _positive(gap[0], f"{where}.gap[0]"), _positive(gap[1], f"{where}.gap[1]")
    if g1 < g0:
        raise _err(f"{where}.gap", f"[{g0:g}, {g1:g}]: MIN must not exceed MAX")
    max_for = _positive(raw.get("max_for", 4), f"{where}.max_for")
    k = raw.get("robots", robots)
    if isinstance(k, bool) or not isinstance(k, int) or k < 2:
        raise _err(f"{where}.robots", f"expected the swarm size (an integer >= 2), found {k!r}")
    faults = raw.get("faults", list(NEMESIS_FAULTS))
    if not isinstance(faults, list) or not faults or any(f not in NEMESIS_FAULTS for f in faults):
        raise _err(f"{where}.faults", f"expected a list of {', '.join(NEMESIS_FAULTS)}, found {faults!r}")
    rng = random.Random(f"nemesis/{seed}")
    out: list[Step] = []
    t = start + rng.uniform(0, g0)
    i = 0
    while t < until and i < MAX_STEPS:
        kind = faults[rng.randrange(len(faults))]
        dur = min(max_for, round(rng.uniform(min(0.5, max_for), max_for), 2))
        robot = rng.randrange(k)
        args: dict[str, Any]
        if kind in ("loss", "dup", "reorder"):
            args = {"p": round(rng.uniform(0.1, 0.9 if kind == "loss" else 0.5), 2)}
        elif kind == "delay":
            args = {"ms": float(rng.choice([20, 50, 100, 200, 500])), "jitter": float(rng.choice([0, 10, 50]))}
        elif kind == "partition":
            args = {"isolate": robot}
        elif kind == "skew":
            args = {"robot": robot, "ms": float(rng.choice([-500, -200, 200, 500, 1000]))}
        else:
            args = {"robot": robot}
        at = math.floor(t * 100) / 100  # two decimals, never past t (so always before until)
        out.append(Step(i, at, kind, args, for_s=dur, id=f"n{i}", origin="nemesis"))
        i += 1
        t += dur + rng.uniform(g0, g1)
    return out


# --------------------------------------------------------------------------- the timeline


@dataclass
class Timeline:
    """Which actions fall due: feed it transitions (:meth:`saw`) and ask at each tick (:meth:`due`).

    Times are seconds since the FSMs' start.  Temporary process faults schedule their own
    undoing (``cont`` after ``stop``, ``restart`` after ``kill``); network faults carry their
    duration to the robots, which end them by themselves.
    """

    scenario: Scenario  # redrawn for ``robots`` on construction
    robots: int
    _pending: list[Step] = field(default_factory=list)
    _armed: dict[str, tuple[float, int]] = field(default_factory=dict)  # step id -> (fire at, bound robot)
    _undo: list[tuple[float, str, int, Step]] = field(default_factory=list)
    fired: list[tuple[float, Action]] = field(default_factory=list)  # (time, action) of each fired so far
    last_fault_end: float = 0.0  # the latest end of the faults fired so far: the liveness check counts from it

    def __post_init__(self) -> None:
        self.scenario = self.scenario.with_robots(self.robots)
        self._pending = sorted(self.scenario.steps, key=lambda s: (s.at, s.index, s.id))

    def saw(self, t: float, robot: int, dst: str) -> None:
        """Robot ``robot`` entered state ``dst`` at ``t``."""
        for s in self._pending:
            if s.when_state is None or s.id in self._armed or t < s.at or s.when_state != dst:
                continue
            if s.when_robot is not None and s.when_robot != robot:
                continue
            self._armed[s.id] = (t + s.after, robot)

    def done(self) -> bool:
        """Nothing is left to fire and nothing to undo."""
        return not self._pending and not self._undo

    def settled(self) -> bool:
        """Some step has fired, and no fault waits for its undoing (a ``restart`` after a ``kill``, a ``cont``)."""
        return bool(self.fired) and not self._undo

    def waiting(self) -> list[Step]:
        """Steps not yet fired (``when`` steps whose state never came)."""
        return list(self._pending)

    def due(self, t: float) -> list[Action]:
        """The actions due at ``t``, undoings first; each is fired once and kept in ``fired``."""
        out: list[Action] = []
        for at, do, robot, s in sorted(self._undo, key=lambda u: u[0]):
            if at <= t:
                self._undo.remove((at, do, robot, s))
                out.append(Action(s, do, robot))
        keep: list[Step] = []
        for s in self._pending:
            if s.when_state is None:
                fire, bound = (s.at, -1) if t >= s.at else (math.inf, -1)
            else:
                fire, bound = self._armed.get(s.id, (math.inf, -1))
            if fire <= t:
                out.append(self._action(s, t, bound if bound >= 0 else None))
            else:
                keep.append(s)
        self._pending = keep
        for a in out:
            self.fired.append((t, a))
        return out

    def _action(self, s: Step, t: float, bound: int | None) -> Action:
        def robot_of(key: str) -> int | None:
            v = s.args.get(key)
            if v == ROBOT_VAR:
                return bound
            return v if isinstance(v, int) else None

        robot = robot_of("robot")
        end = t + (s.for_s or 0.0)
        self.last_fault_end = max(self.last_fault_end, end)
        if s.do in PROCESS_ACTIONS:
            assert robot is not None
            if s.for_s is not None and s.do in ("kill", "stop"):
                self._undo.append((end, "restart" if s.do == "kill" else "cont", robot, s))
            return Action(s, s.do, robot, for_s=s.for_s, bound_robot=bound)
        if s.do == "pause-world":
            return Action(s, s.do, for_s=s.for_s, bound_robot=bound)
        return Action(
            s, s.do, robot, item=_net_item(s, self.robots, robot_of("isolate"), robot), for_s=s.for_s, bound_robot=bound
        )


def _net_item(s: Step, robots: int, isolate: int | None, robot: int | None) -> Fault | Heal:
    a = s.args
    if s.do == "heal":
        return Heal(a.get("fault"), a.get("kind"))
    sel = None
    if "robots" in a:
        sel = parse_robots(str(a["robots"]), robots, f"{s.id}.robots")
    kw: dict[str, Any] = {"id": s.id, "kind": s.do, "for_s": s.for_s, "robots": sel}
    if s.do == "partition":
        if isolate is not None:
            rest = frozenset(range(robots)) - {isolate}
            kw["groups"] = (frozenset({isolate}), rest)
        else:
            kw["groups"] = parse_groups(str(a["groups"]), robots, f"{s.id}.groups")
    elif s.do == "delay":
        kw["ms"], kw["jitter_ms"] = float(a["ms"]), float(a.get("jitter", 0.0))
    elif s.do == "skew":
        kw["ms"], kw["robots"] = float(a["ms"]), frozenset({robot if robot is not None else 0})
    else:
        kw["p"] = float(a["p"])
    return Fault(**kw)
