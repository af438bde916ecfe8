"""world_sim's /world/markers: arena, robots (with heading, label) and targets as a MarkerArray
for Foxglove/RViz, frame ``world`` (docs/architecture.md §6)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from swarm_tracking.ros import convert


def world_markers(
    stamp,
    arena_size: tuple[float, float],
    poses: np.ndarray,
    robot_radius: float,
    robot_height: float,
    names: Sequence[str],
    target_xy: np.ndarray,
    target_radius: Sequence[float],
    target_rgb: Sequence[Sequence[int]],
) -> MarkerArray:
    """The scene at ``stamp``: ``poses`` (N, 3) x, y, yaw; ``target_xy`` (M, 2); ``target_rgb`` 0-255."""
    out = MarkerArray()
    width, height = arena_size
    radius, robot_h = robot_radius, robot_height

    def marker(ns: str, ident: int, kind: int) -> Marker:
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, "world"
        m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.color.a = 1.0
        return m

    walls = marker("arena", 0, Marker.LINE_STRIP)
    walls.scale.x = 0.05
    walls.color.r = walls.color.g = walls.color.b = 0.7
    walls.points = [Point(x=x, y=y, z=0.0) for x, y in ((0, 0), (width, 0), (width, height), (0, height), (0, 0))]
    out.markers.append(walls)
    for i, (x, y, yaw) in enumerate(poses):
        body = marker("robots", i, Marker.CYLINDER)
        body.pose.position.x, body.pose.position.y, body.pose.position.z = float(x), float(y), robot_h / 2
        body.scale.x = body.scale.y = 2 * radius
        body.scale.z = robot_h
        body.color.r, body.color.g, body.color.b = 0.25, 0.25, 0.3
        arrow = marker("headings", i, Marker.ARROW)
        arrow.pose.position.x, arrow.pose.position.y, arrow.pose.position.z = float(x), float(y), robot_h + 0.02
        qx, qy, qz, qw = convert.yaw_quaternion(float(yaw))
        arrow.pose.orientation.x, arrow.pose.orientation.y, arrow.pose.orientation.z, arrow.pose.orientation.w = (
            qx,
            qy,
            qz,
            qw,
        )
        arrow.scale.x, arrow.scale.y, arrow.scale.z = radius * 1.5, 0.04, 0.04
        arrow.color.r, arrow.color.g, arrow.color.b = 1.0, 1.0, 1.0
        label = marker("labels", i, Marker.TEXT_VIEW_FACING)
        label.pose.position.x, label.pose.position.y, label.pose.position.z = float(x), float(y), robot_h + 0.25
        label.scale.z = 0.2
        label.text = names[i]
        out.markers.extend([body, arrow, label])
    for j, (xy, r, rgb) in enumerate(zip(target_xy, target_radius, target_rgb)):
        ball = marker("targets", j, Marker.SPHERE)
        ball.pose.position.x, ball.pose.position.y, ball.pose.position.z = float(xy[0]), float(xy[1]), float(r)
        ball.scale.x = ball.scale.y = ball.scale.z = 2 * float(r)
        ball.color.r, ball.color.g, ball.color.b = (c / 255.0 for c in rgb)
        out.markers.append(ball)
    return out
