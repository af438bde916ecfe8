"""target_tracker: which target this robot follows and which two neighbours form its triangle.

Paper §4.2, docs/algorithms.md C: gravitational preference 1/d_k^2, A(f_max) / A(h) half discs, s1 (or
the virtual point r_v), s2 = argmin |r_s1 - r_j| + |r_j - r_i|. The heading h is the robot's
direction of motion from ``odom`` when it moves faster than ``moving_speed``, else +x.

Publishes (robot frame): ``tracking/neighbors`` PoseArray [s1, s2] (s2 absent when there is
none; position.z = 1 marks s1 as the virtual point; empty while searching) and
``tracking/target`` PointStamped of the followed target (z = its class id; the "nothing" point
with z = -1 when no target is followed).

With ``target_choice: assignment`` (docs/algorithms.md C.6) the followed target is the one this robot's
nearest-pair assignment gives it (core.tracking.TargetAssignment), which may be one it remembers but
no longer sees; nekf_estimator steps its own assignment on the same inputs and filters the same target.

    ros2 run swarm_tracking target_tracker --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PointStamped, PoseArray
from nav_msgs.msg import Odometry

from swarm_tracking.core.tracking import (
    AHEAD_RULES,
    MUTUAL_S1_RULES,
    TARGET_CHOICES,
    TrackingDecision,
    choose_neighbours,
    target_assignment,
)
from swarm_tracking.interfaces import (
    OBSERVATION_NEIGHBORS,
    OBSERVATION_TARGETS,
    ODOM,
    TRACKING_NEIGHBORS,
    TRACKING_TARGET,
)
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, parse
from swarm_tracking.ros.robot_node import RobotNode


def odometry_twist(odom) -> np.ndarray | None:
    """The body twist (3,) vx, vy, wz of an odom input as parse.odometry gives it, or None."""
    return None if odom is None else np.asarray(odom[0][3:6], dtype=float)


def heading_from_odometry(odom, moving_speed: float) -> np.ndarray:
    """Unit direction of motion in the robot frame, or +x when (nearly) still or unknown."""
    twist = odometry_twist(odom)
    if twist is None:
        return np.array([1.0, 0.0])
    velocity = twist[:2]  # body-frame linear velocity
    speed = float(np.hypot(*velocity))
    return velocity / speed if speed > moving_speed else np.array([1.0, 0.0])


def decide(neighbours: np.ndarray, targets: np.ndarray, odom, p, followed_index: int | None = None) -> TrackingDecision:
    """Eq. 1's choice of s1, s2 and the target with the node's parameters p: neighbour centres (n, 2+),
    targets (m, 2+) in base_link, odom as parse.odometry gives it (None: not moving); followed_index: the
    row of targets the assignment gives this robot (None: the largest 1/d^2)."""
    return choose_neighbours(
        neighbours[:, :2],
        targets[:, :2],
        heading=heading_from_odometry(odom, p.moving_speed),
        d_u=p.d_u,
        sensing_range=p.sensing_range,
        virtual_distance=p.virtual_distance or None,
        target_half_angle=p.target_half_angle,
        tie_tolerance=p.tie_tolerance,
        split_targets=p.split_targets,
        ahead_rule=p.ahead_rule,
        mutual_rule=p.mutual_s1,
        split_margin=p.split_margin or np.inf,
        virtual_cap=None if p.virtual_cap < 0 else p.virtual_cap,
        followed_index=followed_index,
        followed_leads_beyond=None if p.assigned_lead_beyond < 0 else p.assigned_lead_beyond,
    )


class TargetTracker(RobotNode):
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {
        "sensing_range",
        "virtual_distance",
        "target_half_angle",
        "tie_tolerance",
        "moving_speed",
        "d_u",
        "split_margin",
        "virtual_cap",
        "assigned_lead_beyond",
    }
    CHOICES = {
        **RobotNode.CHOICES,
        "ahead_rule": AHEAD_RULES,
        "mutual_s1": MUTUAL_S1_RULES,
        "target_choice": TARGET_CHOICES,
    }

    def __init__(self, **node_kwargs):
        super().__init__("target_tracker", **node_kwargs)
        self.neighbors_pub = self.create_output(PoseArray, TRACKING_NEIGHBORS)
        self.target_pub = self.create_output(PointStamped, TRACKING_TARGET)
        p = self.params
        self.assignment = target_assignment(p.target_choice, p.target_memory, p.assignment_hysteresis)
        self.join = self.make_join(["neighbors", "targets", "odom"], self.on_tick, trigger="neighbors")
        # the chain's outputs arrive serialised (ros.cdr; RobotNode.subscribe_input's raw_parse)
        self.subscribe_input(
            PoseArray, OBSERVATION_NEIGHBORS, parse.points, self.join, "neighbors", raw_parse=parse.points_cdr
        )
        self.subscribe_input(
            PoseArray, OBSERVATION_TARGETS, parse.points, self.join, "targets", raw_parse=parse.points_cdr
        )
        self.subscribe_input(Odometry, ODOM, parse.odometry, self.join, "odom", raw_parse=parse.odometry_cdr)

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        p = self.params
        neighbours = inputs["neighbors"] if inputs["neighbors"] is not None else np.zeros((0, 3))
        targets = inputs["targets"] if inputs["targets"] is not None else np.zeros((0, 3))
        followed = None
        if self.assignment is not None:
            targets, followed = self.assignment.step(stamp_ns, targets, neighbours)
            self.assignment.record_twist(odometry_twist(inputs["odom"]))  # as nekf_estimator's, published
        decision = decide(neighbours, targets, inputs["odom"], p, followed)
        frame = self.frame("base_link")
        chosen, tags = [], []
        if decision.s1 is not None:
            chosen.append(decision.s1)
            tags.append(1.0 if decision.s1_is_virtual else 0.0)
        if decision.s2 is not None:
            chosen.append(decision.s2)
            tags.append(0.0)
        self.neighbors_pub.publish(
            cdr.points_pose_array(np.array(chosen).reshape(-1, 2), stamp_ns, frame, z=np.array(tags))
        )
        if decision.target_index is None:
            point = convert.point_values(None)
        else:
            point = convert.point_values(decision.target_position, targets[decision.target_index, 2])
        self.target_pub.publish(cdr.point_stamped(stamp_ns, frame, *point))


def main(args=None) -> int:
    return run_node(TargetTracker, args)
