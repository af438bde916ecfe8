"""camera: detects the targets in the robot's image and publishes their point features.

docs/algorithms.md A.5 and D: colour segmentation per appearance class, ball-centre fit with sub-pixel
accuracy and apparent radius (core.vision). Publishes ``camera/features`` (PointCloud2, one
point per detection, float32 fields of convert.FEATURE_FIELDS), one per image, even when empty,
and the static TF ``robot_i/base_link -> robot_i/camera_optical_frame`` (camera_mount_x, 0,
camera_mount_z; optical axes) on ``tf_static`` (ros.tf), again whenever the mount parameters change.

    ros2 run swarm_tracking camera --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from swarm_tracking.core import vision
from swarm_tracking.core.camera import CameraIntrinsics
from swarm_tracking.interfaces import CAMERA_FEATURES, CAMERA_IMAGE, CAMERA_INFO
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, parse
from swarm_tracking.ros.robot_node import RobotNode
from swarm_tracking.ros.tf import TfBroadcaster


def camera_model(info: CameraInfo, mount_x: float, mount_z: float) -> CameraIntrinsics:
    """Intrinsics from CameraInfo plus the mounting: what core.vision needs."""
    return CameraIntrinsics.from_camera_info(info.k, info.width, info.height, mount_x, mount_z)


def features_of(detections, camera, target_radius: float) -> np.ndarray:
    """camera/features rows (convert.FEATURE_DTYPE) of a frame's detections: pixels, normalised
    coordinates and the ball centre in the robot frame (x, y)."""
    rows = np.zeros(len(detections), convert.FEATURE_DTYPE)
    if not len(detections):
        return rows  # nothing seen: the same empty rows, without the conversions
    table = vision.detections_to_array(detections)
    for name in ("u", "v", "radius", "class_id", "area", "touches_border", "occluded", "fit"):
        rows[name] = table[name]
    rows["xn"], rows["yn"] = rows["u"] / camera.fx, rows["v"] / camera.fy
    if len(rows):
        centre = vision.target_position_from_feature(
            table["u"], table["v"], np.maximum(table["radius"], 1e-3), target_radius, camera
        )
        rows["x"], rows["y"] = centre[:, 0], centre[:, 1]
    return rows


class Camera(RobotNode):
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {
        "camera_mount_x",
        "camera_mount_z",
        "min_area_px",
        "target_radius",
    }

    def __init__(self, **node_kwargs):
        super().__init__("camera", **node_kwargs)
        self.features_pub = self.create_output(PointCloud2, CAMERA_FEATURES)
        self.tf_static = TfBroadcaster(self, static=True)
        self.parameters_changed("camera_mount_x")
        self.join = self.make_join(["image", "info"], self.on_tick, trigger="image")
        # world_sim's image and camera_info taken serialised (RobotNode.subscribe_input's raw_parse)
        self.subscribe_input(
            Image, CAMERA_IMAGE, lambda m: (m, parse.rgb_image(m)), self.join, "image", raw_parse=parse.rgb_image_cdr
        )
        self.subscribe_input(CameraInfo, CAMERA_INFO, join=self.join, key="info", **parse.camera_info_parsers())

    def parameters_changed(self, name: str) -> None:
        if name in ("camera_mount_x", "camera_mount_z"):
            mount = (self.params.camera_mount_x, 0.0, self.params.camera_mount_z)
            self.tf_static.send(
                [
                    convert.transform_stamped(
                        self.get_clock().now().to_msg(),
                        self.frame("base_link"),
                        self.frame("camera_optical_frame"),
                        mount,
                        convert.OPTICAL_ROTATION,
                    )
                ]
            )

    def _camera_for(self, info: CameraInfo) -> CameraIntrinsics:
        """camera_model of this camera_info and the mount parameters, built again only when either changes
        (speed, issue 9: the same camera_info object arrives every tick, ros.parse.camera_info_parsers)."""
        key = (info, self.params.camera_mount_x, self.params.camera_mount_z)
        cached = self.__dict__.get("_camera_cache")
        if cached is None or cached[0][0] is not info or cached[0][1:] != key[1:]:
            cached = self._camera_cache = (key, camera_model(info, key[1], key[2]))
        return cached[1]

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        info, image = inputs["info"], inputs["image"]
        rows = np.zeros(0, convert.FEATURE_DTYPE)  # a dropped image or camera_info: this tick sees nothing
        if image is not None and info is not None:
            msg, pixels = image
            if (info.width, info.height) != (msg.width, msg.height):
                self.drop(
                    "size", f"image {msg.width}x{msg.height} does not match camera_info {info.width}x{info.height}"
                )
            else:
                camera = self._camera_for(info)
                detections = vision.detect_targets(pixels, camera, min_area_px=self.params.min_area_px)
                rows = features_of(detections, camera, self.params.target_radius)
        elif image is not None and self.mode != "lockstep":
            return  # realtime, before the first camera_info
        # serialised as it is built (ros.cdr): observation and hybrid_servo parse these bytes
        # (parse.features_cdr), the recorder gets them
        frame = self.frame("camera_optical_frame")
        self.features_pub.publish(cdr.cloud(stamp_ns, frame, convert.feature_rows(rows), convert.FEATURE_POINT_FIELDS))


def main(args=None) -> int:
    return run_node(Camera, args)
