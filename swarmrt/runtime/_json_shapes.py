"""The checked reading of the JSON files a run leaves: each value against its expected shape, one line if wrong.

:mod:`swarmrt.runtime.summary` (``summary.json``) and :mod:`swarmrt.runtime.run_info`
(``run.json``) read their files through these: a shape is a base name (``"int"``,
``"number"``, ``"str"``, ``"bool"``, ``"object"``, ``"any"``) or ``("list" | "dict" |
"optional", shape)`` for a container of it, and the first value that does not have its shape
is one :class:`UsageError` naming the file and the key path
(``summary.json: exits[1].t_s: expected a number, found 'x'``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeAlias

from swarmrt.core.errors import UsageError
from swarmrt.core.yamlsafe import show

__all__ = ["OBJECTS", "Shape", "check", "load_object", "no_other_keys", "take", "write_atomically"]

Shape: TypeAlias = str | tuple[str, "Shape"]
"""A JSON value's expected shape: a base name, or ``("list" | "dict" | "optional", shape)`` for a container of it."""


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


_BASE: dict[str, tuple[Callable[[object], bool], str]] = {
    "int": (_is_int, "an integer"),
    "number": (lambda v: _is_int(v) or isinstance(v, float), "a number"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "object": (lambda v: isinstance(v, dict), "an object"),
    "any": (lambda v: True, "a JSON value"),
}


def _describe(shape: Shape) -> str:
    if isinstance(shape, str):
        return _BASE[shape][1]
    how, inner = shape
    if how == "optional":
        return f"{_describe(inner)} or null"
    return f"a list of {_describe(inner)}" if how == "list" else f"an object of {_describe(inner)}"


def check(value: object, shape: Shape, path: str, where: str) -> None:
    """Raise :class:`UsageError` (``where: path: expected ...``) unless ``value`` has ``shape``."""

    def wrong() -> UsageError:
        return UsageError(f"{where}: {path}: expected {_describe(shape)}, found {show(value)}")

    if isinstance(shape, str):
        if not _BASE[shape][0](value):
            raise wrong()
        return
    how, inner = shape
    if how == "optional":
        if value is not None:
            try:
                check(value, inner, path, where)
            except UsageError:
                raise wrong() from None
    elif how == "list":
        if not isinstance(value, list):
            raise wrong()
        for i, item in enumerate(value):
            check(item, inner, f"{path}[{i}]", where)
    else:
        if not isinstance(value, dict):
            raise wrong()
        for key, item in value.items():
            check(item, inner, f"{path}.{key}", where)


def take(obj: Mapping[str, Any], shapes: Mapping[str, Shape], where: str, prefix: str = "") -> dict[str, Any]:
    """The values of ``shapes``' keys in ``obj``, each checked; a missing key is one line naming it."""
    out: dict[str, Any] = {}
    for key, shape in shapes.items():
        if key not in obj:
            raise UsageError(f"{where}: {prefix}{key}: missing")
        check(obj[key], shape, prefix + key, where)
        out[key] = obj[key]
    return out


def no_other_keys(obj: Mapping[str, Any], known: Sequence[str], where: str, what: str) -> None:
    """Raise :class:`UsageError` (``where: key: not a key of what``) for the first key of ``obj`` not in ``known``."""
    for key in obj:
        if key not in known:
            raise UsageError(f"{where}: {key}: not a key of {what}")


def load_object(path: str | Path) -> dict[str, Any]:
    """The JSON object in file ``path``; an unreadable file, or one that is not a JSON object, is one line."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise UsageError(f"{path}: cannot read it ({e.strerror or e})") from None
    try:
        obj = json.loads(text)
    except ValueError as e:
        raise UsageError(f"{path}: not JSON ({e})") from None
    if not isinstance(obj, dict):
        raise UsageError(f"{path}: expected a JSON object, found {show(obj)}")
    return obj


def write_atomically(path: Path, tmp: Path, obj: Mapping[str, Any]) -> None:
    """Write ``obj`` as indented JSON to ``tmp``, then rename it over ``path`` (a reader sees old or new)."""
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)


OBJECTS: Shape = ("list", "object")
"""The shape of a list of JSON objects."""
