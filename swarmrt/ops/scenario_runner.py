"""``swarmrt scenario FILE``: run a swarm, play a fault scenario against it, and judge the run.

    swarmrt scenario swarmrt/ops/scenarios/partition-isolates-master.yaml
    swarmrt scenario swarmrt/ops/scenarios/nemesis.yaml --seed 4 --spec robots/specs/paper_flawed.yaml

It starts the swarm as ``swarmrt up`` does (the scenario's ``swarm:`` block,
overridden by the flags), joins its Zenoh network as the operator, and plays
the timeline (:class:`swarmrt.sim.scenario.Timeline`): process faults by signals on
the launcher's own pids, network and clock faults as sealed commands that each
robot confirms in its heartbeat.  The supervisor's verdicts are printed as they
come; at the end the run is judged:

* exit 1 -- a safety violation: an illegal meta-state or a consensus disagreement;
* exit 3 -- safe, but a check failed: no progress within ``live_within_s`` of the
  last fault's end, fewer rounds than ``min_rounds``, or a ``when`` step whose
  transition never came (the scenario did not test what it says);
* exit 0 -- safe and every check passed; exit 2 -- a usage error.

Everything (the timeline as played, the confirmations, the checks, the summary of
``swarmrt up``) goes to ``scenario.json`` in the run directory.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarmrt.core import argtypes
from swarmrt.core.consensus import Kind
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.faults import Fault, Heal
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import keys
from swarmrt.core.yamlsafe import show
from swarmrt.ops.inject import RESEND_S, Injector
from swarmrt.runtime.judge import (
    is_safety_verdict,
    safety_violated,
    scenario_exit_code,
    scenario_failures,
    scenario_verdict,
)
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.summary import RunSummary
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport
from swarmrt.sim.scenario import Action, Scenario, Timeline, load_scenario
from swarmrt.sim.scenario_story import Story, at, swarm_times
from swarmrt.wire import BROADCAST, Envelope, Opener, Rejected, load_key

__all__ = ["main", "parser", "play"]

CONFIRM_S = 5.0


@dataclass
class _Pending:
    item: Fault | Heal
    first: float
    last: float
    since: float


@dataclass
class Played:
    """What happened: the actions as carried out, the confirmations, the progress times."""

    actions: list[dict[str, Any]] = field(default_factory=list)
    progress_t: list[float] = field(default_factory=list)  # seconds into the run of each progress transition
    verdicts: list[str] = field(default_factory=list)  # the supervisor's verdicts, one line each, as printed
    rejected: int = 0  # frames the operator could not open with the swarm key


def parser() -> argparse.ArgumentParser:
    """The command line of ``swarmrt scenario``."""
    from swarmrt.core.consensus import Variant

    p = argtypes.Parser(prog="swarmrt scenario", description="Run a swarm under a fault scenario.")
    p.add_argument("file", help="the scenario (YAML), e.g. swarmrt/ops/scenarios/partition-isolates-master.yaml")
    p.add_argument("--spec", help="the robot FSM (default: the scenario's)")
    p.add_argument("--robots", type=argtypes.robots, help="swarm size (default: the scenario's)")
    p.add_argument("--substrate", help="simulation, physical or a profile file (default: the scenario's)")
    p.add_argument(
        "--duration", type=argtypes.seconds(strict=True), help="seconds the swarm runs (default: the scenario's)"
    )
    p.add_argument("--seed", type=argtypes.seed, help="the swarm's seed (default: the scenario's)")
    p.add_argument("--variant", choices=[v.value for v in Variant], help="the consensus variant (default: correct)")
    p.add_argument("--world", action="store_true", default=None, help="run in the pymunk world")
    p.add_argument("--run-dir", type=argtypes.output_dir, help="where the run goes (default: runs/<stamp>-<swarm>)")
    p.add_argument("--quiet", action="store_true", help="print only the final judgement")
    return p


def options(sc: Scenario, ns: argparse.Namespace) -> UpOptions:
    """How to start the swarm: the scenario's ``swarm:`` block, overridden by the flags in ``ns``."""
    sw = dict(sc.swarm)
    spec = ns.spec or sw.get("spec")
    if not isinstance(spec, str):
        raise UsageError(f"{sc.path}: no design: give --spec or swarm.spec in the scenario")

    def pick(name: str, default: Any) -> Any:
        v = getattr(ns, name, None)
        return v if v is not None else sw.get(name, default)

    env = sw.get("env", [])
    sub = sw.get("sub", [])
    if not isinstance(env, list) or not isinstance(sub, list):
        raise UsageError(f"{sc.path}: swarm.env and swarm.sub are lists of KEY=VALUE")

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    # the flags were checked by their types; what comes from the file is checked here, naming its key
    checks: dict[str, tuple[Callable[[Any], bool], str]] = {
        "robots": (lambda v: v is None or (isinstance(v, int) and number(v) and v >= 1), "a number of robots >= 1"),
        "substrate": (lambda v: isinstance(v, str) and bool(v), "a substrate name or profile file"),
        "duration": (lambda v: number(v) and 0 < v < math.inf, "a finite number of seconds > 0"),
        "seed": (lambda v: isinstance(v, int) and number(v) and 0 <= v <= argtypes.MAX_SEED, "a seed >= 0"),
        "variant": (lambda v: isinstance(v, str), "a consensus variant"),
        "world": (lambda v: isinstance(v, bool), "true or false"),
    }
    defaults: dict[str, Any] = {
        "robots": None,
        "substrate": "physical",
        "duration": 30.0,
        "seed": 1,
        "variant": "correct",
        "world": False,
    }
    values = {name: pick(name, default) for name, default in defaults.items()}
    for name, (ok, what) in checks.items():
        if not ok(values[name]):
            raise UsageError(f"{sc.path}: swarm.{name}: expected {what}, found {show(values[name])}")
    return UpOptions(
        spec=spec,
        robots=values["robots"],
        substrate=values["substrate"],
        duration=float(values["duration"]),
        seed=values["seed"],
        variant=values["variant"],
        world=values["world"],
        env=[str(e) for e in env],
        sub=[str(s) for s in sub],
        run_dir=ns.run_dir or "",
        quiet=True,
    )


def play(sc: Scenario, opts: UpOptions, *, echo: bool = True) -> tuple[dict[str, Any], int]:
    """Run the swarm under ``sc``; returns (the scenario report, the exit code)."""
    spec = load_spec(opts.spec)
    swarm = Swarm(opts)
    timeline = Timeline(sc, swarm.k)
    if any(s.do == "pause-world" for s in sc.steps) and not opts.world:
        raise UsageError(f"{sc.path}: pause-world needs the world (swarm.world: true or --world)")
    played = Played()
    lock = threading.Lock()
    seen: list[tuple[int, str, str]] = []
    pending: list[_Pending] = []
    say = print if echo else (lambda *a, **k: None)
    progress = set(spec.progress)

    def rel() -> float:
        return (time.time_ns() - swarm.start_at_ns) / 1e9

    say(f"== scenario {sc.name}: {sc.about.strip()}" if sc.about else f"== scenario {sc.name}")
    for s in sc.steps:
        say(f"   {s.describe()}")
    swarm.start()
    transport: ZenohTransport | None = None
    cancelled = threading.Event()
    old = signal.signal(signal.SIGINT, lambda *_: cancelled.set())
    try:
        assert swarm.ports is not None or opts.zenoh_connect
        zopts = (
            ZenohOptions(mode="client", connect=tuple(opts.zenoh_connect))
            if opts.zenoh_connect
            else ZenohOptions(connect=tuple(f"tcp/127.0.0.1:{p}" for p in swarm.ports or []))
        )
        key = load_key(str(swarm.key_file), {})
        transport = ZenohTransport(swarm.swarm, zopts)
        inj = Injector(transport, key, swarm.swarm, swarm.k).start()
        opener = Opener(key, swarm.swarm, swarm.k, now_ns=time.time_ns)

        def opened(payload: bytes, kind: Kind) -> Envelope | None:
            try:
                env = opener.open(payload)
            except Rejected:
                with lock:
                    played.rejected += 1
                return None
            return env if env.kind is kind else None

        def on_state(key_: str, payload: bytes) -> None:
            env = opened(payload, Kind.TRANSITION)
            if env is not None and keys.robot_of(key_) == env.sender:
                with lock:
                    seen.append((env.sender, str(env.body["dst"]), str(env.body["label"])))

        def on_verdict(key_: str, payload: bytes) -> None:
            env = opened(payload, Kind.VERDICT)
            if env is not None:
                line = f"{at(rel())} {env.body['verdict']}: {swarm_times(str(env.body['text']), swarm.start_at_ns)}"
                with lock:
                    played.verdicts.append(line)
                say(("!! " if is_safety_verdict(env.body["verdict"]) else "   ") + line)

        transport.subscribe(keys.ALL_STATES, on_state)
        transport.subscribe(keys.VERDICT, on_verdict)
        swarm.wait_started()
        end = time.monotonic() + opts.duration
        story = Story()
        while time.monotonic() < end and not cancelled.is_set():
            t = rel()
            _tell(say, story.tick(t, timeline.last_fault_end, timeline.settled()))
            with lock:
                batch, seen[:] = list(seen), []
            for robot, dst, label in batch:
                timeline.saw(t, robot, dst)
                if label in progress:
                    played.progress_t.append(t)
                    _tell(say, story.progressed(t, robot, label))
            for action in timeline.due(t):
                story.fired(action)
                _carry_out(action, t, swarm, inj, pending, played, say)
            _tell(say, story.tick(t, timeline.last_fault_end, timeline.settled()))
            _confirm(inj, pending, played, say, t)
            swarm.note_exits()
            swarm.serve_control()
            time.sleep(0.02)
    except KeyboardInterrupt:
        cancelled.set()
    finally:
        signal.signal(signal.SIGINT, old)
        if transport is not None:
            transport.close()
        swarm.stop()
    swarm.interrupted |= cancelled.is_set()
    summary = swarm.run_summary()
    return _report(sc, timeline, played, summary, opts, say)


def _carry_out(
    a: Action, t: float, swarm: Swarm, inj: Injector, pending: list[_Pending], played: Played, say: Any
) -> None:
    rec: dict[str, Any] = {"t_s": round(t, 3), "step": a.step.id, "do": a.do, "what": a.describe()}
    if a.bound_robot is not None:
        rec["matched_robot"] = a.bound_robot
    try:
        if a.item is not None:
            receiver = BROADCAST
            inj.publish(a.item, receiver)
            now = time.monotonic()
            pending.append(_Pending(a.item, now, now, now))
            rec["outcome"] = "sent"
        elif a.do == "pause-world":
            inj.pause_world(float(a.for_s or 0.0))
            rec["outcome"] = "sent"
        else:
            assert a.robot is not None
            rec["outcome"] = swarm.process_fault(a.do, a.robot)
    except (UsageError, OSError) as e:
        rec["outcome"] = f"failed: {e}"
    played.actions.append(rec)
    say(f">> {at(t)} {a.step.id}: {rec['what']} -- {rec['outcome']}")


def _confirm(inj: Injector, pending: list[_Pending], played: Played, say: Any, t: float) -> None:
    now = time.monotonic()
    for p in list(pending):
        with inj.lock:
            missing = inj._unconfirmed(p.item, p.since, _targets(p.item))
        name = p.item.id if isinstance(p.item, Fault) else p.item.text()
        if not missing:
            pending.remove(p)
            played.actions.append({"t_s": round(t, 3), "confirmed": name, "after_s": round(now - p.first, 3)})
            say(f"   {at(t)} {name}: confirmed by the robots' heartbeats, {now - p.first:.1f} s after it was sent")
        elif now - p.first > CONFIRM_S:
            pending.remove(p)
            played.actions.append({"t_s": round(t, 3), "unconfirmed": name, "robots": missing})
            say(f"!! {at(t)} {name}: not confirmed by robot(s) {', '.join(map(str, missing))}")
        elif now - p.last > RESEND_S:
            inj.publish(p.item)
            p.last = now


def _tell(say: Any, line: str | None) -> None:
    if line is not None:
        say(line)


def _targets(item: Fault | Heal) -> set[int] | None:
    return set(item.robots or ()) if isinstance(item, Fault) and item.kind == "skew" else None


def _report(
    sc: Scenario, tl: Timeline, played: Played, summary: RunSummary, opts: UpOptions, say: Any
) -> tuple[dict[str, Any], int]:
    """Judge the run (:mod:`swarmrt.runtime.judge`), write ``scenario.json``, say the judgement; (report, exit code)."""
    failures, live = scenario_failures(
        unfired=[f"{s.id} ({s.describe()})" for s in tl.waiting()],
        last_fault_end=tl.last_fault_end,
        progress_t=played.progress_t,
        live_within_s=sc.checks.live_within_s,
        rounds=summary.counts.rounds_completed,
        min_rounds=sc.checks.min_rounds,
        duration=opts.duration,
    )
    c = summary.counts
    unsafe = safety_violated(summary)
    code = scenario_exit_code(unsafe, failures)
    report = {
        "scenario": sc.name,
        "file": sc.path,
        "design": summary.design,
        "seed": opts.seed,
        "substrate": opts.substrate,
        "exit_code": code,
        "safety_violated": unsafe,
        "illegal_meta_states": c.illegal_meta_states,
        "consensus_disagreements": c.consensus_disagreements,
        "rounds_completed": c.rounds_completed,
        "failures": failures,
        "liveness": live,
        "played": played.actions,
        "exits": summary.exits,
        "verdicts": played.verdicts,
        "rejected_by_operator": played.rejected,
        "summary": {k: v for k, v in summary.to_dict().items() if k not in ("robot_stats", "timing")},
    }
    run_dir = Path(summary.run_dir)
    (run_dir / "scenario.json").write_text(json.dumps(report, indent=2, default=str))
    say("")
    say(
        f"== {sc.name} on {summary.design} ({opts.substrate}, seed {opts.seed}): "
        f"{c.rounds_completed} rounds, {c.illegal_meta_states} illegal meta-state(s), "
        f"{c.consensus_disagreements} consensus disagreement(s), "
        f"{c.crashes} crash(es), {c.rejoins} rejoin(s)"
    )
    for f in failures:
        say(f"   check failed: {f}")
    say(f"== {scenario_verdict(unsafe, failures)} (exit {code}); report: {run_dir / 'scenario.json'}")
    return report, code


def main(argv: list[str]) -> int:
    """``swarmrt scenario FILE``: exit 0 safe and every check passed, 1 unsafe, 3 a check failed, 2 an error."""
    ns = parser().parse_args(argv)
    try:
        sc = load_scenario(ns.file)
        _report, code = play(sc, options(sc, ns), echo=not ns.quiet)
        if ns.quiet:
            print(f"{sc.name}: exit {code}")
        return code
    except SwarmError as e:
        print(f"swarmrt scenario: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2
