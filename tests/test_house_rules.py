"""Rules of the test suite itself that a linter does not check."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_no_compound_assert() -> None:
    """``assert a and b`` says only that one of them failed: each part is its own assert, so the failure names it."""
    found = []
    for path in sorted(TESTS.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Assert) and isinstance(node.test, ast.BoolOp) and isinstance(node.test.op, ast.And):
                found.append(f"{path.relative_to(TESTS)}:{node.lineno}")
    assert found == []
