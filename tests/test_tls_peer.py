"""End to end: ``swarmrt up --tls-dir`` runs the peer mesh over mutual TLS, and an outsider reads nothing.

A real ``swarmrt up`` (a supervisor and three robots over Zenoh on loopback) runs with the
certificates of ``swarmrt certs``; while it runs, two outsiders try to listen in on every
process's endpoint: a plain-TCP Zenoh session, and a TLS session that trusts the CA but has no
certificate of its own.  The same plain-TCP outsider, against the same swarm without
``--tls-dir``, reads its frames: the check can fail.  Bounded in time; every process is stopped
by pid when a test ends.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from harness.run_json import mesh_network, tls_record, write_run_json

from swarmrt.core.errors import UsageError
from swarmrt.runtime.certs import generate
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.zenoh_transport import ZenohOptions, add_cli_flags, options_from_args, tls_entries, zenoh_config

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = str(ROOT / "robots" / "specs" / "paper_corrected.yaml")
NAMES = "supervisor,robot-0,robot-1,robot-2"


# ---------------------------------------------------------------------------------------------- the flags


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_cli_flags(p)
    return p.parse_args(list(argv))


def test_tls_dir_gives_a_peer_its_listen_and_connect_certificates_mtls_and_name_checks(tmp_path: Path) -> None:
    certs = generate(tmp_path, "robot-0")
    opts = options_from_args(
        _args(
            "--zenoh-tls-dir",
            str(tmp_path),
            "--zenoh-listen",
            "tls/127.0.0.1:7000",
            "--zenoh-connect",
            "tls/127.0.0.1:7001",
        ),
        {},
        tls_name="robot-0",
    )
    assert (opts.tls_root_ca, opts.tls_cert, opts.tls_key, opts.tls_mtls) == (
        str(certs.ca_cert.resolve()),
        str(certs.cert("robot-0").resolve()),
        str(certs.key("robot-0").resolve()),
        True,
    )
    entries = dict(tls_entries(opts))
    for role in ("listen", "connect"):
        assert entries[f"transport/link/tls/{role}_certificate"] == str(certs.cert("robot-0").resolve())
        assert entries[f"transport/link/tls/{role}_private_key"] == str(certs.key("robot-0").resolve())
    assert entries["transport/link/tls/enable_mtls"] is True
    assert entries["transport/link/tls/verify_name_on_connect"] is True
    zenoh_config(opts)  # Zenoh takes every key


@pytest.mark.parametrize(
    ("argv", "name", "says"),
    [
        (["--zenoh-listen", "tcp/127.0.0.1:7000"], "robot-0", "endpoint 'tcp/127.0.0.1:7000' is not tls/"),
        (["--zenoh-listen", "tls/127.0.0.1:7000"], "robot-9", "no robot-9.crt there; make it with: swarmrt certs"),
        (["--zenoh-listen", "tls/127.0.0.1:7000"], "", "add --zenoh-tls-name NAME"),
    ],
)
def test_tls_dir_mistakes_are_one_line(tmp_path: Path, argv: list[str], name: str, says: str) -> None:
    generate(tmp_path, "robot-0")
    with pytest.raises(UsageError, match=says) as e:
        options_from_args(_args("--zenoh-tls-dir", str(tmp_path), *argv), {}, tls_name=name)
    assert "\n" not in str(e.value)


def test_up_refuses_a_tls_dir_without_every_process_certificate(tmp_path: Path) -> None:
    generate(tmp_path / "certs", "supervisor,robot-0")
    with pytest.raises(UsageError) as e:
        Swarm(UpOptions(spec=CORRECTED, robots=2, tls_dir=str(tmp_path / "certs"), run_dir=str(tmp_path / "run")))
    assert str(e.value) == (
        f"--tls-dir {tmp_path / 'certs'}: no robot-1.crt there; make them with: "
        f"swarmrt certs --out {tmp_path / 'certs'} --hosts supervisor,robot-0,robot-1"
    )


def test_dash_and_inject_join_a_tls_run_with_their_own_certificates(tmp_path: Path) -> None:
    from swarmrt.ops.dash import parser, resolve

    certs = generate(tmp_path / "certs", "dash")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "swarm.key").write_text("00" * 32)
    names = ["supervisor", "robot-0"]
    network = mesh_network([7001, 7002], names, tls=True)
    write_run_json(run_dir, spec=str(CORRECTED), ports=[7001, 7002], network=network, tls=tls_record(certs.out, names))
    target = resolve(parser().parse_args(["--run-dir", str(run_dir)]), {})
    assert target.zenoh.connect == ("tls/127.0.0.1:7001", "tls/127.0.0.1:7002")
    assert target.zenoh.tls_cert == str(certs.cert("dash").resolve())
    assert target.zenoh.tls_mtls
    with pytest.raises(UsageError) as e:  # inject has no certificate in that directory yet
        resolve(parser().parse_args(["--run-dir", str(run_dir)]), {}, tls_name="inject")
    assert str(e.value) == (
        f"{run_dir / 'run.json'}: the run is over TLS; its tls.dir {certs.out}: no inject.crt there; "
        f"make it with: swarmrt certs --out {certs.out} --hosts inject"
    )


def test_dash_joins_the_tls_clients_of_a_router_with_its_certificate(tmp_path: Path) -> None:
    """Reading the endpoints from the command lines, a run of a router's clients was joined without TLS."""
    from swarmrt.ops.dash import parser, resolve
    from swarmrt.runtime.run_info import Links, RunNetwork

    certs = generate(tmp_path / "certs", "dash")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "swarm.key").write_text("00" * 32)
    network = RunNetwork("client", {"robot-0": Links((), ("tls/127.0.0.1:7447",))})
    write_run_json(run_dir, spec=str(CORRECTED), ports=None, network=network, tls=tls_record(certs.out, ["robot-0"]))
    target = resolve(parser().parse_args(["--run-dir", str(run_dir)]), {})
    assert (target.zenoh.mode, target.zenoh.connect) == ("client", ("tls/127.0.0.1:7447",))
    assert target.zenoh.tls_cert == str(certs.cert("dash").resolve())
    assert target.zenoh.tls_mtls


# ---------------------------------------------------------------------------------------------- a real run


class _Outsider:
    """A Zenoh session that is not one of the swarm's, subscribed to everything, counting what it gets."""

    def __init__(self, opts: ZenohOptions) -> None:
        self.samples: list[str] = []
        self._lock = threading.Lock()
        self.session = zenoh.open(zenoh_config(opts))
        self.sub = self.session.declare_subscriber("**", self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        with self._lock:
            self.samples.append(str(sample.key_expr))

    def close(self) -> None:
        self.session.close()


def _alive(pid: int, cmd: list[str]) -> bool:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z" and argv[: len(cmd)] == [c.encode() for c in cmd]


def _run_with_outsiders(tmp_path: Path, tls_dir: Path | None) -> tuple[dict[str, Any], dict[str, Any], list[_Outsider]]:
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "swarmrt", "up", "--spec", CORRECTED, "--robots", "3", "--substrate", "simulation"]
    cmd += ["--duration", "14", "--seed", "15", "--run-dir", str(run_dir), "--json"]
    if tls_dir is not None:
        cmd += ["--tls-dir", str(tls_dir)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=str(ROOT), start_new_session=True
    )
    run: dict[str, Any] = {}
    outsiders: list[_Outsider] = []
    try:
        deadline = time.monotonic() + 90
        while not run and time.monotonic() < deadline:
            assert p.poll() is None, p.communicate(timeout=30)
            try:
                run = json.loads((run_dir / "run.json").read_text())
            except (OSError, ValueError):
                time.sleep(0.1)
        assert run, "no run.json within 90 s"
        plain = tuple(f"tcp/127.0.0.1:{port}" for port in run["ports"])
        outsiders.append(_Outsider(ZenohOptions(connect=plain)))
        if tls_dir is not None:  # trusts the CA, shows no certificate: mutual TLS turns it away
            tls = tuple(f"tls/127.0.0.1:{port}" for port in run["ports"])
            outsiders.append(_Outsider(ZenohOptions(connect=tls, tls_root_ca=str(tls_dir / "ca.crt"))))
        out, err = p.communicate(timeout=240)
    finally:
        for o in outsiders:
            o.close()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)  # the launcher's own session: it, nothing else
            p.communicate(timeout=30)
        for name, pid in run.get("pids", {}).items():
            if _alive(pid, run["commands"][name]):
                os.kill(pid, signal.SIGKILL)
    assert p.returncode == 0, (p.returncode, err.decode()[-3000:])
    return json.loads(out), run, outsiders


@pytest.mark.e2e
@pytest.mark.timeout(400)
def test_a_swarm_over_tls_completes_rounds_and_outsiders_read_nothing(tmp_path: Path) -> None:
    certs = generate(tmp_path / "certs", NAMES)
    summary, run, (plain, no_cert) = _run_with_outsiders(tmp_path, certs.out)
    assert summary["rounds_completed"] >= 1, summary
    assert summary["illegal_meta_states"] == 0, summary
    assert summary["consensus_disagreements"] == 0, summary
    assert summary["messages_sent"] > 0
    assert summary["messages_rejected"] == 0
    assert plain.samples == []
    assert no_cert.samples == []
    # every link was TLS; run.json names the files, never their contents
    for name, cmd in run["commands"].items():
        listen = cmd[cmd.index("--zenoh-listen") + 1]
        assert listen.startswith("tls/127.0.0.1:"), (name, listen)
        assert run["network"]["links"][name]["listen"] == [listen]  # the record says what the process was given
        assert cmd[cmd.index("--zenoh-tls-name") + 1] == name
    tls = run["tls"]
    assert tls["root_ca"] == str(certs.ca_cert.resolve())
    assert tls["mtls"]
    assert tls["verify_name_on_connect"]
    assert tls["certificates"]["robot-2"] == str(certs.cert("robot-2").resolve())
    text = (Path(summary["run_dir"]) / "run.json").read_text()
    assert "PRIVATE KEY" not in text
    assert "BEGIN" not in text


@pytest.mark.e2e
@pytest.mark.timeout(400)
def test_the_same_plain_tcp_outsider_reads_a_swarm_without_tls(tmp_path: Path) -> None:
    summary, _run, (plain,) = _run_with_outsiders(tmp_path, None)
    assert summary["rounds_completed"] >= 1
    assert any("/state/" in key or "/msg/" in key or "/bcast" in key for key in plain.samples), plain.samples[:10]
