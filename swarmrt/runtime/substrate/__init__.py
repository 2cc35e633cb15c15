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

This package is pure: it never reads a clock (times are seconds on the caller's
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

from swarmrt.runtime.substrate._emulation import LOSS_REASONS, Substrate, SubstrateStats
from swarmrt.runtime.substrate._loading import BUILTIN_PROFILES, builtin_profile_path, describe, load_profile
from swarmrt.runtime.substrate._profile import Geometry, IrLink, Pose, Profile, WifiLink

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
