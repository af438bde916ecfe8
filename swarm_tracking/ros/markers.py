"""world_sim's /world/markers: arena, robots (with heading, label) and targets as a MarkerArray
for Foxglove/RViz, frame ``world`` (docs/architecture.md §6)."""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from swarm_tracking.ros import cdr, convert

#: one marker: (ns, id, type, position xyz, orientation xyzw, scale xyz, colour rgba, points [(x, y, z)], text)
MarkerSpec = tuple


def world_marker_specs(
    arena_size: tuple[float, float],
    poses: np.ndarray,
    robot_radius: float,
    robot_height: float,
    names: Sequence[str],
    target_xy: np.ndarray,
    target_radius: Sequence[float],
    target_rgb: Sequence[Sequence[int]],
) -> list[MarkerSpec]:
    """The scene's markers (frame ``world``): ``poses`` (N, 3) x, y, yaw; ``target_xy`` (M, 2); ``target_rgb`` 0-255."""
    width, height = arena_size
    radius, robot_h = robot_radius, robot_height
    level = (0.0, 0.0, 0.0, 1.0)
    walls = [(float(x), float(y), 0.0) for x, y in ((0, 0), (width, 0), (width, height), (0, height), (0, 0))]
    specs: list[MarkerSpec] = [
        ("arena", 0, Marker.LINE_STRIP, (0.0, 0.0, 0.0), level, (0.05, 0.0, 0.0), (0.7, 0.7, 0.7, 1.0), walls, "")
    ]
    for i, (x, y, yaw) in enumerate(poses):
        x, y = float(x), float(y)
        body = (x, y, robot_h / 2)
        specs.append(
            (
                "robots",
                i,
                Marker.CYLINDER,
                body,
                level,
                (2 * radius, 2 * radius, robot_h),
                (0.25, 0.25, 0.3, 1.0),
                [],
                "",
            )
        )
        heading = convert.yaw_quaternion(float(yaw))
        arrow = (radius * 1.5, 0.04, 0.04)
        specs.append(
            ("headings", i, Marker.ARROW, (x, y, robot_h + 0.02), heading, arrow, (1.0, 1.0, 1.0, 1.0), [], "")
        )
        label = (x, y, robot_h + 0.25)
        specs.append(
            ("labels", i, Marker.TEXT_VIEW_FACING, label, level, (0.0, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0), [], names[i])
        )
    for j, (xy, r, rgb) in enumerate(zip(target_xy, target_radius, target_rgb)):
        r = float(r)
        colour = (*(c / 255.0 for c in rgb), 1.0)
        specs.append(
            ("targets", j, Marker.SPHERE, (float(xy[0]), float(xy[1]), r), level, (2 * r,) * 3, colour, [], "")
        )
    return specs


def world_markers(stamp, *scene) -> MarkerArray:
    """The scene at ``stamp`` (world_marker_specs' arguments) as a MarkerArray."""
    out = MarkerArray()
    for ns, ident, kind, position, orientation, scale, colour, points, text in world_marker_specs(*scene):
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, "world"
        m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = position
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = orientation
        m.scale.x, m.scale.y, m.scale.z = scale
        m.color.r, m.color.g, m.color.b, m.color.a = colour
        m.points = [Point(x=px, y=py, z=pz) for px, py, pz in points]
        m.text = text
        out.markers.append(m)
    return out


_F64_10 = struct.Struct("<10d")
_F32_4 = struct.Struct("<4f")
_I32_3 = struct.Struct("<3i")
#: after the colour: lifetime (0 s), frame_locked false, no points, no colours
_EMPTY_TAIL = struct.Struct("<iIB")


def world_markers_cdr(stamp_ns: int, *scene) -> bytes:
    """The same MarkerArray as :func:`world_markers`, serialised (ros.cdr; nothing in world_sim receives it)."""
    specs = world_marker_specs(*scene)
    w = cdr.Writer()
    w.raw(struct.pack("<I", len(specs)), 4)
    for ns, ident, kind, position, orientation, scale, colour, points, text in specs:
        w.header(stamp_ns, "world")
        w.string(ns)
        w.pack(_I32_3, ident, kind, Marker.ADD)
        w.pack(_F64_10, *position, *orientation, *scale, align=8)
        w.pack(_F32_4, *colour)
        w.pack(_EMPTY_TAIL, 0, 0, 0)  # lifetime, frame_locked
        w.raw(struct.pack("<I", len(points)), 4)
        if points:
            w.raw(np.asarray(points, "<f8").tobytes(), 8)
        w.raw(struct.pack("<I", 0), 4)  # colors
        w.string("")  # texture_resource
        w.header(0, "")  # texture: sensor_msgs/CompressedImage, empty
        w.string("")
        w.raw(struct.pack("<I", 0), 4)
        w.raw(struct.pack("<I", 0), 4)  # uv_coordinates
        w.string(text)
        w.string("")  # mesh_resource
        w.string("")  # mesh_file: filename, data
        w.raw(struct.pack("<I", 0), 4)
        w.raw(b"\x00")  # mesh_use_embedded_materials
    return w.bytes()
