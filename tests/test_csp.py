"""The CSP views of a spec: the paper's equations and the CSPm script for FDR4."""

from __future__ import annotations

import itertools
import re
import warnings
from pathlib import Path

import pytest

from swarmrt.core.errors import SpecError, UsageError
from swarmrt.core.spec import Action, ChannelKind, Spec, load_spec, parse_spec
from swarmrt.verify.checker import check
from swarmrt.verify.csp import csp_equations, inlined_states, to_cspm

FLAWED = Path(__file__).resolve().parents[1] / "robots" / "specs" / "paper_flawed.yaml"
PAPER_PROCESSES = {"idle": "R", "path_finding": "P", "path_following": "F"}
PAPER_EVENTS = {"locate": "l", "detect": "d", "reject": "¬d", "transported": "t"}


def flawed() -> Spec:
    return load_spec(FLAWED)


def spec_of(text: str) -> Spec:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unreachable states are fine for rendering
        return parse_spec(text)


# A unicast hand-over: idle robots wait for the token, work, check, hand it on.
UNICAST = """
name: relay
robots: 2
initial: idle
states: [idle, working, checking, handing_over]
channels: {token: unicast}
transitions:
  - {from: idle, receive: token, to: working}
  - {from: working, event: finish, to: checking}
  - {from: checking, event: ok, to: handing_over}
  - {from: checking, event: retry, to: working}
  - {from: handing_over, send: token, to: idle}
invariants:
  - {name: one token, at_most: 1, of: [working, checking, handing_over]}
"""

# A state (idle) with two events, a broadcast send, a broadcast receive, and a unicast.
MIXED = """
name: mixed
robots: 3
initial: idle
states: [idle, sleeping, scanning, leader, follower, lost]
channels: {claim: broadcast, ack: unicast}
transitions:
  - {from: idle, event: rest, to: sleeping}
  - {from: sleeping, event: wake, to: idle}
  - {from: idle, event: scan, to: scanning}
  - {from: idle, send: claim, to: leader}
  - {from: idle, receive: claim, to: follower}
  - {from: scanning, send: ack, to: idle}
  - {from: scanning, event: stop, to: idle}
  - {from: follower, send: ack, to: idle}
  - {from: leader, receive: ack, to: leader}
  - {from: leader, event: fail, to: lost}
invariants:
  - {name: one-leader, at_most: 1, of: [leader]}
  - {name: few-followers, at_most: 2, of: [follower]}
  - {name: anything, at_most: 3, of: [idle]}
"""


# --------------------------------------------------------------------------- equations


def test_flawed_spec_prints_like_eq_2() -> None:
    assert csp_equations(flawed()) == (
        "R = (l → (d → P ⊓ r → R)) □ (path?p → F)\n"
        "P = (path!p → F)\n"
        "F = (t → R)\n"
        "\n"
        "where R: idle, P: path_finding, F: path_following; detection is inlined in R\n"
        "      l: locate, d: detect, r: reject, t: transported\n"
        "      path!p / path?p: send / receive on the broadcast channel path\n"
        "events l, d, r, t are internal: hidden (\\) in the CSP view\n"
    )


def test_paper_names_reproduce_eq_2() -> None:
    text = csp_equations(flawed(), process_names=PAPER_PROCESSES, event_names=PAPER_EVENTS)
    assert text.splitlines()[:3] == [
        "R = (l → (d → P ⊓ ¬d → R)) □ (path?p → F)",
        "P = (path!p → F)",
        "F = (t → R)",
    ]
    assert "events l, d, ¬d, t are internal: hidden (\\) in the CSP view" in text
    paper = csp_equations(
        flawed(), process_names=PAPER_PROCESSES, event_names=PAPER_EVENTS, channel_names={"path": "c"}, legend=False
    )
    assert paper == "R = (l → (d → P ⊓ ¬d → R)) □ (c?p → F)\nP = (c!p → F)\nF = (t → R)\n"


def test_unicast_spec() -> None:
    assert csp_equations(spec_of(UNICAST)) == (
        "R = (token?t → W)\n"
        "W = (f → (o → H ⊓ r → W))\n"
        "H = (token!t → R)\n"
        "\n"
        "where R: idle, W: working, H: handing_over; checking is inlined in W\n"
        "      f: finish, o: ok, r: retry\n"
        "      token!t / token?t: send / receive on the unicast channel token\n"
        "events f, o, r are internal: hidden (\\) in the CSP view\n"
    )


def test_state_with_events_send_and_receive() -> None:
    text = csp_equations(spec_of(MIXED), legend=False)
    assert text == (
        "R = ((r → (w → R)) ⊓ (s → S)) □ (claim!c → L) □ (claim?c → F)\n"
        "S = (st → R) □ (ack!a → R)\n"
        "L = (f → STOP) □ (ack?a → L)\n"
        "F = (ack!a → R)\n"
    )
    legend = csp_equations(spec_of(MIXED)).splitlines()[5:]
    assert legend[0] == (
        "where R: idle, S: scanning, L: leader, F: follower; sleeping is inlined in R; lost is inlined in L"
    )
    assert legend[1] == "      r: rest, w: wake, s: scan, st: stop, f: fail"


def test_inlined_states_rule() -> None:
    assert inlined_states(flawed()) == {"detection": "idle"}
    assert inlined_states(flawed(), keep=["detection"]) == {}
    # path_finding is entered by one event only, but it sends: a state of the CSP view
    assert "path_finding" not in inlined_states(flawed())
    named = csp_equations(flawed(), process_names={"detection": "D"}, legend=False)
    assert named.splitlines()[:2] == ["R = (l → D) □ (path?p → F)", "D = (d → P) ⊓ (r → R)"]


def test_cycles_and_self_loops_are_not_inlined() -> None:
    spec = spec_of("""
name: loops
robots: 1
initial: start
states: [start, ping, pong, spin]
transitions:
  - {from: start, event: go, to: start}
  - {from: ping, event: there, to: pong}
  - {from: pong, event: back, to: ping}
  - {from: spin, event: again, to: spin}
""")
    assert inlined_states(spec) == {"pong": "ping"}
    assert csp_equations(spec, legend=False) == ("R = (g → R)\nP = (t → (b → P))\nS = (a → S)\n")


def test_name_collisions_are_resolved_deterministically() -> None:
    spec = spec_of("""
name: names
robots: 1
initial: run
states: [run, rest, ready_state, rest_room]
channels: {radio: broadcast}
transitions:
  - {from: run, send: radio, to: rest}
  - {from: rest, receive: radio, to: ready_state}
  - {from: ready_state, receive: radio, to: rest_room}
  - {from: rest_room, receive: radio, to: run}
""")
    first = csp_equations(spec, legend=False)
    assert first.splitlines() == [
        "R = (radio!r → Re)",
        "Re = (radio?r → S)",
        "S = (radio?r → RR)",
        "RR = (radio?r → R)",
    ]
    assert csp_equations(spec, legend=False) == first


def test_bad_name_overrides_are_usage_errors() -> None:
    with pytest.raises(UsageError, match="unknown state 'nowhere'"):
        csp_equations(flawed(), process_names={"nowhere": "N"})
    with pytest.raises(UsageError, match="'X' is given to more than one state"):
        csp_equations(flawed(), process_names={"idle": "X", "path_finding": "X"})
    with pytest.raises(UsageError, match="unknown event 'fly'"):
        csp_equations(flawed(), event_names={"fly": "f"})
    with pytest.raises(UsageError, match="unknown channel 'radio'"):
        csp_equations(flawed(), channel_names={"radio": "c"})
    with pytest.raises(UsageError, match="non-empty name"):
        csp_equations(flawed(), process_names={"idle": "STOP"})


def test_terminal_initial_state_is_stop() -> None:
    spec = spec_of("name: still\nrobots: 1\ninitial: s\nstates: [s]\ntransitions: []\n")
    assert csp_equations(spec) == "R = STOP\n\nwhere R: s\n"


# --------------------------------------------------------------------------- CSPm structure


def strip_comments(text: str) -> str:
    out, depth, i = [], 0, 0
    while i < len(text):
        if text.startswith("{-", i):
            depth, i = depth + 1, i + 2
        elif depth and text.startswith("-}", i):
            depth, i = depth - 1, i + 2
        elif depth:
            out.append("\n" if text[i] == "\n" else " ")
            i += 1
        elif text.startswith("--", i):
            while i < len(text) and text[i] != "\n":
                i += 1
        else:
            out.append(text[i])
            i += 1
    assert depth == 0, "unterminated {- comment"
    return "\n".join(line.rstrip() for line in "".join(out).splitlines())


BUILTINS = {"Union", "union", "diff", "member", "STOP", "Events", "true", "false", "if", "then", "else", "or"}


def check_cspm(text: str) -> dict[str, set[str]]:
    """Structural checks of a generated script; returns what it declares and defines."""
    code = strip_comments(text)
    # brackets nest properly once the refinement and property tokens are set aside
    flat = re.sub(r"\[T=|:\[deadlock free \[F\]\]|:\[divergence free\]", " ", code)
    stack: list[str] = []
    pairs = {")": "(", "]": "[", "}": "{"}
    for ch in flat:
        if ch in "([{":
            stack.append(ch)
        elif ch in ")]}":
            assert stack, f"unbalanced {ch!r}"
            assert stack.pop() == pairs[ch], f"unbalanced {ch!r}"
    assert not stack, f"unclosed {stack}"
    # identifiers as FDR4's lexer reads them: a letter first
    assert not re.search(r"(?<![A-Za-z0-9_])_", flat), "an identifier starts with '_'"
    channels: set[str] = set()
    defined: set[str] = set()
    for line in code.splitlines():
        if not line.strip():
            continue
        if line[0] == " ":
            continue
        m = re.match(r"channel ([\w, ]+?)(?: : (.*))?$", line)
        if m:
            channels |= {c.strip() for c in m.group(1).split(",")}
            continue
        m = re.match(r"(nametype |assert )?(\w+)(\([\w, ]*\))? ", line)
        assert m, f"not a declaration: {line!r}"
        if m.group(1) != "assert ":
            defined.add(m.group(2))
    # a definition that goes on ends its line with '=' or '[]'
    lines = code.splitlines()
    for n, line in enumerate(lines[:-1]):
        if lines[n + 1].startswith("  "):
            assert line.rstrip().endswith(("=", "[]")), f"line {n + 1} continues without an operator: {line!r}"
    # every name applied or asserted on is defined; every event's channel is declared
    for name in re.findall(r"\b([A-Za-z]\w*)\(", code):
        assert name in defined | BUILTINS, f"{name} is used but not defined"
    for m in re.finditer(r"assert (\w+)", code):
        assert m.group(1) in defined
    for m in re.finditer(r"\[T= (\w+)", code):
        assert m.group(1) in defined
    body = "\n".join(line for line in code.splitlines() if not line.startswith("channel "))
    for name in re.findall(r"(?<![\w.])([A-Za-z]\w*)\.(?!\.)", body):
        assert name in channels, f"event of undeclared channel {name}"
    for group in re.findall(r"\{\|(.*?)\|\}", code):
        for name in group.split(","):
            assert name.strip() in channels, f"closure of undeclared channel {name.strip()}"
    return {"channels": channels, "defined": defined}


ROBOT_BRANCH = re.compile(
    r"\((?:\[\] (?:snd|rcv) : diff\(Id, \{i\}\) @ )?(\w+)\.(i|snd)(?:\.(i|rcv))? -> ROBOT_(\w+)\(i, mon\)\)"
)


def robot_transitions(text: str, spec: Spec) -> set[tuple[str, Action, str, str]]:
    """Read the ROBOT_<state> definitions back as (src, action, label, dst)."""
    found = set()
    for m in re.finditer(r"^ROBOT_(\w+)\(i, mon\) =\n((?:  .*\n)+)", text, re.M):
        src = m.group(1)
        for b in ROBOT_BRANCH.finditer(m.group(2)):
            label, first, _, dst = b.groups()
            if first == "snd":
                action = Action.RECEIVE
            elif label in spec.channels:
                action = Action.SEND
            else:
                action = Action.EVENT
            found.add((src, action, label, dst))
    return found


def spec_transitions(spec: Spec) -> set[tuple[str, Action, str, str]]:
    return {(t.src, t.action, t.label, t.dst) for t in spec.transitions}


@pytest.mark.parametrize("source", ["flawed", UNICAST, MIXED])
def test_cspm_is_structurally_sound_and_complete(source: str) -> None:
    spec = flawed() if source == "flawed" else spec_of(source)
    text = to_cspm(spec)
    found = check_cspm(text)
    assert set(spec.events) | set(spec.channels) <= found["channels"]
    assert {f"ROBOT_{s}" for s in spec.states} | {"ROBOT", "SWARM", "A", "Id"} <= found["defined"]
    assert robot_transitions(text, spec) == spec_transitions(spec)
    assert f"nametype Id = {{0..{spec.robots - 1}}}" in text
    assert "assert SWARM :[deadlock free [F]]" in text
    assert "assert SWARM_HIDDEN :[divergence free]" in text


def test_flawed_cspm_for_three_robots() -> None:
    text = to_cspm(flawed(), robots=3)
    check_cspm(text)
    for line in [
        "nametype Id = {0..2}",
        "channel locate, detect, reject, transported : Id",
        "channel path : Id",
        "channel viol_one_path_finder : Id.Id",
        "Internal(i) = {locate.i, detect.i, reject.i, transported.i}",
        "Comm(i) = {| path |}",
        "Viol_one_path_finder(i) = { viol_one_path_finder.g0.g1 | g0 <- Id, g1 <- Id, g0 < g1, member(i, {g0, g1}) }",
        "A(i, mon) = Union({ Internal(i), Comm(i), if mon then Viol_one_path_finder(i) else {} })",
        "ROBOT(i, mon) = ROBOT_idle(i, mon)",
        "SWARM = || i : Id @ [A(i, false)] ROBOT(i, false)",
        "INTERNAL_EVENTS = {| locate, detect, reject, transported |}",
        "SWARM_HIDDEN = SWARM \\ INTERNAL_EVENTS",
        "SWARM_MON = || i : Id @ [A(i, true)] ROBOT(i, true)",
        "INV_one_path_finder = STOP",
        "CHECK_one_path_finder = SWARM_MON \\ diff(Events, {| viol_one_path_finder |})",
        "assert INV_one_path_finder [T= CHECK_one_path_finder",
    ]:
        assert line in text.splitlines(), line
    assert (
        "ROBOT_idle(i, mon) =\n"
        "  (locate.i -> ROBOT_detection(i, mon)) []\n"
        "  ([] snd : diff(Id, {i}) @ path.snd -> ROBOT_path_following(i, mon))\n"
    ) in text
    assert (
        "ROBOT_detection(i, mon) =\n  ((detect.i -> ROBOT_path_finding(i, mon)) |~| (reject.i -> ROBOT_idle(i, mon)))\n"
    ) in text
    assert (
        "ROBOT_path_finding(i, mon) =\n"
        "  (path.i -> ROBOT_path_following(i, mon)) []\n"
        "  (mon & ([] ev : Viol_one_path_finder(i) @ ev -> ROBOT_path_finding(i, mon)))\n"
    ) in text
    assert to_cspm(flawed()) == text  # the spec's own robot count is 3


def test_cspm_robot_count() -> None:
    assert "nametype Id = {0..4}" in to_cspm(flawed(), robots=5)
    one = to_cspm(flawed(), robots=1)
    assert "nametype Id = {0..0}" in one
    assert "channel viol_one_path_finder" not in one  # at most 1 of 1 robot: cannot be violated
    assert "cannot be violated by 1 robots: not checked" in one
    check_cspm(one)
    with pytest.raises(SpecError):
        to_cspm(flawed(), robots=0)


def test_cspm_unicast_pairs_sender_and_receiver() -> None:
    text = to_cspm(spec_of(UNICAST))
    assert "channel token : Id.Id" in text
    assert "Comm(i) = { token.snd.rcv | snd <- Id, rcv <- Id, snd == i or rcv == i }" in text
    assert "  ([] snd : diff(Id, {i}) @ token.snd.i -> ROBOT_working(i, mon))" in text
    assert "([] rcv : diff(Id, {i}) @ token.i.rcv -> ROBOT_idle(i, mon))" in text
    assert "channel viol_one_token : Id.Id" in text


def test_cspm_mixed_choices_and_invariants() -> None:
    text = to_cspm(spec_of(MIXED))
    assert (
        "ROBOT_idle(i, mon) =\n"
        "  ((rest.i -> ROBOT_sleeping(i, mon)) |~| (scan.i -> ROBOT_scanning(i, mon))) []\n"
        "  (claim.i -> ROBOT_leader(i, mon)) []\n"
        "  ([] snd : diff(Id, {i}) @ claim.snd -> ROBOT_follower(i, mon))\n"
    ) in text
    assert "ROBOT_lost(i, mon) =\n  STOP\n" in text
    assert "channel viol_one_leader : Id.Id" in text
    assert "channel viol_few_followers : Id.Id.Id" in text
    assert (
        "Viol_few_followers(i) = { viol_few_followers.g0.g1.g2 | g0 <- Id, g1 <- Id, g2 <- Id, g0 < g1, g1 < g2, "
        "member(i, {g0, g1, g2}) }"
    ) in text
    assert "if mon then Union({ Viol_one_leader(i), Viol_few_followers(i) }) else {}" in text
    assert "-- invariant 'anything' (at most 3 robot(s) in {idle}) cannot be violated by 3 robots" in text
    assert "viol_anything" not in text


def test_cspm_renames_reserved_and_clashing_names() -> None:
    spec = spec_of("""
name: clash
robots: 2
initial: a
states: [a, b]
channels: {Events: broadcast, _wire: unicast}
transitions:
  - {from: a, event: card, to: b}
  - {from: b, event: i, to: a}
  - {from: a, event: g1, to: a}
  - {from: b, send: Events, to: a}
  - {from: a, receive: _wire, to: b}
""")
    text = to_cspm(spec)
    found = check_cspm(text)
    assert {"card_", "i_", "g1_", "Events_", "u_wire"} <= found["channels"]
    assert "-- renamed to avoid CSPm reserved or generated names: card as card_, i as i_, g1 as g1_" in text
    assert "(i_.i -> ROBOT_a(i, mon))" in text


def test_cspm_without_events_or_invariants() -> None:
    spec = spec_of("""
name: chatter
robots: 2
initial: a
states: [a, b]
channels: {c: broadcast}
transitions:
  - {from: a, send: c, to: b}
  - {from: b, receive: c, to: a}
""")
    text = to_cspm(spec)
    check_cspm(text)
    assert "Internal(i) = {}" in text
    assert "INTERNAL_EVENTS = {}" in text
    assert "A(i, mon) = union(Internal(i), Comm(i))" in text
    assert "SWARM_MON =" not in text
    assert spec.channels["c"] is ChannelKind.BROADCAST


def test_structural_checker_catches_breakage() -> None:
    text = to_cspm(flawed())
    with pytest.raises(AssertionError, match="undeclared channel path"):
        check_cspm(text.replace("channel path : Id\n", ""))
    with pytest.raises(AssertionError, match="ROBOT_detection is used but not defined"):
        check_cspm(text.replace("ROBOT_detection(i, mon) =", "ROBOT_gone(i, mon) ="))
    with pytest.raises(AssertionError, match="unbalanced"):
        check_cspm(text.replace("ROBOT(i, mon) = ROBOT_idle(i, mon)", "ROBOT(i, mon) = ROBOT_idle(i, mon))"))
    with pytest.raises(AssertionError, match="continues without an operator"):
        check_cspm(text.replace("ROBOT_detection(i, mon)) []\n", "ROBOT_detection(i, mon))\n", 1))


# --------------------------------------------------------------------------- consensus: the queue in CSPm

CORRECTED = Path(__file__).resolve().parents[1] / "robots" / "specs" / "paper_corrected.yaml"

# A queue with the unusual parts too: a sync sent from outside the candidate state (not
# queued) and a path sent from outside the winner state (the head stays).
ODD_QUEUE = """
name: odd-queue
robots: 3
initial: idle
states: [idle, consensus, leader, waiting, moving]
channels: {sync: broadcast, path: broadcast}
transitions:
  - {from: idle, event: detect, to: consensus}
  - {from: consensus, send: sync, to: leader}
  - {from: consensus, receive: sync, to: waiting}
  - {from: idle, receive: sync, to: waiting}
  - {from: moving, send: sync, to: idle}
  - {from: leader, send: path, to: moving}
  - {from: waiting, receive: path, to: moving}
  - {from: idle, send: path, to: idle}
  - {from: idle, receive: path, to: idle}
  - {from: moving, event: done, to: idle}
consensus: {trigger: detect, state: consensus, sync: sync, winner: leader, follower: waiting, path: path}
"""


def corrected() -> Spec:
    return load_spec(CORRECTED)


QUEUE_BRANCH = re.compile(
    r"\((?:\[\] snd : diff\(Id, \{i\}\) @ )?(?:\[\] (h|w) : (Id|Bool|Behind\(i, snd\)|\{0\.\.\d+\}) @ )?"
    r"(\w+)\.(i|snd)(?:\.(\w+))? -> ROBOT_(\w+)\(i, mon\)\)"
)
QUEUE_STEP = re.compile(r"^  \(\[\] i : Id @ (\w+)\.i(?:\.(\w+))? -> QUEUE\((.+)\)\)(?: \[\])?$")

Event = tuple[str, int, object]


def run_cspm(text: str) -> tuple[int, int, bool]:
    """Explore SWARM of a generated script for broadcast-only specs: (states, transitions, deadlock).

    A small evaluator of exactly the forms to_cspm writes: each ROBOT_<state> branch
    and, with a consensus block, QUEUE(h) with Pos and Behind evaluated as Python
    (their bodies are valid Python expressions).  Every communication needs all k
    robots (the broadcast alphabets) and QUEUE when it is in {| sync, path |}; each
    combination of the robots' matching branches is one transition.
    """
    code = strip_comments(text)
    assert "rcv" not in code, "unicast is not evaluated here"
    m = re.search(r"^nametype Id = \{0\.\.(\d+)\}$", code, re.M)
    assert m
    k = int(m.group(1)) + 1
    ids = range(k)
    internal = set(re.findall(r"(\w+)\.i", re.search(r"^Internal\(i\) = (.*)$", code, re.M).group(1)))
    env: dict[str, object] = {}
    m = re.search(r"^Pos\(h, r\) = (.*)$", code, re.M)
    if m:
        env["Pos"] = eval(f"lambda h, r: {m.group(1)}")
        b = re.search(r"^Behind\(i, snd\) = (?:union\()?\{ h \| h <- Id, (.*?) \}(?:, \{(\d+)\}\))?$", code, re.M)
        assert b
        cond, free = b.group(1), b.group(2)

        def behind(i: int, snd: int) -> set[object]:
            out: set[object] = {h for h in ids if eval(cond, dict(env, h=h, i=i, snd=snd))}
            return out | ({int(free)} if free else set())

        env["Behind"] = behind

    def value(token: str | None, bound: dict[str, object]) -> object:
        if token is None:
            return None
        if token in bound:
            return bound[token]
        return {"true": True, "false": False}.get(token, int(token) if token.isdigit() else token)

    def domain(text: str, i: int, snd: int) -> list[object]:
        if text == "Id":
            return list(ids)
        if text == "Bool":
            return [True, False]
        if text.startswith("Behind"):
            return sorted(env["Behind"](i, snd), key=str)  # type: ignore[operator]
        lo, hi = re.fullmatch(r"\{(\d+)\.\.(\d+)\}", text).groups()  # type: ignore[union-attr]
        return list(range(int(lo), int(hi) + 1))

    robot: dict[str, list[tuple[str | None, str | None, str, str, str | None, str]]] = {}
    for block in re.finditer(r"^ROBOT_(\w+)\(i, mon\) =\n((?:  .*\n)+)", code + "\n", re.M):
        robot[block.group(1)] = [b.groups() for b in QUEUE_BRANCH.finditer(block.group(2))]

    def offers(i: int, state: str) -> list[tuple[Event, str]]:
        out = []
        for var, dom, chan, who, val, dst in robot[state]:
            senders = [i] if who == "i" else [j for j in ids if j != i]
            for snd in senders:
                for x in domain(dom, i, snd) if var else [None]:
                    out.append(((chan, snd, value(val, {var: x} if var else {})), dst))
        return out

    queue: list[tuple[str, str | None, str]] = []
    m = re.search(r"^QUEUE\(h\) =\n((?:  .*\n)+)", code + "\n", re.M)
    if m:
        for line in m.group(1).splitlines():
            q = QUEUE_STEP.match(line)
            assert q, line
            queue.append((q.group(1), q.group(2), q.group(3)))
    swarm = re.search(r"^SWARM = (.*)$", code, re.M).group(1)
    sync_set = set(re.findall(r"\w+", s.group(1))) if (s := re.search(r"\[\| \{\|(.*?)\|\} \|\]", swarm)) else set()

    def queue_moves(h: int, e: Event) -> list[int]:
        return [eval(nxt, {"h": h}) for chan, val, nxt in queue if chan == e[0] and value(val, {"h": h}) == e[2]]

    init_m = re.search(r"^ROBOT\(i, mon\) = ROBOT_(\w+)\(i, mon\)$", code, re.M)
    init = (tuple([init_m.group(1)] * k), 0 if queue else None)
    seen, frontier, transitions, deadlock = {init}, [init], 0, False
    while frontier:
        states, h = frontier.pop()
        succ = []
        offered = [offers(i, states[i]) for i in ids]
        for i in ids:
            for (chan, _, _), dst in offered[i]:
                if chan in internal:
                    succ.append((tuple(dst if j == i else s for j, s in enumerate(states)), h))
        events = {e for off in offered for e, _ in off if e[0] not in internal}
        for e in events:
            options = [[dst for f, dst in offered[j] if f == e] for j in ids]
            heads = queue_moves(h, e) if e[0] in sync_set else [h]
            for combo in itertools.product(*options):
                succ += [(tuple(combo), nh) for nh in heads]
        transitions += len(succ)
        deadlock = deadlock or not succ
        for n in succ:
            if n not in seen:
                seen.add(n)
                frontier.append(n)
    return len(seen), transitions, deadlock


@pytest.mark.parametrize(("source", "ks"), [("corrected", (1, 2, 3, 4)), ("flawed", (2, 3)), (ODD_QUEUE, (1, 2, 3))])
def test_cspm_swarm_explores_like_swarmrt(source: str, ks: tuple[int, ...]) -> None:
    """The generated SWARM, evaluated, reaches swarmrt's csp meta-states by the same steps."""
    spec = (
        {"corrected": corrected, "flawed": flawed}[source]() if source in ("corrected", "flawed") else spec_of(source)
    )
    for k in ks:
        mine = check(spec, robots=k, symmetry=False)
        assert run_cspm(to_cspm(spec, robots=k)) == (mine.states, mine.transitions, mine.deadlock is not None), k


def test_cspm_without_the_queue_guard_explores_more_steps() -> None:
    """Dropping Behind (every robot accepts every head) lets any candidate sync: the evaluator notices."""
    text = to_cspm(corrected(), robots=3)
    assert run_cspm(text)[:2] == (201, 606)
    loose = text.replace("[] h : Behind(i, snd) @", "[] h : Id @")
    assert run_cspm(loose)[:2] == (201, 621)


def test_corrected_cspm_structure() -> None:
    spec = corrected()
    text = to_cspm(spec, robots=3)
    found = check_cspm(text)
    assert {"QUEUE", "Pos", "Behind", "SWARM", "SWARM_MON"} <= found["defined"]
    readback = set()
    for block in re.finditer(r"^ROBOT_(\w+)\(i, mon\) =\n((?:  .*\n)+)", text, re.M):
        for _var, _dom, chan, who, _val, dst in (b.groups() for b in QUEUE_BRANCH.finditer(block.group(2))):
            action = Action.EVENT if chan in spec.events else Action.SEND if who == "i" else Action.RECEIVE
            readback.add((block.group(1), action, chan, dst))
    assert readback == spec_transitions(spec)
    for line in [
        "channel path : Id",
        "channel sync : Id.Id",
        "Pos(h, r) = (r + 3 - h) % 3",
        "Behind(i, snd) = { h | h <- Id, Pos(h, snd) < Pos(h, i) }",
        "SWARM = (|| i : Id @ [A(i, false)] ROBOT(i, false)) [| {| sync, path |} |] QUEUE(0)",
        "SWARM_MON = (|| i : Id @ [A(i, true)] ROBOT(i, true)) [| {| sync, path |} |] QUEUE(0)",
        "assert SWARM :[deadlock free [F]]",
        "assert INV_one_path_finder [T= CHECK_one_path_finder",
    ]:
        assert line in text.splitlines(), line
    assert (
        "QUEUE(h) =\n  ([] i : Id @ sync.i.h -> QUEUE(h)) []\n  ([] i : Id @ path.i -> QUEUE((h + 1) % 3))\n"
    ) in text
    assert (
        "ROBOT_consensus(i, mon) =\n"
        "  ([] h : Id @ sync.i.h -> ROBOT_path_finding(i, mon)) []\n"
        "  ([] snd : diff(Id, {i}) @ [] h : Behind(i, snd) @ sync.snd.h -> ROBOT_awaiting_path(i, mon))\n"
    ) in text
    assert "  ([] snd : diff(Id, {i}) @ [] h : Id @ sync.snd.h -> ROBOT_awaiting_path(i, mon))\n" in text
    assert "{- Consensus: the circular priority queue (consensus -> path_finding / awaiting_path)." in text
    assert "Behind" not in to_cspm(flawed())
    assert "QUEUE" not in to_cspm(flawed())


def test_odd_queue_cspm_tags_unqueued_syncs_and_non_rotating_paths() -> None:
    text = to_cspm(spec_of(ODD_QUEUE), robots=3)
    check_cspm(text)
    lines = text.splitlines()
    for line in [
        "channel sync : Id.{0..3}",
        "channel path : Id.Bool",
        "Behind(i, snd) = union({ h | h <- Id, Pos(h, snd) < Pos(h, i) }, {3})",
        "  ([] i : Id @ sync.i.3 -> QUEUE(h)) []",
        "  ([] i : Id @ path.i.true -> QUEUE((h + 1) % 3)) []",
        "  ([] i : Id @ path.i.false -> QUEUE(h))",
        "  (sync.i.3 -> ROBOT_idle(i, mon))",
        "  (path.i.true -> ROBOT_moving(i, mon))",
        "  ([] snd : diff(Id, {i}) @ [] h : {0..3} @ sync.snd.h -> ROBOT_waiting(i, mon)) []",
        "  ([] snd : diff(Id, {i}) @ [] w : Bool @ path.snd.w -> ROBOT_idle(i, mon))",
    ]:
        assert line in lines, line
    assert "   * A send of sync from another state is not queued: it is sync.i.3, which" in lines


def test_queue_names_are_kept_clear_of_spec_names() -> None:
    spec = spec_of(ODD_QUEUE.replace("detect", "Pos").replace("done", "h"))
    text = to_cspm(spec, robots=2)
    check_cspm(text)
    assert "channel Pos_, h_ : Id" in text
    assert run_cspm(text)[:2] == (30, 54)
    # without a consensus block those names are the spec's own, as before
    plain = spec_of(FLAWED.read_text().replace("locate", "Pos"))
    assert "channel Pos, detect, reject, transported : Id" in to_cspm(plain)


# --------------------------------------------------------------------------- consensus: the equations


def test_consensus_guard_and_follower_names() -> None:
    spec = corrected()
    assert "C = (m & sync!s → P) □ (sync?s → C_s)" in csp_equations(spec)
    named = csp_equations(spec, process_names={"awaiting_path": "W", "consensus": "Q"}, legend=False)
    assert named.splitlines()[1:4] == ["Q = (m & sync!s → P) □ (sync?s → W)", "P = (path!p → F)", "W = (path?p → F)"]
    renamed = csp_equations(spec, event_names={"locate": "m"}, channel_names={"path": "c", "sync": "q"})
    assert "C = (master & q!s → P) □ (q?s → C_s)" in renamed
    assert "      master: the robot is at the head of the queue among the candidates in C" in renamed
    assert "(the queue rotates after each c!p)" in renamed
    text = CORRECTED.read_text()
    for a, b in [
        ("{path: broadcast", "{move: broadcast"),
        ("send: path,", "send: move,"),
        ("path: path}", "path: move}"),
    ]:
        text = text.replace(a, b)
    moved = spec_of(text.replace("receive: path,", "receive: move,"))
    assert "C = (master & sync!s → P) □ (sync?s → C_s)" in csp_equations(moved)  # move!m has the m
    # the candidate's own name shapes the follower's
    assert "K = (m & sync!s → P) □ (sync?s → K_s)" in csp_equations(spec, process_names={"consensus": "K"})
