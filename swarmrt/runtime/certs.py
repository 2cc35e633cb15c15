"""``swarmrt certs --out DIR --hosts router,robot-0,...``: a private CA and one TLS certificate per host.

For Zenoh's ``tls/`` links (see :mod:`swarmrt.runtime.router`): the router listens with
``router.crt``/``router.key``, every process trusts ``ca.crt``, and with mutual
TLS every process also shows its own ``<host>.crt``/``<host>.key``.

Files written to ``DIR``:

* ``ca.crt``, ``ca.key`` -- the certificate authority (kept and reused when both
  exist already, so hosts can be added later; ``--force`` makes a new one);
* ``<host>.crt``, ``<host>.key`` -- per host, signed by the CA, valid for the
  host name, ``localhost`` and ``127.0.0.1`` (subject alternative names), for
  both server and client authentication.

Keys are ECDSA P-256 in PKCS#8 PEM, readable by their owner only (0600).  The
certificates are made with the ``openssl`` command line (OpenSSL 1.1.1 or
later), so that no extra Python package is needed.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from swarmrt.core import argtypes
from swarmrt.core.errors import UsageError

__all__ = ["CertSet", "generate", "main", "parser"]

_HOST = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$"
)
_IP = re.compile(r"^\d{1,3}(\.\d{1,3}){3}$")
_REQ_CONFIG = """\
[req]
distinguished_name = dn
prompt = no
[dn]
CN = {cn}
[v3_ca]
basicConstraints = critical, CA:TRUE, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
"""
_HOST_EXT = """\
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyEncipherment
extendedKeyUsage = serverAuth, clientAuth
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid, issuer
subjectAltName = {san}
"""


@dataclass(frozen=True)
class CertSet:
    """Where :func:`generate` put the CA and the hosts' certificates and keys."""

    out: Path  # the directory of them all
    ca_cert: Path  # the CA's certificate (``ca.crt``), what every process trusts
    ca_key: Path  # the CA's private key (``ca.key``)
    hosts: dict[str, tuple[Path, Path]] = field(default_factory=dict)  # host -> (certificate, private key)

    def cert(self, host: str) -> Path:
        """The certificate of ``host``."""
        return self.hosts[host][0]

    def key(self, host: str) -> Path:
        """The private key of ``host``."""
        return self.hosts[host][1]


def parse_hosts(value: str | Sequence[str]) -> list[str]:
    """Host names from a comma-separated string or a sequence; each a DNS name or an IPv4 address."""
    items = value.split(",") if isinstance(value, str) else list(value)
    hosts: list[str] = []
    for raw in items:
        host = raw.strip()
        if not host:
            continue
        if not (_HOST.match(host) or _IP.match(host)):
            raise UsageError(f"--hosts: {host!r} is not a host name (letters, digits, '-' and '.')")
        if host not in hosts:
            hosts.append(host)
    if not hosts:
        raise UsageError("--hosts: expected at least one host name, e.g. router,robot-0")
    return hosts


def _san(host: str) -> str:
    names = [f"IP:{host}" if _IP.match(host) else f"DNS:{host}"]
    for extra in ("DNS:localhost", "IP:127.0.0.1"):
        if extra not in names:
            names.append(extra)
    return ", ".join(names)


def _openssl() -> str:
    exe = shutil.which("openssl")
    if exe is None:
        raise UsageError("swarmrt certs needs the openssl command line (e.g. apt-get install openssl); found none")
    return exe


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        raise UsageError(f"openssl {cmd[1]} failed: {lines[-1] if lines else f'exit code {proc.returncode}'}")


def _new_key(exe: str, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    _run([exe, "genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(tmp)])
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def generate(
    out: str | os.PathLike[str], hosts: str | Sequence[str], *, days: int = 365, force: bool = False
) -> CertSet:
    """Write a CA (or reuse the one in ``out``) and a key and certificate for each of ``hosts``.

    Raises :class:`UsageError` if a host's files exist already (unless ``force``),
    if ``out`` cannot be created, or if ``openssl`` is missing or fails.
    """
    names = parse_hosts(hosts)
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= 36500:
        raise UsageError(f"--days {days!r}: expected 1..36500")
    out_dir = Path(out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {str(out_dir)!r}: cannot create it ({e.strerror})") from None
    if not out_dir.is_dir():
        raise UsageError(f"--out {str(out_dir)!r}: not a directory")
    if "ca" in names:
        raise UsageError("--hosts: 'ca' is reserved for the certificate authority's files")
    if not force:
        for host in names:
            for suffix in (".crt", ".key"):
                if (out_dir / f"{host}{suffix}").exists():
                    raise UsageError(f"{out_dir / (host + suffix)}: exists already (use --force to replace it)")
    exe = _openssl()
    ca_cert, ca_key = out_dir / "ca.crt", out_dir / "ca.key"
    with tempfile.TemporaryDirectory(prefix="swarmrt-certs-") as tmpdir:
        tmp = Path(tmpdir)
        if force or not (ca_cert.exists() and ca_key.exists()):
            _new_key(exe, ca_key)
            (tmp / "ca.cnf").write_text(_REQ_CONFIG.format(cn="swarmrt CA"))
            tmp_cert = ca_cert.with_name(ca_cert.name + ".tmp")
            cmd = [exe, "req", "-x509", "-new", "-key", str(ca_key), "-sha256", "-days", str(days)]
            cmd += ["-config", str(tmp / "ca.cnf"), "-extensions", "v3_ca", "-out", str(tmp_cert)]
            _run(cmd)
            os.replace(tmp_cert, ca_cert)
        result = CertSet(out=out_dir, ca_cert=ca_cert, ca_key=ca_key)
        for host in names:
            key, cert = out_dir / f"{host}.key", out_dir / f"{host}.crt"
            _new_key(exe, key)
            csr, ext, cnf = tmp / f"{host}.csr", tmp / f"{host}.ext", tmp / f"{host}.cnf"
            cnf.write_text(_REQ_CONFIG.format(cn=host))
            _run([exe, "req", "-new", "-key", str(key), "-config", str(cnf), "-out", str(csr)])
            ext.write_text(_HOST_EXT.format(san=_san(host)))
            cmd = [exe, "x509", "-req", "-in", str(csr), "-CA", str(ca_cert), "-CAkey", str(ca_key), "-sha256"]
            cmd += ["-days", str(days), "-set_serial", str(int.from_bytes(os.urandom(15), "big"))]
            _run([*cmd, "-extfile", str(ext), "-out", str(cert)])
            result.hosts[host] = (cert, key)
    return result


def parser() -> argparse.ArgumentParser:
    """The command line of ``swarmrt certs``."""
    p = argtypes.Parser(
        prog="swarmrt certs", description="Make a private CA and a TLS certificate per host (for Zenoh tls/ links)."
    )
    p.add_argument(
        "--out",
        type=argtypes.output_dir,
        required=True,
        metavar="DIR",
        help="where ca.crt, ca.key, <host>.crt, <host>.key go",
    )
    p.add_argument("--hosts", required=True, metavar="H1,H2,...", help="host names, e.g. router,robot-0,robot-1")
    p.add_argument("--days", type=argtypes.positive(36_500), default=365, help="validity in days (default 365)")
    p.add_argument("--force", action="store_true", help="replace existing files, the CA included")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``swarmrt certs``: make the CA and the certificates, print where they are; the exit status (2: usage)."""
    args = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        certs = generate(args.out, args.hosts, days=args.days, force=args.force)
    except UsageError as exc:
        print(f"swarmrt certs: error: {argtypes.one_line(exc)}", file=sys.stderr)
        return 2
    print(f"CA: {certs.ca_cert}")
    for host, (cert, key) in certs.hosts.items():
        print(f"{host}: {cert} {key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
