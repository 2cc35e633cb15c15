"""swarmrt inject --compose: each process fault as the engine command it is, and each refusal in one line."""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from pathlib import Path

import pytest

from swarmrt.core.errors import UsageError
from swarmrt.ops.compose_faults import process_fault, robot_services

PROGRAM = ["docker-compose"]


class Engine:
    """A stand-in for docker-compose and docker: answers from a table of container states, records commands."""

    def __init__(self, running: dict[str, bool], services: str = "init\nrouter\nrobot-0\nrobot-1\nrobot-2\n") -> None:
        self.running = running
        self.services = services
        self.calls: list[list[str]] = []

    def __call__(self, cmd: Sequence[str]) -> subprocess.CompletedProcess[str]:
        cmd = list(cmd)
        self.calls.append(cmd)
        if cmd[-2:] == ["config", "--services"]:
            return subprocess.CompletedProcess(cmd, 0, self.services, "")
        if cmd[-3:-1] == ["ps", "-q"]:
            return subprocess.CompletedProcess(cmd, 0, f"id-{cmd[-1]}\n", "")
        if cmd[:2] == ["docker", "inspect"]:
            return subprocess.CompletedProcess(cmd, 0, str(self.running[cmd[-1].removeprefix("id-")]).lower(), "")
        return subprocess.CompletedProcess(cmd, 0, "", "")


@pytest.fixture
def compose(tmp_path: Path) -> Path:
    path = tmp_path / "compose.yaml"
    path.write_text("services: {}\n")
    return path


@pytest.mark.parametrize(
    ("action", "running", "args", "said"),
    [
        ("kill", True, ["kill", "-s", "SIGKILL"], "robot-1 killed with SIGKILL (a crash)"),
        ("stop", True, ["pause"], "robot-1 paused (every process in it frozen)"),
        ("cont", True, ["unpause"], "robot-1 unpaused"),
        ("restart", False, ["start"], "robot-1 started again from its durable record"),
    ],
)
def test_each_fault_is_one_engine_command_on_the_robots_service(
    compose: Path, monkeypatch: pytest.MonkeyPatch, action: str, running: bool, args: list[str], said: str
) -> None:
    monkeypatch.setattr("shutil.which", lambda name: f"/usr/bin/{name}")
    engine = Engine({"robot-1": running})
    assert process_fault(compose, action, 1, PROGRAM, engine) == said
    assert engine.calls[-1] == [*PROGRAM, "-f", str(compose), *args, "robot-1"]


@pytest.mark.parametrize(
    ("action", "running", "refusal"),
    [
        ("kill", False, "kill robot-1: its container is not running; restart it"),
        ("restart", True, "restart robot-1: its container is still running; kill it first"),
    ],
)
def test_a_fault_that_does_not_fit_the_containers_state_is_refused(
    compose: Path, monkeypatch: pytest.MonkeyPatch, action: str, running: bool, refusal: str
) -> None:
    monkeypatch.setattr("shutil.which", lambda name: f"/usr/bin/{name}")
    engine = Engine({"robot-1": running})
    with pytest.raises(UsageError, match=f"^{refusal}$"):
        process_fault(compose, action, 1, PROGRAM, engine)
    assert not any(c[-1] == "robot-1" and c[3] in ("kill", "start") for c in engine.calls)


def test_robots_are_the_robot_n_services_and_others_are_refused(compose: Path) -> None:
    engine = Engine({}, services="init\nrouter\nrobot-0\nrobot-2\nrobot-x\ndashboard\n")
    assert robot_services(compose, PROGRAM, engine) == [0, 2]
    with pytest.raises(UsageError, match=r"has no service robot-1 \(its robots: \[0, 2\]\)"):
        process_fault(compose, "kill", 1, PROGRAM, engine)
    with pytest.raises(UsageError, match="it has no robot-N service"):
        robot_services(compose, PROGRAM, Engine({}, services="router\n"))
    with pytest.raises(UsageError, match="no such file"):
        robot_services(compose.parent / "nope.yaml", PROGRAM, engine)


def test_an_engine_that_fails_is_one_line_with_its_last_words(compose: Path) -> None:
    def refuses(cmd: Sequence[str]) -> subprocess.CompletedProcess[str]:
        return subprocess.CompletedProcess(list(cmd), 1, "", "line one\nERROR: no such project\n")

    with pytest.raises(UsageError, match=r"docker-compose refused it: ERROR: no such project$"):
        robot_services(compose, PROGRAM, refuses)


@pytest.mark.parametrize("name", ["x" * 5000, "a\0b", "/proc/x/y", "/dev/null", "/"])
def test_a_compose_file_that_cannot_be_read_is_one_line(name: str) -> None:
    with pytest.raises(UsageError, match=r"^--compose .*: (no such file|cannot be read .*)$") as e:
        robot_services(Path(name), PROGRAM, Engine({}))
    assert len(str(e.value)) < 300
