"""The import layering of docs/architecture.md, checked from the code: imports only run downward.

Every import of every module of ``swarmrt``, ``robots``, ``world`` and ``tools`` (at the top of a
module or inside a function) is read with :mod:`ast` and mapped to its layer: a subpackage of
``swarmrt``, or one of the folders beside it.  :data:`ALLOWED` is the table of the architecture
document: what each layer may import.  Nothing imports ``tools``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TREES = ("swarmrt", "robots", "world", "tools")

# layer -> the layers it may import (docs/architecture.md, "The subpackages")
ALLOWED: dict[str, frozenset[str]] = {
    "swarmrt": frozenset({"swarmrt.cli"}),  # swarmrt/__main__.py and the package's own __init__
    "swarmrt.core": frozenset(),
    "swarmrt.wire": frozenset({"swarmrt.core"}),
    "swarmrt.verify": frozenset({"swarmrt.core"}),
    "swarmrt.runtime": frozenset({"swarmrt.core", "swarmrt.wire"}),
    "swarmrt.sim": frozenset({"swarmrt.core", "swarmrt.wire", "swarmrt.runtime", "robots", "world"}),
    "swarmrt.lab": frozenset({"swarmrt.core", "swarmrt.verify", "swarmrt.runtime", "swarmrt.sim"}),
    "swarmrt.ops": frozenset({"swarmrt.core", "swarmrt.wire", "swarmrt.runtime", "swarmrt.sim", "world"}),
    "swarmrt.cli": frozenset(
        {"swarmrt.core", "swarmrt.verify", "swarmrt.runtime", "swarmrt.sim", "swarmrt.lab", "world"}
    ),
    "robots": frozenset({"swarmrt.core", "swarmrt.wire", "swarmrt.runtime", "world"}),
    "world": frozenset({"swarmrt.core", "swarmrt.wire", "swarmrt.runtime"}),
    "tools": frozenset(
        {
            "swarmrt.core",
            "swarmrt.wire",
            "swarmrt.verify",
            "swarmrt.runtime",
            "swarmrt.sim",
            "swarmrt.lab",
            "swarmrt.ops",
            "robots",
            "world",
        }
    ),
}


def layer(module: str) -> str | None:
    """The layer of a dotted module name, or None for a module outside the project."""
    parts = module.split(".")
    if parts[0] not in TREES:
        return None
    if parts[0] == "swarmrt" and len(parts) > 1 and not parts[1].startswith("__"):
        return f"swarmrt.{parts[1]}"
    return parts[0]


def imported(source: str) -> Iterator[tuple[int, str]]:
    """(line, module) of every absolute import in ``source``, at any depth."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module


def violations(modules: Iterable[tuple[str, str]]) -> list[str]:
    """Each import of ``(module name, source)`` pairs that runs against :data:`ALLOWED`, as a readable line."""
    found: list[str] = []
    for name, source in modules:
        src = layer(name)
        assert src is not None, name
        for line, target in imported(source):
            dst = layer(target)
            if dst is None or dst == src:
                continue
            if dst not in ALLOWED[src]:
                found.append(f"{name}:{line}: {src} imports {target} ({dst})")
    return found


def _tree() -> Iterator[tuple[str, str]]:
    for top in TREES:
        for path in sorted((ROOT / top).rglob("*.py")):
            yield ".".join(path.relative_to(ROOT).with_suffix("").parts), path.read_text(encoding="utf-8")


def test_every_import_runs_down_the_layers_of_the_architecture() -> None:
    assert violations(_tree()) == []


def test_an_upward_import_is_named_with_its_module_and_line() -> None:
    upward = "import os\n\ndef f() -> None:\n    from swarmrt.lab.stats import wilson\n"
    assert violations([("swarmrt.core.x", upward), ("robots.y", "import tools.dev\n")]) == [
        "swarmrt.core.x:4: swarmrt.core imports swarmrt.lab.stats (swarmrt.lab)",
        "robots.y:1: robots imports tools.dev (tools)",
    ]


def test_every_layer_of_the_tree_has_a_row() -> None:
    assert {layer(name) for name, _ in _tree()} <= set(ALLOWED)
