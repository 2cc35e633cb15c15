"""Differential test: SPIN on the Promela export against swarmrt's own checker.

For a few hundred random valid specs at k = 2..4 robots, three independent
implementations of the semantics must agree: SPIN (on :func:`to_promela`), the
checker (:func:`swarmrt.verify.checker.check`, symmetry off and on) and a brute-force
breadth-first search written here from the semantics in a dozen lines.
They agree on the reachable meta-states, the steps, deadlock and violation;
with symmetry on, the checker's states are the orbits (multisets) of the
reachable meta-states and its verdicts are unchanged.
"""

from __future__ import annotations

import itertools
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from harness.strategies import dump_spec, specs
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmrt.core.spec import Action, ChannelKind, Spec, load_spec
from swarmrt.verify.checker import check
from swarmrt.verify.promela import run_spin, to_promela

ROOT = Path(__file__).resolve().parent.parent
FLAWED = load_spec(ROOT / "robots" / "specs" / "paper_flawed.yaml")

skip_without_spin = pytest.mark.skipif(
    shutil.which("spin") is None and not os.environ.get("SWARMRT_REQUIRE_SPIN"),
    reason="SPIN is not installed (Debian: apt-get install spin)",
)

Meta = tuple[str, ...]


def reference(spec: Spec, k: int) -> tuple[set[Meta], int, bool, bool]:
    """Reachable meta-states, steps, deadlock?, violation? -- straight from the semantics."""

    def successors(m: Meta) -> list[Meta]:
        out: list[Meta] = []
        for i, t in itertools.product(range(k), spec.transitions):
            if t.src != m[i] or t.action is Action.RECEIVE:
                continue
            if t.action is Action.EVENT:
                out.append((*m[:i], t.dst, *m[i + 1 :]))
                continue
            rx = [
                [u for u in spec.transitions if u.action is Action.RECEIVE and u.label == t.label and u.src == m[j]]
                for j in range(k)
            ]
            others = [j for j in range(k) if j != i]
            if spec.channels[t.label] is ChannelKind.BROADCAST:
                choices = list(itertools.product(*(rx[j] for j in others)))
                groups = [list(zip(others, c, strict=True)) for c in choices]
            else:
                groups = [[(j, u)] for j in others for u in rx[j]]
            for group in groups:
                nxt = list(m)
                nxt[i] = t.dst
                for j, u in group:
                    nxt[j] = u.dst
                out.append(tuple(nxt))
        return out

    init: Meta = (spec.initial,) * k
    seen, frontier, steps, deadlock = {init}, [init], 0, False
    while frontier:
        m = frontier.pop()
        nxt = successors(m)
        steps += len(nxt)
        deadlock = deadlock or not nxt
        for n in nxt:
            if n not in seen:
                seen.add(n)
                frontier.append(n)
    violation = any(sum(s in inv.of for s in m) > inv.at_most for m in seen for inv in spec.invariants)
    return seen, steps, deadlock, violation


def compare(spec: Spec, k: int, workdir: Path) -> None:
    got = run_spin(to_promela(spec, k), workdir, timeout=120, optimize="-O0", hash_bits=12)
    seen, steps, deadlock, violation = reference(spec, k)
    off = check(spec, robots=k, symmetry=False)
    on = check(spec, robots=k, symmetry=True)
    off_violation = any(v is not None for v in off.violations.values())
    table: dict[str, tuple[int | bool, ...]] = {
        "spin": (got.states, got.transitions, got.deadlock, got.violation),
        "reference": (len(seen), steps, deadlock, violation),
        "swarmrt symmetry off": (off.states, off.transitions, off.deadlock is not None, off_violation),
    }
    orbits = len({tuple(sorted(m)) for m in seen})
    sym = (on.states, on.deadlock is not None, any(v is not None for v in on.violations.values()))
    table["swarmrt symmetry on: (orbits, deadlock, violation)"] = sym
    rows = "".join(f"  {name} = {row}\n" for name, row in table.items())
    why = f"k={k}, (states, transitions, deadlock, violation):\n{rows}{dump_spec(spec)}"
    assert table["spin"] == table["reference"], "SPIN disagrees with the reference search\n" + why
    assert table["swarmrt symmetry off"] == table["spin"], "swarmrt disagrees with SPIN\n" + why
    assert sym == (orbits, deadlock, violation), "swarmrt with symmetry disagrees\n" + why


@pytest.mark.spin
@skip_without_spin
@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_flawed_spec(k: int, tmp_path: Path) -> None:
    compare(FLAWED, k, tmp_path)


@pytest.mark.spin
@skip_without_spin
@pytest.mark.timeout(600)
def test_spin_agrees_with_swarmrt_on_random_specs(tmp_path: Path) -> None:
    compared: set[tuple[str, int]] = set()

    @settings(
        max_examples=300, derandomize=True, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
    )
    @given(spec=st.one_of(specs(), specs(min_channels=1, min_transitions=3)), k=st.sampled_from([2, 3, 4]))
    def one(spec: Spec, k: int) -> None:
        with tempfile.TemporaryDirectory(dir=tmp_path) as workdir:
            compare(spec, k, Path(workdir))
        compared.add((dump_spec(spec), k))

    one()
    assert len(compared) >= 200, f"only {len(compared)} distinct (spec, k) pairs were compared"
