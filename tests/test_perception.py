"""Camera perception: blob detection and target classification on rendered (JPEG) frames.

The main test generates a few hundred seeded scenes -- the target in the open,
behind decoys or robots, behind a wall, beyond range, outside the field of
view, or absent -- renders each robot's view with :func:`world.render.render_camera`,
passes it through JPEG (some with sensor noise) and compares
:func:`robots.perception.classify` with a ground truth computed from geometry
alone: each image column's ray is marched through the arena in small steps,
and the target is visible in that column if the ray enters it before entering
any other drawn thing or leaving the arena.  Every thing stands 0.15 m tall
and the camera is lower, so a nearer thing covers a farther one over the whole
height of the column; column-wise occlusion is the whole story.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from robots.perception import (
    MIN_AREA,
    Blob,
    classify,
    detect,
    is_plausible_target,
    sees_target,
)
from world.render import bearing_of_column, decode_frame, encode_frame, focal_px, render_camera
from world.scene import DECOY_RGBS, ROBOT_RGB, TARGET_RGB, CameraConfig, Pose, Scene, Thing, wrap_angle

CAM = CameraConfig()
GOAL = (1.1, 1.1, 1.9, 1.9)
OWN = 0  # the camera's own robot
N_SCENES = 300
MARCH_STEP = 0.004  # m

# The bar (stated here, checked below).
MIN_PRECISION = 0.95
MIN_RECALL = 0.90
MAX_MEDIAN_BEARING_ERROR_DEG = 3.0
MAX_MEDIAN_DISTANCE_REL_ERROR = 0.20
# Recall counts targets whose visible part is at least MIN_AREA px and at least this many columns wide
# (narrower slivers cannot survive the detector's 3 x 3 morphology, nor JPEG's 2 x 2 chroma blocks).
MIN_VISIBLE_COLUMNS = 3


# --- geometry ground truth ---------------------------------------------------------------------------------------


def _inside(thing: Thing, x: np.ndarray, y: np.ndarray, pad: float = 0.0) -> np.ndarray:
    dx, dy = x - thing.x, y - thing.y
    if thing.shape == "circle":
        return dx * dx + dy * dy <= (thing.size + pad) ** 2
    c, s = math.cos(thing.theta), math.sin(thing.theta)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return (np.abs(lx) <= thing.size + pad) & (np.abs(ly) <= thing.size + pad)


@dataclass(frozen=True)
class Truth:
    visible_columns: int
    visible_area: float  # px, estimated from each visible column's depth
    fully_visible: bool  # every column the target covers shows it, and it does not touch the frame's edges
    bearing: float  # of the target's centre, rad, left positive
    distance: float  # camera to the target's centre, m


def ground_truth(scene: Scene, pose: Pose, cam: CameraConfig) -> Truth | None:
    """What the camera should see of the target, by marching rays; None if there is no target."""
    targets = [t for t in scene.things if t.kind == "target"]
    if not targets:
        return None
    target = targets[0]
    px, py, heading = pose
    distance = math.hypot(target.x - px, target.y - py)
    bearing = wrap_angle(math.atan2(target.y - py, target.x - px) - heading)
    if distance > cam.range_m:
        return Truth(0, 0.0, False, bearing, distance)
    betas = np.array([bearing_of_column(c, cam) for c in range(cam.width)])
    angles = heading + betas
    steps = np.arange(0.0, cam.range_m + 1.0, MARCH_STEP)
    xs = px + steps[None, :] * np.cos(angles)[:, None]
    ys = py + steps[None, :] * np.sin(angles)[:, None]
    in_target = _inside(target, xs, ys)
    blocked = (np.abs(xs) > scene.half) | (np.abs(ys) > scene.half)
    for t in scene.things:
        if t is target or (t.kind == "robot" and t.ident == OWN):
            continue
        if math.hypot(t.x - px, t.y - py) > cam.range_m:
            continue  # not drawn, so it hides nothing
        blocked |= _inside(t, xs, ys)
    big = steps.size
    first_target = np.where(in_target.any(axis=1), in_target.argmax(axis=1), big)
    first_block = np.where(blocked.any(axis=1), blocked.argmax(axis=1), big)
    covered = first_target < big
    visible = covered & (first_target < first_block)
    depth = steps[np.minimum(first_target, big - 1)] * np.cos(betas)
    f = focal_px(cam)
    heights = np.minimum(f * target.height / np.maximum(depth, 1e-6), cam.height)
    area = float(heights[visible].sum())
    # Does the target spill past the frame's sides?  Check a column just beyond each edge.
    edge = np.array([bearing_of_column(-1.0, cam), bearing_of_column(cam.width, cam)]) + heading
    ex = px + steps[None, :] * np.cos(edge)[:, None]
    ey = py + steps[None, :] * np.sin(edge)[:, None]
    spills = bool(_inside(target, ex, ey).any())
    fully = bool(covered.any()) and bool(np.array_equal(visible, covered)) and not spills
    return Truth(int(visible.sum()), area, fully, bearing, distance)


# --- scene generation --------------------------------------------------------------------------------------------

SCENARIOS = (
    "open",
    "open",
    "open",
    "open",
    "open",
    "decoy_between",
    "decoy_between",
    "robot_between",
    "behind_wall",
    "far",
    "outside_fov",
    "absent",
)


def _bounding_radius(t: Thing) -> float:
    return t.size if t.shape == "circle" else t.size * math.sqrt(2.0)


def _overlaps(a: Thing, b: Thing, gap: float = 0.02) -> bool:
    if a.shape == "circle" and b.shape == "circle":
        return math.hypot(a.x - b.x, a.y - b.y) < a.size + b.size + gap
    if a.shape == "box" and b.shape == "circle":
        a, b = b, a
    if b.shape == "box" and a.shape == "circle":  # a circle against a box: the box grown by the radius
        return bool(_inside(b, np.array([a.x]), np.array([a.y]), pad=a.size + gap)[0])
    return math.hypot(a.x - b.x, a.y - b.y) < _bounding_radius(a) + _bounding_radius(b) + gap


def _inside_arena(t: Thing, half: float) -> bool:
    r = _bounding_radius(t)
    return abs(t.x) + r < half and abs(t.y) + r < half


def _rotate(t: Thing, quarter_turns: int) -> Thing:
    a = quarter_turns * math.pi / 2
    c, s = round(math.cos(a)), round(math.sin(a))
    return replace(t, x=c * t.x - s * t.y, y=s * t.x + c * t.y, theta=t.theta + a)


def _fits(t: Thing, placed: list[Thing], half: float, *, inside: bool = True) -> bool:
    return (not inside or _inside_arena(t, half)) and not any(_overlaps(t, o) for o in placed)


@dataclass(frozen=True)
class Case:
    scenario: str
    scene: Scene
    pose: Pose
    noise: float
    quality: int


def make_case(seed: int) -> Case:
    """One seeded scene and camera pose (the camera is robot OWN's)."""
    rng = np.random.default_rng(seed)
    scenario = SCENARIOS[int(rng.integers(len(SCENARIOS)))]
    for _ in range(100):
        case = _attempt(rng, scenario)
        if case is not None:
            return case
    raise AssertionError(f"could not build a {scenario} scene for seed {seed}")


def _attempt(rng: np.random.Generator, scenario: str) -> Case | None:
    half = float(rng.uniform(1.6, 2.4))
    rmax = CAM.range_m
    fov = math.radians(CAM.fov_deg)
    if scenario == "behind_wall":  # built against the east wall, then turned to a random wall
        cx = half - float(rng.uniform(0.25, 1.2))
        cy = float(rng.uniform(-half + 0.4, half - 0.4))
        heading = float(rng.uniform(-0.35, 0.35))
    else:
        cx, cy = (float(v) for v in rng.uniform(-half + 0.3, half - 0.3, size=2))
        heading = float(rng.uniform(-math.pi, math.pi))
    placed = [Thing("robot", OWN, cx, cy, heading, "circle", 0.12, ROBOT_RGB)]

    def at(d: float, b: float) -> tuple[float, float]:
        return cx + d * math.cos(heading + b), cy + d * math.sin(heading + b)

    def sign() -> float:
        return float(rng.choice([-1.0, 1.0]))

    theta = float(rng.uniform(0, math.pi / 2))
    target: Thing | None = None
    if scenario != "absent":
        for _ in range(60):
            if scenario == "behind_wall":
                b = float(rng.uniform(-fov / 2 + 0.05, fov / 2 - 0.05))
                x = half + float(rng.uniform(0.25, 0.6))
                d = (x - cx) / math.cos(heading + b)
                cand = Thing("target", 0, x, cy + d * math.sin(heading + b), theta, "box", 0.15, TARGET_RGB)
            else:
                if scenario == "far":
                    d = float(rng.uniform(rmax + 0.05, rmax + 1.0))
                elif scenario in ("decoy_between", "robot_between"):
                    d = float(rng.uniform(1.0, rmax))
                else:
                    d = float(rng.uniform(0.3, rmax))
                if scenario == "outside_fov":
                    b = float(rng.uniform(fov / 2 + 0.35, math.pi)) * sign()
                elif scenario == "open":
                    b = float(rng.uniform(0.0, fov / 2 + 0.3)) * sign()
                else:
                    b = float(rng.uniform(0.0, fov / 2 - 0.05)) * sign()
                cand = Thing("target", 0, *at(d, b), theta, "box", 0.15, TARGET_RGB)
            if _fits(cand, placed, half, inside=scenario != "behind_wall"):
                target = cand
                placed.append(cand)
                break
        if target is None:
            return None

    extras: list[Thing] = []
    if target is not None and scenario in ("decoy_between", "robot_between"):
        # Occluders on the line of sight, partly or wholly hiding the target.
        tb = math.atan2(target.y - cy, target.x - cx) - heading
        td = math.hypot(target.x - cx, target.y - cy)
        for k in range(int(rng.integers(1, 3))):
            x, y = at(float(rng.uniform(0.35, td - 0.4)), tb + float(rng.normal(0.0, 0.06)))
            if scenario == "decoy_between":
                rgb = DECOY_RGBS[int(rng.integers(len(DECOY_RGBS)))]
                extras.append(Thing("decoy", 10 + k, x, y, 0.0, "circle", float(rng.uniform(0.08, 0.15)), rgb))
            else:
                extras.append(Thing("robot", 10 + k, x, y, float(rng.uniform(-3, 3)), "circle", 0.12, ROBOT_RGB))
    # Background decoys (half of them somewhere in front) and robots anywhere.
    for k in range(int(rng.integers(0, 5))):
        if rng.random() < 0.5:
            x, y = at(float(rng.uniform(0.3, rmax + 0.5)), float(rng.uniform(-fov, fov)))
        else:
            x, y = (float(v) for v in rng.uniform(-half, half, size=2))
        rgb = DECOY_RGBS[int(rng.integers(len(DECOY_RGBS)))]
        extras.append(Thing("decoy", k, x, y, 0.0, "circle", float(rng.uniform(0.08, 0.15)), rgb))
    for k in range(int(rng.integers(0, 3))):
        x, y = (float(v) for v in rng.uniform(-half, half, size=2))
        extras.append(Thing("robot", 1 + k, x, y, float(rng.uniform(-3, 3)), "circle", 0.12, ROBOT_RGB))
    for t in extras:
        if _fits(t, placed, half):
            placed.append(t)

    turns = int(rng.integers(4)) if scenario == "behind_wall" else 0
    things = tuple(_rotate(t, turns) for t in placed)
    own = things[0]
    noise = float(rng.choice([0.0, 0.0, 4.0, 8.0]))
    quality = int(rng.choice([80, 80, 60]))
    return Case(scenario, Scene(half, things, GOAL), (own.x, own.y, own.theta), noise, quality)


def view(case: Case, seed: int) -> np.ndarray:
    frame = render_camera(
        case.scene, case.pose, CAM, exclude_robot=OWN, noise=case.noise, rng=np.random.default_rng(seed)
    )
    return decode_frame(encode_frame(frame, quality=case.quality))


# --- the statistics ------------------------------------------------------------------------------------------------


def test_detection_precision_and_recall_on_generated_scenes() -> None:
    tp = fp = fn_eligible = tp_eligible = 0
    decoy_right = decoy_total = 0
    bearing_err: list[float] = []
    distance_rel: list[float] = []
    by_scenario: dict[str, list[int]] = {}
    visible_count = wall_hidden = 0
    for seed in range(N_SCENES):
        case = make_case(seed)
        truth = ground_truth(case.scene, case.pose, CAM)
        frame = view(case, seed)
        blobs = detect(frame, CAM)
        said = classify(blobs)
        visible = truth is not None and truth.visible_columns > 0
        eligible = truth is not None and truth.visible_columns >= MIN_VISIBLE_COLUMNS and truth.visible_area >= MIN_AREA
        visible_count += visible
        stats = by_scenario.setdefault(case.scenario, [0, 0, 0])  # scenes, target visible, said "target"
        stats[0] += 1
        stats[1] += visible
        stats[2] += said == "target"
        if said == "target":
            if visible:
                tp += 1
            else:
                fp += 1
        if eligible:
            if said == "target":
                tp_eligible += 1
            else:
                fn_eligible += 1
        if case.scenario == "behind_wall":
            # Would the target be seen without the walls?  Then the wall is what hides it.
            unwalled = ground_truth(replace(case.scene, half=100.0), case.pose, CAM)
            wall_hidden += unwalled is not None and unwalled.visible_columns >= MIN_VISIBLE_COLUMNS
        if not visible:
            decoy_total += 1
            has_decoy_blob = any(b.label == "decoy" for b in blobs)
            decoy_right += said == ("decoy" if has_decoy_blob else "none")
        if truth is not None and truth.fully_visible and said == "target":
            blob = sees_target(frame, CAM)
            assert blob is not None
            bearing_err.append(abs(math.degrees(wrap_angle(blob.bearing - truth.bearing))))
            distance_rel.append(abs(blob.distance_m - truth.distance) / truth.distance)

    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp_eligible / (tp_eligible + fn_eligible)
    med_bearing = float(np.median(bearing_err))
    med_distance = float(np.median(distance_rel))
    print(f"\n{N_SCENES} scenes, target visible in {visible_count}; per scenario (scenes, visible, said target):")
    for name, (n, v, s) in sorted(by_scenario.items()):
        print(f"  {name:14s} {n:4d} {v:4d} {s:4d}")
    print(f"precision {precision:.3f} ({tp} TP, {fp} FP)")
    print(
        f"recall {recall:.3f} over {tp_eligible + fn_eligible} targets >= {MIN_AREA} px and {MIN_VISIBLE_COLUMNS} cols"
    )
    print(f"no visible target: said decoy/none correctly in {decoy_right}/{decoy_total}")
    print(
        f"bearing error over {len(bearing_err)} fully visible targets: median {med_bearing:.2f} deg, "
        f"90th pct {np.percentile(bearing_err, 90):.2f} deg"
    )
    print(
        f"distance relative error: median {100 * med_distance:.1f} %, "
        f"90th pct {100 * np.percentile(distance_rel, 90):.1f} %"
    )
    print(f"behind a wall: {wall_hidden}/{by_scenario['behind_wall'][0]} targets in range and view, hidden by the wall")
    assert wall_hidden >= 15
    assert tp_eligible + fn_eligible >= 80, "too few visible targets to measure recall"
    assert tp + fp > 0
    assert precision >= MIN_PRECISION
    assert recall >= MIN_RECALL
    assert len(bearing_err) >= 25
    assert med_bearing < MAX_MEDIAN_BEARING_ERROR_DEG
    assert med_distance < MAX_MEDIAN_DISTANCE_REL_ERROR
    assert decoy_right / decoy_total >= 0.95


def test_scene_generator_is_seeded_and_covers_every_scenario() -> None:
    assert make_case(7) == make_case(7)
    assert {make_case(s).scenario for s in range(N_SCENES)} == set(SCENARIOS)


def test_ground_truth_sees_a_target_straight_ahead_and_not_one_behind_a_decoy() -> None:
    target = Thing("target", 0, 1.0, 0.0, 0.0, "box", 0.15, TARGET_RGB)
    clear = ground_truth(Scene(2.0, (target,), GOAL), (0.0, 0.0, 0.0), CAM)
    assert clear is not None
    assert clear.fully_visible
    assert clear.visible_columns > 10
    wall = Thing("decoy", 0, 0.5, 0.0, 0.0, "circle", 0.14, DECOY_RGBS[0])
    hidden = ground_truth(Scene(2.0, (target, wall), GOAL), (0.0, 0.0, 0.0), CAM)
    assert hidden is not None
    assert hidden.visible_columns == 0


# --- unit tests ----------------------------------------------------------------------------------------------------


def _scene(*things: Thing) -> Scene:
    return Scene(2.0, things, GOAL)


def _target(x: float, y: float, theta: float = 0.0) -> Thing:
    return Thing("target", 0, x, y, theta, "box", 0.15, TARGET_RGB)


def _decoy(i: int, x: float, y: float, r: float = 0.12) -> Thing:
    return Thing("decoy", i, x, y, 0.0, "circle", r, DECOY_RGBS[i % 3])


def _jpeg(scene: Scene, pose: Pose = (0.0, 0.0, 0.0)) -> np.ndarray:
    return decode_frame(encode_frame(render_camera(scene, pose, CAM)))


def test_empty_frame_is_none() -> None:
    frame = _jpeg(_scene())
    assert detect(frame, CAM) == []
    assert classify(detect(frame, CAM)) == "none"
    assert sees_target(frame, CAM) is None


def test_decoys_only_is_decoy_with_their_colours() -> None:
    frame = _jpeg(_scene(_decoy(0, 1.0, 0.3), _decoy(1, 1.2, -0.2), _decoy(2, 0.8, 0.0)))
    blobs = detect(frame, CAM)
    assert classify(blobs) == "decoy"
    assert {b.colour for b in blobs} == {"blue", "green", "yellow"}
    assert all(b.label == "decoy" for b in blobs)


def test_target_among_decoys_is_target_with_bearing_and_distance() -> None:
    for bearing_deg in (-20.0, -8.0, 0.0, 12.0, 24.0):
        b = math.radians(bearing_deg)
        scene = _scene(_target(1.2 * math.cos(b), 1.2 * math.sin(b)), _decoy(0, 0.6, -0.45), _decoy(1, 1.5, 0.9))
        frame = _jpeg(scene)
        assert classify(detect(frame, CAM)) == "target"
        blob = sees_target(frame, CAM)
        assert blob is not None
        assert blob.label == "target"
        assert blob.colour == "red"
        assert abs(math.degrees(blob.bearing) - bearing_deg) < 1.5
        assert blob.distance_m == pytest.approx(1.2, rel=0.12)


def test_distance_estimate_tracks_range() -> None:
    estimates = []
    for d in (0.35, 0.6, 1.0, 1.5, 2.0, 2.4):
        blob = sees_target(_jpeg(Scene(3.0, (_target(d, 0.0),), GOAL)), CAM)
        assert blob is not None
        estimates.append(blob.distance_m)
        assert blob.distance_m == pytest.approx(d, rel=0.15), d
    assert estimates == sorted(estimates)


def test_red_wraps_around_hue_zero() -> None:
    # A magenta-leaning red (hue just below 180 in OpenCV's scale) and an orange-leaning one (just above 0).
    for rgb in ((215, 25, 60), (220, 45, 25)):
        frame = np.full((CAM.height, CAM.width, 3), 110, np.uint8)
        frame[50:70, 60:90] = rgb
        blobs = detect(decode_frame(encode_frame(frame)), CAM)
        assert [b.colour for b in blobs] == ["red"], rgb
        assert classify(blobs) == "target"


def test_specks_and_slivers_are_not_targets() -> None:
    frame = np.full((CAM.height, CAM.width, 3), 110, np.uint8)
    frame[30:32, 10:60] = TARGET_RGB  # a 2-row streak: morphology removes it
    frame[80:83, 100:103] = TARGET_RGB  # a speck
    assert classify(detect(frame, CAM)) == "none"
    hollow = Blob("target", "red", 0.0, 40, 20, 150, 80.0, 1.0)  # fills under a fifth of its box
    assert not is_plausible_target(hollow)
    assert is_plausible_target(replace(hollow, area=700))
    assert not is_plausible_target(replace(hollow, apparent_width=100, apparent_height=10, area=1000))  # a streak
    assert is_plausible_target(replace(hollow, apparent_width=4, apparent_height=40, area=150))  # a clipped sliver
    assert not is_plausible_target(replace(hollow, label="decoy", colour="blue", area=700))


def test_floor_goal_walls_and_robots_are_ignored() -> None:
    robots = tuple(Thing("robot", i, 0.6 + 0.4 * i, 0.3 * (i - 1), 0.0, "circle", 0.12, ROBOT_RGB) for i in range(3))
    frame = _jpeg(_scene(*robots), pose=(0.0, 0.0, math.pi / 4))  # looking at the goal zone and a corner
    assert detect(frame, CAM) == []


def test_detect_rejects_a_wrong_frame() -> None:
    with pytest.raises(ValueError):
        detect(np.zeros((CAM.height, CAM.width), np.uint8), CAM)
    with pytest.raises(ValueError):
        detect(np.zeros((60, 80, 3), np.uint8), CAM)


def test_blobs_are_largest_first_and_sees_target_picks_the_largest_red() -> None:
    frame = np.full((CAM.height, CAM.width, 3), 110, np.uint8)
    frame[50:60, 10:30] = TARGET_RGB
    frame[40:70, 100:140] = TARGET_RGB
    frame[45:60, 60:80] = DECOY_RGBS[0]
    blobs = detect(frame, CAM)
    assert [b.area for b in blobs] == sorted((b.area for b in blobs), reverse=True)
    best = sees_target(frame, CAM)
    assert best is not None
    assert 100 <= best.column <= 140
    assert best.bearing < 0
