"""Verdicts under asynchronous, lossy semantics, and their timelines.

The same breadth-first search as the csp checker, over :class:`AsyncSystem`:
the spec's invariants, the built-in consensus properties (one master per round;
every follower follows its round's master), deadlock, and livelock under the
network's fairness (from every reachable state some run -- delivering, healing,
restarting -- still reaches a progress event).  With message pools only the
safety verdicts are judged, and the search is the covering search of
:mod:`swarmrt.verify.covering` unless ``AsyncOptions.reduce`` is off.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from swarmrt.core.consensus import Kind, Msg
from swarmrt.core.executor import ChanMsg, Robot
from swarmrt.core.spec import Spec, Transition
from swarmrt.verify.asyncsem import AsyncOptions, AsyncStep, AsyncSystem, Down, GState, Message, describe_share
from swarmrt.verify.checker import CheckResult, Witness, cannot_progress, explore, lasso, path_to
from swarmrt.verify.covering import Covering, explore_covering, run_to
from swarmrt.verify.progress import Progress

__all__ = ["AsyncCounterexample", "check_async", "render_async"]


@dataclass(frozen=True)
class AsyncCounterexample:
    """A run of the async semantics that shows a verdict, in the robots' own ids and rounds."""

    verdict: str  # "deadlock", "violation" or "livelock"
    name: str  # the verdict's name: the invariant's, or the verdict's own
    initial: GState  # where the run starts
    steps: tuple[tuple[AsyncStep, GState], ...]  # each step and the state it leads to
    states: tuple[str, ...]  # the spec's state names, by number
    robots: int  # how many robots run
    loop: tuple[tuple[AsyncStep, GState], ...] = ()  # a livelock: the steps that go round for ever after steps
    note: str = ""  # what the verdict means, in words ("" for nothing to add)
    path: str = "path"  # the consensus block's path channel: what the master's own send is called

    def final(self) -> GState:
        """The state the run ends in (before its loop, for a livelock)."""
        return self.steps[-1][1] if self.steps else self.initial

    def to_json(self) -> dict[str, Any]:
        """The run as JSON: each step in words, its moves, the meta-state and the messages in flight after it."""

        def rows(steps: Sequence[tuple[AsyncStep, GState]]) -> list[dict[str, Any]]:
            return [
                {
                    "step": describe_step(step, path=self.path),
                    "robot": step.robot,
                    "moves": [
                        {"robot": i, "from": m.src, "to": m.dst, "label": m.label, "round": m.round}
                        for i, m in step.moved
                    ],
                    "meta_state": meta_state(g, self.states),
                    "in_flight": [describe_msg(m) for m in in_flight(g)],
                }
                for step, g in steps
            ]

        out: dict[str, Any] = {"initial": meta_state(self.initial, self.states), "steps": rows(self.steps)}
        if self.loop:
            out["loop"] = rows(self.loop)
        if self.note:
            out["note"] = self.note
        return out


def check_async(
    spec: Spec, *, robots: int | None = None, options: AsyncOptions | None = None, progress: Progress | None = None
) -> CheckResult:
    """The verdicts of ``spec`` under async semantics, with a shortest counterexample for each that fails.

    ``robots`` robots run (the spec's number by default) under ``options`` (reliable FIFO
    links by default); ``progress`` is told how the search goes.  With pools only the
    safety verdicts are judged, and the search is the covering one unless
    ``options.reduce`` is off.
    """
    k = spec.robots if robots is None else robots
    opts = options or AsyncOptions()
    start = time.perf_counter()
    system = AsyncSystem(spec, k, opts)
    covering: Covering | None = None
    if opts.pool and opts.reduce:
        graph, covering = explore_covering(system, max_states=opts.max_states, progress=progress)
    else:
        graph = explore(system, max_states=opts.max_states, progress=progress)
    order: list[GState] = graph.order
    succ = graph.succ

    def make(verdict: str, name: str, i: int, loop: list[AsyncStep] | None = None, note: str = "") -> Witness:
        path: list[AsyncStep] = path_to(graph, i)
        closure: list[bool] = []
        if covering is not None:  # each stored state's via is its step and the closure steps after it
            path, closure = run_to(graph, i)
        run = system.replay(path + (loop or []), closure)
        cut = len(run) - len(loop or [])  # a loop exists only without pools: nothing skipped or put back
        return AsyncCounterexample(
            verdict=verdict,
            name=name,
            initial=order[0],
            steps=tuple(run[:cut]),
            loop=tuple(run[cut:]),
            states=spec.states,
            robots=k,
            note=note,
            path=spec.consensus.path if spec.consensus else "path",
        )

    # A state whose successors a bound cut is incomplete: beyond the bound the swarm might
    # still move and progress, so only liveness verdicts that hold without it are reported.
    # A state where the bounded run has done all its rounds counts as progress.
    cut = [g in system.truncated or system.accepting(g) for g in order]
    if graph.frontier >= 0:
        cut[graph.frontier :] = [True] * (len(order) - graph.frontier)
    if opts.pool:  # a pooled message may always arrive later: neither deadlock nor livelock means anything
        cut = [True] * len(order)
    deadlock_id = next((i for i, out in enumerate(succ) if not out and not cut[i]), None)
    deadlock = (
        make("deadlock", "deadlock", deadlock_id, note="nothing can happen any more")
        if deadlock_id is not None
        else None
    )
    violations: dict[str, Witness | None] = {}
    for name in system.invariant_names():
        found = next((i for i, g in enumerate(order) if name in system.violated(g)), None)
        violations[name] = None if found is None else make("violation", name, found)
    stuck = cannot_progress(succ, [p or c for p, c in zip(graph.can_progress, cut, strict=True)])
    livelock_id = next((i for i in range(len(order)) if stuck[i] and succ[i]), None)
    livelock = None
    if livelock_id is not None:
        loop = lasso(livelock_id, graph, stuck, system)
        labels = ", ".join(spec.progress) or "(none declared)"
        note = f"from here no progress event ({labels}) is reachable, whatever the network and the faults do"
        livelock = make("livelock", "livelock", livelock_id, loop, note)

    return CheckResult(
        spec=spec,
        robots=k,
        symmetry=opts.symmetry,
        states=len(order),
        transitions=graph.transitions,
        deadlock=deadlock,
        violations=violations,
        livelock=livelock,
        seconds=time.perf_counter() - start,
        semantics="async",
        extra={
            "network": opts.describe(),
            "channel_bound": opts.channel_bound,
            "max_lag": opts.max_lag,
            "pruned": dict(system.pruned),
            "truncated_states": sum(cut),
            "complete": graph.frontier < 0,
            "rounds": opts.rounds if spec.consensus else None,
            "variant": opts.variant.value,
            "liveness_judged": not opts.pool,
            **({"covering": covering.to_json()} if covering else {}),
            **({"folded": system.cycles.describe(spec)} if system.cycles else {}),
        },
    )


# ---------------------------------------------------------------------- rendering


def meta_state(g: GState, states: Sequence[str]) -> list[str]:
    """Each robot's FSM state by name, ``(down)`` for a crashed one."""
    return [states[s.state] if isinstance(s, Robot) else "(down)" for s in g.robots]


def in_flight(g: GState) -> list[Message]:
    """Every message on its way in ``g``, link by link."""
    return [m for link in g.links for m in link]


def describe_msg(m: Message) -> str:
    """A message in a few words: its kind, round, sender and receiver, and what it carries that matters."""
    if isinstance(m, ChanMsg):
        return f"{m.channel} {m.src}→{m.dst}"
    text = f"{m.kind.name} r{m.round} {m.src}→{m.dst}"
    if m.kind in (Kind.SYNC, Kind.ACK, Kind.NACK, Kind.ACCEPT, Kind.ACCEPTED):
        text += f" b{m.ballot[0]}.{m.ballot[1]}"
    if m.kind in (Kind.ACCEPT, Kind.ACCEPTED, Kind.DECIDE, Kind.PATH) or (m.kind is Kind.ACK and m.master >= 0):
        text += f" m{m.master}"
    if m.kind is Kind.STATUS and m.last_round >= 0:
        text += f" last r{m.last_round} m{m.last_master}"
    return text


def describe_step(step: AsyncStep, *, path: str = "path") -> str:
    """One step in words; ``path`` is the spec's channel the master sends on once the round is decided."""
    d = step.detail
    if step.kind == "event" and isinstance(d, Transition):
        return d.label
    if step.kind == "path":
        return f"sends its {path}"
    if step.kind == "release":
        return "releases its round"
    if step.kind == "send" and isinstance(d, Transition):
        return f"{d.label}!" + (f" to {step.other}" if step.other >= 0 else "")
    if step.kind in ("deliver", "dup"):
        msg = d[0] if isinstance(d, tuple) and d and isinstance(d[0], ChanMsg) else d
        how = "gets" if step.kind == "deliver" else "gets a duplicate of"
        return f"{how} {describe_msg(msg) if isinstance(msg, Msg | ChanMsg) else msg}"
    if step.kind == "lose":
        return f"network loses {describe_msg(d) if isinstance(d, Msg | ChanMsg) else d}"
    if step.kind == "timeout":
        return f"timer {getattr(d, 'name', d)} expires"
    if step.kind == "suspect":
        return f"suspects {step.other}" + (" (it crashed)" if d else "")
    if step.kind == "trust":
        return f"trusts {step.other} again"
    if step.kind == "faults" and isinstance(d, tuple):
        return f"may crash: {describe_share(d)}"
    if step.kind in ("partition", "heal"):
        side = [str(i) for i in range(64) if isinstance(d, int) and (d >> i) & 1]
        return f"{'partition' if step.kind == 'partition' else 'heal'}: {{{','.join(side)}}} | rest"
    return step.kind


def _seen(before: Any, after: Any, peer: int) -> str:
    """What a robot saw of ``peer`` in a step: it went down, or came back (its core's suspicions)."""
    if not (isinstance(before, Robot) and isinstance(after, Robot) and before.core and after.core):
        return ""
    if peer in after.core.down and peer not in before.core.down:
        return f"sees {peer} go down"
    if peer in before.core.down and peer not in after.core.down:
        return f"sees {peer} come back"
    return ""


def render_async(cx: AsyncCounterexample, *, headline: str = "") -> str:
    """One column per robot and one for the network; each row is one step and the messages then in flight."""
    k = cx.robots
    cols = [f"robot {i}" for i in range(k)] + ["in flight after the step"]
    rows: list[tuple[str, list[str]]] = [("0", [*meta_state(cx.initial, cx.states), ""])]
    everything = list(cx.steps) + list(cx.loop)
    prev = cx.initial
    for n, (step, g) in enumerate(everything, start=1):
        cells = [""] * k
        if 0 <= step.robot < k:
            cells[step.robot] = describe_step(step, path=cx.path)
        else:
            cells = [describe_step(step, path=cx.path) if i == 0 else "" for i in range(k)]
        for i, m in step.moved:
            piece = f"{m.src} → {m.dst}"
            cells[i] = f"{cells[i]}; {piece}" if cells[i] else piece
        for i, s in enumerate(g.robots):
            if isinstance(s, Down) and step.kind == "crash" and i == step.robot:
                cells[i] = "crashes"
            elif step.kind in ("crash", "restart") and i != step.robot:  # the perfect detector: seen at once
                seen = _seen(prev.robots[i], s, step.robot)
                if seen:
                    cells[i] = f"{seen}; {cells[i]}" if cells[i] else seen
        prev = g
        flight = ", ".join(describe_msg(m) for m in in_flight(g)) or "-"
        first = f"↻{n}" if n > len(cx.steps) else str(n)
        rows.append((first, [*cells, flight]))
        if n == len(cx.steps):
            rows.append(("=", [*meta_state(g, cx.states), ""]))
    if not cx.steps:
        rows.append(("=", [*meta_state(cx.initial, cx.states), ""]))
    widths = [max(len(c), *(len(r[1][i]) for r in rows)) for i, c in enumerate(cols)]
    sw = max(4, *(len(r[0]) for r in rows))

    def line(first: str, cells: Sequence[str]) -> str:
        return (first.rjust(sw) + " │ " + " │ ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))).rstrip()

    out = [headline] if headline else []
    out.append(line("step", cols))
    out.append("─" * sw + "─┼─" + "─┼─".join("─" * w for w in widths))
    out.extend(line(first, cells) for first, cells in rows)
    out.append("(= : the meta-state reached" + ("; ↻ : a loop without progress" if cx.loop else "") + ")")
    if cx.note:
        out.append(cx.note)
    return "\n".join(out)
