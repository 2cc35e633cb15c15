"""A pooled search with crashes split by who may crash: one search per share, in parallel (swarmrt.verify.shares)."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from swarmrt.core.consensus import Variant
from swarmrt.core.spec import load_spec
from swarmrt.runtime.cluster import DaskRunner, open_runner
from swarmrt.verify.asynccheck import check_async
from swarmrt.verify.asyncsem import ONE_MASTER, AsyncOptions, AsyncSystem
from swarmrt.verify.checker import CheckResult
from swarmrt.verify.covering import explore_covering
from swarmrt.verify.shares import check_shares

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = ROOT / "robots" / "specs" / "paper_corrected.yaml"
POOLED_CRASH = AsyncOptions(pool=True, crash=1, rounds=1)


def test_below_the_root_each_share_is_a_graph_of_its_own() -> None:
    """Every stored state but the root belongs to one share's search, and together they are the one search's."""
    spec = load_spec(CORRECTED)
    one = AsyncSystem(spec, 2, POOLED_CRASH)
    assert one.shares() == [(1, 0), (0, 1)]
    whole, _ = explore_covering(one)
    parts = []
    for share in one.shares():
        system = AsyncSystem(spec, 2, AsyncOptions(pool=True, crash=1, rounds=1, share=share))
        root = system.initial_state()
        assert [step.detail for step, _ in system.successors(root)] == [share]  # the root's one choice
        graph, _ = explore_covering(system)
        assert graph.order[0] == root
        assert all(tuple(b.crashes + b.crashed for b in g.local) == share for g in graph.order[1:])
        parts.append(set(graph.order))
    assert parts[0] & parts[1] == {whole.order[0]}
    assert parts[0] | parts[1] == set(whole.order)


def test_the_shares_add_up_to_the_one_search_in_this_process_and_in_workers(
    local_runner: DaskRunner, dask_cluster: str
) -> None:
    spec = load_spec(CORRECTED)
    one = check_async(spec, robots=2, options=POOLED_CRASH)
    here = check_shares(spec, robots=2, options=POOLED_CRASH)
    apart = check_shares(spec, robots=2, options=POOLED_CRASH, runner=local_runner)
    with open_runner(cluster=dask_cluster) as runner:
        far = check_shares(spec, robots=2, options=POOLED_CRASH, runner=runner)
    for r in (here, apart, far):
        assert r.clean
        assert r.extra["complete"]
        assert r.verdicts() == one.verdicts()
        assert (r.states, r.transitions) == (one.states, one.transitions)
        assert [s["crashes"] for s in r.extra["shares"]] == [[1, 0], [0, 1]]
        assert sum(s["states"] for s in r.extra["shares"]) == r.states + 1  # the root, in both
        assert r.extra["network"] == one.extra["network"]
    assert (here.extra["jobs"], here.extra["where"]) == (1, "in this process")
    assert (apart.extra["jobs"], apart.extra["where"]) == (2, "on 2 local worker processes")
    assert (far.extra["jobs"], far.extra["where"]) == (2, f"on the cluster at {dask_cluster}")

    def counts(r: CheckResult) -> list[dict[str, object]]:
        return [{key: v for key, v in s.items() if key != "seconds"} for s in r.extra["shares"]]

    assert counts(here) == counts(apart) == counts(far)


def test_a_counterexample_comes_back_from_the_worker_that_found_it(local_runner: DaskRunner) -> None:
    """A broken variant is caught with the run of the first share whose search found it, starting with its share."""
    spec = load_spec(CORRECTED)
    broken = AsyncOptions(pool=True, crash=1, rounds=1, variant=Variant.ACK_TWICE, max_states=500)
    apart = check_shares(spec, robots=2, options=broken, runner=local_runner)
    assert not apart.clean
    assert not apart.extra["complete"]  # each share's search stopped at 500 states
    assert apart.violations[ONE_MASTER] is not None
    found = [tuple(s["crashes"]) for s in apart.extra["shares"] if not s["clean"]]
    for name, cx in apart.violations.items():
        if cx is not None:
            first, _ = cx.steps[0]
            assert (first.kind, first.detail) == ("faults", found[0]), name
            assert name in AsyncSystem(spec, 2, broken).violated(cx.final())
    here = check_shares(spec, robots=2, options=broken)
    assert here.verdicts() == apart.verdicts()
    assert here.violations == apart.violations  # the same counterexamples, step for step


def test_shares_are_checked() -> None:
    spec = load_spec(CORRECTED)
    with pytest.raises(ValueError, match=r"share \(1, 0\): a sharing-out of the crashes needs pools and crash > 0"):
        AsyncOptions(pool=True, share=(1, 0))
    with pytest.raises(ValueError, match=r"share \(1, 1\): expected crashes per robot, >= 0, that add up to crash=1"):
        AsyncOptions(pool=True, crash=1, share=(1, 1))
    with pytest.raises(ValueError, match=r"share \(1, 0\): expected one number of crashes per robot, 3 robots"):
        AsyncSystem(spec, 3, AsyncOptions(pool=True, crash=1, share=(1, 0)))
    with pytest.raises(ValueError, match="needs pools, crash > 0"):
        check_shares(spec, robots=2, options=AsyncOptions(pool=True))
    described = AsyncOptions(pool=True, crash=2, share=(0, 2, 0)).describe()
    assert "only robot 1 2x may crash" in described


def swarmrt(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmrt", *map(str, args)], capture_output=True, text=True, timeout=300, cwd=ROOT
    )


def test_check_jobs_on_the_command_line() -> None:
    base = ("check", CORRECTED, "--semantics", "async", "-k", "2", "--rounds", "1", "--pool", "--crash", "1")
    split = swarmrt(*base, "--jobs", "2", "--progress", "0.01")
    assert split.returncode == 0, split.stdout + split.stderr
    assert "one search per way of sharing out the crashes, 2 at a time on 2 local worker processes:" in split.stdout
    assert "    only robot 0 1x may crash: " in split.stdout
    assert "    only robot 1 1x may crash: " in split.stdout
    labels = {line.split(": searching: ")[0] for line in split.stderr.splitlines()}
    assert labels == {"only robot 0 1x may crash", "only robot 1 1x may crash"}, split.stderr
    as_json = json.loads(swarmrt(*base, "--jobs", "2", "--json").stdout)
    alone = json.loads(swarmrt(*base, "--json").stdout)
    assert (as_json["states"], as_json["transitions"]) == (alone["states"], alone["transitions"])
    assert as_json["clean"]
    assert alone["clean"]
    assert [s["crashes"] for s in as_json["shares"]] == [[1, 0], [0, 1]]
    assert "shares" not in alone
    for flags, needs in (
        (("--pool",), "--jobs 2 needs --pool and --crash"),
        (("--crash", "1"), "--jobs 2 needs --pool and --crash"),
    ):
        bad = swarmrt("check", CORRECTED, "--semantics", "async", "-k", "2", *flags, "--jobs", "2")
        assert bad.returncode == 2, bad.stderr
        assert needs in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr, bad.stderr
    assert "--jobs needs --semantics async" in swarmrt("check", CORRECTED, "--jobs", "2").stderr
    assert swarmrt(*base, "--jobs", "0").returncode == 2


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc/*/stat: its 4th field, after the name in brackets)."""
    out: list[int] = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
    return sorted(out)


def _split_search_started() -> tuple[subprocess.Popen[str], list[int]]:
    """A split search far too long to end here (k=3 with a crash), once both its workers told their progress."""
    cmd = [sys.executable, "-m", "swarmrt", "check", str(CORRECTED), "--semantics", "async", "-k", "3"]
    cmd += ["--rounds", "1", "--pool", "--crash", "1", "--jobs", "2", "--progress", "0.2"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    told: set[str] = set()
    deadline = time.monotonic() + 120
    while len(told) < 2 and time.monotonic() < deadline:
        if select.select([proc.stderr], [], [], 1)[0]:
            line = proc.stderr.readline()
            if ": searching: " in line:
                told.add(line.split(": searching: ")[0])
    return proc, _children(proc.pid) if len(told) == 2 else []


def _stopped(proc: subprocess.Popen[str], workers: list[int], how: Callable[[], None]) -> tuple[str, str]:
    """``how`` done to the running search; its output once it ended; every process it started gone."""
    try:
        assert len(workers) >= 2, workers  # the two workers (and multiprocessing's resource tracker)
        how()
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for pid in workers:  # if the test failed: stop what it started
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    gone = time.monotonic() + 10
    while any(Path(f"/proc/{pid}").exists() for pid in workers) and time.monotonic() < gone:
        time.sleep(0.1)
    assert not any(Path(f"/proc/{pid}").exists() for pid in workers), workers
    return out, err


def test_ctrl_c_stops_every_worker() -> None:
    """An interrupted split search leaves no worker behind, and says it stopped, without a traceback."""
    proc, workers = _split_search_started()
    out, err = _stopped(proc, workers, lambda: proc.send_signal(signal.SIGINT))
    assert proc.returncode == 130, err
    assert "interrupted: the search stopped" in err, err
    assert "Traceback" not in err, err
    assert out == ""


def _cmdline(pid: int) -> bytes:
    """The command line of ``pid``; empty once it has ended (a process may end between listing and reading)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _searching(proc: subprocess.Popen[str]) -> list[int]:
    """The search's worker processes (spawned by their nannies: not multiprocessing's resource tracker)."""
    return [pid for pid in _children(proc.pid) if b"spawn_main" in _cmdline(pid)]


def _told_again(proc: subprocess.Popen[str], lines: list[str], deadline: float) -> None:
    """Read stderr into ``lines`` until two workers (the ones started in place of the dead) told their progress."""
    assert proc.stderr is not None
    told: set[str] = set()
    while len(told) < 2 and time.monotonic() < deadline:
        if select.select([proc.stderr], [], [], 1)[0]:
            line = proc.stderr.readline()
            lines.append(line)
            if ": searching: " in line and any(" left (died or was stopped)" in x for x in lines):
                told.add(line.split(": searching: ")[0])


def test_a_worker_killed_has_its_search_run_again_and_killed_twice_is_an_error_that_names_it() -> None:
    """A worker that dies (the kernel kills it for want of memory, say): its search runs again; twice, it is named."""
    proc, workers = _split_search_started()
    lines: list[str] = []
    seen = set(workers)

    def kill_twice() -> None:
        # one worker: its search runs again (a unit is lost only once two workers died with it on them).
        # Killing both at once is a race: the scheduler may hand the first one's search to the second
        # in the instant before the second dies, and that search has then died twice.
        first = _searching(proc)
        os.kill(first[0], signal.SIGKILL)
        _told_again(proc, lines, time.monotonic() + 120)
        assert proc.poll() is None, "".join(lines)  # it goes on
        for _ in range(4):  # then every worker, round by round, until a search has died twice
            again = _searching(proc)
            seen.update(again)
            assert first[0] not in again, (again, first)
            for pid in again:
                os.kill(pid, signal.SIGKILL)
            ended = time.monotonic() + 60
            while proc.poll() is None and time.monotonic() < ended and set(_searching(proc)) <= set(again):
                time.sleep(0.2)
            if proc.poll() is not None:
                return

    out, err = _stopped(proc, workers, kill_twice)
    err = "".join(lines) + err
    # the first death is told before its search runs again; the run may end on the next deaths before telling them
    assert sum(" left (died or was stopped); its units run again elsewhere" in x for x in err.splitlines()) >= 1, err
    assert proc.returncode == 2, err
    assert "swarmrt: error: the search where only robot " in err, err
    assert ": lost: each of the 2 worker(s) that ran it died (killed, or out of memory)" in err, err
    assert "Traceback" not in err, err
    assert out == "", err
    assert not any(Path(f"/proc/{pid}").exists() for pid in seen), seen
