"""The race of the flawed design, measured and modelled.

The flawed robot has no consensus: a robot that identifies the object becomes a
path finder at once.  Two robots are path finders together (the illegal
meta-state) exactly when a second robot finishes its identification while the
first one is still computing the path.  With ``L_i`` the moment robot i first
sees the object (``locate``), ``D_i`` its identification time and ``PF`` the
first robot's path-finding time, the second robot ``j`` races the first ``i`` iff

    T_i <= T_j < T_i + PF_i,    T = L + D.

The path's delivery latency does not enter: a robot that is identifying when the
path arrives keeps identifying (the path waits in its mailbox), and a robot that
is idle takes the path -- but an idle robot with ``T_j < T_i + PF_i`` cannot
exist, since ``T_j >= L_j`` and the path leaves only at ``T_i + PF_i``.

Two halves, both pure:

* :func:`episodes` reads a simulator event log (:attr:`swarmrt.sim.engine.SimResult.events`,
  best with ``Sim(trace=True)``) and returns, for every episode -- a robot that
  decided first, and every robot that was identifying while it computed -- the
  times that made it: sightings, identification times, when the path was sent,
  when each robot had it (with the substrate's delay and whether a stall held it),
  and the verdict: ``illegal`` (a second decision inside the window),
  ``near-miss`` (a second robot was identifying when the path went out and then
  decided too, ``margin_s`` too late) or ``clean``.
* :func:`episode_race_probability` is the race as a model: a Monte-Carlo over the
  distributions of the sightings, identification and path-finding times (the
  substrate's Table I rows, the environment's ``locate``), and
  :func:`pair_race_normal` its two-robot, normal-approximation closed form
  ``P(|dL + dD| < PF) = 2 Phi(PF / sigma) - 1``, ``sigma^2 = 2 (var L + var D)``,
  which says which quantity decides: the path-finding time against the spread
  of the robots' decision times.

:func:`claim2_crossover_ms` solves the closed form for the sighting spread above
which the physical substrate races more often than the simulation one.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any

__all__ = [
    "Contender",
    "Episode",
    "RaceModel",
    "Receipt",
    "Summary",
    "claim2_crossover_ms",
    "double_finder",
    "episode_race_probability",
    "episodes",
    "lognormal_params",
    "pair_race_normal",
    "race_once",
    "summarise",
    "transition_events",
]

_NORMAL = NormalDist()


# --------------------------------------------------------------------------- the mechanism, from the event log


@dataclass(frozen=True)
class Receipt:
    """When one other robot had the leader's path: it became visible (``arrived``) and was taken (``took``)."""

    robot: int
    arrived: float | None  # seconds since the run started; None without a trace
    delay_s: float | None  # the substrate's delay of that message
    held: bool  # a WiFi stall held it
    took: float | None  # the robot entered path following with this path (None: it never did)


@dataclass(frozen=True)
class Contender:
    """A robot that was identifying the object while the leader computed its path."""

    robot: int
    located: float  # L: when it began identifying (sighted the object), seconds since the run started
    decided: float  # when its identification ended
    outcome: str  # "detect" or "reject" (or "open": still identifying when the run ended)
    margin_s: float  # decided - the leader's send: < 0 means inside the window (a race)


@dataclass(frozen=True)
class Episode:
    """One decision by a leader and what the other robots were doing meanwhile."""

    leader: int
    located: float  # L of the leader
    decided: float  # T of the leader (entered the window state)
    sent: float | None  # the leader left the window state (sent its path); None if the run ended first
    contenders: tuple[Contender, ...]  # the robots identifying while the leader computed its path
    receipts: tuple[Receipt, ...]  # one per other robot, once the path was sent (empty if it never was)
    kind: str  # "illegal", "near-miss" or "clean"

    @property
    def detection_s(self) -> float:
        """The leader's identification time, ``D``."""
        return self.decided - self.located

    @property
    def window_s(self) -> float | None:
        """The leader's path-finding time, ``PF``: the window a second decision races (None: never sent)."""
        return None if self.sent is None else self.sent - self.decided

    @property
    def racers(self) -> tuple[Contender, ...]:
        """The contenders that decided ``detect`` inside the leader's window."""
        return tuple(c for c in self.contenders if c.outcome == "detect" and c.margin_s < 0)

    def as_dict(self) -> dict[str, Any]:
        """This episode as plain data (contenders and receipts as dicts), for a JSON report."""
        return {
            "leader": self.leader,
            "located": self.located,
            "decided": self.decided,
            "sent": self.sent,
            "kind": self.kind,
            "contenders": [c.__dict__ for c in self.contenders],
            "receipts": [r.__dict__ for r in self.receipts],
        }


@dataclass
class _Stay:
    robot: int
    state: str
    start: float
    end: float | None = None
    exit_label: str | None = None
    exit_dst: str | None = None
    entry_label: str = ""


def _stays(events: Iterable[Mapping[str, Any]]) -> list[_Stay]:
    """Every robot's stays in its states, from the transition events (in time order, stable)."""
    trans = sorted((e for e in events if e.get("kind") == "transition"), key=lambda e: float(e["t"]))
    current: dict[int, _Stay] = {}
    out: list[_Stay] = []
    for e in trans:
        robot, t = int(e["robot"]), float(e["t"])
        label, src, dst = str(e["label"]), str(e["src"]), str(e["dst"])
        if label in ("stop", "resync") and src == dst:
            continue
        stay = current.get(robot)
        if stay is not None and (label != "boot"):
            stay.end, stay.exit_label, stay.exit_dst = t, label, dst
        elif stay is not None:  # a restart: the old stay ends without an exit
            stay.end = t
        new = _Stay(robot, dst, t, entry_label=label)
        current[robot] = new
        out.append(new)
    return out


def episodes(
    events: Sequence[Mapping[str, Any]],
    *,
    detection: str = "detection",
    detect: str = "detect",
    window: str = "path_finding",
    following: str = "path_following",
) -> list[Episode]:
    """The episodes of a run: every leader's decision, its contenders, and who had its path when.

    ``window`` is the state a robot is in between deciding and sending its path (in the flawed
    design the state ``detect`` leads to).  A decision that falls inside an earlier leader's
    window (a racer) or that a contender made after it (a near miss) belongs to that leader's
    episode and starts none of its own.
    """
    stays = _stays(events)
    idents = [s for s in stays if s.state == detection]
    windows = sorted((s for s in stays if s.state == window and s.entry_label == detect), key=lambda s: s.start)
    follows = [s for s in stays if s.state == following]
    delivers = sorted(
        (e for e in events if e.get("kind") == "deliver" and e.get("msg") == "PLAIN"), key=lambda e: float(e["at"])
    )
    ident_before: dict[tuple[int, float], _Stay] = {}
    for w in windows:
        prior = [s for s in idents if s.robot == w.robot and s.end is not None and abs(s.end - w.start) < 1e-9]
        if prior:
            ident_before[(w.robot, w.start)] = prior[-1]
    claimed: set[tuple[int, float]] = set()
    out: list[Episode] = []
    for w in windows:
        if (w.robot, w.start) in claimed:
            continue
        ident = ident_before.get((w.robot, w.start))
        located = ident.start if ident is not None else w.start
        sent = w.end if w.exit_label is not None else None
        # a robot takes part until it follows a path (the leader's or a racer's): it sighted the object first
        took: dict[int, float] = {}
        for f in follows:
            if f.robot != w.robot and f.start >= w.start and f.robot not in took:
                took[f.robot] = f.start
        contenders: list[Contender] = []
        for s in idents:
            if s.robot == w.robot or s.start > took.get(s.robot, math.inf):
                continue
            end = s.end if s.end is not None else math.inf
            if end < w.start:
                continue
            if s.exit_dst == window:
                outcome = "detect"
            elif s.exit_label is None:
                outcome = "open"
            else:
                outcome = "reject"
            margin = (end - sent) if sent is not None else -math.inf
            contenders.append(Contender(s.robot, s.start, end, outcome, margin))
            if outcome == "detect":
                claimed.add((s.robot, end))
        receipts: list[Receipt] = []
        if sent is not None:
            for robot in sorted({s.robot for s in stays} - {w.robot}):
                arrived = next(
                    (
                        d
                        for d in delivers
                        if int(d["robot"]) == robot and int(d["sender"]) == w.robot and float(d["at"]) >= sent - 1e-9
                    ),
                    None,
                )
                receipts.append(
                    Receipt(
                        robot,
                        float(arrived["at"]) if arrived else None,
                        float(arrived["delay"]) if arrived else None,
                        bool(arrived["held"]) if arrived else False,
                        took.get(robot),
                    )
                )
        spans = [(w.start, w.end if w.end is not None else math.inf)]
        for c in contenders:
            if c.outcome == "detect":
                own = next((x for x in windows if x.robot == c.robot and abs(x.start - c.decided) < 1e-9), None)
                if own is not None:
                    spans.append((own.start, own.end if own.end is not None else math.inf))
        if _overlap(spans):
            kind = "illegal"
        elif any(c.outcome == "detect" for c in contenders):
            kind = "near-miss"
        else:
            kind = "clean"
        out.append(Episode(w.robot, located, w.start, sent, tuple(contenders), tuple(receipts), kind))
    return out


def double_finder(ep: Episode) -> bool:
    """Two robots became path finders for one object: a race, or a second finder after the first had sent.

    The checker's invariant (``one-path-finder``) counts only the first, the instant two robots are
    path finding together; the paper's wording ("if two or more robots simultaneously detect an
    object, the swarm enters an illegal meta-state") also fits the second, where the swarm ends up
    with two path finders -- and two paths -- for one object.
    """
    return ep.kind in ("illegal", "near-miss")


def transition_events(records: Iterable[Mapping[str, Any]], wall0_ns: int) -> list[dict[str, Any]]:
    """A node's transition records (with ``wall_ns``) as event-log transitions (``t`` in seconds from ``wall0_ns``)."""
    return [
        {
            "kind": "transition",
            "t": (int(r["wall_ns"]) - wall0_ns) / 1e9,
            **{k: v for k, v in r.items() if k != "wall_ns"},
        }
        for r in records
    ]


def _overlap(spans: list[tuple[float, float]]) -> bool:
    """Do any two of the half-open intervals [start, end) overlap?"""
    spans = sorted(spans)
    reach = -math.inf
    for start, end in spans:
        if start < reach:
            return True
        reach = max(reach, end)
    return False


@dataclass(frozen=True)
class Summary:
    """Episodes of many runs, counted."""

    episodes: int  # every episode, each one leader's decision
    illegal: int  # episodes with two path-finding windows overlapping (the illegal meta-state)
    near_miss: int  # episodes with a second path finder only after the leader had sent its path
    contended: int  # episodes with any contender (a second robot identifying during the window)
    sighting_gaps_s: tuple[float, ...] = field(default=())  # |L_j - L_leader| of every contender
    margins_s: tuple[float, ...] = field(default=())  # of every near miss


def summarise(eps: Iterable[Episode]) -> Summary:
    """Count episodes, of one run or many, by kind, and keep the sighting gaps and near-miss margins."""
    eps = list(eps)
    gaps = tuple(abs(c.located - e.located) for e in eps for c in e.contenders)
    margins = tuple(c.margin_s for e in eps for c in e.contenders if c.outcome == "detect" and c.margin_s >= 0)
    return Summary(
        episodes=len(eps),
        illegal=sum(e.kind == "illegal" for e in eps),
        near_miss=sum(e.kind == "near-miss" for e in eps),
        contended=sum(bool(e.contenders) for e in eps),
        sighting_gaps_s=gaps,
        margins_s=margins,
    )


# --------------------------------------------------------------------------- the model


def lognormal_params(mean: float, std: float) -> tuple[float, float]:
    """(mu, sigma) of the lognormal with this mean and standard deviation (as the substrate and environment draw)."""
    if mean <= 0:
        return (-math.inf, 0.0)
    if std <= 0:
        return (math.log(mean), 0.0)
    s2 = math.log1p((std / mean) ** 2)
    return (math.log(mean) - s2 / 2, math.sqrt(s2))


def _draw(rng: random.Random, mean: float, std: float) -> float:
    mu, sigma = lognormal_params(mean, std)
    if mu == -math.inf:
        return 0.0
    return math.exp(mu + sigma * rng.gauss(0.0, 1.0)) if sigma > 0 else mean


@dataclass(frozen=True)
class RaceModel:
    """What the race depends on, in ms (mean, std of a lognormal) -- or, for the sightings, measured offsets.

    ``sighting`` is each robot's delay from the object's appearance to its sighting, drawn
    independently per robot; ``sighting_samples`` (if given) replaces it by resampling measured
    delays.  A robot's identification ends in ``detect`` with probability ``p_detect`` after
    ``detect`` ms (``reject`` ms otherwise).  ``take_ms`` is how long after a path is sent an idle
    robot has taken it (delivery plus processing): a robot that has not sighted the object by then
    follows the path and takes no part.
    """

    robots: int  # how many robots search for the object
    sighting: tuple[float, float]
    detect: tuple[float, float]
    path_finding: tuple[float, float]  # PF: the time from deciding to sending the path
    p_detect: float = 1.0
    reject: tuple[float, float] = (0.0, 0.0)
    take_ms: float = 0.0
    sighting_samples: tuple[float, ...] = ()

    def sight(self, rng: random.Random) -> float:
        """One robot's sighting delay in ms: a measured one resampled if there are any, else a lognormal draw."""
        if self.sighting_samples:
            return rng.choice(self.sighting_samples)
        return _draw(rng, *self.sighting)


def race_once(model: RaceModel, rng: random.Random, per_object: bool = False) -> bool:
    """One Monte-Carlo episode: do two path finders' windows overlap?

    Every robot sights the object and identifies it; the first to detect computes a path; every
    robot that sighted the object before that path reached it identifies on, and if it detects it
    becomes a path finder too (the flawed design).  A race is any two path-finding windows
    ``[T, T + PF)`` that overlap; ``per_object`` counts instead any second path finder for the
    object, overlapping or not (:func:`double_finder`).
    """
    sights = [model.sight(rng) for _ in range(model.robots)]
    decided: list[tuple[float, float]] = []  # (T, L) of every robot that detects
    for sight in sights:
        detects = rng.random() < model.p_detect
        d = _draw(rng, *(model.detect if detects else model.reject))
        if detects:
            decided.append((sight + d, sight))
    if len(decided) < 2:
        return False
    decided.sort()
    first = decided[0][0] + _draw(rng, *model.path_finding)
    spans = [(decided[0][0], first)]
    for t, sight in decided[1:]:
        if sight < first + model.take_ms:
            spans.append((t, t + _draw(rng, *model.path_finding)))
    return len(spans) > 1 if per_object else _overlap(spans)


def episode_race_probability(
    model: RaceModel, n: int = 20000, seed: int = 1, per_object: bool = False
) -> tuple[int, int]:
    """(episodes with a race, episodes) over ``n`` Monte-Carlo episodes (:func:`race_once`), seeded."""
    rng = random.Random(f"race/{seed}")
    hits = sum(race_once(model, rng, per_object) for _ in range(n))
    return hits, n


def pair_race_normal(sighting_std_ms: float, detect_std_ms: float, pf_mean_ms: float) -> float:
    """Two robots that both detect: ``P(|dL + dD| < PF)`` with normal differences (closed form)."""
    sigma = math.sqrt(2.0 * (sighting_std_ms**2 + detect_std_ms**2))
    if sigma == 0:
        return 1.0
    return 2.0 * _NORMAL.cdf(pf_mean_ms / sigma) - 1.0


def claim2_crossover_ms(
    sim_detect_std_ms: float, sim_pf_ms: float, phys_detect_std_ms: float, phys_pf_ms: float
) -> float | None:
    """The per-robot sighting spread (ms) above which the physical substrate races more often (closed form).

    From :func:`pair_race_normal`: physical races more often iff
    ``PF_p / sqrt(s^2 + sD_p^2) > PF_s / sqrt(s^2 + sD_s^2)``.  None if it never does.
    """
    a = phys_pf_ms**2 - sim_pf_ms**2
    b = sim_pf_ms**2 * phys_detect_std_ms**2 - phys_pf_ms**2 * sim_detect_std_ms**2
    if a <= 0:
        return None if b >= 0 else 0.0
    return math.sqrt(max(0.0, b) / a)
