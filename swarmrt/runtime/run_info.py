"""What a run is, typed: its process table ``run.json``, as the launcher keeps it current.

``swarmrt up`` (:class:`swarmrt.runtime.launch.Swarm`) writes :class:`RunInfo` into the run
directory when its processes have started, again when one is restarted, and once more with
how the run ended (:class:`RunEnd`).  Besides the swarm and its processes it records how they
meet over Zenoh (:class:`RunNetwork`: the mode and each process's :class:`Links`) and the TLS
set-up (:class:`RunTls`), so the dashboard, its replay and ``swarmrt inject`` find a run from
this record alone and never from the command lines it also keeps.  ``from_dict(to_dict())`` is
the identity; reading a file that is not such a table -- a corrupted one, or one written before
the record held the network -- fails with one line naming the file and the key path of the
first thing wrong.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmrt.core.errors import UsageError
from swarmrt.core.yamlsafe import show
from swarmrt.runtime._json_shapes import Shape, check, load_object, no_other_keys, take, write_atomically

__all__ = ["MODES", "Links", "RunEnd", "RunInfo", "RunNetwork", "RunTls"]

MODES = ("peer", "client")
"""The Zenoh modes a run's processes may run in."""

_END_SHAPES: dict[str, Shape] = {
    "ended_by": "str",
    "interrupted": "bool",
    "summary": "str",
    "stopped_by": ("dict", "str"),
}
_INFO_SHAPES: dict[str, Shape] = {
    "design": "str",
    "spec": "str",
    "substrate": "str",
    "robots": "int",
    "seed": "int",
    "swarm": "str",
    "start_at_ns": "int",
    "ports": ("optional", ("list", "int")),
    "network": "object",
    "commands": ("dict", ("list", "str")),
    "pids": ("dict", "int"),
    "launcher_pid": "int",
    "control": "str",
    "tls": ("optional", "object"),
}
_NETWORK_SHAPES: dict[str, Shape] = {"mode": "str", "links": "object"}
_LINKS_SHAPES: dict[str, Shape] = {"listen": ("list", "str"), "connect": ("list", "str")}
_TLS_SHAPES: dict[str, Shape] = {
    "dir": "str",
    "protocol": "str",
    "root_ca": "str",
    "certificates": ("dict", "str"),
    "private_keys": ("dict", "str"),
    "mtls": "bool",
    "verify_name_on_connect": "bool",
}


def _object(obj: Mapping[str, Any], shapes: Mapping[str, Shape], where: str, path: str) -> dict[str, Any]:
    """The keys of ``shapes`` in the object ``obj`` found at key path ``path``, checked; no other key."""
    for key in obj:
        if key not in shapes:
            raise UsageError(f"{where}: {path}.{key}: not a key of {path}")
    return take(obj, shapes, where, prefix=f"{path}.")


@dataclass(frozen=True)
class Links:
    """The Zenoh endpoints of one process: those it ``listen``\\ s on and those it ``connect``\\ s to."""

    listen: tuple[str, ...]
    connect: tuple[str, ...]


@dataclass(frozen=True)
class RunNetwork:
    """How a run's processes meet over Zenoh: their ``mode`` (one of :data:`MODES`) and each one's links.

    ``links`` maps each process the launcher started to its :class:`Links`, in mesh order
    (the supervisor, the world server, the robots; none before the processes start).  In a
    peer mesh each process listens on one endpoint and connects to those before it; clients
    of a router listen on none and connect to the router.
    """

    mode: str
    links: Mapping[str, Links]

    def join(self, where: str = "run.json") -> tuple[str, tuple[str, ...]]:
        """The mode and endpoints with which a process from outside (the dashboard, inject) joins the run.

        A mesh is joined as a peer connecting to every endpoint a process listens on (in mesh
        order); clients of a router, in their mode, connecting to the routers they connect to.
        No endpoints (no process was started) is a :class:`UsageError` naming ``where``.
        """
        listen = _unique(ep for links in self.links.values() for ep in links.listen)
        if listen:
            return "peer", listen
        connect = _unique(ep for links in self.links.values() for ep in links.connect)
        if not connect:
            raise UsageError(f"{where}: network: no process of the run listens or connects (none was started)")
        return self.mode, connect

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any], where: str) -> RunNetwork:
        """The network that ``obj`` (run.json's ``network``) holds; ``where`` names the file in errors."""
        values = _object(obj, _NETWORK_SHAPES, where, "network")
        if values["mode"] not in MODES:
            raise UsageError(f"{where}: network.mode: expected one of {', '.join(MODES)}, found {show(values['mode'])}")
        links = {}
        for name, item in values["links"].items():
            check(item, "object", f"network.links.{name}", where)
            ends = _object(item, _LINKS_SHAPES, where, f"network.links.{name}")
            links[name] = Links(listen=tuple(ends["listen"]), connect=tuple(ends["connect"]))
        return cls(mode=values["mode"], links=links)

    def to_dict(self) -> dict[str, Any]:
        """The network in run.json's layout (fresh lists and dicts)."""
        return {
            "mode": self.mode,
            "links": {n: {"listen": list(e.listen), "connect": list(e.connect)} for n, e in self.links.items()},
        }


def _unique(endpoints: Any) -> tuple[str, ...]:
    out: list[str] = []
    for ep in endpoints:
        if ep not in out:
            out.append(ep)
    return tuple(out)


@dataclass(frozen=True)
class RunTls:
    """A run's TLS set-up as run.json records it: paths, never key material.

    ``dir`` is the directory ``swarmrt certs`` made (``ca.crt``, and ``<name>.crt``/``.key``
    per process); ``protocol`` the endpoints' (``tls``); ``root_ca`` the CA certificate;
    ``certificates`` and ``private_keys`` each process's files by its name; ``mtls`` whether
    both sides of a link show a certificate; ``verify_name_on_connect`` whether a connecting
    process checks the name in the other's certificate.
    """

    dir: str
    protocol: str
    root_ca: str
    certificates: Mapping[str, str]
    private_keys: Mapping[str, str]
    mtls: bool
    verify_name_on_connect: bool

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any], where: str) -> RunTls:
        """The TLS set-up that ``obj`` (run.json's ``tls``) holds; ``where`` names the file in errors."""
        return cls(**_object(obj, _TLS_SHAPES, where, "tls"))

    def to_dict(self) -> dict[str, Any]:
        """The set-up in run.json's layout (fresh dicts)."""
        return {
            "dir": self.dir,
            "protocol": self.protocol,
            "root_ca": self.root_ca,
            "certificates": dict(self.certificates),
            "private_keys": dict(self.private_keys),
            "mtls": self.mtls,
            "verify_name_on_connect": self.verify_name_on_connect,
        }


@dataclass(frozen=True)
class RunEnd:
    """How a run ended, as ``run.json`` says once it has: ``ended_by``, ``interrupted``, ``stopped_by``.

    ``summary`` is the path of the run's ``summary.json``; ``stopped_by`` maps each process's
    name to the signal that stopped it (or ``exited``, or how it died).
    """

    ended_by: str
    interrupted: bool
    summary: str
    stopped_by: Mapping[str, str]


@dataclass(frozen=True)
class RunInfo:
    """A run's process table, as the launcher keeps it current in ``run.json``.

    The swarm: ``design``, the ``spec`` file, ``substrate``, ``robots``, ``seed``, the ``swarm``
    id, ``start_at_ns`` (the wall time the FSMs start at).  Its processes: ``ports`` (the peer
    mesh's TCP ports in mesh order; None when the processes are clients of a router),
    ``network`` (how they meet: :class:`RunNetwork`), ``commands`` and ``pids`` by process
    name (the commands are a record for people; nothing reads them back), the ``launcher_pid``
    and its ``control`` directory (where ``swarmrt inject`` drops process-fault requests),
    ``tls`` (:class:`RunTls`, None on plain TCP).  ``end`` is how the run ended (None while it
    runs); in the file its keys come first.
    """

    design: str
    spec: str
    substrate: str
    robots: int
    seed: int
    swarm: str
    start_at_ns: int
    ports: Sequence[int] | None
    network: RunNetwork
    commands: Mapping[str, Sequence[str]]
    pids: Mapping[str, int]
    launcher_pid: int
    control: str
    tls: RunTls | None
    end: RunEnd | None = None

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any], where: str = "run.json") -> RunInfo:
        """The process table that ``obj`` (a parsed ``run.json``) holds; ``where`` names it in errors.

        The end's keys are all there or none; any other missing, malformed or unknown key is one
        line naming it; a table without ``network`` (from before run.json recorded how the
        processes meet) says so.
        """
        no_other_keys(obj, [*_INFO_SHAPES, *_END_SHAPES], where, "a run's run.json")
        if [k for k in _INFO_SHAPES if k not in obj] == ["network"]:  # what an older launcher's file lacks
            raise UsageError(
                f"{where}: network: missing (this file records no endpoints: it is older than the "
                "record of them, or not written by `swarmrt up`)"
            )
        end = RunEnd(**take(obj, _END_SHAPES, where)) if any(k in obj for k in _END_SHAPES) else None
        values = take(obj, _INFO_SHAPES, where)
        values["network"] = RunNetwork.from_dict(values["network"], where)
        if values["tls"] is not None:
            values["tls"] = RunTls.from_dict(values["tls"], where)
        return cls(end=end, **values)

    @classmethod
    def from_json(cls, path: str | Path) -> RunInfo:
        """Read ``run.json`` at ``path``; a malformed file is one line naming it and the key path."""
        return cls.from_dict(load_object(path), str(path))

    def to_dict(self) -> dict[str, Any]:
        """The process table in ``run.json``'s layout, keys in the file's order (the end's first)."""
        out: dict[str, Any] = {}
        if self.end is not None:
            out.update(
                ended_by=self.end.ended_by,
                interrupted=self.end.interrupted,
                summary=self.end.summary,
                stopped_by=dict(self.end.stopped_by),
            )
        out.update(
            design=self.design,
            spec=self.spec,
            substrate=self.substrate,
            robots=self.robots,
            seed=self.seed,
            swarm=self.swarm,
            start_at_ns=self.start_at_ns,
            ports=list(self.ports) if self.ports is not None else None,
            network=self.network.to_dict(),
            commands={n: list(c) for n, c in self.commands.items()},
            pids=dict(self.pids),
            launcher_pid=self.launcher_pid,
            control=self.control,
            tls=self.tls.to_dict() if self.tls is not None else None,
        )
        return out

    def to_json(self, path: str | Path) -> None:
        """Write the table to ``path`` (indented JSON, through ``<name>.tmp`` so no reader sees half of it)."""
        p = Path(path)
        write_atomically(p, p.with_name(p.name + ".tmp"), self.to_dict())
