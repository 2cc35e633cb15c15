"""A picture of a freshly seeded arena from above, as a PNG (``swarmrt snapshot``).

The map (robots with their heading tick and, beside the disc, their id) and, on its
right, a legend of its marks with a scale bar and what was drawn (``_snapshot_legend``).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from swarmrt.core.errors import UsageError
from world._snapshot_legend import legend_panel
from world.render import render_topdown, topdown_scale
from world.scene import WorldConfig
from world.sim import World

__all__ = ["SNAPSHOT_PX", "figure", "snapshot"]

SNAPSHOT_PX = 600
SUBSTRATES = ("simulation", "physical")


def figure(robots: int, seed: int, substrate: str, size_px: int = SNAPSHOT_PX) -> np.ndarray:
    """The RGB picture ``snapshot`` writes: the arena seeded with ``seed``, its legend and scale bar beside it."""
    scene = World(WorldConfig.for_substrate(substrate, robots), seed).scene()
    arena = render_topdown(scene, size_px, ids="beside")
    _margin, px_per_m = topdown_scale(scene.half, size_px)
    side = 2 * scene.half
    caption = (f"seed {seed}, {robots} robot{'s' if robots != 1 else ''}", f"{substrate}, arena {side:g} x {side:g} m")
    return np.hstack([arena, legend_panel(scene, size_px, px_per_m, caption)])


def snapshot(path: str | os.PathLike[str], *, robots: int = 3, seed: int = 1, substrate: str = "simulation") -> Path:
    """Write the top-down view of the arena seeded with ``seed`` (``robots`` robots) to the PNG ``path``.

    Returns the path written.  Raises :class:`UsageError` naming the argument for a
    bad robot count, seed or substrate, or a path that cannot be written.
    """
    out = Path(path)
    if isinstance(robots, bool) or not isinstance(robots, int) or not 1 <= robots <= 64:
        raise UsageError(f"snapshot --robots {robots!r}: expected a whole number in 1..64")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise UsageError(f"snapshot --seed {seed!r}: expected a whole number")
    if substrate not in SUBSTRATES:
        raise UsageError(f"snapshot --substrate {substrate!r}: expected one of {', '.join(SUBSTRATES)}")
    if out.suffix.lower() != ".png":
        raise UsageError(f"snapshot {str(out)!r}: expected a file name ending in .png")
    if out.is_dir():
        raise UsageError(f"snapshot {str(out)!r}: is a directory")
    parent = out.parent
    if not parent.is_dir():
        raise UsageError(f"snapshot {str(out)!r}: the directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise UsageError(f"snapshot {str(out)!r}: permission denied")
    img = figure(robots, seed, substrate)
    try:
        ok = cv2.imwrite(str(out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    except cv2.error:
        ok = False
    if not ok:
        raise UsageError(f"snapshot {str(out)!r}: cannot write the PNG there")
    return out
