"""The corrected design's consensus queue, as each export writes it.

The equations are asserted verbatim.  The rule "robot i is the queue's top
candidate" is written three times -- swarmrt's semantics, the Promela ``top<i>``
macros and the CSPm ``Behind`` sets -- and the three must agree on every
configuration.  SPIN's agreement with swarmrt on the whole state space is in
tests/test_promela.py (test_the_corrected_spec_agrees_with_swarmrt and
test_the_queue_guard_matters).
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import pytest

from swarmrt.core.spec import load_spec
from swarmrt.verify.csp import csp_equations, to_cspm
from swarmrt.verify.promela import to_promela
from swarmrt.verify.semantics import ConcreteSystem

CORRECTED = load_spec(Path(__file__).resolve().parents[1] / "robots" / "specs" / "paper_corrected.yaml")

EQUATIONS = (
    "R = (l → (d → C ⊓ r → R)) □ (sync?s → C_s)\n"
    "C = (m & sync!s → P) □ (sync?s → C_s)\n"
    "P = (path!p → F)\n"
    "C_s = (path?p → F)\n"
    "F = (t → R)\n"
)
LEGEND = (
    "where R: idle, C: consensus, P: path_finding, C_s: awaiting_path, F: path_following; detection is inlined in R\n"
    "      l: locate, d: detect, r: reject, t: transported\n"
    "      path!p / path?p: send / receive on the broadcast channel path\n"
    "      sync!s / sync?s: send / receive on the broadcast channel sync\n"
    "      m: the robot is at the head of the queue among the candidates in C (the queue rotates after each path!p)\n"
    "events l, d, r, t are internal: hidden (\\) in the CSP view\n"
)


def test_the_corrected_equations() -> None:
    assert csp_equations(CORRECTED) == EQUATIONS + "\n" + LEGEND
    assert csp_equations(CORRECTED, legend=False) == EQUATIONS


def test_the_corrected_equations_in_the_papers_names() -> None:
    text = csp_equations(
        CORRECTED,
        process_names={"idle": "R", "path_finding": "P", "path_following": "F"},
        event_names={"locate": "l", "detect": "d", "reject": "¬d", "transported": "t"},
        channel_names={"path": "c", "sync": "s"},
    )
    assert text.splitlines()[:5] == [
        "R = (l → (d → C ⊓ ¬d → R)) □ (s?s → C_s)",
        "C = (m & s!s → P) □ (s?s → C_s)",
        "P = (c!p → F)",
        "C_s = (c?p → F)",
        "F = (t → R)",
    ]
    assert (
        "      m: the robot is at the head of the queue among the candidates in C (the queue rotates after each c!p)"
    ) in text.splitlines()


def promela_top(k: int) -> dict[int, str]:
    """The top<i> macros of the Promela export as Python expressions over robot[] and head."""
    text = to_promela(CORRECTED, k)
    macros = dict(re.findall(r"^#define top(\d+) (.*)$", text, re.M))
    assert len(macros) == k
    return {int(i): body.replace("&&", " and ").replace("||", " or ") for i, body in macros.items()}


def cspm_behind(k: int) -> tuple[str, str]:
    text = to_cspm(CORRECTED, robots=k)
    pos = re.search(r"^Pos\(h, r\) = (.*)$", text, re.M)
    behind = re.search(r"^Behind\(i, snd\) = \{ h \| h <- Id, (.*) \}$", text, re.M)
    assert pos
    assert behind
    return pos.group(1), behind.group(1)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_the_three_writings_of_the_queue_rule_agree(k: int) -> None:
    """For every set of candidates and every head: swarmrt's top candidate is the one
    robot whose Promela guard top<i> holds, and the one candidate that every other
    candidate lets sync in CSPm (the head is in Behind(j, i) for each other candidate j)."""
    system = ConcreteSystem(CORRECTED, k)
    cand = system.candidate
    other = system.index["idle"]
    tops = promela_top(k)
    pos_expr, behind_cond = cspm_behind(k)

    def pos(h: int, r: int) -> int:
        return int(eval(pos_expr, {"h": h, "r": r}))

    def behind(i: int, snd: int, h: int) -> bool:
        return bool(eval(behind_cond, {"Pos": pos, "h": h, "i": i, "snd": snd}))

    for members in itertools.product([False, True], repeat=k):
        robot = [cand if m else other for m in members]
        for head in range(k):
            top = system.top_candidate(robot, head)
            env = {"robot": robot, "head": head, "S_consensus": cand}
            assert [i for i in range(k) if eval(tops[i], env)] == ([top] if top >= 0 else [])
            in_cspm = [
                i for i in range(k) if members[i] and all(behind(j, i, head) for j in range(k) if members[j] and j != i)
            ]
            assert in_cspm == ([top] if top >= 0 else [])
