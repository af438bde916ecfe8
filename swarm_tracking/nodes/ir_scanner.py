"""ir_scanner: one servo IR sweep -> the updated distance array with its edge strength.

Paper §3.1 / docs/algorithms.md A.1-A.3: measurement arrays, update step (calibration, dropout filling,
isolated returns dropped), circular Sobel edge enhancement. Publishes ``ir/scan`` (LaserScan):
``ranges`` = updated distances (+inf = no return, REP-117), ``intensities`` = |G|, the Sobel edge strength
in m per cell (the paper's "estimated distance ... recorded as an integer value of intensity").
Also the static TF ``robot_i/base_link -> robot_i/ir_link`` (0, 0, ir_mount_z) on ``tf_static`` (ros.tf).

    ros2 run swarm_tracking ir_scanner --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import LaserScan

from swarm_tracking.core.observation import IrMeasurement, edge_gradient, measurement_arrays, update_measurement
from swarm_tracking.interfaces import IR_SCAN, IR_SWEEP
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert
from swarm_tracking.ros.parse import sweep_ranges, sweep_ranges_cdr
from swarm_tracking.ros.robot_node import RobotNode
from swarm_tracking.ros.tf import TfBroadcaster


def updated_scan(ranges, range_min: float, range_max: float, p) -> tuple[IrMeasurement, np.ndarray]:
    """A.1-A.3 of one sweep with the node's parameters p: the updated measurement and the Sobel gradient (K,)."""
    updated = update_measurement(
        measurement_arrays(ranges, range_min, range_max),
        p.calibration_offset,
        p.calibration_scale,
        range_min,
        range_max,
        p.dropout_fill_tolerance,
    )
    return updated, edge_gradient(updated.distances, updated.valid)[1]


class IrScanner(RobotNode):
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {
        "calibration_offset",
        "calibration_scale",
        "dropout_fill_tolerance",
    }

    def __init__(self, **node_kwargs):
        super().__init__("ir_scanner", **node_kwargs)
        self.scan_pub = self.create_output(LaserScan, IR_SCAN)
        self.tf_static = TfBroadcaster(self, static=True)
        self.tf_static.send(
            [
                convert.transform_stamped(
                    self.get_clock().now().to_msg(),
                    self.frame("base_link"),
                    self.frame("ir_link"),
                    (0.0, 0.0, self.params.ir_mount_z),
                )
            ]
        )
        self.join = self.make_join(["sweep"], self.on_tick)
        self.subscribe_input(LaserScan, IR_SWEEP, sweep_ranges, self.join, "sweep", raw_parse=sweep_ranges_cdr)
        self.last_geometry = None  # (cells, range_min, range_max) of the last good sweep

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        p = self.params
        if inputs["sweep"] is None:  # dropped sweep: answer the tick with "no returns"
            if self.last_geometry is None:
                return
            cells, range_min, range_max = self.last_geometry
            ranges = np.zeros(cells)
            msg = convert.laser_scan(
                ranges, convert.stamp_from_ns(stamp_ns), self.frame("ir_link"), range_min, range_max, 0.0
            )
        else:
            msg, ranges = inputs["sweep"]
            self.last_geometry = (len(ranges), msg.range_min, msg.range_max)
        updated, gradient = updated_scan(ranges, msg.range_min, msg.range_max, p)
        self.scan_pub.publish(scan_message(msg, updated, gradient))


def scan_message(msg, updated, gradient) -> bytes:
    """ir/scan: the input sweep's header and fields with the updated ranges (no return: +inf) and
    |gradient| as intensities, serialised as it is built (ros.cdr: the in-process readers parse these
    bytes with parse.sweep_ranges_cdr, the recorder gets them)."""
    ranges = np.where(updated.valid, updated.distances, np.inf).astype(np.float32)
    stamp_ns = convert.ns_from_stamp(msg.header.stamp)
    return cdr.scan(stamp_ns, msg.header.frame_id, cdr.scan_fields(msg), ranges, np.abs(gradient).astype(np.float32))


def main(args=None) -> int:
    return run_node(IrScanner, args)
