"""The simulator benchmark's ``scale`` item: swarms of 3 to 1,000 robots, against the code of another commit.

``scale`` of ``tools/bench_sim.py`` (its docstring says what it measures).  Each size runs in a
child process of its own (a fresh interpreter, so one size's heap does not slow the next), with the
same few lines of code (:data:`RUN`) whichever tree it imports: this checkout, and with
``--against REV`` the tree of commit ``REV`` (``git archive``, in a temporary directory removed
after).  The two run one after the other for each size, so a load that comes and goes on the
machine weighs on both alike, and the ratio of their CPU seconds is the speed-up.  Each run's
event log is hashed (:meth:`swarmrt.sim.engine.SimResult.digest`): equal digests, equal runs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["RUN", "bench_scale", "export_tree", "run_size"]

ROOT = Path(__file__).resolve().parent.parent

# the child: one swarm, timed around building and playing it; the same text for both trees
RUN = """
import json, logging, sys, time
logging.disable(logging.CRITICAL)
from swarmrt.core.spec import load_spec
from swarmrt.runtime.substrate import load_profile
from swarmrt.sim.engine import Sim
import swarmrt
spec_path, substrate, k, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
spec = load_spec(spec_path)
profile = load_profile(substrate, spec)
w0, c0 = time.perf_counter(), time.process_time()
try:
    r = Sim(spec, profile, robots=k, seed=1).play(None, seconds)
except Exception as e:
    out = {"error": f"{type(e).__name__}: {e}"[:300]}
else:
    out = {"events": len(r.events), "rounds": r.summary["rounds_completed"], "safe": r.safe, "digest": r.digest()}
out.update(wall_s=time.perf_counter() - w0, cpu_s=time.process_time() - c0, tree=swarmrt.__file__)
print(json.dumps(out))
"""


def export_tree(rev: str, into: Path) -> str:
    """Write the tree of commit ``rev`` into ``into``; returns its full commit id (``git`` must know ``rev``)."""
    commit = subprocess.run(
        ["git", "rev-parse", "--verify", f"{rev}^{{commit}}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    ).stdout.strip()
    archive = into / "tree.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "archive", commit], cwd=ROOT, stdout=fh, timeout=120, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "tree", filter="data")
    archive.unlink()
    return commit


def run_size(tree: Path, spec: Path, substrate: str, k: int, seconds: float, timeout_s: float) -> dict[str, Any]:
    """One swarm of ``k`` for ``seconds`` of virtual time, in a child importing ``tree``; its figures."""
    env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0"}
    t0 = time.monotonic()
    try:
        p = subprocess.run(
            [sys.executable, "-c", RUN, str(spec), substrate, str(k), str(seconds)],
            cwd=tree,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except subprocess.TimeoutExpired:  # run() has killed the child
        return {"error": f"more than {timeout_s:g} s", "wall_s": time.monotonic() - t0}
    lines = p.stdout.strip().splitlines()
    if p.returncode != 0 or not lines:
        return {"error": f"exit {p.returncode}: {p.stderr.strip()[-300:]}"}
    res: dict[str, Any] = json.loads(lines[-1])
    if not str(res.get("tree", "")).startswith(str(tree)):
        return {"error": f"the child imported {res.get('tree')}, not the tree under {tree}"}
    return res


def bench_scale(
    sizes: list[int],
    seconds: float,
    substrate: str,
    against: str | None,
    spec: Path,
    row: Callable[..., None],
    timeout_s: float,
) -> dict[str, Any]:
    """Every size of ``sizes`` for ``seconds``, here and (with ``against``) on that commit's tree; the figures."""
    out: dict[str, Any] = {"seconds": seconds, "substrate": substrate, "sizes": sizes, "runs": []}
    with tempfile.TemporaryDirectory(prefix="swarmrt-bench-scale-") as tmp:
        old_tree = None
        if against:
            out["against"] = export_tree(against, Path(tmp))
            old_tree = Path(tmp) / "tree"
        for k in sizes:
            new = run_size(ROOT, spec, substrate, k, seconds, timeout_s)
            old = run_size(old_tree, spec, substrate, k, seconds, timeout_s) if old_tree else None
            out["runs"].append(_show(k, seconds, new, old, row, f"  commit {str(out.get('against'))[:10]}"))
    base = next((r for r in out["runs"] if "x_cpu" in r["new"]), None)
    for r in out["runs"]:
        if base is not None and "x_cpu" in r["new"]:
            r["cpu_per_robot_s_vs_smallest"] = round(
                (r["new"]["cpu_s"] / r["robots"]) / (base["new"]["cpu_s"] / base["robots"]), 2
            )
    growth = [
        f"{r['robots']}: {r['cpu_per_robot_s_vs_smallest']}x" for r in out["runs"] if "cpu_per_robot_s_vs_smallest" in r
    ]
    if base is not None and len(growth) > 1:
        row("scale", f"CPU s per robot against {base['robots']} robots", "", ", ".join(growth))
    return out


def _figures(res: dict[str, Any], seconds: float) -> dict[str, Any]:
    if "error" in res:
        return res
    wall, cpu = res["wall_s"], res["cpu_s"]
    return {**res, "x_real": _sig(seconds / wall), "x_cpu": _sig(seconds / cpu) if cpu > 0 else None}


def _sig(x: float) -> float:
    """``x`` to 3 significant digits: a swarm of 1,000 runs at hundredths of real time, which 2 decimals hide."""
    return float(f"{x:.3g}")


def _show(
    k: int, seconds: float, new: dict[str, Any], old: dict[str, Any] | None, row: Callable[..., None], label: str
) -> dict[str, Any]:
    new = _figures(new, seconds)
    what = f"{k} robots, {seconds:g} s virtual"
    if "error" in new:
        row("scale", what, "ERROR", new["error"][:160])
    else:
        row(
            "scale",
            what,
            f"{new['x_real']:.3g}x real",
            f"{new['x_cpu']}x per CPU second ({new['cpu_s']:.2f} CPU s), {new['events']} events, "
            f"{new['rounds']} rounds, {'safe' if new['safe'] else 'UNSAFE'}",
        )
    r: dict[str, Any] = {"robots": k, "new": new}
    if old is None:
        return r
    old = _figures(old, seconds)
    r["old"] = old
    if "error" in old:
        row("scale", label, "ERROR", old["error"][:160])
        return r
    row("scale", label, f"{old['x_real']:.3g}x real", f"{old['x_cpu']}x per CPU second ({old['cpu_s']:.2f} CPU s)")
    if "error" not in new:
        r["speedup_cpu"] = round(old["cpu_s"] / new["cpu_s"], 2) if new["cpu_s"] > 0 else None
        r["same_digest"] = old["digest"] == new["digest"]
        row(
            "scale",
            "  speed-up (its CPU s / this one's), same run?",
            f"{r['speedup_cpu']}x",
            "same event log (digest)" if r["same_digest"] else "DIFFERENT event log (digest)",
        )
    return r
