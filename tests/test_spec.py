"""The spec contract: the paper's document loads as Eq. (2); bad documents name file, line, key and value."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from swarmrt.core.errors import SpecError
from swarmrt.core.spec import Action, ChannelKind, SpecWarning, load_spec, parse_spec

ROOT = Path(__file__).resolve().parent.parent
FLAWED = ROOT / "robots" / "specs" / "paper_flawed.yaml"

GOOD = """\
name: t
robots: 2
initial: a
states: [a, b]
channels: {c: unicast}
transitions:
  - {from: a, event: go, to: b}
  - {from: b, send: c, to: a}
  - {from: a, receive: c, to: a}
invariants:
  - {name: few-b, at_most: 1, of: [b]}
progress: [go]
"""


def test_paper_flawed_loads_as_eq_2() -> None:
    spec = load_spec(FLAWED)
    assert spec.name == "paper-flawed"
    assert spec.robots == 3
    assert spec.initial == "idle"
    assert spec.states == ("idle", "detection", "path_finding", "path_following")
    assert spec.channels == {"path": ChannelKind.BROADCAST}
    rows = [(t.src, t.action, t.label, t.dst) for t in spec.transitions]
    assert rows == [
        ("idle", Action.EVENT, "locate", "detection"),
        ("detection", Action.EVENT, "detect", "path_finding"),
        ("detection", Action.EVENT, "reject", "idle"),
        ("path_finding", Action.SEND, "path", "path_following"),
        ("idle", Action.RECEIVE, "path", "path_following"),
        ("path_following", Action.EVENT, "transported", "idle"),
    ]
    (inv,) = spec.invariants
    assert (inv.name, inv.at_most, inv.of) == ("one-path-finder", 1, ("path_finding",))
    assert spec.progress == ("transported",)


def test_paper_flawed_ships_both_table_i_profiles() -> None:
    spec = load_spec(FLAWED)
    assert set(spec.timing) == {"simulation", "physical"}
    assert spec.timing["physical"]["detection->path_finding"] == (1588.60, 1390.80)
    assert spec.timing["simulation"]["path_finding->path_following"] == (31.16, 1.66)


def _error(text: str) -> SpecError:
    with pytest.raises(SpecError) as info:
        parse_spec(text, file="bad.yaml")
    return info.value


@pytest.mark.parametrize(
    ("old", "new", "path", "needle"),
    [
        (
            "  - {from: a, event: go, to: b}",
            "  - {from: zz, event: go, to: b}",
            "transitions[0].from",
            "unknown state 'zz'",
        ),
        ("states: [a, b]", "states: [a, b, a]", "states[2]", "duplicate state 'a'"),
        (
            "  - {from: b, send: c, to: a}",
            "  - {from: b, send: q, to: a}",
            "transitions[1].send",
            "unknown channel 'q'",
        ),
        (
            "  - {from: a, receive: c, to: a}",
            "  - {from: a, receive: q, to: a}",
            "transitions[2].receive",
            "unknown channel 'q'",
        ),
        ("of: [b]", "of: [b, nowhere]", "invariants[0].of[1]", "unknown state 'nowhere'"),
        ("robots: 2", "robots: two", "robots", "expected an integer, found a string 'two'"),
        ("robots: 2", "robots: 0", "robots", "at least 1 robot"),
        ("at_most: 1", "at_most: [1]", "invariants[0].at_most", "expected an integer, found a list"),
        ("states: [a, b]", "states: {a: 1}", "states", "expected a list of state names, found a mapping"),
        (
            "  - {from: a, event: go, to: b}",
            "  - {from: a, event: go, send: c, to: b}",
            "transitions[0]",
            "exactly one of event, send, receive; found event, send",
        ),
        ("  - {from: a, event: go, to: b}", "  - {from: a, to: b}", "transitions[0]", "found none"),
        ("  - {from: a, event: go, to: b}", "  - {from: a, event: go}", "transitions[0]", "missing key 'to'"),
        ("channels: {c: unicast}", "channels: {c: multicast}", "channels.c", "broadcast or unicast"),
        ("progress: [go]", "progress: [went]", "progress[0]", "unknown event or channel 'went'"),
        ("initial: a", "initial: z", "initial", "unknown state 'z'"),
        ("name: t", "name: t\ncolour: red", "colour", "unknown key 'colour'"),
    ],
)
def test_bad_spec_names_file_key_path_and_value(old: str, new: str, path: str, needle: str) -> None:
    assert old in GOOD
    err = _error(GOOD.replace(old, new))
    assert err.file == "bad.yaml"
    assert err.path == path
    assert needle in str(err)
    assert str(err).startswith("bad.yaml:")
    assert err.line is not None


def test_missing_key() -> None:
    err = _error(GOOD.replace("initial: a\n", ""))
    assert "missing key 'initial'" in str(err)


def test_line_number_points_at_the_bad_row() -> None:
    err = _error(GOOD.replace("  - {from: b, send: c, to: a}", "  - {from: b, send: q, to: a}"))
    assert err.line == 8


def test_not_yaml() -> None:
    err = _error("name: [unclosed\n")
    assert "not valid YAML" in str(err)


def test_timing_keys_must_name_a_transition() -> None:
    bad = GOOD + 'timing:\n  physical:\n    "b->b": [1, 2]\n'
    assert "no transition from 'b' to 'b'" in str(_error(bad))
    bad = GOOD + 'timing:\n  physical:\n    "a->b": [1, -2]\n'
    assert "timing.physical.a->b[1]" in str(_error(bad))


def test_unreachable_state_warns() -> None:
    text = GOOD.replace("states: [a, b]", "states: [a, b, lonely]")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parse_spec(text, file="w.yaml")
    assert any(issubclass(w.category, SpecWarning) and "'lonely' is unreachable" in str(w.message) for w in caught)


def test_missing_file() -> None:
    with pytest.raises(SpecError, match="no such file"):
        load_spec(ROOT / "nope.yaml")
