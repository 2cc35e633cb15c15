"""End to end on a real network: robots on separate hosts (network namespaces), kernel faults against emulated ones.

The test builds four hosts with :class:`tests.netns.NetnsLab` (one per robot, one for the
supervisor), routed through the root namespace, and runs the swarm across them: every Zenoh link
crosses a real kernel IP stack.  It then breaks the network twice, once in the kernel (``tc
netem`` delay and loss where the kernel has ``sch_netem``; random DROP rules in each robot's
firewall where it does not) and once with swarmrt's application-level emulation (``swarmrt
inject loss``/``delay``, carried out by the robots' substrate layer), and shows that both give
the same verdicts: the corrected design has no safety verdict and keeps completing rounds, the
flawed design is caught.

Needs root and iproute2; skipped, with the reason, where the lab cannot be built.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from harness.netns import NetnsLab, available

from swarmrt.core.faults import Fault
from swarmrt.ops.inject import Injector
from swarmrt.runtime.judge import safety_violated
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.monitor import DISAGREEMENTS
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport
from swarmrt.wire import load_key

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
CORRECTED = str(SPECS / "paper_corrected.yaml")
FLAWED = str(SPECS / "paper_flawed.yaml")
SAFETY = {"illegal-meta-state", *DISAGREEMENTS}
LOSS = 0.1  # per packet in the kernel (TCP retransmits it), per message in the emulation
DELAY_MS = 20.0
K = 3


@pytest.fixture(scope="module")
def lab():
    reason = available()
    if reason is not None:
        pytest.skip(reason)
    with NetnsLab(K + 1) as lab:  # hosts 0..2: the robots; host 3: the supervisor
        yield lab


def _run(lab: NetnsLab, tmp: Path, spec: str, substrate: str, seconds: float, faults: str, seed: int) -> dict[str, Any]:
    hosts = [lab.host(K)] + [lab.host(i) for i in range(K)]
    wrap = [lab.prefix_cmd(K)] + [lab.prefix_cmd(i) for i in range(K)]
    opts = UpOptions(spec=spec, substrate=substrate, seed=seed, duration=0, run_dir=str(tmp), hosts=hosts, wrap=wrap)
    s = Swarm(opts)
    netem = lab.has_netem()
    try:
        if faults == "kernel":
            for i in range(K):
                if netem:
                    lab.netem(i, delay_ms=DELAY_MS / 2, loss_pct=LOSS * 100 / 2)  # once per direction
                else:
                    lab.drop(i, LOSS / 2)
        s.start()
        assert s.ports is not None
        eps = tuple(f"tcp/{h}:{p}" for h, p in zip(hosts, s.ports, strict=True))
        t = ZenohTransport(s.swarm, ZenohOptions(connect=eps))
        try:
            inj = Injector(t, load_key(str(s.key_file), {}), s.swarm, K).start()
            s.wait_started()
            # with loss in the kernel, TCP retransmits the sessions' setup and the heartbeats: allow for it
            heard = inj.wait_connected(timeout=30, expect=set(range(K)))
            assert heard == set(range(K)), f"the operator heard only robots {sorted(heard)} across the namespaces"
            if faults == "app":
                assert inj.send(Fault("net-loss", "loss", p=LOSS)) == []
                if netem:
                    assert inj.send(Fault("net-delay", "delay", ms=DELAY_MS)) == []
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                s.note_exits()
                time.sleep(0.2)
        finally:
            t.close()
    finally:
        s.stop()
        dropped = sum(lab.dropped(i) for i in range(K)) if faults == "kernel" and not netem else None
        for i in range(K):
            lab.clear(i)
    typed = s.run_summary()
    summary = typed.to_dict()
    summary["unsafe"] = safety_violated(typed)
    report = Path(summary["report"]).read_text()
    verdicts = json.loads(report)["verdicts"]
    summary["verdict_kinds"] = {v["verdict"] for v in verdicts}
    summary["safety_verdicts"] = [f"{v['verdict']}: {v['text']}" for v in verdicts if v["verdict"] in SAFETY]
    summary["kernel_dropped"] = dropped
    return summary


def test_kernel_faults_and_emulated_faults_give_the_same_verdicts(lab: NetnsLab, tmp_path: Path) -> None:
    runs = {f: _run(lab, tmp_path / f, CORRECTED, "physical", 16, f, seed=21) for f in ("kernel", "app")}
    for f, s in runs.items():
        assert not s["unsafe"], (f, s["safety_verdicts"])
        assert s["rounds_completed"] >= 2, (f, s["rounds_completed"])
        assert not (s["verdict_kinds"] & SAFETY), (f, s["verdict_kinds"])
    # the faults really happened: the kernel dropped packets, the robots dropped messages
    if runs["kernel"]["kernel_dropped"] is not None:
        assert runs["kernel"]["kernel_dropped"] > 0
    app_faulted = sum(r["stats"].get("faulted-loss", 0) for r in runs["app"]["robot_stats"])
    assert app_faulted > 0
    assert (runs["kernel"]["verdict_kinds"] & SAFETY) == (runs["app"]["verdict_kinds"] & SAFETY) == set()


def test_the_flawed_design_is_caught_across_hosts_under_both_kinds_of_fault(lab: NetnsLab, tmp_path: Path) -> None:
    """Seed 15 makes two robots identify the object 0.87 s in, within one path-finding time of each other.

    Whether the first robot's sync reaches the second while it is still detecting (and so
    ignores it) depends on the network: the kernel's random drops and TCP's retransmissions
    are not seeded, so a run may miss the race.  Up to three runs per kind of fault.
    """
    for f in ("kernel", "app"):
        runs = []
        for attempt in range(3):
            s = _run(lab, tmp_path / f"{f}-{attempt}", FLAWED, "physical", 7, f, seed=15)
            runs.append(s)
            if s["unsafe"]:
                break
        assert s["unsafe"], (f, [r["illegal_meta_states"] for r in runs], s)
        assert "illegal-meta-state" in s["verdict_kinds"], (f, s["verdict_kinds"])
