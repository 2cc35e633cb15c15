"""compose.yaml run for real: the whole stack up under a container engine, a robot killed and restarted, down.

No registry is reachable here, so the base image is built from Debian packages (debootstrap) and imported;
Debian's podman serves the Docker API on a socket of the test's own and docker-compose drives it. podman
runs healthchecks from systemd timers, and this machine has no systemd, so the test runs them itself every
second (`podman healthcheck run`), as the timers would. Skipped where podman, debootstrap or docker-compose
is missing, unless SWARMRT_REQUIRE_COMPOSE=1 (CI installs them), where that is a failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "compose.yaml"
BASE = "localhost/swarmrt-base:bookworm"
PROJECT = "swarmrt-live"
LIMITS = ["--ulimit", "nofile=20000:20000", "--ulimit", "nproc=4096:4096"]


def _missing() -> list[str]:
    return [tool for tool in ("podman", "debootstrap", "docker-compose") if shutil.which(tool) is None]


def _require() -> None:
    missing = _missing()
    if missing and os.environ.get("SWARMRT_REQUIRE_COMPOSE") == "1":
        pytest.fail(f"SWARMRT_REQUIRE_COMPOSE=1 but {', '.join(missing)} not installed")
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed")
    if os.geteuid() != 0:
        pytest.skip("the engine runs as root here (debootstrap and podman's storage)")


def _sh(cmd: list[str], timeout: float, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, check=False)


def _base_image(work: Path) -> None:
    """The base image: Debian bookworm's minimal system with Python 3.11 and venv, from Debian's packages."""
    if _sh(["podman", "image", "exists", BASE], 60).returncode == 0:
        return
    rootfs = work / "rootfs"
    boot = _sh(
        ["debootstrap", "--variant=minbase", "--include=python3,python3-venv,ca-certificates", "bookworm", str(rootfs)],
        900,
    )
    assert boot.returncode == 0, boot.stdout[-2000:] + boot.stderr[-2000:]
    tar = subprocess.Popen(["tar", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
    imported = subprocess.run(["podman", "import", "-", BASE], stdin=tar.stdout, capture_output=True, timeout=300)
    tar.wait(timeout=60)
    assert imported.returncode == 0, imported.stderr
    shutil.rmtree(rootfs, ignore_errors=True)


def _build() -> None:
    """The swarmrt image from the repository's Dockerfile, on that base (pip reaches PyPI from the build)."""
    cmd = ["podman", "build", "-q", *LIMITS, "--network", "host", "--build-arg", f"BASE={BASE}", "-t", "swarmrt:latest"]
    ca = os.environ.get("PIP_CERT") or os.environ.get("SSL_CERT_FILE")
    if ca and Path(ca).is_file():  # a proxy that re-signs TLS: pip in the build trusts what this machine trusts
        cmd += ["-v", f"{ca}:/etc/ssl/host-ca.crt:ro", "--build-arg", "PIP_CERT=/etc/ssl/host-ca.crt"]
    done = _sh([*cmd, str(ROOT)], 1200)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


@pytest.fixture(scope="module")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """The environment of docker-compose: the Docker API of a podman service on a socket of this test's."""
    _require()
    work = tmp_path_factory.mktemp("engine")
    sock = work / "podman.sock"
    service = subprocess.Popen(
        ["podman", "system", "service", "--time=0", f"unix://{sock}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not sock.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sock.exists(), "podman system service did not open its socket in 30 s"
        _base_image(work)
        _build()
        env = {**os.environ, "DOCKER_HOST": f"unix://{sock}", "COMPOSE_PROJECT_NAME": PROJECT}
        yield env
    finally:
        service.terminate()
        try:
            service.wait(timeout=20)
        except subprocess.TimeoutExpired:
            service.kill()
            service.wait(timeout=10)


@contextlib.contextmanager
def _healthchecks() -> Iterator[None]:
    """Run the project's containers' healthchecks every second, as podman's systemd timers would."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(1.0):
            names = _sh(["podman", "ps", "--filter", f"label=com.docker.compose.project={PROJECT}", "-q"], 30)
            for cid in names.stdout.split():
                with contextlib.suppress(subprocess.TimeoutExpired):
                    _sh(["podman", "healthcheck", "run", cid], 30)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=60)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _compose(env: dict[str, str], *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return _sh(["docker-compose", "-f", str(COMPOSE), *args], timeout, env)


def _inject(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return _sh([sys.executable, "-m", "swarmrt", "inject", "--compose", str(COMPOSE), *args], 180, env)


def test_the_stack_comes_up_survives_a_killed_robot_and_goes_down(engine: dict[str, str], tmp_path: Path) -> None:
    """init makes the key and certificates, the robots run rounds, one is killed and restarted: no illegal state."""
    runs = tmp_path / "runs"
    runs.mkdir()
    env = {**engine, "SWARMRT_RUNS": str(runs), "SWARMRT_ROUTER_PORT": str(_free_port())}
    try:
        with _healthchecks():
            up = _compose(env, "up", "-d")
            assert up.returncode == 0, up.stdout[-3000:] + up.stderr[-3000:]
            init = _compose(env, "logs", "--no-color", "init", timeout=60)
            assert "init: made the swarm key" in init.stdout, init.stdout
            assert "init: made the certificates" in init.stdout, init.stdout
            time.sleep(20)  # rounds go on
            frame = _compose(
                env,
                *("run", "--rm", "-T", "dashboard", "swarmrt", "dash", "--swarm", "compose"),
                *("--key-file", "/secrets/swarm.key", "--spec", "robots/specs/paper_corrected.yaml"),
                *("--robots", "3", "--once", "--wait", "6", "--width", "140"),
                timeout=180,
            )
            assert frame.returncode == 0, frame.stdout[-3000:] + frame.stderr[-3000:]
            for robot in range(3):
                assert f"robot-{robot}" in frame.stdout or f" {robot} " in frame.stdout, frame.stdout
            killed = _inject(env, "kill", "1")
            assert killed.returncode == 0, killed.stderr
            assert killed.stdout.strip() == "robot-1 killed with SIGKILL (a crash)"
            again = _inject(env, "kill", "1")
            assert again.returncode == 2, again.stderr
            assert "its container is not running" in again.stderr, again.stderr
            time.sleep(5)
            restarted = _inject(env, "restart", "1")
            assert restarted.returncode == 0, restarted.stderr
            assert restarted.stdout.strip() == "robot-1 started again from its durable record"
            time.sleep(25)  # it rejoins, and rounds go on
            stopped = _compose(env, "stop", timeout=180)
            assert stopped.returncode == 0, stopped.stderr
        report = json.loads((runs / "compose" / "report.json").read_text())
        assert report["rounds_completed"] >= 2, report["rounds_completed"]
        assert report["illegal_meta_states"] == 0, report["illegal_intervals"]
        assert report["consensus_disagreements"] == 0, report["disagreements_by_kind"]
        assert report["crashes"] >= 1, (report["crashes"], report["rejoins"])
        assert report["rejoins"] >= 1, (report["crashes"], report["rejoins"])
        names = {p.name for p in (runs / "compose").glob("*.mcap")}
        assert {"robot-0.mcap", "robot-1.mcap", "robot-2.mcap", "supervisor.mcap"} <= names, names
    finally:
        _compose(env, "down", "-v", "--remove-orphans", timeout=180)
