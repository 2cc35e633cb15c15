"""A bounded YAML reader: plain values and the line of every key path, or one clear error.

Spec and profile documents are small tables written by hand, so this reader
accepts only what such a table needs and refuses, with a :class:`SpecError`
naming file and line, everything that lets a short document cost a lot:

* aliases and anchors (``&a`` / ``*a``): a 489-byte alias bomb expands to
  gigabytes, and a recursive alias never ends;
* explicit tags (``!!python/name:...``, ``!!int abc``) and the merge key
  ``<<``: they run constructors the document's author should not need;
* nesting deeper than :data:`MAX_DEPTH`, more than :data:`MAX_NODES` nodes, a
  text longer than :data:`MAX_BYTES`, a scalar longer than :data:`MAX_SCALAR`,
  an integer of more than :data:`MAX_INT_DIGITS` digits;
* keys that are not scalars (unhashable), duplicate keys, lone surrogates
  (no encoding can write them back), more than one document.

Control characters stay legal in quoted strings: free-text fields (a
description) may hold them; names are checked by the spec's own rules.

It reads the parser's event stream instead of composing a node graph, so it
never recurses and stops at the first event past a bound: time and memory
stay linear in the (bounded) text.  Nothing here does I/O.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from swarmrt.core.errors import SpecError

__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "MAX_SCALAR", "Document", "show"]

MAX_BYTES = 1 << 20  # a spec of 10,000 transitions is about 500 KB
MAX_DEPTH = 16  # a spec nests 4 levels deep (timing.profile."a->b"[0])
MAX_NODES = 200_000
MAX_SCALAR = 4096
MAX_INT_DIGITS = 18
SHOW = 60  # characters of a bad value an error line quotes

_Loader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_RESERVED = frozenset({"yes", "no", "true", "false", "on", "off", "null"})  # YAML 1.1 booleans and null
_SURROGATE = re.compile(r"[\ud800-\udfff]")
_CORE = "tag:yaml.org,2002:"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_BOOL = "tag:yaml.org,2002:bool"
_NULL = "tag:yaml.org,2002:null"
_MERGE = "tag:yaml.org,2002:merge"


def show(value: object) -> str:
    """``repr(value)``, cut to a short prefix so an error line stays one short line."""
    text = repr(value)
    if len(text) <= SHOW:
        return text
    return f"{text[:SHOW]}... ({len(text)} characters)"


def _line_of(text: str, index: int) -> int:
    return text.count("\n", 0, index) + 1


class Document:
    """One YAML document as plain values (dict, list, str, int, float, bool, None).

    ``text`` is the document, ``file`` names it in error lines; ``lines`` maps each key path
    (``transitions[3].from``) to its 1-based line.
    """

    def __init__(self, text: str, file: str) -> None:
        self.file = file
        self.lines: dict[str, int] = {}
        self._constructor = yaml.SafeLoader("")
        try:
            size = len(text.encode("utf-8"))
        except UnicodeEncodeError as exc:
            raise SpecError(
                "not valid text: a lone surrogate character", file=file, line=_line_of(text, exc.start)
            ) from None
        if size > MAX_BYTES:
            raise SpecError(f"the document is {size} bytes; at most {MAX_BYTES} are allowed", file=file)
        loader = _Loader(text)
        try:
            self.value = self._read(loader)
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            problem = exc.problem or exc.context or "malformed"
            line = mark.line + 1 if mark is not None else None
            raise SpecError(f"not valid YAML: {_cut(problem)}", file=file, line=line) from None
        except yaml.reader.ReaderError as exc:
            line = _line_of(text, exc.position) if isinstance(text, str) else None
            raise SpecError(
                f"not valid YAML: character {_codepoint(exc.character)} at position {exc.position}: {exc.reason}",
                file=file,
                line=line,
            ) from None
        except yaml.YAMLError as exc:
            raise SpecError(f"not valid YAML: {_cut(str(exc))}", file=file) from None
        finally:
            loader.dispose()

    # ----------------------------------------------------------------- reading

    def _fail(self, event: Any, message: str) -> SpecError:
        return SpecError(message, file=self.file, line=event.start_mark.line + 1)

    def _read(self, loader: Any) -> Any:
        loader.get_event()  # StreamStart
        if loader.check_event(yaml.StreamEndEvent):
            return None
        loader.get_event()  # DocumentStart
        nodes = 0
        # a stack of open collections: (container, path, pending key or None, key path of that key)
        stack: list[list[Any]] = []
        root: Any = None
        done = False
        scalar, mapping, sequence = yaml.ScalarEvent, yaml.MappingStartEvent, yaml.SequenceStartEvent
        ends = (yaml.MappingEndEvent, yaml.SequenceEndEvent)
        get = loader.get_event
        while not done:
            event = get()
            kind = type(event)
            if kind in ends:
                value = stack.pop()[0]
                if not stack:
                    root, done = value, True
                else:
                    self._place(stack[-1], value, event)
                continue
            nodes += 1
            if nodes > MAX_NODES:
                raise self._fail(event, f"the document has more than {MAX_NODES} nodes")
            if kind is yaml.AliasEvent:
                raise self._fail(event, f"aliases (*{_cut(str(event.anchor))}) are not allowed in this document")
            if event.anchor is not None:
                raise self._fail(event, f"anchors (&{_cut(event.anchor)}) are not allowed in this document")
            tag = event.tag
            if tag is not None and tag != "!":
                short = "!!" + tag[len(_CORE) :] if tag.startswith(_CORE) else tag
                raise self._fail(event, f"tags ({_cut(short)}) are not allowed in this document")
            path = self._path_for(stack)
            if path not in self.lines:
                self.lines[path] = event.start_mark.line + 1
            if kind is scalar:
                value = self._scalar(event, loader)
                if not stack:
                    root, done = value, True
                else:
                    self._place(stack[-1], value, event)
                continue
            if kind is mapping or kind is sequence:
                if len(stack) >= MAX_DEPTH:
                    raise self._fail(event, f"nested more than {MAX_DEPTH} levels deep")
                if stack and stack[-1][2] is _KEY:
                    raise self._fail(event, "a key must be a plain scalar, found a collection")
                if kind is mapping:
                    stack.append([{}, path, _KEY, None])
                else:
                    stack.append([[], path, None, None])
                continue
            raise self._fail(event, f"unexpected {kind.__name__}")  # pragma: no cover - the parser's grammar
        loader.get_event()  # DocumentEnd
        if not loader.check_event(yaml.StreamEndEvent):
            event = loader.get_event()
            raise self._fail(event, "expected one document, found more")
        return root

    def _path_for(self, stack: list[list[Any]]) -> str:
        """The key path of the node about to be read."""
        if not stack:
            return ""
        container, path, key, key_path = stack[-1]
        if isinstance(container, dict):
            return str(path if key is _KEY else key_path)
        return f"{path}[{len(container)}]"

    def _place(self, frame: list[Any], value: Any, event: Any) -> None:
        container, path, key, _ = frame
        if isinstance(container, list):
            container.append(value)
            return
        if key is _KEY:  # this scalar is a key
            if value in container:
                sub = f"{path}.{_key_text(value)}" if path else _key_text(value)
                raise SpecError(
                    f"duplicate key {show(value)}", file=self.file, path=sub, line=event.start_mark.line + 1
                )
            sub = f"{path}.{_key_text(value)}" if path else _key_text(value)
            self.lines[sub] = event.start_mark.line + 1
            frame[2], frame[3] = value, sub
            return
        container[key] = value
        frame[2], frame[3] = _KEY, None

    def _scalar(self, event: Any, loader: Any) -> Any:
        text: str = event.value
        if len(text) > MAX_SCALAR:
            raise self._fail(event, f"a value of {len(text)} characters; at most {MAX_SCALAR} are allowed")
        if (bad := _SURROGATE.search(text)) is not None:  # "\udc80" escaped: no encoding can write it back
            raise self._fail(event, f"a lone surrogate character {bad.group()!r} in {show(text)}")
        if not event.implicit[0] or (_WORD.fullmatch(text) and text.lower() not in _RESERVED):
            return text  # quoted, or a plain word that resolves to nothing else: the common case, kept fast
        tag: str = loader.resolve(yaml.ScalarNode, text, event.implicit)
        if tag == _MERGE:
            raise self._fail(event, "the merge key << is not allowed in this document")
        node = yaml.ScalarNode(tag, text, event.start_mark, event.end_mark)
        c = self._constructor
        try:
            if tag == _NULL:
                return None
            if tag == _BOOL:
                return c.construct_yaml_bool(node)
            if tag == _INT:
                if sum(ch.isalnum() for ch in text) > MAX_INT_DIGITS:
                    raise self._fail(event, f"an integer of more than {MAX_INT_DIGITS} digits: {show(text)}")
                return c.construct_yaml_int(node)
            if tag == _FLOAT:
                return c.construct_yaml_float(node)
        except (ValueError, OverflowError):
            raise self._fail(event, f"not a valid number: {show(text)}") from None
        return text  # strings, and timestamps and the like, which no field here takes

    def error(self, path: str, message: str) -> SpecError:
        """A :class:`SpecError` at ``path``, on the line of that path or of its nearest parent."""
        line = self.lines.get(path)
        probe = path
        while line is None and probe:
            probe = re.sub(r"(\.[^.\[\]]*|\[\d+\])$", "", probe)
            line = self.lines.get(probe)
        return SpecError(message, file=self.file, path=path, line=line)


class _KeyMarker:
    """The pending-key slot of a mapping frame when the next scalar is a key."""


_KEY: Any = _KeyMarker()


def _key_text(key: object) -> str:
    """A key as a key path shows it: on one line, cut short."""
    text = str(key)
    if not text.isprintable():
        text = repr(text)
    return text if len(text) <= SHOW else text[:SHOW] + "..."


def _cut(text: str) -> str:
    return text if len(text) <= 2 * SHOW else text[: 2 * SHOW] + "..."


def _codepoint(character: object) -> str:
    """U+XXXX for the reader's offending character (an int from libyaml, a str from PyYAML)."""
    code = ord(character) if isinstance(character, str) and len(character) == 1 else character
    return f"U+{code:04X}" if isinstance(code, int) else repr(character)
