"""A run directory's ``run.json`` as the launcher writes it, for the tests of its readers (no processes run)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from swarmrt.runtime.run_info import Links, RunInfo, RunNetwork, RunTls

__all__ = ["mesh_network", "run_info", "tls_record", "write_run_json"]


def mesh_network(ports: list[int], names: list[str], tls: bool = False) -> RunNetwork:
    """The peer mesh of processes ``names`` on loopback ``ports``: each listens on one, connects to those before."""
    scheme = "tls" if tls else "tcp"
    eps = [f"{scheme}/127.0.0.1:{p}" for p in ports]
    return RunNetwork("peer", {n: Links((eps[i],), tuple(eps[:i])) for i, n in enumerate(names)})


def run_info(run_dir: Path, **fields: Any) -> RunInfo:
    """A run.json for ``run_dir`` of a three-robot swarm ``s`` on a two-process mesh; ``fields`` override it."""
    names = ["supervisor", "robot-0"]
    values: dict[str, Any] = {
        "design": "design",
        "spec": "spec.yaml",
        "substrate": "simulation",
        "robots": 3,
        "seed": 0,
        "swarm": "s",
        "start_at_ns": 1,
        "ports": [17000, 17001],
        "network": mesh_network([17000, 17001], names),
        "commands": {n: ["python", "-m", "robots"] for n in names},
        "pids": {n: 1 for n in names},
        "launcher_pid": 1,
        "control": str(run_dir / "control"),
        "tls": None,
    }
    values.update(fields)
    return RunInfo(**values)


def tls_record(tls_dir: Path, names: list[str]) -> RunTls:
    """What run.json records of a TLS directory made by ``swarmrt certs`` for processes ``names``."""
    return RunTls(
        dir=str(tls_dir),
        protocol="tls",
        root_ca=str(tls_dir / "ca.crt"),
        certificates={n: str(tls_dir / f"{n}.crt") for n in names},
        private_keys={n: str(tls_dir / f"{n}.key") for n in names},
        mtls=True,
        verify_name_on_connect=True,
    )


def write_run_json(run_dir: Path, **fields: Any) -> Path:
    """Write :func:`run_info` (with ``fields``) to ``run_dir/run.json``; its path."""
    path = run_dir / "run.json"
    run_info(run_dir, **fields).to_json(path)
    return path
