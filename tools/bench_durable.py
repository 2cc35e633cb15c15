"""What a restart-proof receiver costs: opening frames with the durable replay horizon, and loading the log.

Run by hand: ``python tools/bench_durable.py [--frames N] [--repeats R]``.

Every figure is measured in this run, each row against the baseline row measured in the same run:

``baseline``        :meth:`swarmrt.wire.Opener.open` of N sealed SYNC frames, stamped 100 µs apart,
                    with no horizon (as before a restart kept one);
``horizon``         the same frames with :meth:`~swarmrt.wire.Opener.resume` and its ``reserve`` saving
                    to a :class:`robots.process.FileStore` in a temporary directory, the robot's lease (0.5 s
                    of stamps per durable write);
``save per frame``  the same with a lease of 1 ns: a durable write before every accepted frame, what
                    persisting the replay windows themselves would cost at least -- the alternative the
                    lease avoids;
``load``            :meth:`robots.process.FileStore.load` of a log at its compaction size (every record's
                    head and CRC checked), in frames of the ``baseline`` row opened in the same time.

Rows run interleaved, ``R`` times each, each first in turn, and the median is printed; the machine's load
moves them all.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from robots.process import FileStore  # noqa: E402 -- runnable as a script from a checkout
from swarmrt.core.consensus import Durable, Kind  # noqa: E402
from swarmrt.core.hlc import Hlc  # noqa: E402
from swarmrt.runtime.durable import Saved  # noqa: E402
from swarmrt.runtime.node import NodeConfig  # noqa: E402
from swarmrt.wire import BROADCAST, Opener, Sealer, generate_key  # noqa: E402

SWARM = "bench"
BODY = {
    "ballot": (3, 1),
    "master": 1,
    "path": None,
    "extra_ballot": (-1, -1),
    "last_round": -1,
    "last_master": -1,
    "restarted": False,
}
T0 = 1_700_000_000_000_000_000
STEP_NS = 100_000  # 10 000 frames per second of stamps


def open_all(key: bytes, frames: list[bytes], tmp: Path, lease_ns: int | None) -> tuple[float, int]:
    """Seconds to open every frame, and the durable writes made (lease None: no horizon)."""
    opener = Opener(key, SWARM, 3)
    store = FileStore(tmp / f"r-{lease_ns}.durable")
    saves = 0

    def reserve(horizon_ns: int) -> None:
        nonlocal saves
        store.save(Saved(Durable(round=3, promised=(3, 1)), 0, 1, horizon_ns))
        saves += 1

    if lease_ns is not None:
        opener.resume(0, 0, lease_ns, reserve)
    t = time.perf_counter()
    for f in frames:
        opener.open(f)
    dt = time.perf_counter() - t
    store.close()
    return dt, saves


def load_log(tmp: Path) -> tuple[float, int]:
    """Seconds to load a log grown to its compaction size, and its size in bytes."""
    path = tmp / "full.durable"
    path.unlink(missing_ok=True)
    store = FileStore(path)
    path_value = tuple((0.5, float(j)) for j in range(8))
    i = 0
    while True:
        i += 1
        size = path.stat().st_size if path.exists() else 0
        if size + 200 > FileStore.COMPACT_BYTES:
            break
        store.save(Saved(Durable(round=i, promised=(i, 1), led=i - 1, path=path_value), 0, 1, T0 + i))
    store.close()
    t = time.perf_counter()
    got = FileStore(path).load()
    dt = time.perf_counter() - t
    assert got is not None and got.durable.round == i - 1
    return dt, path.stat().st_size


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=50_000)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    if args.frames < 1 or args.repeats < 1:
        p.error("--frames and --repeats must be >= 1")
    key = generate_key(random.Random(1))
    sealer = Sealer(key, SWARM, 0, 1)
    frames = [sealer.seal(BROADCAST, Kind.SYNC, 0, Hlc(T0 + i * STEP_NS, 0), BODY) for i in range(args.frames)]
    lease = round(NodeConfig().horizon_lease_s * 1e9)
    rows: dict[str, list[tuple[float, int]]] = {"baseline": [], "horizon": [], "save per frame": [], "load": []}
    runs: dict[str, Callable[[Path], tuple[float, int]]] = {
        "baseline": lambda tmp: open_all(key, frames, tmp, None),
        "horizon": lambda tmp: open_all(key, frames, tmp, lease),
        "save per frame": lambda tmp: open_all(key, frames, tmp, 1),
        "load": load_log,
    }
    with tempfile.TemporaryDirectory() as d:
        names = list(runs)
        for r in range(args.repeats):
            for name in names[r % len(names) :] + names[: r % len(names)]:  # each row first in turn
                rows[name].append(runs[name](Path(d)))
    base = statistics.median(dt for dt, _ in rows["baseline"])
    span_s = args.frames * STEP_NS / 1e9
    print(f"{args.frames} frames stamped over {span_s:g} s, median of {args.repeats} runs each")
    for name in ("baseline", "horizon", "save per frame"):
        dt = statistics.median(t for t, _ in rows[name])
        saves = rows[name][0][1]
        print(
            f"  {name:<15} {dt / args.frames * 1e6:7.2f} µs/frame  x{dt / base:5.2f} of baseline  "
            f"{saves} durable writes"
        )
    dt = statistics.median(t for t, _ in rows["load"])
    size = rows["load"][0][1]
    per_frame = base / args.frames
    print(f"  {'load':<15} {dt * 1e3:7.2f} ms for a {size} B log: as long as opening {dt / per_frame:.0f} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
