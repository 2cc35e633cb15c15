"""A substrate's profile: its link model (IR or WiFi), its timing matrix and its time-lapse factor, as values.

Each field is checked on construction (:exc:`~swarmrt.core.errors.UsageError` names the
field and what it expects), so a profile that exists is one the emulation can run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from swarmrt.core.errors import UsageError

__all__ = ["Geometry", "IrLink", "Link", "Pose", "Profile", "WifiLink"]

Pose = tuple[float, float, float]  # (x_m, y_m, heading_rad)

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

    range_m: float = 3.0  # the farthest a receiver may be from the sender
    cone_deg: float = 360.0  # full aperture around the sender's heading; 360 = omnidirectional ring
    baud: float = 115200  # 8N1: a frame of n bytes takes n * 10 / baud seconds
    base_latency_s: float = 0.0005  # added to every frame's transmission time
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

    name: str  # the profile's name (a builtin's, or the file's ``name`` or stem)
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

    src_pose: Pose  # the sender's pose
    dst_pose: Pose  # the receiver's pose
    occluded: bool = False  # something solid lies between them
