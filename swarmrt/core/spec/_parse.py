"""Reading a spec: the document checked key by key, each problem one :class:`SpecError` naming where it is."""

from __future__ import annotations

import itertools
import math
import os
import re
import stat
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from swarmrt.core.errors import SpecError
from swarmrt.core.spec._model import (
    Action,
    ChannelKind,
    ConsensusBlock,
    Invariant,
    Spec,
    SpecWarning,
    Transition,
    unreachable_states,
)
from swarmrt.core.yamlsafe import MAX_BYTES, Document, show

__all__ = ["MAX_AT_MOST", "MAX_LABEL", "MAX_NAME", "MAX_ROBOTS", "load_spec", "parse_spec", "read_text"]

# States, events, channels and profiles become identifiers in CSPm and Promela: no newline may end one.
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
MAX_NAME = 64
MAX_LABEL = 100  # the spec's and the invariants' names
MAX_ROBOTS = 1000  # far beyond what a search can explore; bounds what a typo can ask for
MAX_AT_MOST = 1_000_000
_TOP_KEYS = {
    "name",
    "robots",
    "initial",
    "states",
    "channels",
    "transitions",
    "invariants",
    "progress",
    "timing",
    "description",
    "consensus",
}
_REQUIRED = ("name", "robots", "initial", "states", "transitions")


def _key(key: object) -> str:
    """A key as it appears in a key path: cut short, so a long bad key does not fill the error line."""
    text = str(key)
    return text if len(text) <= 40 else text[:40] + "..."


def _type_name(value: object) -> str:
    return {
        dict: "a mapping",
        list: "a list",
        str: "a string",
        int: "an integer",
        bool: "a boolean",
        float: "a number",
        type(None): "nothing",
    }.get(type(value), type(value).__name__)


def _expect(doc: Document, path: str, value: object, kind: type | tuple[type, ...], what: str) -> None:
    ok = isinstance(value, kind) and not (
        isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,))
    )
    if not ok:
        raise doc.error(path, f"expected {what}, found {_type_name(value)} {show(value)}")


def _name(doc: Document, path: str, value: object, what: str) -> str:
    _expect(doc, path, value, str, what)
    assert isinstance(value, str)
    if len(value) > MAX_NAME or not _NAME.fullmatch(value):
        raise doc.error(path, f"expected {what} of at most {MAX_NAME} letters, digits and '_', found {show(value)}")
    return value


def _label(doc: Document, path: str, value: object, what: str) -> str:
    """A free-text name (the spec's, an invariant's): any text the exporters can write back, of bounded length.

    Unlike state, event and channel names these never become identifiers, and
    :func:`swarmrt.verify.repair.to_yaml` round-trips any of them (escaped), so only the
    length is bounded here (lone surrogates never get past the reader).
    """
    _expect(doc, path, value, str, what)
    assert isinstance(value, str)
    if len(value) > MAX_LABEL:
        raise doc.error(path, f"expected {what} of at most {MAX_LABEL} characters, found {show(value)}")
    return value


def _some(names: Iterable[str]) -> str:
    """The first few of ``names`` for an error line, and how many there are in all."""
    listed = list(itertools.islice(names, 9))
    if not listed:
        return "none"
    if len(listed) <= 8:
        return ", ".join(listed)
    return ", ".join(listed[:8]) + ", ..."


def _known(doc: Document, path: str, value: str, known: Mapping[str, Any], what: str) -> None:
    """``value`` must be a key of ``known`` (a dict, so that the check is O(1) and the listing ordered)."""
    if value not in known:
        raise doc.error(path, f"unknown {what} {show(value)} (declared: {_some(known)})")


def load_spec(path: str | Path) -> Spec:
    """Read and validate the spec at ``path``."""
    return parse_spec(read_text(path), file=str(path))


def read_text(path: str | Path) -> str:
    """The UTF-8 text of a document at ``path``, read no further than :data:`MAX_BYTES` (+1, to tell)."""
    p, name = Path(path), str(path)
    try:
        with p.open("rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise SpecError("not a regular file", file=name)
            data = f.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise SpecError("no such file", file=name) from None
    except OSError as exc:
        raise SpecError(f"cannot read: {exc.strerror or exc}", file=name) from None
    if len(data) > MAX_BYTES:
        raise SpecError(f"the document is more than {MAX_BYTES} bytes; at most {MAX_BYTES} are allowed", file=name)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise SpecError(
            f"not UTF-8 text: byte {data[exc.start]:#04x} cannot start a character", file=name, line=line
        ) from None


def parse_spec(text: str, *, file: str = "<spec>") -> Spec:
    """Validate a spec document given as text."""
    doc = Document(text, file)
    raw = doc.value
    if raw is None:
        raise doc.error("", "the document is empty; expected a mapping with keys " + ", ".join(_REQUIRED))
    if not isinstance(raw, dict):
        raise doc.error("", f"expected a mapping at the top level, found {_type_name(raw)}")
    for key in raw:
        if key not in _TOP_KEYS:
            raise doc.error(str(key), f"unknown key {show(key)} (known: {', '.join(sorted(_TOP_KEYS))})")
    for key in _REQUIRED:
        if key not in raw:
            raise doc.error("", f"missing key {key!r}")

    name = _label(doc, "name", raw["name"], "a design name")
    _expect(doc, "robots", raw["robots"], int, "an integer")
    robots: int = raw["robots"]
    if robots < 1:
        raise doc.error("robots", f"expected at least 1 robot, found {robots!r}")
    if robots > MAX_ROBOTS:
        raise doc.error("robots", f"expected at most {MAX_ROBOTS} robots, found {show(robots)}")
    description = raw.get("description", "")
    _expect(doc, "description", description, str, "a string")

    _expect(doc, "states", raw["states"], list, "a list of state names")
    declared: dict[str, None] = {}
    for i, s in enumerate(raw["states"]):
        sname = _name(doc, f"states[{i}]", s, "a state name")
        if sname in declared:
            raise doc.error(f"states[{i}]", f"duplicate state {sname!r}")
        declared[sname] = None
    states = list(declared)
    if not states:
        raise doc.error("states", "expected at least one state, found an empty list")

    initial = _name(doc, "initial", raw["initial"], "a state name")
    _known(doc, "initial", initial, declared, "state")

    channels: dict[str, ChannelKind] = {}
    raw_channels = raw.get("channels", {})
    _expect(doc, "channels", raw_channels, dict, "a mapping of channel name to broadcast|unicast")
    for cname, kind in raw_channels.items():
        cpath = f"channels.{cname}"
        _name(doc, cpath, cname, "a channel name")
        kinds = [k.value for k in ChannelKind]
        if kind not in kinds:
            raise doc.error(cpath, f"expected channel kind {' or '.join(kinds)}, found {show(kind)}")
        channels[cname] = ChannelKind(kind)

    transitions = _transitions(doc, raw["transitions"], declared, channels)
    labels = {t.label for t in transitions if t.action is not Action.RECEIVE}
    invariants = _invariants(doc, raw.get("invariants", []), declared)

    raw_progress = raw.get("progress", [])
    _expect(doc, "progress", raw_progress, list, "a list of event or channel names")
    progress: list[str] = []
    for i, label in enumerate(raw_progress):
        lpath = f"progress[{i}]"
        _expect(doc, lpath, label, str, "an event or channel name")
        if label not in labels:
            known = sorted(labels)
            raise doc.error(lpath, f"unknown event or channel {show(label)} (the transitions use: {_some(known)})")
        progress.append(label)

    timing = _timing(doc, raw.get("timing", {}), declared, transitions)
    consensus = _consensus(doc, raw["consensus"], declared, channels, transitions) if "consensus" in raw else None

    spec = Spec(
        name=name,
        robots=robots,
        initial=initial,
        states=tuple(states),
        channels=channels,
        transitions=tuple(transitions),
        invariants=tuple(invariants),
        progress=tuple(progress),
        timing=timing,
        description=description,
        source=file,
        consensus=consensus,
    )
    lonely = unreachable_states(spec)
    if len(lonely) == 1:
        warnings.warn(f"{file}: state {lonely[0]!r} is unreachable from {initial!r}", SpecWarning, stacklevel=2)
    elif lonely:
        some = _some(repr(s) for s in lonely)
        warnings.warn(
            f"{file}: {len(lonely)} states are unreachable from {initial!r}: {some}", SpecWarning, stacklevel=2
        )
    return spec


def _transitions(
    doc: Document, raw: object, states: Mapping[str, None], channels: dict[str, ChannelKind]
) -> list[Transition]:
    _expect(doc, "transitions", raw, list, "a list of transitions")
    assert isinstance(raw, list)
    out: list[Transition] = []
    seen: dict[tuple[str, Action, str, str], int] = {}  # each row's first index: the duplicate check is linear
    for i, row in enumerate(raw):
        base = f"transitions[{i}]"
        _expect(doc, base, row, dict, "a mapping with from, to and one of event/send/receive")
        for key in row:
            if key not in ("from", "to", "event", "send", "receive", "label"):
                raise doc.error(
                    f"{base}.{_key(key)}", f"unknown key {show(key)} (known: from, to, event, send, receive, label)"
                )
        for key in ("from", "to"):
            if key not in row:
                raise doc.error(base, f"missing key {key!r}")
            _name(doc, f"{base}.{key}", row[key], "a state name")
            _known(doc, f"{base}.{key}", row[key], states, "state")
        actions = [a for a in Action if a.value in row]
        if len(actions) != 1:
            found = ", ".join(a.value for a in actions) or "none"
            raise doc.error(base, f"expected exactly one of event, send, receive; found {found}")
        action = actions[0]
        apath = f"{base}.{action.value}"
        label = _name(doc, apath, row[action.value], "an event name" if action is Action.EVENT else "a channel name")
        if action is not Action.EVENT:
            _known(doc, apath, label, channels, "channel")
        elif label in channels:
            raise doc.error(apath, f"event {label!r} has the name of a channel; give it another name")
        t = Transition(src=row["from"], action=action, label=label, dst=row["to"], index=i)
        first = seen.setdefault((t.src, t.action, t.label, t.dst), i)
        if first != i:
            raise doc.error(base, f"duplicate of transitions[{first}] ({t.src} --{t.describe()}--> {t.dst})")
        out.append(t)
    return out


def _invariants(doc: Document, raw: object, states: Mapping[str, None]) -> list[Invariant]:
    _expect(doc, "invariants", raw, list, "a list of invariants")
    assert isinstance(raw, list)
    out: list[Invariant] = []
    names: set[str] = set()
    for i, row in enumerate(raw):
        base = f"invariants[{i}]"
        _expect(doc, base, row, dict, "a mapping with name, at_most and of")
        for key in row:
            if key not in ("name", "at_most", "of"):
                raise doc.error(f"{base}.{_key(key)}", f"unknown key {show(key)} (known: name, at_most, of)")
        for key in ("name", "at_most", "of"):
            if key not in row:
                raise doc.error(base, f"missing key {key!r}")
        iname = _label(doc, f"{base}.name", row["name"], "an invariant name")
        if iname in names:
            raise doc.error(f"{base}.name", f"duplicate invariant name {iname!r}")
        names.add(iname)
        _expect(doc, f"{base}.at_most", row["at_most"], int, "an integer")
        if not 0 <= row["at_most"] <= MAX_AT_MOST:
            raise doc.error(f"{base}.at_most", f"expected a count from 0 to {MAX_AT_MOST}, found {row['at_most']!r}")
        _expect(doc, f"{base}.of", row["of"], list, "a list of state names")
        of: dict[str, None] = {}
        for j, s in enumerate(row["of"]):
            spath = f"{base}.of[{j}]"
            _name(doc, spath, s, "a state name")
            _known(doc, spath, s, states, "state")
            of[s] = None
        if not of:
            raise doc.error(f"{base}.of", "expected at least one state, found an empty list")
        out.append(Invariant(name=iname, at_most=row["at_most"], of=tuple(of)))
    return out


def _timing(
    doc: Document, raw: object, states: Mapping[str, None], transitions: list[Transition]
) -> dict[str, dict[str, tuple[float, float]]]:
    _expect(doc, "timing", raw, dict, "a mapping of profile name to transition timings")
    assert isinstance(raw, dict)
    pairs = {(t.src, t.dst) for t in transitions}
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for profile, table in raw.items():
        ppath = f"timing.{_key(profile)}"
        _name(doc, ppath, profile, "a profile name")
        _expect(doc, ppath, table, dict, 'a mapping of "from->to" to [mean_ms, delta_ms]')
        entries: dict[str, tuple[float, float]] = {}
        for key, value in table.items():
            kpath = f"{ppath}.{_key(key)}"
            _expect(doc, kpath, key, str, 'a key "from->to"')
            parts = key.split("->")
            if len(parts) != 2:
                raise doc.error(kpath, f'expected a key "from->to", found {show(key)}')
            src, dst = (p.strip() for p in parts)
            _known(doc, kpath, src, states, "state")
            _known(doc, kpath, dst, states, "state")
            if (src, dst) not in pairs:
                raise doc.error(kpath, f"no transition from {src!r} to {dst!r} in this spec")
            if not (isinstance(value, list) and len(value) == 2):
                raise doc.error(kpath, f"expected [mean_ms, delta_ms], found {show(value)}")
            nums = []
            for j, v in enumerate(value):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < math.inf:
                    raise doc.error(f"{kpath}[{j}]", f"expected a finite number >= 0, found {show(v)}")
                nums.append(float(v))
            entries[f"{src}->{dst}"] = (nums[0], nums[1])
        out[profile] = entries
    return out


_CONSENSUS_KEYS = ("trigger", "state", "sync", "winner", "follower", "path")
_CONSENSUS_OPTIONAL = ("release",)


def _consensus(
    doc: Document,
    raw: object,
    states: Mapping[str, None],
    channels: dict[str, ChannelKind],
    transitions: list[Transition],
) -> ConsensusBlock:
    base = "consensus"
    _expect(doc, base, raw, dict, "a mapping with " + ", ".join(_CONSENSUS_KEYS))
    assert isinstance(raw, dict)
    known = (*_CONSENSUS_KEYS, *_CONSENSUS_OPTIONAL)
    for key in raw:
        if key not in known:
            raise doc.error(f"{base}.{_key(key)}", f"unknown key {show(key)} (known: {', '.join(known)})")
    for key in _CONSENSUS_KEYS:
        if key not in raw:
            raise doc.error(base, f"missing key {key!r}")
        _name(doc, f"{base}.{key}", raw[key], "a name")
    for key in ("state", "winner", "follower"):
        _known(doc, f"{base}.{key}", raw[key], states, "state")
    for key in ("sync", "path"):
        _known(doc, f"{base}.{key}", raw[key], channels, "channel")
        if channels[raw[key]] is not ChannelKind.BROADCAST:
            raise doc.error(f"{base}.{key}", f"the consensus channel {raw[key]!r} must be broadcast")
    if "release" in raw:
        _name(doc, f"{base}.release", raw["release"], "a name")
        _known(doc, f"{base}.release", raw["release"], channels, "channel")
        if channels[raw["release"]] is not ChannelKind.BROADCAST:
            raise doc.error(f"{base}.release", f"the consensus channel {raw['release']!r} must be broadcast")
        if raw["release"] in (raw["sync"], raw["path"]):
            raise doc.error(f"{base}.release", f"expected a channel of its own, found {raw['release']!r} (used twice)")
    block = ConsensusBlock(**{key: raw[key] for key in (*_CONSENSUS_KEYS, *_CONSENSUS_OPTIONAL) if key in raw})

    def need(action: Action, src: str, label: str, dst: str | None, key: str, what: str) -> None:
        if not any(
            t.src == src and t.action is action and t.label == label and (dst is None or t.dst == dst)
            for t in transitions
        ):
            raise doc.error(f"{base}.{key}", f"expected a transition {what}, found none")

    if not any(t.action is Action.EVENT and t.label == block.trigger and t.dst == block.state for t in transitions):
        raise doc.error(f"{base}.trigger", f"expected an event {block.trigger!r} into {block.state!r}, found none")
    need(
        Action.SEND,
        block.state,
        block.sync,
        block.winner,
        "winner",
        f"{{from: {block.state}, send: {block.sync}, to: {block.winner}}}",
    )
    need(
        Action.RECEIVE,
        block.state,
        block.sync,
        block.follower,
        "follower",
        f"{{from: {block.state}, receive: {block.sync}, to: {block.follower}}}",
    )
    need(Action.SEND, block.winner, block.path, None, "path", f"{{from: {block.winner}, send: {block.path}, ...}}")
    need(
        Action.RECEIVE,
        block.follower,
        block.path,
        None,
        "path",
        f"{{from: {block.follower}, receive: {block.path}, ...}}",
    )
    if block.release and not any(t.action is Action.SEND and t.label == block.release for t in transitions):
        raise doc.error(f"{base}.release", f"expected a transition {{send: {block.release}, ...}}, found none")
    return block
