"""The swarmrt command line, run as a real subprocess: exit codes, JSON, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarmrt.cli._verify import PROGRESS_S

ROOT = Path(__file__).resolve().parent.parent
FLAWED = ROOT / "robots" / "specs" / "paper_flawed.yaml"


def swarmrt(*args: str | Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmrt", *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_check_flawed_json_and_exit_1() -> None:
    out = swarmrt("check", FLAWED, "--symmetry", "off", "--json")
    assert out.returncode == 1, out.stderr
    j = json.loads(out.stdout)
    assert j["states"] == 64
    assert j["deadlock"] is True
    assert j["livelock"] is True
    assert j["violations"] == {"one-path-finder": True}
    assert j["robots"] == 3
    assert j["semantics"] == "csp"
    assert j["symmetry"] is False
    assert isinstance(j["seconds"], float)


def test_check_clean_spec_exits_0(tmp_path: Path) -> None:
    spec = tmp_path / "ok.yaml"
    spec.write_text(
        "name: ok\nrobots: 2\ninitial: a\nstates: [a, b]\ntransitions:\n"
        "  - {from: a, event: go, to: b}\n  - {from: b, event: back, to: a}\nprogress: [back]\n"
    )
    out = swarmrt("check", spec, "--robots", "5")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "ok    deadlock: none" in out.stdout


def test_check_prints_timelines() -> None:
    out = swarmrt("check", FLAWED)
    assert out.returncode == 1
    assert "shortest counterexample: invariant one-path-finder" in out.stdout
    assert "detect → path_finding" in out.stdout


def test_cutoff_flag() -> None:
    out = swarmrt("check", FLAWED, "--cutoff", "--json")
    j = json.loads(out.stdout)
    assert j["cutoff"]["verdicts"]["violation:one-path-finder"]["statement"] == "fails for every k >= 2"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            "name: x\nrobots: 2\ninitial: a\nstates: [a]\ntransitions:\n  - {from: a, event: e, to: q}\n",
            "transitions[0].to: unknown state 'q'",
        ),
        ("name: x\nrobots: 2\ninitial: a\nstates: [a, a]\ntransitions: []\n", "states[1]: duplicate state 'a'"),
        (
            "name: x\nrobots: 2\ninitial: a\nstates: [a]\ntransitions:\n  - {from: a, send: c, to: a}\n",
            "transitions[0].send: unknown channel 'c'",
        ),
        (
            "name: x\nrobots: 2\ninitial: a\nstates: [a]\ntransitions: []\ninvariants:\n"
            "  - {name: i, at_most: 1, of: [b]}\n",
            "invariants[0].of[0]: unknown state 'b'",
        ),
        ("name: x\nrobots: many\ninitial: a\nstates: [a]\ntransitions: []\n", "robots: expected an integer"),
        ("name: x\nrobots: 2\nstates: [a]\ntransitions: []\n", "missing key 'initial'"),
    ],
)
def test_bad_spec_is_one_line_and_exit_2(tmp_path: Path, text: str, needle: str) -> None:
    spec = tmp_path / "bad.yaml"
    spec.write_text(text)
    for cmd in ("check", "csp"):
        out = swarmrt(cmd, spec)
        assert out.returncode == 2, (cmd, out.stdout, out.stderr)
        assert "Traceback" not in out.stderr
        assert str(spec) in out.stderr
        assert needle in out.stderr
        assert len(out.stderr.strip().splitlines()) == 1


def test_missing_file_and_bad_robots() -> None:
    out = swarmrt("check", "no/such.yaml")
    assert out.returncode == 2
    assert "no/such.yaml: no such file" in out.stderr
    assert "Traceback" not in out.stderr
    out = swarmrt("check", FLAWED, "--robots", "0")
    assert out.returncode == 2
    assert "at least 1 robot" in out.stderr


def test_unreachable_state_warning(tmp_path: Path) -> None:
    spec = tmp_path / "w.yaml"
    spec.write_text("name: x\nrobots: 2\ninitial: a\nstates: [a, z]\ntransitions:\n  - {from: a, event: e, to: a}\n")
    out = swarmrt("check", spec)
    assert "warning" in out.stderr
    assert "'z' is unreachable" in out.stderr


def test_csp_exports(tmp_path: Path) -> None:
    cspm, pml = tmp_path / "m.csp", tmp_path / "m.pml"
    out = swarmrt("csp", FLAWED, "--cspm", cspm, "--promela", pml)
    assert out.returncode == 0, out.stderr
    assert "→" in out.stdout
    assert "assert SWARM :[deadlock free [F]]" in cspm.read_text()
    assert "proctype" in pml.read_text()


def test_repair_writes_the_committed_corrected_design(tmp_path: Path) -> None:
    out = tmp_path / "corrected.yaml"
    run = swarmrt("repair", FLAWED, "-o", out, "--quick")
    assert run.returncode == 0, run.stderr
    assert "trigger: detect" in run.stdout
    assert "C = (m & s!s → P) □ (s?s → C_s)" in run.stdout
    committed = ROOT / "robots" / "specs" / "paper_corrected.yaml"
    assert out.read_text() == committed.read_text()


def test_repair_of_a_clean_spec_says_so(tmp_path: Path) -> None:
    out = tmp_path / "same.yaml"
    run = swarmrt("repair", ROOT / "robots" / "specs" / "paper_corrected.yaml", "-o", out, "--robots", "3", "--quick")
    assert run.returncode == 0, run.stderr
    assert "nothing to repair, the spec is returned unchanged" in run.stdout


def test_check_async_json_and_fault_flags_need_async() -> None:
    corrected = ROOT / "robots" / "specs" / "paper_corrected.yaml"
    out = swarmrt("check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--loss", "--json")
    assert out.returncode == 0, out.stdout + out.stderr
    j = json.loads(out.stdout)
    assert j["semantics"] == "async"
    assert j["network"] == "loss"
    assert j["clean"] is True
    assert set(j["violations"]) == {"one-path-finder", "one-master-per-round", "follower-follows-its-master"}
    bad = swarmrt("check", corrected, "--loss", "--crash", "1")
    assert bad.returncode == 2
    assert "--loss, --crash need --semantics async" in bad.stderr
    broken = swarmrt(
        "check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--reorder", "--variant", "ack-twice"
    )
    assert broken.returncode == 1
    assert "FAIL  invariant one-master-per-round" in broken.stdout
    pooled = swarmrt("check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--json")
    assert pooled.returncode == 0, pooled.stdout + pooled.stderr
    j = json.loads(pooled.stdout)
    assert j["clean"] is True
    assert j["liveness_judged"] is False
    assert j["complete"] is True
    assert "message pools" in j["network"]
    assert "--pool need" in swarmrt("check", corrected, "--pool").stderr
    bounded = swarmrt("check", corrected, "--semantics", "async", "--pool", "--channel-bound", "3")
    assert bounded.returncode == 2
    assert "--channel-bound 3 means nothing with --pool" in bounded.stderr
    assert j["covering"]["covered_states"] > 0
    assert "covering search" in j["network"]
    full = swarmrt(
        "check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--no-covering", "--json"
    )
    assert full.returncode == 0, full.stdout + full.stderr
    assert json.loads(full.stdout)["states"] > j["states"], full.stdout + full.stderr
    alone = swarmrt("check", corrected, "--semantics", "async", "--no-covering")
    assert alone.returncode == 2
    assert "--no-covering needs --pool" in alone.stderr
    assert j["folded"] == ["{idle, detection} (locate, reject)"]
    assert "local cycles folded" in j["network"]
    unfolded = swarmrt(
        "check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--no-fold", "--json"
    )
    u = json.loads(unfolded.stdout)
    assert u["states"] > j["states"], unfolded.stdout + unfolded.stderr
    assert "folded" not in u, unfolded.stdout + unfolded.stderr
    assert u["clean"] is True, unfolded.stdout + unfolded.stderr
    lone = swarmrt("check", corrected, "--semantics", "async", "--no-fold")
    assert lone.returncode == 2
    assert "--no-fold needs --pool" in lone.stderr


def test_check_pooled_crash_with_each_failure_detector() -> None:
    """--detector picks who sees a crash when; the late one has more runs, so more states, and the same verdicts."""
    corrected = ROOT / "robots" / "specs" / "paper_corrected.yaml"
    base = ("check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--crash", "1", "--json")
    runs = {d: swarmrt(*base, "--detector", d) for d in ("perfect", "late")}
    for d, run in runs.items():
        assert run.returncode == 0, run.stdout + run.stderr
        assert f"crash+restart 1 (messages kept, {d} failure detector)" in json.loads(run.stdout)["network"]
    perfect, late = (json.loads(runs[d].stdout) for d in ("perfect", "late"))
    assert perfect["clean"]
    assert late["clean"]
    assert perfect["complete"]
    assert late["complete"]
    assert perfect["states"] < late["states"]
    assert json.loads(swarmrt(*base).stdout)["states"] == perfect["states"]  # the default
    lone = swarmrt("check", corrected, "--semantics", "async", "--crash", "1", "--detector", "late")
    assert lone.returncode == 2, lone.stderr
    assert "--detector late needs --pool" in lone.stderr, lone.stderr
    assert "--detector need" in swarmrt("check", corrected, "--detector", "perfect").stderr


def test_check_progress_lines_and_an_interrupted_search(tmp_path: Path) -> None:
    """--progress S tells how far a long search got; Ctrl-C stops it with the figures, not a traceback."""
    import select
    import signal
    import time

    corrected = ROOT / "robots" / "specs" / "paper_corrected.yaml"
    small = ("check", corrected, "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--partition", "1")
    told = swarmrt(*small, "--no-covering", "--progress", "0.01")
    assert told.returncode == 0, told.stderr
    lines = told.stderr.splitlines()
    assert lines, told.stderr
    assert all(line.startswith("searching: ") and " states, " in line for line in lines), told.stderr
    quiet = swarmrt(*small, "--no-covering")  # a search that ends within the default interval: nothing extra
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stderr == "", quiet.stderr
    bad = swarmrt(*small, "--progress", "-1")
    assert bad.returncode == 2
    assert "--progress -1: expected a number of seconds >= 0" in bad.stderr
    # a search far too long to end here (k=3 with a crash): stopped with SIGINT once it told its progress;
    # no --progress, and stderr is a pipe, not a terminal: the default heartbeat comes all the same
    cmd = [sys.executable, "-m", "swarmrt", "check", str(corrected), "--semantics", "async", "-k", "3"]
    cmd += ["--rounds", "1", "--pool", "--crash", "1"]
    # as a terminal's foreground job: SIGINT at its default, even when this test runs where it is
    # ignored (a background job of a shell script inherits SIGINT ignored, and so would the search)
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert proc.stderr is not None
        started = time.monotonic()
        first, deadline = "", started + 60
        while not first.startswith("searching: ") and time.monotonic() < deadline:
            if select.select([proc.stderr], [], [], 1)[0]:
                first = proc.stderr.readline()
        assert first.startswith("searching: "), first
        assert time.monotonic() - started >= PROGRESS_S  # not before the interval has passed
        assert first.endswith(" GB\n"), first  # the memory held
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130, err
    assert "interrupted: the search stopped after " in err, err
    assert "states" in err, err
    assert "Traceback" not in err, err
    assert out == ""  # no verdict for a search cut short


@pytest.mark.parametrize("symmetry", ["on", "off"])
def test_a_csp_search_that_cannot_fit_says_so_and_stops_at_its_memory_budget(symmetry: str) -> None:
    """k=1000: the bound is told before the search, which stops at its budget with one line, not a MemoryError."""
    spec = ROOT / "robots" / "specs" / "paper_flawed.yaml"
    run = swarmrt("check", spec, "--robots", "1000", "--symmetry", symmetry, "--max-memory", "0.25", timeout=90)
    assert run.returncode == 2, run.stderr
    assert run.stdout == ""  # no verdict
    lines = run.stderr.splitlines()
    # a search that runs past the heartbeat's interval (on a loaded machine) tells its progress too
    note, stopped = [line for line in lines if not line.startswith("searching: ")]
    assert all(" states, " in line for line in lines if line.startswith("searching: ")), lines
    assert note.startswith("note: 1000 robots of 4 states have up to "), note
    assert ("167,668,501 meta-states" if symmetry == "on" else "10^602 meta-states") in note
    assert stopped.startswith("swarmrt check: stopped: the search held "), stopped
    assert stopped.endswith("past its memory budget of 0.2 GB (--max-memory); no verdict"), stopped
    small = swarmrt("check", spec, "--robots", "3", "--max-memory", "0.25")
    assert small.returncode == 1  # the flawed design's verdicts, as without a budget
    assert small.stderr == ""  # a search that fits the budget gets no note
