"""``swarmrt router`` as a real process: a swarm of clients runs through it; TLS and mutual TLS admit and refuse."""

from __future__ import annotations

import argparse
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import zenoh

from swarmrt.core.errors import UsageError
from swarmrt.runtime.certs import CertSet, generate
from swarmrt.runtime.judge import safety_violated
from swarmrt.runtime.launch import Swarm, UpOptions, stop_process
from swarmrt.runtime.router import insert_entries, main, router_config, tls_config_entries
from swarmrt.runtime.summary import RunSummary
from swarmrt.runtime.zenoh_transport import (
    ZenohOptions,
    ZenohTransport,
    add_cli_flags,
    free_tcp_ports,
    options_from_args,
    zenoh_config,
)
from swarmrt.runtime.zenoh_transport._refusal import why_refused

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "robots" / "specs" / "paper_corrected.yaml"


@contextmanager
def router(*args: str, timeout: float = 20.0, log: list[str] | None = None) -> Iterator[subprocess.Popen[str]]:
    """A ``swarmrt router`` process, once it says it listens; stopped by pid (SIGINT first) afterwards.

    ``log`` receives every line it printed after it said it listens, once it has stopped.
    """
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.runtime.router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        start_new_session=True,
    )
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        assert p.stdout is not None
        for line in p.stdout:
            lines.put(line.rstrip("\n"))

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"the router did not say it listens within {timeout} s (exit code {p.poll()})")
            if "listening on" in line:
                break
            if p.poll() is not None and lines.empty():
                pytest.fail(f"the router exited with code {p.returncode}: {line}")
        yield p
        assert p.poll() is None, "the router died while in use"
        os.kill(p.pid, signal.SIGINT)
        assert p.wait(timeout=10) == 0
        reader.join(timeout=5)
        rest = []
        while not lines.empty():
            rest.append(lines.get())
        assert rest[-1:] == ["swarmrt router: stopped"], rest
        if log is not None:
            log.extend(rest)
    finally:
        if p.poll() is None:
            stop_process(p)  # type: ignore[arg-type]  # text mode: the same process handle
        if p.stdout is not None:
            p.stdout.close()


# ---------------------------------------------------------------------------------------------- errors


def test_busy_port_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["--listen", f"tcp/127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"swarmrt router: error: --listen tcp/127.0.0.1:{port}: cannot listen: address already in use"]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--listen", "tcp/nohost"], "malformed endpoint"),
        (["--listen", "carrier-pigeon/1.2.3.4:5"], "unknown protocol"),
        (["--listen", "tls/127.0.0.1:0"], "needs the router's certificate and key"),
        (["--listen", "tcp/127.0.0.1:0", "--tls-cert", "x.crt", "--tls-key", "x.key"], "no tls/ endpoint"),
        (["--listen", "tls/127.0.0.1:0", "--tls-cert", "/nonexistent.crt", "--tls-key", "x"], "no such file"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("swarmrt router: error: "), err
    assert expected in err[0], err


def test_tls_entries_check_their_inputs(tmp_path: Path) -> None:
    f = tmp_path / "x.pem"
    f.write_text("x")
    assert tls_config_entries() == []
    assert tls_config_entries(root_ca=f, connect_cert=f, connect_key=f, mtls=True) == [
        ("transport/link/tls/root_ca_certificate", str(f)),
        ("transport/link/tls/connect_certificate", str(f)),
        ("transport/link/tls/connect_private_key", str(f)),
        ("transport/link/tls/enable_mtls", True),
    ]
    with pytest.raises(Exception, match="needs --tls-root-ca"):
        tls_config_entries(listen_cert=f, listen_key=f, mtls=True)
    with pytest.raises(Exception, match="needs its private key"):
        tls_config_entries(listen_cert=f)
    # every key is one Zenoh 1.x accepts
    insert_entries(zenoh.Config(), tls_config_entries(root_ca=f, listen_cert=f, listen_key=f, mtls=True))


# ---------------------------------------------------------------------------------------------- a swarm through it


@pytest.mark.e2e
@pytest.mark.timeout(180)
def test_swarm_runs_through_the_router(tmp_path: Path) -> None:
    (port,) = free_tcp_ports(1)
    with router("--listen", f"tcp/127.0.0.1:{port}"):
        summary = Swarm(
            UpOptions(
                spec=str(SPEC),
                duration=12,
                zenoh_mode="client",
                zenoh_connect=[f"tcp/127.0.0.1:{port}"],
                run_dir=str(tmp_path / "run"),
            )
        ).run()
    assert summary["rounds_completed"] >= 1, summary
    assert not safety_violated(RunSummary.from_dict(summary)), summary
    assert summary["crashes"] == 0, summary


# ---------------------------------------------------------------------------------------------- TLS


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> tuple[CertSet, CertSet]:
    if shutil.which("openssl") is None:
        pytest.skip("swarmrt certs needs the openssl command line")
    base = tmp_path_factory.mktemp("certs")
    return generate(base / "ours", ["router", "robot-0", "robot-1"]), generate(base / "rogue", ["robot-0"])


def _client(port: int, host: str, entries: list[tuple[str, Any]]) -> Any:
    config = zenoh_config(ZenohOptions(mode="client", connect=(f"tls/{host}:{port}",)))
    return zenoh.open(insert_entries(config, entries))


def _exchange(a: Any, b: Any) -> None:
    got: queue.Queue[bytes] = queue.Queue()
    sub = b.declare_subscriber("test/tls/**", lambda s: got.put(s.payload.to_bytes()))
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # the subscription takes a moment to reach the router
            a.put("test/tls/x", b"hello")
            try:
                assert got.get(timeout=0.2) == b"hello"
                return
            except queue.Empty:
                continue
        pytest.fail("no sample crossed the TLS router within 10 s")
    finally:
        sub.undeclare()


def _refused(port: int, entries: list[tuple[str, Any]]) -> None:
    try:
        session = _client(port, "localhost", entries)
    except zenoh.ZError as exc:
        assert "Unable to connect" in str(exc)
        return
    session.close()
    pytest.fail("a client without a valid certificate chain was admitted")


@pytest.mark.e2e
@pytest.mark.timeout(120)
@pytest.mark.parametrize("mtls", [False, True], ids=["tls", "mtls"])
def test_tls_router_admits_and_refuses(certs: tuple[CertSet, CertSet], mtls: bool) -> None:
    ours, rogue = certs
    (port,) = free_tcp_ports(1)
    flags = ["--tls-cert", str(ours.cert("router")), "--tls-key", str(ours.key("router"))]
    flags += ["--tls-root-ca", str(ours.ca_cert)] + (["--mtls"] if mtls else [])
    log: list[str] = []
    with router("--listen", f"tls/127.0.0.1:{port}", *flags, log=log):

        def entries(who: str, cs: CertSet = ours) -> list[tuple[str, Any]]:
            own = {"connect_cert": cs.cert(who), "connect_key": cs.key(who)} if mtls else {}
            return tls_config_entries(root_ca=ours.ca_cert, mtls=mtls, **own)

        # with the CA (and, for mTLS, their own certificates), two clients talk through the router
        a = _client(port, "localhost", entries("robot-0"))
        try:
            b = _client(port, "127.0.0.1", entries("robot-1"))  # the certificates name 127.0.0.1 too
            try:
                _exchange(a, b)
            finally:
                b.close()
        finally:
            a.close()
        # refused: no CA that vouches for the router
        _refused(port, [])
        _refused(port, tls_config_entries(root_ca=rogue.ca_cert))
        if mtls:  # refused: no client certificate, or one of another CA
            _refused(port, tls_config_entries(root_ca=ours.ca_cert))
            rogue_cert = {"connect_cert": rogue.cert("robot-0"), "connect_key": rogue.key("robot-0")}
            _refused(port, tls_config_entries(root_ca=ours.ca_cert, mtls=True, **rogue_cert))
        time.sleep(0.5)  # the router's last log lines
    # the router told each session it accepted and closed, and each it refused, with why
    accepted = [line for line in log if line.startswith("swarmrt router: accepted a session: ")]
    closed = [line for line in log if line.startswith("swarmrt router: closed a session: ")]
    assert len(accepted) == len(closed) == 2, log
    assert all(" from tls/127.0.0.1:" in line for line in accepted + closed), log
    names = sorted(line.rpartition("(certificate of ")[2].rstrip(")") for line in accepted if "certificate of" in line)
    assert names == (["robot-0", "robot-1"] if mtls else []), log
    refused = [line.removeprefix("swarmrt router: refused a TLS session: ") for line in log if "refused a TLS" in line]
    distrust = [r for r in refused if r.startswith("the client refused this router's certificate (TLS alert ")]
    assert len(distrust) >= 2, log  # no CA, and another CA
    if mtls:
        assert "the client showed no certificate, and mutual TLS (--mtls) demands one" in refused, log
        assert any(r.startswith("the client's certificate is not signed by the CA this router trusts") for r in refused)
    assert not [line for line in log if "zenoh_link_tls" in line or "Hint:" in line], log  # Zenoh's raw lines


# ------------------------------------------------------------------------------ swarmrt processes over TLS


def _process_opts(argv: list[str], env: dict[str, str] | None = None) -> ZenohOptions:
    """The Zenoh options a swarmrt process (robot, supervisor, world, dash, inject) builds from its flags."""
    p = argparse.ArgumentParser()
    add_cli_flags(p)
    return options_from_args(p.parse_args(argv), env or {})


def _transport_exchange(a: ZenohTransport, b: ZenohTransport, *, timeout: float = 10.0) -> bool:
    """True once a publication of ``a`` reached ``b`` (retried while the subscription propagates)."""
    got: queue.Queue[bytes] = queue.Queue()
    b.subscribe("tls/**", lambda _key, payload: got.put(payload))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        a.publish("tls/x", b"hello")
        try:
            if got.get(timeout=0.2) == b"hello":
                return True
        except queue.Empty:
            continue
    return False


@contextmanager
def _tls_router(port: int, ours: CertSet, *, mtls: bool) -> Iterator[Any]:
    """A Zenoh router session in this process, listening on tls/127.0.0.1:<port>."""
    tls = tls_config_entries(
        root_ca=ours.ca_cert, listen_cert=ours.cert("router"), listen_key=ours.key("router"), mtls=mtls
    )
    session = zenoh.open(router_config([f"tls/127.0.0.1:{port}"], tls))
    try:
        yield session
    finally:
        session.close()


@pytest.mark.e2e
@pytest.mark.timeout(120)
@pytest.mark.parametrize("mtls", [False, True], ids=["tls", "mtls"])
def test_transports_join_a_tls_router_from_their_flags(certs: tuple[CertSet, CertSet], mtls: bool) -> None:
    ours, rogue = certs
    (port,) = free_tcp_ports(1)

    def argv(host: str, who: str | None, ca: Path = ours.ca_cert, cs: CertSet = ours) -> list[str]:
        out = ["--zenoh-mode", "client", "--zenoh-connect", f"tls/{host}:{port}", "--zenoh-tls-root-ca", str(ca)]
        if who is not None:
            out += ["--zenoh-tls-cert", str(cs.cert(who)), "--zenoh-tls-key", str(cs.key(who)), "--zenoh-tls-mtls"]
        return out

    me = "robot-0" if mtls else None
    with _tls_router(port, ours, mtls=mtls):
        # one process configured by flags, the other by the environment (as in compose.yaml)
        a = ZenohTransport("tls", _process_opts(argv("localhost", me)))
        env = {
            "SWARMRT_ZENOH_MODE": "client",
            "SWARMRT_ZENOH_CONNECT": f"tls/127.0.0.1:{port}",  # the certificates name 127.0.0.1 too
            "SWARMRT_ZENOH_TLS_ROOT_CA": str(ours.ca_cert),
        }
        if mtls:
            env |= {
                "SWARMRT_ZENOH_TLS_CERT": str(ours.cert("robot-1")),
                "SWARMRT_ZENOH_TLS_KEY": str(ours.key("robot-1")),
                "SWARMRT_ZENOH_TLS_MTLS": "1",
            }
        b = ZenohTransport("tls", _process_opts([], env))
        try:
            assert b.opts.tls_mtls is mtls
            assert _transport_exchange(a, b), "no sample crossed the TLS router within 10 s"
            assert _transport_exchange(b, a)
            # never admitted: a client trusting another CA; with mTLS, one without a certificate or with a rogue
            # one; each refusal says what was refused and why
            strangers = [(argv("localhost", None, ca=rogue.ca_cert), f"not signed by {rogue.ca_cert}")]
            if mtls:
                strangers += [
                    (argv("localhost", None), "the router demands a client certificate (mutual TLS) and this process"),
                    (
                        argv("localhost", "robot-0", cs=rogue),
                        f"the router refused this process's certificate {rogue.cert('robot-0')} (TLS alert: ",
                    ),
                ]
            for stranger, says in strangers:
                _never_exchanges(_process_opts(stranger), a, says)
        finally:
            b.close()
            a.close()


def _never_exchanges(opts: ZenohOptions, member: ZenohTransport, says: str, wait: float = 3.0) -> None:
    """A client with ``opts`` neither receives from nor sends to ``member`` within ``wait`` seconds.

    Refused at the handshake, the session does not open, and the error ``says`` why, in one line.
    """
    try:
        t = ZenohTransport("tls", opts)
    except UsageError as exc:
        assert f"zenoh connect endpoint {opts.connect[0]!r}: cannot open a session: " in str(exc), exc
        assert says in str(exc), exc
        assert "\n" not in str(exc), exc
        return
    try:  # it opened after all: it must still never see a sample of the swarm
        got: queue.Queue[bytes] = queue.Queue()
        t.subscribe("tls/**", lambda _key, payload: got.put(payload))
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            member.publish("tls/x", b"secret")
            t.publish("tls/x", b"intruder")
            with pytest.raises(queue.Empty):
                got.get(timeout=0.2)
    finally:
        t.close()
    pytest.fail(f"a client with {opts} opened a session through the TLS router")


def test_the_router_listens_on_loopback_unless_told_otherwise() -> None:
    from swarmrt.runtime.router import _listen_endpoints, parser

    assert _listen_endpoints(None) == ("tcp/127.0.0.1:7447",)
    assert parser().parse_args([]).listen is None  # no flag: the default above
    text = " ".join(parser().format_help().split())
    assert "(default tcp/127.0.0.1:7447: this machine only; tcp/0.0.0.0:7447 or tls/0.0.0.0:7447 serves" in text


def test_a_client_with_no_router_there_is_told_that_nothing_listens() -> None:
    (port,) = free_tcp_ports(1)
    for proto in ("tcp", "tls"):
        with pytest.raises(UsageError) as ei:
            ZenohTransport("x", ZenohOptions(mode="client", connect=(f"{proto}/127.0.0.1:{port}",)))
        assert str(ei.value) == (
            f"zenoh connect endpoint '{proto}/127.0.0.1:{port}': cannot open a session: "
            f"nothing listens at 127.0.0.1:{port} (is the router running there?)"
        )


def test_a_refusal_is_probed_only_where_tcp_can_reach() -> None:
    """QUIC and UDP endpoints have no TCP listener to probe: no guess is made about them."""
    assert why_refused("quic/127.0.0.1:1") is None
    assert why_refused("udp/127.0.0.1:1") is None
    assert why_refused("tcp/127.0.0.1:1") == "nothing listens at 127.0.0.1:1 (is the router running there?)"


def test_certs_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("swarmrt certs needs the openssl command line")
    from swarmrt.runtime.certs import main as certs_main

    out = tmp_path / "certs"
    assert certs_main(["--out", str(out), "--hosts", "router,robot-0"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["ca.crt", "ca.key", "robot-0.crt", "robot-0.key", "router.crt", "router.key"]
    assert all((out / n).stat().st_mode & 0o077 == 0 for n in names if n.endswith(".key"))
    text = subprocess.run(
        ["openssl", "x509", "-in", str(out / "router.crt"), "-noout", "-text"], capture_output=True, text=True
    ).stdout
    assert "DNS:router" in text
    assert "DNS:localhost" in text
    assert "IP Address:127.0.0.1" in text
    verify = subprocess.run(["openssl", "verify", "-CAfile", str(out / "ca.crt"), str(out / "robot-0.crt")])
    assert verify.returncode == 0
    ca = (out / "ca.crt").read_bytes()
    capsys.readouterr()
    assert certs_main(["--out", str(out), "--hosts", "router"]) == 2  # exists already
    assert "exists already" in capsys.readouterr().err
    assert certs_main(["--out", str(out), "--hosts", "robot-1"]) == 0  # a host added, the CA kept
    assert (out / "ca.crt").read_bytes() == ca
    assert certs_main(["--out", str(out), "--hosts", "bad host!"]) == 2
