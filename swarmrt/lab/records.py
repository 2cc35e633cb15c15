"""Dataclass rows to files and back: CSV and strict JSON.

The campaign's trials and the statistics' rows are flat dataclasses; these are the
only functions of :mod:`swarmrt.lab` that write or read them:

* :func:`as_dict` and :func:`from_dict` -- a dataclass (or lists and dicts of them) as
  plain JSON-ready values, and back, checking each field's type;
* :func:`write_csv` and :func:`read_csv` -- one line per row, a ``dict[str, scalar]``
  field as one column per key;
* :func:`write_json` and :func:`read_json` -- indented strict JSON (NaN raises).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["as_dict", "from_dict", "read_csv", "read_json", "write_csv", "write_json"]

T = TypeVar("T")


def as_dict(obj: Any) -> Any:
    """Dataclasses (and lists / tuples / dicts of them) as plain JSON-ready values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: as_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): as_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, where)
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        return {str(k): _convert(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        return [_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ValueError(f"{where}: expected {len(args)} values, got {value!r}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    raise TypeError(f"{where}: unsupported field type {tp!r}")


def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """Rebuild a row or trial dataclass from :func:`as_dict` output (e.g. parsed JSON)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _convert(hints[f.name], data[f.name], f"{cls.__name__}.{f.name}")
    return cls(**kwargs)


def _flat_dict(tp: Any) -> bool:
    """Whether a field type is a dict of scalars, written as one CSV column per key."""
    return typing.get_origin(tp) is dict and typing.get_args(tp)[1] in (int, float, str)


def write_csv(path: str | Path, rows: Sequence[Any], row_type: type | None = None) -> Path:
    """One line per dataclass row; a ``dict[str, scalar]`` field becomes ``field.key`` columns,
    other nested fields one JSON cell each, None an empty cell.  ``row_type`` gives the
    header when ``rows`` is empty (otherwise the file is empty)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    cls = row_type if row_type is not None else (type(rows[0]) if rows else None)
    if cls is None:
        out.write_text("", encoding="utf-8")
        return out
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"write_csv writes dataclass rows, got {cls!r}")
    for r in rows:
        if type(r) is not cls:
            raise TypeError(f"write_csv writes rows of one type, got {type(r).__name__} among {cls.__name__}")
    hints = typing.get_type_hints(cls)
    columns: list[str] = []
    for f in dataclasses.fields(cls):
        if _flat_dict(hints[f.name]):
            keys = sorted({k for r in rows for k in getattr(r, f.name)})
            columns.extend(f"{f.name}.{k}" for k in keys)
        else:
            columns.append(f.name)
    with out.open("w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            cells: list[str] = []
            for f in dataclasses.fields(cls):
                value = getattr(r, f.name)
                if _flat_dict(hints[f.name]):
                    keys = [c.split(".", 1)[1] for c in columns if c.startswith(f.name + ".")]
                    cells.extend("" if k not in value else str(value[k]) for k in keys)
                elif value is None:
                    cells.append("")
                elif isinstance(value, (dict, list, tuple)):
                    cells.append(json.dumps(as_dict(value), sort_keys=True, allow_nan=False))
                else:
                    cells.append(str(value))
            writer.writerow(cells)
    return out


def _parse_cell(tp: Any, text: str, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if text == "" and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _parse_cell(inner[0], text, where)
    try:
        if tp is str:
            return text
        if tp is int:
            return int(text)
        if tp is float:
            return float(text)
        return _convert(tp, json.loads(text), where)
    except (ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"{where}: cannot read {text!r} ({exc})") from None


def read_csv(path: str | Path, cls: type[T]) -> list[T]:
    """The rows :func:`write_csv` wrote, rebuilt as ``cls``."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    rows: list[T] = []
    with Path(path).open(encoding="utf-8", newline="") as fh:
        for lineno, record in enumerate(csv.DictReader(fh), start=2):
            kwargs: dict[str, Any] = {}
            for f in dataclasses.fields(cls):
                tp = hints[f.name]
                where = f"{path}:{lineno}: {f.name}"
                if _flat_dict(tp):
                    vt = typing.get_args(tp)[1]
                    prefix = f.name + "."
                    kwargs[f.name] = {
                        k[len(prefix) :]: _parse_cell(vt, v, where)
                        for k, v in record.items()
                        if k.startswith(prefix) and v != ""
                    }
                elif f.name in record:
                    kwargs[f.name] = _parse_cell(tp, record[f.name], where)
            rows.append(cls(**kwargs))
    return rows


def write_json(path: str | Path, obj: Any) -> Path:
    """``obj`` (rows, a dataclass, or plain data) as indented strict JSON (NaN raises)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(as_dict(obj), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return out


@typing.overload
def read_json(path: str | Path) -> Any: ...
@typing.overload
def read_json(path: str | Path, cls: type[T]) -> list[T]: ...
def read_json(path: str | Path, cls: type[T] | None = None) -> Any:
    """Parsed JSON; with ``cls``, the JSON must be a list of rows, rebuilt as ``cls``."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if cls is None:
        return data
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list of {cls.__name__} rows")
    return [from_dict(cls, d) for d in data]
