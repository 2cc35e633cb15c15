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

The only I/O is in the explicit writers and readers at the bottom:
:func:`write_csv`, :func:`read_csv`, :func:`write_json`, :func:`read_json`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import operator
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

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
    "as_dict",
    "from_dict",
    "incidence",
    "read_csv",
    "read_json",
    "render_incidence",
    "render_timing_table",
    "substrate_rank",
    "summarize",
    "timing_table",
    "wilson",
    "write_csv",
    "write_json",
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

T = TypeVar("T")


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
        v = _finite("sample", x)
        self.n += 1
        delta = v - self.mean
        self.mean += delta / self.n
        self.m2 += delta * (v - self.mean)

    def extend(self, samples: Iterable[float]) -> None:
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
        return self.m2 / (self.n - 1) if self.n > 1 else 0.0

    @property
    def std(self) -> float:
        return math.sqrt(max(self.variance, 0.0))

    @property
    def pvariance(self) -> float:
        return self.m2 / self.n if self.n > 0 else 0.0

    @property
    def pstd(self) -> float:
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
    seed: int
    illegal: int
    disagreements: int
    rounds: int
    timing: dict[str, tuple[int, float, float]] = field(default_factory=dict)
    samples: dict[str, list[float]] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    engine: str = "sim"
    wall_s: float = 0.0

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

    ``episodes`` sums the illegal episodes over the group's trials.
    """

    design: str
    substrate: str
    engine: str
    params: dict[str, float]
    trials: int
    illegal_trials: int
    episodes: int
    estimate: float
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
    None without a paper row or when the paper's mean is 0).
    """

    design: str
    substrate: str
    engine: str
    params: dict[str, float]
    transition: str
    trials: int
    n: int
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


# --------------------------------------------------------------------------- writers


def as_dict(obj: Any) -> Any:
    """Dataclasses (and lists / tuples / dicts of them) as plain JSON-ready values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: as_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): as_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, where)
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        return {str(k): _convert(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        return [_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ValueError(f"{where}: expected {len(args)} values, got {value!r}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    raise TypeError(f"{where}: unsupported field type {tp!r}")


def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """Rebuild a row or trial dataclass from :func:`as_dict` output (e.g. parsed JSON)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _convert(hints[f.name], data[f.name], f"{cls.__name__}.{f.name}")
    return cls(**kwargs)


def _flat_dict(tp: Any) -> bool:
    """Whether a field type is a dict of scalars, written as one CSV column per key."""
    return typing.get_origin(tp) is dict and typing.get_args(tp)[1] in (int, float, str)


def write_csv(path: str | Path, rows: Sequence[Any], row_type: type | None = None) -> Path:
    """One line per dataclass row; a ``dict[str, scalar]`` field becomes ``field.key`` columns,
    other nested fields one JSON cell each, None an empty cell.  ``row_type`` gives the
    header when ``rows`` is empty (otherwise the file is empty)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    cls = row_type if row_type is not None else (type(rows[0]) if rows else None)
    if cls is None:
        out.write_text("", encoding="utf-8")
        return out
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"write_csv writes dataclass rows, got {cls!r}")
    for r in rows:
        if type(r) is not cls:
            raise TypeError(f"write_csv writes rows of one type, got {type(r).__name__} among {cls.__name__}")
    hints = typing.get_type_hints(cls)
    columns: list[str] = []
    for f in dataclasses.fields(cls):
        if _flat_dict(hints[f.name]):
            keys = sorted({k for r in rows for k in getattr(r, f.name)})
            columns.extend(f"{f.name}.{k}" for k in keys)
        else:
            columns.append(f.name)
    with out.open("w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            cells: list[str] = []
            for f in dataclasses.fields(cls):
                value = getattr(r, f.name)
                if _flat_dict(hints[f.name]):
                    keys = [c.split(".", 1)[1] for c in columns if c.startswith(f.name + ".")]
                    cells.extend("" if k not in value else str(value[k]) for k in keys)
                elif value is None:
                    cells.append("")
                elif isinstance(value, (dict, list, tuple)):
                    cells.append(json.dumps(as_dict(value), sort_keys=True, allow_nan=False))
                else:
                    cells.append(str(value))
            writer.writerow(cells)
    return out


def _parse_cell(tp: Any, text: str, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if text == "" and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _parse_cell(inner[0], text, where)
    try:
        if tp is str:
            return text
        if tp is int:
            return int(text)
        if tp is float:
            return float(text)
        return _convert(tp, json.loads(text), where)
    except (ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"{where}: cannot read {text!r} ({exc})") from None


def read_csv(path: str | Path, cls: type[T]) -> list[T]:
    """The rows :func:`write_csv` wrote, rebuilt as ``cls``."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    rows: list[T] = []
    with Path(path).open(encoding="utf-8", newline="") as fh:
        for lineno, record in enumerate(csv.DictReader(fh), start=2):
            kwargs: dict[str, Any] = {}
            for f in dataclasses.fields(cls):
                tp = hints[f.name]
                where = f"{path}:{lineno}: {f.name}"
                if _flat_dict(tp):
                    vt = typing.get_args(tp)[1]
                    prefix = f.name + "."
                    kwargs[f.name] = {
                        k[len(prefix) :]: _parse_cell(vt, v, where)
                        for k, v in record.items()
                        if k.startswith(prefix) and v != ""
                    }
                elif f.name in record:
                    kwargs[f.name] = _parse_cell(tp, record[f.name], where)
            rows.append(cls(**kwargs))
    return rows


def write_json(path: str | Path, obj: Any) -> Path:
    """``obj`` (rows, a dataclass, or plain data) as indented strict JSON (NaN raises)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(as_dict(obj), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return out


@typing.overload
def read_json(path: str | Path) -> Any: ...
@typing.overload
def read_json(path: str | Path, cls: type[T]) -> list[T]: ...
def read_json(path: str | Path, cls: type[T] | None = None) -> Any:
    """Parsed JSON; with ``cls``, the JSON must be a list of rows, rebuilt as ``cls``."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if cls is None:
        return data
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list of {cls.__name__} rows")
    return [from_dict(cls, d) for d in data]
