"""The renderer: the robots' camera view, the top-down map and the JPEG frame codec."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from world.render import (
    SKY_RGB,
    bearing_of_column,
    column_of_bearing,
    decode_frame,
    encode_frame,
    id_box,
    render_camera,
    render_topdown,
    topdown_scale,
)
from world.scene import (
    DECOY_RGBS,
    FLOOR_RGB,
    GOAL_RGB,
    ROBOT_RGB,
    TARGET_RGB,
    CameraConfig,
    Pose,
    Scene,
    Thing,
)

CAM = CameraConfig()
GOAL = (1.1, 1.1, 1.9, 1.9)
ORIGIN: Pose = (0.0, 0.0, 0.0)


def target(x: float, y: float, theta: float = 0.0) -> Thing:
    return Thing("target", 0, x, y, theta, "box", 0.15, TARGET_RGB)


def decoy(i: int, x: float, y: float, r: float = 0.12) -> Thing:
    return Thing("decoy", i, x, y, 0.0, "circle", r, DECOY_RGBS[i % 3])


def robot(i: int, x: float, y: float, theta: float = 0.0) -> Thing:
    return Thing("robot", i, x, y, theta, "circle", 0.12, ROBOT_RGB)


def scene(*things: Thing, half: float = 2.0) -> Scene:
    return Scene(half, things, GOAL)


def is_colour(img: np.ndarray, rgb: tuple[int, int, int], tol: float = 0.4) -> np.ndarray:
    """Pixels that are ``rgb`` up to the renderer's shading (a common brightness factor in [1 - tol, 1])."""
    px = img.astype(np.float64)
    ref = np.asarray(rgb, dtype=np.float64)
    k = (px @ ref) / (ref @ ref)
    return (k >= 1 - tol) & (k <= 1.0 + 1e-9) & (np.abs(px - k[..., None] * ref).max(axis=-1) <= 3.0)


def red(img: np.ndarray) -> np.ndarray:
    return is_colour(img, TARGET_RGB)


def red_columns(img: np.ndarray) -> np.ndarray:
    return np.flatnonzero(red(img).any(axis=0))


def test_frame_shape_and_dtype() -> None:
    for cam in (CAM, CameraConfig(width=320, height=240, fov_deg=90.0), CameraConfig(width=64, height=48)):
        img = render_camera(scene(target(1.0, 0.0)), ORIGIN, cam)
        assert img.shape == (cam.height, cam.width, 3)
        assert img.dtype == np.uint8
        assert img.flags.c_contiguous


def test_empty_arena_has_ceiling_walls_and_floor() -> None:
    img = render_camera(scene(), (0.3, -0.2, 0.7), CAM)
    assert (img[0] == SKY_RGB).all()
    assert (img[-1] == FLOOR_RGB).all()
    walls = is_colour(img, (200, 200, 205), tol=0.25)
    assert walls.any(axis=0).all(), "every column shows a wall"


def test_nearer_walls_look_taller() -> None:
    far = is_colour(render_camera(scene(), (-1.5, 0.0, 0.0), CAM), (200, 200, 205), tol=0.25).sum()
    near = is_colour(render_camera(scene(), (1.5, 0.0, 0.0), CAM), (200, 200, 205), tol=0.25).sum()
    assert near > 3 * far


def test_goal_zone_is_drawn_on_the_floor() -> None:
    toward = render_camera(scene(), (0.0, 0.0, math.pi / 4), CAM)
    goal = (toward == GOAL_RGB).all(axis=-1)
    assert goal.any()
    rows = np.flatnonzero(goal.any(axis=1))
    assert rows.min() > (CAM.height - 1) / 2, "the goal is below the horizon"
    away = render_camera(scene(), (0.0, 0.0, -3 * math.pi / 4), CAM)
    assert not (away == GOAL_RGB).all(axis=-1).any()


def test_thing_straight_ahead_is_centred_and_left_is_left() -> None:
    centre = (CAM.width - 1) / 2
    ahead = red_columns(render_camera(scene(target(1.2, 0.0)), ORIGIN, CAM))
    assert ahead.size > 0
    assert abs((ahead.min() + ahead.max()) / 2 - centre) <= 1.0
    left = red_columns(render_camera(scene(target(1.2, 0.4)), ORIGIN, CAM))
    right = red_columns(render_camera(scene(target(1.2, -0.4)), ORIGIN, CAM))
    assert left.max() < centre < right.min()
    # The column of the thing's bearing is inside its image.
    col = column_of_bearing(math.atan2(0.4, 1.2), CAM)
    assert left.min() <= col <= left.max()


def test_heading_turns_the_view() -> None:
    # Turning the robot left moves what it sees to the right.
    s = scene(target(1.2, 0.0))
    turned = red_columns(render_camera(s, (0.0, 0.0, 0.3), CAM))
    assert turned.min() > (CAM.width - 1) / 2


def test_nearer_things_look_bigger_and_stand_on_the_floor() -> None:
    sizes = []
    feet = []
    for d in (0.5, 0.8, 1.2, 1.8):
        mask = red(render_camera(scene(target(d, 0.0)), ORIGIN, CAM))
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        sizes.append((cols.size, rows.size))
        feet.append(rows.max())
    widths, heights = zip(*sizes, strict=True)
    assert list(widths) == sorted(widths, reverse=True)
    assert list(heights) == sorted(heights, reverse=True)
    assert list(feet) == sorted(feet, reverse=True), "nearer things' feet are lower in the frame"
    # Apparent size goes as 1 / depth (front face at d - 0.15): width 0.3 m, height 0.15 m.
    f = (CAM.width / 2) / math.tan(math.radians(CAM.fov_deg) / 2)
    for d, (w, h) in zip((0.5, 0.8, 1.2, 1.8), sizes, strict=True):
        assert w == pytest.approx(f * 0.3 / (d - 0.15), abs=2)
        assert h == pytest.approx(f * 0.15 / (d - 0.15), abs=2)


def test_things_are_shaded_not_flat() -> None:
    img = render_camera(scene(target(0.9, 0.1, theta=0.6), decoy(1, 0.7, -0.3)), ORIGIN, CAM)
    tgt = img[red(img)]
    assert len(np.unique(tgt, axis=0)) > 5
    assert (tgt[:, 0] > 2 * tgt[:, 1]).all(), "still red"
    assert (tgt[:, 0] > 2 * tgt[:, 2]).all(), "still red"
    green = img[is_colour(img, DECOY_RGBS[1])]
    assert len(green) > 0
    assert len(np.unique(green, axis=0)) > 5


def test_a_decoy_in_between_hides_the_target() -> None:
    alone = render_camera(scene(target(1.6, 0.0)), ORIGIN, CAM)
    assert red(alone).sum() > 100
    hidden = render_camera(scene(target(1.6, 0.0), decoy(0, 0.7, 0.0, r=0.15)), ORIGIN, CAM)
    assert not red(hidden).any()
    assert is_colour(hidden, DECOY_RGBS[0]).sum() > 100
    # Drawn far to near: the decoy wins wherever they overlap, whatever order the scene lists them in.
    reordered = render_camera(scene(decoy(0, 0.7, 0.0, r=0.15), target(1.6, 0.0)), ORIGIN, CAM)
    assert np.array_equal(hidden, reordered)
    partly = render_camera(scene(target(1.6, 0.0), decoy(0, 0.7, 0.1, r=0.08)), ORIGIN, CAM)
    assert 0 < red(partly).sum() < red(alone).sum()


def test_a_robot_in_between_hides_the_target() -> None:
    hidden = render_camera(scene(target(1.6, 0.0), robot(4, 0.6, 0.0)), ORIGIN, CAM, exclude_robot=1)
    assert not red(hidden).any()


def test_a_wall_in_between_hides_the_target() -> None:
    beyond = target(2.4, 0.0)  # outside a 4 m arena, 1.9 m away
    assert red(render_camera(scene(beyond, half=3.0), ORIGIN, CAM)).sum() > 50
    assert not red(render_camera(scene(beyond, half=2.0), ORIGIN, CAM)).any()


def test_things_outside_the_fov_or_range_are_absent() -> None:
    half_fov = math.radians(CAM.fov_deg) / 2
    for bearing in (half_fov + 0.25, -half_fov - 0.25, math.pi, math.pi / 2):
        t = target(1.2 * math.cos(bearing), 1.2 * math.sin(bearing))
        assert not red(render_camera(scene(t), ORIGIN, CAM)).any(), bearing
    big = 4.0
    beyond = target(CAM.range_m + 0.05, 0.0)
    within = target(CAM.range_m - 0.05, 0.0)
    assert not red(render_camera(scene(beyond, half=big), ORIGIN, CAM)).any()
    assert red(render_camera(scene(within, half=big), ORIGIN, CAM)).any()


def test_partly_in_view_things_are_clipped() -> None:
    half_fov = math.radians(CAM.fov_deg) / 2
    t = target(1.2 * math.cos(half_fov), 1.2 * math.sin(half_fov))  # centred on the left edge
    cols = red_columns(render_camera(scene(t), ORIGIN, CAM))
    assert cols.size > 3
    assert cols.min() == 0
    assert cols.max() < 40


def test_own_robot_is_excluded() -> None:
    own = robot(3, 0.8, 0.0)
    empty = render_camera(scene(), ORIGIN, CAM)
    assert np.array_equal(render_camera(scene(own), ORIGIN, CAM, exclude_robot=3), empty)
    seen = render_camera(scene(own), ORIGIN, CAM)
    assert is_colour(seen, ROBOT_RGB).sum() > 100
    assert not np.array_equal(render_camera(scene(own), ORIGIN, CAM, exclude_robot=2), empty)
    # The camera inside a body (its own, when not excluded) does not paint the frame over.
    inside = render_camera(scene(robot(1, 0.02, 0.0)), ORIGIN, CAM)
    assert np.array_equal(inside, empty)


def test_rendering_is_deterministic_and_noise_is_seeded() -> None:
    s = scene(target(1.0, 0.2, 0.4), decoy(0, 0.7, -0.3), decoy(1, 1.6, 0.6), robot(2, 1.3, -0.7))
    pose = (-0.2, 0.1, 0.15)
    a = render_camera(s, pose, CAM)
    assert np.array_equal(a, render_camera(s, pose, CAM))
    n1 = render_camera(s, pose, CAM, noise=6.0, rng=np.random.default_rng(5))
    n2 = render_camera(s, pose, CAM, noise=6.0, rng=np.random.default_rng(5))
    n3 = render_camera(s, pose, CAM, noise=6.0, rng=np.random.default_rng(6))
    assert np.array_equal(n1, n2)
    assert not np.array_equal(n1, n3)
    assert 3.0 < np.abs(n1.astype(float) - a).mean() < 8.0
    assert np.array_equal(render_camera(s, pose, CAM, noise=6.0), render_camera(s, pose, CAM, noise=6.0))
    assert np.array_equal(render_camera(s, pose, CAM, noise=0.0, rng=np.random.default_rng(1)), a)


def test_jpeg_round_trip() -> None:
    img = render_camera(scene(target(1.0, 0.1), decoy(0, 0.8, -0.3), decoy(2, 1.5, 0.5)), ORIGIN, CAM)
    data = encode_frame(img, quality=80)
    assert isinstance(data, bytes)
    assert data[:2] == b"\xff\xd8"
    assert len(data) < img.nbytes / 4
    back = decode_frame(data)
    assert back.shape == img.shape
    assert back.dtype == np.uint8
    assert np.abs(back.astype(float) - img).mean() < 3.0
    # The channels stay in RGB order: the target is still red, and OpenCV itself reads it as BGR.
    r = red(img)
    assert back[r][:, 0].mean() > 3 * back[r][:, 2].mean()
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert bgr[r][:, 2].mean() > 3 * bgr[r][:, 0].mean()
    assert len(encode_frame(img, quality=30)) < len(encode_frame(img, quality=95))


def test_decode_rejects_garbage_and_encode_rejects_non_images() -> None:
    for junk in (b"", b"not a jpeg", b"\xff\xd8\xff" + bytes(50)):
        with pytest.raises(ValueError):
            decode_frame(junk)
    with pytest.raises(ValueError):
        encode_frame(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError):
        encode_frame(np.zeros((10, 10, 3), np.float32))


def test_bearing_and_column_are_inverse() -> None:
    centre = (CAM.width - 1) / 2
    assert bearing_of_column(centre, CAM) == 0.0
    assert bearing_of_column(0, CAM) > 0 > bearing_of_column(CAM.width - 1, CAM)
    half_fov = math.radians(CAM.fov_deg) / 2
    assert bearing_of_column(-0.5, CAM) == pytest.approx(half_fov)
    assert bearing_of_column(CAM.width - 0.5, CAM) == pytest.approx(-half_fov)
    assert column_of_bearing(math.pi / 2, CAM) == -math.inf
    assert column_of_bearing(-2.0, CAM) == math.inf


@given(st.floats(-1.5, 1.5), st.sampled_from([CAM, CameraConfig(width=320, height=240, fov_deg=90.0)]))
def test_bearing_column_round_trip(bearing: float, cam: CameraConfig) -> None:
    assert bearing_of_column(column_of_bearing(bearing, cam), cam) == pytest.approx(bearing, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-1.9, 1.9),
    st.floats(-1.9, 1.9),
    st.floats(-math.pi, math.pi),
    st.lists(st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.integers(0, 4)), max_size=8),
)
def test_any_scene_renders(x: float, y: float, heading: float, things: list[tuple[float, float, int]]) -> None:
    made = []
    for i, (tx, ty, kind) in enumerate(things):
        if kind == 0:
            made.append(target(tx, ty, theta=i * 0.3))
        elif kind == 4:
            made.append(robot(i, tx, ty))
        else:
            made.append(decoy(kind - 1, tx, ty))
    img = render_camera(scene(*made), (x, y, heading), CAM, exclude_robot=0)
    assert img.shape == (CAM.height, CAM.width, 3)
    assert img.dtype == np.uint8


def test_topdown_places_things_where_they_are() -> None:
    for tx, ty, quadrant in ((1.0, 1.0, "NE"), (-1.0, 1.0, "NW"), (-1.0, -1.0, "SW"), (1.0, -1.0, "SE")):
        img = render_topdown(scene(target(tx, ty, 0.3)), 200)
        assert img.shape == (200, 200, 3)
        assert img.dtype == np.uint8
        rows, cols = np.nonzero((img == TARGET_RGB).all(axis=-1))
        assert rows.size > 50
        north, east = rows.mean() < 100, cols.mean() > 100
        assert (("N" if north else "S") + ("E" if east else "W")) == quadrant
    img = render_topdown(scene(), 200)
    goal_rows, goal_cols = np.nonzero((img == GOAL_RGB).all(axis=-1))
    assert goal_rows.mean() < 100 < goal_cols.mean(), "the goal zone is in the north-east"


def test_topdown_draws_robots_decoys_paths_and_labels() -> None:
    s = scene(robot(1, -1.0, 0.0, theta=0.0), robot(2, 0.5, -1.0), decoy(0, 0.0, 1.0), target(1.0, 0.5))
    plain = render_topdown(s, 300)
    assert (plain == ROBOT_RGB).all(axis=-1).sum() > 50
    assert (plain == DECOY_RGBS[0]).all(axis=-1).sum() > 50
    # The heading tick points east from robot 1's centre.
    cx, cy = 300 / 2 + (-1.0) * (300 - 2 * 7) / 4, 150
    tick = plain[int(cy) - 1 : int(cy) + 2, int(cx) + 5 : int(cx) + 10]
    assert (tick.min(axis=-1) > 200).any()
    with_paths = render_topdown(s, 300, paths={1: [(-1.0, 0.0), (-1.0, -1.5), (1.5, -1.5)], 2: []})
    changed = np.any(with_paths != plain, axis=-1)
    assert changed[252:262, 100:250].any(), "the path along y = -1.5 is drawn"
    with_labels = render_topdown(s, 300, labels={1: "search", 2: "push", 9: "nobody"})
    assert np.any(with_labels != plain)
    assert np.array_equal(render_topdown(s, 300), plain)
    with pytest.raises(ValueError):
        render_topdown(s, 8)


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, 2.5, -2.0, math.pi, -0.7])
def test_a_robot_id_drawn_beside_its_disc_is_clear_of_the_disc_and_its_heading_tick(theta: float) -> None:
    """For figures (swarmrt snapshot): on the disc, the heading tick crossed the id; beside it, nothing does."""
    r = robot(7, 0.3, -0.4, theta)
    s, size = scene(r), 600
    margin, scale = topdown_scale(s.half, size)
    cx, cy = margin + (r.x + s.half) * scale, margin + (s.half - r.y) * scale
    radius = r.size * scale  # the disc, and the tick from its centre to its rim
    x0, y0, x1, y1 = id_box(r, s.half, size)
    nearest = (min(max(cx, x0), x1) - cx, min(max(cy, y0), y1) - cy)
    assert math.hypot(*nearest) > radius, (theta, (x0, y0, x1, y1))
    beside = render_topdown(s, size, ids="beside")
    assert (beside[y0 : y1 + 1, x0 : x1 + 1] == 255).all(axis=-1).any(), "the id is written in its box"
    # on the disc (the live maps' way), the id's pixels lie where the tick is drawn
    rows, cols = np.nonzero((render_topdown(s, size) == 255).all(axis=-1))
    assert (np.hypot(cols - cx, rows - cy) < radius).all()


def test_render_speed() -> None:
    robots = [robot(i, -1.5 + 0.4 * i, -1.2 + 0.35 * (i % 3), theta=0.4 * i) for i in range(8)]
    things = (*robots, target(0.8, 0.6, 0.3), decoy(0, -0.6, 0.9), decoy(1, 0.9, -0.8), decoy(2, 1.4, 1.4))
    s = scene(*things)
    n = 0
    t0 = time.perf_counter()
    for frame in range(40):
        for r in robots:
            render_camera(s, (r.x, r.y, r.theta + 0.05 * frame), CAM, exclude_robot=r.ident)
            n += 1
    per_frame = (time.perf_counter() - t0) / n * 1e3
    data = encode_frame(render_camera(s, (0.0, 0.0, 0.5), CAM))
    t0 = time.perf_counter()
    for _ in range(200):
        decode_frame(encode_frame(render_camera(s, (0.0, 0.0, 0.5), CAM)))
    codec = (time.perf_counter() - t0) / 200 * 1e3
    t0 = time.perf_counter()
    for _ in range(20):
        render_topdown(s, 400)
    topdown = (time.perf_counter() - t0) / 20 * 1e3
    print(
        f"\nrender_camera {CAM.width}x{CAM.height}: {per_frame:.3f} ms/frame "
        f"(8 robots x 30 Hz = {per_frame * 240 / 10:.1f} % of a core); "
        f"render+encode+decode {codec:.3f} ms ({len(data)} bytes); render_topdown 400 px {topdown:.2f} ms"
    )
