"""Hostile specs: whatever the document, the loader answers with a Spec or one short SpecError line.

More than 10,000 documents from a seeded generator: the classes that once gave
tracebacks, hangs or a MemoryError (tags, merge keys, aliases and alias bombs,
deep nesting, huge integers, ``1e400`` where an integer goes, lone surrogates,
unhashable keys, names ending in a newline, a 10 MB value, 10,000 transitions)
and random mutations of the shipped specs (byte flips, line deletions and
duplications, value swaps, truncations, hostile snippets spliced in).  Each is
loaded in-process within a CPU-time bound; the worst classes also run through
the real ``swarmrt check`` process, whose peak memory is measured.
"""

from __future__ import annotations

import random
import re
import subprocess
import sys
import textwrap
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from swarmrt.core.errors import SpecError
from swarmrt.core.spec import load_spec, parse_spec

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "robots" / "specs").glob("*.yaml"))
CASES = 10_400
CPU_S = 2.0  # per document
MAX_LINE = 400  # characters of an error line, file name included
MAX_RSS_MB = 200

MINIMAL = "name: t\nrobots: 2\ninitial: a\nstates: [a, b]\ntransitions:\n  - {from: a, event: go, to: b}\n"


def _bomb(width: int, depth: int) -> str:
    lines = [f"a0: &a0 [{', '.join(['x'] * width)}]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]" for i in range(1, depth)]
    return "\n".join(lines) + "\n"


def _many_transitions(n: int) -> str:
    states = ", ".join(f"s{i}" for i in range(n + 1))
    rows = "".join(f"  - {{from: s{i}, event: e{i}, to: s{i + 1}}}\n" for i in range(n))
    return f"name: big\nrobots: 2\ninitial: s0\nstates: [{states}]\ntransitions:\n{rows}"


TAGS = [
    "!!python/name:os.system",
    "!!python/object/apply:os.system ['true']",
    "!!python/object/new:dict",
    "!!int abc",
    "!!int 12",
    "!!float x",
    "!!binary AAAA",
    "!!set {a, b}",
    "!!omap [a: 1]",
    "!!timestamp nope",
    "!foo bar",
    "!<tag:x> y",
    "!!str s",
    "!!null ''",
    "!!bool maybe",
]
SNIPPETS = [
    "<<: {robots: 5}",
    "? [a, b]\n: 1",
    "{[a]: 1}: 2",
    "? {a: 1}\n: 2",
    "x: &a [*a]",
    "&a x: *a",
    "robots: 1e400",
    "robots: .inf",
    "robots: .nan",
    "robots: -.inf",
    "robots: 0x" + "f" * 40,
    "robots: 1_000_000_000_000_000_000_000",
    "robots: 190:20:30:10:10:10:10:10:10:10",
    'name: "\\udc80"',
    'name: "\\ud800x"',
    'states: ["idle\\n", x]',
    'states: ["a\\u0000"]',
    'initial: "a\\tb"',
    "name: =",
    "name: <<",
    "name: 2001-13-45",
    "name: 2001-12-14t21:59:43.10-05:00",
    "---\nname: two",
    "...",
    "%YAML 1.1\n---",
    "%TAG ! tag:evil.com,2000:\n---",
    "name: \ufeffx",
    "timing: {p: {'a->b': [.nan, 1]}}",
    "timing: {p: {'a->b': [-1, .inf]}}",
    "timing: {p: {'a->b->c': [1, 1]}}",
    "invariants: [{name: i, at_most: 1e400, of: [a]}]",
    "invariants: [{name: i, at_most: -1, of: []}]",
    "progress: [[], {}]",
    "channels: {c: [broadcast]}",
    "consensus: {trigger: [x]}",
]


def _hostile(rng: random.Random) -> str:
    """One document of the known hostile classes, with random sizes and places."""
    kind = rng.randrange(14)
    if kind == 0:
        return f"name: {rng.choice(TAGS)}\nrobots: 2\n"
    if kind == 1:
        return MINIMAL + rng.choice(["robots", "invariants", "timing"]) + f": {rng.choice(TAGS)}\n"
    if kind == 2:
        return _bomb(rng.randint(2, 12), rng.randint(2, 12))
    if kind == 3:
        depth = rng.randint(17, 3000)
        if rng.random() < 0.5:
            return "name: " + "[" * depth + "]" * depth + "\n"
        return "".join("  " * i + f"k{i}:\n" for i in range(min(depth, 400)))
    if kind == 4:
        digits = rng.randint(19, 6000)
        return MINIMAL.replace("robots: 2", "robots: " + "".join(rng.choice("123456789") for _ in range(digits)))
    if kind == 5:
        return MINIMAL.replace("robots: 2", "robots: " + rng.choice(["1e400", "-1e400", ".inf", ".nan", "2.5", "-3"]))
    if kind == 6:
        code = rng.randint(0xD800, 0xDFFF)
        return MINIMAL.replace("name: t", f'name: "\\u{code:04x}"')
    if kind == 7:
        return MINIMAL + rng.choice(["? [a]\n: 1\n", "? {b: 1}\n: 2\n", "{[a]: 1}: 2\n"])
    if kind == 8:
        end = rng.choice(["\\n", "\\r", "\\t", "\\x00", " ", "\\x1b[31m", "-", "é"])
        return MINIMAL.replace("states: [a, b]", f'states: ["a{end}", b]')
    if kind == 9:
        return MINIMAL.replace("name: t", "name: " + "x" * rng.randint(4097, 200_000))
    if kind == 10:
        return MINIMAL + "".join(f"{rng.choice(SNIPPETS)}\n" for _ in range(rng.randint(1, 3)))
    if kind == 11:
        return MINIMAL.replace("robots: 2", "robots: 2\nrobots: 3")  # a duplicate key
    if kind == 12:
        return rng.choice(["", "---", "[]", "42", "~", "'just text'", "- a\n- b", "a: b: c", "\t\t", "{", "]"])
    return rng.choice(SNIPPETS) + "\n" + MINIMAL


def _mutant(rng: random.Random, base: bytes) -> bytes:
    """A random mutation of a shipped spec."""
    lines = base.split(b"\n")
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(7)
        if op == 0 and base:  # byte flips
            data = bytearray(b"\n".join(lines))
            for _ in range(rng.randint(1, 8)):
                data[rng.randrange(len(data))] = rng.randrange(256)
            lines = bytes(data).split(b"\n")
        elif op == 1 and lines:
            del lines[rng.randrange(len(lines))]
        elif op == 2 and lines:
            i = rng.randrange(len(lines))
            lines[i:i] = [lines[i]] * rng.randint(1, 3)
        elif op == 3:  # swap two values (the token after ": " or inside a flow mapping)
            text = b"\n".join(lines)
            tokens = list(re.finditer(rb"(?<=: )[^,}\]\n#]+", text))
            if len(tokens) >= 2:
                a, b = sorted(rng.sample(tokens, 2), key=lambda m: m.start())
                text = text[: a.start()] + b.group() + text[a.end() : b.start()] + a.group() + text[b.end() :]
            lines = text.split(b"\n")
        elif op == 4:
            text = b"\n".join(lines)
            lines = text[: rng.randrange(len(text) + 1)].split(b"\n")
        elif op == 5 and lines:
            snippet = rng.choice(SNIPPETS + TAGS).encode("utf-8", "surrogatepass")
            lines.insert(rng.randrange(len(lines) + 1), snippet)
        elif op == 6 and lines:  # replace a token by a hostile scalar
            i = rng.randrange(len(lines))
            hostile = rng.choice([b"1e400", b".nan", b"-1", b"9" * 30, b"*x", b"&x y", b"!!int z", b'"a\\n"', b"<<"])
            lines[i] = re.sub(rb"(?<=: )[^,}\]\n#]+", lambda _m, h=hostile: h, lines[i], count=1)
    return b"\n".join(lines)


def _documents(seed: int, n: int) -> Iterator[tuple[str, bytes]]:
    rng = random.Random(seed)
    bases = [p.read_bytes() for p in SHIPPED]
    for i in range(n):
        if i % 2 == 0:
            yield "hostile", _hostile(rng).encode("utf-8", "surrogatepass")
        else:
            yield "mutant", _mutant(rng, rng.choice(bases))


def _outcome(load: Callable[[], object]) -> tuple[str, float]:
    """'ok', 'error: <line>' or 'crash: <what>', and the CPU seconds the load took."""
    t0 = time.process_time()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load()
        result = "ok"
    except SpecError as exc:
        result = f"error: {exc}"
    except BaseException as exc:
        result = f"crash: {type(exc).__name__}: {str(exc)[:200]}"
    return result, time.process_time() - t0


@pytest.mark.timeout(300)  # about 10 s on two busy cores; the old loader did not finish in 900 s
def test_ten_thousand_hostile_specs_give_one_short_line_each(tmp_path: Path) -> None:
    """In-process: 0 tracebacks, each load within CPU_S, each error one line of at most MAX_LINE characters."""
    file = tmp_path / "spec.yaml"
    crashes: list[str] = []
    slow: list[str] = []
    long_lines: list[str] = []
    kinds = {"ok": 0, "error": 0}
    started = time.monotonic()
    for i, (cls, data) in enumerate(_documents(seed=22, n=CASES)):
        if i % 4 == 1:  # a share of the documents go through the file reader (bytes, UTF-8 decoding)
            file.write_bytes(data)
            result, cpu = _outcome(lambda: load_spec(file))
        else:
            text = data.decode("utf-8", "surrogateescape")
            result, cpu = _outcome(lambda text=text: parse_spec(text, file="spec.yaml"))
        label = f"#{i} {cls} {data[:80]!r}"
        if result.startswith("crash"):
            crashes.append(f"{label}: {result}")
        else:
            kinds[result.split(":")[0]] += 1
        if cpu > CPU_S:
            slow.append(f"{label}: {cpu:.2f} s")
        if result.startswith("error") and ("\n" in result or len(result) > MAX_LINE):
            long_lines.append(f"{label}: {len(result)} characters: {result[:200]!r}")
    assert not crashes, f"{len(crashes)} crashes, e.g.\n" + "\n".join(crashes[:10])
    assert not slow, f"{len(slow)} slow loads, e.g.\n" + "\n".join(slow[:10])
    assert not long_lines, f"{len(long_lines)} long or multi-line errors, e.g.\n" + "\n".join(long_lines[:10])
    assert kinds["error"] > CASES // 2, kinds
    assert kinds["ok"] > 0, kinds  # the generator reaches both outcomes
    assert time.monotonic() - started < 120


WORST = {
    "alias-bomb": _bomb(9, 9),
    "recursive-alias": "name: &a [*a]\n",
    "deep": "name: " + "[" * 100_000 + "]" * 100_000 + "\n",
    "ten-mb-value": "name: " + "x" * 10_000_000 + "\n",
    "big-integer": MINIMAL.replace("robots: 2", "robots: " + "9" * 5000),
    "many-transitions": _many_transitions(10_000),
}


@pytest.mark.parametrize("name", sorted(WORST))
def test_worst_classes_are_bounded_in_time_and_memory(name: str) -> None:
    """Peak allocation under tracemalloc stays far below MAX_RSS_MB, CPU time below CPU_S."""
    import tracemalloc

    text = WORST[name]
    tracemalloc.start()
    try:
        result, cpu = _outcome(lambda: parse_spec(text, file=f"{name}.yaml"))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert not result.startswith("crash"), result
    assert peak < MAX_RSS_MB * 2**20 - len(text) * 2, f"{name}: peak {peak / 2**20:.0f} MB"
    # tracemalloc slows allocation down several times: the bound here is generous, the CPU_S bound is in-process
    assert cpu < 5 * CPU_S, f"{name}: {cpu:.2f} s"
    if name == "many-transitions":
        assert result == "ok"
    else:
        assert result.startswith(f"error: {name}.yaml"), result


_MEASURE = textwrap.dedent(
    """
    import resource, subprocess, sys
    p = subprocess.run([sys.executable, "-m", "swarmrt", "check", sys.argv[1]], capture_output=True, text=True,
                       timeout=120)
    sys.stdout.write(f"{p.returncode}\\n{resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}\\n{p.stderr}")
    """
)


@pytest.mark.parametrize("name", ["alias-bomb", "deep", "ten-mb-value", "big-integer", "recursive-alias"])
def test_swarmrt_check_process_on_the_worst_classes(tmp_path: Path, name: str) -> None:
    """The real program: exit 2, one line on stderr, no traceback, its peak RSS below MAX_RSS_MB."""
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(WORST[name], encoding="utf-8")
    out = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(spec)], capture_output=True, text=True, timeout=180, cwd=ROOT
    )
    code, rss_kb, stderr = out.stdout.split("\n", 2)
    assert int(code) == 2, stderr
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"swarmrt: error: {spec}"), stderr
    assert len(lines[0]) < MAX_LINE + len(str(spec)), lines[0]
    assert int(rss_kb) < MAX_RSS_MB * 1024, f"{name}: peak RSS {int(rss_kb) / 1024:.0f} MB"
