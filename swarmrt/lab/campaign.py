"""A trial campaign: many seeded runs of each design on each substrate, as :class:`TrialResult` rows.

The paper's claim is statistical (the flawed swarm reaches illegal meta-states on both
substrates, more often on the physical one; the corrected one never does), so a campaign
runs ``trials`` seeds per (design, substrate) cell and hands the rows to
:mod:`swarmrt.lab.stats` and :mod:`swarmrt.lab.plots`.  Two engines run a trial:

* ``sim`` -- :func:`sim_trial`: the deterministic simulator (:class:`swarmrt.sim.engine.Sim`),
  the real robot, consensus and supervisor code on a virtual clock;
* ``live`` -- :func:`live_trial`: a real swarm (:class:`swarmrt.runtime.launch.Swarm`), one OS
  process per robot and the supervisor, over Zenoh on loopback.

Both take the timing (``n``, mean, sample std per ``"from->to"``) from the supervisor's
summary and the raw per-transition samples from the robots' own transition records
(:func:`transition_samples`), so the two always describe the same transitions.

Trial seeds are ``seed .. seed + trials - 1`` in every cell (paired designs and
substrates).  A sweep (:data:`SWEEP_GRID`) scales the paper's timing deltas
(``dt_scale``) or sets the one-way link latency (``latency_ms``: the WiFi median delay,
or the IR base latency); sweeps use the sim engine.

This module prints nothing; the command line is :mod:`swarmrt.lab.campaign_runner`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import MAX_ROBOTS, Spec, load_spec
from swarmrt.lab.designs import SPECS_DIR
from swarmrt.lab.stats import TrialResult
from swarmrt.runtime.environment import EnvModel, parse_env_overrides
from swarmrt.runtime.substrate import BUILTIN_PROFILES, IrLink, Profile, WifiLink, load_profile
from swarmrt.runtime.summary import RunCounts
from swarmrt.runtime.timings import untimed_warning

__all__ = [
    "DESIGNS",
    "ENGINES",
    "PSEUDO_LABELS",
    "SUBSTRATES",
    "SWEEP_GRID",
    "SWEEP_NAMES",
    "Task",
    "check_robots",
    "design_label",
    "design_path",
    "is_paper_design",
    "live_trial",
    "plan",
    "run_task",
    "scale_overrides",
    "scaled_profile",
    "sim_trial",
    "timing_from_counts",
    "transition_samples",
    "trial_seeds",
    "untimed_warnings",
]

DESIGNS = ("flawed", "corrected")
SUBSTRATES = BUILTIN_PROFILES
ENGINES = ("sim", "live")
PSEUDO_LABELS = frozenset({"boot", "resync", "stop"})

SWEEP_GRID: Mapping[str, tuple[float, ...]] = MappingProxyType(
    {
        "dt_scale": (0.1, 0.3, 1.0, 3.0, 10.0),
        "latency_ms": (0.5, 2.0, 8.0, 32.0, 128.0),
    }
)
"""The swept parameters and their values (the same grid on both substrates)."""

SWEEP_NAMES: Mapping[str, str] = MappingProxyType({"dt": "dt_scale", "latency": "latency_ms"})
"""The ``--sweep`` names and the parameters they sweep."""


# --------------------------------------------------------------------------- designs


def design_path(name: str) -> Path:
    """``robots/specs/paper_<name>.yaml`` for a design name, or ``name`` itself if it is a spec file."""
    if name in DESIGNS:
        return SPECS_DIR / f"paper_{name}.yaml"
    candidate = SPECS_DIR / f"paper_{name}.yaml"
    path = Path(name)
    with contextlib.suppress(OSError):  # a name too long for the file system is no design either
        if candidate.is_file():
            return candidate
        if path.suffix in (".yaml", ".yml") and path.is_file():
            return path
    raise UsageError(f"unknown design {name!r}: expected {' or '.join(DESIGNS)}, or a spec YAML file")


def is_paper_design(name: str) -> bool:
    """Whether ``name`` is one of the paper's designs, whose tables may speak of "the paper"."""
    return design_path(name).resolve() in {(SPECS_DIR / f"paper_{d}.yaml").resolve() for d in DESIGNS}


def untimed_warnings(tasks: Sequence[Task]) -> list[str]:
    """Per design and substrate of ``tasks``: the events that take the environment's default time, as one line."""
    out: list[str] = []
    for spec_path, substrate, env in dict.fromkeys((t.spec_path, t.substrate, t.env) for t in tasks):
        spec = load_spec(spec_path)
        profile = load_profile(substrate, spec)
        model = parse_env_overrides(EnvModel(speed=profile.speed), env)
        line = untimed_warning(spec, profile, model, sub_flag=False)  # a campaign takes no --sub
        if line is not None and line not in out:
            out.append(line)
    return out


def design_label(name: str) -> str:
    """The design's name in the tables: the name itself, or a spec file's stem."""
    path = Path(name)
    return path.stem if path.suffix in (".yaml", ".yml") else name


def check_substrate(name: str) -> str:
    """``name``, if it is a substrate a campaign runs on; else raise :class:`UsageError`."""
    if name not in SUBSTRATES:
        raise UsageError(f"unknown substrate {name!r}: expected {' or '.join(SUBSTRATES)}")
    return name


def check_robots(robots: int | None, world: bool = False) -> None:
    """Refuse, as :class:`UsageError` naming ``--robots``, a swarm size no trial can run (None: each spec's)."""
    if robots is None:
        return
    if isinstance(robots, bool) or not isinstance(robots, int) or not 2 <= robots <= MAX_ROBOTS:
        raise UsageError(f"--robots {robots!r}: expected 2 to {MAX_ROBOTS} robots (a swarm needs at least 2)")
    if world:
        from swarmrt.sim.engine import check_world_robots

        check_world_robots(robots, "--robots")


def trial_seeds(seed: int, trials: int) -> list[int]:
    """The seeds of every cell: ``seed .. seed + trials - 1``."""
    if trials < 1:
        raise UsageError(f"--trials {trials}: expected at least 1")
    return list(range(seed, seed + trials))


# --------------------------------------------------------------------------- profiles


def _check_positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise UsageError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def scaled_profile(profile: Profile, dt_scale: float | None = None, latency_ms: float | None = None) -> Profile:
    """``profile`` with every timing row's delta times ``dt_scale`` and/or the link latency set.

    ``latency_ms`` sets :attr:`WifiLink.latency_s` (the median one-way delay; ``jitter_s``
    scales with it, so the lognormal keeps its shape) or :attr:`IrLink.base_latency_s`.
    """
    timing = dict(profile.timing)
    if dt_scale is not None:
        k = _check_positive("dt_scale", dt_scale)
        timing = {key: (mean, delta * k) for key, (mean, delta) in timing.items()}
    link: IrLink | WifiLink = profile.link
    if latency_ms is not None:
        s = _check_positive("latency_ms", latency_ms) / 1000.0
        if isinstance(link, WifiLink):
            cv = link.jitter_s / link.latency_s if link.latency_s > 0 else 0.0
            link = dataclasses.replace(link, latency_s=s, jitter_s=cv * s)
        else:
            link = dataclasses.replace(link, base_latency_s=s)
    return Profile(name=profile.name, link=link, timing=MappingProxyType(timing), speed=profile.speed)


def scale_overrides(profile: Profile, dt_scale: float | None = None, latency_ms: float | None = None) -> list[str]:
    """The ``--sub`` override strings that turn ``profile`` into :func:`scaled_profile`'s result.

    For the live engine: ``load_profile(name, spec, scale_overrides(...))`` in every robot
    process equals ``scaled_profile(load_profile(name, spec), ...)``.
    """
    target = scaled_profile(profile, dt_scale, latency_ms)
    out: list[str] = []
    if dt_scale is not None:
        out.extend(f"timing.{key}={mean!r},{delta!r}" for key, (mean, delta) in sorted(target.timing.items()))
    if latency_ms is not None:
        if isinstance(target.link, WifiLink):
            out.append(f"latency_s={target.link.latency_s!r}")
            out.append(f"jitter_s={target.link.jitter_s!r}")
        else:
            out.append(f"base_latency_s={target.link.base_latency_s!r}")
    return out


def _param_args(params: Mapping[str, float]) -> dict[str, float | None]:
    unknown = sorted(set(params) - set(SWEEP_GRID))
    if unknown:
        raise UsageError(f"unknown sweep parameter {unknown[0]!r} (known: {', '.join(SWEEP_GRID)})")
    return {"dt_scale": params.get("dt_scale"), "latency_ms": params.get("latency_ms")}


# --------------------------------------------------------------------------- measurements


def timing_from_counts(counts: RunCounts) -> dict[str, tuple[int, float, float]]:
    """The supervisor's ``timing`` (:attr:`RunCounts.timing`) as ``"from->to" -> (n, mean_ms, std_ms)``."""
    raw = counts.timing or {}
    return {str(key): (int(row["n"]), float(row["mean_ms"]), float(row["std_ms"])) for key, row in sorted(raw.items())}


def transition_samples(records: Iterable[Mapping[str, Any]]) -> dict[str, list[float]]:
    """Raw ms samples per ``"from->to"``: per robot, the time from entering ``src`` to leaving it.

    ``records`` are transition records (``robot``, ``src``, ``dst``, ``label``, ``hlc``,
    ``step``, ``restarts``) in each robot's order.  Times are HLC wall times, as the
    supervisor measures them; ``boot`` starts the clock of the first state, the pseudo
    labels (boot, resync, stop) are never samples, and a sample is taken only when the
    robot's previous record was the entry into ``src`` of the same incarnation with no
    step missing in between (so it equals the supervisor's sample set when no record is lost).
    """
    entered: dict[int, tuple[int, int, str, int]] = {}  # robot -> (restarts, step, state, hlc ns)
    out: dict[str, list[float]] = {}
    for r in records:
        robot = int(r["robot"])
        label = str(r["label"])
        restarts = int(r.get("restarts", 0))
        step = int(r.get("step", -1))
        wall = int(r["hlc"][0])
        src, dst = str(r["src"]), str(r["dst"])
        if label == "boot":
            entered[robot] = (restarts, step, dst, wall)
            continue
        if label in PSEUDO_LABELS:
            continue
        prev = entered.get(robot)
        if prev is not None and prev[0] == restarts and prev[2] == src and (step < 0 or step == prev[1] + 1):
            out.setdefault(f"{src}->{dst}", []).append((wall - prev[3]) / 1e6)
        entered[robot] = (restarts, step, dst, wall)
    return {key: out[key] for key in sorted(out)}


# --------------------------------------------------------------------------- trials


def sim_trial(
    spec: Spec,
    profile: Profile,
    seed: int,
    duration: float,
    params: Mapping[str, float] | None = None,
    world: bool = False,
    *,
    design: str | None = None,
    env: Sequence[str] = (),
    robots: int | None = None,
) -> TrialResult:
    """One trial in the deterministic simulator; ``profile`` is used as given (already scaled).

    ``env`` holds ``--env KEY=VALUE`` overrides of the environment model, as ``swarmrt up`` takes them;
    ``robots`` is the swarm's size (default: the spec's).
    """
    from swarmrt.sim.engine import Sim

    model = parse_env_overrides(EnvModel(speed=profile.speed), env)
    t0 = time.perf_counter()
    result = Sim(spec, profile, robots=robots, seed=seed, world=world, env=model).play(None, duration)
    wall = time.perf_counter() - t0
    counts = RunCounts.from_mapping(result.summary, "the simulator's summary")
    records = [e for e in result.events if e["kind"] == "transition"]
    return _trial(design or spec.name, profile.substrate, seed, counts, records, params, "sim", wall, result.robots)


def live_trial(
    spec_path: str | Path,
    substrate: str,
    seed: int,
    duration: float,
    params: Mapping[str, float] | None = None,
    world: bool = False,
    *,
    design: str | None = None,
    run_dir: str | Path | None = None,
    env: Sequence[str] = (),
    robots: int | None = None,
) -> TrialResult:
    """One trial as real processes over Zenoh on loopback (costs ``duration`` + a few seconds).

    ``params`` reach every robot process as substrate overrides (:func:`scale_overrides`).
    Without ``run_dir`` the run's files go to a temporary directory that is removed after.
    ``robots`` is the swarm's size (default: the spec's).
    """
    from swarmrt.runtime.launch import Swarm, UpOptions
    from swarmrt.runtime.recording import TRANSITION_TOPIC, read_records

    check_substrate(substrate)
    spec = load_spec(spec_path)
    args = _param_args(params or {})
    overrides = (
        scale_overrides(load_profile(substrate, spec), **args) if any(v is not None for v in args.values()) else []
    )
    with tempfile.TemporaryDirectory(prefix="swarmrt-campaign-") as tmp:
        where = Path(run_dir) if run_dir is not None else Path(tmp) / "run"
        opts = UpOptions(
            spec=str(spec_path),
            substrate=substrate,
            seed=seed,
            duration=duration,
            run_dir=str(where),
            sub=overrides,
            env=list(env),
            world=world,
            robots=robots,
        )
        t0 = time.perf_counter()
        swarm = Swarm(opts)
        swarm.run()
        wall = time.perf_counter() - t0
        summary = swarm.result
        assert summary is not None  # run() has finished the swarm
        records: list[dict[str, Any]] = []
        for path in summary.recordings:
            if not Path(path).name.startswith("robot-"):
                continue  # the supervisor's file repeats the robots' records as it received them
            records.extend(rec for topic, rec, _ in read_records(path) if topic == TRANSITION_TOPIC)
    records.sort(key=lambda r: (int(r["robot"]), int(r.get("restarts", 0)), int(r.get("step", 0))))
    return _trial(design or spec.name, substrate, seed, summary.counts, records, params, "live", wall, swarm.k)


def _trial(
    design: str,
    substrate: str,
    seed: int,
    counts: RunCounts,
    records: Iterable[Mapping[str, Any]],
    params: Mapping[str, float] | None,
    engine: str,
    wall: float,
    robots: int,
) -> TrialResult:
    """A trial's row: what the supervisor counted (``counts``) and the raw samples of the robots' ``records``."""
    return TrialResult(
        design=design,
        substrate=substrate,
        seed=seed,
        illegal=int(counts.illegal_meta_states),
        disagreements=int(counts.consensus_disagreements),
        rounds=int(counts.rounds_completed),
        timing=timing_from_counts(counts),
        samples=transition_samples(records),
        params={k: float(v) for k, v in sorted((params or {}).items())},
        engine=engine,
        wall_s=wall,
        robots=robots,
    )


# --------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class Task:
    """One trial to run: a design on a substrate with one seed (and sweep parameters)."""

    design: str  # the label in the tables
    spec_path: str  # the design's spec file
    substrate: str
    seed: int
    duration: float  # seconds of swarm time
    engine: str = "sim"  # sim (the deterministic simulator) or live (processes over Zenoh)
    params: dict[str, float] = field(default_factory=dict)  # the sweep's parameters
    world: bool = False  # the mission in the pymunk world
    env: tuple[str, ...] = ()  # environment overrides KEY=VALUE, as `swarmrt up --env`
    robots: int | None = None  # the swarm's size (None: the spec's)

    @property
    def cell(self) -> tuple[str, str, tuple[tuple[str, float], ...]]:
        """The (design, substrate, params) cell the trial belongs to."""
        return (self.design, self.substrate, tuple(sorted(self.params.items())))


def plan(
    designs: Sequence[str],
    substrates: Sequence[str],
    trials: int,
    *,
    seed: int = 1,
    duration: float = 30.0,
    engine: str = "sim",
    sweep: Sequence[str] = (),
    world: bool = False,
    env: Sequence[str] = (),
    robots: int | None = None,
) -> list[Task]:
    """Every trial of a campaign, cell by cell: the baseline cells, then each sweep value's cells.

    Names are checked here (``UsageError`` naming the bad one): designs (:func:`design_path`),
    substrates, the engine, the sweep names (``dt``, ``latency``), the ``env`` overrides and the
    swarm size ``robots`` (default: each spec's; at least 2, and at most the world server's with
    ``world``).  Sweeps run with the sim engine whatever ``engine`` is.
    """
    parse_env_overrides(EnvModel(), env)
    check_robots(robots, world)
    if engine not in ENGINES:
        raise UsageError(f"unknown engine {engine!r}: expected {' or '.join(ENGINES)}")
    if not designs:
        raise UsageError("no design given")
    if not substrates:
        raise UsageError("no substrate given")
    if not (math.isfinite(duration) and duration > 0):
        raise UsageError(f"--duration {duration!r}: expected a number of seconds > 0")
    paths = {d: str(design_path(d)) for d in designs}
    for s in substrates:
        check_substrate(s)
    params_list: list[tuple[str, dict[str, float]]] = [(engine, {})]
    for name in sweep:
        if name not in SWEEP_NAMES:
            raise UsageError(f"unknown sweep {name!r}: expected {' or '.join(SWEEP_NAMES)}")
        param = SWEEP_NAMES[name]
        params_list.extend(("sim", {param: v}) for v in SWEEP_GRID[param])
    seeds = trial_seeds(seed, trials)
    return [
        Task(design_label(d), paths[d], s, k, duration, eng, dict(p), world, tuple(env), robots)
        for eng, p in params_list
        for d in designs
        for s in substrates
        for k in seeds
    ]


_SPECS: dict[str, Spec] = {}
_PROFILES: dict[tuple[str, str, tuple[tuple[str, float], ...]], Profile] = {}


def run_task(task: Task) -> TrialResult:
    """Run one planned trial with its engine (specs and profiles are loaded once per process)."""
    if task.engine == "live":
        return live_trial(
            task.spec_path,
            task.substrate,
            task.seed,
            task.duration,
            task.params,
            task.world,
            design=task.design,
            env=task.env,
            robots=task.robots,
        )
    spec = _SPECS.get(task.spec_path)
    if spec is None:
        spec = _SPECS[task.spec_path] = load_spec(task.spec_path)
    key = (task.spec_path, task.substrate, tuple(sorted(task.params.items())))
    profile = _PROFILES.get(key)
    if profile is None:
        base = load_profile(task.substrate, spec)
        profile = _PROFILES[key] = scaled_profile(base, **_param_args(task.params))
    logging.getLogger("swarmrt").setLevel(logging.ERROR)
    return sim_trial(
        spec,
        profile,
        task.seed,
        task.duration,
        task.params,
        task.world,
        design=task.design,
        env=task.env,
        robots=task.robots,
    )
