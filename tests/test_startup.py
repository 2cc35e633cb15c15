"""A robot's start-up: start times it refuses, a bounded object schedule, and signals honoured in every phase.

The end-to-end tests start real ``python -m robots`` processes (on a loopback port of their own,
no peers), each bounded in time and stopped by pid when the test ends, pass or fail.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from robots.startup import MAX_START_AGE_S, Interrupted, StopSignals, check_start_at
from swarmrt.core.errors import UsageError
from swarmrt.runtime.environment import AbstractEnvironment, EnvModel, ObjectSchedule
from swarmrt.runtime.zenoh_transport import free_tcp_ports
from swarmrt.wire import generate_key, write_key

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = str(ROOT / "robots" / "specs" / "paper_corrected.yaml")
NOW = 1_766_400_000 * 10**9  # a fixed "now" for the pure checks


# ---------------------------------------------------------------------------------------------- --start-at


def test_start_at_zero_and_recent_or_near_future_starts_are_accepted() -> None:
    assert check_start_at(0, NOW) == 0
    assert check_start_at(NOW - 3600 * 10**9, NOW) == NOW - 3600 * 10**9  # a robot restarted an hour in
    assert check_start_at(NOW + 5 * 10**9, NOW) == NOW + 5 * 10**9


def test_a_start_in_1970_is_refused_in_one_line_naming_the_flag_and_the_window() -> None:
    with pytest.raises(UsageError) as e:
        check_start_at(1, NOW)
    text = str(e.value)
    assert text.startswith("--start-at 1: 1970-01-01 00:00:00 UTC, ")
    assert "days ago" in text
    assert "within the last 24.0 h" in text
    assert "at most 60.0 min ahead" in text
    assert "0 starts now" in text
    assert "\n" not in text


def test_a_start_in_seconds_is_refused_with_a_hint() -> None:
    with pytest.raises(UsageError, match=r"reads as seconds; the flag takes nanoseconds"):
        check_start_at(NOW // 10**9 - 10, NOW)


def test_a_start_far_ahead_or_negative_is_refused() -> None:
    with pytest.raises(UsageError, match=r"ahead; a swarm's start must lie"):
        check_start_at(NOW + 2 * 3600 * 10**9, NOW)
    with pytest.raises(UsageError, match=r"expected 0 \(start now\)"):
        check_start_at(-5, NOW)
    with pytest.raises(UsageError, match=r"ago"):
        check_start_at(NOW - int(MAX_START_AGE_S + 60) * 10**9, NOW)


# ---------------------------------------------------------------------------------------------- the schedule


def test_the_schedule_is_the_running_sum_of_its_seeded_gaps() -> None:
    import random

    from swarmrt.runtime.environment import lognormal_ms

    model = EnvModel()
    sched = ObjectSchedule(random.Random("7/objects"), model)
    rng = random.Random("7/objects")
    t, expected = 0.0, [0.0]
    for _ in range(50):
        t += max(0.5, lognormal_ms(rng, *model.object_gap_ms)) / 1000.0
        expected.append(t)
    assert [sched.time_of(e) for e in range(51)] == expected
    assert sched.index_at(expected[10]) == 10
    assert sched.index_at(expected[10] - 1e-9) == 9


def test_the_schedule_keeps_a_bounded_window_however_far_it_is_drawn() -> None:
    env = AbstractEnvironment(1, 0, 3, EnvModel(object_gap_ms=(10.0, 1.0)))
    env.delay("locate", 1500.0)  # ~150,000 appearances at 10 ms
    kept = len(env.schedule._times)
    assert kept <= 2 * ObjectSchedule.KEEP
    assert env.seen >= 140_000


def test_a_time_beyond_the_schedules_bound_is_a_usage_error_not_a_hang() -> None:
    env = AbstractEnvironment(1, 0, 3)
    started = time.monotonic()
    with pytest.raises(UsageError, match=r"the object schedule: reaching t = .* needs more than 250000"):
        env.delay("locate", NOW / 1e9)
    assert time.monotonic() - started < 30
    assert len(env.schedule._times) <= 2 * ObjectSchedule.KEEP


# ---------------------------------------------------------------------------------------------- StopSignals


@pytest.fixture
def restore_handlers() -> Iterator[None]:
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def test_a_signal_during_start_up_raises_and_undoes_what_was_opened(restore_handlers: None) -> None:
    guard = StopSignals()
    guard.install()
    undone: list[str] = []
    guard.on_abort(lambda: undone.append("recorder"))
    guard.on_abort(lambda: undone.append("transport"))
    with pytest.raises(Interrupted) as e:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)  # the handler runs at the next bytecode
    assert e.value.name == "SIGTERM"
    guard.abort()
    assert undone == ["transport", "recorder"]


def test_once_running_the_first_signal_stops_cleanly_and_a_second_one_raises(restore_handlers: None) -> None:
    guard = StopSignals()
    guard.install()
    guard.on_abort(lambda: pytest.fail("start-up is over: nothing to undo"))
    stops: list[int] = []
    guard.running(lambda: stops.append(1))
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.05)
    assert stops == [1]
    assert guard.phase == "running"
    with pytest.raises(Interrupted):
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(1)
    guard.abort()


# ---------------------------------------------------------------------------------------------- real processes


def _robot(tmp_path: Path, *extra: str) -> subprocess.Popen[bytes]:
    key = tmp_path / "swarm.key"
    if not key.exists():
        write_key(key, generate_key())
    port = free_tcp_ports(1)[0]
    cmd = [sys.executable, "-m", "robots", "--id", "0", "--spec", CORRECTED, "--robots", "2"]
    cmd += ["--key-file", str(key), "--run-dir", str(tmp_path / "run"), "--swarm", "startup-test"]
    cmd += ["--zenoh-mode", "peer", "--zenoh-listen", f"tcp/127.0.0.1:{port}", *extra]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=str(ROOT))


def _reap(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.kill()
    p.communicate(timeout=30)


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_robot_started_at_1_exits_promptly_with_one_clear_line(tmp_path: Path) -> None:
    p = _robot(tmp_path, "--start-at", "1", "--duration", "1")
    try:
        _out, err = p.communicate(timeout=60)
    finally:
        _reap(p)
    lines = err.decode().strip().splitlines()
    assert p.returncode == 2, lines
    assert len(lines) == 1, lines
    assert lines[0].startswith("robot 0: error: --start-at 1: 1970-01-01"), lines


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_robot_started_at_1_honours_sigterm(tmp_path: Path) -> None:
    p = _robot(tmp_path, "--start-at", "1", "--duration", "1")
    try:
        time.sleep(1.5)
        if p.poll() is None:
            os.kill(p.pid, signal.SIGTERM)
        p.communicate(timeout=30)
    finally:
        _reap(p)
    assert p.returncode in (2, 128 + signal.SIGTERM, -signal.SIGTERM), p.returncode


@pytest.mark.e2e
@pytest.mark.timeout(180)
@pytest.mark.parametrize("after_s", [0.05, 0.15, 0.25, 0.4, 4.0])
def test_robot_honours_sigterm_in_every_phase_of_start_up(tmp_path: Path, after_s: float) -> None:
    """Importing (0.05-0.25 s: Zenoh's native module among them), opening its session (0.4 s), waiting (4 s)."""
    start_at = time.time_ns() + 60 * 10**9
    p = _robot(tmp_path, "--start-at", str(start_at), "--await-supervisor", "60")
    try:
        time.sleep(after_s)
        assert p.poll() is None, p.communicate(timeout=30)
        sent = time.monotonic()
        os.kill(p.pid, signal.SIGTERM)
        _out, err = p.communicate(timeout=30)
        took = time.monotonic() - sent
    finally:
        _reap(p)
    assert took < 20, took
    # -SIGTERM: so early that the interpreter had not yet run robots/__main__.py (the default action)
    assert p.returncode in (0, 128 + signal.SIGTERM, -signal.SIGTERM), (p.returncode, err.decode())
    assert b"Traceback" not in err, err.decode()
