"""The router's log (:mod:`swarmrt.runtime.router_log`): sessions accepted and closed, TLS refusals in words."""

from __future__ import annotations

import pytest

from swarmrt.runtime.router_log import link_line, tls_refusal

# Zenoh 1.10's own warnings, as its Rust log writes them to stdout (colours and all)
NO_CERT = (
    "\x1b[2m2026-12-22T12:50:17.926996Z\x1b[0m \x1b[33m WARN\x1b[0m acc-0 ThreadId(05) "
    "\x1b[2mzenoh_link_tls::unicast\x1b[0m\x1b[2m:\x1b[0m peer sent no certificates. "
    "Hint: increase the system open file limit.\n"
)
BAD_SIGNATURE = (
    "2026-12-22T12:50:18.031292Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: "
    "invalid peer certificate: BadSignature. Hint: increase the system open file limit."
)
ALERT = (
    "2026-12-22T12:50:18.135155Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: "
    "received fatal alert: UnknownCA. Hint: increase the system open file limit."
)


@pytest.mark.parametrize(
    ("line", "says"),
    [
        (NO_CERT, "the client showed no certificate, and mutual TLS (--mtls) demands one"),
        (
            BAD_SIGNATURE,
            "the client's certificate is not signed by the CA this router trusts (--tls-root-ca): BadSignature",
        ),
        (ALERT, "the client refused this router's certificate (TLS alert UnknownCA): it trusts another CA"),
        (
            "2026-12-22T12:50:18Z  WARN zenoh_link_tls::unicast: something new at /x/src/unicast.rs:226.",
            "something new",
        ),
    ],
)
def test_a_tls_warning_of_zenoh_is_told_as_what_was_refused_and_why(line: str, says: str) -> None:
    assert tls_refusal(line) == f"swarmrt router: refused a TLS session: {says}"


@pytest.mark.parametrize(
    "line",
    [
        "swarmrt router: listening on tls/127.0.0.1:7447 (zid 1c2c)\n",
        "2026-12-22T12:50:18Z DEBUG zenoh_link_tls::utils: Loading user-generated certificates.",
        "2026-12-22T12:50:18Z  WARN zenoh::net::runtime::orchestrator: Unable to connect to tls/localhost:1!",
    ],
)
def test_every_other_line_is_not_a_refusal(line: str) -> None:
    assert tls_refusal(line) is None


def test_a_session_line_names_the_client_its_address_and_its_certificate() -> None:
    assert link_line(True, "b2a1e6", "tls/127.0.0.1:48308", "robot-0") == (
        "swarmrt router: accepted a session: b2a1e6 from tls/127.0.0.1:48308 (certificate of robot-0)"
    )
    assert link_line(False, "b2a1e6", "tcp/127.0.0.1:48308", None) == (
        "swarmrt router: closed a session: b2a1e6 from tcp/127.0.0.1:48308"
    )
