"""Substrate emulation: the paper's two testbeds as seeded link and timing models.

The paper ran one swarm on two substrates: a Webots simulation whose robots talk
over point-to-point infrared, and physical robots on TCP/IP over WiFi.  Table I
gives the state-transition times of each as ``mean +/- delta`` ms.  swarmrt
reproduces both at the application layer, so no privileges (tc, netem) are
needed: every robot process owns one :class:`Substrate` and asks it, for each
message it receives, *when* the message becomes visible (or whether it is lost),
and, for each internal transition, how long the robot's work takes.

A :class:`Profile` is a link model plus a timing matrix T:

* :class:`IrLink` (``simulation``) -- a frame of n bytes takes ``n * 10 / baud``
  seconds (8N1) plus ``base_latency_s``; the receiver must be within ``range_m``
  of the sender, inside the emitter's cone (``cone_deg`` is the full aperture
  around the sender's heading; 360 is an omnidirectional ring) and not
  occluded.  A message that passes the geometry may still be lost: Bernoulli
  ``loss`` and, independently, a Gilbert--Elliott chain per link (states good and
  bad, stepped once per message, each with its own loss probability) for bursts.
* :class:`WifiLink` (``physical``) -- no loss (TCP), but a lognormal delay with
  median ``latency_s`` and standard deviation ``jitter_s``, plus, with
  probability ``tail_prob``, a classic Pareto delay (minimum ``tail_scale_s``,
  shape ``tail_alpha``); and stalls: they start as a Poisson process of rate
  ``stall_rate_hz`` per link and last ``stall_s`` (overlapping stalls merge);
  every message that would arrive during a stall is held and delivered at the
  instant it ends, all together.
* ``timing`` -- ``"from->to" -> (mean_ms, delta_ms)``; :meth:`Substrate.dwell`
  samples a lognormal with exactly that mean and standard deviation.
* ``speed`` -- a time-lapse knob: every emulated duration (timing rows, link
  delays, stall lengths and the time between stalls) is divided by it.

Both links are FIFO per (src, dst): a message never becomes visible before one
that was handed to :meth:`Substrate.arrival` earlier from the same sender.  The
model is applied on the receive side, one object per receiving robot, so IR loss
of a broadcast is drawn per receiver.  Link state (the GE chain, the FIFO
watermark, the stall schedule) is kept per sender.

This module is pure: it never reads a clock (times are seconds on the caller's
clock, which must not run backwards) and its randomness comes from
:class:`random.Random` streams seeded from ``(seed, me)``: one per sender for
link draws, one per sender for the stall schedule, and one for the timing
samples, so more or fewer messages never change the dwell samples and traffic
from one sender never changes another sender's link.  Every draw consumes a
fixed number of variates, so the same profile, seed, robot and call sequence
give the same results.

:func:`load_profile` builds a profile from a builtin name (``simulation``,
``physical``: ``swarmrt/runtime/profiles/<name>.yaml``) or a profile YAML file, on top
of the spec's ``timing[<substrate>]`` rows, then applies ``key=value`` overrides
from the command line.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from statistics import NormalDist
from types import MappingProxyType
from typing import Any

from swarmrt.core.errors import SpecError, UsageError
from swarmrt.core.spec import Spec, _Doc

__all__ = [
    "BUILTIN_PROFILES",
    "LOSS_REASONS",
    "Geometry",
    "IrLink",
    "Pose",
    "Profile",
    "Substrate",
    "SubstrateStats",
    "WifiLink",
    "builtin_profile_path",
    "describe",
    "load_profile",
]

Pose = tuple[float, float, float]  # (x_m, y_m, heading_rad)

BUILTIN_PROFILES = ("simulation", "physical")
LOSS_REASONS = ("loss", "burst", "range", "cone", "occluded")

# How each link field is checked: "prob" in [0, 1], "nonneg" >= 0, "pos" > 0, "cone" in (0, 360].
_IR_FIELDS: dict[str, str] = {
    "range_m": "pos",
    "cone_deg": "cone",
    "baud": "pos",
    "base_latency_s": "nonneg",
    "loss": "prob",
    "ge_p_good_bad": "prob",
    "ge_p_bad_good": "prob",
    "ge_loss_good": "prob",
    "ge_loss_bad": "prob",
}
_WIFI_FIELDS: dict[str, str] = {
    "latency_s": "nonneg",
    "jitter_s": "nonneg",
    "tail_prob": "prob",
    "tail_scale_s": "nonneg",
    "tail_alpha": "pos",
    "stall_rate_hz": "nonneg",
    "stall_s": "nonneg",
}
_EXPECTED = {
    "prob": "a probability in [0, 1]",
    "nonneg": "a finite number >= 0",
    "pos": "a finite number > 0",
    "cone": "an aperture in degrees in (0, 360]",
}


def _problem(kind: str, value: object) -> str | None:
    """Why ``value`` is not acceptable as a ``kind`` field (see ``_EXPECTED``), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"expected {_EXPECTED[kind]}, found {value!r}"
    ok = {
        "prob": 0.0 <= value <= 1.0,
        "nonneg": value >= 0.0,
        "pos": value > 0.0,
        "cone": 0.0 < value <= 360.0,
    }[kind]
    return None if ok else f"expected {_EXPECTED[kind]}, found {value!r}"


def _check_fields(obj: object, fields: Mapping[str, str]) -> None:
    for name, kind in fields.items():
        why = _problem(kind, getattr(obj, name))
        if why is not None:
            raise UsageError(f"{type(obj).__name__}.{name}: {why}")


@dataclass(frozen=True)
class IrLink:
    """Point-to-point infrared (the Webots simulation)."""

    range_m: float = 3.0
    cone_deg: float = 360.0  # full aperture around the sender's heading; 360 = omnidirectional ring
    baud: float = 115200  # 8N1: a frame of n bytes takes n * 10 / baud seconds
    base_latency_s: float = 0.0005
    loss: float = 0.0  # Bernoulli, per message and receiver
    ge_p_good_bad: float = 0.0  # Gilbert--Elliott: P(good -> bad) per message
    ge_p_bad_good: float = 1.0  # P(bad -> good) per message; mean burst length 1 / this
    ge_loss_good: float = 0.0  # loss probability in the good state
    ge_loss_bad: float = 1.0  # loss probability in the bad state

    def __post_init__(self) -> None:
        _check_fields(self, _IR_FIELDS)

    @property
    def burst_loss_rate(self) -> float:
        """The GE chain's long-run loss rate: pi_bad * loss_bad + pi_good * loss_good."""
        total = self.ge_p_good_bad + self.ge_p_bad_good
        pi_bad = self.ge_p_good_bad / total if total > 0 else 0.0
        return pi_bad * self.ge_loss_bad + (1.0 - pi_bad) * self.ge_loss_good

    @property
    def loss_rate(self) -> float:
        """Long-run loss rate of a message that passes the geometry (Bernoulli and GE combined)."""
        return 1.0 - (1.0 - self.loss) * (1.0 - self.burst_loss_rate)


@dataclass(frozen=True)
class WifiLink:
    """TCP/IP over WiFi (the physical robots): no loss, a heavy-tailed delay, and stalls."""

    latency_s: float = 0.004  # median one-way delay of the lognormal base
    jitter_s: float = 0.002  # standard deviation of the lognormal base
    tail_prob: float = 0.02  # probability of an extra Pareto delay
    tail_scale_s: float = 0.02  # its scale (the minimum extra delay)
    tail_alpha: float = 2.5  # its shape
    stall_rate_hz: float = 0.05  # stalls start as a Poisson process of this rate (per link)
    stall_s: float = 0.3  # how long a stall lasts

    def __post_init__(self) -> None:
        _check_fields(self, _WIFI_FIELDS)
        if self.jitter_s > 0 and self.latency_s == 0:
            raise UsageError(
                f"WifiLink.jitter_s={self.jitter_s!r} needs latency_s > 0: "
                "the base delay is lognormal around the median latency_s"
            )

    @property
    def sigma(self) -> float:
        """The lognormal base's sigma: median ``latency_s`` and standard deviation ``jitter_s``."""
        if self.latency_s == 0 or self.jitter_s == 0:
            return 0.0
        c = self.jitter_s / self.latency_s
        return math.sqrt(math.log((1.0 + math.sqrt(1.0 + 4.0 * c * c)) / 2.0))


Link = IrLink | WifiLink


@dataclass(frozen=True)
class Profile:
    """A substrate: its link model, its timing matrix T and the time-lapse factor."""

    name: str
    link: IrLink | WifiLink
    timing: Mapping[str, tuple[float, float]]  # "from->to" -> (mean_ms, delta_ms)
    speed: float = 1.0  # divides every emulated duration (time-lapse)

    def __post_init__(self) -> None:
        why = _problem("pos", self.speed)
        if why is not None:
            raise UsageError(f"Profile.speed: {why}")
        for key, row in self.timing.items():
            if len(row) != 2 or any(_problem("nonneg", v) for v in row):
                raise UsageError(f"Profile.timing[{key!r}]: expected (mean_ms, delta_ms) >= 0, found {row!r}")

    @property
    def substrate(self) -> str:
        """``simulation`` for an IR link, ``physical`` for WiFi."""
        return "simulation" if isinstance(self.link, IrLink) else "physical"


@dataclass(frozen=True)
class Geometry:
    """Where sender and receiver are when a message is sent; None in :meth:`Substrate.arrival` = in range."""

    src_pose: Pose
    dst_pose: Pose
    occluded: bool = False


# --------------------------------------------------------------------------- the emulation


@dataclass
class SubstrateStats:
    """What a :class:`Substrate` did, for reports."""

    delivered: int = 0
    held: int = 0  # delivered late because of a WiFi stall
    lost: dict[str, int] = field(default_factory=lambda: dict.fromkeys(LOSS_REASONS, 0))
    delay_count: int = 0
    delay_sum: float = 0.0
    delay_sumsq: float = 0.0

    def note_delay(self, delay: float) -> None:
        self.delivered += 1
        self.delay_count += 1
        self.delay_sum += delay
        self.delay_sumsq += delay * delay

    def as_dict(self) -> dict[str, Any]:
        n = self.delay_count
        mean = self.delay_sum / n if n else 0.0
        var = max(0.0, self.delay_sumsq / n - mean * mean) if n else 0.0
        return {
            "delivered": self.delivered,
            "held": self.held,
            "lost": dict(self.lost),
            "lost_total": sum(self.lost.values()),
            "delay": {
                "count": n,
                "sum": self.delay_sum,
                "sumsq": self.delay_sumsq,
                "mean": mean,
                "std": math.sqrt(var),
            },
        }


_NORMAL = NormalDist()


def _z(rng: random.Random) -> float:
    """One standard normal variate from exactly one uniform (inverse CDF)."""
    return _NORMAL.inv_cdf(max(rng.random(), 1e-300))


class _Stalls:
    """One link's stall schedule: Poisson starts from ``origin``, merged windows [start, end)."""

    def __init__(self, rng: random.Random, rate_hz: float, length_s: float, origin: float) -> None:
        self._rng = rng
        self._rate = rate_hz
        self._len = length_s
        self._next = origin + rng.expovariate(rate_hz)
        self._windows: deque[list[float]] = deque()

    def _materialise(self, until: float) -> None:
        """Add every stall that starts at or before ``until``, merging overlaps."""
        while self._next <= until:
            start, end = self._next, self._next + self._len
            if self._windows and start <= self._windows[-1][1]:
                self._windows[-1][1] = max(self._windows[-1][1], end)
            else:
                self._windows.append([start, end])
            self._next += self._rng.expovariate(self._rate)

    def release(self, t: float, now: float) -> float | None:
        """The end of the stall covering ``t``, or None; windows ending before ``now`` are forgotten."""
        self._materialise(t)
        while self._windows and self._windows[0][1] < now:
            self._windows.popleft()
        if self._windows and self._windows[-1][0] <= t < self._windows[-1][1]:
            # the covering window is the last one (every known start is <= t); complete it first,
            # so that every message it holds is released at the same, final end
            window = self._windows[-1]
            while self._next <= window[1]:
                self._materialise(window[1])
            return window[1]
        return None


class _LinkState:
    __slots__ = ("bad", "last", "rng", "stalls")

    def __init__(self, rng: random.Random, stalls: _Stalls | None) -> None:
        self.rng = rng
        self.stalls = stalls
        self.bad = False  # the GE chain starts good
        self.last = -math.inf  # FIFO: the latest arrival handed out on this link


class Substrate:
    """The substrate as seen by robot ``me``: when each received message becomes visible, and dwell times."""

    def __init__(self, profile: Profile, seed: int, me: int) -> None:
        self.profile = profile
        self.seed = seed
        self.me = me
        self.stats = SubstrateStats()
        self._links: dict[int, _LinkState] = {}
        self._timing_rng = random.Random(f"{seed}/{me}/timing")
        self._speed = profile.speed
        self._sigma = profile.link.sigma if isinstance(profile.link, WifiLink) else 0.0
        self._dwell: dict[str, tuple[float, float, float]] = {}  # key -> (mean_s, mu, sigma)
        for key, (mean_ms, delta_ms) in profile.timing.items():
            mean_s = mean_ms / 1000.0
            if mean_s > 0 and delta_ms > 0:
                sigma2 = math.log(1.0 + (delta_ms / mean_ms) ** 2)
                self._dwell[key] = (mean_s, math.log(mean_s) - sigma2 / 2.0, math.sqrt(sigma2))
            else:
                self._dwell[key] = (mean_s, 0.0, 0.0)

    # ----------------------------------------------------------------- links

    def _link(self, src: int, now: float) -> _LinkState:
        state = self._links.get(src)
        if state is None:
            link = self.profile.link
            stalls = None
            if isinstance(link, WifiLink) and link.stall_rate_hz > 0 and link.stall_s > 0:
                stall_rng = random.Random(f"{self.seed}/{self.me}/stall/{src}")
                stalls = _Stalls(stall_rng, link.stall_rate_hz * self._speed, link.stall_s / self._speed, now)
            state = _LinkState(random.Random(f"{self.seed}/{self.me}/link/{src}"), stalls)
            self._links[src] = state
        return state

    def arrival(self, src: int, nbytes: int, now: float, geometry: Geometry | None = None) -> float | None:
        """When a message of ``nbytes`` from ``src``, received at ``now``, becomes visible to ``me``; None if lost.

        ``geometry`` matters for IR only (range, cone, occlusion); None means in range and unoccluded.
        """
        if nbytes < 0:
            raise ValueError(f"nbytes must be >= 0, found {nbytes!r}")
        state = self._link(src, now)
        link = self.profile.link
        if isinstance(link, IrLink):
            reason = _geometry_drop(link, geometry)
            if reason is None:
                reason = self._ir_loss(link, state)
            if reason is not None:
                self.stats.lost[reason] += 1
                return None
            delay = (link.base_latency_s + nbytes * 10.0 / link.baud) / self._speed
            t = max(now + delay, state.last)
        else:
            rng = state.rng
            z, u_tail, u_pareto = _z(rng), rng.random(), rng.random()
            base = link.latency_s * math.exp(self._sigma * z) if self._sigma > 0 else link.latency_s
            tail = link.tail_scale_s * (1.0 - u_pareto) ** (-1.0 / link.tail_alpha) if u_tail < link.tail_prob else 0.0
            t = now + (base + tail) / self._speed
            if state.stalls is not None:
                end = state.stalls.release(t, now)
                if end is not None:
                    t = end
                    self.stats.held += 1
            t = max(t, state.last)  # a stall's end is never inside a stall, nor is an earlier arrival
        state.last = t
        self.stats.note_delay(t - now)
        return t

    @staticmethod
    def _ir_loss(link: IrLink, state: _LinkState) -> str | None:
        rng = state.rng
        u_step, u_burst, u_loss = rng.random(), rng.random(), rng.random()
        burst = u_burst < (link.ge_loss_bad if state.bad else link.ge_loss_good)
        state.bad = u_step >= link.ge_p_bad_good if state.bad else u_step < link.ge_p_good_bad
        if u_loss < link.loss:
            return "loss"
        return "burst" if burst else None

    # ----------------------------------------------------------------- timing

    def dwell(self, src_state: str, dst_state: str) -> float | None:
        """Seconds of the robot's own work for ``src_state -> dst_state`` (lognormal from T), None without a row."""
        row = self._dwell.get(f"{src_state}->{dst_state}")
        if row is None:
            return None
        mean_s, mu, sigma = row
        z = _z(self._timing_rng)  # drawn even when the row is exact, so rows never shift each other's samples
        value = math.exp(mu + sigma * z) if sigma > 0 else mean_s
        return value / self._speed


def _geometry_drop(link: IrLink, geometry: Geometry | None) -> str | None:
    if geometry is None:
        return None
    if geometry.occluded:
        return "occluded"
    sx, sy, heading = geometry.src_pose
    dx, dy = geometry.dst_pose[0] - sx, geometry.dst_pose[1] - sy
    dist = math.hypot(dx, dy)
    if dist > link.range_m:
        return "range"
    if link.cone_deg < 360.0 and dist > 0.0:
        off = (math.atan2(dy, dx) - heading + math.pi) % (2.0 * math.pi) - math.pi
        if abs(off) > math.radians(link.cone_deg) / 2.0:
            return "cone"
    return None


# --------------------------------------------------------------------------- loading

_PROFILE_KEYS = ("name", "substrate", "link", "timing", "speed")
_LINKS: dict[str, tuple[type[IrLink] | type[WifiLink], dict[str, str], str]] = {
    "simulation": (IrLink, _IR_FIELDS, "IR"),
    "physical": (WifiLink, _WIFI_FIELDS, "WiFi"),
}


def builtin_profile_path(name: str) -> Path:
    """Where the builtin profile ``name`` lives: ``swarmrt/runtime/profiles/<name>.yaml``."""
    return Path(str(resources.files("swarmrt.runtime") / "profiles" / f"{name}.yaml"))


def _pairs(spec: Spec) -> set[tuple[str, str]]:
    return {(t.src, t.dst) for t in spec.transitions}


def _row_key(key: str, spec: Spec) -> tuple[str | None, str]:
    """(normalised "from->to", "") or (None, why not)."""
    parts = key.split("->")
    if len(parts) != 2:
        return None, f'expected a transition "from->to", found {key!r}'
    src, dst = (p.strip() for p in parts)
    if (src, dst) not in _pairs(spec):
        known = ", ".join(sorted({f"{t.src}->{t.dst}" for t in spec.transitions}))
        return None, f"unknown transition {key!r}: spec {spec.name!r} has no transition from {src!r} to {dst!r} " + (
            f"(transitions: {known})"
        )
    return f"{src}->{dst}", ""


def load_profile(name_or_path: str, spec: Spec, overrides: Sequence[str] = ()) -> Profile:
    """The profile ``simulation``, ``physical`` or the one in the YAML file at ``name_or_path``, with ``overrides``.

    The spec's ``timing[<substrate>]`` rows are the base, the file's ``timing`` rows override them, and
    ``overrides`` (``key=value``: a link field, ``speed`` or ``timing.from->to=mean,delta``) override both.
    Raises :class:`SpecError` for a bad file and :class:`UsageError` for a bad override.
    """
    builtin = name_or_path in BUILTIN_PROFILES
    path = builtin_profile_path(name_or_path) if builtin else Path(name_or_path)
    file = str(path)
    if not builtin and not _exists(path) and len(path.parts) == 1 and path.suffix not in (".yaml", ".yml"):
        raise UsageError(
            f"unknown profile {name_or_path!r}: expected {' or '.join(BUILTIN_PROFILES)}, or a profile YAML file"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("no such profile file", file=file) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the profile: {exc}", file=file) from None
    profile = _parse_profile(_Doc(text, file), spec, default_name=name_or_path if builtin else path.stem)
    return _apply_overrides(profile, spec, overrides)


def _exists(path: Path) -> bool:
    """``path.exists()``, False for a name the file system refuses (too long): the read then says why."""
    try:
        return path.exists()
    except OSError:
        return False


def _parse_profile(doc: _Doc, spec: Spec, default_name: str) -> Profile:
    raw = doc.value
    if not isinstance(raw, dict):
        raise doc.error("", f"expected a mapping with keys {', '.join(_PROFILE_KEYS)}, found {raw!r}")
    for key in raw:
        if key not in _PROFILE_KEYS:
            raise doc.error(str(key), f"unknown key {key!r} (known: {', '.join(_PROFILE_KEYS)})")
    if "substrate" not in raw:
        raise doc.error("", f"missing key 'substrate' (expected {' or '.join(BUILTIN_PROFILES)})")
    substrate = raw["substrate"]
    if substrate not in _LINKS:
        raise doc.error("substrate", f"unknown substrate {substrate!r} (expected {' or '.join(BUILTIN_PROFILES)})")
    cls, fields, kind = _LINKS[substrate]

    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise doc.error("name", f"expected a non-empty string, found {name!r}")

    raw_link = raw.get("link")
    raw_link = {} if raw_link is None else raw_link
    if not isinstance(raw_link, dict):
        raise doc.error("link", f"expected a mapping of {kind} link fields, found {raw_link!r}")
    values: dict[str, float] = {}
    for key, value in raw_link.items():
        kpath = f"link.{key}"
        if key not in fields:
            raise doc.error(kpath, _unknown_field(str(key), substrate))
        why = _problem(fields[key], value)
        if why is not None:
            raise doc.error(kpath, why)
        values[key] = float(value)
    try:
        link = cls(**values)
    except UsageError as exc:
        raise doc.error("link", str(exc)) from None

    speed = raw.get("speed", 1.0)
    why = _problem("pos", speed)
    if why is not None:
        raise doc.error("speed", why)

    timing = dict(spec.timing.get(substrate, {}))
    raw_timing = raw.get("timing")
    raw_timing = {} if raw_timing is None else raw_timing
    if not isinstance(raw_timing, dict):
        raise doc.error("timing", f'expected a mapping of "from->to" to [mean_ms, delta_ms], found {raw_timing!r}')
    for key, value in raw_timing.items():
        kpath = f"timing.{key}"
        norm, why = _row_key(str(key), spec)
        if norm is None:
            raise doc.error(kpath, why)
        if not (isinstance(value, list) and len(value) == 2):
            raise doc.error(kpath, f"expected [mean_ms, delta_ms], found {value!r}")
        for j, v in enumerate(value):
            why2 = _problem("nonneg", v)
            if why2 is not None:
                raise doc.error(f"{kpath}[{j}]", why2)
        timing[norm] = (float(value[0]), float(value[1]))
    return Profile(name=name, link=link, timing=MappingProxyType(timing), speed=float(speed))


def _unknown_field(key: str, substrate: str) -> str:
    _, fields, kind = _LINKS[substrate]
    msg = f"unknown {kind} link field {key!r} (known: {', '.join(fields)})"
    for other, (_, other_fields, other_kind) in _LINKS.items():
        if other != substrate and key in other_fields:
            msg += f"; {key!r} belongs to the {other} ({other_kind}) link"
    return msg


def _number(flag: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"override {flag!r}: expected a number, found {text!r}") from None


def _apply_overrides(profile: Profile, spec: Spec, overrides: Sequence[str]) -> Profile:
    if not overrides:
        return profile
    substrate = profile.substrate
    cls, fields, _ = _LINKS[substrate]
    link_values: dict[str, float] = {}
    timing = dict(profile.timing)
    speed = profile.speed
    hint = "e.g. loss=0.1, speed=2 or timing.detection->idle=100,5"
    for flag in overrides:
        key, sep, text = flag.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key or not text:
            raise UsageError(f"override {flag!r}: expected key=value, {hint}")
        if key == "speed":
            speed = _number(flag, text)
            why = _problem("pos", speed)
            if why is not None:
                raise UsageError(f"override {flag!r}: speed: {why}")
        elif key.startswith("timing."):
            norm, why = _row_key(key[len("timing.") :], spec)
            if norm is None:
                raise UsageError(f"override {flag!r}: {why}")
            parts = text.split(",")
            if len(parts) != 2:
                raise UsageError(f"override {flag!r}: expected mean_ms,delta_ms such as 100,5, found {text!r}")
            row = (_number(flag, parts[0].strip()), _number(flag, parts[1].strip()))
            for v in row:
                why = _problem("nonneg", v)
                if why is not None:
                    raise UsageError(f"override {flag!r}: {why}")
            timing[norm] = row
        elif key in fields:
            value = _number(flag, text)
            why = _problem(fields[key], value)
            if why is not None:
                raise UsageError(f"override {flag!r}: {key}: {why}")
            link_values[key] = value
        else:
            raise UsageError(
                f"override {flag!r}: {_unknown_field(key, substrate)}, or speed, or timing.from->to (for {hint})"
            )
    try:
        link = cls(**{**dataclasses.asdict(profile.link), **link_values})
    except UsageError as exc:
        raise UsageError(f"overrides {', '.join(map(repr, overrides))}: {exc}") from None
    return Profile(name=profile.name, link=link, timing=MappingProxyType(timing), speed=speed)


# --------------------------------------------------------------------------- summary


def _ms(seconds: float) -> str:
    return f"{seconds * 1000:g} ms"


def describe(profile: Profile) -> str:
    """A one-line human summary of ``profile``."""
    link = profile.link
    if isinstance(link, IrLink):
        bursts = (
            f"GE bursts {link.burst_loss_rate:.1%} (mean {1 / link.ge_p_bad_good:g} msgs)"
            if link.burst_loss_rate > 0 and link.ge_p_bad_good > 0
            else ("GE bursts stuck bad" if link.burst_loss_rate > 0 else "no bursts")
        )
        what = (
            f"IR link: range {link.range_m:g} m, cone {link.cone_deg:g} deg, {link.baud:g} baud, "
            f"base {_ms(link.base_latency_s)}, loss {link.loss:.1%}, {bursts}"
        )
    else:
        tail = (
            f"tail {link.tail_prob:.1%} Pareto({_ms(link.tail_scale_s)}, alpha {link.tail_alpha:g})"
            if link.tail_prob > 0
            else "no tail"
        )
        stalls = (
            f"stalls {link.stall_rate_hz:g}/s for {_ms(link.stall_s)}"
            if link.stall_rate_hz > 0 and link.stall_s > 0
            else "no stalls"
        )
        what = f"WiFi link: latency {_ms(link.latency_s)} +/- {_ms(link.jitter_s)}, {tail}, {stalls}, no loss"
    rows = len(profile.timing)
    return f"{profile.name} ({what}); {rows} timing row{'s' if rows != 1 else ''}; speed x{profile.speed:g}"
