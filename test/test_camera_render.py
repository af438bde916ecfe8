"""Pinhole camera and arena renderer (core.camera_render)."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.core import camera_render as cr
from swarm_tracking.core.appearance import (
    CEILING_RGB,
    FLOOR_RGB,
    ROBOT_RGB,
    ROBOT_TOP_RGB,
    WALL_RGB,
    appearance_rgb,
)
from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.core.geometry import world_to_body
from swarm_tracking.core.scene import Scene

CONFIG = Path(__file__).resolve().parents[1] / "config" / "default.yaml"
CAM = PinholeCamera()
RADIUS, HEIGHT = 0.185, 0.21
ARENA = (8.0, 8.0, 0.5)
RED, BLUE = appearance_rgb("red"), appearance_rgb("blue")


def view(
    robots, targets=(), target_radius=0.15, colours=None, viewer=0, camera=CAM, noise=0.0, rng=None, height=HEIGHT, **kw
):
    """Render robot ``viewer``'s image; robots are (x, y, theta), targets (x, y)."""
    robots = np.asarray(robots, float).reshape(-1, 3)
    targets = np.asarray(targets, float).reshape(-1, 2)
    colours = colours or [RED] * len(targets)
    scene = Scene(
        robots[:, :2], robots[:, 2], RADIUS, height, targets, np.full(len(targets), target_radius), colours, ARENA
    )
    return cr.render_view(camera, scene, viewer, rng or np.random.default_rng(0), pixel_noise_std=noise, **kw)


def colour_mask(image, rgb):
    return np.all(image == np.asarray(rgb, np.uint8), axis=-1)


def projected(robot, target_xy, target_radius=0.15):
    """(u, v, Z) of a ball centre in the image of the robot at (x, y, theta)."""
    p = world_to_body([[target_xy[0], target_xy[1], target_radius]], robot[:2], robot[2])
    u, v, z = CAM.project(p)
    return u[0], v[0], z[0]


def test_intrinsics_and_camera_info():
    config = yaml.safe_load(CONFIG.read_text())["camera"]
    cam = PinholeCamera.from_config(config)
    assert (cam.width, cam.height) == (config["width"], config["height"])
    assert cam.mount_x == config["mount_x"] and cam.mount_z == config["mount_z"]
    assert cam.max_range == config["max_range"]
    assert cam.fx == pytest.approx(80.0, rel=1e-4) and cam.fy == cam.fx  # 160 px over 90 deg
    assert (cam.cx, cam.cy) == (80.0, 60.0)
    assert cam.K == (cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0)
    assert len(cam.P) == 12 and cam.P[3] == 0.0 and cam.P[10] == 1.0
    assert len(cam.D) == 5 and len(cam.R) == 9


def test_project_conventions():
    ahead = [[2.0, 0.0, CAM.mount_z]]  # on the optical axis
    u, v, z = CAM.project(ahead)
    assert (u[0], v[0]) == pytest.approx((CAM.cx, CAM.cy)) and z[0] == pytest.approx(2.0 - CAM.mount_x)
    u, v, _ = CAM.project([[2.0, 0.5, CAM.mount_z + 0.2]])  # left and up
    assert u[0] < CAM.cx and v[0] < CAM.cy
    u, v, z = CAM.project([[-1.0, 0.0, 0.0]])  # behind
    assert z[0] < 0 and math.isnan(u[0]) and math.isnan(v[0])
    # Depth fx X / Z: a point 1 m ahead of the camera and 0.1 m to the right is 8 px right.
    u, _, _ = CAM.project([[CAM.mount_x + 1.0, -0.1, CAM.mount_z]])
    assert u[0] == pytest.approx(CAM.cx + 0.1 * CAM.fx)


def test_background_walls_and_no_own_body():
    image = view([(4.0, 4.0, 0.0)])
    assert image.shape == (CAM.height, CAM.width, 3) and image.dtype == np.uint8
    assert tuple(image[0, 0]) == CEILING_RGB and tuple(image[-1, 0]) == FLOOR_RGB
    # The wall x = 8 is 3.85 m ahead: the horizon row shows it across the whole image.
    assert colour_mask(image, WALL_RGB)[int(CAM.cy)].all()
    assert not colour_mask(image, ROBOT_RGB).any() and not colour_mask(image, ROBOT_TOP_RGB).any()
    # Wall height: its top edge is (0.5 - 0.3) m above the camera at 3.85 m depth.
    top_row = CAM.cy - CAM.fy * (ARENA[2] - CAM.mount_z) / (8.0 - 4.0 - CAM.mount_x)
    column = colour_mask(image, WALL_RGB)[:, int(CAM.cx)]
    assert np.flatnonzero(column)[0] == pytest.approx(top_row, abs=1.0)


def test_walls_beyond_max_range_are_not_drawn():
    image = view([(4.0, 4.0, 0.0)], camera=PinholeCamera(max_range=3.0))
    assert not colour_mask(image, WALL_RGB)[int(CAM.cy), int(CAM.cx)]
    # The same through the render_view override used by world_sim.
    image = view([(4.0, 4.0, 0.0)], max_range=3.0)
    assert not colour_mask(image, WALL_RGB)[int(CAM.cy), int(CAM.cx)]


def test_target_straight_ahead_projects_to_the_centre_column():
    robot = (2.0, 4.0, 0.0)
    target = (4.0, 4.0)
    image = view([robot], [target])
    mask = colour_mask(image, RED)
    rows, cols = np.nonzero(mask)
    u, v, z = projected(robot, target)
    assert u == pytest.approx(CAM.cx)
    assert v > CAM.cy  # ball centre below the camera
    assert mask[int(round(v)), int(round(u))]
    assert cols.mean() == pytest.approx(CAM.cx, abs=0.05)  # symmetric about the pixel column u = cx
    # Apparent size: on the axis the ball's image is a disc of radius f tan(asin(R / D)) ~ fx R / Z.
    assert math.sqrt(mask.sum() / math.pi) == pytest.approx(CAM.fx * 0.15 / z, rel=0.03)


def test_target_on_the_left_appears_left_of_centre():
    robot = (2.0, 4.0, 0.0)
    image = view([robot], [(4.0, 4.8)])
    cols = np.nonzero(colour_mask(image, RED))[1]
    assert cols.size and cols.mean() < CAM.cx
    image = view([robot], [(4.0, 3.2)])
    assert np.nonzero(colour_mask(image, RED))[1].mean() > CAM.cx


def test_robot_between_camera_and_target_hides_it():
    viewer, target = (2.0, 4.0, 0.0), (5.0, 4.0)
    blocker = (3.0, 4.0, 1.0)
    visible = colour_mask(view([viewer], [target]), RED).sum()
    # A robot taller than the camera hides the ball completely, whatever the input order.
    for robots, viewer_index in (([viewer, blocker], 0), ([blocker, viewer], 1)):
        hidden = view(robots, [target], viewer=viewer_index, height=0.5)
        assert not colour_mask(hidden, RED).any()
        assert colour_mask(hidden, ROBOT_RGB).any()
    # The scenario's robots (0.21 m) are lower than the camera (0.30 m): the camera looks over them,
    # so the ball's top still shows above the robot's lid and its lower part is hidden.
    partly = view([viewer, blocker], [target])
    red = colour_mask(partly, RED)
    assert 0 < red.sum() < visible
    lid_rows = np.nonzero(colour_mask(partly, ROBOT_TOP_RGB)[:, int(CAM.cx)])[0]
    assert np.nonzero(red[:, int(CAM.cx)])[0].max() < lid_rows.min()
    # A target in front of a robot covers it (again whatever the input order).
    for robots, viewer_index in (([viewer, (5.0, 4.6, 0.0)], 0), ([(5.0, 4.6, 0.0), viewer], 1)):
        robot_only = colour_mask(view(robots, viewer=viewer_index), ROBOT_RGB)
        in_front = view(robots, [(3.0, 4.0)], viewer=viewer_index)
        assert (robot_only & colour_mask(in_front, RED)).any()
        assert colour_mask(in_front, ROBOT_RGB).any()


def test_objects_behind_the_camera_or_outside_the_fov_are_not_drawn():
    empty = view([(4.0, 4.0, 0.0)])
    behind = view([(4.0, 4.0, 0.0), (3.0, 4.0, 0.0)], [(2.5, 4.2)])
    assert np.array_equal(behind, empty)
    beside = view([(4.0, 4.0, 0.0), (4.0, 5.5, 0.0)], [(4.3, 2.5)])  # 90 deg off the axis
    assert np.array_equal(beside, empty)
    far = view([(1.0, 4.0, 0.0)], [(7.5, 4.0)], camera=PinholeCamera(max_range=5.0))  # 6.35 m deep
    assert not colour_mask(far, RED).any()


def test_neighbour_touching_the_viewer_is_clipped_not_crashing():
    # A robot pressed against the viewer's front-left: parts of it lie behind the near plane.
    image = view([(4.0, 4.0, 0.0), (4.2, 4.3, 0.0)])
    assert colour_mask(image, ROBOT_RGB).any()


@given(x=st.floats(0.8, 5.0), y=st.floats(-2.0, 2.0), colour=st.sampled_from(["red", "green", "blue", "yellow"]))
def test_ball_centre_pixel_is_painted(x, y, colour):
    robot = (1.0, 4.0, 0.0)
    target = (robot[0] + CAM.mount_x + x, robot[1] + y)
    u, v, z = projected(robot, target)
    if not (0 <= round(u) < CAM.width):
        return
    image = view([robot], [target], colours=[appearance_rgb(colour)])
    assert colour_mask(image, appearance_rgb(colour))[int(round(v)), int(round(u))]


def test_pixel_noise_statistics_and_reproducibility():
    robots = [(2.0, 4.0, 0.0), (3.5, 4.3, 0.0)]
    clean = view(robots, [(4.5, 3.8)]).astype(float)
    a = view(robots, [(4.5, 3.8)], noise=2.0, rng=np.random.default_rng(7))
    b = view(robots, [(4.5, 3.8)], noise=2.0, rng=np.random.default_rng(7))
    assert np.array_equal(a, b)
    diff = a.astype(float) - clean
    assert abs(diff.mean()) < 0.05
    assert diff.std() == pytest.approx(math.sqrt(4.0 + 1.0 / 12.0), rel=0.03)  # N(0, 2) rounded


def test_render_views_matches_render_view():
    rng = np.random.default_rng(2)
    robots = np.column_stack([rng.uniform(1, 7, (6, 2)), rng.uniform(-3, 3, 6)])
    targets = np.array([[4.0, 4.0], [2.0, 6.0]])
    scene = Scene(robots[:, :2], robots[:, 2], RADIUS, HEIGHT, targets, [0.15, 0.15], [RED, BLUE], ARENA)
    images = cr.render_views(
        CAM,
        scene,
        np.random.default_rng(0),
    )
    assert len(images) == 6
    for i, image in enumerate(images):
        assert np.array_equal(image, view(robots, targets, colours=[RED, BLUE], viewer=i))
    some = cr.render_views(
        CAM,
        scene,
        np.random.default_rng(0),
        viewers=[3],
    )
    assert len(some) == 1 and np.array_equal(some[0], images[3])
    # With noise: view by view from the same rng state.
    noisy = cr.render_views(
        CAM,
        scene,
        np.random.default_rng(5),
        pixel_noise_std=2.0,
        viewers=[2],
    )
    assert np.array_equal(
        noisy[0], view(robots, targets, colours=[RED, BLUE], viewer=2, noise=2.0, rng=np.random.default_rng(5))
    )


def test_uint16_draws_are_the_integers_stream():
    """The fast noise draws (issue 9) are rng.integers' numbers, and leave the generator where
    integers leaves it: interleaved with other draws, odd sizes and a buffered 32-bit half."""
    fast, slow = np.random.default_rng(7), np.random.default_rng(7)
    for shape in [(120, 160, 3), (4,), (2, 3), (120, 160, 3), (5,), (8,), (120, 160, 3)]:
        a = cr._uint16_draws(fast, shape)
        b = slow.integers(0, 65536, size=shape, dtype=np.uint16)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
        assert fast.random() == slow.random()
        assert np.array_equal(fast.integers(0, 2**32, size=3, dtype=np.uint32), slow.integers(0, 2**32, 3, np.uint32))
    assert fast.normal() == slow.normal()


def test_wall_clip_in_floats_matches_the_array_clip():
    """_clip_depth / _fixed_point_list (the walls' Python-float path, issue 9) give _clip_polygon's
    and _fixed_point's vertices bit for bit, on random quads across the near and far planes."""
    camera = CAM
    rng = np.random.default_rng(3)
    for _ in range(300):
        quad = rng.uniform([-5, -1, -2], [5, 1, 6], (4, 3))
        for limit, above in [(camera.near, True), (camera.max_range, False)]:
            ref = cr._clip_polygon(quad, 2, limit, keep_above=above)
            got = cr._clip_depth(quad.tolist(), limit, keep_above=above)
            assert np.array_equal(np.asarray(got).reshape(-1, 3), ref.reshape(-1, 3))
        poly = cr._clip_polygon(quad, 2, camera.near, keep_above=True)
        if len(poly):
            assert np.array_equal(cr._fixed_point_list(camera, poly.tolist()), cr._fixed_point(camera, poly))


def test_batched_cylinders_match_one_by_one():
    """_cylinder_vertices + _fill_cylinder (all of a view's robots at once, issue 9) paint what
    _draw_cylinder paints, pixel for pixel; rings across the near plane are left to it (None)."""
    rng = np.random.default_rng(11)
    x, z = rng.uniform(-3, 3, 200), rng.uniform(-0.3, 4.0, 200)
    radius = np.full(200, RADIUS)
    batch = cr._cylinder_vertices(CAM, x, z, radius, HEIGHT)
    assert any(p is None for p in batch) and any(p is not None for p in batch)
    for i, pts in enumerate(batch):
        a = np.zeros((CAM.height, CAM.width, 3), np.uint8)
        b = a.copy()
        cr._draw_cylinder(a, CAM, (x[i], z[i]), radius[i], HEIGHT, True)
        if pts is None:
            assert np.any((z[i] + radius[i] * cr._RING.imag) < CAM.near)
            continue
        cr._fill_cylinder(b, pts, True)
        assert np.array_equal(a, b)
