"""Nemesis fuzzing (:mod:`swarmrt.sim.fuzz`, ``swarmrt fuzz``): schedules, judging, the broken variants, shrinking.

Every seed runs in the deterministic simulator (about 14 seeds a second); the CLI tests run
``python -m swarmrt fuzz`` in a subprocess as a user does.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import logging
import os
import re
import signal
import subprocess
import sys
from collections.abc import Generator, Iterator
from pathlib import Path

import pytest
import yaml

from swarmrt.core.consensus import Variant
from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Spec, load_spec
from swarmrt.core.units import Runner, in_order
from swarmrt.runtime.cluster import DaskRunner
from swarmrt.runtime.judge import SAFETY_VERDICTS
from swarmrt.runtime.substrate import Profile, load_profile
from swarmrt.sim.fuzz import FAULTS, FuzzConfig, Outcome, run_seed, schedule, seeds_of, shrink, to_yaml
from swarmrt.sim.fuzz_runner import _one
from swarmrt.sim.scenario import Scenario, load_scenario, parse_scenario

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = "robots/specs/paper_corrected.yaml"
FLAWED = "robots/specs/paper_flawed.yaml"
BROKEN = [v for v in Variant if v is not Variant.CORRECT]
MAX_SEEDS = 1000


@pytest.fixture(autouse=True)
def quiet_logs() -> Iterator[None]:
    """Every fault carried out logs a line; thousands of them are expected here."""
    loggers = [logging.getLogger(n) for n in ("swarmrt", "world", "robots")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    yield
    for lg, lv in zip(loggers, levels, strict=True):
        lg.setLevel(lv)


@pytest.fixture(scope="module")
def spec() -> Spec:
    return load_spec(ROOT / CORRECTED)


@pytest.fixture(scope="module")
def physical(spec: Spec) -> Profile:
    return load_profile("physical", spec)


def fuzz(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``python -m swarmrt fuzz ARGS`` from the checkout; its process group is killed if it overruns."""
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmrt", "fuzz", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate(timeout=10)
        pytest.fail(f"swarmrt fuzz {' '.join(args)} overran {timeout} s:\n{out[-2000:]}\n{err[-2000:]}")
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


# --------------------------------------------------------------------------- schedules


SEQUENTIAL = [
    FuzzConfig(overlap=0.0),
    FuzzConfig(duration=10, fair_at=5, max_for=1.0, overlap=0.0),
    FuzzConfig(faults=("kill", "partition"), overlap=0.0),
    FuzzConfig(duration=60, fair_at=50, start=3.0, gap=(0.01, 0.05), max_for=10, overlap=0.0),
]
CONFIGS = [FuzzConfig(), FuzzConfig(faults=("kill", "partition")), FuzzConfig(overlap=1.0), *SEQUENTIAL]
CONFIG_IDS = ["default", "kill-partition", "always-overlap", "seq", "seq-short", "seq-kill-partition", "seq-dense"]


def test_schedule_is_deterministic_and_differs_between_seeds() -> None:
    cfg = FuzzConfig()
    for seed in (1, 2, 9, 389, 10**9):
        assert schedule(seed, 3, cfg) == schedule(seed, 3, cfg)
    assert len({repr(schedule(s, 3, cfg).steps) for s in range(1, 51)}) == 50


@pytest.mark.parametrize("cfg", CONFIGS, ids=CONFIG_IDS)
@pytest.mark.parametrize("k", [2, 3, 5])
def test_schedule_steps_are_healed_by_fair_at_and_of_the_configured_kinds(cfg: FuzzConfig, k: int) -> None:
    seen: set[str] = set()
    overlaps = 0
    for seed in range(1, 301):
        sc = schedule(seed, k, cfg)
        assert sc.steps, f"seed {seed}: no faults at all"
        assert sc.checks.live_within_s == cfg.live_s
        assert len({s.id for s in sc.steps}) == len(sc.steps)
        for s in sc.steps:
            assert s.do in cfg.faults, (seed, s)
            assert s.for_s is not None, (seed, s)
            assert s.for_s > 0.05, (seed, s)
            assert s.at >= cfg.start, (seed, s)
            assert s.at + s.for_s <= cfg.fair_at + 1e-9, f"seed {seed}: {s.describe()} ends after {cfg.fair_at}"
            assert s.when_state is None
            for key in ("robot", "isolate"):
                if key in s.args:
                    assert 0 <= s.args[key] < k, (seed, s)
            seen.add(s.do)
        for a, b in itertools.pairwise(sc.steps):
            assert a.for_s is not None
            assert a.at <= b.at, f"seed {seed}: {b.describe()} starts before {a.describe()}"
            if a.at + a.for_s > b.at + 1e-9:
                overlaps += 1
            elif cfg.overlap == 0.0:
                assert a.at + a.for_s + cfg.gap[0] <= b.at + 1e-6, f"seed {seed}: {a.describe()} too close to {b.id}"
    assert seen == set(cfg.faults)  # every kind asked for does come up
    if cfg.overlap == 0.0:
        assert overlaps == 0, "overlap=0: one fault after another, never two at once"
    else:
        assert overlaps > 0, f"overlap={cfg.overlap}: faults compose"


def test_schedule_round_trips_through_yaml() -> None:
    """A schedule written as a scenario file parses back to the same steps (jitter 0 is left out, the default)."""
    cfg = FuzzConfig()

    def norm(sc: Scenario) -> list[tuple[object, ...]]:
        out = []
        for s in sc.steps:
            args = {k: v for k, v in s.args.items() if not (k == "jitter" and v == 0)}
            out.append((s.id, s.at, s.do, args, s.for_s))
        return out

    for seed in range(1, 201):
        sc = schedule(seed, 3, cfg)
        back = parse_scenario(yaml.safe_load(to_yaml(sc, CORRECTED, "physical", seed, cfg.duration, "correct")))
        assert norm(back) == norm(sc), seed
        assert back.checks.live_within_s == cfg.live_s


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"faults": ("loss", "bogus")}, "unknown bogus"),
        ({"faults": ()}, r"\(none given\)"),
        ({"fair_at": 30.0}, "fair_at 30 s must lie within the run of 30 s"),
        ({"fair_at": 40.0}, "fair_at 40 s"),
        ({"fair_at": 0.0}, "fair_at 0 s"),
        ({"fair_at": -1.0}, "fair_at -1 s"),
        ({"duration": 10.0}, "fair_at 18 s must lie within the run of 10 s"),
    ],
)
def test_fuzz_config_validation(kwargs: dict[str, object], fragment: str) -> None:
    with pytest.raises(UsageError, match=fragment):
        FuzzConfig(**kwargs)  # type: ignore[arg-type]


def test_fuzz_config_error_names_the_known_faults() -> None:
    with pytest.raises(UsageError) as e:
        FuzzConfig(faults=("nope",))
    for f in FAULTS:
        assert f in str(e.value)


def test_seeds_of() -> None:
    assert list(seeds_of(5, 3)) == [5, 6, 7]
    with pytest.raises(UsageError, match="at least 1"):
        seeds_of(1, 0)


# --------------------------------------------------------------------------- the corrected design and the broken ones


def sweep(
    variant: Variant, seeds: range, runner: Runner, *, stop_at_first: bool
) -> Generator[tuple[int, bool, str, str, int], None, None]:
    """``run_seed`` over ``seeds`` in seed order, on ``runner``'s workers (the units of ``swarmrt fuzz --jobs``)."""
    spec = load_spec(ROOT / CORRECTED)
    one = functools.partial(_one, spec, load_profile("physical", spec), FuzzConfig(), variant.value, None)
    with contextlib.closing(runner.run(one, seeds, name=str, chunk=8)) as results:
        for out in in_order(results):  # in order: the first failure is the lowest seed
            yield out[:5]
            if stop_at_first and not out[1]:
                return  # closing the results cancels the seeds not yet run


def test_corrected_design_passes_seeds_1_to_150(local_runner: DaskRunner) -> None:
    results = list(sweep(Variant.CORRECT, range(1, 151), local_runner, stop_at_first=False))
    assert [r[0] for r in results] == list(range(1, 151))
    failed = [(seed, why, detail) for seed, ok, why, detail, _ in results if not ok]
    assert failed == []
    assert sum(r[4] for r in results) >= 150 * 3, "the swarm made progress under the faults"


@functools.cache
def first_failure(variant: Variant, runner: Runner) -> tuple[int, str, str] | None:
    """The lowest failing seed of ``variant`` in 1..MAX_SEEDS (seed, why, detail), or None (``runner`` runs them)."""
    with contextlib.closing(sweep(variant, range(1, MAX_SEEDS + 1), runner, stop_at_first=True)) as results:
        for seed, ok, why, detail, _ in results:
            if not ok:
                return seed, why, detail
    return None


@pytest.mark.parametrize("variant", BROKEN, ids=[v.value for v in BROKEN])
def test_each_broken_variant_is_found_within_1000_seeds(
    spec: Spec, physical: Profile, variant: Variant, local_runner: DaskRunner
) -> None:
    found = first_failure(variant, local_runner)
    assert found is not None, f"{variant.value}: not found in seeds 1..{MAX_SEEDS}"
    seed, why, detail = found
    assert why in SAFETY_VERDICTS or why == "liveness", found
    # a finding of the variant, not of the judge: the correct protocol passes the same seed
    c = run_seed(spec, physical, seed, FuzzConfig())
    assert c.ok, f"{variant.value} first failed at seed {seed} ({why}), but so does the correct protocol ({c.why})"
    # and the failure reproduces in this process
    again = run_seed(spec, physical, seed, FuzzConfig(), variant=variant)
    assert (again.ok, again.why, again.detail) == (False, why, detail), f"{variant.value} seed {seed}"
    print(f"{variant.value}: found at seed {seed} ({why}: {detail})")


# --------------------------------------------------------------------------- shrinking and replaying


@pytest.fixture(scope="module")
def ack_twice(spec: Spec, physical: Profile, local_runner: DaskRunner) -> tuple[Outcome, Scenario, int]:
    """The first failing ack-twice seed (seed 9 with the sequential schedules, 40 once faults overlap), shrunk."""
    found = first_failure(Variant.ACK_TWICE, local_runner)
    assert found is not None, "ack-twice: not found"
    cfg = FuzzConfig()
    o = run_seed(spec, physical, found[0], cfg, variant=Variant.ACK_TWICE)

    def rerun(sc: Scenario) -> Outcome:
        return run_seed(spec, physical, o.seed, cfg, variant=Variant.ACK_TWICE, scenario=sc)

    small, runs = shrink(o, rerun, budget=150)
    return o, small, runs


def test_ack_twice_failure_is_two_masters(ack_twice: tuple[Outcome, Scenario, int]) -> None:
    o, _, _ = ack_twice
    assert not o.ok
    assert o.why == "two-masters", (o.why, o.detail)
    assert len(o.scenario.steps) >= 2


def test_shrink_keeps_fewer_steps_that_fail_the_same_way(
    spec: Spec, physical: Profile, ack_twice: tuple[Outcome, Scenario, int]
) -> None:
    o, small, runs = ack_twice
    assert 0 < runs <= 150
    assert len(small.steps) < len(o.scenario.steps)
    assert {s.id for s in small.steps} <= {s.id for s in o.scenario.steps}
    for s in small.steps:  # the shrunk steps are the original ones, durations at most as long
        orig = next(x for x in o.scenario.steps if x.id == s.id)
        assert (s.do, s.at, dict(s.args)) == (orig.do, orig.at, dict(orig.args))
        assert s.for_s is not None
        assert orig.for_s is not None
        assert s.for_s <= orig.for_s
    again = run_seed(spec, physical, o.seed, FuzzConfig(), variant=Variant.ACK_TWICE, scenario=small)
    assert not again.ok
    assert again.why == o.why
    # deterministic: the same shrunk schedule, the same run
    twice = run_seed(spec, physical, o.seed, FuzzConfig(), variant=Variant.ACK_TWICE, scenario=small)
    assert twice.result.digest() == again.result.digest()


def test_shrunk_yaml_reproduces_the_failure(
    spec: Spec, physical: Profile, ack_twice: tuple[Outcome, Scenario, int]
) -> None:
    o, small, _ = ack_twice
    cfg = FuzzConfig()
    text = to_yaml(small, CORRECTED, "physical", o.seed, cfg.duration, "ack-twice")
    doc = yaml.safe_load(text)
    assert doc["swarm"] == {
        "spec": CORRECTED,
        "substrate": "physical",
        "seed": o.seed,
        "duration": cfg.duration,
        "variant": "ack-twice",
    }
    back = parse_scenario(doc)
    replayed = run_seed(spec, physical, o.seed, cfg, variant=Variant(back.swarm["variant"]), scenario=back)
    assert not replayed.ok
    assert replayed.why == o.why
    direct = run_seed(spec, physical, o.seed, cfg, variant=Variant.ACK_TWICE, scenario=small)
    assert replayed.result.digest() == direct.result.digest()


def test_shrink_respects_its_budget(spec: Spec, physical: Profile, ack_twice: tuple[Outcome, Scenario, int]) -> None:
    o, _, _ = ack_twice
    calls = []

    def rerun(sc: Scenario) -> Outcome:
        calls.append(sc)
        return run_seed(spec, physical, o.seed, FuzzConfig(), variant=Variant.ACK_TWICE, scenario=sc)

    small, runs = shrink(o, rerun, budget=2)
    assert runs == len(calls) <= 2
    assert len(small.steps) <= len(o.scenario.steps)


# --------------------------------------------------------------------------- the CLI


SUMMARY = re.compile(
    r"^fuzz: (\d+) seed\(s\) from (\d+) of (\S+) \((\S+), (\S+)\): (\d+) failed, \d+ rounds, "
    r"\d+ s of swarm time in [\d.]+ s \(\d+x real time, [\d.]+ seeds/s\)$",
    re.M,
)


def test_cli_corrected_design_20_seeds_passes(tmp_path: Path) -> None:
    out = tmp_path / "failures"
    p = fuzz("--seeds", "20", "--quiet", "--out", str(out), "--progress", "0.05")
    assert p.returncode == 0, p.stdout + p.stderr
    # off a terminal, a heartbeat on stderr instead of the bar
    beats = [line for line in p.stderr.splitlines() if line.startswith("fuzz: ")]
    assert beats, p.stderr
    assert all(re.fullmatch(r"fuzz: \d+/20 seeds, [\d.]+ seeds/s, [\d.]+ GB, \d+ s", b) for b in beats), beats
    m = SUMMARY.search(p.stdout)
    assert m, p.stdout
    assert m.groups() == ("20", "1", "paper-corrected", "correct", "physical", "0")
    assert "FAILED" not in p.stdout
    assert not out.exists() or not any(out.iterdir())


def test_cli_minority_fails_prints_replay_writes_shrunk_yaml_and_replays(tmp_path: Path) -> None:
    out = tmp_path / "failures"
    p = fuzz("--variant", "minority", "--seeds", "50", "--quiet", "--out", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    m = SUMMARY.search(p.stdout)
    assert m, p.stdout
    assert m.group(4) == "minority", p.stdout
    assert int(m.group(6)) == 1, p.stdout  # --stop-after 1 by default
    r = re.search(r"replay: swarmrt fuzz --seeds 1 --start (\d+) --variant minority$", p.stdout, re.M)
    assert r, p.stdout
    seed = int(r.group(1))
    w = re.search(rf"^seed {seed} FAILED: ([a-z-]+): ", p.stdout, re.M)
    assert w, p.stdout
    assert w.group(1) in SAFETY_VERDICTS, p.stdout  # minority elects two masters: a safety failure
    why = w.group(1)
    path = out / f"minority-seed-{seed}.yaml"
    assert path.is_file(), (list(out.iterdir()) if out.exists() else None, p.stdout)
    assert f"replay the shrunk schedule: swarmrt fuzz --replay {path}" in p.stdout
    sc = load_scenario(path)
    assert sc.swarm["seed"] == seed
    assert sc.swarm["variant"] == "minority"
    assert sc.steps
    m2 = re.search(r"shrunk from (\d+) to (\d+) fault\(s\)", p.stdout)
    assert m2
    assert int(m2.group(2)) == len(sc.steps) <= int(m2.group(1))
    # the shrunk file replays the failure
    again = fuzz("--replay", str(path))
    assert again.returncode == 1, again.stdout + again.stderr
    assert f"seed {seed}: FAIL {why}" in again.stdout
    # and so does the printed replay command
    cmd = r.group(0).removeprefix("replay: swarmrt fuzz ").split()
    once = fuzz(*cmd, "--quiet", "--out", str(tmp_path / "again"))
    assert once.returncode == 1, once.stdout + once.stderr
    assert f"seed {seed} FAILED: {why}" in once.stdout


def test_cli_jobs_and_cluster_find_what_one_process_finds(tmp_path: Path, dask_cluster: str) -> None:
    """The same seeds run, the same first failure, the same shrunk schedule: in one process, --jobs 2, --cluster."""

    def found(*flags: str) -> tuple[str, list[str], str]:
        out = tmp_path / "-".join(flags or ("here",)).replace("/", "_").replace(":", "_")
        p = fuzz("--variant", "minority", "--seeds", "50", "--quiet", "--out", str(out), *flags)
        assert p.returncode == 1, p.stdout + p.stderr
        summary = p.stdout.splitlines()[0].split(" rounds, ")[0]  # without the wall time
        failed = [line for line in p.stdout.splitlines() if "FAILED" in line]
        (shrunk,) = out.iterdir()
        return summary, failed, shrunk.read_text()

    here = found()
    assert "1 failed" in here[0], here
    assert found("--jobs", "2") == here
    assert found("--cluster", dask_cluster) == here


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--variant", "nope"], "'nope'"),
        (["--seeds", "0"], "--seeds 0"),
        (["--faults", "loss,bogus"], "bogus"),
        (["--jobs", "0"], "--jobs 0"),
        (["--fair-at", "40"], "fair_at 40"),
        (["--robots", "1"], "--robots 1: fuzzing needs a swarm of at least 2 robots"),  # was: "fault 'f5': ..."
        (["--robots", "1001"], "expected at most 1000 robots"),
    ],
)
def test_cli_usage_errors_exit_2(tmp_path: Path, args: list[str], fragment: str) -> None:
    p = fuzz(*args, "--quiet", "--out", str(tmp_path / "x"))
    assert p.returncode == 2, p.stdout + p.stderr
    assert fragment in p.stderr, p.stderr
    assert "swarmrt fuzz: error:" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


def test_cli_replay_runs_the_design_the_file_names(tmp_path: Path) -> None:
    # the flawed design fails seed 15 on its own (tests/test_sim.py); one harmless fault makes it a scenario
    sc = parse_scenario({"name": "flawed-15", "steps": [{"id": "f0", "at": 1.0, "do": "loss", "p": 0.01, "for": 0.2}]})
    path = tmp_path / "flawed-seed-15.yaml"
    path.write_text(to_yaml(sc, FLAWED, "physical", 15, 30.0, "correct"))
    p = fuzz("--replay", str(path))
    assert p.returncode == 1, p.stdout + p.stderr  # actual: 0, the corrected design was run
    assert "illegal-meta-state" in p.stdout


def test_cli_replay_runs_the_swarm_size_the_file_names(tmp_path: Path) -> None:
    # a shrunk schedule found with --robots 5 kills robot 4: replayed at the spec's 3 robots it would not run
    sc = parse_scenario({"name": "k5", "steps": [{"id": "f0", "at": 1.0, "do": "kill", "robot": 4, "for": 1.0}]})
    text = to_yaml(sc, CORRECTED, "physical", 3, 30.0, "correct", robots=5)
    assert yaml.safe_load(text)["swarm"]["robots"] == 5
    assert "robots" not in yaml.safe_load(to_yaml(sc, CORRECTED, "physical", 3, 30.0, "correct"))["swarm"]
    path = tmp_path / "k5.yaml"
    path.write_text(text)
    p = fuzz("--replay", str(path))
    assert p.returncode == 0, p.stdout + p.stderr  # actual before: 2, "robot 4 is not in a swarm of 3"
    assert p.stdout.startswith("seed 3: ok"), p.stdout
    path.write_text(text.replace("robots: 5", "robots: 1"))
    bad = fuzz("--replay", str(path))
    assert bad.returncode == 2, bad.stdout + bad.stderr
    assert f"{path}: swarm.robots: expected 2 to 1000 robots, found 1" in bad.stderr, bad.stderr


def test_cli_a_failure_that_needs_no_fault_still_replays(tmp_path: Path) -> None:
    # the flawed design fails seed 15 with no fault at all (tests/test_sim.py): the shrinker keeps one step,
    # so that the schedule is a scenario file, and the file alone (its swarm block names the design) replays it
    out = tmp_path / "failures"
    p = fuzz("--spec", FLAWED, "--seeds", "1", "--start", "15", "--quiet", "--out", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    assert "shrunk from" in p.stdout, p.stdout
    assert "to 1 fault(s)" in p.stdout, p.stdout
    (path,) = out.glob("*.yaml")
    again = fuzz("--replay", str(path))
    assert again.returncode == 1, again.stdout + again.stderr  # actual: 2, "nothing to inject"
