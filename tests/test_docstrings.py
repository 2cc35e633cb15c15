"""Every public definition says what it is for: a docstring on each, and constructors document their parameters.

The rule, checked with :mod:`ast` over every module under ``swarmrt/``, ``robots/`` and ``world/``:

- each public (name not starting with ``_``) class and function defined at module level, and each
  public method of such a class, has a docstring; ``@overload`` stubs and property setters and
  deleters are exempt (the property's getter carries the docstring);
- a public class whose own ``__init__`` takes parameters besides ``self`` names each of them, as a
  word, in the class docstring or the ``__init__`` docstring;
- a public dataclass or NamedTuple documents each public field it takes as a constructor
  parameter (``ClassVar`` and ``field(init=False)`` excluded) by a comment on the field's lines
  or by naming it, as a word, in the class docstring.

Definitions nested in functions, or under module-level ``if``/``try``, are not checked.

Many modules are being documented piece by piece, so :data:`PENDING` lists those not yet
covered.  It is a ratchet: a module outside it must pass, and a module in it that has become
complete fails too, until it is removed from the set.  The set only shrinks.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("swarmrt", "robots", "world")

# Modules (paths from the repository root) whose public definitions are not all documented yet.
PENDING: frozenset[str] = frozenset({})


def _modules() -> list[str]:
    return sorted(str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _public(name: str) -> bool:
    return not name.startswith("_")


def _decorator_names(node: ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) -> list[str]:
    names = []
    for d in node.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        if isinstance(target, ast.Name):
            names.append(target.id)
        elif isinstance(target, ast.Attribute):
            names.append(target.attr)
    return names


def _exempt(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return bool({"overload", "setter", "deleter"} & set(_decorator_names(fn)))


def _names_word(doc: str, name: str) -> bool:
    return re.search(rf"(?<![\w]){re.escape(name)}(?![\w])", doc) is not None


def _is_record(cls: ast.ClassDef) -> bool:
    """A dataclass or a NamedTuple: its annotated fields are its constructor's parameters."""
    if "dataclass" in _decorator_names(cls):
        return True
    for base in cls.bases:
        if (isinstance(base, ast.Name) and base.id == "NamedTuple") or (
            isinstance(base, ast.Attribute) and base.attr == "NamedTuple"
        ):
            return True
    return False


def _callee(call: ast.Call) -> str:
    f = call.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""


def _init_field(stmt: ast.AnnAssign) -> bool:
    ann = ast.unparse(stmt.annotation)
    if "ClassVar" in ann or ann.strip("'\"") == "KW_ONLY":
        return False
    value = stmt.value
    if isinstance(value, ast.Call) and _callee(value) == "field":
        for kw in value.keywords:
            if kw.arg == "init" and isinstance(kw.value, ast.Constant) and kw.value.value is False:
                return False
    return True


def _comment_lines(source: str) -> set[int]:
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            lines.add(tok.start[0])
    return lines


def _class_problems(path: str, cls: ast.ClassDef, comments: set[int]) -> Iterator[str]:
    doc = ast.get_docstring(cls)
    if doc is None:
        yield f"{path}:{cls.lineno}: class {cls.name}: no docstring"
    for item in cls.body:
        if not isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        if item.name == "__init__":
            documented = (doc or "") + "\n" + (ast.get_docstring(item) or "")
            args = item.args
            params = [*args.posonlyargs, *args.args, *args.kwonlyargs]
            params = params[1:] if params and params[0].arg in ("self", "cls") else params
            params += [a for a in (args.vararg, args.kwarg) if a is not None]
            for p in params:
                if not _names_word(documented, p.arg):
                    yield f"{path}:{item.lineno}: {cls.name}.__init__: parameter {p.arg!r} not documented"
        elif _public(item.name) and not _exempt(item) and ast.get_docstring(item) is None:
            yield f"{path}:{item.lineno}: {cls.name}.{item.name}: no docstring"
    if not _is_record(cls):
        return
    for stmt in cls.body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        name = stmt.target.id
        if not _public(name) or not _init_field(stmt):
            continue
        commented = not comments.isdisjoint(range(stmt.lineno, (stmt.end_lineno or stmt.lineno) + 1))
        if not commented and not _names_word(doc or "", name):
            yield f"{path}:{stmt.lineno}: {cls.name}.{name}: field neither commented nor named in the docstring"


def _problems(path: str) -> Iterator[str]:
    """What ``path`` leaves undocumented, one line each: where, which definition, what is missing."""
    source = (ROOT / path).read_text(encoding="utf-8")
    comments = _comment_lines(source)
    for node in ast.parse(source).body:
        if not _public(getattr(node, "name", "_")):
            continue
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            if not _exempt(node) and ast.get_docstring(node) is None:
                yield f"{path}:{node.lineno}: {node.name}: no docstring"
        elif isinstance(node, ast.ClassDef):
            yield from _class_problems(path, node, comments)


MODULES = _modules()


def test_pending_names_existing_modules() -> None:
    assert sorted(PENDING - set(MODULES)) == [], "remove modules that no longer exist from PENDING"


@pytest.mark.parametrize("path", MODULES)
def test_public_definitions_are_documented(path: str) -> None:
    problems = list(_problems(path))
    if path in PENDING:
        assert problems, f"{path} is now fully documented: remove it from PENDING"
    else:
        assert problems == [], "\n".join(["missing documentation:", *problems])
