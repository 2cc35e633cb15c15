"""``swarmrt up``: start a supervisor and K robot processes on this machine, run, stop, report.

Every process is a separate OS process (``python -m robots`` and ``python -m
swarmrt supervise``) on the embedded default transport -- Zenoh peer mode on
loopback, a full mesh of explicit ``tcp/127.0.0.1`` endpoints, scouting off, no
router -- or, with ``--zenoh-connect``, clients of a zenohd router (multi-host).
A fresh swarm key is generated for the run and handed to the processes in a
0600 key file.  The robots start their FSMs together at an agreed wall time, so
a run replays from its seed up to the machine's scheduling jitter.

Stopping escalates by pid: SIGINT, then SIGTERM, then SIGKILL.  The supervisor
is stopped last so that it sees every robot's last transition; its report,
together with the robots' counters, makes the summary.

However the launcher's run ends -- its duration, :meth:`Swarm.cancel`, Ctrl-C,
SIGTERM or SIGHUP (under :func:`signals_cancel`, which ``swarmrt up`` uses), or
an exception -- every process it started is stopped that way, and the summary
is written to ``summary.json`` in the run directory, with ``ended_by`` (the
duration, the signal's name, ``cancelled`` or the error) and ``interrupted``;
``run.json`` gets the same two fields and how each process was stopped.  Both files'
layouts are :class:`~swarmrt.runtime.summary.RunSummary` and
:class:`~swarmrt.runtime.run_info.RunInfo`; the rules that judge a run are
:mod:`swarmrt.runtime.judge`'s.  What
cannot be caught -- a SIGKILL of the launcher, a crash of its interpreter --
leaves its processes running (they are in sessions of their own, so that a
Ctrl-C at the terminal reaches the launcher alone, which then stops them).

Process faults (``swarmrt inject kill|stop|cont|restart``) are carried out by
the launcher on its own pids: the tool drops a request file in the run's
``control/`` directory, the launcher's loop (every 0.2 s) performs it, writes
the outcome next to it and keeps ``run.json``'s pids current.  A robot that dies
once the swarm runs is reported, not fatal: breaking robots is allowed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, cast

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import load_spec
from swarmrt.runtime._up_options import UpOptions, derived_swarm, tls_settings
from swarmrt.runtime.environment import EnvModel, parse_env_overrides
from swarmrt.runtime.run_info import Links, RunEnd, RunInfo, RunNetwork, RunTls
from swarmrt.runtime.substrate import load_profile
from swarmrt.runtime.summary import RunSummary, read_run_files
from swarmrt.runtime.timings import untimed_warning
from swarmrt.runtime.zenoh_transport import free_tcp_ports, mesh
from swarmrt.wire import generate_key, write_key

__all__ = ["STOP_SIGNALS", "Swarm", "UpOptions", "signals_cancel", "stop_process"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def stop_process(p: subprocess.Popen[bytes], grace: float = 3.0, sent: signal.Signals | None = None) -> str:
    """Stop ``p`` by pid: SIGINT, then SIGTERM, then SIGKILL; returns the signal that did it.

    ``sent``: that step was taken already (e.g. every robot was sent SIGINT at once): wait for it,
    then go on from the next step.  Sending it again would not be the same: a robot takes a
    second signal as "stop now, skip the clean stop" (:mod:`robots.startup`).
    """
    ladder = [(signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM"), (signal.SIGKILL, "SIGKILL")]
    if sent is not None:
        at = [sig for sig, _ in ladder].index(sent)
        try:
            p.wait(timeout=grace)
            return ladder[at][1]
        except subprocess.TimeoutExpired:
            ladder = ladder[at + 1 :]
    for sig, name in ladder:
        if p.poll() is not None:
            return "exited"
        try:
            os.kill(p.pid, sig)
        except ProcessLookupError:
            return "exited"
        try:
            p.wait(timeout=grace)
            return name
        except subprocess.TimeoutExpired:
            continue
    p.wait(timeout=grace)
    return "SIGKILL"


class Swarm:
    """One local swarm: its processes, its run directory, its report.

    ``opts`` say what the run is; ``ports`` are the TCP ports of the peer mesh, one per process
    in mesh order (default: free ports found when it starts, unless it connects to a router).
    """

    def __init__(self, opts: UpOptions, ports: list[int] | None = None) -> None:
        self.opts = opts
        self.spec_path = str(Path(opts.spec).resolve())
        spec = load_spec(opts.spec)
        self.design = spec.name
        self.k = opts.robots or spec.robots
        if self.k < 2:
            raise UsageError(f"--robots {self.k}: a swarm needs at least 2 robots")
        # check what the processes would check, before starting any of them
        profile = load_profile(opts.substrate, spec, opts.sub)
        model = parse_env_overrides(EnvModel(speed=profile.speed), opts.env)
        untimed = untimed_warning(spec, profile, model)
        self.warnings: list[str] = [untimed] if untimed else []  # for the caller to show before the run
        opts.check(self.k)
        self.profile = profile
        self.tls: RunTls | None = tls_settings(opts, self.process_names()) if opts.tls_dir else None
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.swarm = opts.swarm or derived_swarm(spec.name, opts.substrate, opts.seed, os.getpid())
        self.run_dir = Path(opts.run_dir or Path("runs") / f"{stamp}-{self.swarm}").resolve()
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UsageError(f"--run-dir {str(self.run_dir)!r}: cannot create it ({e.strerror})") from None
        self.key_file = self.run_dir / "swarm.key"
        write_key(self.key_file, generate_key())
        self.ports = ports
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: list[IO[bytes]] = []
        self.start_at_ns = 0
        self.stopped_by: dict[str, str] = {}
        self.cancelled = threading.Event()  # set by cancel() (e.g. on Ctrl-C): run() stops early
        self.interrupted = False
        self.ended_by = ""  # why run() ended: "duration", a signal's name, "cancelled" or "error: ..."
        self.frozen: set[str] = set()  # SIGSTOPped, not yet continued
        self.exits: list[dict[str, Any]] = []  # robots that ended while the swarm ran, not by our hand
        self.process_faults: list[dict[str, Any]] = []
        self.control_dir = self.run_dir / "control"
        self.result: RunSummary | None = None  # the typed summary, once finish() has written it

    # ------------------------------------------------------------------ commands

    def process_names(self) -> list[str]:
        """Every process's name, in mesh order: the supervisor, the world server (with ``world``), the robots."""
        return ["supervisor", *(["world"] if self.opts.world else []), *(f"robot-{i}" for i in range(self.k))]

    @property
    def zenoh_mode(self) -> str:
        """The Zenoh mode of every process: peers of a mesh, or (``--zenoh-connect``) a router's clients."""
        return (self.opts.zenoh_mode or "client") if self.opts.zenoh_connect else "peer"

    def links(self, index: int) -> Links:
        """The endpoints process ``index`` (in mesh order) listens on and connects to."""
        if self.opts.zenoh_connect:
            return Links(listen=(), connect=tuple(self.opts.zenoh_connect))
        assert self.ports is not None
        opts = mesh(self.ports, self.opts.hosts)[index]  # one link per pair of processes

        def link(ep: str) -> str:  # the same mesh, each link a TLS link
            return "tls/" + ep.partition("/")[2] if self.tls else ep

        return Links(listen=tuple(map(link, opts.listen)), connect=tuple(map(link, opts.connect)))

    def network(self) -> RunNetwork:
        """How the started processes meet, as run.json records it (what :meth:`_zenoh_args` gave each one)."""
        started = [(i, n) for i, n in enumerate(self.process_names()) if n in self.procs]
        return RunNetwork(mode=self.zenoh_mode, links={n: self.links(i) for i, n in started})

    def _zenoh_args(self, index: int) -> list[str]:
        tls = ["--zenoh-tls-dir", self.tls.dir, "--zenoh-tls-name", self.process_names()[index]] if self.tls else []
        links = self.links(index)
        args = ["--zenoh-mode", self.zenoh_mode]
        if links.listen:
            args += ["--zenoh-listen", ",".join(links.listen)]
        if links.connect:
            args += ["--zenoh-connect", ",".join(links.connect)]
        return args + tls

    def supervisor_cmd(self) -> list[str]:
        """The command line of the supervisor process."""
        o = self.opts
        cmd = [sys.executable, "-m", "swarmrt", "supervise", "--spec", self.spec_path, "--robots", str(self.k)]
        cmd += ["--swarm", self.swarm, "--key-file", str(self.key_file), "--run-dir", str(self.run_dir)]
        stall = o.stall_s if o.stall_s is not None else (60.0 if o.world else 10.0)
        cmd += ["--window-ms", str(o.window_ms), "--hold-ms", str(o.hold_ms), "--stall-s", str(stall)]
        if o.quiet:
            cmd.append("--quiet")
        return cmd + self._zenoh_args(0)

    @property
    def first_robot(self) -> int:
        """The robots' first index in the mesh: after the supervisor (and the world server)."""
        return 2 if self.opts.world else 1

    def world_cmd(self) -> list[str]:
        """The command line of the pymunk world server process."""
        o = self.opts
        cmd = [sys.executable, "-m", "world", "--robots", str(self.k), "--substrate", self.profile.substrate]
        cmd += ["--seed", str(o.seed), "--swarm", self.swarm, "--key-file", str(self.key_file)]
        cmd += ["--run-dir", str(self.run_dir)]
        if o.record_video:
            cmd += ["--record-video", str(Path(o.record_video).resolve())]
        return cmd + self._zenoh_args(1)

    def robot_cmd(self, robot: int) -> list[str]:
        """The command line of robot ``robot``'s process."""
        o = self.opts
        cmd = [sys.executable, "-m", "robots", "--id", str(robot), "--spec", self.spec_path, "--robots", str(self.k)]
        cmd += ["--substrate", o.substrate, "--seed", str(o.seed), "--swarm", self.swarm]
        cmd += ["--key-file", str(self.key_file), "--run-dir", str(self.run_dir), "--variant", o.variant]
        cmd += ["--start-at", str(self.start_at_ns), "--await-supervisor", str(o.await_supervisor_s)]
        for s in o.sub:
            cmd += ["--sub", s]
        for e in o.env:
            cmd += ["--env", e]
        if o.world:
            cmd.append("--world")
        return cmd + self._zenoh_args(robot + self.first_robot)

    def _index(self, name: str) -> int:
        if name == "supervisor":
            return 0
        if name == "world":
            return 1
        return int(name.split("-")[1]) + self.first_robot

    def _spawn(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        if self.opts.wrap:
            cmd = [*self.opts.wrap[self._index(name)], *cmd]  # e.g. ip netns exec NS: it execs, the pid stays
        logf = open(self.run_dir / f"{name}.log", "ab")  # noqa: SIM115 - closed in stop()
        self.logs.append(logf)
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        p = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.procs[name] = p
        return p

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        """Start every process (supervisor, world server if any, robots) and write ``run.json``."""
        if self.ports is None and not self.opts.zenoh_connect:
            self.ports = free_tcp_ports(self.k + self.first_robot)
        # a process takes about 0.35 CPU-s to start (interpreter, imports, Zenoh session): on 2 cores, ~0.2 s each
        delay = self.opts.start_delay if self.opts.start_delay is not None else 1.5 + 0.3 * self.k
        self.start_at_ns = time.time_ns() + int(delay * 1e9)
        self._spawn("supervisor", self.supervisor_cmd())
        if self.opts.world:
            self._spawn("world", self.world_cmd())
        for i in range(self.k):
            self._spawn(f"robot-{i}", self.robot_cmd(i))
        self.control_dir.mkdir(exist_ok=True)
        self._write_run_json()

    def _write_run_json(self, end: RunEnd | None = None) -> None:
        RunInfo(
            design=self.design,
            spec=self.spec_path,
            substrate=self.opts.substrate,
            robots=self.k,
            seed=self.opts.seed,
            swarm=self.swarm,
            start_at_ns=self.start_at_ns,
            ports=self.ports,
            network=self.network(),
            commands={n: cast(list[str], p.args) for n, p in self.procs.items()},  # as _spawn gave them
            pids={n: p.pid for n, p in self.procs.items()},
            launcher_pid=os.getpid(),
            control=str(self.control_dir),
            tls=self.tls,
            end=end,
        ).to_json(self.run_dir / "run.json")

    def wait_started(self, timeout: float = 30.0) -> None:
        """Until the FSMs' start time has passed (and no process died on the way)."""
        deadline = time.monotonic() + timeout
        while time.time_ns() < self.start_at_ns and time.monotonic() < deadline and not self.cancelled.is_set():
            self.check_alive()
            time.sleep(0.05)

    def check_alive(self) -> None:
        """Raise :class:`UsageError` with its log's tail if a process exited at start."""
        for name, p in self.procs.items():
            code = p.poll()
            if code is not None and name not in self.stopped_by:
                tail = self.log_tail(name)
                raise UsageError(f"{name} exited with code {code} at start; its log says: {tail}")

    def log_tail(self, name: str, lines: int = 5) -> str:
        """The last ``lines`` lines of process ``name``'s log, on one line."""
        try:
            text = (self.run_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return "(no log)"
        return " | ".join(text[-lines:]) or "(empty log)"

    def _robot_proc(self, robot: int) -> subprocess.Popen[bytes]:
        if not isinstance(robot, int) or isinstance(robot, bool) or not 0 <= robot < self.k:
            raise UsageError(f"robot {robot!r}: not a robot of this swarm (ids 0..{self.k - 1})")
        return self.procs[f"robot-{robot}"]

    def _note(self, action: str, robot: int, outcome: str) -> str:
        self.process_faults.append(
            {
                "t_s": round((time.time_ns() - self.start_at_ns) / 1e9, 3),
                "action": action,
                "robot": robot,
                "outcome": outcome,
            }
        )
        return outcome

    def kill(self, robot: int, sig: int = signal.SIGKILL) -> str:
        """Kill robot ``robot`` (SIGKILL: a crash) and reap it."""
        name = f"robot-{robot}"
        p = self._robot_proc(robot)
        if p.poll() is not None:
            return self._note("kill", robot, f"{name} was not running (exit code {p.returncode})")
        os.kill(p.pid, sig)
        if name in self.frozen and sig not in (signal.SIGKILL, signal.SIGCONT):
            os.kill(p.pid, signal.SIGCONT)  # a stopped process handles no other signal
        self.frozen.discard(name)
        p.wait(timeout=10)
        self.stopped_by[name] = signal.Signals(sig).name
        return self._note("kill", robot, f"{name} (pid {p.pid}) killed with {signal.Signals(sig).name}")

    def _signal(self, robot: int, action: str, sig: signal.Signals, done: str) -> str:
        name = f"robot-{robot}"
        p = self._robot_proc(robot)
        if p.poll() is not None:
            return self._note(action, robot, f"{name} is not running")
        os.kill(p.pid, sig)
        (self.frozen.add if sig is signal.SIGSTOP else self.frozen.discard)(name)
        return self._note(action, robot, f"{name} (pid {p.pid}) {done} ({sig.name})")

    def freeze(self, robot: int) -> str:
        """SIGSTOP: the robot hangs (its links stay open until their lease ends)."""
        return self._signal(robot, "stop", signal.SIGSTOP, "stopped")

    def thaw(self, robot: int) -> str:
        """SIGCONT: a frozen robot goes on."""
        return self._signal(robot, "cont", signal.SIGCONT, "continued")

    def restart(self, robot: int, *, force: bool = False) -> str:
        """Start robot ``robot`` again from its durable record; ``force`` kills a running one first."""
        name = f"robot-{robot}"
        old = self._robot_proc(robot)
        if old.poll() is None:
            if not force:
                raise UsageError(f"{name} (pid {old.pid}) is still running")
            self.kill(robot)
        self.stopped_by.pop(name, None)
        p = self._spawn(name, self.robot_cmd(robot))
        self._write_run_json()
        return self._note("restart", robot, f"{name} restarted (pid {p.pid})")

    def process_fault(self, action: str, robot: int) -> str:
        """One of kill, stop, cont, restart on robot ``robot``; returns what was done."""
        if action == "kill":
            return self.kill(robot)
        if action == "stop":
            return self.freeze(robot)
        if action == "cont":
            return self.thaw(robot)
        if action == "restart":
            return self.restart(robot, force=True)
        raise UsageError(f"unknown process fault {action!r} (known: kill, stop, cont, restart)")

    def serve_control(self) -> None:
        """Carry out the process-fault requests in ``control/`` (see the module docstring)."""
        if not self.control_dir.is_dir():
            return
        for req in sorted(self.control_dir.glob("*.request.json"))[:16]:
            done = req.with_name(req.name.replace(".request.json", ".done.json"))
            try:
                obj = json.loads(req.read_text())
                action, robot = obj["action"], obj["robot"]
                outcome: dict[str, Any] = {"ok": True, "text": self.process_fault(str(action), robot)}
            except (ValueError, KeyError, TypeError) as e:
                outcome = {"ok": False, "text": f"{req.name}: not a process-fault request ({e})"}
            except (UsageError, OSError, subprocess.SubprocessError) as e:
                outcome = {"ok": False, "text": str(e)}
            tmp = done.with_suffix(".tmp")
            tmp.write_text(json.dumps(outcome))
            os.replace(tmp, done)
            req.unlink(missing_ok=True)

    def note_exits(self) -> None:
        """Record robots that ended on their own (or by someone else's signal) while the swarm runs."""
        for name, p in self.procs.items():
            code = p.poll()
            if code is None or name in self.stopped_by:
                continue
            if name in ("supervisor", "world"):
                raise UsageError(f"{name} exited with code {code}; its log says: {self.log_tail(name)}")
            how = signal.Signals(-code).name if code < 0 and -code in signal.valid_signals() else f"exit code {code}"
            self.stopped_by[name] = how
            t_s = round((time.time_ns() - self.start_at_ns) / 1e9, 3)
            exit_: dict[str, Any] = {"t_s": t_s, "name": name, "how": how}
            if code > 0:  # it gave up by itself (e.g. a damaged durable record): its last line says why
                exit_["said"] = self.log_tail(name, lines=1)
            self.exits.append(exit_)

    def stop(self) -> None:
        """Robots first (all at once, escalating), then the supervisor."""
        robots = [(n, p) for n, p in self.procs.items() if n not in ("supervisor", "world")]
        for n in sorted(self.frozen):  # a stopped process would sit out SIGINT and SIGTERM
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.procs[n].pid, signal.SIGCONT)
        self.frozen.clear()
        interrupted: set[str] = set()
        for n, p in robots:
            if p.poll() is None and n not in self.stopped_by:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGINT)
                    interrupted.add(n)
        for n, p in robots:
            if n not in self.stopped_by:
                self.stopped_by[n] = stop_process(p, sent=signal.SIGINT if n in interrupted else None)
        world = self.procs.get("world")
        if world is not None and "world" not in self.stopped_by:
            self.stopped_by["world"] = stop_process(world, grace=5.0)
        sup = self.procs.get("supervisor")
        if sup is not None and "supervisor" not in self.stopped_by:
            time.sleep(self.opts.window_ms / 1000 + 0.2)  # let the last transitions reach it
            self.stopped_by["supervisor"] = stop_process(sup, grace=10.0)
        for f in self.logs:
            f.close()
        self.logs.clear()

    def cancel(self, reason: str = "cancelled") -> None:
        """Make :meth:`run` stop the swarm now (thread-safe; a signal handler may call it); the first reason stays."""
        if not self.ended_by:
            self.ended_by = reason
        self.cancelled.set()

    def run(self) -> dict[str, Any]:
        """Start, run for the duration (or until :meth:`cancel` / Ctrl-C), stop, and summarise.

        Returns the summary in ``summary.json``'s layout; :attr:`result` holds it typed.

        The processes are stopped and the summary written (:meth:`finish`) on every way out,
        an exception included (which then propagates).
        """
        failure: BaseException | None = None
        try:
            self.start()
            self.wait_started()
            deadline = time.monotonic() + self.opts.duration
            while time.monotonic() < deadline and not self.cancelled.is_set():
                self.note_exits()
                self.serve_control()
                self.cancelled.wait(min(0.2, max(0.0, deadline - time.monotonic())))
        except KeyboardInterrupt:
            self.cancel("SIGINT")
        except BaseException as e:
            failure = e
            raise
        finally:
            try:
                self.stop()
            finally:
                summary = self.finish(failure)
        return summary

    def finish(self, failure: BaseException | None = None) -> dict[str, Any]:
        """After :meth:`stop`: write ``summary.json`` and ``run.json``'s end, return the summary (also :attr:`result`).

        A run that ended early (cancelled, a signal, ``failure``) is ``interrupted`` and
        summarised from whatever the supervisor reported (nothing, if it wrote no report);
        a run that went its whole duration without the supervisor's report raises, as before.
        """
        if failure is not None and not self.ended_by:
            self.ended_by = f"error: {failure}" if str(failure) else f"error: {type(failure).__name__}"
        self.interrupted |= self.cancelled.is_set() or failure is not None
        if not self.ended_by:
            self.ended_by = "duration"
        recovered = self.recover_recordings()
        try:
            summary = self.run_summary()
            missing = ""
        except UsageError as e:
            missing = str(e)
            summary = dataclasses.replace(self.run_summary(require_report=False), report_error=missing)
        summary = dataclasses.replace(summary, ended_by=self.ended_by, recovered_recordings=recovered)
        path = self.run_dir / "summary.json"
        summary.to_json(path)
        self.result = summary
        self._write_run_json(RunEnd(self.ended_by, self.interrupted, str(path), dict(self.stopped_by)))
        if missing and not self.interrupted:
            raise UsageError(missing)
        return summary.to_dict()

    def recover_recordings(self) -> list[str]:
        """Finish the MCAP file of every process that died (:mod:`swarmrt.runtime.recover`), one line each.

        A process killed with SIGKILL (``swarmrt inject kill``, a crash) leaves a recording without its
        summary and footer, which the stock MCAP readers and Foxglove refuse; after the run every such
        file is rewritten whole, its original kept beside it.  A file that cannot be finished is named
        with the reason, and the run's report goes on.
        """
        from swarmrt.runtime.recover import recover

        out: list[str] = []
        for path in sorted(self.run_dir.glob("*.mcap")):
            try:
                r = recover(path)
            except UsageError as e:
                out.append(f"{path.name}: not finished: {e}")
                continue
            if not r.finished:
                out.append(r.describe())
        return out

    # ------------------------------------------------------------------ the report

    def run_summary(self, *, require_report: bool = True) -> RunSummary:
        """The run's summary: the supervisor's report with the robots' and world's numbers (:func:`read_run_files`).

        Without the supervisor's report, raise :class:`UsageError` if ``require_report``, else count from zeros.
        """
        files = read_run_files(
            self.run_dir,
            world=self.opts.world,
            start_at_ns=self.start_at_ns,
            log_tail=self.log_tail,
            require_report=require_report,
        )
        return RunSummary(
            design=self.design,
            substrate=self.opts.substrate,
            robots=self.k,
            seed=self.opts.seed,
            duration_s=self.opts.duration,
            counts=files.counts,
            messages_sent=files.messages_sent,
            messages_rejected=files.messages_rejected,
            robot_stats=files.robot_stats,
            run_dir=str(self.run_dir),
            report=files.report,
            recordings=files.recordings,
            stopped_by=dict(self.stopped_by),
            exits=list(self.exits),
            process_faults=list(self.process_faults),
            interrupted=self.interrupted,
            ended_by=self.ended_by,
            tls=self.tls.to_dict() if self.tls else None,
            world=files.world,
            video=str(Path(self.opts.record_video).resolve()) if self.opts.record_video else None,
        )

    def summary(self, *, require_report: bool = True) -> dict[str, Any]:
        """:meth:`run_summary` in ``summary.json``'s layout (:meth:`RunSummary.to_dict`)."""
        return self.run_summary(require_report=require_report).to_dict()


@contextlib.contextmanager
def signals_cancel(swarm: Swarm) -> Iterator[None]:
    """While inside, SIGINT, SIGTERM and SIGHUP cancel ``swarm`` (by name) instead of ending the process.

    So :meth:`Swarm.run` goes on to stop every process and write the summary.  A signal that
    comes while the swarm stops changes nothing: stopping is bounded already (SIGKILL after the
    grace periods).  For the main thread only (Python delivers signals there).
    """

    def on_signal(signum: int, _frame: object) -> None:
        swarm.cancel(signal.Signals(signum).name)

    old = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
