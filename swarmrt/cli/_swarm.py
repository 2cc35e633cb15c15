"""The subcommands that run swarms or read what runs left: ``paper``, ``up``, ``snapshot``, ``recover``, ``conform``.

Each handler takes the parsed flags (:func:`swarmrt.cli.commands.build_parser`), hands them to
the code that does the job, and returns its exit code.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

__all__ = ["cmd_conform", "cmd_paper", "cmd_recover", "cmd_snapshot", "cmd_up"]


def cmd_paper(args: argparse.Namespace) -> int:
    """``swarmrt paper``: the paper's experiment end to end (:func:`swarmrt.lab.paper.run`)."""
    from swarmrt.core.errors import UsageError
    from swarmrt.lab.paper import PaperOptions, run
    from swarmrt.lab.world_campaign import FULL_TRIALS, default_jobs

    if args.full and args.world_trials is not None:
        raise UsageError(
            f"paper: --world-trials {args.world_trials} with --full: --full runs {FULL_TRIALS} seeds a cell;"
            " --world-trials sizes the small campaign, without --full"
        )
    options = PaperOptions(
        duration=args.duration,
        seed=args.seed,
        campaign=args.campaign,
        robots=args.robots,
        skip_verify=args.skip_verify,
        world_trials=4 if args.world_trials is None else args.world_trials,
        world_duration=args.world_duration,
        full=args.full,
        jobs=args.jobs or default_jobs(),
    )
    return run(options)


def cmd_up(args: argparse.Namespace) -> int:
    """``swarmrt up``: run one swarm over Zenoh, print its summary; 1 if it was unsafe, 128 + a signal that ended it."""
    from swarmrt.runtime.judge import safety_violated
    from swarmrt.runtime.launch import Swarm, UpOptions, signals_cancel

    opts = UpOptions(
        spec=args.spec,
        robots=args.robots,
        substrate=args.substrate,
        duration=args.duration,
        seed=args.seed,
        swarm=args.swarm or "",
        run_dir=args.run_dir or "",
        sub=args.sub,
        env=args.env,
        variant=args.variant,
        zenoh_mode=args.zenoh_mode or "",
        zenoh_connect=args.zenoh_connect or [],
        window_ms=args.window_ms,
        hold_ms=args.hold_ms,
        stall_s=args.stall_s,
        world=args.world,
        record_video=args.record_video or "",
        tls_dir=args.tls_dir or "",
    )
    swarm = Swarm(opts)
    for line in swarm.warnings:
        print(f"swarmrt: warning: {line}", file=sys.stderr, flush=True)
    with signals_cancel(swarm):  # Ctrl-C, SIGTERM, SIGHUP: stop every process, write the summary, then exit
        summary = swarm.run()
    run = swarm.result
    assert run is not None  # run() has finished the swarm
    signum = _signal_number(run.ended_by)
    if run.interrupted:
        why = f"by {run.ended_by}" if signum else f"({run.ended_by})"
        print(
            f"interrupted {why}: the swarm was stopped early; its summary is in {swarm.run_dir / 'summary.json'}",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "robot_stats"}, indent=2))
    else:
        print(f"{run.design} on {run.substrate}: {run.robots} robots, seed {run.seed}")
        for key in ("rounds_completed", "illegal_meta_states", "consensus_disagreements", "stalls", "crashes"):
            print(f"  {key.replace('_', ' '):<24} {getattr(run.counts, key)}")
        print(f"  {'messages sent/rejected':<24} {run.messages_sent} / {run.messages_rejected}")
        for ex in run.exits:
            said = f": {ex['said']}" if ex.get("said") else ""
            print(f"  {ex['name']} ended at {ex['t_s']:.1f} s, not by the launcher ({ex['how']}){said}")
        for iv in run.counts.illegal_intervals:
            print(
                f"  illegal: {iv['invariant']} robots {iv['robots']} {iv['meta_state']} for {iv['duration_ms']:.1f} ms"
            )
        d = run.counts.verdict_delay_ms
        if d:
            print(f"  verdict delay p50/p99   {d.get('p50', 0):.2f} / {d.get('p99', 0):.2f} ms")
        w = run.world
        if w:
            print(f"  episodes completed       {w.get('episodes', w.get('error', '?'))}")
        if run.video:
            print(f"  video                    {run.video}")
        if run.tls:
            print(f"  links                    mutual TLS, certificates in {run.tls['dir']}")
        print(f"  run directory            {run.run_dir}")
    if safety_violated(run):
        return 1
    return 128 + signum if signum else 0


def _signal_number(name: str) -> int:
    """The number of the signal called ``name`` (e.g. ``SIGTERM``: 15); 0 if it names none."""
    try:
        return int(signal.Signals[name]) if name.startswith("SIG") else 0
    except KeyError:
        return 0


def cmd_snapshot(args: argparse.Namespace) -> int:
    """``swarmrt snapshot``: write a PNG of a freshly seeded arena, seen from above."""
    from world.snapshot import snapshot

    path = snapshot(args.output, robots=args.robots, seed=args.seed, substrate=args.substrate)
    print(f"wrote {path}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """``swarmrt recover``: finish the MCAP recordings of processes that died, and say what was done to each."""
    from swarmrt.runtime.recover import recover_all

    for r in recover_all(args.paths):
        print(r.describe())
    return 0


def cmd_conform(args: argparse.Namespace) -> int:
    """``swarmrt conform``: replay a run's recordings against the model; 1 names the first event it cannot explain."""
    from swarmrt.runtime.conform import check, load_run

    run = load_run(args.run_dir)
    r = check(run.spec, run.k, run.variant, run.robots)
    if r.failure is not None:
        print(f"conform: {r.failure.text(run.t0_ns)}")
        return 1
    print(
        f"conform: {r.robots} robots ({r.incarnations} incarnations), {r.events} events, {r.transitions} transitions, "
        f"{r.sent} messages sent, {r.accepted} accepted: every trace is a run of the model "
        f"({run.spec.name}, k={run.k}, {run.variant.value}) and every accepted message was sent"
    )
    return 0
