"""Which of a spec's internal events run on a time nobody chose.

A running robot takes each internal event after a time drawn from the substrate
profile's timing matrix T (the spec's ``timing:`` rows for that substrate, the
profile file's, ``--sub timing.A->B=...``) or, without a row, from the
environment model (:class:`~swarmrt.runtime.environment.EnvModel`, with its ``--env``
overrides).  The model names the paper's events (``locate``, ``transported``);
any other event without a row falls back on its one default duration.  A user's
design run that way still runs, but every timing-dependent figure it produces
(rounds, incidence, Table I) then says nothing about the user's robots, so
``up``, ``campaign`` and ``--world`` runs warn, naming the events.

Pure: a spec, a profile and a model in, a sentence out.
"""

from __future__ import annotations

from swarmrt.core.spec import Action, Spec, Transition
from swarmrt.runtime.environment import EnvModel
from swarmrt.runtime.substrate import Profile

__all__ = ["untimed", "untimed_warning"]


def untimed(spec: Spec, profile: Profile, model: EnvModel) -> tuple[Transition, ...]:
    """The internal events with no row in the profile's T and no duration in the environment model."""
    return tuple(
        t
        for t in spec.transitions
        if t.action is Action.EVENT and f"{t.src}->{t.dst}" not in profile.timing and t.label not in model.events
    )


def untimed_warning(spec: Spec, profile: Profile, model: EnvModel, *, sub_flag: bool = True) -> str | None:
    """One line naming the events that take the environment's default time, or None when every one is chosen.

    ``sub_flag``: whether the command at hand takes ``--sub`` (``up`` does, ``campaign`` does not).
    """
    found = untimed(spec, profile, model)
    if not found:
        return None
    mean, std = model.default_ms
    what = ", ".join(f"{t.label} ({t.src}->{t.dst})" for t in found)
    one = found[0]
    sub = f", --sub 'timing.{one.src}->{one.dst}=MEAN,DELTA'" if sub_flag else ""
    verb, each = ("has", "it") if len(found) == 1 else ("have", "each")
    return (
        f"{spec.source}: {spec.name}: {what} {verb} no timing: entry in substrate profile {profile.name!r} and no "
        f"--env duration, so the environment draws {each} from its default {mean:g} ± {std:g} ms "
        f"(give one with a timing: row{sub} or --env {one.label}=MEAN,STD)"
    )
