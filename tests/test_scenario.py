"""Fault scenarios (:mod:`swarmrt.sim.scenario`): the parser, the seeded nemesis and the timeline."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.errors import SpecError
from swarmrt.core.faults import Fault, Heal
from swarmrt.sim.scenario import (
    ACTIONS,
    NEMESIS_FAULTS,
    Action,
    Checks,
    Scenario,
    Step,
    Timeline,
    load_scenario,
    nemesis_steps,
    parse_scenario,
)

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "swarmrt" / "ops" / "scenarios").glob("*.yaml"))


def one(step: dict[str, Any]) -> Scenario:
    return parse_scenario({"steps": [step]})


def only(step: dict[str, Any]) -> Step:
    sc = one(step)
    assert len(sc.steps) == 1
    return sc.steps[0]


def bad(doc: object, *fragments: str) -> SpecError:
    """parse_scenario(doc) raises a SpecError whose message holds every fragment, in order."""
    with pytest.raises(SpecError) as ei:
        parse_scenario(doc)
    msg = str(ei.value)
    assert re.search(".*".join(map(re.escape, fragments)), msg), msg
    return ei.value


def bad_step(step: dict[str, Any], *fragments: str) -> SpecError:
    return bad({"steps": [step]}, *fragments)


def run(tl: Timeline, ticks: list[float]) -> list[tuple[float, Action]]:
    out: list[tuple[float, Action]] = []
    for t in ticks:
        out += [(t, a) for a in tl.due(t)]
    return out


def grid(lo: float, hi: float, dt: float = 0.25) -> list[float]:
    n = round((hi - lo) / dt)
    assert 0 <= n <= 10_000
    return [lo + i * dt for i in range(n + 1)]


# --------------------------------------------------------------------------- shipped files


def test_there_are_shipped_scenarios() -> None:
    assert len(SHIPPED) >= 5, SHIPPED


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_loads(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.about.strip()
    assert sc.steps
    assert sc.path == str(path)
    assert sc.with_robots(3).steps == Timeline(sc, 3).scenario.steps
    tl = Timeline(sc, 3)
    assert not tl.done()
    assert {s.do for s in sc.steps} <= set(ACTIONS)
    assert len({s.id for s in sc.steps}) == len(sc.steps)
    for s in sc.steps:
        assert s.describe().startswith(s.id + ": ")


def test_shipped_loss_bursts_expands() -> None:
    sc = load_scenario(ROOT / "swarmrt" / "ops" / "scenarios" / "loss-bursts.yaml")
    assert [(s.id, s.at, s.for_s, s.args["p"]) for s in sc.steps] == [
        ("burst.0", 3.0, 3.0, 0.5),
        ("burst.1", 9.0, 3.0, 0.5),
        ("burst.2", 15.0, 3.0, 0.5),
    ]
    assert sc.checks.live_within_s == 12
    assert sc.checks.min_rounds == 2


def test_shipped_master_killed_after_sync_plays() -> None:
    tl = Timeline(load_scenario(ROOT / "swarmrt" / "ops" / "scenarios" / "master-killed-after-sync.yaml"), 3)
    tl.saw(1.0, 0, "path_finding")  # before at: 2, ignored
    assert run(tl, grid(0, 3)) == []
    tl.saw(3.5, 1, "path_finding")
    fired = run(tl, grid(3.5, 10))
    assert [(t, a.do, a.robot) for t, a in fired] == [(3.5, "kill", 1), (6.5, "restart", 1)]
    assert tl.done()
    assert tl.waiting() == []
    assert tl.last_fault_end == pytest.approx(6.5)


def test_shipped_nemesis_is_a_schedule() -> None:
    sc = load_scenario(ROOT / "swarmrt" / "ops" / "scenarios" / "nemesis.yaml")
    assert sc.nemesis is not None
    assert all(s.origin == "nemesis" for s in sc.steps)
    assert sc.steps == tuple(nemesis_steps(sc.nemesis, f"{sc.path}.nemesis"))


# --------------------------------------------------------------------------- parsing: actions


@pytest.mark.parametrize(
    ("step", "args", "for_s"),
    [
        ({"do": "kill", "robot": 1}, {"robot": 1}, None),
        ({"do": "kill", "robot": 1, "for": 3}, {"robot": 1}, 3.0),
        ({"do": "stop", "robot": 2, "for": 5}, {"robot": 2}, 5.0),
        ({"do": "cont", "robot": 0}, {"robot": 0}, None),
        ({"do": "restart", "robot": 2}, {"robot": 2}, None),
        ({"do": "partition", "groups": "0,1|2"}, {"groups": "0,1|2"}, None),
        ({"do": "partition", "isolate": 0, "for": 8}, {"isolate": 0}, 8.0),
        ({"do": "heal"}, {}, None),
        ({"do": "heal", "kind": "loss"}, {"kind": "loss"}, None),
        ({"do": "loss", "p": 0.5}, {"p": 0.5}, None),
        ({"do": "loss", "p": "50%", "robots": "0,2", "for": 2}, {"p": 0.5, "robots": "0,2"}, 2.0),
        ({"do": "delay", "ms": 200}, {"ms": 200.0}, None),
        ({"do": "delay", "ms": 200, "jitter": 50, "robots": "1"}, {"ms": 200.0, "jitter": 50.0, "robots": "1"}, None),
        ({"do": "delay", "ms": "200±50"}, {"ms": 200.0, "jitter": 50.0}, None),
        ({"do": "delay", "ms": "200"}, {"ms": 200.0}, None),
        ({"do": "dup", "p": 0.25}, {"p": 0.25}, None),
        ({"do": "reorder", "p": "10%"}, {"p": pytest.approx(0.1)}, None),
        ({"do": "skew", "robot": 2, "ms": 400}, {"robot": 2, "ms": 400.0}, None),
        ({"do": "skew", "robot": 0, "ms": -300, "for": 14}, {"robot": 0, "ms": -300.0}, 14.0),
        ({"do": "pause-world", "for": 2}, {}, 2.0),
    ],
    ids=lambda v: v.get("do") if isinstance(v, dict) and "do" in v else None,
)
def test_each_action_parses(step: dict[str, Any], args: dict[str, Any], for_s: float | None) -> None:
    s = only({"at": 4, **step})
    assert s.do == step["do"]
    assert s.at == 4.0
    assert dict(s.args) == args
    assert s.for_s == for_s
    assert s.id == "s0"
    assert s.origin == "steps"
    assert s.index == 0
    assert s.when_state is None
    assert s.after == 0.0


def test_every_action_is_covered() -> None:
    assert set(ACTIONS) == {
        "kill",
        "stop",
        "cont",
        "restart",
        "partition",
        "heal",
        "loss",
        "delay",
        "dup",
        "reorder",
        "skew",
        "pause-world",
    }


@pytest.mark.parametrize(
    ("step", "needs"),
    [
        ({"do": "kill"}, "kill needs robot"),
        ({"do": "stop"}, "stop needs robot"),
        ({"do": "cont"}, "cont needs robot"),
        ({"do": "restart"}, "restart needs robot"),
        ({"do": "skew", "ms": 5}, "skew needs robot"),
        ({"do": "skew", "robot": 1}, "skew needs ms"),
        ({"do": "loss"}, "loss needs p"),
        ({"do": "dup"}, "dup needs p"),
        ({"do": "reorder"}, "reorder needs p"),
        ({"do": "delay"}, "delay needs ms"),
        ({"do": "pause-world"}, "pause-world needs for"),
    ],
)
def test_required_keys(step: dict[str, Any], needs: str) -> None:
    bad_step({"at": 1, **step}, "scenario.steps[0]", needs)


def test_at_defaults_to_zero() -> None:
    assert only({"do": "kill", "robot": 0}).at == 0.0


@pytest.mark.parametrize(
    ("p", "value"),
    [(0.5, 0.5), ("50%", 0.5), ("0.5", 0.5), (0, 0.0), (1, 1.0), ("100%", 1.0), ("0%", 0.0)],
)
def test_probability_forms(p: object, value: float) -> None:
    assert only({"do": "loss", "p": p}).args["p"] == pytest.approx(value)


@pytest.mark.parametrize("p", [1.5, -0.1, "150%", "half", True, None, [0.5]])
def test_bad_probability(p: object) -> None:
    with pytest.raises(SpecError, match=re.escape("scenario.steps[0]")):
        one({"do": "loss", "p": p})


def test_bad_probability_names_the_key() -> None:
    bad_step({"do": "loss", "p": 1.5}, "scenario.steps[0].p", "1.5")
    bad_step({"do": "loss", "p": "150%"}, "scenario.steps[0].p", "150%")


@pytest.mark.parametrize(
    ("ms", "base", "jitter"), [("200±50", 200.0, 50.0), ("200+-50", 200.0, 50.0), ("5±5", 5.0, 5.0)]
)
def test_delay_jitter_forms(ms: str, base: float, jitter: float) -> None:
    s = only({"do": "delay", "ms": ms})
    assert s.args["ms"] == base
    assert s.args["jitter"] == jitter


@pytest.mark.parametrize("ms", ["fast", "200±", -5, True, "700000"])
def test_bad_delay(ms: object) -> None:
    bad_step({"do": "delay", "ms": ms}, "scenario.steps[0].ms")


def test_skew_may_be_negative_and_delay_may_not() -> None:
    assert only({"do": "skew", "robot": 1, "ms": -500}).args["ms"] == -500.0
    bad_step({"do": "delay", "ms": -500}, "scenario.steps[0].ms", "-500")
    bad_step({"do": "skew", "robot": 1, "ms": "soon"}, "scenario.steps[0].ms", "may be negative", "'soon'")
    bad_step({"do": "skew", "robot": 1, "ms": float("nan")}, "scenario.steps[0].ms")


# --------------------------------------------------------------------------- parsing: repeat, when


def test_repeat_expands() -> None:
    sc = one({"id": "b", "at": 3, "do": "loss", "p": 0.5, "for": 2, "repeat": {"every": 6, "times": 4}})
    assert [s.id for s in sc.steps] == ["b.0", "b.1", "b.2", "b.3"]
    assert [s.at for s in sc.steps] == [3.0, 9.0, 15.0, 21.0]
    assert {s.for_s for s in sc.steps} == {2.0}
    assert {s.index for s in sc.steps} == {0}


def test_repeat_default_id_and_once() -> None:
    sc = parse_scenario(
        {
            "steps": [
                {"at": 1, "do": "kill", "robot": 0},
                {"at": 2, "do": "heal", "repeat": {"every": 1.5, "times": 2}},
                {"at": 5, "do": "cont", "robot": 0, "repeat": {"every": 1, "times": 1}},
            ]
        }
    )
    assert [(s.id, s.at) for s in sc.steps] == [("s0", 1.0), ("s1.0", 2.0), ("s1.1", 3.5), ("s2", 5.0)]


def test_repeat_for_must_be_shorter_than_every() -> None:
    bad_step(
        {"do": "loss", "p": 0.5, "for": 6, "repeat": {"every": 6, "times": 2}},
        "scenario.steps[0]",
        "for: 6",
        "every: 6",
    )
    bad_step({"do": "loss", "p": 0.5, "for": 7, "repeat": {"every": 6, "times": 2}}, "shorter")
    assert len(one({"do": "loss", "p": 0.5, "for": 5.9, "repeat": {"every": 6, "times": 2}}).steps) == 2


@pytest.mark.parametrize(
    ("repeat", "path"),
    [
        ({"every": 6}, "scenario.steps[0].repeat"),
        ({"every": 6, "times": 2, "extra": 1}, "scenario.steps[0].repeat"),
        ([6, 2], "scenario.steps[0].repeat"),
        ({"every": 0, "times": 2}, "scenario.steps[0].repeat.every"),
        ({"every": 2, "times": 0}, "scenario.steps[0].repeat.times"),
        ({"every": 2, "times": 1001}, "scenario.steps[0].repeat.times"),
        ({"every": 2, "times": 2.5}, "scenario.steps[0].repeat.times"),
        ({"every": 2, "times": True}, "scenario.steps[0].repeat.times"),
    ],
)
def test_bad_repeat(repeat: object, path: str) -> None:
    bad_step({"do": "heal", "repeat": repeat}, path)


def test_when_any_robot() -> None:
    s = only({"at": 2, "when": {"enters": "path_finding"}, "do": "kill", "robot": "$robot", "for": 3, "after": 0.5})
    assert s.when_state == "path_finding"
    assert s.when_robot is None
    assert s.args["robot"] == "$robot"
    assert s.after == 0.5
    assert "when any robot enters path_finding (+0.5 s)" in s.describe()


def test_when_one_robot() -> None:
    s = only({"at": 2, "when": {"enters": "consensus", "robot": 1}, "do": "partition", "isolate": "$robot"})
    assert s.when_state == "consensus"
    assert s.when_robot == 1
    assert s.args["isolate"] == "$robot"
    assert "when robot 1 enters consensus" in s.describe()


@pytest.mark.parametrize(
    ("step", "path"),
    [
        ({"do": "kill", "robot": "$robot"}, "scenario.steps[0]"),
        ({"do": "skew", "robot": "$robot", "ms": 5}, "scenario.steps[0]"),
        ({"do": "partition", "isolate": "$robot"}, "scenario.steps[0]"),
    ],
)
def test_robot_var_needs_when(step: dict[str, Any], path: str) -> None:
    bad_step(step, path, "$robot", "no `when`")


@pytest.mark.parametrize(
    ("when", "path"),
    [
        ("path_finding", "scenario.steps[0].when"),
        ({"state": "x"}, "scenario.steps[0].when"),
        ({"enters": 5}, "scenario.steps[0].when"),
        ({"enters": "x", "robot": 1, "who": 2}, "scenario.steps[0].when"),
        ({"enters": "x", "robot": "$robot"}, "scenario.steps[0].when.robot"),
        ({"enters": "x", "robot": -1}, "scenario.steps[0].when.robot"),
        ({"enters": "x", "robot": True}, "scenario.steps[0].when.robot"),
    ],
)
def test_bad_when(when: object, path: str) -> None:
    bad_step({"when": when, "do": "kill", "robot": "$robot"}, path)


@pytest.mark.parametrize("robot", [-1, "1", 1.0, True, "$robots"])
def test_bad_robot_ref(robot: object) -> None:
    bad_step({"do": "kill", "robot": robot}, "scenario.steps[0].robot", repr(robot))


def test_partition_needs_exactly_one_of_groups_isolate() -> None:
    bad_step({"do": "partition"}, "scenario.steps[0]", "exactly one of groups")
    bad_step({"do": "partition", "groups": "0|1", "isolate": 2}, "scenario.steps[0]", "exactly one of groups")


# --------------------------------------------------------------------------- parsing: errors


def test_unknown_action() -> None:
    bad_step({"at": 1, "do": "explode"}, "scenario.steps[0].do", "'explode'", "known: kill")
    bad_step({"at": 1}, "scenario.steps[0].do", "None")
    bad({"steps": [{"do": "heal"}, {"do": 5}]}, "scenario.steps[1].do", "5")


def test_unknown_key_lists_what_the_action_takes() -> None:
    e = bad_step({"at": 1, "do": "kill", "robot": 0, "p": 0.5}, "scenario.steps[0]", "kill does not take p")
    assert "it takes after, at, do, for, id, repeat, robot, when" in str(e)
    bad_step({"do": "cont", "robot": 0, "for": 2}, "cont does not take for")
    bad_step({"do": "heal", "for": 2}, "heal does not take for")
    bad_step({"do": "loss", "p": 0.5, "ms": 5}, "loss does not take ms", "robots")


@pytest.mark.parametrize(
    ("step", "path", "value"),
    [
        ({"at": -1, "do": "heal"}, "scenario.steps[0].at", "-1"),
        ({"at": "soon", "do": "heal"}, "scenario.steps[0].at", "'soon'"),
        ({"at": float("inf"), "do": "heal"}, "scenario.steps[0].at", "inf"),
        ({"at": True, "do": "heal"}, "scenario.steps[0].at", "True"),
        ({"after": -2, "do": "heal", "at": 1}, "scenario.steps[0].after", "-2"),
        ({"do": "kill", "robot": 0, "for": 0}, "scenario.steps[0].for", "0"),
        ({"do": "kill", "robot": 0, "for": -3}, "scenario.steps[0].for", "-3"),
        ({"do": "pause-world", "for": 0}, "scenario.steps[0].for", "0"),
        ({"do": "delay", "ms": 5, "jitter": -1}, "scenario.steps[0].jitter", "-1"),
        ({"do": "loss", "p": 0.5, "robots": [0, 1]}, "scenario.steps[0].robots", "[0, 1]"),
        ({"do": "partition", "groups": True}, "scenario.steps[0].groups", "True"),
        ({"do": "heal", "id": ["a"]}, "scenario.steps[0].id", "['a']"),
        ({"do": "heal", "id": True}, "scenario.steps[0].id", "True"),
    ],
)
def test_bad_values_name_the_key(step: dict[str, Any], path: str, value: str) -> None:
    bad_step(step, path, value)


def test_step_not_a_mapping() -> None:
    bad({"steps": ["kill 1"]}, "scenario.steps[0]", "'kill 1'")
    bad({"steps": {"do": "heal"}}, "scenario.steps", "list")


def test_duplicate_ids() -> None:
    bad({"steps": [{"id": "a", "do": "heal"}, {"id": "a", "do": "heal", "at": 2}]}, "scenario", "a used twice")
    bad(
        {"steps": [{"id": "a", "do": "heal", "repeat": {"every": 1, "times": 2}}, {"id": "a.1", "do": "heal"}]},
        "a.1 used twice",
    )
    bad({"steps": [{"id": "s1", "do": "heal"}, {"do": "heal"}]}, "s1 used twice")


def test_integer_id_becomes_text() -> None:
    assert only({"id": 7, "do": "heal"}).id == "7"


def test_unknown_top_level_key() -> None:
    bad({"name": "x", "step": [], "steps": [{"do": "heal"}]}, "scenario", "unknown key(s) step", "known: name")


@pytest.mark.parametrize("doc", [{}, {"name": "x"}, {"steps": []}, {"steps": None, "checks": {}}])
def test_empty_scenario(doc: dict[str, Any]) -> None:
    bad(doc, "scenario", "no steps and no nemesis")


@pytest.mark.parametrize("doc", [None, [], "steps", 5])
def test_document_not_a_mapping(doc: object) -> None:
    bad(doc, "scenario", "expected a mapping")


@pytest.mark.parametrize(
    ("doc", "path"),
    [
        ({"name": "", "steps": [{"do": "heal"}]}, "scenario.name"),
        ({"name": 5, "steps": [{"do": "heal"}]}, "scenario.name"),
        ({"about": 5, "steps": [{"do": "heal"}]}, "scenario.about"),
        ({"swarm": {"robotz": 3}, "steps": [{"do": "heal"}]}, "scenario.swarm"),
        ({"swarm": [3], "steps": [{"do": "heal"}]}, "scenario.swarm"),
        ({"checks": {"live": 3}, "steps": [{"do": "heal"}]}, "scenario.checks"),
        ({"checks": {"safety": False}, "steps": [{"do": "heal"}]}, "scenario.checks.safety"),
        ({"checks": {"min_rounds": -1}, "steps": [{"do": "heal"}]}, "scenario.checks.min_rounds"),
        ({"checks": {"min_rounds": 1.5}, "steps": [{"do": "heal"}]}, "scenario.checks.min_rounds"),
        ({"checks": {"live_within_s": 0}, "steps": [{"do": "heal"}]}, "scenario.checks.live_within_s"),
    ],
)
def test_bad_top_level_values(doc: dict[str, Any], path: str) -> None:
    bad(doc, path)


def test_top_level_defaults_and_values() -> None:
    sc = parse_scenario(
        {
            "about": "a",
            "swarm": {"robots": 4, "seed": 2},
            "steps": [{"do": "heal"}],
            "checks": {"live_within_s": 9, "min_rounds": 3, "safety": True},
        },
        "some/dir/my-test.yaml",
    )
    assert sc.name == "my-test"
    assert sc.about == "a"
    assert sc.path == "some/dir/my-test.yaml"
    assert dict(sc.swarm) == {"robots": 4, "seed": 2}
    assert sc.checks.live_within_s == 9.0
    assert sc.checks.min_rounds == 3
    assert sc.nemesis is None
    assert parse_scenario({"steps": [{"do": "heal"}]}).checks.live_within_s is None


def test_where_names_the_file() -> None:
    with pytest.raises(SpecError, match=re.escape("faults/x.yaml.steps[0].at")):
        parse_scenario({"steps": [{"at": -1, "do": "heal"}]}, "faults/x.yaml")


def test_load_invalid_yaml(tmp_path: Path) -> None:
    p = tmp_path / "broken.yaml"
    p.write_text("name: broken\nsteps:\n  - {at: 1, do: heal\n  - {at: 2}\n")
    with pytest.raises(SpecError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert str(p) in msg
    assert "not valid YAML" in msg
    assert re.search(r"line \d+ column \d+", msg), msg


def test_load_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.yaml"
    with pytest.raises(SpecError, match=re.escape(f"{p}: no such scenario file")):
        load_scenario(p)


def test_load_a_directory(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="cannot read it"):
        load_scenario(tmp_path)


def test_load_names_file_in_key_path(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("steps:\n  - {at: 1, do: kill, robot: 0, for: 0}\n")
    with pytest.raises(SpecError, match=re.escape(f"{p}.steps[0].for")):
        load_scenario(p)
    p.write_text("steps:\n  - {at: 1, do: kill, robot: 0, for: 2}\n")
    sc = load_scenario(p)
    assert sc.name == "s"
    assert sc.steps[0].for_s == 2.0


# --------------------------------------------------------------------------- robots against the swarm


@pytest.mark.parametrize(
    ("step", "key", "robot"),
    [
        ({"do": "kill", "robot": 3}, "steps[0].robot", "robot 3"),
        ({"do": "skew", "robot": 7, "ms": 5}, "steps[0].robot", "robot 7"),
        ({"do": "partition", "isolate": 4}, "steps[0].isolate", "robot 4"),
        ({"when": {"enters": "x", "robot": 5}, "do": "kill", "robot": "$robot"}, "steps[0].when.robot", "robot 5"),
        ({"do": "partition", "groups": "0|3"}, "steps[0].groups", "robot 3"),
        ({"do": "loss", "p": 0.5, "robots": "0,9"}, "steps[0].robots", "robot 9"),
    ],
)
def test_robot_out_of_range(step: dict[str, Any], key: str, robot: str) -> None:
    sc = one(step)  # parses: the swarm size is not known yet
    for check in (lambda: sc.with_robots(3), lambda: Timeline(sc, 3)):
        with pytest.raises(SpecError) as ei:
            check()
        msg = str(ei.value)
        assert key in msg, msg
        assert robot in msg, msg
        assert "swarm of 3" in msg, msg
    assert one(step).with_robots(10) is not None


def test_groups_checked_against_the_swarm() -> None:
    with pytest.raises(SpecError, match="two groups"):
        one({"do": "partition", "groups": "0,1|1,2"}).with_robots(3)
    with pytest.raises(SpecError, match="partitions nothing"):
        one({"do": "partition", "groups": "0,1,2"}).with_robots(3)
    one({"do": "partition", "groups": "0,1"}).with_robots(3)  # robot 2 forms the other group


def test_nemesis_robot_ids_checked_against_the_swarm() -> None:
    sc = parse_scenario({"nemesis": {"seed": 3, "robots": 6, "faults": ["kill"], "until": 60}})
    assert max(s.args["robot"] for s in sc.steps) >= 3
    with pytest.raises(SpecError, match=r"nemesis\[\d+\]\.robot.*swarm of 3"):
        Timeline(sc, 3)
    Timeline(sc, 6)


# --------------------------------------------------------------------------- the nemesis

NEM = {"seed": 7, "start": 5, "until": 60, "gap": [1, 4], "max_for": 3}


def test_nemesis_is_deterministic() -> None:
    a = nemesis_steps(dict(NEM))
    b = nemesis_steps(dict(NEM))
    assert a == b
    assert len(a) >= 5
    assert parse_scenario({"nemesis": dict(NEM)}).steps == tuple(nemesis_steps(dict(NEM), "scenario.nemesis"))


def test_nemesis_seed_changes_schedule() -> None:
    base = [(s.at, s.do, dict(s.args), s.for_s) for s in nemesis_steps(dict(NEM))]
    for seed in (8, 9, 100):
        other = [(s.at, s.do, dict(s.args), s.for_s) for s in nemesis_steps({**NEM, "seed": seed})]
        assert other != base


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize(
    ("block", "robots"),
    [
        ({"start": 5, "until": 60, "gap": [1, 4], "max_for": 3}, 3),
        ({"start": 0, "until": 40, "gap": [0.5, 0.5], "max_for": 1, "faults": ["loss", "kill"]}, 3),
        ({"start": 2.5, "until": 90, "gap": [2, 6], "max_for": 4, "faults": ["partition", "skew", "stop"]}, 5),
        ({"start": 3, "until": 27, "gap": [1, 3], "max_for": 4, "faults": ["delay", "dup", "reorder"], "robots": 2}, 2),
    ],
)
def test_nemesis_properties(seed: int, block: dict[str, Any], robots: int) -> None:
    raw = {"seed": seed, **block}
    steps = nemesis_steps(raw, "nem", robots)
    kinds = set(block.get("faults", NEMESIS_FAULTS))
    start, until, max_for = float(block["start"]), float(block["until"]), float(block["max_for"])
    assert steps
    assert [s.id for s in steps] == [f"n{i}" for i in range(len(steps))]
    prev_end = None
    for s in steps:
        assert s.origin == "nemesis"
        assert s.do in kinds
        assert start <= s.at < until, s
        assert s.for_s is not None, s
        assert 0 < s.for_s <= max_for, s
        if prev_end is not None:
            assert s.at > prev_end, (s, prev_end)
        prev_end = s.at + s.for_s
        for key in ("robot", "isolate"):
            if key in s.args:
                assert 0 <= s.args[key] < robots
        if s.do in ("loss", "dup", "reorder"):
            assert 0 < s.args["p"] <= 0.9
        if s.do == "delay":
            assert s.args["ms"] > 0
            assert s.args["jitter"] >= 0
        if s.do == "skew":
            assert set(s.args) == {"robot", "ms"}
        if s.do == "partition":
            assert set(s.args) == {"isolate"}
    # every nemesis step is a valid, healing action in a Timeline of that swarm
    sc = Scenario("n", "", {}, tuple(steps), Checks())
    tl = Timeline(sc, robots)
    fired = run(tl, grid(0, until + max_for + 1, 0.05))
    assert tl.done()
    for _, a in fired:
        if isinstance(a.item, Fault):
            assert a.item.for_s == a.step.for_s
    undone = [a for _, a in fired if a.do in ("restart", "cont")]
    assert len(undone) == sum(1 for s in steps if s.do in ("kill", "stop"))


def test_nemesis_only_listed_kinds_each_appear() -> None:
    steps = nemesis_steps({"seed": 1, "start": 0, "until": 400, "gap": [1, 2], "max_for": 1})
    assert {s.do for s in steps} == set(NEMESIS_FAULTS)
    steps = nemesis_steps({"seed": 1, "start": 0, "until": 100, "faults": ["dup"]})
    assert {s.do for s in steps} == {"dup"}


def test_nemesis_defaults() -> None:
    steps = nemesis_steps({})
    assert steps
    assert all(5 <= s.at < 35 and s.for_s <= 4 for s in steps)
    assert nemesis_steps({"seed": 0}) == steps


@pytest.mark.parametrize(
    ("raw", "path"),
    [
        ([1, 2], "nem"),
        ({"sede": 1}, "nem"),
        ({"seed": "one"}, "nem.seed"),
        ({"seed": True}, "nem.seed"),
        ({"start": -1}, "nem.start"),
        ({"start": 10, "until": 10}, "nem.until"),
        ({"start": 10, "until": 5}, "nem.until"),
        ({"gap": 3}, "nem.gap"),
        ({"gap": [1, 2, 3]}, "nem.gap"),
        ({"gap": [0, 2]}, "nem.gap[0]"),
        ({"gap": [1, "x"]}, "nem.gap[1]"),
        ({"gap": [3, 1]}, "nem.gap"),
        ({"max_for": 0}, "nem.max_for"),
        ({"max_for": "4"}, "nem.max_for"),
        ({"robots": 1}, "nem.robots"),
        ({"robots": 2.5}, "nem.robots"),
        ({"faults": []}, "nem.faults"),
        ({"faults": ["loss", "heal"]}, "nem.faults"),
        ({"faults": ["pause-world"]}, "nem.faults"),
        ({"faults": "loss"}, "nem.faults"),
    ],
)
def test_nemesis_bad_keys(raw: object, path: str) -> None:
    with pytest.raises(SpecError) as ei:
        nemesis_steps(raw, "nem")
    assert path in str(ei.value), str(ei.value)


def test_nemesis_bad_key_in_scenario_names_path() -> None:
    bad({"nemesis": {"seed": 1, "gap": [3, 1]}}, "scenario.nemesis.gap", "MIN must not exceed MAX")
    bad({"nemesis": {"seed": 1, "typo": 1}}, "scenario.nemesis", "unknown key(s) typo")


def test_nemesis_and_steps_together() -> None:
    sc = parse_scenario({"steps": [{"id": "first", "at": 1, "do": "kill", "robot": 0}], "nemesis": {"seed": 2}})
    assert sc.steps[0].id == "first"
    assert sc.steps[0].origin == "steps"
    assert all(s.origin == "nemesis" for s in sc.steps[1:])
    assert len(sc.steps) > 1
    bad({"steps": [{"id": "n0", "do": "heal"}], "nemesis": {"seed": 2}}, "n0 used twice")


def test_nemesis_small_max_for_is_respected() -> None:
    steps = nemesis_steps({"seed": 1, "start": 0, "until": 20, "gap": [1, 2], "max_for": 0.3})
    assert max(s.for_s or 0 for s in steps) <= 0.3


def test_nemesis_rounding_keeps_steps_before_until() -> None:
    steps = nemesis_steps({"seed": 921, "start": 3, "until": 27, "gap": [1, 3], "max_for": 4})
    assert all(s.at < 27 for s in steps), [(s.id, s.at) for s in steps]


def test_nemesis_uses_the_scenario_swarm_size() -> None:
    sc = parse_scenario({"swarm": {"robots": 2}, "nemesis": {"seed": 1, "faults": ["kill"]}})
    Timeline(sc, 2)


# --------------------------------------------------------------------------- the timeline


def timeline(*steps: dict[str, Any], robots: int = 3) -> Timeline:
    return Timeline(parse_scenario({"steps": list(steps)}), robots)


def test_plain_step_fires_once_at_its_time() -> None:
    tl = timeline({"id": "k", "at": 5, "do": "kill", "robot": 1})
    assert not tl.done()
    assert [s.id for s in tl.waiting()] == ["k"]
    assert tl.due(0) == []
    assert tl.due(4.99) == []
    fired = run(tl, grid(5, 20, 0.5))
    assert len(fired) == 1
    t, a = fired[0]
    assert t == 5
    assert a.do == "kill"
    assert a.robot == 1
    assert a.item is None
    assert a.for_s is None
    assert a.bound_robot is None
    assert a.step.id == "k"
    assert tl.done()
    assert tl.waiting() == []
    assert [x for _, x in tl.fired] == [a]
    assert tl.last_fault_end == 5.0
    assert a.describe() == "kill robot 1"


def test_late_tick_fires_at_that_tick() -> None:
    tl = timeline({"at": 5, "do": "stop", "robot": 0, "for": 2})
    (a,) = tl.due(6)
    assert a.do == "stop"
    assert a.for_s == 2
    assert tl.due(7.9) == []
    (u,) = tl.due(8)
    assert u.do == "cont"
    assert u.robot == 0
    assert tl.last_fault_end == 8.0


def test_steps_fire_in_time_order() -> None:
    tl = timeline(
        {"id": "b", "at": 3, "do": "cont", "robot": 1},
        {"id": "a", "at": 1, "do": "stop", "robot": 1},
        {"id": "c", "at": 3, "do": "heal"},
    )
    assert [a.step.id for a in tl.due(1)] == ["a"]
    assert [a.step.id for a in tl.due(10)] == ["b", "c"]
    assert tl.done()


def test_when_step_waits_for_at_and_transition() -> None:
    tl = timeline({"id": "w", "at": 2, "when": {"enters": "path_finding"}, "do": "kill", "robot": "$robot"})
    tl.saw(0.5, 0, "path_finding")  # before at: ignored, and does not arm it later
    tl.saw(2.5, 1, "consensus")  # another state
    assert run(tl, grid(0, 6)) == []
    assert [s.id for s in tl.waiting()] == ["w"]
    tl.saw(6.1, 2, "path_finding")
    tl.saw(6.2, 0, "path_finding")  # the first match after at wins
    fired = run(tl, grid(6.25, 12))
    assert len(fired) == 1
    t, a = fired[0]
    assert t == 6.25
    assert a.robot == 2
    assert a.bound_robot == 2
    assert tl.done()


def test_when_at_boundary_counts() -> None:
    tl = timeline({"at": 2, "when": {"enters": "s"}, "do": "kill", "robot": "$robot"})
    tl.saw(2.0, 1, "s")
    (a,) = tl.due(2.0)
    assert a.robot == 1


def test_when_after_adds_delay() -> None:
    tl = timeline({"at": 2, "after": 1.5, "when": {"enters": "s"}, "do": "stop", "robot": "$robot", "for": 1})
    tl.saw(4, 2, "s")
    assert tl.due(4) == []
    assert tl.due(5.4) == []
    (a,) = tl.due(5.5)
    assert (a.do, a.robot) == ("stop", 2)
    assert tl.due(6.4) == []
    (u,) = tl.due(6.5)
    assert (u.do, u.robot) == ("cont", 2)
    assert tl.done()


def test_when_robot_restricts_the_match() -> None:
    tl = timeline({"at": 1, "when": {"enters": "s", "robot": 1}, "do": "kill", "robot": "$robot"})
    tl.saw(2, 0, "s")
    tl.saw(3, 2, "s")
    assert run(tl, grid(0, 4)) == []
    tl.saw(5, 1, "s")
    (a,) = tl.due(5)
    assert a.robot == 1
    assert a.bound_robot == 1


def test_when_step_with_fixed_robot() -> None:
    tl = timeline({"at": 1, "when": {"enters": "s"}, "do": "kill", "robot": 0})
    tl.saw(3, 2, "s")
    (a,) = tl.due(3)
    assert a.robot == 0
    assert a.bound_robot == 2


def test_when_partition_isolates_bound_robot() -> None:
    tl = timeline(
        {"id": "iso", "at": 2, "when": {"enters": "path_finding"}, "do": "partition", "isolate": "$robot", "for": 8},
        robots=4,
    )
    tl.saw(3, 2, "path_finding")
    (a,) = tl.due(3)
    assert a.do == "partition"
    assert a.bound_robot == 2
    assert isinstance(a.item, Fault)
    assert a.item.kind == "partition"
    assert a.item.id == "iso"
    assert a.item.groups == (frozenset({2}), frozenset({0, 1, 3}))
    assert a.item.for_s == 8
    assert a.for_s == 8
    assert tl.last_fault_end == 11
    assert tl.done()  # network faults end by themselves at the robots


def test_when_skew_binds_robot() -> None:
    tl = timeline({"at": 0, "when": {"enters": "s"}, "do": "skew", "robot": "$robot", "ms": -250, "for": 4})
    tl.saw(1, 1, "s")
    (a,) = tl.due(1)
    assert isinstance(a.item, Fault)
    assert a.item.kind == "skew"
    assert a.item.robots == frozenset({1})
    assert a.item.ms == -250
    assert a.item.for_s == 4


def test_kill_for_schedules_restart() -> None:
    tl = timeline({"at": 2, "when": {"enters": "consensus"}, "do": "kill", "robot": "$robot", "for": 3})
    tl.saw(4, 1, "consensus")
    fired = run(tl, grid(0, 12))
    assert [(t, a.do, a.robot) for t, a in fired] == [(4, "kill", 1), (7, "restart", 1)]
    assert fired[0][1].for_s == 3
    assert fired[0][1].describe() == "kill robot 1 for 3 s"
    assert fired[1][1].step is fired[0][1].step
    assert tl.done()


def test_stop_for_schedules_cont_and_done_waits_for_it() -> None:
    tl = timeline({"at": 1, "do": "stop", "robot": 2, "for": 5})
    (a,) = tl.due(1)
    assert a.do == "stop"
    assert a.robot == 2
    assert not tl.done()
    assert tl.waiting() == []
    assert tl.due(5.9) == []
    (u,) = tl.due(6)
    assert (u.do, u.robot) == ("cont", 2)
    assert tl.done()


def test_permanent_kill_and_plain_cont_have_no_undo() -> None:
    tl = timeline({"at": 1, "do": "kill", "robot": 0}, {"at": 2, "do": "cont", "robot": 1})
    fired = run(tl, grid(0, 20))
    assert [a.do for _, a in fired] == ["kill", "cont"]
    assert tl.done()


def test_network_fault_items() -> None:
    tl = timeline(
        {"id": "l", "at": 1, "do": "loss", "p": "50%", "robots": "0,2", "for": 3},
        {"id": "d", "at": 1, "do": "delay", "ms": "200±50", "for": 2},
        {"id": "u", "at": 1, "do": "dup", "p": 0.2},
        {"id": "r", "at": 1, "do": "reorder", "p": 0.1, "for": 1},
        {"id": "g", "at": 1, "do": "partition", "groups": "0|1,2", "for": 4},
        {"id": "s", "at": 1, "do": "skew", "robot": 2, "ms": 400, "for": 14},
        {"at": 9, "do": "heal", "kind": "loss"},
        {"at": 9, "do": "heal"},
    )
    items = {a.step.id: a.item for a in tl.due(1)}
    assert items["l"] == Fault("l", "loss", p=0.5, robots=frozenset({0, 2}), for_s=3.0)
    assert items["d"] == Fault("d", "delay", ms=200.0, jitter_ms=50.0, for_s=2.0)
    assert items["u"] == Fault("u", "dup", p=0.2)
    assert items["r"] == Fault("r", "reorder", p=0.1, for_s=1.0)
    assert items["g"] == Fault("g", "partition", groups=(frozenset({0}), frozenset({1, 2})), for_s=4.0)
    assert items["s"] == Fault("s", "skew", ms=400.0, robots=frozenset({2}), for_s=14.0)
    assert tl.last_fault_end == 15.0
    assert [a.item for a in tl.due(9)] == [Heal(None, "loss"), Heal(None, None)]
    assert tl.last_fault_end == 15.0
    assert tl.done()


def test_repeated_network_fault_ids_and_end() -> None:
    tl = timeline({"id": "b", "at": 3, "do": "loss", "p": 0.5, "for": 3, "repeat": {"every": 6, "times": 3}})
    fired = run(tl, grid(0, 30))
    assert [(t, a.item.id if a.item else None) for t, a in fired] == [(3, "b.0"), (9, "b.1"), (15, "b.2")]
    assert tl.last_fault_end == 18


def test_pause_world_action() -> None:
    tl = timeline({"at": 4, "do": "pause-world", "for": 2.5})
    (a,) = tl.due(4)
    assert a.do == "pause-world"
    assert a.for_s == 2.5
    assert a.robot is None
    assert a.item is None
    assert tl.last_fault_end == 6.5
    assert tl.done()


def test_last_fault_end_is_the_max() -> None:
    tl = timeline(
        {"at": 1, "do": "kill", "robot": 0, "for": 10},
        {"at": 5, "do": "loss", "p": 0.5, "for": 1},
        {"at": 6, "do": "heal"},
    )
    ends = []
    for t in grid(0, 15):
        tl.due(t)
        ends.append(tl.last_fault_end)
    assert ends == sorted(ends)
    assert tl.last_fault_end == 11


def test_waiting_lists_a_when_step_that_never_matched() -> None:
    tl = timeline(
        {"id": "plain", "at": 1, "do": "heal"},
        {"id": "never", "at": 2, "when": {"enters": "nowhere"}, "do": "kill", "robot": "$robot"},
        {"id": "other", "at": 2, "when": {"enters": "s", "robot": 0}, "do": "kill", "robot": "$robot"},
    )
    tl.saw(3, 1, "s")
    tl.saw(4, 2, "path_finding")
    run(tl, grid(0, 30))
    assert [s.id for s in tl.waiting()] == ["never", "other"]
    assert not tl.done()
    assert [a.step.id for _, a in tl.fired] == ["plain"]


def test_transitions_after_firing_are_ignored() -> None:
    tl = timeline({"at": 0, "when": {"enters": "s"}, "do": "kill", "robot": "$robot"})
    tl.saw(1, 0, "s")
    assert len(tl.due(1)) == 1
    tl.saw(2, 1, "s")
    assert run(tl, grid(1, 10)) == []
    assert len(tl.fired) == 1


def test_two_when_steps_each_match_once() -> None:
    tl = timeline(
        {"id": "a", "at": 2, "when": {"enters": "consensus"}, "do": "kill", "robot": "$robot", "for": 3},
        {"id": "b", "at": 14, "when": {"enters": "consensus"}, "do": "kill", "robot": "$robot", "for": 3},
    )
    tl.saw(3, 0, "consensus")
    fired = run(tl, grid(0, 13))
    tl.saw(13.5, 2, "consensus")  # before b's at
    tl.saw(15, 1, "consensus")
    fired += run(tl, grid(13.25, 25))
    assert [(t, a.step.id, a.do, a.robot) for t, a in fired] == [
        (3, "a", "kill", 0),
        (6, "a", "restart", 0),
        (15, "b", "kill", 1),
        (18, "b", "restart", 1),
    ]
    assert tl.done()


def test_step_id_must_be_a_fault_id_at_load() -> None:
    with pytest.raises(SpecError, match=re.escape("scenario.steps[0].id")):
        parse_scenario({"steps": [{"id": "my fault", "at": 1, "do": "loss", "p": 0.5}]})


@pytest.mark.parametrize(
    "step",
    [
        {"at": 1, "do": "delay", "ms": 700000},
        {"at": 1, "do": "delay", "ms": 5, "jitter": 700000},
        {"at": 1, "do": "skew", "robot": 0, "ms": 4_000_000},
    ],
    ids=["delay-ms", "delay-jitter", "skew-ms"],
)
def test_fault_bounds_checked_at_load(step: dict[str, Any]) -> None:
    with pytest.raises(SpecError, match=re.escape("scenario.steps[0]")):
        parse_scenario({"steps": [step]})


def test_heal_by_id_of_an_outside_fault() -> None:
    tl = timeline({"at": 2, "do": "heal", "fault": "manual"})
    (a,) = tl.due(2)
    assert a.item == Heal("manual", None)


def test_heal_a_step_by_its_id() -> None:
    tl = timeline(
        {"id": "cut", "at": 1, "do": "partition", "isolate": 0},
        {"at": 5, "do": "heal", "fault": "cut"},
    )
    assert [a.item for a in tl.due(5)][-1] == Heal("cut", None)


def test_heal_kind_is_checked() -> None:
    with pytest.raises(SpecError, match=re.escape("scenario.steps[0].kind")):
        parse_scenario({"steps": [{"do": "heal", "kind": "loos"}]})


@pytest.mark.parametrize(
    ("step", "item"),
    [
        ({"id": "heal-all", "at": 3, "do": "heal"}, Heal(None, None)),
        ({"id": "h", "at": 3, "do": "heal", "kind": "loss"}, Heal(None, "loss")),
    ],
    ids=["all", "kind"],
)
def test_heal_step_with_its_own_id(step: dict[str, Any], item: Heal) -> None:
    (a,) = timeline(step).due(3)
    assert a.item == item
