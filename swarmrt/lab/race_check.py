"""The race model against the simulator: the same timing, two ways of counting races.

:mod:`swarmrt.lab.race` predicts, from a substrate profile and the abstract
environment's ``locate`` distribution, how often one episode (one object) ends
in two path finders.  :func:`measure` runs the deterministic simulator
(:class:`swarmrt.sim.engine.Sim`, traced) over seeds and counts the same thing
in its event logs (:func:`swarmrt.lab.race.episodes`).  :func:`sweep` does both
along a grid, so the model is checked where it is used, and the ``race`` figure
shows which quantity decides.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from swarmrt.core.spec import Spec
from swarmrt.lab.race import RaceModel, Summary, episode_race_probability, episodes, summarise
from swarmrt.lab.stats import wilson
from swarmrt.runtime.environment import EnvModel
from swarmrt.runtime.substrate import IrLink, Profile, WifiLink

__all__ = ["Point", "measure", "model_for", "sweep", "with_detection_spread", "with_sighting"]

PATH_BYTES = 420  # about the size of a sealed path message (for the IR link's serial delay)


def model_for(spec: Spec, profile: Profile, env: EnvModel, robots: int | None = None) -> RaceModel:
    """The race model of the flawed design on ``profile`` with the abstract environment ``env``."""
    t = profile.timing
    detect = t.get("detection->path_finding", (0.0, 0.0))
    reject = t.get("detection->idle", (0.0, 0.0))
    pf = t.get("path_finding->path_following", (0.0, 0.0))
    take = t.get("idle->path_following", (0.0, 0.0))[0]
    link = profile.link
    if isinstance(link, WifiLink):
        take += link.latency_s * 1000.0
    elif isinstance(link, IrLink):
        take += (link.base_latency_s + PATH_BYTES * 10.0 / link.baud) * 1000.0
    wd, wr = env.weight("detect"), env.weight("reject")
    scale = 1.0 / profile.speed
    return RaceModel(
        robots=robots or spec.robots,
        sighting=(env.duration_ms("locate")[0] / env.speed, env.duration_ms("locate")[1] / env.speed),
        detect=(detect[0] * scale, detect[1] * scale),
        path_finding=(pf[0] * scale, pf[1] * scale),
        p_detect=wd / (wd + wr) if wd + wr > 0 else 1.0,
        reject=(reject[0] * scale, reject[1] * scale),
        take_ms=take * scale,
    )


def with_sighting(env: EnvModel, mean_ms: float, std_ms: float) -> EnvModel:
    """``env`` with its sighting (``locate``) delay replaced, so a sweep can vary the robots' sighting spread."""
    return replace(env, events={**env.events, "locate": (mean_ms, std_ms)})


def with_detection_spread(profile: Profile, std_ms: float) -> Profile:
    """``profile`` with the flawed design's identification time spread set (its mean kept)."""
    timing = dict(profile.timing)
    mean, _ = timing["detection->path_finding"]
    timing["detection->path_finding"] = (mean, std_ms)
    return replace(profile, timing=timing)


def measure(
    spec: Spec,
    profile: Profile,
    env: EnvModel,
    seeds: Sequence[int],
    duration: float,
    *,
    world: bool = False,
    first_only: bool = False,
) -> Summary:
    """The episodes of ``len(seeds)`` simulated runs, counted.

    ``first_only`` keeps each run's first episode: the one object every robot searched for from
    the start, idle -- exactly the model's assumptions.  Later episodes also count robots still
    busy with the last object (or with a stale path the flawed design left in their mailbox),
    which the model does not describe.
    """
    from swarmrt.sim.engine import Sim

    eps = []
    for seed in seeds:
        r = Sim(spec, profile, seed=seed, env=env, world=world, trace=True).play(None, duration)
        found = episodes(r.events)
        eps.extend(found[:1] if first_only else found)
    return summarise(eps)


@dataclass(frozen=True)
class Point:
    """One grid point: what the simulator counted, what the model predicts."""

    substrate: str  # the profile's substrate
    sighting_std_ms: float  # the spread of the robots' sighting delays
    detect_std_ms: float  # the spread of the flawed design's identification time
    episodes: int  # episodes the simulator counted
    illegal: int  # of them, those with two path finders' windows overlapping
    model_p: float  # the model's probability that an episode is illegal

    @property
    def sim_p(self) -> float:
        """The simulator's share of illegal episodes (0 without episodes), to set beside ``model_p``."""
        return self.illegal / self.episodes if self.episodes else 0.0

    @property
    def sim_ci(self) -> tuple[float, float]:
        """The Wilson 95 % interval of ``sim_p``: where the model's prediction should fall."""
        _, lo, hi = wilson(self.illegal, self.episodes)
        return lo, hi


def sweep(
    spec: Spec,
    profiles: Sequence[Profile],
    sighting_stds: Sequence[float],
    *,
    detect_stds: Sequence[float | None] = (None,),
    seeds: Sequence[int] = tuple(range(1, 21)),
    duration: float = 30.0,
    sighting_mean_ms: float = 300.0,
    model_n: int = 20000,
    first_only: bool = True,
) -> list[Point]:
    """Simulator and model along sighting spread x identification spread (None: the profile's own)."""
    out: list[Point] = []
    for profile in profiles:
        for dstd in detect_stds:
            prof = profile if dstd is None else with_detection_spread(profile, dstd)
            for s in sighting_stds:
                env = with_sighting(EnvModel(speed=prof.speed), sighting_mean_ms, s)
                got = measure(spec, prof, env, seeds, duration, first_only=first_only)
                hits, n = episode_race_probability(model_for(spec, prof, env), model_n)
                out.append(
                    Point(
                        prof.substrate,
                        s,
                        prof.timing["detection->path_finding"][1],
                        got.episodes,
                        got.illegal,
                        hits / n,
                    )
                )
    return out
