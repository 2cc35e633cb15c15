"""A small real network made of Linux network namespaces, for end-to-end tests.

:class:`NetnsLab` builds ``n`` "hosts", each a network namespace joined to the root namespace by
its own veth pair. The root namespace routes between them (``net.ipv4.ip_forward=1``), so every
host reaches every other one through a real kernel IP stack, and kernel-level faults can be applied
to one host's link::

        ns "srt<pid>-0"                root namespace                ns "srt<pid>-1"
    +-------------------+       +-------------------------+       +-------------------+
    | lo 127.0.0.1      |       |      ip_forward = 1     |       | lo 127.0.0.1      |
    |                   |       |                         |       |                   |
    | srt<pid>n0        | veth  | srt<pid>r0   srt<pid>r1 | veth  | srt<pid>n1        |
    | 10.231.0.2/24  ---+-------+-- 10.231.0.1  10.231.1.1+-------+--- 10.231.1.2/24  |
    | default via .0.1  |       |                         |       | default via .1.1  |
    +-------------------+       +-------------------------+       +-------------------+

Host ``i`` is ``10.231.<i>.2`` (:meth:`NetnsLab.host`); the root namespace is ``10.231.<i>.1`` on
the link of host ``i`` and reaches every host directly. Loopback is private to each namespace:
a server on host 1 is *not* reachable at ``127.0.0.1`` from host 0.

Faults on the link of host ``i`` (both directions, traffic leaving and entering host ``i``):

* :meth:`NetnsLab.netem` (delay, jitter, loss) puts a ``tc netem`` root qdisc on the egress of
  *both* ends of the veth: the namespace end (``srt<pid>n<i>``, traffic leaving host ``i``) and
  the root end (``srt<pid>r<i>``, traffic entering host ``i``). The delay and the loss are
  therefore applied once per direction: a round trip through one faulted link is delayed by
  ``2 * delay_ms``. Needs the ``sch_netem`` kernel module (:meth:`NetnsLab.has_netem`); raises
  :class:`NetemUnavailable` without it.
* :meth:`NetnsLab.drop` installs ``iptables -m statistic --mode random`` DROP rules in host
  ``i``'s own firewall, in its INPUT chain (entering, ``! -i lo``) and its OUTPUT chain
  (leaving, ``! -o lo``). Works where netem does not. Note that the kernel reports a datagram
  dropped in OUTPUT to the sender: ``sendto()`` fails with ``EPERM`` (``PermissionError``),
  so senders on a faulted host must tolerate that error.

Everything the lab creates is removed on exit, even after errors: processes started with
:meth:`NetnsLab.popen` are stopped by pid (SIGINT, SIGTERM, SIGKILL, each with a bounded wait),
then the veths and the namespaces are deleted and ``ip_forward`` is restored.

Typical use::

    reason = available()
    if reason is not None:
        pytest.skip(reason)
    with NetnsLab(2) as lab:
        server = lab.popen(1, [sys.executable, "server.py", lab.host(1)])
        lab.drop(0, 0.3)
        lab.run(0, [sys.executable, "client.py", lab.host(1)], check=True)

Requires root, the ``ip`` binary (iproute2), and for faults ``tc`` and/or ``iptables``.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import shutil
import signal
import subprocess
from collections.abc import Sequence
from types import TracebackType
from typing import Any

__all__ = ["LabError", "NetemUnavailable", "NetnsLab", "available", "netem_supported"]

#: Second octet of the lab's address block ``10.<octet>.0.0/16``.
DEFAULT_OCTET = 231
#: Linux interface names are at most 15 characters (IFNAMSIZ - 1).
IFNAME_MAX = 15
#: Bound on every command the lab runs itself.
CMD_TIMEOUT = 10.0
#: Comment tagging the iptables rules installed by :meth:`NetnsLab.drop`.
DROP_TAG = "netnslab-drop"

_IP_FORWARD = "/proc/sys/net/ipv4/ip_forward"
_ROUTE_TYPES = {
    "unicast",
    "local",
    "broadcast",
    "multicast",
    "anycast",
    "unreachable",
    "blackhole",
    "prohibit",
    "throw",
    "nat",
}


class LabError(RuntimeError):
    """A command needed to build, fault or tear down the lab failed."""


class NetemUnavailable(LabError):
    """The kernel has no ``sch_netem`` qdisc (or ``tc`` is missing)."""


def _sh(cmd: Sequence[str], *, timeout: float = CMD_TIMEOUT, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` with a bounded wait; raise :class:`LabError` naming it and its stderr on failure."""
    try:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as exc:
        raise LabError(f"command timed out after {timeout:g}s: {' '.join(cmd)}") from exc
    except OSError as exc:
        raise LabError(f"cannot run {' '.join(cmd)}: {exc}") from exc
    if check and proc.returncode != 0:
        raise LabError(f"command failed (exit {proc.returncode}): {' '.join(cmd)}\nstderr: {proc.stderr.strip()}")
    return proc


def _probe_name(tag: str) -> str:
    return f"srtp{os.getpid() % 100000}{tag}"


_available_cache: list[str | None] = []
_netem_cache: list[bool] = []


def available() -> str | None:
    """``None`` if a :class:`NetnsLab` can be built here, else the reason (for ``pytest.skip``).

    Checks root, the ``ip`` binary, and that a namespace with a veth pair in it can actually be
    created (containers often forbid it). The probe runs once per process.
    """
    if _available_cache:
        return _available_cache[0]
    reason: str | None = None
    if os.name != "posix" or not hasattr(os, "geteuid"):
        reason = "network namespaces need Linux"
    elif os.geteuid() != 0:
        reason = "network namespaces need root"
    elif shutil.which("ip") is None:
        reason = "the `ip` binary (iproute2) is not installed"
    else:
        ns = _probe_name("a")
        try:
            _sh(["ip", "netns", "add", ns])
            try:
                _sh(["ip", "netns", "exec", ns, "ip", "link", "add", "pa", "type", "veth", "peer", "name", "pb"])
            finally:
                _sh(["ip", "netns", "del", ns], check=False)
        except LabError as exc:
            reason = f"cannot create a network namespace with a veth pair: {exc}"
    _available_cache.append(reason)
    return reason


def netem_supported() -> bool:
    """Whether ``tc qdisc ... netem`` works here; probed once per process on a throwaway namespace's ``lo``."""
    if _netem_cache:
        return _netem_cache[0]
    ok = False
    if available() is None and shutil.which("tc") is not None:
        ns = _probe_name("n")
        try:
            _sh(["ip", "netns", "add", ns])
        except LabError:
            pass
        else:
            try:
                add = _sh(
                    ["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms"],
                    check=False,
                )
                ok = add.returncode == 0
                if ok:
                    _sh(["ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", "lo", "root"], check=False)
            finally:
                _sh(["ip", "netns", "del", ns], check=False)
    _netem_cache.append(ok)
    return ok


def _route_destination(line: str) -> str | None:
    """The destination of one ``ip -o route`` line, or ``None`` for the default route."""
    words = line.split()
    if not words:
        return None
    if words[0] in _ROUTE_TYPES and len(words) > 1:
        words = words[1:]
    return None if words[0] == "default" else words[0]


def _stop_process(proc: subprocess.Popen[Any], *, grace: float = 2.0) -> None:
    """Stop ``proc`` (a session leader) by its pid: SIGINT, SIGTERM, SIGKILL, each with a bounded wait.

    The signals go to the process group whose id is ``proc.pid`` (it was started with
    ``start_new_session=True``), so its own children stop too.
    """
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, grace), (signal.SIGKILL, grace)):
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
        break
    # Whatever is left of the group (children that ignored SIGINT/SIGTERM) gets SIGKILL.
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream is not None:
            with contextlib.suppress(OSError):
                stream.close()


class NetnsLab:
    """``n`` network namespaces routed through the root namespace; see the module docstring.

    Nothing is created by the constructor: :meth:`__enter__` (or :meth:`start`) builds the lab and
    :meth:`__exit__` (or :meth:`close`) tears it down, also after errors and after a partial build.
    """

    def __init__(self, n: int, prefix: str = "srt", *, octet: int = DEFAULT_OCTET) -> None:
        if not 1 <= n <= 254:
            raise ValueError(f"n must be in 1..254, got {n}")
        if not 0 <= octet <= 255:
            raise ValueError(f"octet must be in 0..255, got {octet}")
        self.n = n
        self.prefix = prefix
        self.octet = octet
        self.subnet = ipaddress.ip_network(f"10.{octet}.0.0/16")
        tag = f"{prefix}{os.getpid() % 10000}"
        self.names = [f"{tag}-{i}" for i in range(n)]
        self.root_ifs = [f"{tag}r{i}" for i in range(n)]
        self.ns_ifs = [f"{tag}n{i}" for i in range(n)]
        for name in (*self.names, *self.root_ifs, *self.ns_ifs):
            if len(name) > IFNAME_MAX:
                raise ValueError(f"name {name!r} is longer than {IFNAME_MAX} characters; use a shorter prefix")
        self._created_ns: list[str] = []
        self._created_ifs: list[str] = []
        self._procs: list[subprocess.Popen[Any]] = []
        self._drops: dict[int, list[list[str]]] = {}
        self._netem: set[int] = set()
        self._old_forward: str | None = None
        self._forward_rules: list[list[str]] = []
        self._started = False
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------------

    def __enter__(self) -> NetnsLab:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def start(self) -> None:
        """Build the namespaces, veths, addresses and routes. Tears down what it built if any step fails."""
        if self._started:
            return
        reason = available()
        if reason is not None:
            raise LabError(f"cannot build a netns lab here: {reason}")
        self._check_subnet_free()
        self._started = True
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _check_subnet_free(self) -> None:
        routes = _sh(["ip", "-4", "-o", "route", "show", "table", "all"]).stdout.splitlines()
        addrs = _sh(["ip", "-4", "-o", "addr", "show"]).stdout.splitlines()
        for line in routes:
            dest = _route_destination(line)
            if dest is None:
                continue
            try:
                net = ipaddress.ip_network(dest, strict=False)
            except ValueError:
                continue
            # A broader route (say a 10.0.0.0/8 VPN) is overridden by our /24s; a narrower one clashes.
            if net.version == 4 and net.prefixlen >= self.subnet.prefixlen and net.overlaps(self.subnet):
                raise LabError(
                    f"{self.subnet} is already in use on this host (route: {line.strip()!r}); "
                    f"another NetnsLab may be running, or pass a different octet=..."
                )
        for line in addrs:
            words = line.split()
            if "inet" in words:
                iface = ipaddress.ip_interface(words[words.index("inet") + 1])
                if iface.ip in self.subnet:
                    raise LabError(f"{self.subnet} is already in use on this host (address: {line.strip()!r})")

    def _build(self) -> None:
        with open(_IP_FORWARD) as fh:
            self._old_forward = fh.read().strip()
        for i in range(self.n):
            ns, rif, nif = self.names[i], self.root_ifs[i], self.ns_ifs[i]
            _sh(["ip", "netns", "add", ns])
            self._created_ns.append(ns)
            _sh(["ip", "link", "add", rif, "type", "veth", "peer", "name", nif])
            self._created_ifs.append(rif)
            _sh(["ip", "link", "set", nif, "netns", ns])
            _sh(["ip", "addr", "add", f"10.{self.octet}.{i}.1/24", "dev", rif])
            _sh(["ip", "link", "set", rif, "up"])
            inside = self.prefix_cmd(i)
            _sh([*inside, "ip", "link", "set", "lo", "up"])
            _sh([*inside, "ip", "addr", "add", f"{self.host(i)}/24", "dev", nif])
            _sh([*inside, "ip", "link", "set", nif, "up"])
            _sh([*inside, "ip", "route", "add", "default", "via", f"10.{self.octet}.{i}.1"])
        with open(_IP_FORWARD, "w") as fh:
            fh.write("1\n")
        self._open_forward_chain()

    def _open_forward_chain(self) -> None:
        """If the root firewall's FORWARD chain is not a bare ACCEPT (Docker sets DROP), accept our veths."""
        if shutil.which("iptables") is None:
            return
        listing = _sh(["iptables", "-w", "5", "-S", "FORWARD"], check=False)
        if listing.returncode != 0 or listing.stdout.strip() == "-P FORWARD ACCEPT":
            return
        for rif in self.root_ifs:
            for direction in ("-i", "-o"):
                rule = ["FORWARD", direction, rif, "-j", "ACCEPT", "-m", "comment", "--comment", "netnslab"]
                _sh(["iptables", "-w", "5", "-I", *rule])
                self._forward_rules.append(rule)

    def close(self) -> None:
        """Stop every process started with :meth:`popen`, delete veths and namespaces, restore ip_forward.

        Idempotent; keeps going past individual failures and raises one :class:`LabError` at the end.
        """
        if self._closed:
            return
        self._closed = True
        errors: list[str] = []
        for proc in self._procs:
            try:
                _stop_process(proc)
            except Exception as exc:  # keep cleaning up
                errors.append(f"stopping pid {proc.pid}: {exc}")
        self._procs.clear()
        for rule in self._forward_rules:
            res = _sh(["iptables", "-w", "5", "-D", *rule], check=False)
            if res.returncode != 0:
                errors.append(f"iptables -D {' '.join(rule)}: {res.stderr.strip()}")
        self._forward_rules.clear()
        for ns in self._created_ns:
            self._kill_leftovers(ns)
        for rif in self._created_ifs:  # deleting one end of a veth deletes its peer too
            res = _sh(["ip", "link", "del", rif], check=False)
            if res.returncode != 0 and "Cannot find device" not in res.stderr:
                errors.append(f"ip link del {rif}: {res.stderr.strip()}")
        self._created_ifs.clear()
        for ns in self._created_ns:
            res = _sh(["ip", "netns", "del", ns], check=False)
            if res.returncode != 0:
                errors.append(f"ip netns del {ns}: {res.stderr.strip()}")
        self._created_ns.clear()
        if self._old_forward is not None:
            try:
                with open(_IP_FORWARD, "w") as fh:
                    fh.write(self._old_forward + "\n")
            except OSError as exc:
                errors.append(f"restoring {_IP_FORWARD}={self._old_forward}: {exc}")
        if errors:
            raise LabError("netns lab cleanup failed:\n  " + "\n  ".join(errors))

    @staticmethod
    def _kill_leftovers(ns: str) -> None:
        """SIGKILL processes still inside our namespace (descendants of our commands that escaped popen's group)."""
        res = _sh(["ip", "netns", "pids", ns], check=False)
        for word in res.stdout.split():
            with contextlib.suppress(ValueError, ProcessLookupError, PermissionError):
                os.kill(int(word), signal.SIGKILL)

    # -- hosts and commands ------------------------------------------------------------------

    def _check(self, i: int) -> None:
        if not 0 <= i < self.n:
            raise IndexError(f"host index {i} out of range 0..{self.n - 1}")

    def host(self, i: int) -> str:
        """The IP address of host (namespace) ``i``: ``10.231.<i>.2``."""
        self._check(i)
        return f"10.{self.octet}.{i}.2"

    def gateway(self, i: int) -> str:
        """The root namespace's address on the link of host ``i``: ``10.231.<i>.1``."""
        self._check(i)
        return f"10.{self.octet}.{i}.1"

    def prefix_cmd(self, i: int) -> list[str]:
        """The command prefix that runs a program inside namespace ``i``."""
        self._check(i)
        return ["ip", "netns", "exec", self.names[i]]

    def run(self, i: int, cmd: Sequence[str], **kw: Any) -> subprocess.CompletedProcess[Any]:
        """``subprocess.run`` of ``cmd`` inside namespace ``i``.

        Defaults: ``timeout=30``, ``capture_output=True`` (unless stdout/stderr are given), ``text=True``.
        """
        kw.setdefault("timeout", 30.0)
        if "stdout" not in kw and "stderr" not in kw:
            kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        return subprocess.run([*self.prefix_cmd(i), *cmd], **kw)

    def popen(self, i: int, cmd: Sequence[str], **kw: Any) -> subprocess.Popen[Any]:
        """Start ``cmd`` inside namespace ``i`` in a new session; the lab stops it on exit.

        ``ip netns exec`` execs the command, so the returned pid is the program itself.
        """
        if not self._started or self._closed:
            raise LabError("popen() needs a started, not yet closed lab")
        kw["start_new_session"] = True
        proc = subprocess.Popen([*self.prefix_cmd(i), *cmd], **kw)
        self._procs.append(proc)
        return proc

    def stop(self, proc: subprocess.Popen[Any], grace: float = 2.0) -> int | None:
        """Stop one process started with :meth:`popen` now (SIGINT, SIGTERM, SIGKILL); return its exit code."""
        _stop_process(proc, grace=grace)
        if proc in self._procs:
            self._procs.remove(proc)
        return proc.returncode

    # -- faults ------------------------------------------------------------------------------

    def has_netem(self) -> bool:
        """Whether :meth:`netem` works on this kernel (probed once per process)."""
        return netem_supported()

    def netem(self, i: int, delay_ms: float = 0, jitter_ms: float = 0, loss_pct: float = 0) -> None:
        """Delay/jitter/loss on the link of host ``i``, in each direction (see the module docstring).

        Replaces any earlier netem setting on that link; all zeros removes it.
        """
        self._check(i)
        if delay_ms < 0 or jitter_ms < 0 or not 0 <= loss_pct <= 100:
            raise ValueError(f"bad netem parameters: delay_ms={delay_ms}, jitter_ms={jitter_ms}, loss_pct={loss_pct}")
        if jitter_ms and not delay_ms:
            raise ValueError("jitter_ms needs a nonzero delay_ms")
        if not self.has_netem():
            raise NetemUnavailable("kernel has no sch_netem (tc qdisc add ... netem failed), or tc is missing")
        if not (delay_ms or jitter_ms or loss_pct):
            self._clear_netem(i)
            return
        args = ["netem"]
        if delay_ms:
            args += ["delay", f"{delay_ms:g}ms"]
            if jitter_ms:
                args += [f"{jitter_ms:g}ms"]
        if loss_pct:
            args += ["loss", f"{loss_pct:g}%"]
        self._netem.add(i)
        _sh([*self.prefix_cmd(i), "tc", "qdisc", "replace", "dev", self.ns_ifs[i], "root", *args])
        _sh(["tc", "qdisc", "replace", "dev", self.root_ifs[i], "root", *args])

    def _clear_netem(self, i: int) -> None:
        if i not in self._netem:
            return
        self._netem.discard(i)
        _sh([*self.prefix_cmd(i), "tc", "qdisc", "del", "dev", self.ns_ifs[i], "root"], check=False)
        _sh(["tc", "qdisc", "del", "dev", self.root_ifs[i], "root"], check=False)

    def drop(self, i: int, probability: float) -> None:
        """Drop each packet entering or leaving host ``i`` (not on ``lo``) with ``probability``.

        Uses ``iptables -m statistic --mode random`` in namespace ``i`` (INPUT and OUTPUT chains);
        the two directions draw independently. Replaces any earlier :meth:`drop` on ``i``.
        """
        self._check(i)
        if not 0 <= probability <= 1:
            raise ValueError(f"probability must be in [0, 1], got {probability}")
        if shutil.which("iptables") is None:
            raise LabError("drop() needs the iptables binary")
        self._clear_drop(i)
        stat = ["-m", "statistic", "--mode", "random", "--probability", f"{probability:.6f}"]
        tail = [*stat, "-m", "comment", "--comment", DROP_TAG, "-j", "DROP"]
        rules = [["INPUT", "!", "-i", "lo", *tail], ["OUTPUT", "!", "-o", "lo", *tail]]
        self._drops[i] = []
        for rule in rules:
            _sh([*self.prefix_cmd(i), "iptables", "-w", "5", "-I", *rule])
            self._drops[i].append(rule)

    def dropped(self, i: int) -> int:
        """Packets dropped so far by the :meth:`drop` rules on host ``i`` (both directions); 0 if none."""
        self._check(i)
        total = 0
        for chain in sorted({rule[0] for rule in self._drops.get(i, [])}):
            out = _sh([*self.prefix_cmd(i), "iptables", "-w", "5", "-L", chain, "-v", "-x", "-n"]).stdout
            for line in out.splitlines():
                words = line.split()
                if len(words) > 2 and words[2] == "DROP" and f"/* {DROP_TAG} */" in line:
                    total += int(words[0])
        return total

    def _clear_drop(self, i: int) -> None:
        for rule in self._drops.pop(i, []):
            _sh([*self.prefix_cmd(i), "iptables", "-w", "5", "-D", *rule])

    def clear(self, i: int) -> None:
        """Remove every fault (netem and drop rules) on the link of host ``i``."""
        self._check(i)
        self._clear_netem(i)
        self._clear_drop(i)
