"""The legend panel of ``swarmrt snapshot``: what each mark is, a scale bar, and what was drawn.

Pure drawing on an RGB array: :func:`legend_panel` draws, beside a top-down map of
:func:`world.render.render_topdown`, one swatch per kind of thing the scene holds (in
the colours the map used), the robot's mark as the map draws it (disc, heading
tick, id beside it), and a scale bar whose length is a round number of metres at
the map's own scale (:func:`scale_bar`).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from world.scene import GOAL_RGB, WALL_RGB, Scene

__all__ = ["BAR_RGB", "PANEL_PX", "legend_panel", "scale_bar"]

PANEL_PX = 220  # the legend's width beside the map
BAR_RGB = (235, 235, 235)  # the scale bar
_BACKGROUND = (40, 40, 44)  # as the map's margin
_INK = (230, 230, 230)
_NICE_M = (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0)  # lengths a scale bar may have, in metres


def scale_bar(px_per_m: float, max_px: int) -> tuple[float, int]:
    """The longest round length (metres) whose bar fits in ``max_px`` at ``px_per_m``, and its length in pixels.

    Raises:
        ValueError: not even the shortest round length fits.
    """
    fits = [m for m in _NICE_M if m * px_per_m <= max_px]
    if not fits:
        raise ValueError(f"no scale bar fits in {max_px} px at {px_per_m:g} px/m")
    metres = fits[-1]
    return metres, round(metres * px_per_m)


def _text(img: np.ndarray, text: str, x: int, y: int, scale: float = 0.45) -> None:
    cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, _INK, 1, cv2.LINE_AA)


def legend_panel(scene: Scene, height: int, px_per_m: float, caption: Sequence[str] = ()) -> np.ndarray:
    """A ``height x PANEL_PX x 3`` legend for ``scene`` drawn at ``px_per_m``, with ``caption`` lines at its foot."""
    img = np.empty((height, PANEL_PX, 3), dtype=np.uint8)
    img[:] = _BACKGROUND
    x, y, row = 12, 30, 30
    tx = x + 42  # where each entry's words start, right of its swatch
    _text(img, "legend", x, y, 0.55)
    y += row
    seen: dict[str, tuple[int, int, int]] = {}
    for t in scene.things:  # the colours the map used, kind by kind (each decoy colour once)
        key = t.kind if t.kind != "decoy" else f"decoy {t.ident}"
        seen.setdefault(key, t.rgb)
    robot = next((t for t in scene.things if t.kind == "robot"), None)
    if robot is not None:
        r = min(16, max(4, round(robot.size * px_per_m)))  # as on the map, up to the swatch's room
        cx, cy = x + 16, y - 5
        cv2.circle(img, (cx, cy), r, robot.rgb, -1, cv2.LINE_AA)
        cv2.line(img, (cx, cy), (cx + r, cy), (250, 250, 250), 2, cv2.LINE_AA)  # heading east, as the map draws it
        _text(img, "robot: tick = heading,", tx, y - 8)
        _text(img, "id beside it", tx, y + 8)
        y += row + 6
    if "target" in seen:
        cv2.rectangle(img, (x + 8, y - 13), (x + 24, y + 3), seen["target"], -1)
        _text(img, "target (the object)", tx, y)
        y += row
    decoys = [rgb for k, rgb in seen.items() if k.startswith("decoy ")]
    if decoys:
        for i, rgb in enumerate(decoys):
            cv2.circle(img, (x + 8 + 9 * i, y - 5), 6, rgb, -1, cv2.LINE_AA)
        _text(img, "decoys", max(tx, x + 20 + 9 * len(decoys)), y)
        y += row
    cv2.rectangle(img, (x + 8, y - 13), (x + 24, y + 3), GOAL_RGB, -1)
    _text(img, "goal zone", tx, y)
    y += row
    cv2.rectangle(img, (x + 8, y - 13), (x + 24, y + 3), WALL_RGB, 2)
    _text(img, "walls", tx, y)
    y += row + 10
    metres, px = scale_bar(px_per_m, PANEL_PX - 2 * x)
    bar_y = y
    cv2.rectangle(img, (x, bar_y - 3), (x + px - 1, bar_y + 3), BAR_RGB, -1)  # exactly px pixels long
    label = f"{metres:g} m" if metres >= 1 else f"{round(metres * 100)} cm"
    _text(img, label, x, bar_y + 22)
    y = height - 14 - 18 * (len(caption) - 1)
    for line in caption:
        _text(img, line.encode("ascii", "replace").decode("ascii"), x, y, 0.4)
        y += 18
    return img
