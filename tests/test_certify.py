"""What repair verified before it calls a design correct: the report (pure), certify on real designs, and the CLI.

The designs in ``tests/designs/``: ``one_gate`` is a race whose repair holds
under async faults; ``charging_dock`` is the race of a robot that keeps the dock
past the decision, and ``charging_dock_consensus`` is its repair as it was
written before critical sections were handled: clean under csp, but a crash lets
a second robot claim the dock while the first still charges.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmrt.core.spec import Spec, load_spec
from swarmrt.verify.certify import ASYNC_FAULTS, Certificate, Search, Verified, certify
from swarmrt.verify.repair import repair

ROOT = Path(__file__).resolve().parent.parent
DESIGNS = ROOT / "tests" / "designs"
GATE = DESIGNS / "one_gate.yaml"
DOCK = DESIGNS / "charging_dock.yaml"
DOCK_CONSENSUS = DESIGNS / "charging_dock_consensus.yaml"
FLAWED = ROOT / "robots" / "specs" / "paper_flawed.yaml"


def swarmrt(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmrt", *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def repaired(path: Path) -> Spec:
    return repair(load_spec(path), max_robots=3).spec


def ticks() -> itertools.count[float]:
    return itertools.count(0.0, 1.0)


# --------------------------------------------------------------------------- the report, pure


def test_each_kind_of_row_says_what_it_found_and_no_more() -> None:
    assert Verified("csp", "2", "none", Search.COMPLETE, 9, 0.1).verdict() == "clean"
    pooled = Verified("async", "2", ASYNC_FAULTS, Search.COMPLETE, 100, 1.0, liveness=False)
    assert pooled.verdict() == "safe (deadlock and livelock not judged with message pools)"
    bounded = Verified("async", "3", ASYNC_FAULTS, Search.BOUNDED, 20_000, 9.0, liveness=False, budget=20_000)
    assert bounded.verdict() == "no violation within 20,000 states"
    assert bounded.ok
    skipped = Verified("async", "3", ASYNC_FAULTS, Search.NOT_RUN, note="--quick skips async semantics")
    assert skipped.verdict() == "not run: --quick skips async semantics"
    assert not skipped.ok
    assert not skipped.ran
    failed = Verified("async", "2", ASYNC_FAULTS, Search.COMPLETE, 5, 1.0, ("violation:one-at-the-dock",))
    assert failed.verdict() == "FAILS: violation:one-at-the-dock"
    assert not failed.ok


def test_a_row_cannot_claim_a_search_it_did_not_make() -> None:
    with pytest.raises(ValueError, match="did not run"):
        Verified("async", "2", ASYNC_FAULTS, Search.NOT_RUN, states=10)
    with pytest.raises(ValueError, match="did not run"):
        Verified("async", "2", ASYNC_FAULTS, Search.NOT_RUN, failed=("deadlock",))
    with pytest.raises(ValueError, match="names the budget"):
        Verified("async", "3", ASYNC_FAULTS, Search.BOUNDED, 100, 1.0)


def test_the_table_has_one_line_per_check_with_every_column() -> None:
    cert = Certificate(
        "d",
        (
            Verified("csp", "2", "none", Search.COMPLETE, 9, 0.25),
            Verified("async", "3", ASYNC_FAULTS, Search.BOUNDED, 20_000, 12.5, liveness=False, budget=20_000),
            Verified("async", "4", ASYNC_FAULTS, Search.NOT_RUN, note="--quick skips async semantics"),
        ),
    )
    head, *lines = cert.table().splitlines()
    assert head.split() == ["semantics", "k", "faults", "search", "states", "seconds", "verdict"]
    assert lines[0].split() == ["csp", "2", "none", "complete", "9", "0.2", "clean"]
    assert lines[1].startswith("async      3  pools (loss, dup, reorder), 1 crash, 1 partition, 1 round  bounded")
    assert lines[1].endswith("20,000     12.5  no violation within 20,000 states")
    assert lines[2].endswith("not run        -        -  not run: --quick skips async semantics")


rows = st.builds(
    Verified,
    semantics=st.sampled_from(["csp", "async"]),
    robots=st.sampled_from(["2", "3", "every k"]),
    faults=st.sampled_from(["none", ASYNC_FAULTS]),
    search=st.sampled_from([Search.COMPLETE, Search.BOUNDED]),
    states=st.integers(1, 10**6),
    seconds=st.floats(0, 100),
    failed=st.sampled_from([(), ("deadlock",), ("violation:x",)]),
    liveness=st.booleans(),
    budget=st.integers(1, 10**6),
) | st.builds(
    Verified,
    semantics=st.sampled_from(["csp", "async"]),
    robots=st.sampled_from(["2", "3"]),
    faults=st.just(ASYNC_FAULTS),
    search=st.just(Search.NOT_RUN),
    note=st.sampled_from(["--quick skips async semantics", "csp k=2 already fails"]),
)


@given(st.lists(rows, min_size=1, max_size=6))
def test_clean_is_said_only_of_a_complete_search_that_judged_everything(found: list[Verified]) -> None:
    cert = Certificate("d", tuple(found))
    table = cert.table().splitlines()[1:]
    for row, line in zip(found, table, strict=True):
        says_clean = line.endswith("clean")
        assert says_clean == (row.ran and row.search is Search.COMPLETE and row.liveness and not row.failed)
        if row.search is Search.BOUNDED and not row.failed:
            assert line.endswith(f"no violation within {row.budget:,} states")
    summary = cert.summary()
    if any(r.failed for r in found):
        assert "is NOT verified" in summary
        assert not summary.startswith("verified")
    else:
        assert summary.startswith("verified: d: ")
        for r in found:
            if not r.ran:
                assert f"not checked ({r.note})" in summary
            where = f"k={r.robots}" if r.robots.isdigit() else r.robots
            if r.search is Search.BOUNDED:
                assert f"no violation within {r.budget:,} states at {where} (a bounded search)" in summary
        if not any(r.semantics == "csp" and r.search is Search.COMPLETE for r in found):
            assert "clean under csp" not in summary


# --------------------------------------------------------------------------- certify, on real designs


def test_quick_runs_csp_only_and_the_rows_say_async_was_not_run() -> None:
    clock = ticks()
    cert = certify(repaired(GATE), max_robots=3, quick=True, clock=lambda: next(clock))
    assert [(r.semantics, r.robots, r.search) for r in cert.rows] == [
        ("csp", "2", Search.COMPLETE),
        ("csp", "3", Search.COMPLETE),
        ("csp", "every k", Search.ARGUMENT),
        ("async", "2", Search.NOT_RUN),
        ("async", "3", Search.NOT_RUN),
    ]
    assert all(r.seconds == 1.0 for r in cert.rows if r.ran)  # the injected clock, one tick per check
    assert not cert.failed
    assert "no violation of one-at-the-gate, for every k" in cert.rows[2].note
    assert "no deadlock" in cert.rows[2].note
    assert "async semantics at k=2 not checked (--quick skips async semantics)" in cert.summary()


def test_a_search_cut_by_its_cap_is_reported_bounded_whatever_was_asked() -> None:
    """k=2 is meant to be complete; when the cap stops it, the row says bounded and names the cap."""
    cert = certify(repaired(GATE), max_robots=2, max_states=50, complete_cap=100)
    k2, k3 = cert.rows[-2:]
    assert (k2.search, k2.budget, k2.states) == (Search.BOUNDED, 100, 100)
    assert (k3.search, k3.budget, k3.states) == (Search.BOUNDED, 50, 50)
    assert k2.verdict() == "no violation within 100 states"
    assert "clean" not in cert.table().splitlines()[-1]
    assert "clean" not in cert.table().splitlines()[-2]


def test_the_async_failure_of_a_csp_clean_design_is_caught_with_its_run() -> None:
    cert = certify(load_spec(DOCK_CONSENSUS), max_robots=3)
    assert all(r.ok for r in cert.rows if r.semantics == "csp")  # csp cannot see it: its broadcast waits for all
    k2, k3 = cert.rows[-2:]
    assert k2.failed == ("violation:one-at-the-dock",)
    assert k2.search is Search.COMPLETE
    assert k2.result is not None
    cx = k2.result.violations["one-at-the-dock"]
    assert cx is not None
    assert sorted(cx.to_json()["steps"][-1]["meta_state"]) == ["charging", "claiming"]
    assert not k3.ran
    assert k3.note == "async k=2 already fails"
    assert cert.summary().startswith("charging-dock-consensus is NOT verified: under async semantics, k=2")


def test_a_design_that_fails_under_csp_is_not_searched_further() -> None:
    cert = certify(load_spec(FLAWED), max_robots=3)
    assert cert.failed
    assert [r.ran for r in cert.rows] == [True, True, False, False, False]
    assert cert.rows[0].failed == ("deadlock", "violation:one-path-finder")


# --------------------------------------------------------------------------- the command line


def test_repair_prints_what_it_verified_and_exits_0_when_nothing_fails(tmp_path: Path) -> None:
    out = tmp_path / "gate.yaml"
    run = swarmrt("repair", GATE, "-o", out, "--max-states", "2000")
    assert run.returncode == 0, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    table = lines[lines.index("== what was verified on one-gate-corrected") + 1 :]
    assert table[0].split()[:3] == ["semantics", "k", "faults"]
    assert [ln.split()[:2] for ln in table[1:9]] == [
        *(["csp", str(k)] for k in range(2, 7)),
        ["csp", "every"],
        ["async", "2"],
        ["async", "3"],
    ]
    assert f"{ASYNC_FAULTS}  complete" in table[7]
    assert table[7].endswith("safe (deadlock and livelock not judged with message pools)")
    assert f"{ASYNC_FAULTS}  bounded" in table[8]
    assert table[8].endswith("no violation within 2,000 states")
    summary = next(ln for ln in lines if ln.startswith("verified: one-gate-corrected: "))
    assert "no violation within 2,000 states at k=3 (a bounded search)" in summary
    assert "--quick" not in run.stdout
    assert load_spec(out).consensus is not None


def test_repair_quick_says_async_was_not_checked(tmp_path: Path) -> None:
    run = swarmrt("repair", GATE, "-o", tmp_path / "gate.yaml", "--quick")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "--quick: async semantics (the real consensus code under faults) was not checked" in run.stdout
    async_rows = [ln for ln in run.stdout.splitlines() if ln.startswith("async ")]
    assert len(async_rows) == 2
    assert all(ln.endswith("not run: --quick skips async semantics") for ln in async_rows)


def test_repair_exits_1_with_the_counterexample_when_the_async_check_fails(tmp_path: Path) -> None:
    """A spec that already has consensus and passes csp comes back unchanged, and is still checked under faults."""
    run = swarmrt("repair", DOCK_CONSENSUS, "-o", tmp_path / "dock.yaml", "--robots", "3")
    assert run.returncode == 1, run.stdout + run.stderr
    assert "nothing to repair, the spec is returned unchanged" in run.stdout
    assert "== counterexample: async semantics, k=2" in run.stdout
    assert "FAIL  invariant one-at-the-dock" in run.stdout
    assert "in flight after the step" in run.stdout
    assert "sends its dock" in run.stdout
    assert "path" not in run.stdout  # the spec's words, not the paper's
    assert "charging-dock-consensus is NOT verified" in run.stdout
    assert not any(ln.startswith("verified: ") for ln in run.stdout.splitlines())
    assert "(it fails the verification above)" in run.stderr


def test_repair_never_says_clean_for_a_design_whose_async_check_fails(tmp_path: Path) -> None:
    out = tmp_path / "dock.yaml"
    run = swarmrt("repair", DOCK, "-o", out, "--max-states", "2000")
    assert run.returncode in (0, 1), run.stdout + run.stderr
    check = swarmrt(
        "check", out, "--semantics", "async", "--pool", "--crash", "1", "--partition", "1", "--robots", "2",
        "--rounds", "1",
    )  # fmt: skip
    assert check.returncode in (0, 1), check.stdout + check.stderr
    if check.returncode == 1:
        assert run.returncode == 1, run.stdout
        assert "is NOT verified" in run.stdout, run.stdout
        assert "== counterexample: async semantics, k=2" in run.stdout


def test_a_repair_that_still_fails_under_csp_shows_why_and_checks_no_further(tmp_path: Path) -> None:
    """The dock without a busy state: robots waiting for consensus cannot hear the leaving robot (a deadlock)."""
    spec = tmp_path / "dock0.yaml"
    text = DOCK.read_text().replace(
        "working, low_battery, claiming, charging, dock_busy, leaving",
        "working, low_battery, claiming, charging, leaving",
    )
    text = text.replace("to: dock_busy}", "to: working}").replace(
        "{from: dock_busy, receive: free", "{from: working, receive: free"
    )
    spec.write_text(text)
    run = swarmrt("repair", spec, "-o", tmp_path / "out.yaml", "--robots", "3")
    assert run.returncode == 1, run.stdout + run.stderr
    assert "== counterexample: csp semantics, k=2, no faults" in run.stdout
    assert "FAIL  deadlock" in run.stdout
    assert "(also failing: csp k=3)" in run.stdout
    assert "is NOT verified: under csp semantics, k=2 (no faults), it fails deadlock" in run.stdout
    assert [ln.split()[-1] for ln in run.stdout.splitlines() if ln.startswith("async ")] == ["fails", "fails"]


def test_a_flaw_that_is_not_a_race_is_refused_with_why_and_nothing_written(tmp_path: Path) -> None:
    spec = tmp_path / "stuck.yaml"
    spec.write_text(
        "name: stuck\nrobots: 2\ninitial: a\nstates: [a, b]\nchannels: {}\n"
        "transitions:\n  - {from: a, event: go, to: b}\nprogress: [go]\n"
    )
    out = tmp_path / "out.yaml"
    run = swarmrt("repair", spec, "-o", out)
    assert run.returncode == 1, run.stdout + run.stderr
    assert run.stdout.startswith("repair refused: ")
    assert "breaks no invariant" in run.stdout
    assert "== the first failing check, at k=2" in run.stdout
    assert "FAIL  deadlock" in run.stdout
    assert "nothing written" in run.stdout
    assert not out.exists()


def test_repair_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    missing = swarmrt("repair", tmp_path / "nope.yaml", "-o", tmp_path / "o.yaml")
    assert missing.returncode == 2
    assert missing.stderr.count("\n") == 1
    assert "nope.yaml" in missing.stderr
    zero = swarmrt("repair", GATE, "-o", tmp_path / "o.yaml", "--max-states", "0")
    assert zero.returncode == 2
    assert "--max-states 0: expected a whole number from 1" in zero.stderr
    assert zero.stderr.count("\n") == 1


def test_a_search_a_bound_of_the_semantics_cut_is_bounded_and_says_by_what() -> None:
    """A finished graph whose runs max_lag cut is not a complete search: the row names the bound."""
    row = Verified("async", "2", "x", Search.BOUNDED, 100, 1.0, budget=20_000, cut="max_lag cut 733 step(s)")
    assert row.verdict() == "no violation within the bounds (max_lag cut 733 step(s))"
    assert "clean" not in row.verdict()
    assert "complete" not in Certificate("d", (row,)).summary()
