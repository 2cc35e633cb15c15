"""Statistics of a trial campaign: Table I analogue, incidence of illegal meta-states.

Pure functions over :class:`TrialResult` values, independent of how trials ran:

* :func:`wilson` -- the Wilson score interval of a proportion (95 % by default);
* :class:`Running` -- mean and standard deviation by Welford's algorithm, mergeable
  exactly (Chan et al.), so trial summaries pool into campaign summaries without
  keeping the samples;
* :func:`incidence` -- per group (design, substrate, ... ) the trials, the trials with at
  least one illegal meta-state and the Wilson interval of that proportion;
* :func:`timing_table` -- per (substrate, transition) the pooled n / mean / std of the
  transition times, beside the paper's ``[mean, delta]`` and the relative error;
* :func:`agree` -- whether two incidences agree within their intervals (live vs sim).

Standard deviations are *sample* standard deviations (divisor n - 1, as
:func:`statistics.stdev`), and 0.0 when fewer than two samples exist.  A trial's
``timing`` entry ``(n, mean_ms, std_ms)`` uses the same convention.

A field a group does not split on reads ``"*"`` (all values pooled).

Nothing here does I/O: :mod:`swarmrt.lab.records` writes and reads the rows.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

__all__ = [
    "ANY",
    "ENGINES",
    "SUBSTRATE_ORDER",
    "Z95",
    "IncidenceRow",
    "Running",
    "TimingRow",
    "TrialResult",
    "agree",
    "incidence",
    "render_incidence",
    "render_timing_table",
    "substrate_rank",
    "summarize",
    "timing_table",
    "wilson",
]

Z95 = 1.959963984540054
"""The two-sided 95 % standard normal quantile."""

ANY = "*"
"""The value of a field a group does not split on."""

ENGINES = ("sim", "live")

SUBSTRATE_ORDER = ("simulation", "physical")
"""Substrates sort in the paper's order (Table I), others after them by name."""

Paper = Mapping[str, Mapping[str, tuple[float, float]]]
"""substrate -> "from->to" -> (mean_ms, delta_ms), as ``Spec.timing``."""


# --------------------------------------------------------------------------- proportions


def substrate_rank(name: str) -> tuple[int, str]:
    """Sort key of a substrate: the paper's order first, then by name."""
    return (SUBSTRATE_ORDER.index(name) if name in SUBSTRATE_ORDER else len(SUBSTRATE_ORDER), name)


def _count(name: str, value: object) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    try:
        n = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}") from None
    if n < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(n)


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float, float]:
    """The proportion ``successes / n`` and its Wilson score interval: ``(estimate, low, high)``.

    ``n == 0`` gives ``(0.0, 0.0, 1.0)``: no trials, no information.  ``low`` is exactly 0.0
    when there are no successes and ``high`` exactly 1.0 when all trials succeed.
    """
    s = _count("successes", successes)
    m = _count("n", n)
    if s > m:
        raise ValueError(f"successes must be <= n, got successes={successes!r} > n={n!r}")
    if isinstance(z, bool) or not isinstance(z, (int, float)) or not math.isfinite(z) or z <= 0:
        raise ValueError(f"z must be a finite number > 0, got {z!r}")
    if m == 0:
        return (0.0, 0.0, 1.0)
    p = s / m
    z2 = z * z
    denom = 1.0 + z2 / m
    centre = (p + z2 / (2 * m)) / denom
    half = (z / denom) * math.sqrt(p * (1.0 - p) / m + z2 / (4.0 * m * m))
    low = 0.0 if s == 0 else max(0.0, centre - half)
    high = 1.0 if s == m else min(1.0, centre + half)
    return (p, low, high)


# --------------------------------------------------------------------------- mean and std


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(slots=True)
class Running:
    """Count, mean and sum of squared deviations (``m2``) of a stream of numbers (Welford).

    ``std`` is the sample standard deviation (n - 1); ``pstd`` the population one (n).
    :meth:`merge` combines two accumulators exactly, as if their samples were concatenated.
    """

    n: int = 0
    mean: float = 0.0
    m2: float = 0.0

    @classmethod
    def from_samples(cls, samples: Iterable[float]) -> Running:
        """The accumulator of ``samples`` (each finite, else ValueError)."""
        acc = cls()
        acc.extend(samples)
        return acc

    @classmethod
    def from_stats(cls, n: int, mean: float, std: float) -> Running:
        """The accumulator of ``n`` samples with this mean and *sample* std (ignored for n < 2)."""
        k = _count("n", n)
        if k == 0:
            return cls()
        mu = _finite("mean", mean)
        sd = _finite("std", std)
        if sd < 0:
            raise ValueError(f"std must be >= 0, got {std!r}")
        return cls(n=k, mean=mu, m2=sd * sd * (k - 1) if k > 1 else 0.0)

    def add(self, x: float) -> None:
        """Take in one sample ``x`` (finite, else ValueError)."""
        v = _finite("sample", x)
        self.n += 1
        delta = v - self.mean
        self.mean += delta / self.n
        self.m2 += delta * (v - self.mean)

    def extend(self, samples: Iterable[float]) -> None:
        """Take in each of ``samples``, in order."""
        for x in samples:
            self.add(x)

    def merge(self, other: Running) -> Running:
        """A new accumulator holding both streams; neither operand changes."""
        if other.n == 0:
            return Running(self.n, self.mean, self.m2)
        if self.n == 0:
            return Running(other.n, other.mean, other.m2)
        n = self.n + other.n
        delta = other.mean - self.mean
        mean = self.mean + delta * other.n / n
        m2 = self.m2 + other.m2 + delta * delta * self.n * other.n / n
        return Running(n, mean, m2)

    @property
    def variance(self) -> float:
        """The sample variance (divisor n - 1; 0.0 for fewer than two samples)."""
        return self.m2 / (self.n - 1) if self.n > 1 else 0.0

    @property
    def std(self) -> float:
        """The sample standard deviation (divisor n - 1; 0.0 for fewer than two samples)."""
        return math.sqrt(max(self.variance, 0.0))

    @property
    def pvariance(self) -> float:
        """The population variance (divisor n; 0.0 without samples)."""
        return self.m2 / self.n if self.n > 0 else 0.0

    @property
    def pstd(self) -> float:
        """The population standard deviation (divisor n; 0.0 without samples)."""
        return math.sqrt(max(self.pvariance, 0.0))

    def as_tuple(self) -> tuple[int, float, float]:
        """``(n, mean, std)`` in the convention of :attr:`TrialResult.timing`."""
        return (self.n, self.mean, self.std)


def summarize(samples: Mapping[str, Iterable[float]]) -> dict[str, tuple[int, float, float]]:
    """Per transition ``(n, mean, sample std)`` of raw samples, for :attr:`TrialResult.timing`."""
    return {key: Running.from_samples(xs).as_tuple() for key, xs in samples.items()}


# --------------------------------------------------------------------------- trials


@dataclass(frozen=True)
class TrialResult:
    """One trial of one design on one substrate.

    ``illegal`` counts illegal meta-state episodes; ``timing`` maps ``"from->to"`` to
    ``(n, mean_ms, std_ms)`` (sample std); ``samples`` holds the raw ms samples per
    transition (possibly empty); ``params`` the sweep parameters (``{"dt_scale": 2.0}``).
    """

    design: str
    substrate: str
    seed: int  # the trial's seed
    illegal: int
    disagreements: int  # rounds whose robots disagreed on the master
    rounds: int  # consensus rounds completed
    timing: dict[str, tuple[int, float, float]] = field(default_factory=dict)
    samples: dict[str, list[float]] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    engine: str = "sim"  # one of ENGINES: the simulator or real processes
    wall_s: float = 0.0  # the trial's wall-clock duration, in seconds
    robots: int = 0  # robots in the swarm that ran (0: not recorded)

    def __post_init__(self) -> None:
        for name in ("illegal", "disagreements", "rounds"):
            _count(name, getattr(self, name))
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")


# --------------------------------------------------------------------------- incidence

_FIELDS = ("design", "substrate", "engine")


@dataclass(frozen=True)
class IncidenceRow:
    """Trials of one group, those with >= 1 illegal meta-state, and the Wilson interval.

    ``design``, ``substrate`` and ``engine`` name the group (``"*"``: a field it does not
    split on); ``episodes`` sums the illegal episodes over the group's trials; ``low`` and
    ``high`` bound the Wilson interval around ``estimate``.
    """

    design: str
    substrate: str
    engine: str
    params: dict[str, float]  # the sweep parameters the group splits on
    trials: int
    illegal_trials: int  # the trials with at least one illegal meta-state
    episodes: int
    estimate: float  # the proportion illegal_trials / trials
    low: float
    high: float


def _group_key(r: TrialResult, by: Sequence[str]) -> tuple[str, str, str, tuple[tuple[str, float], ...]]:
    fields = {f: (getattr(r, f) if f in by else ANY) for f in _FIELDS}
    params: dict[str, float] = {}
    for name in by:
        if name in _FIELDS:
            continue
        if name == "params":
            params.update(r.params)
        elif name in r.params:
            params[name] = r.params[name]
        else:
            raise ValueError(
                f"trial design={r.design!r} substrate={r.substrate!r} seed={r.seed} has no parameter {name!r}"
            )
    return (fields["design"], fields["substrate"], fields["engine"], tuple(sorted(params.items())))


def incidence(
    results: Iterable[TrialResult], by: Sequence[str] = ("design", "substrate"), z: float = Z95
) -> list[IncidenceRow]:
    """Incidence of illegal meta-states per group, sorted by group.

    ``by`` names ``design``, ``substrate``, ``engine``, ``params`` (every sweep parameter
    of the trial) or a parameter name (``dt_scale``: trials without it raise ValueError).
    """
    if isinstance(by, str):
        raise ValueError(f"by must be a sequence of names, got the string {by!r}")
    groups: dict[tuple[str, str, str, tuple[tuple[str, float], ...]], list[TrialResult]] = {}
    for r in results:
        groups.setdefault(_group_key(r, by), []).append(r)
    rows = []
    for key in sorted(groups, key=lambda k: (k[0], substrate_rank(k[1]), k[2], k[3])):
        members = groups[key]
        hits = sum(1 for r in members if r.illegal > 0)
        est, low, high = wilson(hits, len(members), z)
        rows.append(
            IncidenceRow(
                design=key[0],
                substrate=key[1],
                engine=key[2],
                params=dict(key[3]),
                trials=len(members),
                illegal_trials=hits,
                episodes=sum(r.illegal for r in members),
                estimate=est,
                low=low,
                high=high,
            )
        )
    return rows


def agree(a: IncidenceRow, b: IncidenceRow) -> bool:
    """Whether the two intervals overlap (a screen for live vs sim, not a significance test).

    A group with no trials has the interval [0, 1] and agrees with everything.
    """
    return a.low <= b.high and b.low <= a.high


# --------------------------------------------------------------------------- timing


@dataclass(frozen=True)
class TimingRow:
    """Pooled transition times of one (substrate, transition), beside the paper's numbers.

    ``trials`` counts the trials that observed the transition; ``std_ms`` is the pooled
    sample std; ``rel_error`` is ``(mean_ms - paper_mean_ms) / paper_mean_ms`` (signed;
    None without a paper row or when the paper's mean is 0).  ``design``, ``substrate`` and
    ``engine`` name the group (``"*"``: a field it does not split on); ``paper_mean_ms`` and
    ``paper_delta_ms`` are the paper's ``[mean, delta]`` (None: no paper row).
    """

    design: str
    substrate: str
    engine: str
    params: dict[str, float]  # the sweep parameters the group splits on
    transition: str
    trials: int
    n: int  # the samples pooled
    mean_ms: float
    std_ms: float
    paper_mean_ms: float | None = None
    paper_delta_ms: float | None = None
    rel_error: float | None = None


def timing_table(
    results: Iterable[TrialResult], paper: Paper | None = None, by: Sequence[str] = ("substrate",)
) -> list[TimingRow]:
    """Per (substrate, transition) the exactly pooled n / mean / std over all trials.

    Pooling combines counts, means and sums of squares (not a mean of means).  ``by``
    takes the names :func:`incidence` takes (``design``, ``engine``, ``params``, a
    parameter name); the paper row is looked up by substrate.  Sweep trials scale the
    timing, so give Table I the baseline trials only, or split by ``params``.
    Entries with n == 0 contribute nothing; transitions never observed get no row.
    """
    if isinstance(by, str):
        raise ValueError(f"by must be a sequence of names, got the string {by!r}")
    pooled: dict[tuple[str, str, str, tuple[tuple[str, float], ...], str], tuple[int, Running]] = {}
    for r in results:
        group = _group_key(r, by)
        for transition, (n, mean, std) in r.timing.items():
            acc = Running.from_stats(n, mean, std)
            if acc.n == 0:
                continue
            key = (*group, transition)
            trials, total = pooled.get(key, (0, Running()))
            pooled[key] = (trials + 1, total.merge(acc))
    rows = []
    for key in sorted(pooled, key=lambda k: (k[0], substrate_rank(k[1]), k[2], k[3], k[4])):
        trials, acc = pooled[key]
        ref = paper.get(key[1], {}).get(key[4]) if paper is not None else None
        pm, pd = (float(ref[0]), float(ref[1])) if ref is not None else (None, None)
        rel = (acc.mean - pm) / pm if pm else None
        rows.append(
            TimingRow(
                design=key[0],
                substrate=key[1],
                engine=key[2],
                params=dict(key[3]),
                transition=key[4],
                trials=trials,
                n=acc.n,
                mean_ms=acc.mean,
                std_ms=acc.std,
                paper_mean_ms=pm,
                paper_delta_ms=pd,
                rel_error=rel,
            )
        )
    return rows


# --------------------------------------------------------------------------- text tables


def _table(header: Sequence[str], body: Sequence[Sequence[str]], right: set[int]) -> str:
    widths = [max(len(h), *(len(row[i]) for row in body)) if body else len(h) for i, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        out = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))]
        return "  ".join(out).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(row) for row in body)]) + "\n"


def _num(x: float) -> str:
    return f"{x:.2f}"


def _params_text(params: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in sorted(params.items()))


def render_timing_table(rows: Sequence[TimingRow], reference: str = "paper") -> str:
    """A fixed-width table: measured ``mean ± std`` beside the reference ``mean ± delta`` (ms).

    The reference column is the specs' ``timing:`` rows: Table I of the paper for its designs
    (``reference="paper"``), what the user wrote for theirs (e.g. ``reference="spec timing"``).
    """
    show_design = any(r.design != ANY for r in rows)
    show_engine = any(r.engine != ANY for r in rows)
    show_params = any(r.params for r in rows)
    header = [
        *(["design"] if show_design else []),
        "substrate",
        *(["engine"] if show_engine else []),
        *(["params"] if show_params else []),
        "transition",
        "trials",
        "n",
        "measured (ms)",
        f"{reference} (ms)",
        "rel. error",
    ]
    body = []
    for r in rows:
        paper = f"{_num(r.paper_mean_ms)} ± {_num(r.paper_delta_ms or 0.0)}" if r.paper_mean_ms is not None else "-"
        rel = f"{r.rel_error:+.1%}" if r.rel_error is not None else "-"
        body.append(
            [
                *([r.design] if show_design else []),
                r.substrate,
                *([r.engine] if show_engine else []),
                *([_params_text(r.params)] if show_params else []),
                r.transition,
                str(r.trials),
                str(r.n),
                f"{_num(r.mean_ms)} ± {_num(r.std_ms)}",
                paper,
                rel,
            ]
        )
    first = len(header) - 5
    return _table(header, body, right=set(range(first, len(header))))


def render_incidence(rows: Sequence[IncidenceRow]) -> str:
    """A fixed-width table of the incidence of illegal meta-states with 95 % Wilson intervals."""
    show_engine = any(r.engine != ANY for r in rows)
    show_params = any(r.params for r in rows)
    header = [
        "design",
        "substrate",
        *(["engine"] if show_engine else []),
        *(["params"] if show_params else []),
        "trials",
        "illegal",
        "episodes",
        "incidence",
        "95% CI",
    ]
    body = [
        [
            r.design,
            r.substrate,
            *([r.engine] if show_engine else []),
            *([_params_text(r.params)] if show_params else []),
            str(r.trials),
            str(r.illegal_trials),
            str(r.episodes),
            f"{r.estimate:.3f}",
            f"[{r.low:.3f}, {r.high:.3f}]",
        ]
        for r in rows
    ]
    first = len(header) - 5
    return _table(header, body, right=set(range(first, len(header))))
