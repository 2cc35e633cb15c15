"""Drawing the arena: a robot's forward camera and a top-down map.

Pure functions over :class:`world.scene.Scene` (numpy + OpenCV, no physics).

The camera is a level pinhole at the robot's pose, ``cam.mount_height`` above
the floor, with square pixels and a focal length set by the horizontal field of
view.  Pixel ``(row, col)`` has its centre at ``(row, col)``; the optical axis
goes through ``((height - 1) / 2, (width - 1) / 2)``.  The view is ray cast one
image column at a time: the ray of a column meets the arena walls and each
thing at an exact depth (the distance along the optical axis), and a thing of
height ``h`` at depth ``z`` fills the rows between its top
``cy - f (h - mount) / z`` and its foot on the floor line ``cy + f mount / z``.
So boxes show their faces at their true depths (a box seen corner-on shows two
faces, tallest at the near corner), a cylinder's foot curves like the near half
of an ellipse, and apparent sizes go as ``size / depth``.  Things are drawn far to near with a
depth test against the walls and against each other, so nearer things hide
farther ones and walls hide whatever stands behind them.  A thing is drawn when
its centre is within ``cam.range_m`` of the camera; the walls are always drawn.

:func:`bearing_of_column` and :func:`column_of_bearing` are the one mapping
between image columns and bearings; perception uses the same pair.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np

from world.scene import FLOOR_RGB, GOAL_RGB, WALL_RGB, CameraConfig, Pose, Scene, Thing, wrap_angle

__all__ = [
    "SKY_RGB",
    "bearing_of_column",
    "column_of_bearing",
    "decode_frame",
    "encode_frame",
    "focal_px",
    "id_box",
    "path_colour",
    "render_camera",
    "render_topdown",
    "topdown_scale",
]

SKY_RGB = (72, 74, 80)  # above the walls: a dark, unsaturated ceiling (perception ignores it)

# A fixed light in the arena frame (unit vector); faces turned to it are brighter.
_LIGHT = (math.cos(math.radians(35.0)), math.sin(math.radians(35.0)))
_AMBIENT = 0.74  # the darkest a lit surface gets (mild shading)
_FOOT_DARKEN = 0.12  # things darken by this fraction from top to foot
_NEAR = 1e-3  # m: nothing closer than this to the camera is drawn


def focal_px(cam: CameraConfig) -> float:
    """The focal length in pixels (the same horizontally and vertically)."""
    return (cam.width / 2.0) / math.tan(math.radians(cam.fov_deg) / 2.0)


def bearing_of_column(col: float, cam: CameraConfig) -> float:
    """The bearing (radians, positive to the left) of a (fractional) image column."""
    return math.atan(((cam.width - 1) / 2.0 - col) / focal_px(cam))


def column_of_bearing(bearing: float, cam: CameraConfig) -> float:
    """The (fractional) image column of a bearing; the inverse of :func:`bearing_of_column`.

    Bearings outside (-pi/2, pi/2) have no column; they map to +-inf.
    """
    if abs(bearing) >= math.pi / 2:
        return -math.inf if bearing > 0 else math.inf
    return (cam.width - 1) / 2.0 - focal_px(cam) * math.tan(bearing)


_PIXEL = np.dtype("<u4")  # a packed pixel: bytes r, g, b, 255 in memory order


def _pack(rgb: tuple[int, int, int]) -> int:
    """An RGB colour as one little-endian uint32 (bytes r, g, b, 255)."""
    r, g, b = rgb
    return int(r) | (int(g) << 8) | (int(b) << 16) | (0xFF << 24)


def _pack_shaded(rgb: tuple[int, int, int], shade: np.ndarray) -> np.ndarray:
    """``rgb`` scaled by ``shade`` (any shape, values in [0, 1]) as packed little-endian uint32 pixels."""
    out = np.full(shade.shape, 0xFF << 24, dtype=_PIXEL)
    for i, c in enumerate(rgb):
        out |= (shade * float(c)).astype(_PIXEL) << (8 * i)
    return out


_SHADE_LEVELS = 256


@lru_cache(maxsize=64)
def _shade_table(rgb: tuple[int, int, int]) -> np.ndarray:
    """Packed ``rgb`` at each of ``_SHADE_LEVELS`` brightnesses from 0 to 1 (a lookup table for shading)."""
    table = _pack_shaded(rgb, np.linspace(0.0, 1.0, _SHADE_LEVELS))
    table.setflags(write=False)
    return table


@dataclass(frozen=True)
class _Geometry:
    """Per-camera constants, computed once per :class:`CameraConfig`."""

    f: float
    cy: float
    half_fov: float  # bearing of the outer edge of the outermost pixel column
    u: np.ndarray  # (W,) lateral slope of each column's ray: left of the axis per metre ahead
    rows: np.ndarray  # (H, 1) float row indices
    irows: np.ndarray  # (H, 1) int16 row indices
    first_floor: int  # the first row below the horizon
    floor_z: np.ndarray  # (H - first_floor,) depth of the floor seen in each row below the horizon
    background: np.ndarray  # (H, W) packed pixels: sky above the horizon, floor below


@lru_cache(maxsize=16)
def _geometry(cam: CameraConfig) -> _Geometry:
    f = focal_px(cam)
    cy = (cam.height - 1) / 2.0
    u = ((cam.width - 1) / 2.0 - np.arange(cam.width, dtype=np.float64)) / f
    rows = np.arange(cam.height, dtype=np.float64)[:, None]
    irows = np.arange(cam.height, dtype=np.int16)[:, None]
    first_floor = math.floor(cy) + 1
    floor_z = f * cam.mount_height / (np.arange(first_floor, cam.height, dtype=np.float64) - cy)
    background = np.empty((cam.height, cam.width), dtype=_PIXEL)
    background[:first_floor] = _pack(SKY_RGB)
    background[first_floor:] = _pack(FLOOR_RGB)
    for a in (u, rows, irows, floor_z, background):
        a.setflags(write=False)
    half_fov = math.atan((cam.width / 2.0) / f)
    return _Geometry(f, cy, half_fov, u, rows, irows, first_floor, floor_z, background)


def _ray_directions(heading: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame direction of each column's ray, scaled so the parameter along it is the depth."""
    c, s = math.cos(heading), math.sin(heading)
    return c - u * s, s + u * c


def _safe_inverse(d: np.ndarray) -> np.ndarray:
    tiny = 1e-12
    return 1.0 / np.where(np.abs(d) < tiny, np.copysign(tiny, d), d)


def _wall_hits(px: float, py: float, dx: np.ndarray, dy: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """Depth at which each ray meets the arena border, and the shade of the wall it meets."""
    ix, iy = _safe_inverse(dx), _safe_inverse(dy)
    tx = (np.where(dx > 0, half, -half) - px) * ix
    ty = (np.where(dy > 0, half, -half) - py) * iy
    tx = np.where(tx > 0, tx, np.inf)
    ty = np.where(ty > 0, ty, np.inf)
    x_wall = tx < ty
    z = np.minimum(tx, ty)
    # The inward normal of the wall met: (-sign dx, 0) for the east/west walls, (0, -sign dy) for north/south.
    # Each of the four walls gets its own brightness, so corners show.
    lit = np.where(x_wall, -np.sign(dx) * _LIGHT[0], -np.sign(dy) * _LIGHT[1])
    shade = 0.87 + 0.12 * lit
    return z, shade


def _thing_hits(
    thing: Thing, px: float, py: float, dx: np.ndarray, dy: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Depth at which each ray first meets ``thing`` (inf where it misses) and the Lambert term there.

    None if no ray meets it, or the camera is inside it.
    """
    ox, oy = px - thing.x, py - thing.y
    if thing.shape == "circle":
        r = thing.size
        if ox * ox + oy * oy <= r * r:
            return None
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy  # half the linear coefficient
        disc = b * b - a * (ox * ox + oy * oy - r * r)
        hit = (disc >= 0) & (b < 0)
        if not hit.any():
            return None
        z = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0.0))) / a, np.inf)
        zf = np.where(hit, z, 0.0)
        nx, ny = (ox + zf * dx) / r, (oy + zf * dy) / r
    else:
        s = thing.size
        c, sn = math.cos(thing.theta), math.sin(thing.theta)
        lx, ly = c * ox + sn * oy, -sn * ox + c * oy  # camera in the box's frame
        if abs(lx) <= s and abs(ly) <= s:
            return None
        ldx, ldy = c * dx + sn * dy, -sn * dx + c * dy
        ix, iy = _safe_inverse(ldx), _safe_inverse(ldy)
        t1x, t2x = (-s - lx) * ix, (s - lx) * ix
        t1y, t2y = (-s - ly) * iy, (s - ly) * iy
        nearx, neary = np.minimum(t1x, t2x), np.minimum(t1y, t2y)
        near = np.maximum(nearx, neary)
        far = np.minimum(np.maximum(t1x, t2x), np.maximum(t1y, t2y))
        hit = (near <= far) & (near > 0)
        if not hit.any():
            return None
        z = np.where(hit, near, np.inf)
        x_face = nearx >= neary
        lnx = np.where(x_face, -np.sign(ldx), 0.0)
        lny = np.where(x_face, 0.0, -np.sign(ldy))
        nx, ny = c * lnx - sn * lny, sn * lnx + c * lny
    lambert = _AMBIENT + (1.0 - _AMBIENT) * np.maximum(0.0, nx * _LIGHT[0] + ny * _LIGHT[1])
    return z, lambert


def _column_window(thing: Thing, pose: Pose, g: _Geometry, width: int) -> tuple[int, int] | None:
    """The columns [c0, c1) that ``thing``'s bounding circle can cover, or None if it is out of view."""
    px, py, heading = pose
    dist = math.hypot(thing.x - px, thing.y - py)
    radius = thing.size if thing.shape == "circle" else thing.size * math.sqrt(2.0)
    if dist <= radius:
        return 0, width
    spread = math.asin(radius / dist)
    bearing = wrap_angle(math.atan2(thing.y - py, thing.x - px) - heading)
    lo, hi = bearing - spread, bearing + spread
    if lo > g.half_fov or hi < -g.half_fov:
        return None
    c0 = 0 if hi >= math.pi / 2 else max(0, math.floor((width - 1) / 2.0 - g.f * math.tan(hi)))
    c1 = width if lo <= -math.pi / 2 else min(width, math.ceil((width - 1) / 2.0 - g.f * math.tan(lo)) + 1)
    return (c0, c1) if c0 < c1 else None


def _goal_mask(goal: tuple[float, float, float, float], pose: Pose, g: _Geometry) -> np.ndarray | None:
    """Which floor pixels (rows below the horizon) see the goal zone, or None if none do.

    A floor row at depth ``z`` is the line ``pose + z (forward + u left)``; the
    goal rectangle cuts it in an interval of ``u``, so each row's goal pixels
    are a run of columns.
    """
    px, py, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    x0, x1 = sorted((goal[0], goal[2]))
    y0, y1 = sorted((goal[1], goal[3]))
    z = g.floor_z
    lo = np.full(z.shape, -np.inf)
    hi = np.full(z.shape, np.inf)
    # x(u) = px + z c - z s u ;  y(u) = py + z s + z c u
    for p, base, slope, a0, a1 in ((px, c, -s, x0, x1), (py, s, c, y0, y1)):
        b = p + z * base
        if abs(slope) < 1e-12:
            inside = (b >= a0) & (b <= a1)
            lo = np.where(inside, lo, np.inf)
        else:
            ua, ub = (a0 - b) / (z * slope), (a1 - b) / (z * slope)
            lo = np.maximum(lo, np.minimum(ua, ub))
            hi = np.minimum(hi, np.maximum(ua, ub))
    rows = (lo <= hi) & (hi >= g.u[-1]) & (lo <= g.u[0])
    if not rows.any():
        return None
    return (g.u[None, :] >= lo[:, None]) & (g.u[None, :] <= hi[:, None])


def render_camera(
    scene: Scene,
    pose: Pose,
    cam: CameraConfig,
    *,
    exclude_robot: int | None = None,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The view of a forward camera at ``pose``: a ``cam.height x cam.width x 3`` uint8 RGB image.

    ``exclude_robot`` names the camera's own robot (not drawn).  ``noise`` adds
    Gaussian sensor noise with that standard deviation in 8-bit levels, drawn
    from ``rng`` (a generator seeded with 0 when none is given), so the result
    is always reproducible.
    """
    g = _geometry(cam)
    px, py, heading = pose
    h = cam.mount_height
    img = g.background.copy()  # packed pixels, (H, W)
    dx, dy = _ray_directions(heading, g.u)

    goal = _goal_mask(scene.goal, pose, g)
    if goal is not None:
        np.copyto(img[g.first_floor :], _pack(GOAL_RGB), where=goal)

    # The walls: in each column a band from the floor line at the wall's depth up to the wall's top.
    wz, wshade = _wall_hits(px, py, dx, dy, scene.half)
    inv = 1.0 / wz  # 0 where a ray meets no wall (a camera outside the arena, looking out)
    w_top = np.ceil(g.cy - g.f * (scene.wall_height - h) * inv).clip(0, cam.height).astype(np.int16)
    w_bot = np.floor(g.cy + g.f * h * inv).clip(-1, cam.height - 1).astype(np.int16)
    wall = (g.irows >= w_top) & (g.irows <= w_bot)
    np.copyto(img, _pack_shaded(WALL_RGB, wshade)[None, :], where=wall)

    # The things, far to near, each depth-tested against the walls and whatever is already drawn.
    visible: list[tuple[float, Thing, int, int]] = []
    for t in scene.things:
        if t.kind == "robot" and t.ident == exclude_robot:
            continue
        dist = math.hypot(t.x - px, t.y - py)
        if dist > cam.range_m:
            continue
        window = _column_window(t, pose, g, cam.width)
        if window is not None:
            visible.append((dist, t, *window))
    visible.sort(key=lambda item: -item[0])
    zbuf: np.ndarray | None = None
    for _, t, w0, w1 in visible:
        hits = _thing_hits(t, px, py, dx[w0:w1], dy[w0:w1])
        if hits is None:
            continue
        z, lambert = hits
        seen = (z < wz[w0:w1]) & (z > _NEAR)
        cols = np.flatnonzero(seen)
        if cols.size == 0:
            continue
        a, b = int(cols[0]), int(cols[-1]) + 1
        c0, c1 = w0 + a, w0 + b
        zc, lam, seen = z[a:b], lambert[a:b], seen[a:b]
        zs = np.where(seen, zc, 1.0)
        t_top = g.cy - g.f * (t.height - h) / zs
        t_bot = g.cy + g.f * h / zs
        i_top = np.where(seen, np.ceil(t_top), cam.height).clip(0, cam.height).astype(np.int16)
        i_bot = np.where(seen, np.floor(t_bot), -1.0).clip(-1, cam.height - 1).astype(np.int16)
        r0, r1 = int(i_top.min()), int(i_bot.max()) + 1
        if r0 >= r1:
            continue
        if zbuf is None:
            zbuf = np.repeat(wz.astype(np.float32)[None, :], cam.height, axis=0)
        zsub = zbuf[r0:r1, c0:c1]
        zc32 = zc.astype(np.float32)
        irows = g.irows[r0:r1]
        mask = (irows >= i_top) & (irows <= i_bot) & (zc32 < zsub)
        span = np.maximum(t_bot - t_top, 1e-9)
        foot = 1.0 - _FOOT_DARKEN * np.clip((g.rows[r0:r1] - t_top) / span, 0.0, 1.0)
        level = (foot * (lam * (_SHADE_LEVELS - 1))).astype(np.intp)
        np.copyto(img[r0:r1, c0:c1], _shade_table(t.rgb)[level], where=mask)
        np.copyto(zsub, zc32[None, :], where=mask)

    rgb = cv2.cvtColor(img.view(np.uint8).reshape(cam.height, cam.width, 4), cv2.COLOR_RGBA2RGB)
    if noise > 0:
        gen = rng if rng is not None else np.random.default_rng(0)
        noisy = rgb.astype(np.float32) + np.asarray(gen.normal(0.0, noise, rgb.shape), dtype=np.float32)
        rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    return rgb


# --- top-down map -----------------------------------------------------------------------------------------------

_PATH_COLOURS = (
    (255, 140, 0),
    (0, 190, 255),
    (200, 0, 200),
    (0, 200, 120),
    (255, 80, 140),
    (140, 100, 255),
    (180, 180, 0),
    (0, 120, 180),
)
_SHIFT = 4  # fixed-point bits for sub-pixel OpenCV drawing
_ONE = 1 << _SHIFT


def path_colour(ident: int) -> tuple[int, int, int]:
    """The colour used for robot ``ident``'s path and label on the map."""
    return _PATH_COLOURS[ident % len(_PATH_COLOURS)]


def topdown_scale(half: float, size_px: int) -> tuple[int, float]:
    """The top-down map's margin in pixels and its scale in pixels a metre, for an arena of ``half`` m."""
    margin = max(4, size_px // 40)
    return margin, (size_px - 2 * margin) / (2.0 * half)


def _font_scale(size_px: int) -> float:
    return max(0.3, size_px / 1200)


ID_GAP_PX = 3  # between a robot's disc and its id, when the id is drawn beside it


def id_box(robot: Thing, half: float, size_px: int) -> tuple[int, int, int, int]:
    """Where :func:`render_topdown` with ``ids="beside"`` writes ``robot``'s id: (x0, y0, x1, y1) pixels.

    Beside the disc, on the side opposite its heading, so that the heading tick (from the
    centre to the rim, along the heading) never crosses it.
    """
    margin, scale = topdown_scale(half, size_px)
    (tw, th), _ = cv2.getTextSize(str(robot.ident), cv2.FONT_HERSHEY_SIMPLEX, _font_scale(size_px), 1)
    # the box's centre, pushed back from the rim by half the box's extent along the heading, and a gap
    c, s = math.cos(robot.theta), math.sin(robot.theta)
    reach = robot.size * scale + ID_GAP_PX + (abs(c) * tw + abs(s) * th) / 2 + 1
    cx = margin + (robot.x + half) * scale - c * reach
    cy = margin + (half - robot.y) * scale + s * reach
    x0, y0 = round(cx - tw / 2), round(cy - th / 2)
    return x0, y0, x0 + tw, y0 + th


def render_topdown(
    scene: Scene,
    size_px: int = 400,
    *,
    paths: Mapping[int, Sequence[tuple[float, float]]] | None = None,
    labels: Mapping[int, str] | None = None,
    ids: Literal["centre", "beside"] = "centre",
) -> np.ndarray:
    """A ``size_px x size_px x 3`` uint8 RGB map of the arena, north up.

    Floor, goal zone, walls, decoys, the target, robots (a disc, a heading tick
    and the id), then each robot's ``paths`` entry as a polyline and its
    ``labels`` entry (e.g. its FSM state) beside it.  Labels are drawn in
    OpenCV's Hershey font, which has ASCII only.  ``ids``: each robot's id on its
    disc (``centre``, for small live maps), or outlined beside it opposite its
    heading (``beside``, at :func:`id_box`: for figures, where the tick must not cross it).
    """
    if size_px < 16:
        raise ValueError(f"size_px must be at least 16, got {size_px}")
    margin, scale = topdown_scale(scene.half, size_px)
    img = np.empty((size_px, size_px, 3), dtype=np.uint8)
    img[:] = (40, 40, 44)

    def pt(x: float, y: float) -> tuple[int, int]:
        return (
            round((margin + (x + scene.half) * scale) * _ONE),
            round((margin + (scene.half - y) * scale) * _ONE),
        )

    def ipt(x: float, y: float) -> tuple[int, int]:
        a, b = pt(x, y)
        return a >> _SHIFT, b >> _SHIFT

    lo, hi = pt(-scene.half, scene.half), pt(scene.half, -scene.half)
    cv2.rectangle(img, lo, hi, FLOOR_RGB, -1, cv2.LINE_AA, _SHIFT)
    x0, y0, x1, y1 = scene.goal
    cv2.rectangle(img, pt(min(x0, x1), max(y0, y1)), pt(max(x0, x1), min(y0, y1)), GOAL_RGB, -1, cv2.LINE_AA, _SHIFT)
    cv2.rectangle(img, lo, hi, WALL_RGB, max(2, size_px // 100), cv2.LINE_AA, _SHIFT)

    order = {"decoy": 0, "target": 1, "robot": 2}
    font_scale = _font_scale(size_px)
    for t in sorted(scene.things, key=lambda th: order[th.kind]):
        if t.shape == "circle":
            cv2.circle(img, pt(t.x, t.y), round(t.size * scale * _ONE), t.rgb, -1, cv2.LINE_AA, _SHIFT)
        else:
            c, s = math.cos(t.theta), math.sin(t.theta)
            corners = [
                pt(t.x + t.size * (c * a - s * b), t.y + t.size * (s * a + c * b))
                for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))
            ]
            cv2.fillPoly(img, [np.array(corners, dtype=np.int32)], t.rgb, cv2.LINE_AA, _SHIFT)
        if t.kind == "robot":
            tip = (t.x + t.size * math.cos(t.theta), t.y + t.size * math.sin(t.theta))
            cv2.line(img, pt(t.x, t.y), pt(*tip), (250, 250, 250), max(1, size_px // 200), cv2.LINE_AA, _SHIFT)
            text = str(t.ident)
            if ids == "beside":
                x0, _, _, y1 = id_box(t, scene.half, size_px)
                for ink, thickness in (((0, 0, 0), 3), ((255, 255, 255), 1)):  # outlined: legible on any floor
                    cv2.putText(img, text, (x0, y1), cv2.FONT_HERSHEY_SIMPLEX, font_scale, ink, thickness, cv2.LINE_AA)
                continue
            (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font_scale, 1)
            cx, cy = ipt(t.x, t.y)
            cv2.putText(
                img,
                text,
                (cx - tw // 2, cy + th // 2),
                cv2.FONT_HERSHEY_SIMPLEX,
                font_scale,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )

    if paths:
        for ident, path in paths.items():
            if len(path) >= 2:
                poly = np.array([pt(x, y) for x, y in path], dtype=np.int32)
                cv2.polylines(img, [poly], False, path_colour(ident), max(1, size_px // 250), cv2.LINE_AA, _SHIFT)
    if labels:
        robots = {t.ident: t for t in scene.things if t.kind == "robot"}
        for ident, text in labels.items():
            r = robots.get(ident)
            if r is None:
                continue
            ax, ay = ipt(r.x + r.size, r.y + r.size)
            safe = text.encode("ascii", "replace").decode("ascii")
            for ink, thickness in (((0, 0, 0), 3), (path_colour(ident), 1)):
                cv2.putText(img, safe, (ax + 2, ay), cv2.FONT_HERSHEY_SIMPLEX, font_scale, ink, thickness, cv2.LINE_AA)
    return img


# --- JPEG -------------------------------------------------------------------------------------------------------


def encode_frame(img: np.ndarray, quality: int = 80) -> bytes:
    """An RGB uint8 image as JPEG bytes."""
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an H x W x 3 uint8 RGB image, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def decode_frame(data: bytes | bytearray | memoryview) -> np.ndarray:
    """JPEG (or any image OpenCV reads) bytes as an H x W x 3 uint8 RGB image; ValueError if undecodable."""
    if not data:
        raise ValueError("empty frame")
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("undecodable frame")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
