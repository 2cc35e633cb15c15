"""A robot's camera perception: coloured blobs, and whether one of them is the target.

Pure functions over an RGB uint8 frame (as rendered by :func:`world.render.render_camera`,
possibly after a JPEG round trip).  Colour segmentation in HSV picks out the
target's red and the decoys' blue, green and yellow; the floor, goal zone, walls,
ceiling and robots are unsaturated and never match.  Bearings come from
:func:`world.render.bearing_of_column`, the same mapping the renderer uses, and
distances from the blob's apparent height and the known object height under
the same level pinhole camera.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from world.render import bearing_of_column, focal_px
from world.scene import CameraConfig, WorldConfig

__all__ = [
    "COLOUR_RANGES",
    "DEFAULT_CAMERA",
    "MIN_AREA",
    "OBJECT_HEIGHT_M",
    "Blob",
    "classify",
    "detect",
    "is_plausible_target",
    "sees_target",
]

# OpenCV HSV: H in [0, 180), S and V in [0, 255].  Red wraps around hue 0, so it has two ranges.
_S_MIN, _V_MIN = 110, 60
COLOUR_RANGES: dict[str, tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]] = {
    "red": (((0, _S_MIN, _V_MIN), (8, 255, 255)), ((171, _S_MIN, _V_MIN), (179, 255, 255))),
    "yellow": (((18, _S_MIN, _V_MIN), (34, 255, 255)),),
    "green": (((50, _S_MIN, _V_MIN), (85, 255, 255)),),
    "blue": (((100, _S_MIN, _V_MIN), (130, 255, 255)),),
}
_LABELS: dict[str, Literal["target", "decoy"]] = {"red": "target", "yellow": "decoy", "green": "decoy", "blue": "decoy"}

DEFAULT_CAMERA = CameraConfig()  # frozen, so safe as a default argument
MIN_AREA = 24  # px: smaller blobs are noise, JPEG fringes or slivers of something mostly hidden
OBJECT_HEIGHT_M = 0.15  # every object in the arena stands this tall (the default Thing height)
_HALF_DEPTH_M = {"target": WorldConfig().target_half, "decoy": WorldConfig().decoy_radius}
_KERNEL = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))

# A plausible target: a solid red patch no wider than a box can look.  A box of half-side s seen
# corner-on is 2 sqrt(2) s wide; the target's half-side equals its height, so it looks at most ~2.8 times
# as wide as tall: allow 4.5 for perspective and JPEG.  There is no lower bound on width / height: a box
# cut by the frame's edge or partly hidden behind a decoy shows as a tall narrow sliver, still the target.
_MIN_FILL = 0.5  # blob pixels / bounding-rect pixels
_MAX_ASPECT = 4.5  # width / height
_MIN_HEIGHT_PX = 4


@dataclass(frozen=True)
class Blob:
    """One coloured patch in a frame."""

    label: Literal["target", "decoy"]  # what its colour says it is
    colour: str  # "red" | "yellow" | "green" | "blue"
    bearing: float  # rad, positive to the left, of the centroid column
    apparent_width: int  # px, bounding rect
    apparent_height: int  # px, bounding rect
    area: int  # px in the blob
    column: float  # centroid column (pixel centres at integers)
    distance_m: float  # estimated distance from the camera to the object's centre


def _distance(label: Literal["target", "decoy"], top: int, height: int, column: float, cam: CameraConfig) -> float:
    """Distance to the object's centre from its apparent height (or its top edge if its foot is cut off)."""
    f = focal_px(cam)
    cy = (cam.height - 1) / 2.0
    bottom_cut = top + height >= cam.height
    top_cut = top <= 0
    if bottom_cut and not top_cut and top < cy:
        depth = f * (OBJECT_HEIGHT_M - cam.mount_height) / (cy - top + 0.5)
    else:
        depth = f * OBJECT_HEIGHT_M / max(height, 1)
    lateral = (((cam.width - 1) / 2.0 - column) / f) * depth
    return math.hypot(depth, lateral) + _HALF_DEPTH_M[label]


def _mask(hsv: np.ndarray, colour: str) -> np.ndarray:
    ranges = COLOUR_RANGES[colour]
    mask = cv2.inRange(hsv, np.array(ranges[0][0], np.uint8), np.array(ranges[0][1], np.uint8))
    for lo, hi in ranges[1:]:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _KERNEL)
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _KERNEL)


def detect(frame: np.ndarray, cam: CameraConfig = DEFAULT_CAMERA, *, min_area: int = MIN_AREA) -> list[Blob]:
    """The coloured blobs in an RGB frame, largest first; blobs under ``min_area`` pixels are dropped."""
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"expected an H x W x 3 uint8 RGB frame, got {frame.dtype} {frame.shape}")
    if frame.shape[:2] != (cam.height, cam.width):
        raise ValueError(f"frame is {frame.shape[1]}x{frame.shape[0]}, the camera is {cam.width}x{cam.height}")
    hsv = cv2.cvtColor(frame, cv2.COLOR_RGB2HSV)
    blobs: list[Blob] = []
    for colour, label in _LABELS.items():
        mask = _mask(hsv, colour)
        if not mask.any():
            continue
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for contour in contours:
            x, y, w, h = cv2.boundingRect(contour)
            if w * h < min_area:
                continue
            # Count the blob's own pixels (holes and neighbouring blobs in the rect excluded).
            own = np.zeros((h, w), np.uint8)
            cv2.drawContours(own, [contour - np.array([x, y], dtype=contour.dtype)], -1, 255, -1)
            own &= mask[y : y + h, x : x + w]
            m = cv2.moments(own, binaryImage=True)
            area = int(m["m00"])
            if area < min_area:
                continue
            column = x + m["m10"] / m["m00"]
            blobs.append(
                Blob(
                    label=label,
                    colour=colour,
                    bearing=bearing_of_column(column, cam),
                    apparent_width=w,
                    apparent_height=h,
                    area=area,
                    column=column,
                    distance_m=_distance(label, y, h, column, cam),
                )
            )
    blobs.sort(key=lambda b: -b.area)
    return blobs


def is_plausible_target(blob: Blob) -> bool:
    """A red blob solid and box-shaped enough to be the target (not a streak, a speck or a hollow)."""
    if blob.label != "target" or blob.apparent_height < _MIN_HEIGHT_PX:
        return False
    fill = blob.area / (blob.apparent_width * blob.apparent_height)
    return fill >= _MIN_FILL and blob.apparent_width <= _MAX_ASPECT * blob.apparent_height


def classify(blobs: Sequence[Blob]) -> Literal["target", "decoy", "none"]:
    """ "target" if a plausible target blob is present, else "decoy" if any decoy blob is, else "none"."""
    if any(is_plausible_target(b) for b in blobs):
        return "target"
    if any(b.label == "decoy" for b in blobs):
        return "decoy"
    return "none"


def sees_target(frame: np.ndarray, cam: CameraConfig = DEFAULT_CAMERA) -> Blob | None:
    """The largest plausible target blob in the frame, or None (for the robot's ``locate`` event)."""
    targets = [b for b in detect(frame, cam) if is_plausible_target(b)]
    return max(targets, key=lambda b: b.area) if targets else None
