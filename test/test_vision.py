"""Target detection and feature geometry (core.vision) on images from core.camera_render."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.core import camera_render as cr
from swarm_tracking.core import vision
from swarm_tracking.core.appearance import (
    CEILING_RGB,
    FLOOR_RGB,
    ROBOT_RGB,
    ROBOT_TOP_RGB,
    TARGET_APPEARANCES,
    WALL_RGB,
)
from swarm_tracking.core.camera import CameraIntrinsics, PinholeCamera
from swarm_tracking.core.geometry import world_to_body
from swarm_tracking.core.scene import Scene

CAM = PinholeCamera()
RADIUS, HEIGHT, BALL = 0.185, 0.21, 0.15
ARENA = (8.0, 8.0, 0.5)
NAMES = list(TARGET_APPEARANCES)


def render(robots, targets, names, rng, noise=2.0, viewer=0):
    robots = np.asarray(robots, float).reshape(-1, 3)
    targets = np.asarray(targets, float).reshape(-1, 2)
    colours = [TARGET_APPEARANCES[n][1] for n in names]
    scene = Scene(robots[:, :2], robots[:, 2], RADIUS, HEIGHT, targets, np.full(len(targets), BALL), colours, ARENA)
    return cr.render_view(CAM, scene, viewer, rng, pixel_noise_std=noise)


def truth(robot, target_xy):
    """Projected ball centre about the principal point and fx R / Z, for the robot at (x, y, theta)."""
    p = world_to_body([[target_xy[0], target_xy[1], BALL]], robot[:2], robot[2])
    u, v, z = CAM.project(p)
    return u[0] - CAM.cx, v[0] - CAM.cy, CAM.fx * BALL / z[0]


def place(robot, distance, bearing):
    """World point at distance / bearing from the robot's camera."""
    x, y, theta = robot
    cam = np.array([x, y]) + CAM.mount_x * np.array([math.cos(theta), math.sin(theta)])
    return cam + distance * np.array([math.cos(theta + bearing), math.sin(theta + bearing)])


def test_colour_classes_from_the_appearance_table():
    classes = vision.colour_classes()
    for name, (class_id, rgb) in TARGET_APPEARANCES.items():
        h, s, v = cv2.cvtColor(np.array([[rgb]], np.uint8), cv2.COLOR_RGB2HSV)[0, 0]
        assert s >= classes.saturation_min and v >= classes.value_min
        assert classes.class_ids[classes.hue_lut[h]] == class_id, name
    # Scenery stays below the saturation threshold even with +-3 sigma of 2-level noise per channel.
    rng = np.random.default_rng(0)
    for rgb in (FLOOR_RGB, CEILING_RGB, WALL_RGB, ROBOT_RGB, ROBOT_TOP_RGB):
        noisy = np.clip(np.asarray(rgb) + rng.integers(-6, 7, (500, 3)), 0, 255).astype(np.uint8)[None]
        assert cv2.cvtColor(noisy, cv2.COLOR_RGB2HSV)[0, :, 1].max() < classes.saturation_min
    # HSV value = brightest channel: robots are darker than value_dark, floor, walls and ceiling brighter.
    assert max(ROBOT_RGB + ROBOT_TOP_RGB) < classes.value_dark < min(max(FLOOR_RGB), max(WALL_RGB), max(CEILING_RGB))


def test_fully_visible_targets_at_random_poses():
    rng = np.random.default_rng(1234)
    checked = 0
    for trial in range(150):
        robot = (rng.uniform(1, 7), rng.uniform(1, 7), rng.uniform(-math.pi, math.pi))
        target = place(robot, rng.uniform(0.5, 5.5), rng.uniform(-0.7, 0.7))
        if not (0.2 < target[0] < 7.8 and 0.2 < target[1] < 7.8):
            continue
        name = NAMES[trial % len(NAMES)]
        detections = vision.detect_targets(render([robot], [target], [name], rng), CAM)
        assert len(detections) == 1
        d = detections[0]
        assert d.class_id == TARGET_APPEARANCES[name][0]
        if d.touches_border:
            continue
        u, v, radius = truth(robot, target)
        assert math.hypot(d.u - u, d.v - v) < 0.5
        assert d.radius == pytest.approx(radius, rel=0.10)
        assert d.fit == vision.FIT_OUTLINE and not d.occluded
        checked += 1
    assert checked > 60


def test_ball_cut_by_the_image_border_is_still_fitted():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(80):
        robot = (4.0, 4.0, rng.uniform(-math.pi, math.pi))
        target = place(robot, rng.uniform(0.6, 3.0), rng.choice([-1, 1]) * rng.uniform(0.74, 0.78))
        u, v, radius = truth(robot, target)
        detections = vision.detect_targets(render([robot], [target], ["green"], rng), CAM)
        assert len(detections) == 1
        d = detections[0]
        assert d.touches_border
        if d.area < 0.3 * math.pi * radius**2:
            continue  # too little left for a fit (reported as FIT_MOMENTS)
        assert d.fit == vision.FIT_OUTLINE
        assert math.hypot(d.u - u, d.v - v) < 1.0
        assert d.radius == pytest.approx(radius, rel=0.10)
        checked += 1
    assert checked > 30


def test_ball_partly_hidden_by_a_robot():
    rng = np.random.default_rng(3)
    viewer = (2.0, 4.0, 0.0)
    target = (5.0, 4.1)
    u, v, radius = truth(viewer, target)
    image = render([viewer, (3.5, 4.05, 0.0)], [target], ["red"], rng)
    (d,) = vision.detect_targets(image, CAM)
    assert d.occluded and d.area < 0.8 * math.pi * radius**2  # its lower part is hidden
    assert math.hypot(d.u - u, d.v - v) < 0.75
    assert d.radius == pytest.approx(radius, rel=0.10)


def test_two_colours_and_two_balls_of_one_colour():
    rng = np.random.default_rng(5)
    robot = (1.5, 4.0, 0.0)
    targets = [place(robot, 3.0, 0.3), place(robot, 2.0, -0.25), place(robot, 4.0, -0.05)]
    names = ["blue", "yellow", "blue"]
    detections = vision.detect_targets(render([robot], targets, names, rng), CAM)
    assert sorted(d.class_id for d in detections) == sorted(TARGET_APPEARANCES[n][0] for n in names)
    for target, name in zip(targets, names):
        u, v, radius = truth(robot, target)
        match = [
            d for d in detections if d.class_id == TARGET_APPEARANCES[name][0] and math.hypot(d.u - u, d.v - v) < 0.5
        ]
        assert len(match) == 1 and match[0].radius == pytest.approx(radius, rel=0.1)
    table = vision.detections_to_array(detections)
    assert table.dtype == vision.DETECTION_DTYPE and len(table) == 3
    assert np.allclose(table["u"], [d.u for d in detections])


def test_nothing_found_among_robots_and_walls():
    rng = np.random.default_rng(9)
    for _ in range(20):
        robots = np.column_stack([rng.uniform(0.5, 7.5, (8, 2)), rng.uniform(-math.pi, math.pi, 8)])
        image = render(robots, np.zeros((0, 2)), [], rng, noise=3.0)
        assert vision.detect_targets(image, CAM) == []


def test_small_blobs_are_ignored():
    image = np.full((CAM.height, CAM.width, 3), FLOOR_RGB, np.uint8)
    image[10:12, 20:22] = TARGET_APPEARANCES["red"][1]  # 4 px
    image[50:58, 90:98] = TARGET_APPEARANCES["red"][1]  # 64 px
    detections = vision.detect_targets(image, CAM, min_area_px=6)
    assert len(detections) == 1 and detections[0].area == 64


def test_intrinsics_from_camera_info_give_the_same_detections():
    rng = np.random.default_rng(2)
    robot = (2.0, 3.0, 0.4)
    image = render([robot], [place(robot, 2.0, 0.2)], ["magenta"], rng)
    from_info = CameraIntrinsics.from_camera_info(CAM.K)
    assert vision.detect_targets(image, from_info) == vision.detect_targets(image, CAM)


@given(distance=st.floats(0.4, 6.0), bearing=st.floats(-0.75, 0.75))
def test_bearing_and_range_round_trip(distance, bearing):
    robot = (1.0, 4.0, 0.0)
    target = place(robot, distance, bearing)
    u, v, radius = truth(robot, target)
    assert vision.bearing_from_feature(u, CAM) == pytest.approx(bearing, abs=1e-9)
    depth = distance * math.cos(bearing)  # along the optical axis
    assert vision.range_from_radius(radius, BALL, CAM) == pytest.approx(depth)
    centre = vision.target_position_from_feature(u, v, radius, BALL, CAM)
    want = world_to_body([[target[0], target[1], BALL]], robot[:2], robot[2])[0]
    assert np.allclose(centre, want)


def test_detected_feature_gives_the_ball_position():
    rng = np.random.default_rng(4)
    robot = (2.0, 2.0, 0.7)
    target = place(robot, 1.8, 0.35)
    (d,) = vision.detect_targets(render([robot], [target], ["cyan"], rng), CAM)
    centre = vision.target_position_from_feature(d.u, d.v, d.radius, BALL, CAM)
    want = world_to_body([[target[0], target[1], BALL]], robot[:2], robot[2])[0]
    assert np.linalg.norm(centre - want) < 0.05
    assert vision.bearing_from_feature(d.u, CAM) == pytest.approx(0.35, abs=0.01)


@given(st.integers(0, 2**32 - 1), st.integers(0, 255), st.integers(0, 255))
def test_label_map_matches_the_numpy_form(seed, saturation_min, value_min):
    """The OpenCV form of the per-pixel class map (speed, issue 9) against the plain numpy masks."""
    rng = np.random.default_rng(seed)
    hsv = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    hsv[..., 0] %= 180
    base = vision.colour_classes()
    classes = vision.ColourClasses(base.class_ids, base.hues, base.hue_lut, saturation_min, value_min, base.value_dark)
    expected = classes.hue_lut[hsv[..., 0]]
    expected[(hsv[..., 1] < saturation_min) | (hsv[..., 2] < value_min)] = 255
    label, val = vision.label_map(hsv, classes)
    assert np.array_equal(label, expected) and np.array_equal(val, hsv[..., 2])


def test_detections_do_not_depend_on_opencv_threads_and_the_setting_is_restored():
    rng = np.random.default_rng(3)
    robot = (4.0, 4.0, 0.3)
    targets = [place(robot, 1.5, 0.2), place(robot, 2.5, -0.3)]
    image = render([robot, (5.2, 4.8, 0.0)], targets, NAMES[:2], rng)
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        single = vision.detect_targets(image, CAM)  # opencv_threads=1, the default
        assert cv2.getNumThreads() == 2
        pooled = vision.detect_targets(image, CAM, opencv_threads=None)
        assert single == pooled and len(single) > 0
    finally:
        cv2.setNumThreads(before)
