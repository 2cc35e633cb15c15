"""Why a client could not open its session: the router's endpoint probed again, to name what was refused.

Zenoh reports every failed connect alike (``Unable to connect to any of [...]``).  When it
does, :func:`why_refused` connects once more to the endpoint itself, with the same CA,
certificate and key as the session (Python's :mod:`ssl`, TLS 1.2 or later, as Zenoh's
rustls), and turns what happens into one sentence: nothing listens there; the router's
certificate is not signed by our CA, or does not name the host; the router demands a
client certificate and this process shows none; the router refused the certificate
this process showed.  The probe is bounded by ``timeout`` seconds at each step.
"""

from __future__ import annotations

import socket
import ssl

__all__ = ["classify_alert", "why_refused"]

# TLS alerts a router sends when it refuses the client's certificate (OpenSSL's reason names, in words)
_REFUSED_CERT = {
    "TLSV13_ALERT_CERTIFICATE_REQUIRED": None,  # no certificate shown: told apart below
    "SSLV3_ALERT_BAD_CERTIFICATE": "bad certificate",
    "TLSV1_ALERT_UNKNOWN_CA": "unknown CA",
    "TLSV1_ALERT_DECRYPT_ERROR": "decrypt error",
    "SSLV3_ALERT_CERTIFICATE_UNKNOWN": "certificate unknown",
    "TLSV1_ALERT_ACCESS_DENIED": "access denied",
}


def _host_port(endpoint: str) -> tuple[str, int] | None:
    """``tls/HOST:PORT`` (or ``tcp/``, with ``?...`` or ``#...`` after it) as (host, port); None if not one."""
    address = endpoint.partition("/")[2].split("?")[0].split("#")[0]
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def classify_alert(reason: str, *, showed_cert: bool, cert: str) -> str | None:
    """The sentence for an OpenSSL error ``reason`` raised after our certificate went out; None if not a refusal."""
    if reason == "TLSV13_ALERT_CERTIFICATE_REQUIRED" or (reason in _REFUSED_CERT and not showed_cert):
        return (
            "the router demands a client certificate (mutual TLS) and this process shows none "
            "(--zenoh-tls-cert, --zenoh-tls-key and --zenoh-tls-mtls, or up --tls-dir)"
        )
    if reason in _REFUSED_CERT:
        return (
            f"the router refused this process's certificate {cert} (TLS alert: {_REFUSED_CERT[reason]}): "
            "it is not signed by the CA the router trusts (its --tls-root-ca)"
        )
    return None


def why_refused(
    endpoint: str,
    *,
    root_ca: str = "",
    cert: str = "",
    key: str = "",
    mtls: bool = False,
    timeout: float = 3.0,
) -> str | None:
    """Why a session to ``endpoint`` did not open, in one sentence; None when the probe finds nothing wrong.

    ``root_ca``, ``cert``, ``key`` and ``mtls`` are the session's TLS options (the
    certificate is shown only with ``mtls``, as Zenoh does).  A ``tcp/`` endpoint is only
    checked for something listening; other protocols (``quic/``, ``udp/``) are not probed.
    """
    where = _host_port(endpoint)
    if where is None or endpoint.partition("/")[0] not in ("tcp", "tls"):  # quic, udp: no TCP to probe
        return None
    host, port = where
    try:
        raw = socket.create_connection((host, port), timeout=timeout)
    except ConnectionRefusedError:
        return f"nothing listens at {host}:{port} (is the router running there?)"
    except TimeoutError:
        return f"no answer from {host}:{port} within {timeout:g} s (a firewall, or the wrong host?)"
    except OSError as exc:
        return f"cannot connect to {host}:{port}: {exc.strerror or exc}"
    with raw:
        if endpoint.partition("/")[0] != "tls":
            return None
        ctx = ssl.create_default_context(cafile=root_ca or None)
        ctx.minimum_version = ssl.TLSVersion.TLSv1_2
        showed = bool(mtls and cert and key)
        if showed:
            ctx.load_cert_chain(cert, key)
        try:
            with ctx.wrap_socket(raw, server_hostname=host) as tls:
                # TLS 1.3: the router judges our certificate after the handshake, so its alert comes on a read;
                # a router that accepted waits for Zenoh's first message and says nothing until the timeout
                tls.settimeout(min(timeout, 1.0))
                try:
                    tls.recv(1)
                except TimeoutError:
                    return None
                except ssl.SSLError as exc:
                    return classify_alert(exc.reason or "", showed_cert=showed, cert=cert) or (
                        f"the router ended the TLS session: {exc.reason or exc}"
                    )
                except OSError:
                    pass
                return "the router closed the connection after the TLS handshake" + (
                    "" if showed else " (it may demand a client certificate: mutual TLS)"
                )
        except ssl.SSLCertVerificationError as exc:
            ca = root_ca or "the system's CAs"
            if exc.verify_code == 62 or "hostname" in str(exc.verify_message).lower():  # X509_V_ERR_HOSTNAME_MISMATCH
                return f"the router's certificate does not name {host} (it is verified against the host connected to)"
            return f"the router's certificate is not signed by {ca} (--zenoh-tls-root-ca): {exc.verify_message}"
        except ssl.SSLError as exc:
            return classify_alert(exc.reason or "", showed_cert=showed, cert=cert) or (
                f"the TLS handshake failed: {exc.reason or exc}"
            )
        except TimeoutError:
            return f"the TLS handshake with {host}:{port} did not end within {timeout:g} s (is it a TLS endpoint?)"
        except OSError as exc:
            return f"the connection to {host}:{port} failed during the TLS handshake: {exc.strerror or exc}"
