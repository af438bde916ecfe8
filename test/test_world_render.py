"""The camera renderer's bookkeeping of the viewer (issue 9: the bodies of a scene are listed once
for every view, the viewer kept in the list but never drawn): a view does not depend on where the
viewer or the others stand in the scene's robot list, and it equals render_view's."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core import camera_render as cr
from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.scene import Scene

SCENARIO = load_scenario("default")
CAMERA = PinholeCamera.from_config(SCENARIO.camera.to_dict())
RGB = [(220, 30, 30), (30, 200, 40), (30, 60, 220)]


def random_scene(rng: np.random.Generator, robots: int, targets: int, side: float) -> Scene:
    return Scene(
        rng.uniform(0.3, side - 0.3, (robots, 2)),
        rng.uniform(-np.pi, np.pi, robots),
        SCENARIO.robot.radius,
        SCENARIO.robot.height,
        rng.uniform(0.3, side - 0.3, (targets, 2)),
        rng.uniform(0.08, 0.2, targets),
        [RGB[k % len(RGB)] for k in range(targets)],
        (side, side, SCENARIO.arena.wall_height),
    )


def reordered(scene: Scene, order: np.ndarray) -> Scene:
    return Scene(
        scene.robot_xy[order],
        scene.robot_theta[order],
        scene.robot_radius,
        scene.robot_height,
        scene.target_xy,
        scene.target_radius,
        scene.target_rgb,
        scene.arena,
    )


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    robots=st.integers(1, 14),
    targets=st.integers(0, 3),
    side=st.floats(2.0, 8.0),
)
def test_a_view_does_not_depend_on_the_order_of_the_robots(seed, robots, targets, side):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng, robots, targets, side)
    views = cr.render_views(CAMERA, scene, rng)  # noise-free
    order = rng.permutation(robots)
    shuffled = cr.render_views(CAMERA, reordered(scene, order), rng)
    drew_robot = False
    for new_index, old_index in enumerate(order):
        # distances between random centres never tie, so the painter's order is the same
        np.testing.assert_array_equal(shuffled[new_index], views[old_index])
        assert np.array_equal(views[old_index], cr.render_view(CAMERA, scene, int(old_index), rng))
        drew_robot |= bool((views[old_index] == cr.ROBOT_RGB).all(axis=-1).any())
    if robots >= 8 and side <= 4.0:
        assert drew_robot  # crowded: some camera sees another robot, the case the bookkeeping is for


def test_a_viewer_outside_the_scene_is_an_error():
    scene = random_scene(np.random.default_rng(1), 3, 1, 6.0)
    for viewer in (3, -1):
        with pytest.raises(IndexError, match=f"viewer {viewer} of a scene with 3 robots"):
            cr.render_view(CAMERA, scene, viewer, np.random.default_rng(0))
