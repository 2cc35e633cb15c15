"""Campaign statistics: Wilson intervals, Welford accumulators, exact pooling, incidence, tables, writers.

Standard deviations here are sample standard deviations (divisor n - 1, as
``statistics.stdev``); the population variant (``pstd``) is checked against
``statistics.pstdev``.
"""

from __future__ import annotations

import json
import math
import re
import statistics
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmrt.core.spec import load_spec
from swarmrt.lab.records import as_dict, from_dict, read_csv, read_json, write_csv, write_json
from swarmrt.lab.stats import (
    ANY,
    IncidenceRow,
    Running,
    TimingRow,
    TrialResult,
    agree,
    incidence,
    render_incidence,
    render_timing_table,
    summarize,
    timing_table,
    wilson,
)

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "robots" / "specs"

# Millisecond-like samples: finite, no subnormals, magnitudes a transition time can have.
ms = st.floats(min_value=0.0, max_value=1e4, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-7)


def trial(
    design: str = "flawed",
    substrate: str = "simulation",
    seed: int = 0,
    illegal: int = 0,
    *,
    samples: dict[str, list[float]] | None = None,
    params: dict[str, float] | None = None,
    engine: str = "sim",
) -> TrialResult:
    samples = samples or {}
    return TrialResult(
        design=design,
        substrate=substrate,
        seed=seed,
        illegal=illegal,
        disagreements=0,
        rounds=10,
        timing=summarize(samples),
        samples=samples,
        params=params or {},
        engine=engine,
        wall_s=0.5,
    )


# --------------------------------------------------------------------------- wilson


@pytest.mark.parametrize(
    ("successes", "n", "expected"),
    [
        (0, 10, (0.0, 0.0, 0.2775)),
        (5, 10, (0.5, 0.2366, 0.7634)),
        (10, 10, (1.0, 0.7225, 1.0)),
        # Newcombe (1998), Stat Med 17:857-872, Table I, method 3 (Wilson score, no continuity correction)
        (81, 263, (0.3080, 0.2553, 0.3662)),
        (15, 148, (0.1014, 0.0624, 0.1605)),
        (0, 20, (0.0, 0.0, 0.1611)),
        (1, 29, (0.0345, 0.0061, 0.1718)),
    ],
)
def test_wilson_known_values(successes: int, n: int, expected: tuple[float, float, float]) -> None:
    got = wilson(successes, n)
    assert got == pytest.approx(expected, abs=5e-5)


def test_wilson_edges_are_exact() -> None:
    assert wilson(0, 0) == (0.0, 0.0, 1.0)
    assert wilson(0, 7)[1] == 0.0
    assert wilson(7, 7)[2] == 1.0
    assert wilson(np.int64(3), np.int64(10)) == wilson(3, 10)  # numpy counts are integers too
    # a wider z widens the interval
    _, lo90, hi90 = wilson(5, 10, z=1.6448536269514722)
    _, lo95, hi95 = wilson(5, 10)
    assert lo95 < lo90
    assert hi90 < hi95


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ((-1, 10), "successes must be an integer >= 0, got -1"),
        ((1, -2), "n must be an integer >= 0, got -2"),
        ((11, 10), "successes=11 > n=10"),
        ((1.0, 10), "successes must be an integer >= 0, got 1.0"),
        ((True, 10), "got True"),
        ((1, "10"), "got '10'"),
        ((1, 10, 0.0), "z must be a finite number > 0, got 0.0"),
        ((1, 10, math.nan), "got nan"),
    ],
)
def test_wilson_rejects_bad_inputs(args: tuple[object, ...], needle: str) -> None:
    with pytest.raises(ValueError, match=re.escape(needle)):
        wilson(*args)  # type: ignore[arg-type]


@given(st.integers(1, 400).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_properties(sn: tuple[int, int]) -> None:
    s, n = sn
    p, low, high = wilson(s, n)
    assert p == s / n
    assert 0.0 <= low <= p <= high <= 1.0
    # more trials at the same proportion: a strictly narrower interval
    _, low2, high2 = wilson(2 * s, 2 * n)
    assert high2 - low2 < high - low
    # one more success moves both ends up (or keeps them at the bound)
    if s < n:
        _, low_up, high_up = wilson(s + 1, n)
        assert low_up > low
        assert high_up >= high


# --------------------------------------------------------------------------- Welford


@given(st.lists(ms, max_size=60))
def test_running_matches_statistics(xs: list[float]) -> None:
    acc = Running.from_samples(xs)
    assert acc.n == len(xs)
    if not xs:
        assert (acc.mean, acc.std, acc.pstd) == (0.0, 0.0, 0.0)
        return
    assert close(acc.mean, statistics.fmean(xs))
    assert close(acc.pstd, statistics.pstdev(xs))
    # std is the sample standard deviation (n - 1), 0.0 below two samples
    assert close(acc.std, statistics.stdev(xs)) if len(xs) > 1 else acc.std == 0.0


@given(st.lists(ms, max_size=40), st.lists(ms, max_size=40))
def test_merge_equals_concatenation(a: list[float], b: list[float]) -> None:
    left, right = Running.from_samples(a), Running.from_samples(b)
    before = (Running(left.n, left.mean, left.m2), Running(right.n, right.mean, right.m2))
    merged = left.merge(right)
    whole = Running.from_samples(a + b)
    assert merged.n == whole.n
    assert close(merged.mean, whole.mean)
    assert close(merged.std, whole.std)
    assert (left, right) == before  # merge leaves its operands alone
    # and from (n, mean, std) summaries, as trials report them
    again = Running.from_stats(*left.as_tuple()).merge(Running.from_stats(*right.as_tuple()))
    assert again.n == whole.n
    assert close(again.mean, whole.mean)
    assert close(again.std, whole.std)


def test_running_rejects_non_finite_and_bad_summaries() -> None:
    acc = Running()
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="sample must be a finite number"):
            acc.add(bad)
    assert acc.n == 0
    with pytest.raises(ValueError, match=re.escape("std must be >= 0, got -1.0")):
        Running.from_stats(3, 1.0, -1.0)
    with pytest.raises(ValueError, match="n must be an integer >= 0, got -1"):
        Running.from_stats(-1, 1.0, 1.0)
    assert Running.from_stats(0, math.nan, math.nan) == Running()  # no samples: nothing to read
    assert Running.from_stats(1, 5.0, 0.0).as_tuple() == (1, 5.0, 0.0)


# --------------------------------------------------------------------------- pooling


@settings(max_examples=60)
@given(st.lists(st.lists(ms, max_size=12), min_size=1, max_size=6))
def test_timing_table_pools_exactly(chunks: list[list[float]]) -> None:
    results = [trial(seed=i, samples={"a->b": xs}) for i, xs in enumerate(chunks)]
    rows = timing_table(results)
    whole = [x for xs in chunks for x in xs]
    if not whole:
        assert rows == []
        return
    (row,) = rows
    assert (row.substrate, row.transition, row.design, row.engine) == ("simulation", "a->b", ANY, ANY)
    assert row.n == len(whole)
    assert row.trials == sum(1 for xs in chunks if xs)
    assert close(row.mean_ms, statistics.fmean(whole))
    assert close(row.std_ms, statistics.stdev(whole)) if len(whole) > 1 else row.std_ms == 0.0


def test_timing_table_splits_sweep_points() -> None:
    results = [
        trial(seed=0, samples={"a->b": [1.0, 3.0]}, params={"dt_scale": 1.0}),
        trial(seed=1, samples={"a->b": [20.0]}, params={"dt_scale": 10.0}),
        trial(seed=2, samples={"a->b": [5.0]}, params={"dt_scale": 1.0}),
    ]
    rows = timing_table(results, {"simulation": {"a->b": (3.0, 1.0)}}, by=("substrate", "dt_scale"))
    assert [(r.params, r.n, r.mean_ms, r.rel_error) for r in rows] == [
        ({"dt_scale": 1.0}, 3, 3.0, 0.0),
        ({"dt_scale": 10.0}, 1, 20.0, pytest.approx(17.0 / 3)),
    ]
    text = render_timing_table(rows)
    assert text.splitlines()[0].split()[:3] == ["substrate", "params", "transition"]
    assert "dt_scale=10" in text.splitlines()[3]


def test_pooling_is_not_a_mean_of_means() -> None:
    results = [trial(seed=0, samples={"a->b": [0.0]}), trial(seed=1, samples={"a->b": [4.0, 4.0, 4.0]})]
    (row,) = timing_table(results)
    assert row.mean_ms == 3.0  # (0 + 4 + 4 + 4) / 4, where the mean of means would say 2
    assert row.std_ms == pytest.approx(statistics.stdev([0.0, 4.0, 4.0, 4.0]))


def test_timing_table_groups_and_paper() -> None:
    paper = {"simulation": {"a->b": (10.0, 1.0), "zero->b": (0.0, 0.0)}, "physical": {"a->b": (20.0, 5.0)}}
    results = [
        trial("flawed", "physical", samples={"a->b": [22.0, 24.0], "c->d": [1.0]}),
        trial("corrected", "simulation", samples={"a->b": [11.0, 13.0], "zero->b": [1.0]}),
        trial("flawed", "simulation", samples={"a->b": [8.0], "never->b": []}),
    ]
    rows = timing_table(results, paper)
    # the paper's substrate order (simulation first), then transitions by name; n == 0 gets no row
    assert [(r.substrate, r.transition) for r in rows] == [
        ("simulation", "a->b"),
        ("simulation", "zero->b"),
        ("physical", "a->b"),
        ("physical", "c->d"),
    ]
    sim, zero, phys, unknown = rows
    assert (sim.n, sim.trials, sim.mean_ms) == (3, 2, pytest.approx(32.0 / 3))
    assert (sim.paper_mean_ms, sim.paper_delta_ms) == (10.0, 1.0)
    assert sim.rel_error == pytest.approx((32.0 / 3 - 10.0) / 10.0)
    assert phys.rel_error == pytest.approx(0.15)  # signed: measured 23 vs paper 20
    assert zero.paper_mean_ms == 0.0
    assert zero.rel_error is None  # no relative error against 0
    assert (unknown.paper_mean_ms, unknown.paper_delta_ms, unknown.rel_error) == (None, None, None)
    assert all(r.paper_mean_ms is None for r in timing_table(results))

    by_design = timing_table(results, paper, by=("design", "substrate"))
    assert [(r.design, r.substrate, r.transition, r.n) for r in by_design] == [
        ("corrected", "simulation", "a->b", 2),
        ("corrected", "simulation", "zero->b", 1),
        ("flawed", "simulation", "a->b", 1),
        ("flawed", "physical", "a->b", 2),
        ("flawed", "physical", "c->d", 1),
    ]
    with pytest.raises(ValueError, match="has no parameter 'dt_scale'"):
        timing_table(results, by=("substrate", "dt_scale"))
    with pytest.raises(ValueError, match="the string 'substrate'"):
        timing_table(results, by="substrate")


# --------------------------------------------------------------------------- incidence


def campaign() -> list[TrialResult]:
    out = []
    for seed in range(10):
        out.append(trial("flawed", "simulation", seed, illegal=2 if seed < 3 else 0))
        out.append(trial("flawed", "physical", seed, illegal=1 if seed < 7 else 0))
        out.append(trial("corrected", "simulation", seed))
        out.append(trial("corrected", "physical", seed, engine="live" if seed % 2 else "sim"))
    return out


def test_incidence_by_design_and_substrate() -> None:
    rows = incidence(campaign())
    assert [(r.design, r.substrate, r.trials, r.illegal_trials, r.episodes) for r in rows] == [
        ("corrected", "simulation", 10, 0, 0),
        ("corrected", "physical", 10, 0, 0),
        ("flawed", "simulation", 10, 3, 6),
        ("flawed", "physical", 10, 7, 7),
    ]
    for r in rows:
        assert r.engine == ANY
        assert r.params == {}
        assert (r.estimate, r.low, r.high) == wilson(r.illegal_trials, r.trials)
    assert rows[0].high == pytest.approx(0.2775, abs=5e-5)


def test_incidence_other_groupings() -> None:
    results = campaign()
    (everything,) = incidence(results, by=())
    assert (everything.design, everything.substrate, everything.trials, everything.illegal_trials) == (ANY, ANY, 40, 10)
    per_design = incidence(results, by=("design",))
    assert [(r.design, r.substrate, r.trials) for r in per_design] == [("corrected", ANY, 20), ("flawed", ANY, 20)]
    engines = incidence([r for r in results if r.design == "corrected"], by=("substrate", "engine"))
    assert [(r.substrate, r.engine, r.trials) for r in engines] == [
        ("simulation", "sim", 10),
        ("physical", "live", 5),
        ("physical", "sim", 5),
    ]
    with pytest.raises(ValueError, match="the string 'design'"):
        incidence(results, by="design")


def test_incidence_by_sweep_parameters() -> None:
    results = [
        trial("flawed", seed=s, illegal=int(s < k), params={"dt_scale": scale})
        for k, scale in enumerate((0.1, 1.0, 10.0), start=1)
        for s in range(5)
    ] + [trial("corrected", seed=s, params={"dt_scale": 10.0, "latency_ms": 50}) for s in range(4)]
    rows = incidence(results, by=("design", "dt_scale"))
    assert [(r.design, r.params, r.illegal_trials, r.trials) for r in rows] == [
        ("corrected", {"dt_scale": 10.0}, 0, 4),
        ("flawed", {"dt_scale": 0.1}, 1, 5),
        ("flawed", {"dt_scale": 1.0}, 2, 5),
        ("flawed", {"dt_scale": 10.0}, 3, 5),
    ]
    every = incidence(results, by=("design", "params"))
    assert every[0].params == {"dt_scale": 10.0, "latency_ms": 50}
    with pytest.raises(ValueError, match="design='flawed' substrate='simulation' seed=0 has no parameter 'latency_ms'"):
        incidence(results, by=("design", "latency_ms"))


def row(design: str, hits: int, n: int, substrate: str = "simulation") -> IncidenceRow:
    est, low, high = wilson(hits, n)
    return IncidenceRow(design, substrate, "sim", {}, n, hits, hits, est, low, high)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (row("x", 3, 10), row("x", 5, 10), True),  # overlapping intervals
        (row("x", 0, 50), row("x", 50, 50), False),  # far apart
        (row("x", 0, 20), row("x", 0, 200), True),  # both zero
        (row("x", 0, 200), row("x", 20, 20), False),  # never vs always
        (row("x", 0, 0), row("x", 9, 10), True),  # no trials: [0, 1] agrees with everything
    ],
)
def test_agree(a: IncidenceRow, b: IncidenceRow, expected: bool) -> None:
    assert agree(a, b) is expected
    assert agree(b, a) is expected


def test_agree_touching_intervals() -> None:
    a, b = row("x", 1, 10), row("x", 8, 10)
    touching = IncidenceRow(**{**as_dict(b), "low": a.high})
    assert agree(a, touching)
    apart = IncidenceRow(**{**as_dict(b), "low": math.nextafter(a.high, 1.0)})
    assert not agree(a, apart)


def test_trial_result_validation() -> None:
    with pytest.raises(ValueError, match="engine must be one of sim, live, got 'webots'"):
        trial(engine="webots")
    with pytest.raises(ValueError, match="illegal must be an integer >= 0, got -1"):
        trial(illegal=-1)


# --------------------------------------------------------------------------- writers


def test_csv_round_trip(tmp_path: Path) -> None:
    rows = incidence(
        [trial("flawed", seed=s, illegal=s % 2, params={"dt_scale": 0.5}) for s in range(3)]
        + [trial("corrected", seed=s, params={"latency_ms": 50}) for s in range(3)],
        by=("design", "params"),
    )
    path = write_csv(tmp_path / "out" / "incidence.csv", rows)
    assert path == tmp_path / "out" / "incidence.csv"
    header = path.read_text().splitlines()[0]
    assert header == (
        "design,substrate,engine,params.dt_scale,params.latency_ms,trials,illegal_trials,episodes,estimate,low,high"
    )
    assert read_csv(path, IncidenceRow) == rows

    timing = timing_table(
        [trial(substrate="physical", samples={"a->b": [1.0, 2.5], "c->d": [3.0]})], {"physical": {"a->b": (2.0, 1.0)}}
    )
    assert read_csv(write_csv(tmp_path / "timing.csv", timing), TimingRow) == timing

    trials = [trial(samples={"a->b": [1.0, 2.0]}, params={"dt_scale": 2.0}), trial(seed=1)]
    assert read_csv(write_csv(tmp_path / "trials.csv", trials), TrialResult) == trials

    assert write_csv(tmp_path / "none.csv", []).read_text() == ""
    assert read_csv(tmp_path / "none.csv", IncidenceRow) == []
    only_header = write_csv(tmp_path / "header.csv", [], row_type=IncidenceRow).read_text()
    assert only_header.startswith("design,substrate,engine,trials,")
    with pytest.raises(TypeError, match="rows of one type"):
        write_csv(tmp_path / "mixed.csv", [*rows, *timing])


def test_json_round_trip(tmp_path: Path) -> None:
    rows = incidence(campaign())
    path = write_json(tmp_path / "incidence.json", rows)
    assert json.loads(path.read_text())[0]["design"] == "corrected"
    assert read_json(path, IncidenceRow) == rows

    trials = [trial(samples={"a->b": [1.0, 2.0, 4.0]}, params={"latency_ms": 50}, engine="live")]
    back = read_json(write_json(tmp_path / "trials.json", trials), TrialResult)
    assert back == trials
    assert isinstance(back[0].timing["a->b"], tuple)  # JSON lists come back as the declared tuples
    assert from_dict(TrialResult, as_dict(trials[0])) == trials[0]

    mixed = {"incidence": rows, "note": "x"}
    assert read_json(write_json(tmp_path / "mixed.json", mixed))["incidence"][1]["substrate"] == "physical"
    with pytest.raises(ValueError):
        write_json(tmp_path / "nan.json", {"x": math.nan})  # strict JSON
    with pytest.raises(ValueError, match="expected an integer"):
        from_dict(IncidenceRow, {**as_dict(rows[0]), "trials": "ten"})


# --------------------------------------------------------------------------- rendered tables


def test_render_timing_table_beside_the_paper() -> None:
    paper = load_spec(SPECS / "paper_flawed.yaml").timing
    results = [
        trial(substrate="physical", samples={"idle->path_following": [60.0, 90.0, 100.0]}),
        trial(substrate="simulation", samples={"detection->idle": [128.0, 130.0]}),
    ]
    text = render_timing_table(timing_table(results, paper))
    assert text == (
        "substrate   transition            trials  n  measured (ms)     paper (ms)  rel. error\n"
        "----------  --------------------  ------  -  -------------  -------------  ----------\n"
        "simulation  detection->idle            1  2  129.00 ± 1.41  129.04 ± 2.99       -0.0%\n"
        "physical    idle->path_following       1  3  83.33 ± 20.82  79.00 ± 26.70       +5.5%\n"
    )
    # with designs split, a design column appears; without a paper, dashes
    split = render_timing_table(timing_table(results, by=("design", "substrate")))
    assert split.splitlines()[0].startswith("design  substrate")
    assert split.splitlines()[2].endswith("129.00 ± 1.41           -           -")


def test_render_timing_table_has_every_paper_number() -> None:
    for name in ("paper_flawed.yaml", "paper_corrected.yaml"):
        paper = load_spec(SPECS / name).timing
        results = [
            trial(substrate=sub, samples={key: [mean, mean + delta]})
            for sub, table in paper.items()
            for key, (mean, delta) in table.items()
        ]
        text = render_timing_table(timing_table(results, paper))
        for sub, table in paper.items():
            for key, (mean, delta) in table.items():
                line = next(ln for ln in text.splitlines() if ln.startswith(sub) and f" {key} " in ln)
                assert f"{mean:.2f} ± {delta:.2f}" in line  # the paper's number ...
                assert f"{mean + delta / 2:.2f} ± " in line  # ... beside the measured one


def test_render_incidence() -> None:
    text = render_incidence(incidence(campaign()))
    assert text == (
        "design     substrate   trials  illegal  episodes  incidence          95% CI\n"
        "---------  ----------  ------  -------  --------  ---------  --------------\n"
        "corrected  simulation      10        0         0      0.000  [0.000, 0.278]\n"
        "corrected  physical        10        0         0      0.000  [0.000, 0.278]\n"
        "flawed     simulation      10        3         6      0.300  [0.108, 0.603]\n"
        "flawed     physical        10        7         7      0.700  [0.397, 0.892]\n"
    )
    swept = render_incidence(incidence([trial(params={"dt_scale": 0.1})], by=("design", "engine", "params")))
    assert swept.splitlines()[0].split() == [
        "design",
        "substrate",
        "engine",
        "params",
        "trials",
        "illegal",
        "episodes",
        "incidence",
        "95%",
        "CI",
    ]
    assert "dt_scale=0.1" in swept
