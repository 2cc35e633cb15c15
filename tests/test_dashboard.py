"""The live dashboard: its pure model and rendering (fed sealed envelopes), and ``swarmrt dash`` in tmux."""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from harness.run_json import write_run_json
from rich.console import Console

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.core.spec import Spec, load_spec
from swarmrt.ops import dash
from swarmrt.ops.dashboard import (
    FILTERS,
    SPEEDS,
    LinkCell,
    Model,
    Snapshot,
    View,
    WorldView,
    arena_map,
    decode,
    log_rows,
    render,
    sparkline,
    state_at,
    timeline_lines,
)
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.run_info import Links, RunNetwork
from swarmrt.wire import BROADCAST, OPERATOR, SUPERVISOR, Envelope, Opener, Sealer, generate_key

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "robots" / "specs"
CORRECTED = SPECS / "paper_corrected.yaml"
FLAWED = SPECS / "paper_flawed.yaml"
SWARM = "dash-test"
T0 = 1_700_000_000.0  # the "now" of the first input, in seconds


class Feed:
    """Seals transitions the way robots do and opens them the way the dashboard does."""

    def __init__(self, spec: Spec, k: int = 3) -> None:
        self.key = generate_key()
        self.k = k
        self.sealers = [Sealer(self.key, SWARM, i, 1) for i in range(k)]
        self.supervisor = Sealer(self.key, SWARM, SUPERVISOR, 1)
        self.operator = Sealer(self.key, SWARM, OPERATOR, 1)
        self.opener = Opener(self.key, SWARM, k)
        self.model = Model(spec, k, swarm=SWARM)
        self.steps = [0] * k
        self.states = [spec.initial] * k
        self.wall = int(T0 * 1e9)

    def env(self, robot: int, kind: Kind, round_: int, body: dict[str, Any], receiver: int = BROADCAST) -> Envelope:
        self.wall += 1000
        return self.opener.open(self.sealers[robot].seal(receiver, kind, round_, Hlc(self.wall, 0), body))

    def move(self, robot: int, dst: str, label: str, now: float, round_: int = 0, master: int = -1) -> None:
        body = {
            "src": self.states[robot],
            "dst": dst,
            "label": label,
            "master": master,
            "path": None,
            "restarts": 0,
            "step": self.steps[robot],
        }
        self.model.on_transition(self.env(robot, Kind.TRANSITION, round_, body), T0 + now)
        self.steps[robot] += 1
        self.states[robot] = dst

    def boot_all(self, now: float = 0.0, round_: int = 0) -> None:
        for i in range(self.k):
            self.model.on_presence(i, True, T0 + now)
            self.move(i, self.states[i], "boot", now, round_)

    def stats(
        self,
        robot: int,
        now: float,
        links: list[list[Any]] | None = None,
        faults: list[list[Any]] | None = None,
        *,
        skew_ms: float = 0.0,
        restarts: int = 0,
    ) -> None:
        """Robot ``robot``'s heartbeat: ``links`` rows [src, delivered, lost, faulted, delay_ms]."""
        body = {
            "state": self.states[robot],
            "restarts": restarts,
            "step": self.steps[robot],
            "sent": 10 * robot,
            "received": 20 * robot,
            "rejected": robot,
            "skew_ms": skew_ms,
            "links": links or [],
            "faults": faults or [],
        }
        self.model.on_stats(self.env(robot, Kind.STATS, 0, body), T0 + now)

    def restart(self, robot: int) -> None:
        """A new incarnation of ``robot``: a new epoch, seqs from 1 again."""
        self.sealers[robot] = Sealer(self.key, SWARM, robot, self.sealers[robot].epoch + 1)

    def command(self, body: dict[str, Any], now: float) -> None:
        self.wall += 1000
        frame = self.operator.seal(BROADCAST, Kind.FAULT, -1, Hlc(self.wall, 0), body)
        self.model.on_fault_command(self.opener.open(frame), T0 + now)

    def verdict(self, body: dict[str, Any], now: float) -> None:
        self.wall += 1000
        frame = self.supervisor.seal(BROADCAST, Kind.VERDICT, body["round"], Hlc(self.wall, 0), body)
        self.model.on_verdict(self.opener.open(frame).body, T0 + now)

    def snapshot(self, now: float) -> Snapshot:
        return self.model.snapshot(T0 + now)


def text_of(snap: Snapshot, width: int = 120, **kw: Any) -> str:
    console = Console(record=True, width=width)
    console.print(render(snap, **kw))
    return console.export_text()


def row_of(text: str, robot: int) -> list[str]:
    """The cells of robot ``robot``'s row in the robots table."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("│")]
        if len(cells) > 10 and cells[1] == str(robot):
            return cells[1:-1]
    raise AssertionError(f"no row for robot {robot} in:\n{text}")


# --------------------------------------------------------------------------- the corrected design


def one_round(f: Feed) -> None:
    """Round 0: robot 1 detects and leads, robots 0 and 2 follow."""
    f.boot_all(0.0)
    f.move(1, "detection", "locate", 1.0)
    f.move(1, "consensus", "detect", 1.5)
    f.move(0, "awaiting_path", "sync?", 1.52)
    f.move(2, "awaiting_path", "sync?", 1.53)
    f.move(1, "path_finding", "sync!", 1.55)


def test_robot_rows_show_state_time_round_role_and_queue_position() -> None:
    f = Feed(load_spec(CORRECTED))
    one_round(f)
    snap = f.snapshot(2.0)
    text = text_of(snap)
    assert row_of(text, 0)[:6] == ["0", "awaiting_path", "0.5s", "0", "follower", "0"]
    assert row_of(text, 1)[:6] == ["1", "path_finding", "0.5s", "0", "master", "1"]
    assert row_of(text, 2)[:6] == ["2", "awaiting_path", "0.5s", "0", "follower", "2"]
    assert all(row_of(text, i)[8] == "alive" for i in range(3))
    assert "LEGAL (awaiting_path, path_finding, awaiting_path): one-path-finder holds" in text
    assert snap.legal
    assert snap.robots[1].role == "master"
    assert snap.robots[1].queue_pos == 1
    assert "q quit · p pause · 0-9 select" in text


def test_candidate_role_and_the_queue_of_a_later_round() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0, round_=4)
    f.move(2, "detection", "locate", 1.0, round_=4)
    f.move(2, "consensus", "detect", 1.2, round_=4)
    snap = f.snapshot(1.5)
    r = snap.robots[2]
    assert (r.state, r.role, r.round) == ("consensus", "candidate", 4)
    assert [x.queue_pos for x in snap.robots] == [2, 0, 1]  # queue(4, 3) = (1, 2, 0)
    assert row_of(text_of(snap), 2)[4] == "candidate"


def test_the_consensus_round_with_its_master_and_duration() -> None:
    f = Feed(load_spec(CORRECTED))
    one_round(f)
    f.move(1, "path_following", "path!", 1.7, master=1)
    f.move(0, "path_following", "path?", 1.75, master=1)
    snap = f.snapshot(2.0)
    (rd,) = snap.rounds
    assert (rd.round, rd.master) == (0, 1)
    assert rd.started == pytest.approx(T0 + 1.5)
    assert rd.decided == pytest.approx(T0 + 1.55)
    assert rd.duration == pytest.approx(0.05)
    assert rd.path_sent == pytest.approx(T0 + 1.7)
    text = text_of(snap)
    line = next(ln for ln in text.splitlines() if re.search(r"│\s+0 │\s+1 │", ln))
    assert [c.strip() for c in line.split("│")][1:7] == ["0", "1", "1.50s", "1.55s", "50 ms", "1.70s"]


def test_time_in_state_survives_pseudo_transitions_and_duplicates_are_ignored() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    f.move(0, "detection", "locate", 1.0)
    before = f.snapshot(3.0).robots[0]
    stale = f.env(0, Kind.TRANSITION, 0, {**_body("idle", "detection", "locate"), "step": 1})
    f.model.on_transition(stale, T0 + 2.5)  # the same step again: ignored
    after = f.snapshot(3.0).robots[0]
    assert before == after
    assert after.in_state_s == pytest.approx(2.0)
    assert f.model.transitions == 4


def _body(src: str, dst: str, label: str) -> dict[str, Any]:
    return {"src": src, "dst": dst, "label": label, "master": -1, "path": None, "restarts": 0, "step": 0}


def test_a_crashed_robot_leaves_the_meta_state_and_a_stopped_one_is_not_a_crash() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    f.model.on_presence(1, False, T0 + 1.0)
    f.move(2, "idle", "stop", 1.5)
    f.model.on_presence(2, False, T0 + 1.6)
    snap = f.snapshot(2.0)
    assert [r.status for r in snap.robots] == ["alive", "crashed", "stopped"]
    assert snap.meta == ("idle", None, None)
    text = text_of(snap)
    assert row_of(text, 1)[8] == "crashed"
    assert row_of(text, 2)[8] == "stopped"
    assert row_of(text, 1)[9] == "1.0s ago"
    assert row_of(text, 1)[1:3] == ["idle?", "1.0s"]  # its state is not known since, nor counted on
    assert snap.unknown == (1,)
    assert snap.verdict == "UNKNOWN"
    assert not snap.legal
    assert "UNKNOWN (idle, ?, ✗): robot 1's state is unknown" in text
    assert "LEGAL" not in text.replace("ILLEGAL", "")
    f.move(1, "idle", "boot", 2.5)  # it came back
    back = f.snapshot(3.0)
    assert back.robots[1].status == "alive"
    assert (back.verdict, back.unknown) == ("LEGAL", ())
    assert "LEGAL (idle, idle, ✗): one-path-finder holds" in text_of(back)


def test_a_partition_leaves_the_meta_state_unknown_not_legal() -> None:
    """The operator's case: robot 0 cut off while the others are in a round: UNKNOWN, never LEGAL."""
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    f.move(1, "detection", "locate", 1.0)
    f.move(1, "consensus", "detect", 1.2)
    f.move(2, "awaiting_path", "sync?", 1.3)
    f.model.on_presence(0, False, T0 + 2.0)  # its frames stopped: crashed, or behind a partition
    snap = f.snapshot(2.5)
    assert (snap.verdict, snap.unknown, snap.legal) == ("UNKNOWN", (0,), False)
    text = text_of(snap)
    assert "UNKNOWN (?, consensus, awaiting_path): robot 0's state is unknown" in text
    assert "LEGAL (" not in text.replace("ILLEGAL (", "")
    never = Model(load_spec(CORRECTED), 3).snapshot(T0)  # nobody heard of yet
    assert (never.verdict, never.unknown) == ("UNKNOWN", (0, 1, 2))


def test_known_robots_breaking_an_invariant_are_illegal_whatever_the_unknown_ones_do() -> None:
    f = Feed(load_spec(FLAWED))
    f.boot_all(0.0, round_=-1)
    for i in (0, 1):
        f.move(i, "detection", "locate", 1.0, round_=-1)
        f.move(i, "path_finding", "detect", 1.1, round_=-1)
    f.model.on_presence(2, False, T0 + 1.2)
    snap = f.snapshot(1.5)
    assert snap.verdict == "ILLEGAL"
    assert "ILLEGAL (path_finding, path_finding, ?): one-path-finder broken by robots 0, 1" in text_of(snap)
    assert "at most 1 (and 1 robot unknown)" in text_of(snap, width=200)


def test_the_run_ends_when_every_robot_stopped_and_time_in_state_stops_counting() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    f.move(0, "detection", "locate", 1.0)
    for i in range(3):
        f.move(i, f.states[i], "stop", 3.0)
        f.model.on_presence(i, False, T0 + 3.0 + i / 10)
    early, late = f.snapshot(4.0), f.snapshot(60.0)
    assert early.ended == late.ended == pytest.approx(T0 + 3.2)
    assert early.verdict == "ENDED"
    assert [r.in_state_s for r in early.robots] == [r.in_state_s for r in late.robots]
    assert early.robots[0].in_state_s == pytest.approx(2.0)  # 1.0 to 3.0: detection until it went down
    text = text_of(late)
    assert "RUN ENDED at 3.2s: the meta-state was never seen illegal" in text
    assert "LEGAL (" not in text
    assert "run ended: every robot stopped" in text
    assert "(none yet)" not in text  # no verdict will come: the verdicts panel says none, not "none yet"
    assert row_of(text, 0)[2] == "2.0s"


def test_the_header_shows_swarm_time_from_the_runs_start_not_the_dashboards_uptime() -> None:
    f = Feed(load_spec(CORRECTED))
    f.model = Model(load_spec(CORRECTED), 3, swarm=SWARM, origin=T0 - 5.0)  # the run started 5 s before the stamps
    f.boot_all(0.0)
    snap = f.snapshot(30.0)  # the dashboard has been up 30 s
    assert snap.swarm_t == pytest.approx(5.0, abs=0.01)
    head = text_of(snap).splitlines()[0]
    assert "swarm t=5.0s" in head
    assert "t=30" not in head
    assert Model(load_spec(CORRECTED), 3).snapshot(T0).swarm_t is None


# --------------------------------------------------------------------------- the flawed design


def test_the_flawed_design_with_two_robots_in_path_finding_is_shown_illegal_in_red() -> None:
    f = Feed(load_spec(FLAWED))
    f.boot_all(0.0, round_=-1)
    for i, at in ((0, 1.0), (1, 1.1)):
        f.move(i, "detection", "locate", at, round_=-1)
        f.move(i, "path_finding", "detect", at + 0.3, round_=-1)
    f.verdict(
        {
            "verdict": "illegal-meta-state",
            "text": "invariant one-path-finder violated by robots 0, 1",
            "robots": [0, 1],
            "round": -1,
            "start": [f.wall, 0],
            "end": None,
        },
        1.45,
    )
    snap = f.snapshot(2.0)
    assert not snap.legal
    assert snap.broken[0].name == "one-path-finder"
    assert snap.broken[0].robots == (0, 1)
    assert [r.role for r in snap.robots] == ["-", "-", "-"]
    assert snap.rounds == ()
    console = Console(record=True, width=120, force_terminal=True, color_system="truecolor")
    console.print(render(snap))
    plain = console.export_text(clear=False)
    styled = console.export_text(styles=True)
    wanted = (
        "ILLEGAL (path_finding, path_finding, idle): one-path-finder broken by robots 0, 1 in {path_finding}, at most 1"
    )
    assert wanted in plain
    line = next(ln for ln in styled.splitlines() if "ILLEGAL" in ln)
    assert re.search(r"\x1b\[[0-9;]*41[;m]", line), repr(line)  # on a red background
    assert "illegal-meta-state: invariant one-path-finder violated by robots 0, 1" in plain
    assert "no consensus block in this design" in plain
    assert row_of(plain, 0)[:6] == ["0", "path_finding", "0.7s", "-", "-", "-"]


def test_the_verdict_log_keeps_the_last_n() -> None:
    spec = load_spec(CORRECTED)
    m = Model(spec, 3, verdicts=3)
    for i in range(5):
        m.on_verdict({"verdict": "crash", "text": f"robot {i} went down", "robots": [i], "round": 0}, T0 + i)
    snap = m.snapshot(T0 + 5)
    assert [v.text for v in snap.verdicts] == ["robot 2 went down", "robot 3 went down", "robot 4 went down"]
    text = text_of(snap).split("╭─ verdicts")[1].split("╭─ network")[0]
    assert "crash: robot 4 went down" in text
    assert "robot 1 went down" not in text


# --------------------------------------------------------------------------- the past: event log, timeline, keys


def test_the_event_log_filters_by_kind_and_robot_and_scrolls_back() -> None:
    f = Feed(load_spec(CORRECTED))
    one_round(f)
    stall = {"verdict": "stall", "text": "no progress for 10 s", "robots": [0], "round": 0}
    f.verdict({**stall, "start": [f.wall, 0], "end": None}, 1.8)
    f.command({"action": "set", "args": {"id": "f1", "kind": "loss", "p": 0.5}}, 1.9)
    snap = f.snapshot(2.0)
    shown, older, newer = log_rows(snap, View())
    assert (len(shown), newer) == (8, 0)
    assert shown[-1].text == "command set f1 loss p=0.5"
    assert older == len(snap.log) - 8
    verdicts, _, _ = log_rows(snap, View(filter="verdict"))
    assert [r.text for r in verdicts] == ["stall: no progress for 10 s"]
    robot1, _, _ = log_rows(snap, View(selected=1, filter="state"))
    assert [r.text for r in robot1] == [
        "robot 1 idle (boot) · round 0",
        "robot 1 idle → detection (locate) · round 0",
        "robot 1 detection → consensus (detect) · round 0",
        "robot 1 consensus → path_finding (sync!) · round 0",
    ]
    back, older_back, newer_back = log_rows(snap, View(scroll=3))
    assert back[-1] == snap.log[-4]
    assert (newer_back, older_back) == (3, max(0, len(snap.log) - 11))
    far, _, _ = log_rows(snap, View(scroll=10_000))  # clamped: the oldest page
    assert far[0] == snap.log[0]
    text = text_of(snap, view=View(filter="verdict"))
    assert "events · filter verdict" in text
    assert "robot 1 idle → detection" not in text
    text = text_of(snap, view=View(scroll=3))
    assert "↓ 3 newer (G: follow)" in text
    assert "command set f1" not in text.split("╭─ events")[1].split("╭─ verdicts")[0]


def test_the_timeline_draws_each_robots_state_in_its_lane_and_illegal_time_on_red() -> None:
    spec = load_spec(FLAWED)
    f = Feed(spec)
    f.boot_all(0.0, round_=-1)
    f.move(0, "detection", "locate", 10.0, round_=-1)
    f.move(0, "path_finding", "detect", 20.0, round_=-1)
    f.move(1, "detection", "locate", 20.0, round_=-1)
    f.move(1, "path_finding", "detect", 30.0, round_=-1)  # two path finders from 30 s: illegal
    f.move(0, "path_following", "f", 40.0, round_=-1)  # legal again from 40 s
    f.model.on_presence(2, False, T0 + 50.0)
    snap = f.snapshot(60.0)
    assert snap.illegal == ((T0 + 30.0, T0 + 40.0),)
    assert state_at(snap.lanes[0], T0 + 25.0) == (True, "path_finding")
    assert state_at(snap.lanes[2], T0 + 55.0) == (True, None)
    assert state_at(snap.lanes[0], T0 - 1.0) == (False, None)
    label = max(len(x) for x in spec.states) + 1
    lines = timeline_lines(snap, label + 60, View())  # one column a second, 0..60 s
    lanes = {ln.plain[:label].strip(): ln for ln in lines[:-1]}
    assert list(lanes) == [*spec.states, "?"]
    assert lanes["idle"].plain[label:][:10] == "*" * 10  # all three idle
    assert lanes["detection"].plain[label + 10 : label + 20] == "0" * 10
    assert lanes["path_finding"].plain[label + 30 : label + 40] == "*" * 10  # robots 0 and 1
    assert lanes["path_following"].plain[label + 40 : label + 50] == "0" * 10
    assert lanes["?"].plain[label + 50 :] == "2" * 10
    assert lines[-1].plain.split() == ["0s", "60s"]
    idle = lanes["idle"]
    red = [i for i in range(len(idle.plain)) if "red" in str(idle.get_style_at_offset(Console(), i))]
    assert red == list(range(label + 30, label + 40))
    one = timeline_lines(snap, label + 60, View(selected=1))
    assert {ln.plain[:label].strip(): ln.plain[label:] for ln in one[:-1]}["path_finding"][30:40] == "1" * 10
    assert "timeline · every robot · last 60s · red: illegal meta-state" in text_of(snap)


def test_the_keys_change_the_view_purely() -> None:
    v = View()
    assert v.key("?", 3).help
    assert not v.key("?", 3).key("esc", 3).help
    assert v.key("p", 3).paused
    assert not v.key("p", 3).key(" ", 3).paused
    assert v.key("1", 3).selected == 1
    assert v.key("1", 3).key("1", 3).selected is None
    assert v.key("7", 3) == v  # no robot 7
    assert [v := v.key("f", 3) for _ in FILTERS][-1].filter == "all"
    assert [x.filter for x in (View().key("f", 3), View().key("f", 3).key("f", 3))] == ["state", "verdict"]
    assert View().key("up", 3).key("k", 3).key("j", 3).scroll == 1
    assert View().key("down", 3).scroll == 0
    assert View().key("pgup", 3).scroll == 10
    assert View().key("left", 3).back_s == 15.0
    assert View().key("left", 3).key("l", 3).back_s == 0.0
    assert View(scroll=5, back_s=30.0).key("G", 3) == View()
    assert View().key("+", 3) == View()  # live: no speed
    assert View(speed=1.0).key("+", 3).speed == 2.0
    assert View(speed=1.0).key("-", 3).key("-", 3).speed == 0.25
    assert View(speed=SPEEDS[-1]).key("+", 3).speed == SPEEDS[-1]
    assert View().key("q", 3).quit
    assert decode("a\x1b[A\x1b[B\x1b[C\x1b[D\x1b[5~\x1b[6~\x1b\x1b[99zq") == [
        "a", "up", "down", "right", "left", "pgup", "pgdn", "esc", "q"
    ]  # fmt: skip


def test_the_help_screen_lists_every_key() -> None:
    f = Feed(load_spec(CORRECTED))
    one_round(f)
    text = text_of(f.snapshot(2.0), view=View(help=True))
    assert "help · ? or Esc closes" in text
    for key in ("q", "p, space", "0-9", "f", "k ↑ / j ↓", "h ← / l →", "G, End", "+ / -"):
        assert any(ln.strip("│ ").startswith(key) for ln in text.splitlines()), key
    assert "robots" not in text.splitlines()[1]  # the help takes the panels' place
    assert "(in a replay: faster / slower)" in text
    assert "replay only" in text_of(f.snapshot(2.0), view=View(help=True, speed=1.0))


# --------------------------------------------------------------------------- the world


WORLD = {
    "time": 12.5,
    "step": 750,
    "episode": 2,
    "robots": [[-1.95, 1.9, 0.0], [0.0, 0.0, 1.5707963], [1.95, -1.95, 3.1415926]],  # cell centres
    "target": [0.65, -0.65, 0.0],
    "decoys": [[-0.95, -0.95, 0.0]],
    "in_goal": False,
}


def test_the_mini_map_draws_robots_target_decoys_and_goal() -> None:
    m = Model(load_spec(CORRECTED), 3)
    m.on_world_state(WORLD, T0)
    w = m.snapshot(T0).world
    assert isinstance(w, WorldView)
    assert w.episode == 2
    lines = arena_map(w, width=40, height=20)
    assert lines[0] == lines[-1] == "+" + "-" * 40 + "+"
    assert len(lines) == 22
    assert all(len(ln) == 42 for ln in lines)
    grid = [ln[1:-1] for ln in lines[1:-1]]
    assert grid[0][0] == "0"
    assert grid[10][20] == "1"
    assert grid[19][39] == "2"  # y up, x right
    assert grid[13][26] == "T"
    assert grid[14][10] == "o"
    # the goal (1.1, 1.1)-(1.9, 1.9): the top-right corner, about columns 31..39, rows 0..4
    assert all(grid[r][c] == "░" for r in range(1, 5) for c in range(32, 39))
    assert grid[6][30] == " "
    text = text_of(m.snapshot(T0))
    assert "arena · episode 2 · t 12.5s" in text
    for ch in ("0", "1", "2", "T", "o", "░"):
        assert any(ch in ln and "|" in ln for ln in text.splitlines()), ch
    assert row_of(text, 1)[6] == "+0.00 +0.00  +90°"


def test_without_a_world_the_map_says_so() -> None:
    text = text_of(Model(load_spec(CORRECTED), 3).snapshot(T0))
    assert "no world: no world/state seen" in text


# --------------------------------------------------------------------------- network, detail, footer


def test_messages_are_counted_per_robot_and_drawn_as_sparklines() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    body = {"channel": "path", "data": 1}
    for s in range(6):
        for _ in range(s + 1):  # robot 0 broadcasts more and more
            f.model.on_message(f.env(0, Kind.PLAIN, 0, body), T0 + s + 0.5)
    f.model.on_message(f.env(1, Kind.PLAIN, 0, body, receiver=2), T0 + 5.5)
    snap = f.snapshot(5.9)
    assert [sum(snap.rates_out[i]) for i in range(3)] == [21, 1, 0]
    assert [sum(snap.rates_in[i]) for i in range(3)] == [0, 21, 22]
    assert snap.rates_out[0][-6:] == (1, 2, 3, 4, 5, 6)
    assert sparkline([0, 1, 2, 4, 8]) == " ▂▃▅█"
    text = text_of(snap)
    assert "network · msgs seen on the bus per 1s" in text
    assert row_of(text, 0)[7] == "-"  # no heartbeat: the robot's own counters are not known
    f.stats(2, 5.9)
    assert row_of(text_of(f.snapshot(6.0)), 2)[7] == "20/40"  # its heartbeat's sent/received, not the bus's
    assert any("▂▃▄▅▆█" in ln.replace(" ", "") for ln in text.splitlines()), text


def test_the_selected_robot_detail_takes_the_arenas_place_and_the_paused_footer() -> None:
    f = Feed(load_spec(CORRECTED))
    one_round(f)
    text = text_of(f.snapshot(2.0), view=View(selected=1, paused=True))
    assert "robot 1" in text
    assert "round 0 · role master" in text
    assert "queue position 1 of [0 1 2]" in text
    assert "state path_finding for 0.5s" in text
    assert "last event sync!" in text
    assert "no heartbeat yet" in text
    assert "PAUSED q quit · p pause · 0-9 select" in text
    assert "no world" not in text
    unselected = text_of(f.snapshot(2.0))
    assert "no world: no world/state seen" in unselected
    assert "last event" not in unselected
    assert "faults" in text
    assert "none" in text
    f.stats(1, 2.0, skew_ms=-40.0)
    text = text_of(f.snapshot(2.5), view=View(selected=1))
    assert "heartbeat 0.5s ago · path_finding" in text
    assert "clock -40 ms · rejected 1" in text
    assert "its own: sent 10 · received 20" in text
    assert "messages in" not in text  # one set of counters: the robot's own


# --------------------------------------------------------------------------- heartbeats: links, faults


def matrix_row(text: str, robot: int) -> list[str]:
    """The link cells of ``robot``'s row (it as the sender) in the network panel."""
    for line in text.splitlines():
        cells = line.split("│")
        if len(cells) > 3 and cells[1].split()[:1] == [str(robot)] and "/s" in cells[1]:
            return re.findall(r"—|·|(?:\d+ms|-) \d+%", cells[2])
    raise AssertionError(f"no network row for robot {robot} in:\n{text}")


def counts(cell: LinkCell | None) -> tuple[int, int, int, float | None]:
    """A cell's delivered, lost and faulted messages and its mean delay (to the microsecond)."""
    assert cell is not None
    return cell.delivered, cell.lost, cell.faulted, None if cell.delay_ms is None else round(cell.delay_ms, 6)


def faults_of(snap: Snapshot) -> list[tuple[str, str, float | None, tuple[int, ...]]]:
    return [(f.id, f.text, None if f.left_s is None else round(f.left_s, 6), f.robots) for f in snap.faults]


def styled_of(snap: Snapshot, **kw: Any) -> str:
    console = Console(record=True, width=120, force_terminal=True, color_system="standard")
    console.print(render(snap, **kw))
    return console.export_text(styles=True)


def two_heartbeats(f: Feed) -> None:
    """Robots 0 and 1 report twice, a second apart; robot 2 never does."""
    f.stats(0, 1.0, [[1, 10, 0, 0, 4.0], [2, 5, 0, 0, 10.0]])
    f.stats(1, 1.0, [[0, 10, 0, 0, 3.0]])
    f.stats(0, 2.0, [[1, 20, 0, 0, 4.0], [2, 10, 3, 2, 12.0]])
    f.stats(1, 2.0, [[0, 30, 2, 0, 3.0]])


def test_the_link_matrix_shows_the_recent_delay_and_loss_of_every_pair() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    two_heartbeats(f)
    snap = f.snapshot(2.2)
    assert counts(snap.link(1, 0)) == (10, 0, 0, 4.0)
    two_to_zero = snap.link(2, 0)  # 5 delivered, 3 lost, 2 faulted since the last second; (120 - 50) / 5 ms
    assert two_to_zero is not None
    assert counts(two_to_zero) == (5, 3, 2, 14.0)
    assert two_to_zero.loss == pytest.approx(0.5)
    assert two_to_zero.dropped == 5
    assert counts(snap.link(0, 1)) == (20, 2, 0, 3.0)
    assert snap.link(0, 2) == LinkCell()
    assert LinkCell().loss is None  # robot 2 sent no heartbeat
    text = text_of(snap)
    assert matrix_row(text, 0) == ["—", "3ms 9%", "·"]
    assert matrix_row(text, 1) == ["4ms 0%", "—", "·"]
    assert matrix_row(text, 2) == ["14ms 50%", "·", "—"]
    assert "links row → column: delay, loss · last 5s" in text
    styled = styled_of(snap)
    assert re.search(r"\x1b\[31m *14ms 50%", styled), "50% loss is red"
    assert re.search(r"\x1b\[33m *3ms 9%", styled), "9% loss is yellow"
    assert not re.search(r"\x1b\[3[13]m *4ms 0%", styled), "no loss is plain"


def test_with_one_heartbeat_the_totals_count_and_an_old_baseline_slides_out() -> None:
    f = Feed(load_spec(CORRECTED))
    f.stats(1, 1.0, [[0, 8, 2, 0, 6.0]])
    assert counts(f.snapshot(1.0).link(0, 1)) == (8, 2, 0, 6.0)
    for t in range(2, 12):  # 10 more a second, none lost, 2 ms
        f.stats(1, float(t), [[0, 8 + 10 * (t - 1), 2, 0, (6.0 * 8 + 2.0 * 10 * (t - 1)) / (8 + 10 * (t - 1))]])
    cell = f.snapshot(11.0).link(0, 1)
    assert counts(cell) == (50, 0, 0, 2.0)  # the last 5 s only
    assert matrix_row(text_of(f.snapshot(11.0)), 0)[1] == "2ms 0%"


def test_a_restart_starts_the_links_afresh_without_negative_values() -> None:
    f = Feed(load_spec(CORRECTED))
    f.stats(1, 1.0, [[0, 100, 10, 0, 5.0], [2, 50, 0, 0, 5.0]])
    f.stats(1, 2.0, [[0, 200, 20, 0, 5.0], [2, 100, 0, 0, 5.0]])
    assert counts(f.snapshot(2.0).link(0, 1)) == (100, 10, 0, 5.0)
    f.restart(1)
    f.stats(1, 3.0, [[0, 3, 1, 0, 6.0], [2, 4, 0, 0, 1.0]], restarts=1)
    snap = f.snapshot(3.0)
    assert counts(snap.link(0, 1)) == (3, 1, 0, 6.0)
    assert counts(snap.link(2, 1)) == (4, 0, 0, 1.0)
    robot = snap.robots[1].stats
    assert robot is not None
    assert robot.restarts == 1
    assert not robot.stale
    f.stats(1, 4.0, [[0, 13, 1, 0, 6.0], [2, 2, 0, 0, 1.0]], restarts=1)  # robot 2's counter went down: afresh
    snap = f.snapshot(4.0)
    assert counts(snap.link(0, 1)) == (10, 0, 0, 6.0)
    assert counts(snap.link(2, 1)) == (2, 0, 0, 1.0)
    cells = [c for row in snap.links for c in row]
    assert all(c.delivered >= 0 and c.lost >= 0 and c.faulted >= 0 for c in cells)
    assert all(c.loss is None or 0.0 <= c.loss <= 1.0 for c in cells)
    assert all(c.delay_ms is None or c.delay_ms >= 0.0 for c in cells)
    text = text_of(snap)
    assert matrix_row(text, 0) == ["—", "6ms 0%", "·"]
    assert matrix_row(text, 2) == ["·", "1ms 0%", "—"]


def test_a_late_heartbeat_is_dropped() -> None:
    f = Feed(load_spec(CORRECTED))
    body = {"state": "idle", "restarts": 0, "step": 0, "sent": 0, "received": 0, "rejected": 0, "skew_ms": 0.0}
    older = f.env(1, Kind.STATS, 0, {**body, "links": [[0, 5, 5, 0, 1.0]], "faults": []})
    newer = f.env(1, Kind.STATS, 0, {**body, "links": [[0, 9, 5, 0, 1.0]], "faults": []})
    f.model.on_stats(newer, T0 + 1.0)
    f.model.on_stats(older, T0 + 1.1)  # overtaken on the way: a lower seq, dropped
    assert counts(f.snapshot(1.2).link(0, 1)) == (9, 5, 0, 1.0)


def test_heartbeats_from_unknown_robots_and_links_from_unknown_senders_are_ignored() -> None:
    f = Feed(load_spec(CORRECTED))
    wide = Opener(f.key, SWARM, 8)
    body = {
        "state": "idle",
        "restarts": 0,
        "step": 0,
        "sent": 0,
        "received": 0,
        "rejected": 0,
        "skew_ms": 500.0,
        "links": [[0, 5, 5, 0, 1.0]],
        "faults": [["f1", "loss 50% on all links", None]],
    }
    stranger = wide.open(Sealer(f.key, SWARM, 5, 1).seal(BROADCAST, Kind.STATS, 0, Hlc(f.wall, 0), body))
    f.model.on_stats(stranger, T0 + 1.0)
    f.stats(0, 1.0, [[7, 5, 5, 0, 1.0], [0, 5, 5, 0, 1.0], [1, 4, 0, 0, 2.0]])  # from robot 7, from itself
    snap = f.snapshot(1.5)
    assert snap.ignored == 1
    assert snap.faults == ()
    assert snap.skewed == ()
    assert [(i, j) for i in range(3) for j in range(3) if snap.links[i][j] != LinkCell()] == [(1, 0)]
    text = text_of(snap)
    assert " · ignored 1" in text.splitlines()[0]
    assert matrix_row(text, 0) == ["—", "·", "·"]
    assert matrix_row(text, 1) == ["2ms 0%", "—", "·"]


LOSS = ["f3", "loss 50% on all links", 4.2]
PARTITION = ["f4", "partition 0,1|2", None]
SKEW = ["f10", "skew robot 2 +300 ms", None]


def test_the_faults_panel_lists_the_faults_in_force_the_robots_and_the_skewed_clocks() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    f.stats(0, 2.0, faults=[LOSS, PARTITION])
    f.stats(1, 2.0, faults=[[*LOSS[:2], 3.2], PARTITION])
    f.stats(2, 1.5, faults=[PARTITION, SKEW], skew_ms=300.0)
    snap = f.snapshot(2.5)
    assert faults_of(snap) == [
        ("f3", "loss 50% on all links", 2.7, (0, 1)),  # the least time left, counted down since the report
        ("f4", "partition 0,1|2", None, (0, 1, 2)),
        ("f10", "skew robot 2 +300 ms", None, (2,)),  # f10 after f4
    ]
    assert [r.id for r in snap.skewed] == [2]
    assert snap.robots[2].skew_ms == 300.0
    text = text_of(snap)
    assert "faults · 3 in force" in text
    assert re.search(r"│ f3 loss 50% on all links +2\.7s 0,1 +│", text), text
    assert re.search(r"│ f4 partition 0,1\|2 +∞ all +│", text)
    assert re.search(r"│ f10 skew robot 2 \+300 ms +∞ 2 +│", text)
    assert "robot 2 clock +300 ms" in text
    assert "│ none " not in text
    # a robot whose heartbeat is old (or that went down since) no longer counts
    f.model.on_presence(0, False, T0 + 2.6)
    snap = f.snapshot(5.0)  # robot 2's heartbeat is 3.5 s old
    assert faults_of(snap) == [("f3", "loss 50% on all links", 0.2, (1,)), ("f4", "partition 0,1|2", None, (1,))]
    assert snap.skewed == ()
    assert snap.robots[2].stats is not None
    assert snap.robots[2].stats.stale


def test_the_faults_panel_shows_the_last_commands_seen_with_their_age() -> None:
    f = Feed(load_spec(CORRECTED))
    for i in range(7):
        f.command({"action": "set", "args": {"id": f"f{i}", "kind": "loss", "for_s": 10.0, "p": 0.5}}, 1.0 + i)
    f.command({"action": "heal", "args": {"id": None, "kind": "partition"}}, 8.0)
    snap = f.snapshot(9.0)
    assert [c.text for c in snap.commands] == [
        "set f3 loss for_s=10 p=0.5",
        "set f4 loss for_s=10 p=0.5",
        "set f5 loss for_s=10 p=0.5",
        "set f6 loss for_s=10 p=0.5",
        "heal partition",
    ]
    text = "\n".join(ln[-43:] for ln in text_of(snap).splitlines())  # the right-hand column
    text = text.split("╭─ faults")[1]
    assert "commands seen" in text
    assert "5.0s ago set f3 loss for_s=10 p=0.5" in text
    assert "1.0s ago heal partition" in text
    assert "f2 loss" not in text
    assert snap.faults == ()  # commands are what was asked, not what is in force


def test_no_faults_in_force_renders_none() -> None:
    f = Feed(load_spec(CORRECTED))
    f.boot_all(0.0)
    for i in range(3):
        f.stats(i, 1.0, [[(i + 1) % 3, 1, 0, 0, 1.0]])
    snap = f.snapshot(1.5)
    assert snap.faults == ()
    assert snap.skewed == ()
    panel = text_of(snap).split("╭─ faults ")[1]
    assert panel.startswith("─")
    assert "│ none " in panel
    assert "in force" not in panel


def test_a_fitted_frame_keeps_the_footer_on_its_last_line() -> None:
    f = Feed(load_spec(CORRECTED))
    one_round(f)
    f.model.on_world_state(WORLD, T0 + 1.0)
    for i in range(8):
        f.model.on_verdict({"verdict": "stall", "text": f"stall {i}", "robots": [0], "round": i}, T0 + 1.0)
    for rnd in range(1, 6):
        f.move(1, "idle", "done", 1.6 + rnd / 10, round_=rnd)
        f.move(1, "consensus", "detect", 1.61 + rnd / 10, round_=rnd)
    f.stats(0, 2.0, [[1, 1, 0, 0, 1.0]], faults=[LOSS, PARTITION, SKEW])
    for i in range(5):
        f.command({"action": "heal", "args": {"id": f"f{i}"}}, 2.0)
    assert len(text_of(f.snapshot(2.5)).splitlines()) > 40  # as tall as it needs: too tall
    console = Console(record=True, width=120, height=40)
    console.print(render(f.snapshot(2.5), height=40))
    lines = console.export_text().splitlines()
    assert len(lines) == 40
    assert lines[-1].startswith("q quit · p pause · 0-9 select")
    assert lines[0].startswith("swarmrt dash")
    assert any("timeline" in ln for ln in lines)
    assert any("f3 loss 50% on all links" in ln for ln in lines)
    assert all(len(ln) <= 120 for ln in lines)


# --------------------------------------------------------------------------- the adapter, without Zenoh


def _args(**kw: Any) -> argparse.Namespace:
    return dash.parser().parse_args([x for k, v in kw.items() for x in (f"--{k.replace('_', '-')}", str(v))])


def _run_dir(tmp_path: Path, key: bytes) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    (run / "swarm.key").write_text(key.hex())
    write_run_json(run, spec=str(CORRECTED), robots=3, swarm=SWARM)
    return run


def test_the_adapter_reads_the_run_directory(tmp_path: Path) -> None:
    key = generate_key()
    run = _run_dir(tmp_path, key)
    t = dash.resolve(_args(run_dir=run), {})
    assert (t.swarm, t.key, t.robots, t.spec_path) == (SWARM, key, 3, str(CORRECTED))
    assert t.zenoh.mode == "peer"
    assert t.zenoh.connect == ("tcp/127.0.0.1:17000", "tcp/127.0.0.1:17001")
    assert t.zenoh.listen == ()
    t = dash.resolve(_args(run_dir=run, zenoh_connect="tcp/127.0.0.1:7447"), {})
    assert t.zenoh.connect == ("tcp/127.0.0.1:7447",)


def test_the_adapter_joins_the_clients_of_a_router_through_the_router(tmp_path: Path) -> None:
    key = generate_key()
    run = _run_dir(tmp_path, key)
    router = Links(listen=(), connect=("tcp/10.0.0.9:7447",))
    write_run_json(run, spec=str(CORRECTED), swarm=SWARM, ports=None, network=RunNetwork("client", {"robot-0": router}))
    t = dash.resolve(_args(run_dir=run), {})
    assert (t.zenoh.mode, t.zenoh.connect, t.zenoh.listen) == ("client", ("tcp/10.0.0.9:7447",), ())


def _old_run_json(run: Path) -> dict[str, Any]:
    """run.json as the launcher wrote it before it recorded the network: the endpoints only in the commands."""
    obj: dict[str, Any] = json.loads((run / "run.json").read_text())
    del obj["network"]
    return obj


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (_old_run_json, "run.json: network: missing (this file records no endpoints"),
        (lambda run: {**_old_run_json(run), "network": {"mode": "mesh", "links": {}}}, "network.mode: expected one of"),
        (
            lambda run: {**_old_run_json(run), "network": {"mode": "peer", "links": {}}},
            "network: no process of the run listens or connects",
        ),
        (
            lambda run: {**_old_run_json(run), "network": {"mode": "peer", "links": {"robot-0": {"listen": [7]}}}},
            "network.links.robot-0.listen[0]: expected a string, found 7",
        ),
    ],
)
def test_an_old_or_corrupted_run_json_is_one_line_and_exit_2_for_dash_and_inject(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: Any, says: str
) -> None:
    from swarmrt.ops import inject

    run = _run_dir(tmp_path, generate_key())
    (run / "run.json").write_text(json.dumps(change(run)))
    for main, prog in ((dash.main, "dash"), (inject.main, "swarmrt inject")):
        args = ["--run-dir", str(run), "--once"] if prog == "dash" else ["--run-dir", str(run), "restart", "1"]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"{prog}: error: {run / 'run.json'}: "), err
        assert says in err
        assert "\n" not in err
        assert "Traceback" not in err


def test_the_adapter_reports_errors_as_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert dash.main(["--run-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dash: error: ")
    assert "no run.json" in err
    assert "\n" not in err
    assert dash.main(["--swarm", SWARM, "--spec", str(CORRECTED), "--key-file", str(tmp_path / "nope")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_adapter_opens_frames_counts_forgeries_and_handles_keys(tmp_path: Path) -> None:
    key = generate_key()
    d = dash.Dash(dash.resolve(_args(run_dir=_run_dir(tmp_path, key)), {}))
    good = Sealer(key, SWARM, 0, time.time_ns())
    body = {"src": "idle", "dst": "idle", "label": "boot", "master": -1, "path": None, "restarts": 0, "step": 0}
    frame = good.seal(BROADCAST, Kind.TRANSITION, 0, Hlc(time.time_ns(), 0), body)
    forged = Sealer(generate_key(), SWARM, 1, 1).seal(BROADCAST, Kind.TRANSITION, 0, Hlc(time.time_ns(), 0), body)
    stats = {
        "state": "idle",
        "restarts": 0,
        "step": 0,
        "sent": 1,
        "received": 2,
        "rejected": 0,
        "skew_ms": 0.0,
        "links": [[1, 4, 1, 0, 2.0]],
        "faults": [["f1", "loss 20% on all links", None]],
    }
    heartbeat = good.seal(BROADCAST, Kind.STATS, 0, Hlc(time.time_ns(), 0), stats)
    operator = Sealer(key, SWARM, OPERATOR, time.time_ns())
    command = operator.seal(BROADCAST, Kind.FAULT, -1, Hlc(time.time_ns(), 0), {"action": "heal", "args": {}})
    d.put("state", frame)
    d.put("state", forged)
    d.put("stats", heartbeat)
    d.put("stats", Sealer(generate_key(), SWARM, 1, 1).seal(BROADCAST, Kind.STATS, 0, Hlc(1, 0), stats))
    d.put("fault", command)
    d.put("alive", ("robot/0/alive", True))
    for ch in "2p":
        d.put("key", ch)
    d.drain()
    snap = d.model.snapshot(time.time())
    assert snap.robots[0].state == "idle"
    assert snap.robots[0].alive
    assert snap.rejected == 2
    assert counts(snap.link(1, 0)) == (4, 1, 0, 2.0)
    assert [fr.id for fr in snap.faults] == ["f1"]
    assert [c.text for c in snap.commands] == ["heal"]
    assert d.view.selected == 2
    assert d.view.paused
    d.on_key("2")
    d.on_key("9")  # no robot 9
    d.on_key("q")
    assert d.view.selected is None
    assert d.quit.is_set()


# --------------------------------------------------------------------------- end to end, in tmux


def _tmux(sock: str, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["tmux", "-L", sock, *args], capture_output=True, text=True, timeout=10, check=check)


@pytest.mark.e2e
@pytest.mark.timeout(90)
@pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")
def test_dash_in_tmux_against_a_real_swarm(tmp_path: Path) -> None:
    sock = f"swarmrt-dash-{tmp_path.name}"[:60]
    rc_file = tmp_path / "dash.rc"
    swarm = Swarm(UpOptions(spec=str(CORRECTED), duration=0, run_dir=str(tmp_path / "run")))
    try:
        swarm.start()
        cmd = (
            f"unset COLUMNS LINES; cd {shlex.quote(str(ROOT))} && {shlex.quote(sys.executable)} -m swarmrt.ops.dash "
            f"--run-dir {shlex.quote(str(swarm.run_dir))} 2>{shlex.quote(str(tmp_path / 'dash.err'))}; "
            f"echo $? > {shlex.quote(str(rc_file))}"
        )
        _tmux(sock, "new-session", "-d", "-s", "dash", "-x", "140", "-y", "50", cmd)
        deadline = time.monotonic() + 40
        screen = ""
        states = set(load_spec(CORRECTED).states)
        while time.monotonic() < deadline:
            screen = _tmux(sock, "capture-pane", "-p", "-t", "dash", check=False).stdout
            rows = _rows(screen)
            if len(rows) == 3 and all(r[1] in states for r in rows) and any(r[1] != "idle" for r in rows):
                break
            assert not rc_file.exists(), f"the dashboard exited: {(tmp_path / 'dash.err').read_text()}"
            time.sleep(0.25)
        rows = _rows(screen)
        assert [r[0] for r in rows] == ["0", "1", "2"], screen
        assert all(r[1] in states for r in rows), screen
        assert any(r[1] != "idle" for r in rows), screen
        assert "meta-state" in screen
        assert "q quit · p pause · 0-9 select · f filter" in screen
        assert "network" in screen
        assert "to 0" in screen
        assert "faults" in screen  # the matrix may still be empty
        assert "timeline" in screen
        assert "events" in screen
        assert re.search(r"swarm t=\d+\.\ds", screen), screen  # swarm time from the run's start
        _tmux(sock, "send-keys", "-t", "dash", "?")
        deadline = time.monotonic() + 15
        while "help · ? or Esc closes" not in screen and time.monotonic() < deadline:
            time.sleep(0.2)
            screen = _tmux(sock, "capture-pane", "-p", "-t", "dash", check=False).stdout
        assert "help · ? or Esc closes" in screen, screen
        assert "filter the event log" in screen
        _tmux(sock, "send-keys", "-t", "dash", "q")
        deadline = time.monotonic() + 30  # 10 s was too short once on a loaded 2-core machine
        while not rc_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert rc_file.exists(), "the dashboard did not exit on q"
        assert rc_file.read_text().strip() == "0", (tmp_path / "dash.err").read_text()
    finally:
        _tmux(sock, "kill-server", check=False)
        swarm.stop()


def _rows(screen: str) -> list[list[str]]:
    out = []
    for line in screen.splitlines():
        cells = [c.strip() for c in line.split("│")]
        if len(cells) > 10 and cells[1].isdigit():
            out.append(cells[1:-1])
    return out
