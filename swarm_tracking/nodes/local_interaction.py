"""local_interaction: the interaction function phi, the next position r_ti (paper §4.1).

docs/algorithms.md B: from r_i = 0 and N_i = {s1, s2}: centroid r_tc, normal n of s1s2 on r_i's side,
r_ti = r_tc + d_u / sqrt(3) n (C.5 for the single-neighbour and virtual-point cases). Collision
avoidance from the IR (B, last bullet: "by avoiding collision leads to motion"): returns closer
than ``safety_distance`` push the goal away from them. It therefore also subscribes ``ir/scan``,
the robot's own sensor (docs/architecture.md §2 lists tracking/neighbors; the IR is needed for avoidance),
``tracking/target``, and ``tracking/target_estimate`` (the target's velocity, for the step aside below).

Tracking (docs/algorithms.md C, paper §4.2): the followed target (``tracking/target``) adds its
gravitation-like pull to the goal (core.tracking.target_attraction, argued there) of the robots
at the front, those with nobody in A(f_max) (s1 = the virtual point r_v) or with no neighbour at
all (``attraction_robots: front``, default); the others follow through the lattice. (choice)
Pulling every robot that sees its target (``all``) offsets each goal from the lattice's by up to
``attraction_gain``, a permanent distortion: in a kinematic run of the default scenario over the
core functions the lattice error after 30 s averaged 0.19 with ``all`` against 0.036 with
``front``; through swarm_launch (default scenario) ``all`` never converged (mean 0.3) and
``front`` converged at 48 s with a per-tick p95 of 0.06 after it. The pull, ``attraction_gain`` (default
0.75 m), fades out within ``attraction_stop`` of the target (default 0.8 m): a front robot rests about
0.9-1.0 m off its target. Why these values (issue 10, docs/algorithms.md C.5, bench/floor_tracking.py on the
default scenario, seeds 1 / 2 / 3, 60 s): a robot alone on a target but tied to a neighbour of another
group right behind it holds that link at d_v + 3 gain and is freed only beyond the sensing boundary, so
0.5 m (with 0.6 m) held red's robot back (its p95 1.57 / 0.87 / 1.53 m); 0.75 m with 0.8 m keeps every
target's nearest robot within 1.35 / 1.27 / 1.43 m at p95 and converges at 58.0 s / never (0.053) / 36.6 s
against 58.2 s / never (0.057) / 40.1 s; 0.75 m with 0.6 m converged on seed 2 only (the front robot
pulled nearer than its lattice rests distorts its triangle), and 1.0 m tore the lattice of
test_swarm_e2e's slow target (centroid 3.15 m off). The price: behind a moving target the lattice
trails it rather than surrounds it. ``attraction_gain: 0`` leaves the paper's r_v rule alone (0.5 m
within 0.6 m is the previous default); the paper's rule alone falls short side by side (red's robot
held back with d_v up to 2 d_u, front robots driven into the target beyond it, C.5).

Front goal (``front_goal``, core.tracking.tracking_goal; default ``triangle``, the paper's): with
``target`` a front robot leaves its s2 out and heads for d_u short of its target, as a lone robot does,
instead of balancing the pull against its one real link (docs/algorithms.md C.5, "The front robot's
tension"; an opt-in: alone it brings red's nearest robot within 0.92 m at p95 on seeds 1-3 but converges
no earlier; with the feed-forward gate and position_gain 2 the lattice converges by 30 s, and three_targets
loses targets).

Standoff (``standoff``, core.tracking.keep_standoff): the goal is kept at least robot radius +
target radius + standoff from the followed target's centre, so no robot is asked to touch it. With
``standoff_path: tangent`` (default ``radial``) a move whose straight path would cross that disc turns
onto the tangent to it, so no robot drives through its target to a goal beyond it (docs/algorithms.md C.5).

Guard (``guard_distance``, default 0.3 m, 0 = off; docs/algorithms.md B, C.5 "The guard"): with an IR return
closer than this to the centre, (1) the goal loses its components towards such returns
(core.interaction.guard_goal), so no goal outweighs the push into something the robot is about to touch
(a target crossing its path outside the camera, a wall), and (2) the push keeps the strength of its deepest
penetration (collision_avoidance's ``full_within``), so a wall and a target on either side of the robot do
not cancel it. With ``guard_nearest_within`` > 0 (rad; default 0 = every return) only the returns nearest
the robot within that angle count, one per ball or wall, so a move along the tangent past a body is kept
(an opt-in: with the step aside below it changed no contact count on the 35 runs of C.6 "The survey's
count").

Step aside (``step_aside_horizon``, default 1.0 s, 0 = off; core.tracking.step_aside, retreat_blocked;
docs/algorithms.md C.6 "The survey's count"): the servo feeds the target's velocity forward, so a robot ahead
of its target retreats with it. When an IR return within ``safety_distance`` lies the way of that retreat
(within 60° of the target's velocity), and the target would pass closer than the standoff distance within
the horizon, the goal also moves the robot sideways to the edge of the target's path. Measured: a target at
0.29 m/s drove a robot at the wall and touched it twice (fast_line seed 2); with the step aside, 0 contacts
on the 35 runs of C.6.

Publishes ``interaction/goal`` PointStamped in the robot frame (z = 0), or the "nothing" point
(z = -1) while the robot searches and nothing is close.

    ros2 run swarm_tracking local_interaction --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PointStamped, PoseArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import LaserScan

from swarm_tracking.core.interaction import collision_avoidance, guard_goal
from swarm_tracking.core.observation import measurement_arrays
from swarm_tracking.core.tracking import (
    FRONT_GOALS,
    STANDOFF_PATHS,
    TrackingDecision,
    keep_standoff,
    retreat_blocked,
    step_aside,
    target_attraction,
    tracking_goal,
)
from swarm_tracking.interfaces import INTERACTION_GOAL, IR_SCAN, TARGET_ESTIMATE, TRACKING_NEIGHBORS, TRACKING_TARGET
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, parse
from swarm_tracking.ros.robot_node import RobotNode


def decision_from_neighbours(neighbours: np.ndarray) -> TrackingDecision:
    """The part of the tracker's decision that tracking/neighbors carries: s1 (virtual or not), s2."""
    s1 = neighbours[0, :2] if len(neighbours) else None
    s2 = neighbours[1, :2] if len(neighbours) > 1 else None
    virtual = bool(len(neighbours) and neighbours[0, 2] == 1.0)
    mode = "search" if s1 is None else "target"
    return TrackingDecision(mode, None, None, None, s1, None if virtual else 0, virtual, s2, None if s2 is None else 1)


ATTRACTION_ROBOTS = ("front", "all")


def interaction_goal_with_avoidance(
    neighbours: np.ndarray, target, obstacle_points: np.ndarray, p, target_velocity=None
) -> np.ndarray | None:
    """r_ti (2,): the local interaction goal, pulled towards the followed target (front robots
    only, unless p.attraction_robots is 'all'), out of its path where the robot cannot retreat
    (p.step_aside_horizon; target_velocity (2,), the estimator's, or None), and pushed away from
    close IR returns; None when there is neither goal nor obstacle (search)."""
    decision = decision_from_neighbours(neighbours)
    goal = tracking_goal(decision, p.d_u, None if target is None else target[:2], p.front_goal)
    at_front = decision.s1 is None or decision.s1_is_virtual
    if target is not None and (at_front or p.attraction_robots == "all"):
        pull = target_attraction(target[:2], p.attraction_gain, p.d_u if p.attraction_stop <= 0 else p.attraction_stop)
        goal = pull if goal is None else goal + pull
    clearance = p.robot_radius + p.target_radius + p.standoff  # centre distance of the standoff disc
    if goal is not None and target is not None and p.standoff >= 0:
        goal = keep_standoff(goal, target[:2], clearance, p.standoff_path)
    if target is not None and target_velocity is not None and p.step_aside_horizon > 0.0:
        aside = step_aside(target[:2], target_velocity, clearance, p.step_aside_horizon)
        if np.any(aside) and retreat_blocked(obstacle_points, target_velocity, p.safety_distance):
            goal = aside if goal is None else goal + aside
    if goal is not None:
        goal = guard_goal(goal, obstacle_points, p.guard_distance, p.guard_nearest_within)
    push = collision_avoidance(obstacle_points, p.safety_distance, p.avoidance_gain, full_within=p.guard_distance)
    if goal is None:
        return push if np.any(push) else None
    return goal + push


class LocalInteraction(RobotNode):
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {
        "d_u",
        "safety_distance",
        "guard_distance",
        "guard_nearest_within",
        "step_aside_horizon",
        "attraction_gain",
        "attraction_robots",
        "attraction_stop",
        "avoidance_gain",
        "front_goal",
        "standoff_path",
    }
    CHOICES = {
        **RobotNode.CHOICES,
        "attraction_robots": ATTRACTION_ROBOTS,
        "front_goal": FRONT_GOALS,
        "standoff_path": STANDOFF_PATHS,
    }

    def __init__(self, **node_kwargs):
        super().__init__("local_interaction", **node_kwargs)
        self.goal_pub = self.create_output(PointStamped, INTERACTION_GOAL)
        self.join = self.make_join(["neighbors", "target", "estimate", "scan"], self.on_tick, trigger="neighbors")
        # the chain's outputs arrive serialised (ros.cdr; RobotNode.subscribe_input's raw_parse)
        self.subscribe_input(
            PoseArray, TRACKING_NEIGHBORS, parse.points, self.join, "neighbors", raw_parse=parse.points_cdr
        )
        self.subscribe_input(PointStamped, TRACKING_TARGET, parse.point, self.join, "target", raw_parse=parse.point_cdr)
        self.subscribe_input(
            LaserScan, IR_SCAN, parse.sweep_ranges, self.join, "scan", raw_parse=parse.sweep_ranges_cdr
        )
        estimate_parsers = parse.target_estimate_parsers()
        self.subscribe_input(Odometry, TARGET_ESTIMATE, join=self.join, key="estimate", **estimate_parsers)

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        p = self.params
        neighbours = inputs["neighbors"] if inputs["neighbors"] is not None else np.zeros((0, 3))
        obstacles = np.zeros((0, 2))
        if inputs["scan"] is not None:
            msg, ranges = inputs["scan"]
            measurement = measurement_arrays(ranges, msg.range_min, msg.range_max)
            obstacles = measurement.points[measurement.valid]
        estimate = inputs["estimate"][1] if inputs["estimate"] is not None else None
        velocity = None if estimate is None else estimate[2:4]
        goal = interaction_goal_with_avoidance(neighbours, inputs["target"], obstacles, p, velocity)
        self.goal_pub.publish(cdr.point_stamped(stamp_ns, self.frame("base_link"), *convert.point_values(goal)))


def main(args=None) -> int:
    return run_node(LocalInteraction, args)
