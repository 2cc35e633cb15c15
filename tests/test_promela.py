"""The Promela export: SPIN sees exactly the swarm's meta-state space, no offset."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
from pathlib import Path

import pytest

from swarmrt.core.spec import Spec, Transition, load_spec, parse_spec
from swarmrt.verify.checker import check, explore
from swarmrt.verify.promela import SpinError, SpinResult, run_spin, to_promela
from swarmrt.verify.semantics import ConcreteSystem

ROOT = Path(__file__).resolve().parent.parent
FLAWED = load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml")
CORRECTED = load_spec(ROOT / "robots" / "specs" / "paper_corrected.yaml")
# The corrected design without its consensus block: any candidate may send the sync, no queue.
UNQUEUED = dataclasses.replace(CORRECTED, consensus=None)

# CI sets SWARMRT_REQUIRE_SPIN=1: there a missing SPIN fails the tests instead of skipping them.
skip_without_spin = pytest.mark.skipif(
    shutil.which("spin") is None and not os.environ.get("SWARMRT_REQUIRE_SPIN"),
    reason="SPIN is not installed (Debian: apt-get install spin)",
)


def spin(spec: Spec, k: int, workdir: Path) -> SpinResult:
    return run_spin(to_promela(spec, k), workdir, timeout=120, optimize="-O0", hash_bits=16)


def doc(states: str, transitions: str, *, channels: str = "", invariants: str = "", initial: str = "a") -> Spec:
    text = f"name: t\nrobots: 2\ninitial: {initial}\nstates: [{states}]\n"
    if channels:
        text += f"channels: {{{channels}}}\n"
    text += "transitions:\n" + "".join(f"  - {{{row.strip()}}}\n" for row in transitions.strip().splitlines())
    if invariants:
        text += f"invariants:\n  - {{{invariants}}}\n"
    return parse_spec(text)


# A unicast send and a receive out of the same state.
UNICAST = doc(
    "a, b",
    "from: a, send: c, to: b\nfrom: a, receive: c, to: b",
    channels="c: unicast",
    invariants="name: few-b, at_most: 1, of: [b]",
)
# The same with a broadcast channel.
BROADCAST = doc(
    "a, b",
    "from: a, send: c, to: b\nfrom: a, receive: c, to: b",
    channels="c: broadcast",
    invariants="name: few-b, at_most: 1, of: [b]",
)
# State i has two receive transitions on c (to x and to y) besides the send.
TWO_RECEIVES = doc(
    "i, t, x, y",
    "from: i, send: c, to: t\nfrom: i, receive: c, to: x\nfrom: i, receive: c, to: y",
    channels="c: broadcast",
    invariants="name: one-x, at_most: 1, of: [x]",
    initial="i",
)
TWO_RECEIVES_UNICAST = doc(
    "i, t, x, y",
    "from: i, send: c, to: t\nfrom: i, receive: c, to: x\nfrom: i, receive: c, to: y",
    channels="c: unicast",
    initial="i",
)


# --------------------------------------------------------------------------- the text, no SPIN needed


def test_the_model_is_one_proctype_of_d_step_options_with_no_init_step() -> None:
    text = to_promela(FLAWED, 3)
    assert text.count("proctype") == 1
    assert "active proctype swarm()" in text
    assert not re.search(r"\binit\b\s*\{", text)
    assert "byte robot[3] = S_idle;" in text
    options = [line.strip() for line in text.splitlines() if line.strip().startswith("::")]
    # 3 robots x (4 events + 1 broadcast send with one receive transition per receiver)
    assert len(options) == 15
    assert all(o.startswith(":: d_step {") and "assert(inv0);" in o for o in options)
    assert "end" not in re.sub(r"/\*.*?\*/", "", text, flags=re.S)  # no end label: a stuck loop is a deadlock


def test_broadcast_options_expand_every_combination_of_receive_transitions() -> None:
    text = to_promela(TWO_RECEIVES, 3)
    sends = [line for line in text.splitlines() if "c! " in line]
    assert len(sends) == 3 * 2 * 2  # sender x (x or y) for each of the two receivers
    text = to_promela(TWO_RECEIVES_UNICAST, 3)
    sends = [line for line in text.splitlines() if "c! " in line]
    assert len(sends) == 3 * 2 * 2  # sender x receiver x (x or y)


def test_state_names_that_are_promela_keywords_and_odd_names_are_safe() -> None:
    spec = doc(
        "do, od, robot",
        "from: do, event: go, to: od\nfrom: od, event: skip_, to: robot",
        initial="do",
        invariants="name: 'no */ here', at_most: 0, of: [robot]",
    )
    text = to_promela(spec, 2)
    assert "#define S_do 0" in text
    assert "byte robot[2] = S_do;" in text
    assert "no * / here" in text
    assert "no */" not in text


def test_k1_unicast_send_never_fires_and_an_empty_loop_still_parses() -> None:
    text = to_promela(UNICAST, 1)
    assert ":: false" in text


# --------------------------------------------------------------------------- SPIN


@pytest.mark.spin
@skip_without_spin
def test_flawed_spec_at_k3_has_64_states_a_deadlock_and_a_violation(tmp_path: Path) -> None:
    """All 4^3 combinations are reachable.  Transitions: per robot, over the 64
    meta-states its local state is each of the 4 states 16 times; idle and
    path_following give 1 step, detection 2, path_finding 1 only in the one of
    16 where both others are idle: 16 + 32 + 16 + 1 = 65, times 3 robots = 195.
    Three robots in path_finding is a deadlock; two there break one-path-finder."""
    r = spin(FLAWED, 3, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == (64, 195, True, True)
    assert r.seconds > 0
    assert r.memory_mb > 0


@pytest.mark.spin
@skip_without_spin
@pytest.mark.parametrize(
    ("k", "expected"),
    [
        (1, (1, 0, True, False)),
        (2, (2, 2, True, True)),
        (3, (4, 6, True, True)),
    ],
)
def test_unicast(tmp_path: Path, k: int, expected: tuple[int, int, bool, bool]) -> None:
    """a --c!--> b and a --c?--> b, c unicast, invariant: at most 1 robot in b.

    k=1: nobody to receive, so the initial (a) is the only state and a deadlock.
    k=2: (a,a) -> (b,b) with either robot as the sender: 2 states, 2 transitions;
         (b,b) is stuck and breaks the invariant.
    k=3: from (a,a,a) any of 3 senders with any of 2 receivers (6 transitions)
         leaves one robot in a: (a,b,b), (b,a,b), (b,b,a); the lone a has nobody
         to talk to, so those three are deadlocks and break the invariant: 4 states.
    """
    r = spin(UNICAST, k, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == expected


@pytest.mark.spin
@skip_without_spin
@pytest.mark.parametrize(("k", "expected"), [(1, (2, 1, True, False)), (3, (2, 3, True, True))])
def test_broadcast(tmp_path: Path, k: int, expected: tuple[int, int, bool, bool]) -> None:
    """The same robot on a broadcast channel.  k=1: the send needs no receivers,
    (a) -> (b), 2 states, 1 transition.  k=3: any of the 3 robots sends and the
    other two receive: (a,a,a) -> (b,b,b), 2 states, 3 transitions; (b,b,b) is
    stuck and has 3 > 1 robots in b."""
    r = spin(BROADCAST, k, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == expected


@pytest.mark.spin
@skip_without_spin
@pytest.mark.parametrize(
    ("k", "expected"), [(1, (2, 1, True, False)), (2, (5, 4, True, False)), (3, (13, 12, True, True))]
)
def test_two_receive_transitions_in_one_state(tmp_path: Path, k: int, expected: tuple[int, int, bool, bool]) -> None:
    """i --c!--> t, i --c?--> x, i --c?--> y, c broadcast, at most 1 robot in x.

    Every receiver picks x or y independently, and each pick is its own step.
    k=1: (i) -> (t): 2 states, 1 transition.
    k=2: 2 senders x 2 picks: (t,x), (t,y), (x,t), (y,t): 5 states, 4 transitions.
    k=3: 3 senders x 2 x 2 picks, all 12 distinct (sender position and the two
         picks): 13 states, 12 transitions; (t,x,x) and its kin break one-x.
    Every reached state is stuck (t, x and y have no transitions).
    """
    r = spin(TWO_RECEIVES, k, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == expected


@pytest.mark.spin
@skip_without_spin
def test_two_receive_transitions_unicast(tmp_path: Path) -> None:
    """Unicast, k=3: 3 senders x 2 receivers x (x or y) = 12 transitions to 12
    distinct states, each leaving one robot in i with nobody to talk to: 13
    states, all but the initial deadlocked; no invariant."""
    r = spin(TWO_RECEIVES_UNICAST, 3, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == (13, 12, True, False)


@pytest.mark.spin
@skip_without_spin
def test_a_violation_in_the_initial_state_alone_is_found_without_an_extra_state(tmp_path: Path) -> None:
    """a <-> b by events, at most 1 robot in a, k=2: (a,a), (a,b), (b,a), (b,b);
    only the initial (a,a) breaks the invariant and nothing is stuck."""
    spec = doc(
        "a, b", "from: a, event: go, to: b\nfrom: b, event: back, to: a", invariants="name: few-a, at_most: 1, of: [a]"
    )
    r = spin(spec, 2, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == (4, 8, False, True)


@pytest.mark.spin
@skip_without_spin
def test_a_stuck_initial_state_that_breaks_an_invariant_reports_both(tmp_path: Path) -> None:
    """Only a receive exists, so (a,a) is the one state: deadlocked and 2 > 1 robots in a."""
    spec = doc(
        "a, b", "from: a, receive: c, to: b", channels="c: broadcast", invariants="name: few-a, at_most: 1, of: [a]"
    )
    r = spin(spec, 2, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == (1, 0, True, True)


@pytest.mark.spin
@skip_without_spin
def test_a_clean_spec_reports_no_error(tmp_path: Path) -> None:
    spec = doc("a, b", "from: a, event: go, to: b\nfrom: b, event: back, to: a")
    r = spin(spec, 3, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == (8, 24, False, False)


@pytest.mark.spin
@skip_without_spin
def test_a_broken_model_raises_naming_the_command_and_its_output(tmp_path: Path) -> None:
    with pytest.raises(SpinError) as err:
        run_spin("active proctype p() { this is not promela }", tmp_path, timeout=60)
    assert isinstance(err.value, RuntimeError)
    assert "spin -a model.pml" in str(err.value)
    assert "Error: undeclared variable: this" in str(err.value)
    assert err.value.kind == "failed"


@pytest.mark.spin
@skip_without_spin
def test_a_timeout_is_reported_as_such(tmp_path: Path) -> None:
    with pytest.raises(SpinError) as err:
        run_spin(to_promela(FLAWED, 3), tmp_path, timeout=0.01)
    assert err.value.kind == "timeout"
    assert "timed out" in str(err.value)


@pytest.mark.spin
@skip_without_spin
def test_running_out_of_memory_is_reported_as_such(tmp_path: Path) -> None:
    with pytest.raises(SpinError) as err:
        run_spin(to_promela(FLAWED, 9), tmp_path, timeout=120, optimize="-O0", memlim_mb=8)
    assert err.value.kind == "out of memory"
    assert "MEMLIM" in str(err.value)


@pytest.mark.spin
@skip_without_spin
def test_a_too_small_depth_bound_grows_instead_of_truncating(tmp_path: Path) -> None:
    r = run_spin(to_promela(FLAWED, 4), tmp_path, timeout=120, optimize="-O0", hash_bits=12, depth=5)
    assert (r.states, r.transitions) == (256, 1028)


def test_an_export_too_big_for_spin_is_refused() -> None:
    with pytest.raises(ValueError, match="do options"):
        to_promela(TWO_RECEIVES, 20)  # 20 senders x 2**19 receiver choices
    assert to_promela(FLAWED, 100).count(":: d_step") == 100 * 5


# --------------------------------------------------------------------------- consensus: the circular priority queue


def options(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip().startswith("::")]


def test_a_consensus_block_adds_the_head_the_guard_and_the_rotation() -> None:
    text = to_promela(CORRECTED, 3)
    assert "byte robot[3] = S_idle;\nbyte head = 0;\n" in text
    assert (
        "#define top1 (robot[1] == S_consensus && ((head == 0 && robot[0] != S_consensus) || (head == 1) || "
        "(head == 2 && robot[2] != S_consensus && robot[0] != S_consensus)))"
    ) in text.splitlines()
    opts = options(text)
    # per robot: 3 events + transported, 1 path send (one receive each), 2 x 2 sync sends (consensus or idle receivers)
    assert len(opts) == 3 * (4 + 1 + 4)
    for o in opts:
        robot = re.search(r"/\* r(\d)", o)
        assert robot
        r = robot.group(1)
        sync_from_consensus = f"r{r} sync! #5" in o
        path_from_winner = f"r{r} path! #3" in o
        assert (f"&& top{r} ->" in o) == sync_from_consensus
        assert sync_from_consensus == ("top" in o)
        assert path_from_winner == ("head = (head + 1) % 3;" in o) == ("head" in o)


def test_a_one_robot_queue_has_only_head_0() -> None:
    text = to_promela(CORRECTED, 1)
    assert "#define top0 (robot[0] == S_consensus && ((head == 0)))" in text
    assert "head = (head + 1) % 1;" in text


def test_specs_without_a_consensus_block_have_no_head() -> None:
    for spec in (FLAWED, UNQUEUED):
        text = to_promela(spec, 3)
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        assert "head" not in code
        assert "top" not in code
        assert "Consensus" not in text


class _Unguarded(ConcreteSystem):
    """swarmrt's csp semantics with the queue's head kept (and rotating) but no guard on the sync."""

    def is_queued_sync(self, t: Transition) -> bool:
        return False


def unguarded_model(k: int) -> str:
    """The corrected model with every top<i> weakened to "robot i is a candidate"."""
    text, n = re.subn(
        r"^#define top(\d+) .*$", r"#define top\1 (robot[\1] == S_consensus)", to_promela(CORRECTED, k), flags=re.M
    )
    assert n == k
    return text


@pytest.mark.spin
@skip_without_spin
@pytest.mark.parametrize(("k", "states", "transitions"), [(2, 36, 74), (3, 201, 606), (4, 1040, 4172)])
def test_the_corrected_spec_agrees_with_swarmrt(tmp_path: Path, k: int, states: int, transitions: int) -> None:
    """(robot states, head) tuples, as swarmrt's csp meta-state: no deadlock, one path finder at most."""
    mine = check(CORRECTED, robots=k, symmetry=False)
    assert (mine.states, mine.transitions, mine.deadlock, mine.violations) == (
        states,
        transitions,
        None,
        {"one-path-finder": None},
    )
    r = spin(CORRECTED, k, tmp_path)
    assert (r.states, r.transitions, r.deadlock, r.violation) == (states, transitions, False, False)


@pytest.mark.spin
@skip_without_spin
@pytest.mark.parametrize(
    ("k", "unqueued", "unguarded", "queued"),
    [
        (2, (18, 38), (36, 76), (36, 74)),
        (3, (67, 207), (201, 621), (201, 606)),
        (4, (260, 1060), (1040, 4240), (1040, 4172)),
    ],
)
def test_the_queue_guard_matters(
    tmp_path: Path, k: int, unqueued: tuple[int, int], unguarded: tuple[int, int], queued: tuple[int, int]
) -> None:
    """Two mis-guarded variants, each agreeing with swarmrt on its own semantics and not with the queue.

    Without the consensus block there is no head and any candidate may sync: fewer
    states.  With the head kept but the guard dropped from the model text the same
    (robot states, head) tuples are reached, by more steps: the syncs of candidates
    that are not the queue's top, which the guard removes.
    """
    r = spin(UNQUEUED, k, tmp_path / "unqueued")
    mine = check(UNQUEUED, robots=k, symmetry=False)
    assert (r.states, r.transitions) == (mine.states, mine.transitions) == unqueued
    assert (r.deadlock, r.violation) == (False, False)

    r = run_spin(unguarded_model(k), tmp_path / "unguarded", timeout=120, optimize="-O0", hash_bits=16)
    graph = explore(_Unguarded(CORRECTED, k))
    assert (r.states, r.transitions) == (len(graph.order), graph.transitions) == unguarded
    assert (r.deadlock, r.violation) == (False, False)

    r = spin(CORRECTED, k, tmp_path / "queued")
    assert (r.states, r.transitions) == queued
    assert unqueued != queued != unguarded
