"""Export a spec to Promela, and run SPIN on the result.

:func:`to_promela` writes one Promela model whose reachable state space is
exactly the swarm's meta-state space: SPIN's ``states, stored`` for a full
search equals the number of distinct reachable meta-states, with no offset.

* The only global is ``byte robot[K]``, initialised to the initial state in its
  declaration, so there is no initialisation step and no extra state.
* ONE active proctype whose body is a single ``do`` loop; every option is a
  ``d_step { guard -> updates; assert(invariants) }`` for one fully expanded
  step (robot, transition and, for a send, the receivers and their receive
  transitions), so no nondeterminism is left inside a d_step and the process
  counter is the same in every reachable state.
* An invariant is asserted after every step, which covers every reachable state
  but the initial one.  When the initial meta-state itself breaks an invariant
  (which the exporter knows statically) one more option is added whose guard is
  ``c_expr { !noasserts }``: it can fire only while pan checks assertions (no
  ``-A``), and then it fails at once.  It never adds a state, and never hides a
  deadlock from a search that ignores assertions.  (The plain alternatives are
  worse: an ``assert`` before the loop adds one state to every count, and an
  unconditional self-loop option would hide a deadlocked initial state.)
* Deadlock is SPIN's "invalid end state": the loop head carries no end label.
* A ``consensus:`` block adds one more global, ``byte head = 0``, the head of
  the circular priority queue (exactly the extra entry of swarmrt's csp
  meta-state, so the counts still agree).  A send on the block's ``sync``
  channel from its candidate ``state`` is guarded by ``top<i>``: robot i is
  the first robot in ring order head, head+1, ... (mod K) in that state; the
  winner's sends on ``path`` also do ``head = (head + 1) % K``.

:func:`run_spin` runs ``spin -a``, compiles ``pan.c`` once and runs pan three
times: ``-E -A`` (a full search ignoring both kinds of error) for the counts,
``-A`` for deadlocks, ``-E`` for invariant violations.
"""

from __future__ import annotations

import itertools
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from swarmrt.core.errors import UsageError
from swarmrt.core.spec import Action, ChannelKind, Invariant, Spec, Transition

__all__ = ["MAX_OPTIONS", "SpinError", "SpinResult", "run_spin", "to_promela"]


# --------------------------------------------------------------------------- export


def _const(state: str) -> str:
    return f"S_{state}"  # the prefix keeps state names clear of Promela keywords and our own names


def _comment(text: str) -> str:
    """``text`` made safe inside a one-line /* */ comment (cpp and SPIN see only ASCII)."""
    flat = " ".join(text.split()).encode("ascii", "backslashreplace").decode("ascii")
    return flat.replace("*/", "* /").replace("/*", "/ *")


def _inv_expr(inv: Invariant, k: int) -> str:
    def member(i: int) -> str:
        return "(" + " || ".join(f"robot[{i}] == {_const(s)}" for s in inv.of) + ")"

    return "(" + " + ".join(member(i) for i in range(k)) + f") <= {inv.at_most}"


MAX_OPTIONS = 200_000


def _count_steps(spec: Spec, k: int) -> int:
    rx = {c: sum(t.action is Action.RECEIVE and t.label == c for t in spec.transitions) for c in spec.channels}
    per_robot = 0
    for t in spec.transitions:
        if t.action is Action.EVENT:
            per_robot += 1
        elif t.action is Action.SEND:
            broadcast = spec.channels[t.label] is ChannelKind.BROADCAST
            per_robot += rx[t.label] ** (k - 1) if broadcast else (k - 1) * rx[t.label]
    return k * per_robot


def _steps(spec: Spec, k: int) -> list[list[tuple[int, Transition]]]:
    """Every fully expanded step: the list of (robot, transition) moving together."""
    receives: dict[str, list[Transition]] = {}
    for t in spec.transitions:
        if t.action is Action.RECEIVE:
            receives.setdefault(t.label, []).append(t)
    steps: list[list[tuple[int, Transition]]] = []
    for i in range(k):
        for t in spec.transitions:
            if t.action is Action.EVENT:
                steps.append([(i, t)])
            elif t.action is Action.SEND:
                rx = receives.get(t.label, [])
                others = [j for j in range(k) if j != i]
                if spec.channels[t.label] is ChannelKind.BROADCAST:
                    for combo in itertools.product(rx, repeat=len(others)):
                        steps.append([(i, t), *zip(others, combo, strict=True)])
                else:
                    for j in others:
                        for u in rx:
                            steps.append([(i, t), (j, u)])
    return steps


def _is_queued_sync(spec: Spec, t: Transition) -> bool:
    return spec.consensus is not None and spec.consensus.is_queued_sync(t)


def _rotates(spec: Spec, t: Transition) -> bool:
    return spec.consensus is not None and spec.consensus.rotates(t)


def _top_expr(candidate: str, i: int, k: int) -> str:
    """Robot ``i`` is in ``candidate`` and, for the current head h, none of h, h+1, ..., i-1 (mod k) is."""
    c = _const(candidate)
    cases = []
    for h in range(k):
        ahead = [(h + n) % k for n in range((i - h) % k)]
        cases.append(" && ".join([f"head == {h}", *(f"robot[{j}] != {c}" for j in ahead)]))
    return f"robot[{i}] == {c} && (" + " || ".join(f"({case})" for case in cases) + ")"


def _violates_initially(spec: Spec, inv: Invariant, k: int) -> bool:
    return spec.initial in inv.of and k > inv.at_most


def to_promela(spec: Spec, robots: int | None = None) -> str:
    """The Promela model of ``spec`` with ``robots`` robots (default ``spec.robots``).

    Raises ValueError when the expansion would need more than MAX_OPTIONS do
    options (a broadcast with r receive transitions needs r**(k-1) per sender).
    """
    k = spec.robots if robots is None else robots
    if k < 1:
        raise UsageError(f"expected a robot count >= 1, found {k!r}")
    ctype = "byte" if len(spec.states) <= 256 else "short"
    options = _count_steps(spec, k)
    if options > MAX_OPTIONS:
        raise UsageError(
            f"the Promela export of {spec.name!r} for {k} robots needs {options} do options "
            f"(more than {MAX_OPTIONS}); use fewer robots"
        )
    steps = _steps(spec, k)
    asserts = "".join(f" assert(inv{n});" for n in range(len(spec.invariants)))
    cons = spec.consensus
    queued = {t for t in spec.transitions if _is_queued_sync(spec, t)}
    rotates = {t for t in spec.transitions if _rotates(spec, t)}
    out: list[str] = [
        f"/* swarmrt export of spec {_comment(repr(spec.name))} ({_comment(spec.source)}) for {k} robot(s).",
        " *",
        f" * robot[i] is the local state of robot i; all start in {spec.initial}.",
        " * Every do option is one swarm step, fully expanded (robot, transition and,",
        " * for a send, the receivers and their receive transitions) and taken",
        " * atomically by a d_step.  An event moves one robot; a broadcast send moves",
        " * the sender and every other robot, each by one of its enabled receive",
        " * transitions; a unicast send moves the sender and exactly one receiver.",
        " * Receives never fire alone.  The state vector is robot[] plus one process",
        " * counter that is the same in every state, so SPIN's 'states, stored' is",
        " * exactly the number of reachable meta-states (no offset).",
        " * Invariants: asserted after every step.  If the initial meta-state breaks",
        " * one, an extra option guarded by c_expr { !noasserts } (true only while pan",
        " * checks assertions, i.e. without -A) fails at once in that state, so a",
        " * search with -A neither gains a state nor loses a deadlock.",
        " * Deadlock: a meta-state where no option is enabled is an invalid end state",
        " * (the loop head has no end label).",
    ]
    if cons is not None:
        out += [
            " * Consensus (the circular priority queue): head is the queue's head, 0 at",
            " * first, part of the state vector as in swarmrt's csp meta-state.  top<i>:",
            f" * robot i is in {_comment(cons.state)} and no robot before it in ring order head,",
            f" * head+1, ... (mod {k}) is; a send on {_comment(cons.sync)} from {_comment(cons.state)} by robot i",
            " * is guarded by top<i> besides the usual broadcast rule.  A send on",
            f" * {_comment(cons.path)} from {_comment(cons.winner)} moves the head on: head = (head + 1) % {k}.",
        ]
    out += [" */", ""]
    for n, s in enumerate(spec.states):
        out.append(f"#define {_const(s)} {n}")
    for n, inv in enumerate(spec.invariants):
        out.append(f"/* inv{n}: {_comment(inv.name)}: {_comment(inv.describe())} */")
        out.append(f"#define inv{n} ({_inv_expr(inv, k)})")
    if cons is not None:
        out.append(f"/* top<i>: robot i is the first robot in {_comment(cons.state)} from the queue's head on */")
        for i in range(k):
            out.append(f"#define top{i} ({_top_expr(cons.state, i, k)})")
    out += ["", f"{ctype} robot[{k}] = {_const(spec.initial)};"]
    if cons is not None:
        out.append(f"{'byte' if k <= 256 else 'short'} head = 0;")
    out += ["", "active proctype swarm()", "{", "  do"]
    bad = [n for n, inv in enumerate(spec.invariants) if _violates_initially(spec, inv, k)]
    if bad:
        init = spec.state_index(spec.initial)
        here = " && ".join(f"now.robot[{i}] == {init}" for i in range(k))
        checks = "".join(f" assert(inv{n});" for n in bad)
        out.append("  /* the initial meta-state breaks an invariant: report it (only when checking asserts) */")
        out.append(f"  :: d_step {{ c_expr {{ !noasserts && {here} }} ->{checks} }}")
    for step in steps:
        what = ", ".join(f"r{i} {t.describe()} #{t.index}" for i, t in step)
        guard = " && ".join(f"robot[{i}] == {_const(t.src)}" for i, t in step)
        updates = " ".join(f"robot[{i}] = {_const(t.dst)};" for i, t in step)
        actor, first = step[0]
        if first in queued:
            guard += f" && top{actor}"
        if first in rotates:
            updates += f" head = (head + 1) % {k};"
        out.append(f"  :: d_step {{ {guard} -> {updates}{asserts} }}  /* {what} */")
    if not steps and not bad:
        out.append("  :: false  /* no step can ever fire */")
    out += ["  od", "}", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class SpinResult:
    """What SPIN found for one model, in the checker's terms, so the two can be compared."""

    states: int  # "states, stored" of a full search: reachable meta-states
    transitions: int  # steps taken (SPIN's stored+matched minus the initial pseudo-step)
    deadlock: bool  # an invalid end state is reachable
    violation: bool  # an assertion (invariant) fails in a reachable state
    seconds: float  # spin -a + gcc + the full search, wall clock
    memory_mb: float  # pan's "total actual memory usage"
    search_seconds: float = 0.0  # the full search alone (pan -E -A), wall clock


class SpinError(RuntimeError):
    """SPIN, gcc or pan failed; ``kind`` is "failed", "timeout" or "out of memory".

    ``message`` names the command and its directory, and how it failed (with its output's tail).
    """

    def __init__(self, message: str, *, kind: str = "failed") -> None:
        super().__init__(message)
        self.kind = kind


_STORED = re.compile(r"^\s*(\d+) states, stored", re.M)
_TRANS = re.compile(r"^\s*(\d+) transitions \(= stored\+matched\)", re.M)
_MEMORY = re.compile(r"^\s*([\d.]+)\s+total actual memory usage", re.M)
_ERRORS = re.compile(r"errors: (\d+)")
_DEADLOCK = re.compile(r"^pan:\d+: invalid end state", re.M)
_ASSERT = re.compile(r"^pan:\d+: assertion violated", re.M)
_ANY_ERROR = re.compile(r"^pan:\d+: (.*)$", re.M)
_MAX_DEPTH = 10**9


def _run(cmd: list[str], cwd: Path, deadline: float) -> str:
    left = deadline - time.monotonic()
    shown = " ".join(cmd)
    if left <= 0:
        raise SpinError(f"timed out before running {shown!r} in {cwd}", kind="timeout")
    try:
        proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=left, check=False)
    except subprocess.TimeoutExpired:
        raise SpinError(f"{shown!r} in {cwd} timed out", kind="timeout") from None
    except OSError as exc:
        raise SpinError(f"cannot run {shown!r} in {cwd}: {exc}") from None
    text = proc.stdout + proc.stderr
    if "out of memory" in text or "reached -DMEMLIM bound" in text:
        raise SpinError(f"{shown!r} in {cwd} ran out of memory:\n{text[-2000:]}", kind="out of memory")
    if proc.returncode != 0:
        raise SpinError(f"{shown!r} in {cwd} failed with exit code {proc.returncode}:\n{text[-4000:]}")
    return text


@dataclass(frozen=True)
class _Search:
    states: int
    transitions: int
    deadlock: bool
    violation: bool
    memory_mb: float


def _search(flags: list[str], cwd: Path, deadline: float, depth: int, hash_bits: int) -> tuple[_Search, int]:
    """One pan search, growing the depth bound until nothing is truncated; also the bound used."""
    while True:
        cmd = ["./pan", f"-m{depth}", f"-w{hash_bits}", "-n", *flags]
        text = _run(cmd, cwd, deadline)
        if "max search depth too small" not in text:
            break
        if depth >= _MAX_DEPTH:
            raise SpinError(f"{' '.join(cmd)!r} in {cwd}: the search is deeper than {_MAX_DEPTH}:\n{text[-2000:]}")
        depth *= 10
    numbers = {
        name: rx.search(text)
        for name, rx in (("stored", _STORED), ("transitions", _TRANS), ("memory", _MEMORY), ("errors", _ERRORS))
    }
    missing = [name for name, m in numbers.items() if m is None]
    if missing:
        raise SpinError(f"cannot read {', '.join(missing)} from the output of {' '.join(cmd)!r} in {cwd}:\n{text}")
    value = {name: m.group(1) for name, m in numbers.items() if m is not None}
    deadlock = bool(_DEADLOCK.search(text))
    violation = bool(_ASSERT.search(text))
    unknown = [m for m in _ANY_ERROR.findall(text) if not m.startswith(("invalid end state", "assertion violated"))]
    errors = int(value["errors"])
    if unknown or (errors > 0) != (deadlock or violation):
        raise SpinError(f"unexpected errors from {' '.join(cmd)!r} in {cwd}:\n{text}")
    if errors == 0 and "Search not completed" in text:
        raise SpinError(f"{' '.join(cmd)!r} in {cwd} did not complete its search:\n{text}")
    found = _Search(
        states=int(value["stored"]),
        transitions=int(value["transitions"]) - 1,
        deadlock=deadlock,
        violation=violation,
        memory_mb=float(value["memory"]),
    )
    return found, depth


def run_spin(
    model_text: str,
    workdir: Path,
    *,
    timeout: float,
    optimize: str = "-O2",
    memlim_mb: int = 8192,
    hash_bits: int = 20,
    depth: int = 100_000,
) -> SpinResult:
    """Verify ``model_text`` (from :func:`to_promela`) with SPIN inside ``workdir``.

    Compiles pan once (``gcc <optimize> -DSAFETY -DNOREDUCE -DMEMLIM=<memlim_mb>``,
    never bitstate) and runs it three times: ``-E -A`` (ignore both kinds of
    error) for the full state and transition counts and the memory, ``-A`` for
    invalid end states (deadlocks) and ``-E`` for assertion violations; the last
    two stop at their first error.  The depth bound (``-m``) starts at ``depth``
    and grows tenfold whenever pan reports it too small, so no search is ever
    truncated.  ``hash_bits`` (pan ``-w``) affects speed and memory, never the
    counts.  ``timeout`` bounds all the commands together.  ``seconds`` is
    spin -a + gcc + the counting search, ``search_seconds`` that search alone
    (with pan's start-up, e.g. allocating the hash table).  Raises
    :class:`SpinError` (a RuntimeError) naming the command and its output.
    """
    start = time.monotonic()
    deadline = start + timeout
    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / "model.pml").write_text(model_text, encoding="utf-8")
    _run(["spin", "-a", "model.pml"], workdir, deadline)
    declared = re.search(r"^(?:byte|short) robot\[(\d+)\]", model_text, re.M)
    vectorsz = max(1024, 2 * int(declared.group(1)) + 256) if declared else 1024
    _run(
        [
            "gcc",
            optimize,
            "-DSAFETY",
            "-DNOREDUCE",
            f"-DMEMLIM={memlim_mb}",
            f"-DVECTORSZ={vectorsz}",
            "-w",
            "-o",
            "pan",
            "pan.c",
        ],
        workdir,
        deadline,
    )
    searching = time.monotonic()
    full, depth = _search(["-E", "-A"], workdir, deadline, depth, hash_bits)
    done = time.monotonic()
    ends, depth = _search(["-A"], workdir, deadline, depth, hash_bits)
    asserts, _ = _search(["-E"], workdir, deadline, depth, hash_bits)
    return SpinResult(
        states=full.states,
        transitions=full.transitions,
        deadlock=ends.deadlock,
        violation=asserts.violation,
        seconds=done - start,
        memory_mb=full.memory_mb,
        search_seconds=done - searching,
    )
