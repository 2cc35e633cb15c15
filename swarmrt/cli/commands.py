"""The ``swarmrt`` command line: one program, one subcommand per job.

Exit codes: 0 when every verdict is clean, 1 when a verdict fails, 2 on bad
input (a :class:`SwarmError`, printed as one line, never a traceback).

This module parses the flags and dispatches; the handlers live by subcommand group:
``_verify`` (``check``, ``repair``, ``csp``) and ``_swarm`` (``paper``, ``up``, ``snapshot``,
``recover``, ``conform``).  The :data:`PROCESSES` are programs with parsers of their own.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

from swarmrt.cli._swarm import cmd_conform, cmd_paper, cmd_recover, cmd_snapshot, cmd_up
from swarmrt.cli._verify import PROGRESS_S, cmd_check, cmd_csp, cmd_repair
from swarmrt.core import argtypes
from swarmrt.core.errors import SwarmError
from swarmrt.core.spec import SpecWarning

__all__ = ["PROCESSES", "build_parser", "main"]

Handler = Callable[[argparse.Namespace], int]

# Subcommands that are whole programs with their own parsers (and the processes `swarmrt up` and compose start).
PROCESSES = {
    "supervise": ("swarmrt.runtime.supervisor", "main"),
    "router": ("swarmrt.runtime.router", "main"),
    "certs": ("swarmrt.runtime.certs", "main"),
    "dash": ("swarmrt.ops.dash", "main"),
    "inject": ("swarmrt.ops.inject", "main"),
    "scenario": ("swarmrt.ops.scenario_runner", "main"),
    "fuzz": ("swarmrt.sim.fuzz_runner", "main"),
    "campaign": ("swarmrt.lab.campaign_runner", "main"),
}


# The value types of this program's flags (shared with every other program: see swarmrt.core.argtypes).
_count = argtypes.count()
_seconds = argtypes.seconds()
_positive = argtypes.positive()
_robots = argtypes.robots
MAX_JOBS = 256  # worker processes: far more than the cores of any machine this runs on


def _variants() -> tuple[str, ...]:
    """The consensus variants' names, for ``--variant``."""
    from swarmrt.core.consensus import Variant

    return tuple(v.value for v in Variant)


def _add_up_flags(p: argparse.ArgumentParser) -> None:
    """The flags of one swarm's run (``swarmrt up``)."""
    p.add_argument("--substrate", default="physical", help="simulation, physical (default), or a profile file")
    p.add_argument("--duration", type=_seconds, default=20.0, help="seconds the swarm runs (default 20)")
    p.add_argument("--seed", type=argtypes.seed, default=1, help="seeds every random choice of the run (default 1)")
    p.add_argument("--sub", action="append", default=[], metavar="KEY=VALUE", help="override a substrate setting")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="override the environment")
    p.add_argument(
        "--variant",
        default="correct",
        choices=_variants(),
        help="consensus variant (a deliberately broken one, to see it caught)",
    )
    p.add_argument("--swarm", type=argtypes.swarm_name, help="swarm id (default: derived from design, substrate, seed)")
    p.add_argument(
        "--run-dir",
        type=argtypes.output_dir,
        help="where logs, recordings and the report go (default runs/<stamp>-<swarm>)",
    )
    p.add_argument("--window-ms", type=argtypes.milliseconds(), default=5.0, help="the supervisor's HLC reorder window")
    p.add_argument(
        "--hold-ms",
        type=argtypes.milliseconds(),
        default=2000.0,
        help="the supervisor waits for every live robot's stream (its CLOCK pulses) this long at most (0: not)",
    )
    p.add_argument(
        "--stall-s",
        type=argtypes.seconds(strict=True),
        help="the supervisor's stall threshold (default 10 s; 60 s with --world)",
    )
    p.add_argument("--world", action="store_true", help="run the pymunk world server: the whole mission")
    p.add_argument("--record-video", metavar="FILE.mp4", help="with --world: an MP4 of the arena from above")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), help="multi-host: mode towards the router")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT", help="multi-host: a zenohd router endpoint")
    p.add_argument(
        "--tls-dir",
        metavar="DIR",
        help="mutual TLS on every link, with the CA and per-process certificates of `swarmrt certs --out DIR "
        "--hosts supervisor,robot-0,...` (default: plain TCP, authenticated but readable)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand that :func:`main` parses itself (not the :data:`PROCESSES`)."""
    from swarmrt.verify.asyncsem import DETECTORS
    from swarmrt.verify.certify import DEFAULT_MAX_STATES

    parser = argtypes.Parser(prog="swarmrt", description="Correct-by-design robot swarms.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("check", help="explore the k-robot meta-state graph and report the verdicts")
    p.add_argument("spec", help="the spec (YAML)")
    p.add_argument("--robots", "-k", type=_robots, help="number of robots (default: the spec's)")
    p.add_argument("--semantics", choices=("csp", "async"), default="csp", help="csp (default) or async")
    p.add_argument(
        "--symmetry",
        choices=("on", "off"),
        default="on",
        help="csp: counter abstraction; async: rotation of the ring (default on)",
    )
    p.add_argument(
        "--wide",
        action="store_true",
        help="print every counterexample as a table of one column per robot, however many robots move "
        "(more than 8 are told as a list of steps)",
    )
    p.add_argument(
        "--max-memory",
        type=argtypes.gigabytes(),
        metavar="GB",
        help="csp: stop the search, with no verdict, once it holds more than GB "
        "(default: 80%% of the memory the machine can give)",
    )
    p.add_argument("--cutoff", action="store_true", help="csp: also settle the verdicts for every k where possible")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--progress",
        type=_seconds,
        metavar="S",
        help=f"a progress line on stderr every S seconds while the search runs (default {PROGRESS_S:g}, "
        "on a terminal or off one; a search that ends sooner prints none; 0: none)",
    )
    net = p.add_argument_group("async semantics")
    net.add_argument("--loss", action="store_true", help="any message may be lost")
    net.add_argument("--dup", action="store_true", help="any message may be delivered twice")
    net.add_argument("--reorder", action="store_true", help="messages of a link may overtake each other")
    net.add_argument(
        "--pool",
        action="store_true",
        help="loss, dup and reorder as unbounded message pools: a smaller graph, safety verdicts only",
    )
    net.add_argument(
        "--no-covering",
        action="store_true",
        help="with --pool: store every state (no closures, no covering: see swarmrt.verify.covering)",
    )
    net.add_argument(
        "--no-fold",
        action="store_true",
        help="with --pool: keep each robot's place on its invisible local cycles (see verify.asyncsem.LocalCycles)",
    )
    net.add_argument("--crash", type=_count, metavar="N", help="up to N crashes, each followed by a restart")
    net.add_argument(
        "--detector",
        choices=DETECTORS,
        help="with --pool: every robot sees a crash or restart at once (perfect, the default), "
        "or each notices it when it likes (late: more runs, more states)",
    )
    net.add_argument(
        "--partition",
        type=_count,
        nargs="?",
        const=1,
        metavar="N",
        help="up to N network partitions (default 1), each healing",
    )
    net.add_argument("--channel-bound", type=_positive, metavar="B", help="messages per link (default 2)")
    net.add_argument("--rounds", type=_count, metavar="R", help="consensus rounds a run may start (default 2; 0 = any)")
    net.add_argument("--max-lag", type=_positive, metavar="L", help="rounds live robots may be apart (default 2)")
    net.add_argument(
        "--max-states", type=_positive, metavar="N", help="stop expanding after N states (a bounded search)"
    )
    net.add_argument(
        "--jobs",
        "-j",
        type=argtypes.positive(MAX_JOBS),
        metavar="N",
        help="with --pool and --crash: one search per way of sharing out the crashes among the robots, "
        "N at a time on a local Dask cluster of N worker processes (see swarmrt.verify.shares; "
        "--max-states then bounds each)",
    )
    net.add_argument(
        "--cluster",
        type=argtypes.scheduler_address,
        metavar="tcp://HOST:PORT",
        help="as --jobs, but on the workers of a running Dask scheduler (`dask scheduler`, `dask worker ADDRESS`)",
    )
    net.add_argument(
        "--variant",
        default="correct",
        choices=_variants(),
        help="run a deliberately broken consensus protocol, to see it caught",
    )
    p.set_defaults(handler=cmd_check)

    p = sub.add_parser("repair", help="find the racing event and insert consensus (Alg. 1 and 2)")
    p.add_argument("spec")
    p.add_argument("-o", "--output", required=True, metavar="OUT.yaml")
    p.add_argument("--robots", "-k", type=_robots, default=6, help="check k = 2..K under csp (default 6)")
    p.add_argument(
        "--max-states",
        type=_positive,
        default=DEFAULT_MAX_STATES,
        metavar="N",
        help=f"the state budget of the bounded async search at k=3 (default {DEFAULT_MAX_STATES:,}: about 20 s)",
    )
    p.add_argument("--quick", action="store_true", help="skip the async checks (the real consensus code under faults)")
    p.add_argument(
        "--progress",
        type=_seconds,
        metavar="S",
        help="a progress line on stderr every S seconds of each search that verifies the repair "
        f"(default {PROGRESS_S:g}, on a terminal or off one; 0: none)",
    )
    p.set_defaults(handler=cmd_repair)

    p = sub.add_parser("csp", help="print the robot process as CSP; export CSPm and Promela")
    p.add_argument("spec")
    p.add_argument("--robots", "-k", type=_robots)
    p.add_argument("--cspm", metavar="FILE", help="write a CSPm script for FDR4")
    p.add_argument("--promela", metavar="FILE", help="write a Promela model for SPIN")
    p.set_defaults(handler=cmd_csp)

    p = sub.add_parser("paper", help="run the paper's experiment end to end (the README's main job)")
    p.add_argument("--duration", type=argtypes.seconds(strict=True), default=20.0, help="seconds per run (default 20)")
    p.add_argument(
        "--seed",
        type=argtypes.seed,
        default=15,
        help="seed of every run (default 15: the race shows 0.87 s into the run)",
    )
    p.add_argument(
        "--campaign",
        type=_count,
        default=100,
        help="seeds per design x substrate in the simulator (100: enough to tell 40 %% from 15 %%)",
    )
    p.add_argument("--robots", "-k", type=_robots, default=3, help="robots per swarm (default 3, as in the paper)")
    p.add_argument("--skip-verify", action="store_true", help="only run the swarms")
    p.add_argument(
        "--world-trials",
        type=_count,
        help="seeds per design x substrate of the mission in the simulator's world (default 4; 0: skip)",
    )
    p.add_argument(
        "--full",
        action="store_true",
        help="the full world campaign: seeds enough per design x substrate for +-5-point intervals up to 10 %%",
    )
    p.add_argument(
        "--jobs",
        type=argtypes.positive(256),
        help="worker processes of the world trials in the simulator (default: this machine's cores)",
    )
    p.add_argument(
        "--world-duration",
        type=_seconds,
        default=90.0,
        help="seconds per mission in the world (default 90: an episode takes 30-50 s on 2 busy cores; 0: skip)",
    )
    p.set_defaults(handler=cmd_paper)

    p = sub.add_parser("up", help="run a swarm: a supervisor and K robot processes over Zenoh on loopback")
    p.add_argument("--spec", required=True, help="the robot FSM (YAML)")
    p.add_argument("--robots", "-k", type=_robots, help="number of robots (default: the spec's)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _add_up_flags(p)
    p.set_defaults(handler=cmd_up)

    sub.add_parser("supervise", help="the live supervisor process (started by `swarmrt up`; see its --help)")
    sub.add_parser("router", help="a Zenoh router, for swarms across machines (see its --help)")
    sub.add_parser("certs", help="a CA and a TLS certificate per host, for tls/ endpoints (see its --help)")
    sub.add_parser("dash", help="the live terminal dashboard of a running swarm (see its --help)")
    sub.add_parser("inject", help="inject a fault into a running swarm (see its --help)")
    sub.add_parser("scenario", help="run a swarm under a fault scenario file (see its --help)")
    sub.add_parser("fuzz", help="nemesis fuzzing in the deterministic simulator (see its --help)")
    sub.add_parser("campaign", help="seeded trials per design x substrate: Table I and the incidence (see its --help)")

    p = sub.add_parser(
        "recover", help="finish the MCAP recordings of processes that died, so that every MCAP tool opens them"
    )
    p.add_argument("paths", nargs="+", metavar="RUN_DIR|FILE.mcap", help="a run directory (its *.mcap) or files")
    p.set_defaults(handler=cmd_recover)

    p = sub.add_parser(
        "conform", help="check a finished run's recorded traces against the model: each robot's and how they fit"
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="the run directory (its robot-N*.mcap recordings)")
    p.set_defaults(handler=cmd_conform)

    p = sub.add_parser(
        "snapshot", help="write a PNG of a freshly seeded arena, seen from above, with a legend and a scale bar"
    )
    p.add_argument("output", nargs="?", default="arena.png", metavar="FILE.png")
    p.add_argument("--robots", "-k", type=_robots, default=3)
    p.add_argument("--seed", type=argtypes.seed, default=1)
    p.add_argument("--substrate", choices=("simulation", "physical"), default="simulation")
    p.set_defaults(handler=cmd_snapshot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``swarmrt`` on ``argv`` (default: the process's arguments) and return its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PROCESSES:  # programs with their own parser: see `swarmrt NAME --help`
        import importlib

        module, function = PROCESSES[argv[0]]
        program: Callable[[list[str]], int] = getattr(importlib.import_module(module), function)
        try:
            return program(argv[1:])
        except SystemExit as exc:  # a usage error (2) or --help (0): main(argv) returns the code, as documented
            return argtypes.exit_code(exc)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return argtypes.exit_code(exc)
    handler: Handler = args.handler
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SpecWarning)
        try:
            code = handler(args)
        except SwarmError as exc:
            _flush(caught)
            print(f"swarmrt: error: {argtypes.one_line(exc)}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 1
    _flush(caught)
    return code


def _flush(caught: list[warnings.WarningMessage]) -> None:
    """Print the spec warnings caught while a subcommand ran."""
    for w in caught:
        print(f"swarmrt: warning: {w.message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
