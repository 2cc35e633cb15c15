"""``swarmrt dash``: a live terminal dashboard of a running swarm (the adapter around :mod:`swarmrt.ops.dashboard`).

    swarmrt dash --run-dir DIR                       # a run of ``swarmrt up``: its run.json and swarm.key
    swarmrt dash --swarm ID --key-file KEY --spec SPEC [--robots K] [--zenoh-...]
    swarmrt dash --run-dir DIR --once [--wait S]     # one frame to stdout after S seconds, then exit
    swarmrt dash --replay RUN_DIR [--speed X]        # a finished run, from its recordings (--once: its end)

It joins the swarm's Zenoh network as one more peer (by default it connects to
every endpoint the run's processes listen on or, when they are a router's clients,
joins as a client of that router, as run.json's network record names them; ``--zenoh-*`` flags or
``SWARMRT_ZENOH_*`` choose otherwise), subscribes to ``robot/*/state``,
``robot/*/alive``, the robots' heartbeats ``robot/*/stats`` (counters, the link
matrix, the faults in force), ``verdict``, the operator's fault commands on
``fault/net``, ``world/state`` and the protocol messages (``bcast``, ``msg/*``),
opens and checks every frame with the swarm key (a frame that fails is counted
as rejected), and redraws about four times a second, fitted to the terminal's
height.  A robot shows alive only while its liveliness token is there and sealed
frames from it keep arriving (``--presence-timeout``, :mod:`swarmrt.runtime.presence`);
tokens on malformed keys are counted (``bad keys``), and an input whose handling
raises is counted (``errors``) without ending the dashboard.  Keys (``?`` shows them): ``q``
quits, ``p`` pauses the picture (the model keeps up underneath), a digit selects a
robot, whose detail then takes the arena's place and whose lanes and events alone are
drawn (the same digit again deselects it), ``f`` filters the event log, the arrows (or
``hjkl``) scroll it and move the timeline, ``G`` follows the newest again.

``--replay RUN_DIR`` plays a finished run of ``swarmrt up`` from its MCAP recordings
(:mod:`swarmrt.ops.dashboard._replay`) into the same model and the same view, ``--speed``
seconds of the run per second (``+`` and ``-`` change it, ``p`` pauses the playback); at
the recordings' end the run shows ENDED.  With ``--once`` it prints the run's last frame.
No Zenoh is joined and no key is needed.  Ctrl-C exits cleanly; errors are one line on
stderr, exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import queue
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from rich.console import Console
from rich.live import Live

from swarmrt.core import argtypes
from swarmrt.core.consensus import Kind
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import keys
from swarmrt.ops.dashboard import Model, View, decode, render
from swarmrt.ops.dashboard._replay import Player, Recording, Replay, load_run, read_run_json
from swarmrt.runtime.presence import Change, PresenceTracker
from swarmrt.runtime.run_info import RunInfo
from swarmrt.runtime.zenoh_transport import (
    ZenohOptions,
    ZenohTransport,
    add_cli_flags,
    options_from_args,
    tls_dir_options,
)
from swarmrt.wire import Opener, Rejected, load_key
from world.protocol import WorldOpener, WorldRejected, wkeys
from world.scene import WorldConfig

__all__ = ["Target", "main", "parser", "resolve"]

REFRESH_HZ = 4.0
PRESENCE_TIMEOUT_S = 3.0

Item = tuple[str, Any, float]  # (what, payload, arrival time in wall seconds)


MAX_WIDTH = 10_000  # columns of a rendered frame
MAX_SPEED = 1e6  # a replay's speed at most


def _speed(value: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError("expected a speed > 0 (1: real time)") from None
    if not 0 < x <= MAX_SPEED:
        raise argparse.ArgumentTypeError(f"expected a speed > 0 and at most {MAX_SPEED:g} (1: real time)")
    return x


def parser() -> argparse.ArgumentParser:
    """The command line of ``swarmrt dash``."""
    p = argtypes.Parser(prog="swarmrt dash", description="A live terminal dashboard of a running swarm.")
    p.add_argument("--run-dir", metavar="DIR", help="a run directory of `swarmrt up` (run.json, swarm.key)")
    p.add_argument("--swarm", type=argtypes.swarm_name, metavar="ID", help="the swarm id (default: the run's)")
    p.add_argument("--key-file", metavar="KEY", help="the swarm key (hex); default: the run's, else $SWARMRT_KEY")
    p.add_argument("--spec", metavar="SPEC", help="the design (default: the run's)")
    p.add_argument(
        "--robots", type=argtypes.robots, metavar="K", help="swarm size (default: the run's, else the spec's)"
    )
    p.add_argument(
        "--replay", metavar="RUN_DIR", help="play a finished run of `swarmrt up` from its recordings (no Zenoh)"
    )
    p.add_argument(
        "--speed",
        type=argtypes.typed("number", _speed),
        default=1.0,
        metavar="X",
        help="with --replay: seconds of the run per second (default 1)",
    )
    p.add_argument("--once", action="store_true", help="render one frame to stdout after --wait seconds and exit")
    p.add_argument(
        "--wait", type=argtypes.seconds(), default=2.0, metavar="S", help="with --once: listen this long first"
    )
    p.add_argument(
        "--width",
        type=argtypes.positive(MAX_WIDTH),
        metavar="N",
        help="with --once: the frame's width (default: the terminal's)",
    )
    p.add_argument(
        "--presence-timeout",
        type=argtypes.seconds(),
        default=PRESENCE_TIMEOUT_S,
        metavar="S",
        help="a robot whose sealed frames stop this long shows down even if a liveliness token for it remains",
    )
    add_cli_flags(p)
    return p


@dataclass(frozen=True)
class Target:
    """What to watch and how to reach it."""

    swarm: str  # the swarm id
    key: bytes  # the swarm key, which opens its frames
    spec_path: str  # the design the swarm runs
    robots: int | None  # the swarm's size (None: the spec's)
    zenoh: ZenohOptions  # how to join the swarm's Zenoh network
    presence_timeout_s: float = PRESENCE_TIMEOUT_S  # silence after which a robot shows down
    origin_s: float | None = None  # the run's start on the swarm's clock (run.json's start_at_ns), in seconds


def _run_endpoints(run: RunInfo, tls_name: str = "dash", where: str = "run.json") -> ZenohOptions:
    """How to join the run's processes, from run.json's network record (:meth:`RunNetwork.join`).

    A run over TLS (``run.json``'s ``tls``) is joined with certificate ``tls_name`` of its TLS directory.
    """
    mode, connect = run.network.join(where)
    tls = tls_dir_options(run.tls.dir, tls_name, f"{where}: the run is over TLS; its tls.dir") if run.tls else {}
    return ZenohOptions(mode=mode, connect=connect, **tls)


def resolve(args: argparse.Namespace, env: dict[str, str], tls_name: str = "dash") -> Target:
    """The swarm, key, spec and Zenoh options from the flags and the run directory (``tls_name``: whose cert)."""
    run: RunInfo | None = None
    key_file = args.key_file
    if args.run_dir:
        run_dir = Path(args.run_dir)
        run = read_run_json(run_dir, "--run-dir")
        if key_file is None:
            key_file = str(run_dir / "swarm.key")
    swarm = args.swarm or (run.swarm if run else None)
    if not isinstance(swarm, str) or not swarm:
        raise UsageError("no swarm id: give --run-dir DIR or --swarm ID")
    spec_path = args.spec or (run.spec if run else None)
    if not isinstance(spec_path, str) or not spec_path:
        raise UsageError("no design: give --spec SPEC (or --run-dir of a run that names it)")
    robots = args.robots if args.robots is not None else (run.robots if run else None)
    if robots is not None and (not isinstance(robots, int) or isinstance(robots, bool) or robots < 1):
        raise UsageError(f"--robots {robots!r}: expected an integer >= 1")
    timeout = getattr(args, "presence_timeout", PRESENCE_TIMEOUT_S)
    if not isinstance(timeout, (int, float)) or not 0 <= timeout < float("inf"):
        raise UsageError(f"--presence-timeout {timeout!r}: expected a number of seconds >= 0")
    key = load_key(key_file, env)
    names = ("mode", "connect", "listen", "lease_ms", "tls_root_ca", "tls_cert", "tls_key", "tls_mtls", "tls_dir")
    flags = any(getattr(args, f"zenoh_{n}", None) is not None for n in names)
    from_env = any(v.startswith("SWARMRT_ZENOH_") for v in env)
    if run is None or flags or from_env:
        opts = options_from_args(args, env, tls_name)
    else:
        opts = _run_endpoints(run, tls_name, str(Path(args.run_dir) / "run.json"))
    origin = run.start_at_ns / 1e9 if run and run.start_at_ns > 0 else None
    return Target(swarm, key, spec_path, robots, opts, float(timeout), origin)


class KeyReader:
    """Key presses from stdin on a thread (cbreak mode when stdin is a terminal), into ``sink`` (by :func:`decode`)."""

    def __init__(self, sink: Callable[[str], None]) -> None:
        self.sink = sink
        self.stop = threading.Event()
        self.fd: int | None = None
        self._saved: Any = None
        self._thread = threading.Thread(target=self._run, name="dash-keys", daemon=True)

    def start(self) -> None:
        """Start reading keys (nothing happens without a stdin); the terminal is put in cbreak mode."""
        try:
            fd = sys.stdin.fileno()
        except (OSError, ValueError, AttributeError):
            return  # no stdin: no keys
        self.fd = fd
        if os.isatty(fd):
            import termios
            import tty

            with contextlib.suppress(termios.error):
                self._saved = termios.tcgetattr(fd)
                tty.setcbreak(fd)
        self._thread.start()

    def _run(self) -> None:
        assert self.fd is not None
        while not self.stop.is_set():
            try:
                ready, _, _ = select.select([self.fd], [], [], 0.1)
                if not ready:
                    continue
                data = os.read(self.fd, 32)
            except (OSError, ValueError):
                return
            if not data:
                return  # end of input: keep running without keys
            for key in decode(data.decode(errors="ignore")):
                self.sink(key)

    def close(self) -> None:
        """Stop reading and give the terminal its settings back."""
        self.stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        if self._saved is not None and self.fd is not None:
            import termios

            with contextlib.suppress(termios.error):
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None


class Dash:
    """Zenoh in, a :class:`Model` in the middle, frames out; every input goes through one queue to one thread.

    ``target`` says which swarm to watch, with which key and design.
    """

    def __init__(self, target: Target) -> None:
        spec = load_spec(target.spec_path)
        self.k = target.robots or spec.robots
        self.target = target
        cfg = WorldConfig()
        self.model = Model(spec, self.k, swarm=target.swarm, half=cfg.half, goal=cfg.goal, origin=target.origin_s)
        self.opener = Opener(target.key, target.swarm, self.k, now_ns=time.time_ns)
        self.presence = PresenceTracker(self.k, target.presence_timeout_s, who="dash")
        self.world_opener = WorldOpener(target.key, target.swarm, self.k, now_ns=time.time_ns)
        self.inbox: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self.transport: ZenohTransport | None = None
        self.view = View()
        self.dirty = False  # redraw now (a key was pressed)
        self.quit = threading.Event()

    def put(self, what: str, payload: Any) -> None:
        """Queue an input (``what``: state, stats, verdict, fault, msg, world, alive or key), stamped now."""
        self.inbox.put((what, payload, time.time()))

    def connect(self) -> None:
        """Join the swarm's Zenoh network and subscribe to every key the dashboard reads."""
        t = ZenohTransport(self.target.swarm, self.target.zenoh)
        self.transport = t
        t.subscribe(keys.ALL_STATES, lambda key, payload: self.put("state", payload))
        t.subscribe(keys.ALL_STATS, lambda key, payload: self.put("stats", payload))
        t.subscribe(keys.VERDICT, lambda key, payload: self.put("verdict", payload))
        t.subscribe(keys.FAULT_NET, lambda key, payload: self.put("fault", payload))
        t.subscribe(keys.BCAST, lambda key, payload: self.put("msg", payload))
        t.subscribe(keys.ALL_MSG, lambda key, payload: self.put("msg", payload))
        t.subscribe(wkeys.STATE, lambda key, payload: self.put("world", payload))
        t.watch_presence(keys.ALL_ALIVE, lambda key, alive: self.put("alive", (key, alive)))

    def close(self) -> None:
        """Leave the Zenoh network."""
        if self.transport is not None:
            self.transport.close()

    def drain(self) -> None:
        """Apply every queued input to the model (on the caller's thread), then expire silent robots.

        An input whose handling raises is counted (``errors``), never the end of the dashboard.
        """
        while True:
            try:
                what, payload, now = self.inbox.get_nowait()
            except queue.Empty:
                break
            try:
                self.apply(what, payload, now)
            except Exception:
                self.model.errors += 1
        now = time.time()
        self._presence(self.presence.expire(now), now)

    def _presence(self, changes: list[Change], now: float) -> None:
        for c in changes:
            self.model.on_presence(c.robot, c.up, now)
        self.model.bad_keys = self.presence.counts["bad-key"]

    def apply(self, what: str, payload: Any, now: float) -> None:
        """Open one queued input, if sealed, and hand it to the model (a frame that fails counts as rejected)."""
        m = self.model
        if what == "key":
            self.on_key(str(payload))
        elif what == "alive":
            key, alive = payload
            self._presence(self.presence.token(key, bool(alive), now), now)
        elif what == "world":
            try:
                msg = self.world_opener.open(payload, wkeys.STATE)
            except WorldRejected:
                m.rejected += 1
                return
            m.on_world_state(msg.body, now)
        else:
            try:
                env = self.opener.open(payload)
            except Rejected:
                m.rejected += 1
                return
            if 0 <= env.sender < self.k:  # sealed by the swarm key: what makes a token count
                self._presence(self.presence.sealed(env.sender, env.epoch, now), now)
            if what == "state" and env.kind is Kind.TRANSITION:
                m.on_transition(env, now)
            elif what == "stats" and env.kind is Kind.STATS:
                m.on_stats(env, now)
            elif what == "fault" and env.kind is Kind.FAULT:
                m.on_fault_command(env, now)
            elif what == "verdict" and env.kind is Kind.VERDICT:
                m.on_verdict(env.body, now)
            elif what == "msg":
                m.on_message(env, now)

    def on_key(self, key: str) -> None:
        """A key press (a character, or a name from :func:`decode`): the view changes (:meth:`View.key`)."""
        self.dirty = True
        self.view = self.view.key(key, self.k)
        if self.view.quit:
            self.quit.set()

    def frame(self) -> Any:
        """The dashboard as it stands now, to print."""
        return render(self.model.snapshot(time.time()), self.view)

    def once(self, wait: float, width: int | None) -> None:
        """Listen for ``wait`` seconds, then print one frame ``width`` columns wide (None: the terminal's)."""
        deadline = time.monotonic() + max(0.0, wait)
        while time.monotonic() < deadline and not self.quit.is_set():
            self.drain()
            time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
        self.drain()
        Console(width=width).print(self.frame())

    def live(self) -> None:
        """Redraw the terminal about four times a second, fitted to its height, until a quit."""
        reader = KeyReader(lambda ch: self.put("key", ch))
        reader.start()
        console = Console()
        try:
            snap = self.model.snapshot(time.time())
            first = render(snap, height=console.size.height)
            with Live(first, console=console, auto_refresh=False, screen=True, redirect_stderr=False) as live:
                period = 1.0 / REFRESH_HZ
                next_at = 0.0
                while not self.quit.is_set():
                    self.drain()
                    now = time.monotonic()
                    if now >= next_at or self.dirty:
                        next_at = now + period
                        self.dirty = False
                        if not self.view.paused:  # paused: the same picture, the model keeps up underneath
                            snap = self.model.snapshot(time.time())
                        frame = render(snap, self.view, height=console.size.height)
                        live.update(frame, refresh=True)
                    self.quit.wait(0.02)
        finally:
            reader.close()


class ReplayDash:
    """A finished run's recordings, a :class:`Model`, frames out: the same view as :class:`Dash`, on a virtual clock.

    ``recording`` is the run (:func:`load_run`), played ``speed`` seconds of the run per second
    of ``clock`` (a monotonic clock, injected for tests).
    """

    def __init__(self, recording: Recording, speed: float, clock: Callable[[], float] = time.monotonic) -> None:
        spec = load_spec(recording.spec_path)
        self.k = recording.robots or spec.robots
        cfg = WorldConfig()
        self.model = Model(spec, self.k, swarm=recording.swarm, half=cfg.half, goal=cfg.goal, origin=recording.origin)
        self.replay = Replay(recording, self.model)
        self.player = Player(recording, speed, clock)
        self.view = View(speed=speed)
        self.keys: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.quit = threading.Event()

    def on_key(self, key: str) -> None:
        """A key press: the view changes, and with it the playback's speed and pause."""
        self.view = self.view.key(key, self.k)
        if self.view.speed is not None and self.view.speed != self.player.speed:
            self.player.set_speed(self.view.speed)
        self.player.set_paused(self.view.paused)
        if self.view.quit:
            self.quit.set()

    def mode(self) -> str:
        """The header's word on the replay: where it is, of how long, at what speed."""
        rec = self.replay.recording
        t0 = rec.origin if rec.origin is not None else rec.start
        where = "ended" if self.replay.done else f"{self.player.position() - t0:.1f}s"
        return f"REPLAY {where} of {rec.end - t0:.1f}s ×{self.player.speed:g}"

    def frame(self, height: int | None = None) -> Any:
        """Feed the model up to the player's position and draw it there."""
        pos = self.player.position()
        self.replay.feed(pos)
        return render(self.model.snapshot(pos), self.view, height=height, mode=self.mode())

    def once(self, width: int | None) -> None:
        """Play the whole run at once and print its last frame, ``width`` columns wide (None: the terminal's)."""
        end = self.replay.recording.end
        self.replay.feed(end)
        frame = render(self.model.snapshot(end), self.view, mode=self.mode())
        Console(width=width).print(frame)

    def live(self) -> None:
        """Play the run in the terminal, redrawn about four times a second, until a quit (the end stays shown)."""
        reader = KeyReader(self.keys.put)
        reader.start()
        console = Console()
        try:
            with Live(self.frame(console.size.height), console=console, auto_refresh=False, screen=True) as live:
                period = 1.0 / REFRESH_HZ
                next_at = 0.0
                while not self.quit.is_set():
                    dirty = False
                    while True:
                        try:
                            self.on_key(self.keys.get_nowait())
                        except queue.Empty:
                            break
                        dirty = True
                    now = time.monotonic()
                    if now >= next_at or dirty:
                        next_at = now + period
                        live.update(self.frame(console.size.height), refresh=True)
                    self.quit.wait(0.02)
        finally:
            reader.close()


@contextlib.contextmanager
def _sigint_sets(event: threading.Event) -> Iterator[None]:
    def handler(signum: int, frame: FrameType | None) -> None:
        event.set()

    try:
        old = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def main(argv: Sequence[str] | None = None) -> int:
    """``swarmrt dash``: 0 on a quit, 2 on an error (one line on stderr), 130 on an interrupt."""
    args = parser().parse_args(list(argv) if argv is not None else None)
    dash: Dash | None = None
    try:
        if args.replay is not None:
            player = ReplayDash(load_run(args.replay), args.speed)
            with _sigint_sets(player.quit):
                if args.once:
                    player.once(args.width)
                else:
                    player.live()
            return 0
        dash = Dash(resolve(args, dict(os.environ)))
        with _sigint_sets(dash.quit):
            dash.connect()
            if args.once:
                dash.once(args.wait, args.width)
            else:
                dash.live()
    except SwarmError as e:
        print(f"dash: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        if dash is not None:
            dash.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
