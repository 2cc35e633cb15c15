"""Counterexamples as per-robot timelines a person can read.

One column per robot, one row per step; a cell shows the transition the robot
took in that step (``event → state``, ``path! → state`` for a send,
``path? → state`` for a receive) and stays empty when the robot did not move.
Robots that never move are folded into one line below the table, so a k=100
counterexample stays as narrow as the robots that matter.  When more than
:data:`MAX_COLUMNS` robots move, a table would be wider than any screen (at k=1000
it was 44 MB), so the counterexample is told as a list instead: one line per step,
the robots that moved alike in one group, and the meta-states as how many robots
are in each state; ``wide=True`` (``swarmrt check --wide``) prints the table.
"""

from __future__ import annotations

from collections.abc import Sequence

from swarmrt.core.spec import Action, Transition
from swarmrt.verify.checker import CheckResult, Counterexample, Witness
from swarmrt.verify.semantics import Meta, Step

__all__ = ["MAX_COLUMNS", "render_counterexample", "render_result"]

MAX_COLUMNS = 8  # robots that move, at most, for a table of one column per robot (unless wide)


def _cell(step: Step, robot: int) -> str:
    for mv in step.moves:
        if mv.robot == robot:
            return _move(mv.transition)
    return ""


def _move(t: Transition) -> str:
    mark = {Action.EVENT: "", Action.SEND: "!", Action.RECEIVE: "?"}[t.action]
    return f"{t.label}{mark} → {t.dst}"


def _counts(cx: Counterexample, meta: Meta) -> str:
    held: dict[int, int] = {}
    for r in range(cx.robots):
        held[meta[r]] = held.get(meta[r], 0) + 1
    return ", ".join(f"{n} in {cx.states[s]}" for s, n in sorted(held.items(), key=lambda sn: (-sn[1], sn[0])))


def _listed(cx: Counterexample, moved: int, headline: str) -> str:
    """``cx`` as one line per step (robots that took the same transition in one group), for wide swarms."""
    out = [headline] if headline else []
    out.append(f"   0  {_counts(cx, cx.initial)}")
    for n, (step, _meta) in enumerate(cx.steps, start=1):
        out.append(f"{n:>4}  {_step_line(step)}")
    out.append(f"   =  the meta-state reached: {_counts(cx, cx.final())}")
    for n, (step, _meta) in enumerate(cx.loop, start=len(cx.steps) + 1):
        out.append(f"↻{n:>3}  {_step_line(step)}")
    out.append(
        f"({moved} robots move, too many for a table of one column each: `swarmrt check --wide` prints it"
        + ("; ↻ : a loop without progress" if cx.loop else "")
        + ")"
    )
    if cx.note:
        out.append(cx.note)
    return "\n".join(out)


def _step_line(step: Step) -> str:
    groups: dict[Transition, list[int]] = {}
    for mv in step.moves:
        groups.setdefault(mv.transition, []).append(mv.robot)
    parts = []
    for t, rs in groups.items():
        who = f"robot {rs[0]}" if len(rs) == 1 else f"robots {_ranges(sorted(rs))}"
        parts.append(f"{who}: {_move(t)}")
    return "; ".join(parts)


def render_counterexample(cx: Counterexample, *, headline: str = "", wide: bool = False) -> str:
    """``cx`` as a table of steps by robot, under ``headline`` if given, with a key to its marks.

    More than :data:`MAX_COLUMNS` robots that move are told as a list, one line per step, unless ``wide``.
    """
    all_steps: Sequence[tuple[Step, Meta]] = cx.steps + cx.loop
    k = cx.robots
    moved = sorted({mv.robot for step, _ in all_steps for mv in step.moves})
    if len(moved) > MAX_COLUMNS and not wide:
        return _listed(cx, len(moved), headline)
    shown = moved or [0]
    cols = [f"robot {r}" for r in shown]
    rows: list[tuple[str, list[str]]] = [("0", [cx.states[cx.initial[r]] for r in shown])]
    for n, (step, _meta) in enumerate(cx.steps, start=1):
        rows.append((str(n), [_cell(step, r) for r in shown]))
    final = cx.final()
    rows.append(("=", [cx.states[final[r]] for r in shown]))
    for n, (step, _meta) in enumerate(cx.loop, start=len(cx.steps) + 1):
        rows.append((f"↻{n}", [_cell(step, r) for r in shown]))
    widths = [max(len(c), *(len(r[1][i]) for r in rows)) for i, c in enumerate(cols)]
    sw = max(4, *(len(r[0]) for r in rows))

    def line(first: str, cells: Sequence[str]) -> str:
        return (first.rjust(sw) + " │ " + " │ ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))).rstrip()

    out = []
    if headline:
        out.append(headline)
    out.append(line("step", cols))
    out.append("─" * sw + "─┼─" + "─┼─".join("─" * w for w in widths))
    for first, cells in rows:
        out.append(line(first, cells))
    idle = [r for r in range(k) if r not in shown]
    if idle:
        who = f"robot {idle[0]} stays" if len(idle) == 1 else f"robots {_ranges(idle)} stay"
        out.append(f"{who} in {cx.states[cx.initial[idle[0]]]} throughout")
    out.append("(= : the meta-state reached" + ("; ↻ : a loop without progress" if cx.loop else "") + ")")
    if cx.note:
        out.append(cx.note)
    return "\n".join(out)


def _ranges(ids: Sequence[int]) -> str:
    runs: list[list[int]] = []
    for i in ids:
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}..{r[-1]}" for r in runs)


def render_result(result: CheckResult, *, wide: bool = False) -> str:
    """The verdicts of one check, each failing one with its timeline (``wide``: tables for any number of robots)."""
    from swarmrt.verify.asynccheck import AsyncCounterexample, render_async
    from swarmrt.verify.asyncsem import describe_share

    spec = result.spec
    if result.semantics == "csp":
        sym = "on (counter abstraction: robots are interchangeable)" if result.symmetry else "off"
    else:
        sym = "on (rotation of the ring)" if result.symmetry else "off"
    lines = [f"{spec.name}: {result.robots} robots, {result.semantics} semantics, symmetry {sym}"]
    if result.extra.get("network"):
        lines.append(f"  network: {result.extra['network']}")
    lines.append(f"  {result.states} meta-states, {result.transitions} transitions, {result.seconds:.3f} s")
    if shares := result.extra.get("shares"):
        jobs = result.extra.get("jobs", 1)
        where = result.extra.get("where", "in this process")
        lines.append(f"  one search per way of sharing out the crashes, {jobs} at a time {where}:")
        for sh in shares:
            bounded = "" if sh["complete"] else ", bounded"
            lines.append(
                f"    only {describe_share(sh['crashes'])} may crash: {sh['states']:,} states, "
                f"{sh['transitions']:,} transitions, {sh['seconds']:.1f} s{bounded}"
            )
    if result.extra.get("complete") is False:
        lines.append(
            f"  bounded search: stopped expanding at {result.states} states; the verdicts cover what was explored"
        )
    if result.extra.get("rounds"):
        lines.append(f"  runs start at most {result.extra['rounds']} consensus round(s)")
    if cov := result.extra.get("covering"):
        lines.append(
            f"  covering search: {cov['closure_steps']} step(s) that only added messages taken into closures; "
            f"{cov['covered_states']} state(s) found covered by one stored"
        )
    for cls in result.extra.get("folded", ()):
        lines.append(f"  folded: a robot anywhere on the invisible local cycle {cls} is one state of the search")
    for why, n in result.extra.get("pruned", {}).items():
        lines.append(f"  bound {why} cut {n} step(s): runs beyond it are not explored")
    if result.extra.get("cutoff"):
        lines.append(f"  for every k: {result.extra['cutoff']['summary']}")
    described = {inv.name: inv.describe() for inv in spec.invariants}
    verdicts: list[tuple[str, Witness | None]] = [("deadlock", result.deadlock)]
    for name, cx in result.violations.items():
        verdicts.append((f"invariant {name} ({described.get(name, 'built in')})", cx))
    verdicts.append(("livelock", result.livelock))
    for title, cx in verdicts:
        mark = "FAIL" if cx else "ok  "
        if title in ("deadlock", "livelock") and result.extra.get("liveness_judged") is False:
            lines.append(f"  skip  {title}: not judged with message pools (check it without --pool)")
        elif title in ("deadlock", "livelock"):
            lines.append(f"  {mark}  {title}: {title if cx else 'none'}")
        else:
            lines.append(f"  {mark}  {title}: {'violated' if cx else 'holds'}")
    for title, cx in verdicts:
        if isinstance(cx, Counterexample):
            head = f"shortest counterexample: {title}, {len(cx.steps)} step(s)"
            lines += ["", render_counterexample(cx, headline=head, wide=wide)]
        elif isinstance(cx, AsyncCounterexample):
            shortest = "" if result.extra.get("covering") else "shortest "  # the covering search is depth first
            head = f"{shortest}counterexample: {title}, {len(cx.steps)} step(s)"
            lines += ["", render_async(cx, headline=head)]
    return "\n".join(lines)
