"""Substrate emulation: fidelity of the emitted statistics to the configured ones, and every loading error.

Tolerances (all runs are seeded, so each check is deterministic; the bounds are
several standard errors wide so that a change of seed would still pass):

* Bernoulli loss (20,000 messages): within 1 percentage point.
* Gilbert--Elliott (100,000 messages): long-run loss within 1.2 points of
  pi_bad * loss_bad + pi_good * loss_good; mean burst length within 6 % of 1 / p_bad_good.
* IR delay: base + n * 10 / baud exactly (to float rounding).
* WiFi delay (100,000 messages): median within 2 %, p99 within 5 %, mean within 3 %
  of the values computed from the configured distribution; base-only std within 5 % of jitter_s.
* Stalls (2,000 s of traffic): fraction held within 3 points of 1 - exp(-rate * length),
  number of releases within 10 % of T * rate * exp(-rate * length).
* Dwell (50,000 samples per row): mean and std within 5 % of every Table I row.
"""

from __future__ import annotations

import itertools
import math
import warnings
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pytest

from swarmrt.core.errors import SpecError, UsageError
from swarmrt.core.spec import Spec, load_spec
from swarmrt.runtime.substrate import (
    BUILTIN_PROFILES,
    Geometry,
    IrLink,
    Profile,
    Substrate,
    WifiLink,
    builtin_profile_path,
    describe,
    load_profile,
)

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "robots" / "specs"

# Table I of the paper (ms): (mean, delta) per transition, keyed by the corrected design's state names.
TABLE_I = {
    "simulation": {
        "detection->consensus": (0.07, 0.02),
        "consensus->path_finding": (160.19, 4.50),
        "path_finding->path_following": (31.16, 1.66),
        "detection->idle": (129.04, 2.99),
        "idle->path_following": (37.48, 1.90),
    },
    "physical": {
        "detection->consensus": (1588.60, 1390.80),
        "consensus->path_finding": (98.90, 57.70),
        "path_finding->path_following": (116.10, 56.50),
        "detection->idle": (1698.10, 1414.00),
        "idle->path_following": (79.00, 26.70),
    },
}


def _spec(name: str) -> Spec:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_spec(SPECS / f"{name}.yaml")


@pytest.fixture(scope="module")
def corrected() -> Spec:
    return _spec("paper_corrected")


@pytest.fixture(scope="module")
def flawed() -> Spec:
    return _spec("paper_flawed")


def _ir(**kw: float) -> Profile:
    return Profile("t", IrLink(**kw), {})


def _wifi(**kw: float) -> Profile:
    return Profile("t", WifiLink(**kw), {})


# --------------------------------------------------------------------------- builtin profiles


def test_builtin_profiles_match_the_dataclass_defaults(corrected: Spec) -> None:
    sim = load_profile("simulation", corrected)
    phy = load_profile("physical", corrected)
    assert sim.link == IrLink()
    assert isinstance(sim.link, IrLink)
    assert phy.link == WifiLink()
    assert isinstance(phy.link, WifiLink)
    assert (sim.name, sim.substrate, sim.speed) == ("simulation", "simulation", 1.0)
    assert (phy.name, phy.substrate, phy.speed) == ("physical", "physical", 1.0)
    # the timing rows come from the spec, unchanged
    assert dict(sim.timing) == dict(corrected.timing["simulation"])
    assert dict(phy.timing) == dict(corrected.timing["physical"])
    for name in BUILTIN_PROFILES:
        assert builtin_profile_path(name).is_file()
    assert IrLink() == IrLink(3.0, 360.0, 115200, 0.0005, 0.0)
    assert WifiLink() == WifiLink(0.004, 0.002, 0.02, 0.02, 2.5, 0.05, 0.3)


def test_describe_is_one_line(corrected: Spec) -> None:
    sim = describe(load_profile("simulation", corrected, ["loss=0.1", "speed=4"]))
    phy = describe(load_profile("physical", corrected))
    assert "\n" not in sim
    assert "\n" not in phy
    assert sim.startswith("simulation")
    assert "IR" in sim
    assert "loss 10.0%" in sim
    assert "x4" in sim
    assert phy.startswith("physical")
    assert "WiFi" in phy
    assert "4 ms" in phy
    assert "3 timing rows" in phy


# --------------------------------------------------------------------------- IR link


def test_ir_delay_is_base_plus_serialisation_exactly() -> None:
    link = IrLink(base_latency_s=0.0007, baud=9600)
    sub = Substrate(Profile("t", link, {}), seed=1, me=0)
    for i, n in enumerate([0, 1, 17, 100, 1000, 4096]):
        now = 10.0 * i  # far apart: no FIFO clamping
        at = sub.arrival(3, n, now)
        assert at is not None
        assert at - now == pytest.approx(0.0007 + n * 10 / 9600, rel=1e-12, abs=1e-15)
    assert sub.stats.delivered == 6


def test_ir_bernoulli_loss_rate() -> None:
    sub = Substrate(_ir(loss=0.1), seed=7, me=2)
    n = 20_000
    lost = sum(sub.arrival(1, 40, i * 0.01) is None for i in range(n))
    assert abs(lost / n - 0.1) < 0.01
    assert sub.stats.lost["loss"] == lost
    assert sub.stats.lost["burst"] == 0
    assert sub.stats.delivered == n - lost
    assert sub.stats.as_dict()["lost_total"] == lost


@pytest.mark.parametrize(
    ("p_gb", "p_bg", "l_good", "l_bad"),
    [(0.05, 0.25, 0.0, 1.0), (0.02, 0.1, 0.01, 0.6)],
)
def test_gilbert_elliott_long_run_loss_and_burst_length(p_gb: float, p_bg: float, l_good: float, l_bad: float) -> None:
    link = IrLink(ge_p_good_bad=p_gb, ge_p_bad_good=p_bg, ge_loss_good=l_good, ge_loss_bad=l_bad)
    sub = Substrate(Profile("t", link, {}), seed=11, me=0)
    n = 100_000
    lost = [sub.arrival(4, 40, i * 0.01) is None for i in range(n)]
    pi_bad = p_gb / (p_gb + p_bg)
    expected = pi_bad * l_bad + (1 - pi_bad) * l_good
    assert link.loss_rate == pytest.approx(expected)
    assert abs(sum(lost) / n - expected) < 0.012
    assert sub.stats.lost["burst"] == sum(lost)
    assert sub.stats.lost["loss"] == 0
    if l_good == 0.0 and l_bad == 1.0:  # then a burst of losses is exactly a sojourn in the bad state
        bursts: list[int] = []
        run = 0
        for x in lost:
            if x:
                run += 1
            elif run:
                bursts.append(run)
                run = 0
        assert len(bursts) > 1000
        assert abs(np.mean(bursts) / (1 / p_bg) - 1) < 0.06


def test_ir_geometry_range_cone_and_occlusion() -> None:
    sub = Substrate(_ir(range_m=3.0, cone_deg=90.0), seed=0, me=1)
    o = (0.0, 0.0, 0.0)  # at the origin, facing +x

    def at(dst: tuple[float, float], src: tuple[float, float, float] = o, occluded: bool = False) -> float | None:
        return sub.arrival(0, 10, 0.0, Geometry(src, (dst[0], dst[1], 0.0), occluded))

    assert at((2.9, 0.0)) is not None
    assert at((3.5, 0.0)) is None  # out of range
    assert at((1.0, 0.9)) is not None  # 42 deg off the heading: inside the 90 deg cone
    assert at((1.0, 1.5)) is None  # 56 deg off: outside
    assert at((-1.0, 0.0)) is None  # behind
    assert at((-1.0, 0.1), src=(0.0, 0.0, math.pi)) is not None  # heading wraps around +-pi
    assert at((-1.0, -0.1), src=(0.0, 0.0, -math.pi)) is not None
    assert at((1.0, 0.0), occluded=True) is None
    assert sub.stats.lost == {"loss": 0, "burst": 0, "range": 1, "cone": 2, "occluded": 1}
    assert sub.stats.delivered == 4
    # omnidirectional: only the range matters; and WiFi ignores the geometry altogether
    omni = Substrate(_ir(range_m=3.0), seed=0, me=1)
    assert omni.arrival(0, 10, 0.0, Geometry(o, (-2.0, 0.5, 0.0))) is not None
    wifi = Substrate(_wifi(stall_rate_hz=0.0), seed=0, me=1)
    assert wifi.arrival(0, 10, 0.0, Geometry(o, (50.0, 0.0, 0.0), occluded=True)) is not None


def test_ir_fifo_per_link_and_links_independent() -> None:
    sub = Substrate(_ir(), seed=0, me=0)
    big = sub.arrival(1, 10_000, 0.0)  # ~0.87 s on the wire
    small_same = sub.arrival(1, 1, 0.001)  # same link: may not overtake
    small_other = sub.arrival(2, 1, 0.001)  # another sender: not held by link 1
    assert big is not None
    assert small_same is not None
    assert small_other is not None
    assert big == pytest.approx(0.0005 + 100_000 / 115200)
    assert small_same == big
    assert small_other == pytest.approx(0.001 + 0.0005 + 10 / 115200)


# --------------------------------------------------------------------------- WiFi link


def _mixture_quantile(link: WifiLink, q: float) -> float:
    """The q-quantile of lognormal base + Bernoulli(tail_prob) * Pareto, from the configured parameters."""
    m = 2000
    # base quantiles at (i + 0.5) / m: the base as an equal-weight sample of its own distribution
    z = np.array([_norm_ppf((i + 0.5) / m) for i in range(m)])
    base = link.latency_s * np.exp(link.sigma * z)

    def cdf(d: float) -> float:
        f_base = float(np.mean(base <= d))
        x = d - base
        f_pareto = np.where(
            x >= link.tail_scale_s, 1 - (link.tail_scale_s / np.maximum(x, link.tail_scale_s)) ** link.tail_alpha, 0
        )
        return (1 - link.tail_prob) * f_base + link.tail_prob * float(np.mean(f_pareto))

    lo, hi = 0.0, 10.0
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf(mid) < q else (lo, mid)
    return (lo + hi) / 2


def _norm_ppf(p: float) -> float:
    return NormalDist().inv_cdf(p)


def test_wifi_base_delay_has_the_configured_median_and_std() -> None:
    link = WifiLink(latency_s=0.004, jitter_s=0.002, tail_prob=0.0, stall_rate_hz=0.0)
    sub = Substrate(Profile("t", link, {}), seed=3, me=1)
    n = 100_000
    d = np.array([sub.arrival(0, 100, i * 1.0) - i * 1.0 for i in range(n)])  # type: ignore[operator]
    assert abs(np.median(d) / 0.004 - 1) < 0.02
    assert abs(np.std(d) / 0.002 - 1) < 0.05
    assert d.min() > 0
    stats = sub.stats.as_dict()["delay"]
    assert stats["count"] == n
    assert stats["mean"] == pytest.approx(float(np.mean(d)), rel=1e-6)


def test_wifi_delay_median_p99_mean_match_the_configured_tail() -> None:
    link = WifiLink(stall_rate_hz=0.0)  # defaults: 4 ms +- 2 ms, 2 % Pareto(20 ms, 2.5)
    sub = Substrate(Profile("t", link, {}), seed=5, me=0)
    n = 100_000
    d = np.array([sub.arrival(1, 100, i * 1.0) - i * 1.0 for i in range(n)])  # type: ignore[operator]
    median, p99 = np.quantile(d, [0.5, 0.99])
    assert abs(median / _mixture_quantile(link, 0.5) - 1) < 0.02
    assert abs(p99 / _mixture_quantile(link, 0.99) - 1) < 0.05
    mean = link.latency_s * math.exp(link.sigma**2 / 2) + link.tail_prob * link.tail_scale_s * 2.5 / 1.5
    assert abs(np.mean(d) / mean - 1) < 0.03
    # the tail is there: about tail_prob of the messages wait at least tail_scale_s
    assert abs(np.mean(d >= link.tail_scale_s) - 0.02) < 0.003
    assert sub.stats.lost == dict.fromkeys(sub.stats.lost, 0)


def test_wifi_stalls_hold_messages_and_release_them_together() -> None:
    rate, length, latency, gap = 2.0, 0.2, 0.004, 0.02
    link = WifiLink(latency_s=latency, jitter_s=0.0, tail_prob=0.0, stall_rate_hz=rate, stall_s=length)
    sub = Substrate(Profile("t", link, {}), seed=9, me=0)
    n = 100_000  # 2,000 s
    sends = [i * gap for i in range(n)]
    arrivals = [sub.arrival(1, 64, t) for t in sends]
    assert all(a is not None for a in arrivals)
    arr = np.array(arrivals, dtype=float)
    assert np.all(np.diff(arr) >= 0)  # FIFO
    held = ~np.isclose(arr, np.array(sends) + latency, rtol=0, atol=1e-12)
    assert np.all(arr[held] > np.array(sends)[held] + latency)
    assert int(held.sum()) == sub.stats.held
    # group the held messages by their release instant: each group is a consecutive run, released at one time
    releases: dict[float, list[int]] = {}
    for i in np.flatnonzero(held):
        releases.setdefault(float(arr[i]), []).append(int(i))
    for members in releases.values():
        assert members == list(range(members[0], members[-1] + 1))
        assert len(members) >= int(length / gap) - 1  # a stall of 0.2 s covers ~10 arrivals
        after = members[-1] + 1
        if after < n:  # the first message after the stall is not held by it
            assert arr[after] > arr[members[-1]]
    coverage = 1 - math.exp(-rate * length)
    assert abs(held.mean() - coverage) < 0.03
    expected_releases = sends[-1] * rate * math.exp(-rate * length)
    assert abs(len(releases) / expected_releases - 1) < 0.10


def test_wifi_fifo_per_link_under_jitter() -> None:
    sub = Substrate(_wifi(latency_s=0.004, jitter_s=0.02, tail_prob=0.2), seed=2, me=0)
    per_src: dict[int, list[float]] = {1: [], 2: []}
    for i in range(5000):
        src = 1 + i % 2
        a = sub.arrival(src, 10, i * 0.001)
        assert a is not None
        assert a >= i * 0.001
        per_src[src].append(a)
    for seq in per_src.values():
        assert all(x <= y for x, y in itertools.pairwise(seq))
        assert sum(x == y for x, y in itertools.pairwise(seq)) > 100  # the clamp really acted


# --------------------------------------------------------------------------- timing matrix T


@pytest.mark.parametrize("substrate", ["simulation", "physical"])
def test_dwell_matches_every_table_i_row(substrate: str, flawed: Spec, corrected: Spec) -> None:
    n = 50_000
    rows = TABLE_I[substrate]
    # every Table I row: the flawed spec carries four, the corrected three; s1->s2 comes in as an override
    fl = load_profile(substrate, flawed)
    s1s2 = "timing.consensus->path_finding={},{}".format(*rows["consensus->path_finding"])
    co = load_profile(substrate, corrected, [s1s2])
    cases = [
        (fl, "detection", "path_finding", rows["detection->consensus"]),
        (fl, "path_finding", "path_following", rows["path_finding->path_following"]),
        (fl, "detection", "idle", rows["detection->idle"]),
        (fl, "idle", "path_following", rows["idle->path_following"]),
        (co, "detection", "consensus", rows["detection->consensus"]),
        (co, "consensus", "path_finding", rows["consensus->path_finding"]),
        (co, "path_finding", "path_following", rows["path_finding->path_following"]),
        (co, "detection", "idle", rows["detection->idle"]),
    ]
    for profile, src, dst, (mean, delta) in cases:
        assert profile.timing[f"{src}->{dst}"] == (mean, delta)
        sub = Substrate(profile, seed=21, me=1)
        xs = np.array([sub.dwell(src, dst) for _ in range(n)], dtype=float) * 1000.0
        assert abs(xs.mean() / mean - 1) < 0.05, (src, dst, xs.mean(), mean)
        assert abs(xs.std() / delta - 1) < 0.05, (src, dst, xs.std(), delta)
        assert xs.min() > 0
    assert Substrate(co, seed=0, me=0).dwell("idle", "detection") is None  # no row in T


def test_dwell_exact_rows() -> None:
    sub = Substrate(Profile("t", IrLink(), {"a->b": (12.5, 0.0), "b->c": (0.0, 3.0)}), seed=0, me=0)
    assert [sub.dwell("a", "b") for _ in range(5)] == [0.0125] * 5
    assert sub.dwell("b", "c") == 0.0
    assert sub.dwell("c", "a") is None


# --------------------------------------------------------------------------- speed and determinism


def test_speed_divides_every_duration() -> None:
    timing = {"a->b": (100.0, 30.0)}
    slow = Substrate(Profile("t", IrLink(), timing, speed=1.0), seed=4, me=1)
    fast = Substrate(Profile("t", IrLink(), timing, speed=2.0), seed=4, me=1)
    for _ in range(200):
        d1, d2 = slow.dwell("a", "b"), fast.dwell("a", "b")
        assert d1 is not None
        assert d2 is not None
        assert d2 == pytest.approx(d1 / 2, rel=1e-12)
    a1, a2 = slow.arrival(0, 500, 0.0), fast.arrival(0, 500, 0.0)
    assert a1 is not None
    assert a2 is not None
    assert a2 == pytest.approx(a1 / 2, rel=1e-12)
    # WiFi: delays, tails and the stall schedule all scale, so the whole time line is a time-lapse
    wl = WifiLink(stall_rate_hz=1.0, stall_s=0.3, tail_prob=0.1)
    w1 = Substrate(Profile("t", wl, {}, speed=1.0), seed=4, me=1)
    w3 = Substrate(Profile("t", wl, {}, speed=3.0), seed=4, me=1)
    for i in range(3000):
        t = i * 0.01
        b1, b3 = w1.arrival(2, 50, t), w3.arrival(2, 50, t / 3)
        assert b1 is not None
        assert b3 is not None
        assert b3 == pytest.approx(b1 / 3, rel=1e-9)
    held = w1.stats.held
    assert held > 0
    assert w3.stats.held == held


def _trace(sub: Substrate, with_traffic: bool = True) -> tuple[list[float | None], list[float | None]]:
    arrivals: list[float | None] = []
    dwells: list[float | None] = []
    for i in range(300):
        if with_traffic:
            arrivals.append(sub.arrival(i % 3, 20 + i, i * 0.003))
        dwells.append(sub.dwell("detection", "idle"))
    return arrivals, dwells


def test_determinism_and_independent_streams(corrected: Spec) -> None:
    for name in BUILTIN_PROFILES:
        profile = load_profile(name, corrected, ["loss=0.3"] if name == "simulation" else ["stall_rate_hz=5"])
        a = _trace(Substrate(profile, seed=42, me=2))
        assert a == _trace(Substrate(profile, seed=42, me=2))
        assert a != _trace(Substrate(profile, seed=43, me=2))
        assert a != _trace(Substrate(profile, seed=42, me=1))
        # message traffic never changes the dwell samples
        assert _trace(Substrate(profile, seed=42, me=2), with_traffic=False)[1] == a[1]
    # traffic from one sender never changes another sender's link
    p = load_profile("simulation", corrected, ["loss=0.5"])
    only = Substrate(p, seed=1, me=0)
    mixed = Substrate(p, seed=1, me=0)
    solo = [only.arrival(1, 10, i * 0.01) for i in range(500)]
    both = []
    for i in range(500):
        mixed.arrival(2, 10, i * 0.01)
        both.append(mixed.arrival(1, 10, i * 0.01))
    assert solo == both


# --------------------------------------------------------------------------- loading and overrides


def test_profile_file_overrides_spec_rows_and_flags_override_both(tmp_path: Path, corrected: Spec) -> None:
    f = tmp_path / "lab.yaml"
    f.write_text(
        "substrate: physical\n"
        "link: {latency_s: 0.01, stall_rate_hz: 0}\n"
        'timing: {"detection->idle": [500, 50], "consensus -> path_finding": [99, 9]}\n'
        "speed: 2\n"
    )
    p = load_profile(str(f), corrected)
    assert p.name == "lab"
    assert p.substrate == "physical"
    assert p.speed == 2.0
    assert p.link == WifiLink(latency_s=0.01, stall_rate_hz=0.0)
    assert p.timing["detection->idle"] == (500.0, 50.0)
    assert p.timing["consensus->path_finding"] == (99.0, 9.0)
    assert p.timing["detection->consensus"] == corrected.timing["physical"]["detection->consensus"]  # the base
    q = load_profile(str(f), corrected, ["jitter_s=0.005", "speed=4", "timing.detection->idle=100,5"])
    assert q.link == WifiLink(latency_s=0.01, jitter_s=0.005, stall_rate_hz=0.0)
    assert q.speed == 4.0
    assert q.timing["detection->idle"] == (100.0, 5.0)
    s = load_profile("simulation", corrected, ["loss=0.1", "cone_deg=90", "baud=9600"])
    assert s.link == IrLink(loss=0.1, cone_deg=90.0, baud=9600)


FILE_ERRORS = [
    # (document, key path, words in the message)
    ("substrate: [", "", "not valid YAML"),
    ("- 1\n- 2\n", "", "expected a mapping"),
    ("substrate: simulation\nlnk: {}\n", "lnk", "unknown key 'lnk'"),
    ("link: {}\n", "", "missing key 'substrate'"),
    ("substrate: webots\n", "substrate", "unknown substrate 'webots'"),
    ("substrate: simulation\nlink: {latency_s: 0.01}\n", "link.latency_s", "belongs to the physical"),
    ("substrate: physical\nlink: {range_m: 2}\n", "link.range_m", "unknown WiFi link field 'range_m'"),
    ("substrate: simulation\nlink: {range_m: -1}\n", "link.range_m", "> 0, found -1"),
    ("substrate: simulation\nlink: {loss: 1.5}\n", "link.loss", "probability in [0, 1], found 1.5"),
    ("substrate: simulation\nlink: {loss: high}\n", "link.loss", "found 'high'"),
    ("substrate: simulation\nlink: {cone_deg: 400}\n", "link.cone_deg", "(0, 360], found 400"),
    ("substrate: physical\nlink: {stall_s: -0.1}\n", "link.stall_s", ">= 0, found -0.1"),
    ("substrate: physical\nlink: {latency_s: 0}\n", "link", "jitter_s=0.002 needs latency_s > 0"),
    ("substrate: simulation\nlink: [1]\n", "link", "expected a mapping of IR link fields"),
    ("substrate: simulation\nspeed: 0\n", "speed", "> 0, found 0"),
    ("substrate: simulation\nspeed: fast\n", "speed", "found 'fast'"),
    ("substrate: simulation\ntiming: [1]\n", "timing", "expected a mapping"),
    (
        'substrate: simulation\ntiming: {"detection->idle": [1, 2, 3]}\n',
        "timing.detection->idle",
        "[mean_ms, delta_ms]",
    ),
    ('substrate: simulation\ntiming: {"detection->idle": 5}\n', "timing.detection->idle", "found 5"),
    ('substrate: simulation\ntiming: {"detection-idle": [1, 2]}\n', "timing.detection-idle", '"from->to"'),
    (
        'substrate: simulation\ntiming: {"idle->consensus": [1, 1]}\n',
        "timing.idle->consensus",
        "unknown transition 'idle->consensus'",
    ),
    ('substrate: simulation\ntiming: {"detection->idle": [-1, 2]}\n', "timing.detection->idle[0]", "found -1"),
    ("substrate: simulation\nname: 3\n", "name", "non-empty string"),
]


@pytest.mark.parametrize(("text", "path", "words"), FILE_ERRORS)
def test_profile_file_errors_name_file_key_and_value(
    tmp_path: Path, corrected: Spec, text: str, path: str, words: str
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(SpecError) as info:
        load_profile(str(f), corrected)
    assert info.value.file == str(f)
    assert info.value.path == path
    assert words in str(info.value)
    assert str(f) in str(info.value)


def test_missing_profile_file_and_unknown_name(tmp_path: Path, corrected: Spec) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(SpecError, match="no such profile file") as info:
        load_profile(str(missing), corrected)
    assert info.value.file == str(missing)
    with pytest.raises(UsageError, match=r"unknown profile 'simulaton'.*simulation or physical"):
        load_profile("simulaton", corrected)


OVERRIDE_ERRORS = [
    ("simulation", ["loss"], "expected key=value"),
    ("simulation", ["=3"], "expected key=value"),
    ("simulation", ["loss="], "expected key=value"),
    ("simulation", ["loss=abc"], "expected a number, found 'abc'"),
    ("simulation", ["loss=1.5"], "probability in [0, 1], found 1.5"),
    ("simulation", ["range_m=-1"], "> 0, found -1.0"),
    ("simulation", ["baud=0"], "> 0, found 0.0"),
    ("simulation", ["loss=nan"], "found nan"),
    ("simulation", ["latency_s=0.01"], "belongs to the physical (WiFi) link"),
    ("physical", ["loss=0.1"], "unknown WiFi link field 'loss'"),
    ("simulation", ["nonsense=1"], "unknown IR link field 'nonsense'"),
    ("simulation", ["speed=0"], "speed: expected a finite number > 0, found 0.0"),
    ("simulation", ["speed=-2"], "found -2.0"),
    ("simulation", ["timing.detection->idle=100"], "expected mean_ms,delta_ms"),
    ("simulation", ["timing.detection->idle=a,b"], "expected a number, found 'a'"),
    ("simulation", ["timing.detection->idle=-1,5"], "found -1.0"),
    ("simulation", ["timing.idle->consensus=1,1"], "unknown transition 'idle->consensus'"),
    ("simulation", ["timing.idle=1,1"], '"from->to"'),
    ("physical", ["latency_s=0"], "jitter_s=0.002 needs latency_s > 0"),
]


@pytest.mark.parametrize(("name", "flags", "words"), OVERRIDE_ERRORS)
def test_override_errors_name_the_flag_and_value(corrected: Spec, name: str, flags: list[str], words: str) -> None:
    with pytest.raises(UsageError) as info:
        load_profile(name, corrected, flags)
    assert words in str(info.value)
    assert repr(flags[0]) in str(info.value)


def test_direct_construction_is_validated() -> None:
    with pytest.raises(UsageError, match=r"IrLink.loss: expected a probability"):
        IrLink(loss=-0.1)
    with pytest.raises(UsageError, match=r"WifiLink.tail_alpha"):
        WifiLink(tail_alpha=0)
    with pytest.raises(UsageError, match=r"Profile.speed"):
        Profile("t", IrLink(), {}, speed=0)
    with pytest.raises(UsageError, match=r"Profile.timing\['a->b'\]"):
        Profile("t", IrLink(), {"a->b": (-1.0, 0.0)})
    with pytest.raises(ValueError, match="nbytes"):
        Substrate(_ir(), seed=0, me=0).arrival(1, -1, 0.0)
