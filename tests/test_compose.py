"""compose.yaml: valid for docker-compose, and every service runs a valid swarmrt command (nothing is started)."""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarmrt.cli.commands import build_parser
from swarmrt.core.spec import load_spec
from swarmrt.runtime.certs import CertSet, generate
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.substrate import load_profile
from swarmrt.runtime.zenoh_transport import options_from_args

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "compose.yaml"
KEY_FILE = "/secrets/swarm.key"
SWARMRT_SERVICES = ["world", "supervisor", "robot-0", "robot-1", "robot-2", "dashboard"]
CERTS = "/secrets/certs"  # where the services see the certificates init makes
_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}")


def _substitute(value: Any, env: dict[str, str]) -> Any:
    """Compose's ``${VAR:-default}`` interpolation, over a parsed YAML tree."""
    if isinstance(value, str):
        return _VAR.sub(lambda m: env.get(m.group(1)) or (m.group(2) or ""), value)
    if isinstance(value, list):
        return [_substitute(v, env) for v in value]
    if isinstance(value, dict):
        return {k: _substitute(v, env) for k, v in value.items()}
    return value


def _compose(env: dict[str, str] | None = None) -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return dict(_substitute(doc, env or {}))


def _parse(cmd: list[str]) -> tuple[str, argparse.Namespace]:
    """Which program ``cmd`` runs and its arguments, parsed by that program's own parser (exits are failures)."""
    try:
        if cmd[:3] == ["python", "-m", "robots"]:
            from robots.process import parser as robot_parser

            return "robot", robot_parser().parse_args(cmd[3:])
        if cmd[:3] == ["python", "-m", "world"]:
            from world.server import parser as world_parser

            return "world", world_parser().parse_args(cmd[3:])
        if cmd[:2] == ["swarmrt", "supervise"]:
            from swarmrt.runtime.supervisor import parser as supervisor_parser

            return "supervisor", supervisor_parser().parse_args(cmd[2:])
        if cmd[:2] == ["swarmrt", "router"]:
            from swarmrt.runtime.router import parser as router_parser

            return "router", router_parser().parse_args(cmd[2:])
        if cmd[:2] == ["swarmrt", "dash"]:
            from swarmrt.ops import dash

            return "dash", dash.parser().parse_args(cmd[2:])
        if cmd[:1] == ["swarmrt"]:
            return cmd[1], build_parser().parse_args(cmd[1:])
    except SystemExit as exc:
        pytest.fail(f"{cmd}: rejected by its argument parser (exit {exc.code})")
    pytest.fail(f"{cmd}: not a swarmrt program")


def _flags(cmd: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for i, arg in enumerate(cmd):
        if arg.startswith("--"):
            value = cmd[i + 1] if i + 1 < len(cmd) and not cmd[i + 1].startswith("--") else ""
            out.setdefault(arg, []).append(value)
    return out


def _init_hosts() -> list[str]:
    """The hosts the init service makes certificates for (its ``hosts=`` line)."""
    script = "\n".join(_compose()["services"]["init"]["command"])
    m = re.search(r"^\s*hosts=(\S+)$", script, re.M)
    assert m, "the init service names the hosts it makes certificates for"
    return m.group(1).split(",")


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> CertSet:
    """What the init service's `swarmrt certs --out /secrets/certs --hosts ...` makes, in a tmp dir."""
    if shutil.which("openssl") is None:
        pytest.skip("swarmrt certs needs the openssl command line")
    hosts = _init_hosts()
    assert sorted(hosts) == sorted(["router", *SWARMRT_SERVICES])
    return generate(tmp_path_factory.mktemp("compose") / "certs", hosts)


def _mapped(env: dict[str, str], certs: CertSet) -> dict[str, str]:
    """``env`` with /certs/... paths pointing into ``certs`` (what the bind mount does)."""
    base = str(certs.ca_cert.parent)
    return {k: base + v[len(CERTS) :] if v.startswith(CERTS + "/") else v for k, v in env.items()}


# ---------------------------------------------------------------------------------------------- structure


def test_services_and_shared_settings() -> None:
    doc = _compose()
    services = doc["services"]
    assert set(services) == {"init", "router", *SWARMRT_SERVICES}
    router = services["router"]
    assert router["image"] == "swarmrt:latest"  # the same Zenoh as every client; no registry image to pull
    program, args = _parse(router["command"])
    assert program == "router"
    assert args.listen == ["tls/0.0.0.0:7447"]
    assert args.mtls
    assert (args.tls_cert, args.tls_key, args.tls_root_ca) == (
        f"{CERTS}/router.crt",
        f"{CERTS}/router.key",
        f"{CERTS}/ca.crt",
    )
    assert router["ports"] == ["127.0.0.1:7447:7447"]  # the host's loopback unless SWARMRT_ROUTER_HOST says
    assert "secrets:/secrets:ro" in router["volumes"]
    assert "socket.create_connection(('127.0.0.1', 7447)" in router["healthcheck"]["test"][1]
    assert router["depends_on"] == {"init": {"condition": "service_completed_successfully"}}
    assert "secrets:/secrets" in services["init"]["volumes"]
    assert set(doc["volumes"]) == {"runs", "secrets"}
    for name in ("init", "router", *SWARMRT_SERVICES):
        limits = services[name]["ulimits"]  # containers start only with these at most this machine's
        assert limits["nofile"]["hard"] <= 20000, name
        assert "nproc" in limits, name
    for name in SWARMRT_SERVICES:
        svc = services[name]
        assert svc["image"] == "swarmrt:latest"
        assert svc["build"] == "."
        assert svc["environment"]["SWARMRT_ZENOH_MODE"] == "client"
        assert svc["environment"]["SWARMRT_ZENOH_CONNECT"] == "tls/router:7447"
        assert svc["environment"]["SWARMRT_ZENOH_TLS_ROOT_CA"] == f"{CERTS}/ca.crt"
        assert svc["environment"]["SWARMRT_ZENOH_TLS_CERT"] == f"{CERTS}/{name}.crt"
        assert svc["environment"]["SWARMRT_ZENOH_TLS_KEY"] == f"{CERTS}/{name}.key"
        assert svc["environment"]["SWARMRT_ZENOH_TLS_MTLS"] == "1"
        assert "secrets:/secrets:ro" in svc["volumes"]
        assert "runs:/runs" in svc["volumes"]
        assert "./robots/specs:/specs:ro" in svc["volumes"]
        assert "PYTHONUNBUFFERED" in svc["environment"]
        assert svc["depends_on"] == {
            "init": {"condition": "service_completed_successfully"},
            "router": {"condition": "service_healthy"},
        }
        assert _flags(svc["command"])["--key-file"] == [KEY_FILE]
        if name.startswith("robot-") or name == "supervisor":  # healthy once it records
            assert svc["healthcheck"]["test"] == ["CMD", "test", "-s", f"/runs/compose/{name}.mcap"], name
    assert services["dashboard"]["tty"] is True
    assert services["dashboard"]["stdin_open"] is True
    assert services["dashboard"]["profiles"] == ["tools"]  # run by `docker-compose run`, not started by `up`


def test_init_makes_what_is_missing_and_keeps_what_is_there(tmp_path: Path) -> None:
    """The init service's script, run here against a directory for /secrets: it makes, then keeps."""
    if shutil.which("openssl") is None:
        pytest.skip("swarmrt certs needs the openssl command line")
    script = _compose()["services"]["init"]["command"][2].replace("$$", "$").replace("/secrets", str(tmp_path))
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    first = subprocess.run(["sh", "-ec", script], capture_output=True, text=True, env=env, timeout=120, check=False)
    assert first.returncode == 0, first.stderr
    assert "made the swarm key" in first.stdout, first.stdout
    assert "made the certificates" in first.stdout, first.stdout
    key = (tmp_path / "swarm.key").read_text()
    assert len(bytes.fromhex(key.strip())) == 32
    assert (tmp_path / "swarm.key").stat().st_mode & 0o077 == 0
    assert {f"{h}.crt" for h in _init_hosts()} <= {p.name for p in (tmp_path / "certs").iterdir()}
    ca = (tmp_path / "certs" / "ca.crt").read_bytes()
    second = subprocess.run(["sh", "-ec", script], capture_output=True, text=True, env=env, timeout=120, check=False)
    assert second.returncode == 0, second.stderr
    assert "made" not in second.stdout, second.stdout
    assert (tmp_path / "swarm.key").read_text() == key
    assert (tmp_path / "certs" / "ca.crt").read_bytes() == ca


def test_dotenv_holds_every_setting_with_the_compose_files_defaults() -> None:
    """The settings in one place: .env names every variable compose.yaml reads, with the same default."""
    defaults = dict(_VAR.findall(COMPOSE.read_text()))
    dotenv = dict(
        line.split("=", 1) for line in (ROOT / ".env").read_text().splitlines() if line and not line.startswith("#")
    )
    assert dotenv == defaults


@pytest.mark.parametrize("env", [{}, {"SWARMRT_SPEC": "robots/specs/paper_flawed.yaml", "SWARMRT_SEED": "7"}])
def test_variables_reach_every_command(env: dict[str, str]) -> None:
    doc = _compose(env)
    for name in SWARMRT_SERVICES:
        flags = _flags(doc["services"][name]["command"])
        if "--spec" in flags:
            assert flags["--spec"] == [env.get("SWARMRT_SPEC", "robots/specs/paper_corrected.yaml")]
        if "--seed" in flags:
            assert flags["--seed"] == [env.get("SWARMRT_SEED", "1")]


# ---------------------------------------------------------------------------------------------- commands


@pytest.mark.parametrize("name", SWARMRT_SERVICES)
def test_command_is_a_valid_invocation(name: str, certs: CertSet) -> None:
    svc = _compose()["services"][name]
    program, args = _parse(svc["command"])
    expected = {"world": "world", "supervisor": "supervisor", "dashboard": "dash"}.get(name, "robot")
    assert program == expected
    assert args.swarm == "compose"
    assert args.key_file == KEY_FILE
    # the Zenoh options the process would build from its environment: a mutual-TLS client of the router
    opts = options_from_args(args, _mapped(svc["environment"], certs))
    assert (opts.mode, opts.connect) == ("client", ("tls/router:7447",))
    assert opts.tls_mtls is True
    assert (opts.tls_root_ca, opts.tls_cert, opts.tls_key) == (
        str(certs.ca_cert),
        str(certs.cert(name)),
        str(certs.key(name)),
    )
    # its certificate is one the router's CA signed
    verify = subprocess.run(
        ["openssl", "verify", "-CAfile", opts.tls_root_ca, opts.tls_cert], capture_output=True, check=False
    )
    assert verify.returncode == 0, verify.stderr
    # the files the image holds at /app are the repository's
    spec = load_spec(str(ROOT / args.spec)) if getattr(args, "spec", None) else None
    assert args.robots == 3
    if program != "world":
        assert spec is not None
        assert spec.robots == 3
    if program in ("robot", "world", "supervisor"):
        assert args.run_dir == "/runs/compose"
    if program == "robot":
        assert spec is not None
        assert args.id == int(name.rsplit("-", 1)[1])
        assert args.world
        load_profile(args.substrate, spec, args.sub)


def test_robots_have_distinct_ids_and_agree() -> None:
    services = _compose()["services"]
    parsed = [_parse(services[f"robot-{i}"]["command"])[1] for i in range(3)]
    assert sorted(a.id for a in parsed) == [0, 1, 2]
    for field in ("spec", "robots", "substrate", "seed", "swarm", "run_dir", "variant", "start_at"):
        assert len({getattr(a, field) for a in parsed}) == 1, field
    world = _parse(services["world"]["command"])[1]
    assert (world.robots, world.substrate, world.seed) == (parsed[0].robots, parsed[0].substrate, parsed[0].seed)


def test_commands_match_swarmrt_up(tmp_path: Path) -> None:
    """Each service passes the flags `swarmrt up --world` passes (the Zenoh ones come from the environment)."""
    swarm = Swarm(
        UpOptions(
            spec=str(ROOT / "robots/specs/paper_corrected.yaml"),
            world=True,
            zenoh_mode="client",
            zenoh_connect=["tcp/router:7447"],
            run_dir=str(tmp_path),
        )
    )
    services = _compose()["services"]
    zenoh = {"--zenoh-mode", "--zenoh-connect", "--zenoh-listen"}
    cases = [
        ("supervisor", swarm.supervisor_cmd(), {"--quiet"}),  # in a container the verdicts go to its log
        ("world", swarm.world_cmd(), set()),
        *((f"robot-{i}", swarm.robot_cmd(i), set()) for i in range(3)),
    ]
    for name, up_cmd, not_here in cases:
        ours, theirs = _flags(services[name]["command"]), _flags(up_cmd)
        assert set(ours) == set(theirs) - zenoh - not_here, name
        for flag in ("--robots", "--substrate", "--seed", "--variant", "--window-ms", "--stall-s", "--id"):
            if flag in theirs:
                assert ours[flag] == theirs[flag], (name, flag)


# ---------------------------------------------------------------------------------------------- docker-compose


def test_docker_compose_config(tmp_path: Path) -> None:
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.skip("docker-compose is not installed (Debian: apt-get install docker-compose)")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SWARMRT_", "ZENOH_", "COMPOSE_"))}
    proc = subprocess.run(
        [exe, "--project-directory", str(ROOT), "-f", str(COMPOSE), "config"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    resolved = yaml.safe_load(proc.stdout)
    ours = _compose()
    assert set(resolved["services"]) == set(ours["services"])
    for name, svc in resolved["services"].items():
        assert [str(a) for a in svc["command"]] == ours["services"][name]["command"], name
        if name in SWARMRT_SERVICES:  # the per-service environment merged over the shared one
            assert {k: str(v) for k, v in svc["environment"].items()} == ours["services"][name]["environment"]
    assert set(resolved["volumes"]) == {"runs", "secrets"}
