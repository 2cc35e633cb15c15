"""Hostile command lines: every program, every flag, refused as one line and a hint, exit code 2.

The programs and their flags are read from the parsers themselves (``swarmrt``'s
subcommands, the programs it dispatches to, ``python -m robots`` and ``python -m
world``), so a new flag is swept as soon as it exists: a flag that takes a value
must have a value type of :mod:`swarmrt.core.argtypes`, a list of choices, or be
named below as free text (paths, endpoints, KEY=VALUE), which the programs check
once they run.  Parsing is tested in-process (argparse exits with SystemExit(2));
whole programs run in-process where they fail before any process or network
starts, and a sample runs as real processes.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import swarmrt.cli.commands as cli
from swarmrt.core import argtypes

ROOT = Path(__file__).resolve().parent.parent
FLAWED = str(ROOT / "robots" / "specs" / "paper_flawed.yaml")
SCENARIO = str(sorted((ROOT / "swarmrt" / "ops" / "scenarios").glob("*.yaml"))[0])
MAX_LINE = 400

# Free text: each is checked where it is used (a file that must exist or be written, endpoints, KEY=VALUE lists).
ZENOH = {"zenoh_mode", "zenoh_connect", "zenoh_listen", "zenoh_lease_ms", "zenoh_tls_root_ca", "zenoh_tls_cert"}
ZENOH |= {"zenoh_tls_key", "zenoh_tls_dir", "zenoh_tls_name"}  # zenoh_transport checks these, flags or environment
FREE_TEXT = {
    "check": {"spec"},
    "repair": {"spec", "output"},
    "csp": {"spec", "cspm", "promela"},
    "up": {"spec", "substrate", "sub", "env", "record_video", "zenoh_connect", "tls_dir"},
    "snapshot": {"output"},
    "supervise": {"spec", "key_file", *ZENOH},
    "router": {"listen", "tls_root_ca", "tls_cert", "tls_key"},
    "certs": {"hosts"},
    "dash": {"run_dir", "replay", "key_file", "spec", *ZENOH},
    "inject": {"run_dir", "compose", "key_file", "spec", "only", "args", *ZENOH},
    "scenario": {"file", "spec", "substrate"},
    "fuzz": {"faults", "spec", "substrate", "replay"},
    "campaign": {"designs", "substrates", "sweep", "env"},
    "recover": {"paths"},
    "conform": {"run_dir"},
    "robots": {"spec", "substrate", "sub", "env", "key_file", *ZENOH},
    "world": {"key_file", "record_video", *ZENOH},
}

HOSTILE: dict[str, list[str]] = {
    "number": ["nan", "inf", "-inf", "NaN", "-1", "1e400", "9" * 30, "9" * 5000, "", " ", "abc", "1,5", "0x10"],
    "word": ["nan", "-1", "", "x" * 300, "\udcff", "NOPE", "9" * 5000],
    "name": ["", " ", "x" * 300, "a/b", "*", "$x", "a b", "\udcff", "a\n", "é"],
    "dir": ["", "/proc/x/y", "/dev/null/x", "/proc/self/status/x", "x" * 300 + "/y", "a\0b"],
}
HOSTILE["number"] += ["\udcff", "x" * 300]
EITHER = ["0", "1e9", "18446744073709551616", "1"]  # legal for some flags: accepted, or refused in one line


def _programs() -> dict[str, tuple[argparse.ArgumentParser, Callable[[list[str]], int]]]:
    """Every program: its parser and the main that runs it, read from ``swarmrt``'s own parser."""
    out: dict[str, tuple[argparse.ArgumentParser, Callable[[list[str]], int]]] = {}
    top = cli.build_parser()
    (sub,) = [a for a in top._actions if isinstance(a, argparse._SubParsersAction)]
    for name, parser in sub.choices.items():
        if name in cli.PROCESSES:
            module = importlib.import_module(cli.PROCESSES[name][0])
            parser = module.parser()
        out[name] = (parser, lambda argv, name=name: cli.main([name, *argv]))
    for name in set(cli.PROCESSES) - set(out):
        module = importlib.import_module(cli.PROCESSES[name][0])
        out[name] = (module.parser(), lambda argv, name=name: cli.main([name, *argv]))
    from robots import process
    from world import server

    out["robots"] = (process.parser(), process.main)
    out["world"] = (server.parser(), server.main)
    return out


PROGRAMS = _programs()


def _kind(action: argparse.Action) -> str | None:
    if action.type in argtypes.KINDS:
        return argtypes.KINDS[action.type]  # type: ignore[index]
    if action.choices is not None:
        return "word"
    return None


def _takes_value(action: argparse.Action) -> bool:
    return action.nargs != 0 and not isinstance(action, (argparse._HelpAction, argparse._VersionAction))


def _placeholder(action: argparse.Action, tmp: Path) -> list[str]:
    """A legal value for a required argument, so that parsing reaches the flag under test."""
    kind = _kind(action)
    if action.choices is not None:
        value = next(iter(action.choices))
    elif kind == "number":
        value = "2"
    elif kind == "name":
        value = "s1"
    elif kind == "dir":
        value = str(tmp)
    elif action.dest == "spec":
        value = FLAWED
    elif action.dest == "file":
        value = SCENARIO
    else:
        value = "a"
    return [value] if not action.option_strings else [action.option_strings[0], value]


def _required(parser: argparse.ArgumentParser, tmp: Path, skip: argparse.Action) -> list[str]:
    args: list[str] = []
    for a in parser._actions:
        if a is skip or not _takes_value(a):
            continue
        if (a.option_strings and a.required) or (not a.option_strings and a.nargs not in ("*", "?")):
            args += _placeholder(a, tmp)
    return args


def _sweep() -> Iterator[tuple[str, argparse.Action]]:
    for name, (parser, _) in sorted(PROGRAMS.items()):
        for a in parser._actions:
            if _takes_value(a) and not isinstance(a, argparse._SubParsersAction):
                yield name, a


def test_every_flag_with_a_value_is_typed_or_named_as_free_text() -> None:
    untyped = {(name, a.dest) for name, a in _sweep() if _kind(a) is None}
    allowed = {(name, dest) for name, dests in FREE_TEXT.items() for dest in dests}
    assert untyped - allowed == set(), "give these flags a swarmrt.core.argtypes type or choices"
    assert allowed - untyped == set(), "stale FREE_TEXT entries"


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[int | None, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            parser.parse_args(argv)
        except SystemExit as exc:
            return (exc.code if isinstance(exc.code, int) else -1), err.getvalue()
    return None, err.getvalue()


def _one_line_and_hint(parser: argparse.ArgumentParser, stderr: str, needle: str) -> str | None:
    """None if ``stderr`` is one error line naming ``needle``, with the hint at its end; else what is wrong."""
    prog, who = parser.prog, getattr(parser, "who", parser.prog)
    lines = stderr.splitlines()
    if len(lines) != 1:
        return f"{len(lines)} lines: {stderr[:300]!r}"
    if ": error: " not in lines[0] or needle not in lines[0]:
        return f"not an error line naming {needle}: {lines[0][:300]!r}"
    if len(lines[0]) > MAX_LINE:
        return f"an error line of {len(lines[0])} characters"
    if not lines[0].startswith(f"{who}: error: ") or not lines[0].endswith(f" (see `{prog} --help`)"):
        return f"no hint: {lines[0][-80:]!r}"
    return None


@pytest.mark.timeout(120)  # about 5 s: 1,570 parses
def test_hostile_values_of_every_flag_are_refused_in_one_line(tmp_path: Path) -> None:
    problems: list[str] = []
    swept = 0
    for name, action in _sweep():
        parser = PROGRAMS[name][0]
        kind = _kind(action)
        if kind is None:
            continue
        base = _required(parser, tmp_path, action)
        flag = action.option_strings[0] if action.option_strings else None
        label = flag or action.dest
        for value in HOSTILE[kind] + EITHER:
            if flag is None:
                argv = [*base, value]
            else:  # "--flag=-1": a value that looks like a flag reaches the flag even with nargs="?"
                argv = [*base, f"{flag}={value}"] if value.startswith("-") else [*base, flag, value]
            try:
                code, stderr = _parse(parser, argv)
            except BaseException as exc:  # the bug this test hunts: anything but SystemExit(2)
                problems.append(f"{name} {label} {value[:20]!r}: {type(exc).__name__}: {exc}")
                continue
            swept += 1
            if code is None:
                if value in EITHER:
                    continue
                problems.append(f"{name} {label} {value[:20]!r}: accepted")
                continue
            needle = "/".join(action.option_strings) or str(action.metavar or action.dest)
            why = _one_line_and_hint(parser, stderr, needle) if code == 2 else f"exit {code}"
            if why:
                problems.append(f"{name} {label} {value[:20]!r}: {why}")
    assert not problems, f"{len(problems)} problems, e.g.\n" + "\n".join(problems[:25])
    assert swept > 1000, swept  # the sweep reached the flags (about 100 flags x 10-20 values)


def _run(name: str, argv: list[str]) -> tuple[int, str]:
    main = PROGRAMS[name][1]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else -1
    return code, err.getvalue()


# Each refused before the fix with a traceback, or accepted silently (the last column: what the line names).
DEFECTS = [
    ("supervise", ["--spec", FLAWED, "--stall-s", "inf"], "--stall-s"),
    ("supervise", ["--spec", FLAWED, "--stall-s", "nan"], "--stall-s"),
    ("supervise", ["--spec", FLAWED, "--grace-s", "inf"], "--grace-s"),
    ("supervise", ["--spec", FLAWED, "--grace-s", "nan"], "--grace-s"),
    ("supervise", ["--spec", FLAWED, "--robots", "-1"], "--robots"),
    ("supervise", ["--spec", FLAWED, "--robots", "0"], "--robots"),
    ("supervise", ["--spec", FLAWED, "--log-level", "NOPE"], "--log-level"),
    ("supervise", ["--spec", FLAWED, "--run-dir", "/proc/x"], "--run-dir"),
    ("supervise", ["--spec", FLAWED, "--duration", "nan"], "--duration"),
    ("up", ["--spec", FLAWED, "--run-dir", "/proc/x"], "--run-dir"),
    ("up", ["--spec", FLAWED, "--swarm", "s" * 300], "--swarm"),
    ("up", ["--spec", FLAWED, "--duration", "nan"], "--duration"),
    ("up", ["--spec", FLAWED, "--duration", "-1"], "--duration"),
    ("up", ["--spec", FLAWED, "--stall-s", "inf"], "--stall-s"),
    ("up", ["--spec", FLAWED, "--window-ms", "nan"], "--window-ms"),
    ("campaign", ["--out", "/proc/x"], "--out"),
    ("campaign", ["--trials", "-1"], "--trials"),
    ("campaign", ["--duration", "nan"], "--duration"),
    ("robots", ["--id", "0", "--spec", FLAWED, "--run-dir", "/proc/x"], "--run-dir"),
    ("robots", ["--id", "-1", "--spec", FLAWED], "--id"),
    ("robots", ["--id", "0", "--spec", FLAWED, "--log-level", "NOPE"], "--log-level"),
    ("robots", ["--id", "0", "--spec", FLAWED, "--pulse-ms", "inf"], "--pulse-ms"),
    ("world", ["--robots", "2", "--run-dir", "/proc/x"], "--run-dir"),
    ("world", ["--robots", "2", "--duration", "nan"], "--duration"),
    ("paper", ["--duration", "nan"], "--duration"),
    ("paper", ["--duration", "-1"], "--duration"),
    ("paper", ["--world-duration", "inf"], "--world-duration"),
    ("fuzz", ["--duration", "nan"], "--duration"),
    ("fuzz", ["--jobs", "0"], "--jobs"),
    ("scenario", [SCENARIO, "--duration", "-1"], "--duration"),
    ("inject", ["--timeout", "nan", "heal"], "--timeout"),
    ("dash", ["--wait", "inf"], "--wait"),
    ("certs", ["--out", "/proc/x", "--hosts", "a"], "--out"),
    ("certs", ["--out", "/tmp", "--hosts", "a", "--days", "0"], "--days"),
    ("router", ["--lease-ms", "-1"], "--lease-ms"),
]


@pytest.mark.parametrize(("name", "argv", "flag"), DEFECTS, ids=[f"{n} {' '.join(a[-2:])}" for n, a, _ in DEFECTS])
def test_the_reported_bad_invocations_are_usage_errors(name: str, argv: list[str], flag: str) -> None:
    code, stderr = _run(name, argv)
    assert code == 2, stderr
    assert _one_line_and_hint(PROGRAMS[name][0], stderr, flag) is None, stderr


def test_client_mode_without_a_router_is_a_usage_error(tmp_path: Path) -> None:
    """It used to run the swarm in peer mode on loopback, as if --zenoh-mode had not been given."""
    code, stderr = _run("up", ["--spec", FLAWED, "--zenoh-mode", "client", "--run-dir", str(tmp_path / "run")])
    assert code == 2
    assert stderr.splitlines() == [
        "swarmrt: error: --zenoh-mode client needs --zenoh-connect ENDPOINT, a Zenoh router's (tcp/HOST:7447)"
    ]
    assert not (tmp_path / "run").exists()  # refused before anything was made


# An output file may be called anything ("nan", "-"): these are the names that cannot be written.
OUT_FILES = {"": "/dev/null/x", "x" * 300: "x" * 300, "/": "/", "9" * 5000: "9" * 5000}
KEY = "hostile.key"  # a valid swarm key, written into the test's working directory
FREE_VALUES = ["", "nan", "-", "/proc/x/y", "\udcff", "x" * 300, "/dev/null", "/", "a=b=c", "9" * 5000]

# Free-text flags, each in a command that refuses the bad value before any process or network starts.
FREE_RUNS: list[tuple[str, Callable[[str], list[str]]]] = [
    ("check", lambda v: [v]),
    ("csp", lambda v: [FLAWED, "--cspm", OUT_FILES.get(v, "/proc/x/y")]),
    ("csp", lambda v: [FLAWED, "--promela", OUT_FILES.get(v, "/proc/x/y")]),
    ("up", lambda v: ["--spec", v]),
    ("up", lambda v: ["--spec", FLAWED, "--substrate", v]),
    ("up", lambda v: ["--spec", FLAWED, "--sub", v]),
    ("up", lambda v: ["--spec", FLAWED, "--env", v]),
    ("up", lambda v: ["--spec", FLAWED, "--zenoh-connect", v]),
    ("supervise", lambda v: ["--spec", v]),
    ("supervise", lambda v: ["--spec", FLAWED, "--key-file", v]),
    ("supervise", lambda v: ["--spec", FLAWED, "--key-file", KEY, "--run-dir", ".", "--zenoh-mode", v]),
    ("supervise", lambda v: ["--spec", FLAWED, "--key-file", KEY, "--run-dir", ".", "--zenoh-lease-ms", v]),
    ("supervise", lambda v: ["--spec", FLAWED, "--key-file", KEY, "--run-dir", ".", "--zenoh-connect", v + ",x"]),
    ("robots", lambda v: ["--id", "0", "--spec", v]),
    ("robots", lambda v: ["--id", "0", "--spec", FLAWED, "--substrate", v]),
    ("robots", lambda v: ["--id", "0", "--spec", FLAWED, "--sub", v]),
    ("robots", lambda v: ["--id", "0", "--spec", FLAWED, "--env", v]),
    ("robots", lambda v: ["--id", "0", "--spec", FLAWED, "--key-file", v]),
    ("world", lambda v: ["--robots", "2", "--key-file", v]),
    ("scenario", lambda v: [v]),
    ("fuzz", lambda v: ["--spec", v]),
    ("fuzz", lambda v: ["--substrate", v]),
    ("fuzz", lambda v: ["--faults", v + ",x"]),
    ("fuzz", lambda v: ["--replay", v]),
    ("campaign", lambda v: ["--designs", v + ",x"]),
    ("campaign", lambda v: ["--substrates", v + ",x"]),
    ("campaign", lambda v: ["--sweep", v + ",x"]),
    ("inject", lambda v: ["--run-dir", v, "heal"]),
    ("inject", lambda v: ["--swarm", "s", "--key-file", v, "heal"]),
    ("dash", lambda v: ["--run-dir", v]),
    ("dash", lambda v: ["--replay", v, "--once"]),
    ("dash", lambda v: ["--swarm", "s", "--key-file", v]),
    ("router", lambda v: ["--listen", v + ",x"]),
    ("certs", lambda v: ["--out", "/tmp", "--hosts", v + ",a b"]),
]


@pytest.mark.parametrize(("name", "argv_of"), FREE_RUNS, ids=[f"{n}-{i}" for i, (n, _) in enumerate(FREE_RUNS)])
def test_free_text_flags_refuse_hostile_values_in_one_line(
    name: str, argv_of: Callable[[str], list[str]], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from swarmrt.wire import generate_key, write_key

    monkeypatch.chdir(tmp_path)  # whatever a program writes by default lands here
    monkeypatch.delenv("SWARMRT_KEY", raising=False)
    write_key(tmp_path / KEY, generate_key())
    problems = []
    for value in FREE_VALUES:
        try:
            code, stderr = _run(name, argv_of(value))
        except BaseException as exc:  # a traceback, in a real process
            problems.append(f"{value[:20]!r}: {type(exc).__name__}: {exc}")
            continue
        lines = stderr.splitlines()
        if code != 2 or not 1 <= len(lines) <= 2 or "error" not in lines[0] or len(lines[0]) > MAX_LINE:
            problems.append(f"{value[:20]!r}: exit {code}, {stderr[:300]!r}")
    assert not problems, "\n".join(problems)


SAMPLE = [
    ["-m", "swarmrt", "supervise", "--spec", FLAWED, "--stall-s", "nan"],
    ["-m", "swarmrt", "up", "--spec", FLAWED, "--swarm", "s" * 300],
    ["-m", "swarmrt", "up", "--spec", FLAWED, "--zenoh-mode", "client"],
    ["-m", "swarmrt", "campaign", "--out", "/proc/x"],
    ["-m", "swarmrt", "check", FLAWED, "--robots", "9" * 5000],
    ["-m", "robots", "--id", "0", "--spec", FLAWED, "--run-dir", "/proc/x"],
    ["-m", "world", "--robots", "2", "--log-level", "NOPE"],
]


@pytest.mark.parametrize("argv", SAMPLE, ids=[" ".join(a[1:4]) for a in SAMPLE])
def test_a_sample_as_real_processes(argv: list[str]) -> None:
    out = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    lines = out.stderr.splitlines()
    assert 1 <= len(lines) <= 2, out.stderr
    assert "error:" in lines[0], out.stderr
    assert len(lines[0]) <= MAX_LINE, out.stderr


def test_every_program_is_a_subcommand_of_swarmrt() -> None:
    """The error for an unknown command lists the parser's subcommands: that list must hold every program."""
    (sub,) = [a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(cli.PROCESSES) <= set(sub.choices)
    code, stderr = _run("check", [])  # any program will do: the top-level parser answers first
    assert code == 2
    assert "spec" in stderr
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert cli.main(["nope"]) == 2
    assert all(name in err.getvalue() for name in cli.PROCESSES), err.getvalue()


def test_the_directory_probe_leaves_nothing_behind(tmp_path: Path) -> None:
    """--run-dir a/b/c is checked by making it, then removed again: parsing has no lasting effect."""
    assert argtypes.output_dir(str(tmp_path / "a" / "b" / "c")) == str(tmp_path / "a" / "b" / "c")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(argparse.ArgumentTypeError, match="cannot write"):
        argtypes.output_dir(str(tmp_path / "file" / "sub"))
    assert [p.name for p in tmp_path.iterdir()] == ["file"]


def test_error_lines_cut_long_words_and_keep_the_rest() -> None:
    line = argtypes.one_line(f"key file '{'9' * 5000}': no such file\nsecond line")
    assert line.startswith("key file '999")
    assert line.endswith("(5003 characters) no such file second line")
    assert len(line) < 200


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("duration: 28", "duration: abc", "swarm.duration"),
        ("duration: 28", "duration: .nan", "swarm.duration"),
        ("seed: 16", "seed: x", "swarm.seed"),
        ("robots: 3", "robots: 2.5", "swarm.robots"),
    ],
)
def test_a_scenario_files_swarm_values_are_checked_too(tmp_path: Path, old: str, new: str, key: str) -> None:
    """The flags are typed; the scenario's own swarm block fills what they leave out and went to float()/int()."""
    text = (ROOT / "swarmrt" / "ops" / "scenarios" / "hlc-skew.yaml").read_text(encoding="utf-8")
    assert old in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(old, new).replace("robots/specs/", f"{ROOT}/robots/specs/"), encoding="utf-8")
    code, stderr = _run("scenario", [str(bad), "--run-dir", str(tmp_path / "run")])
    assert code == 2, stderr
    (line,) = stderr.splitlines()
    assert line.startswith(f"swarmrt scenario: error: {bad}: {key}: expected"), line
    assert not (tmp_path / "run").exists()


def test_a_prefix_of_a_flag_is_not_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["check", "robots/specs/paper_flawed.yaml", "--robot", "2"]) == 2
    assert "--robot" in capsys.readouterr().err
