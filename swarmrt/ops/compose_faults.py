"""Process faults under docker-compose: ``swarmrt inject --compose FILE kill|stop|cont|restart ROBOT``.

Where ``swarmrt up`` has a launcher that signals its own robot processes, a compose deployment has the
container engine: robot ``N`` is the service ``robot-N``.  A crash is SIGKILL to its container, a hang is
pausing it (the cgroup freezer stops every process in it, as SIGSTOP does one), and a restart starts the
killed container again with the same volumes, so the robot resumes from its durable record.  The engine is
driven through ``docker-compose`` (or ``docker compose``), so this works wherever the compose file does.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path

from swarmrt.core.argtypes import lookup, quote
from swarmrt.core.errors import UsageError

__all__ = ["ACTIONS", "Run", "compose_program", "process_fault", "robot_services"]

# what each process fault asks of the engine, and what it did, in words
ACTIONS: dict[str, tuple[list[str], str]] = {
    "kill": (["kill", "-s", "SIGKILL"], "killed with SIGKILL (a crash)"),
    "stop": (["pause"], "paused (every process in it frozen)"),
    "cont": (["unpause"], "unpaused"),
    "restart": (["start"], "started again from its durable record"),
}

Run = Callable[[Sequence[str]], "subprocess.CompletedProcess[str]"]


def _run(cmd: Sequence[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(cmd), capture_output=True, text=True, timeout=120, check=False)


def compose_program() -> list[str]:
    """The compose command line here: ``docker-compose``, else ``docker compose``; UsageError without either."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker"):
        return ["docker", "compose"]
    raise UsageError("--compose: neither docker-compose nor docker is installed here")


def _last_line(text: str) -> str:
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else "(it printed nothing)"


def robot_services(compose_file: Path, program: list[str], run: Run = _run) -> list[int]:
    """The robot ids of ``compose_file``'s services named ``robot-N``, in order; UsageError when it has none."""
    if not lookup(compose_file.is_file, f"--compose {quote(str(compose_file))}: cannot be read"):
        raise UsageError(f"--compose {quote(str(compose_file))}: no such file")
    done = run([*program, "-f", str(compose_file), "config", "--services"])
    if done.returncode != 0:
        raise UsageError(f"--compose {compose_file}: {' '.join(program)} refused it: {_last_line(done.stderr)}")
    ids = sorted(
        int(name.removeprefix("robot-"))
        for name in done.stdout.split()
        if name.startswith("robot-") and name.removeprefix("robot-").isdigit()
    )
    if not ids:
        raise UsageError(f"--compose {compose_file}: it has no robot-N service")
    return ids


def _running(compose_file: Path, service: str, program: list[str], run: Run) -> bool | None:
    """Whether ``service``'s container runs (paused counts as running); None when the engine cannot tell."""
    ids = run([*program, "-f", str(compose_file), "ps", "-q", service])
    if ids.returncode != 0 or not ids.stdout.split() or not shutil.which("docker"):
        return None
    state = run(["docker", "inspect", "-f", "{{.State.Running}}", ids.stdout.split()[0]])
    if state.returncode != 0:
        return None
    return state.stdout.strip().lower() == "true"


def process_fault(compose_file: Path, action: str, robot: int, program: list[str], run: Run = _run) -> str:
    """Do process fault ``action`` to robot ``robot`` of ``compose_file``; what was done, or UsageError."""
    if action not in ACTIONS:
        raise UsageError(f"unknown process fault {action!r} (known: {', '.join(ACTIONS)})")
    ids = robot_services(compose_file, program, run)
    if robot not in ids:
        raise UsageError(f"robot {robot}: {compose_file} has no service robot-{robot} (its robots: {ids})")
    args, done_text = ACTIONS[action]
    service = f"robot-{robot}"
    running = _running(compose_file, service, program, run)
    if running is not None and running != (action != "restart"):
        state = "is still running" if running else "is not running"
        hint = "; kill it first" if running else "; restart it"
        raise UsageError(f"{action} {service}: its container {state}{hint}")
    done = run([*program, "-f", str(compose_file), *args, service])
    if done.returncode != 0:
        raise UsageError(f"{action} {service}: {' '.join(program)} failed: {_last_line(done.stderr)}")
    return f"{service} {done_text}"
