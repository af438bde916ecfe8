"""observation: the observation function O_i (paper §3, docs/algorithms.md A.3-A.5).

Joins the updated IR scan and the camera's target features of one tick: targets are located by
camera bearing and IR (or apparent-size) range, their IR cells taken out, and the rest of the
scan segmented and recognised into robot centres vs arena border.

Publishes (robot frame ``robot_i/base_link``): ``observation/neighbors`` PoseArray of robot
centres; ``observation/targets`` PoseArray of target centres, position.z = appearance class id, the
orientation a half-turn about x (convert.OCCLUDED_ORIENTATION) for a target a neighbour partly hides.

    ros2 run swarm_tracking observation --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import LaserScan, PointCloud2

from swarm_tracking.core.observation import (
    ObservationParams,
    ObservationResult,
    TargetObservation,
    locate_targets,
    measurement_arrays,
    partly_occluded,
    recognise,
)
from swarm_tracking.interfaces import CAMERA_FEATURES, IR_SCAN, OBSERVATION_NEIGHBORS, OBSERVATION_TARGETS
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, parse
from swarm_tracking.ros.robot_node import RobotNode


def observation_params(p) -> ObservationParams:
    """The core's ObservationParams from the node's parameters (p: attribute access, ``RobotNode.params``)."""
    return ObservationParams(
        robot_radius=p.robot_radius,
        edge_threshold=p.edge_threshold,
        edge_threshold_rel=p.edge_threshold_rel,
        fit_tolerance=p.fit_tolerance,
        chord_tolerance=p.chord_tolerance,
        min_segment_cells=p.min_segment_cells,
        target_radius=p.target_ir_radius,
        target_range_tolerance=p.target_range_tolerance,
        target_cell_tolerance=p.target_cell_tolerance,
        occlusion_margin=p.occlusion_margin,
    )


@functools.lru_cache(maxsize=16)
def _cached_limits(params: ObservationParams, range_min: float, range_max: float) -> ObservationParams:
    return dataclasses.replace(params, d_min=range_min, d_max=range_max)


def _with_limits(params: ObservationParams, range_min: float, range_max: float) -> ObservationParams:
    """params with the sweep's limits (d_min, d_max); the same few per run, so built once (speed, issue 9:
    dataclasses.replace cost ~30 us a tick). Unhashable params (per-cell calibration lists) are built each time."""
    try:
        return _cached_limits(params, float(range_min), float(range_max))
    except TypeError:
        return dataclasses.replace(params, d_min=range_min, d_max=range_max)


def observe_scan(
    ranges, range_min: float, range_max: float, features: np.ndarray, params: ObservationParams
) -> tuple[ObservationResult, TargetObservation]:
    """One tick's observation (A.3-A.5): targets located from the camera's features (FEATURE_DTYPE)
    and the updated sweep ``ranges`` (K,), then the rest recognised; the sweep's own limits are d_min, d_max
    (the consistency checks of A.4 depend on d_max). The targets a recognised neighbour partly hides are
    flagged (``located.occluded``, A.5 "Occlusion")."""
    p = _with_limits(params, range_min, range_max)
    measurement = measurement_arrays(ranges, range_min, range_max)
    located = locate_targets(
        np.arctan2(features["y"], features["x"]),
        np.hypot(features["x"], features["y"]),
        measurement.distances,
        measurement.angles,
        features["class_id"].astype(int),
        p.target_radius,
        p.target_range_tolerance,
        p.target_cell_tolerance,
    )
    result = recognise(measurement, p, located)
    if len(located.bearings) and len(result.robot_centres):
        occluded = partly_occluded(
            located.positions, result.robot_centres, p.robot_radius, p.target_radius, p.occlusion_margin
        )
        located = dataclasses.replace(located, occluded=occluded)
    return result, located


class Observation(RobotNode):
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {
        "robot_radius",
        "edge_threshold",
        "edge_threshold_rel",
        "fit_tolerance",
        "chord_tolerance",
        "min_segment_cells",
        "target_ir_radius",
        "target_range_tolerance",
        "target_cell_tolerance",
        "occlusion_margin",
    }

    def __init__(self, **node_kwargs):
        super().__init__("observation", **node_kwargs)
        self.parameters_changed("")
        self.neighbors_pub = self.create_output(PoseArray, OBSERVATION_NEIGHBORS)
        self.targets_pub = self.create_output(PoseArray, OBSERVATION_TARGETS)
        self.join = self.make_join(["scan", "features"], self.on_tick, trigger="scan")
        self.subscribe_input(
            LaserScan, IR_SCAN, parse.sweep_ranges, self.join, "scan", raw_parse=parse.sweep_ranges_cdr
        )
        self.subscribe_input(
            PointCloud2, CAMERA_FEATURES, parse.features, self.join, "features", raw_parse=parse.features_cdr
        )

    def parameters_changed(self, name: str) -> None:
        self.observation_params = observation_params(self.params)

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        frame = self.frame("base_link")
        features = inputs["features"] if inputs["features"] is not None else np.zeros(0, convert.FEATURE_DTYPE)
        if inputs["scan"] is None:  # no usable scan this tick: no neighbours; targets from the camera alone
            centres = np.zeros((0, 2))
            targets = np.column_stack([features["x"], features["y"]]) if len(features) else np.zeros((0, 2))
            class_ids, occluded = features["class_id"], None
        else:
            msg, ranges = inputs["scan"]
            result, located = observe_scan(ranges, msg.range_min, msg.range_max, features, self.observation_params)
            centres, targets, class_ids = result.robot_centres, located.positions, located.class_ids
            occluded = located.occluded
        # serialised as they are built (ros.cdr): the in-process readers parse these bytes, the recorder gets them
        self.neighbors_pub.publish(cdr.points_pose_array(centres, stamp_ns, frame))
        self.targets_pub.publish(
            cdr.points_pose_array(targets, stamp_ns, frame, z=np.asarray(class_ids, float), occluded=occluded)
        )


def main(args=None) -> int:
    return run_node(Observation, args)
