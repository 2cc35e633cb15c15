"""What one ``swarmrt up`` run is: its options, their checks, its swarm id and its TLS set-up.

:class:`UpOptions` are the command's flags (the launcher, the scenario runner and the
campaign fill them in); :meth:`UpOptions.check` refuses what no swarm could run with, before
any process starts; :func:`derived_swarm` makes the swarm id when none is given;
:func:`tls_settings` checks a ``--tls-dir`` and says what ``run.json`` records of it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from swarmrt.core import argtypes
from swarmrt.core.consensus import Variant
from swarmrt.core.errors import UsageError
from swarmrt.runtime.run_info import RunTls
from swarmrt.runtime.zenoh_transport import parse_endpoints

__all__ = ["UpOptions", "derived_swarm", "tls_settings"]


@dataclass
class UpOptions:
    """What one swarm run is (``swarmrt up``'s flags; the defaults are the command's)."""

    spec: str  # the robot FSM (YAML)
    robots: int | None = None  # number of robots (default: the spec's)
    substrate: str = "physical"  # simulation, physical, or a profile file
    duration: float = 20.0  # seconds the swarm runs
    seed: int = 1  # seeds every random choice of the run
    swarm: str = ""  # swarm id (empty: derived from design, substrate, seed and pid)
    run_dir: str = ""  # where logs, recordings and the report go (empty: runs/<stamp>-<swarm>)
    sub: list[str] = field(default_factory=list)  # substrate overrides KEY=VALUE
    env: list[str] = field(default_factory=list)  # environment overrides KEY=VALUE
    variant: str = "correct"  # the consensus variant (a deliberately broken one, to see it caught)
    zenoh_mode: str = ""  # multi-host: client|peer
    zenoh_connect: list[str] = field(default_factory=list)  # multi-host: the router's endpoints
    start_delay: float | None = None  # seconds between launch and the FSMs' start
    window_ms: float = 5.0  # the supervisor's HLC reorder window
    hold_ms: float = 2000.0  # the supervisor holds a transition until every live robot's stream is past it
    await_supervisor_s: float = 30.0  # a robot publishes its boot only once it sees the supervisor (at most this)
    stall_s: float | None = None  # default: 10 s, or 60 s in the world (episodes take longer)
    quiet: bool = True  # the supervisor's verdict lines go to its log file, not the terminal
    world: bool = False  # run the pymunk world server and put the robots in its arena
    record_video: str = ""  # with world: an MP4 of the arena seen from above
    # other hosts (e.g. network namespaces): one listen address and one command prefix per process, in mesh
    # order (supervisor, world if any, robots); empty: every process on loopback, started as is
    hosts: list[str] = field(default_factory=list)  # one listen address per process
    wrap: list[list[str]] = field(default_factory=list)  # one command prefix per process
    # TLS on every link (peer mesh or router): a directory of `swarmrt certs` with ca.crt and a
    # certificate per process (supervisor, world, robot-0..K-1); empty: plain TCP
    tls_dir: str = ""  # the directory of `swarmrt certs` (empty: plain TCP)

    def check(self, k: int) -> None:
        """Refuse, as :class:`UsageError` naming the flag, options that a swarm of ``k`` robots cannot run with.

        Checked before any process starts (each would refuse them too, but only after starting).
        """
        if self.variant not in {v.value for v in Variant}:
            known = ", ".join(v.value for v in Variant)
            raise UsageError(f"--variant {self.variant!r}: unknown (known: {known})")
        if self.record_video and not self.world:
            raise UsageError("--record-video needs --world (the video is the world seen from above)")
        if not 0 <= self.duration < math.inf:
            raise UsageError(f"--duration {self.duration:g}: must be a finite number of seconds >= 0")
        if self.stall_s is not None and not 0 < self.stall_s < math.inf:
            raise UsageError(f"--stall-s {self.stall_s:g}: must be a finite number of seconds > 0")
        if self.zenoh_mode not in ("", "peer", "client"):
            raise UsageError(f"--zenoh-mode {self.zenoh_mode!r}: expected peer or client")
        for value in self.zenoh_connect:  # the processes would each refuse it, after starting
            parse_endpoints(value, "--zenoh-connect", listen=False)
        if self.zenoh_mode == "client" and not self.zenoh_connect:
            # without a router to connect to, the processes would join the loopback mesh as peers instead
            raise UsageError("--zenoh-mode client needs --zenoh-connect ENDPOINT, a Zenoh router's (tcp/HOST:7447)")
        for flag, ms in (("--window-ms", self.window_ms), ("--hold-ms", self.hold_ms)):
            if not 0 <= ms < math.inf:
                raise UsageError(f"{flag} {ms:g}: must be a finite number of milliseconds >= 0")
        n = k + (2 if self.world else 1)
        for what, v in (("hosts", self.hosts), ("wrap", self.wrap)):
            if v and len(v) != n:
                raise UsageError(f"{what}: {len(v)} entries for {n} processes (supervisor, world, robots)")


def derived_swarm(design: str, substrate: str, seed: int, pid: int) -> str:
    """A swarm id from the run's design, substrate, seed and pid, valid for :func:`swarmrt.core.argtypes.swarm_name`.

    Every process of the swarm gets it as ``--swarm``, so it must pass that check
    whatever the spec's free-text name: unsafe characters become ``-`` and the
    design part is cut so that the whole id stays within the bound.
    """
    suffix = f"-{seed}-{pid}"
    head = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{design}-{Path(substrate).stem}").lstrip(".-")
    return (head[: argtypes.MAX_NAME - len(suffix)] or "swarm") + suffix


def tls_settings(opts: UpOptions, names: list[str]) -> RunTls:
    """What run.json records of the TLS set-up of ``opts`` (paths, never key material), checked before any start.

    ``names`` are the processes, in mesh order.  Every process needs ``<name>.crt``/``.key`` of
    the directory (it listens and connects, so it shows its certificate as a TLS server and,
    mutual TLS, as a client); a missing one is one line naming it and the ``swarmrt certs``
    command that makes them all.
    """
    tls_dir = Path(opts.tls_dir).resolve()
    plain = [ep for ep in opts.zenoh_connect if not ep.startswith(("tls/", "quic/"))]
    if plain:
        raise UsageError(f"--tls-dir with --zenoh-connect {plain[0]}: the router's endpoint must be tls/ too")
    make = f"swarmrt certs --out {opts.tls_dir} --hosts {','.join(names)}"
    if not tls_dir.is_dir():
        raise UsageError(f"--tls-dir {opts.tls_dir}: no such directory; make it with: {make}")
    for file in ["ca.crt", *(f"{n}{ext}" for n in names for ext in (".crt", ".key"))]:
        if not (tls_dir / file).is_file():
            raise UsageError(f"--tls-dir {opts.tls_dir}: no {file} there; make them with: {make}")
    return RunTls(
        dir=str(tls_dir),
        protocol="tls",
        root_ca=str(tls_dir / "ca.crt"),
        certificates={n: str(tls_dir / f"{n}.crt") for n in names},
        private_keys={n: str(tls_dir / f"{n}.key") for n in names},  # paths only
        mtls=True,
        verify_name_on_connect=True,
    )
