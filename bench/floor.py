"""The floor of bench_scale (issue 9 §2): the world and the eight nodes' core work for N robots,
stepped in one Python process without ROS (no rclpy context, no DDS, no executor, no messages).

Per tick, as the graph does it: ``World.sense`` (IR sweep, camera images, encoders), then for each
robot the core calls of its eight nodes in the chain's order, fed with what the upstream node
would have published:

    ir_scanner   measurement_arrays + update_measurement + edge_gradient
    camera       vision.detect_targets + nodes.camera.features_of
    observation  measurement_arrays + locate_targets + recognise
    target_tracker  choose_neighbours (heading from the estimator's odometry of the last tick)
    nekf_estimator  filter.predict + gravitational_preference + update_target + corrected_twist
    local_interaction  nodes.local_interaction.interaction_goal_with_avoidance
    hybrid_servo  HybridServo.step (tracked feature, IR depth: the node's helpers)
    base_driver  wheel_setpoints + WheelPid.step

then ``World.step`` with every robot's torques. Parameters are the graph's: config/robot.yaml
merged with what the launcher derives from the scenario (launcher.plan.robot_parameters).
The node modules are imported for their message-free helpers only.

What the floor leaves out, and the graph pays: message construction and parsing, DDS
(serialisation, shared memory, discovery), executors and joins, input checks, diagnostics,
TF, servo/status, ground-truth topics, markers, the recorder.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import time
from types import SimpleNamespace

import numpy as np

from swarm_tracking.core import vision
from swarm_tracking.core.base_control import WheelPid, wheel_inertia_matrix, wheel_setpoints
from swarm_tracking.core.camera import CameraIntrinsics, PinholeCamera
from swarm_tracking.core.config_files import node_parameter_defaults, node_section
from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf, range_bearing
from swarm_tracking.core.observation import (
    ObservationParams,
    edge_gradient,
    locate_targets,
    measurement_arrays,
    recognise,
    update_measurement,
)
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds
from swarm_tracking.core.scenario import Scenario
from swarm_tracking.core.servo import DepthObserver, HybridServo, ServoConfig
from swarm_tracking.core.tracking import choose_neighbours, gravitational_preference
from swarm_tracking.core.world import World
from swarm_tracking.launcher.plan import robot_parameters
from swarm_tracking.nodes.camera import features_of
from swarm_tracking.nodes.hybrid_servo import ir_depth_of, tracked_feature
from swarm_tracking.nodes.local_interaction import interaction_goal_with_avoidance
from swarm_tracking.nodes.target_tracker import heading_from_odometry

NODES = (
    "ir_scanner",
    "camera",
    "observation",
    "target_tracker",
    "nekf_estimator",
    "local_interaction",
    "hybrid_servo",
    "base_driver",
)


@functools.cache
def _robot_yaml_defaults(node: str) -> dict:
    return {name: value for name, (value, _, _) in node_parameter_defaults(node).items()}


def node_params(node: str, scenario: Scenario) -> SimpleNamespace:
    """The parameters a node of the graph runs with: robot.yaml's defaults, then the launcher's."""
    values = dict(_robot_yaml_defaults(node))
    derived = robot_parameters(scenario)
    for section in ("/**", node_section(node)):
        values.update((derived.get(section) or {}).get("ros__parameters") or {})
    return SimpleNamespace(**values)


class FloorRobot:
    """One robot's eight nodes as core objects, with the state each node keeps between ticks."""

    def __init__(self, scenario: Scenario, camera: PinholeCamera):
        self.p = {node: node_params(node, scenario) for node in NODES}
        self.stage_s = dict.fromkeys(NODES, 0.0)  # CPU seconds spent in each node's core work
        ir, cam, est, srv, drv = (
            self.p[n] for n in ("ir_scanner", "camera", "nekf_estimator", "hybrid_servo", "base_driver")
        )
        self.ir_p = ir
        self.intrinsics = CameraIntrinsics.from_camera_info(
            [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0],
            camera.width,
            camera.height,
            cam.camera_mount_x,
            cam.camera_mount_z,
        )
        obs = self.p["observation"]
        self.observation_params = ObservationParams(
            robot_radius=obs.robot_radius,
            edge_threshold=obs.edge_threshold,
            edge_threshold_rel=obs.edge_threshold_rel,
            fit_tolerance=obs.fit_tolerance,
            chord_tolerance=obs.chord_tolerance,
            min_segment_cells=obs.min_segment_cells,
            target_radius=obs.target_ir_radius,
            target_range_tolerance=obs.target_range_tolerance,
            target_cell_tolerance=obs.target_cell_tolerance,
        )
        self.geometry = OmniGeometry(est.wheel_radius, est.wheel_distance)
        noise = EkfNoise(
            wheel_speed_std=est.wheel_speed_std,
            target_accel_std=est.target_accel_std,
            range_std=est.range_std,
            bearing_std=est.bearing_std,
        )
        if est.filter == "nekf":
            from swarm_tracking.core.nekf import NekfConfig, NeuralEkf  # imports torch

            config = NekfConfig(
                hidden=est.hidden,
                weight_noise=est.weight_noise,
                wheel_weight_std=est.wheel_weight_std,
                target_weight_std=est.target_weight_std,
                seed=est.network_seed,
            )
            self.filter = NeuralEkf(self.geometry, noise, config, reinit_after=est.lost_after)
        else:
            self.filter = TargetTrackingEkf(self.geometry, noise, reinit_after=est.lost_after)
        self.last_wheel_speeds: np.ndarray | None = None
        self.odom_twist: np.ndarray | None = None  # the estimator's last odometry twist (target_tracker's input)
        pinhole = PinholeCamera.from_focal_length(
            camera.width, camera.height, camera.fx, srv.camera_mount_x, srv.camera_mount_z
        )
        self.servo = HybridServo(
            ServoConfig(
                pinhole,
                position_gain=srv.position_gain,
                max_speed=srv.max_speed,
                ibvs_gain=srv.ibvs_gain,
                bearing_gain=srv.bearing_gain,
                max_yaw_rate=srv.max_yaw_rate,
                search_yaw_rate=srv.search_yaw_rate,
                margin_enter_px=srv.margin_enter_px,
                margin_exit_px=srv.margin_exit_px,
                min_dwell_ticks=srv.min_dwell_ticks,
                lost_after_ticks=srv.lost_after_ticks,
                memory_ticks=srv.memory_ticks,
                target_radius=srv.target_radius,
                strategy=srv.strategy,
                feedforward=srv.feedforward,
                translation_feedforward=srv.translation_feedforward,
                desired_range=srv.desired_range,
                gain_at_infinity=srv.ibvs_gain_at_infinity if srv.ibvs_gain_at_infinity >= 0.0 else None,
                gain_slope=srv.ibvs_gain_slope,
            ),
            depth_observer=DepthObserver(
                process_std=srv.depth_process_std, ir_std=srv.depth_ir_std, radius_std_px=srv.depth_radius_std_px
            ),
        )
        self.drv = drv
        driver_geometry = OmniGeometry(drv.wheel_radius, drv.wheel_distance)
        self.driver_geometry = driver_geometry
        self.pid = WheelPid(
            kp=drv.kp,
            ki=drv.ki,
            kd=drv.kd,
            gain_scale=drv.gain_scale,
            max_torque=drv.max_torque,
            wheel_friction=drv.wheel_friction,
            wheel_inertia=wheel_inertia_matrix(drv.mass, drv.inertia, driver_geometry),
            geometry=driver_geometry,
            feedforward=drv.feedforward,
        )

    def tick(
        self, sweep: np.ndarray, image: np.ndarray, wheel_speeds: np.ndarray, d_min: float, d_max: float, dt: float
    ):
        """One tick of the chain: the robot's sensors in, its wheel torques (3,) out."""
        ir, clock, spent = self.ir_p, time.process_time, self.stage_s
        t = clock()
        # ir_scanner
        updated = update_measurement(
            measurement_arrays(np.asarray(sweep, np.float64), d_min, d_max),
            ir.calibration_offset,
            ir.calibration_scale,
            d_min,
            d_max,
            ir.dropout_fill_tolerance,
        )
        edge_gradient(updated.distances, updated.valid)
        scan = np.where(updated.valid, updated.distances, 0.0).astype(np.float32).astype(np.float64)
        t, spent["ir_scanner"] = clock(), spent["ir_scanner"] + clock() - t
        # camera
        cam = self.p["camera"]
        detections = vision.detect_targets(image, self.intrinsics, min_area_px=cam.min_area_px)
        features = features_of(detections, self.intrinsics, cam.target_radius)
        t, spent["camera"] = clock(), spent["camera"] + clock() - t
        # observation
        p = dataclasses.replace(self.observation_params, d_min=d_min, d_max=d_max)
        measurement = measurement_arrays(scan, d_min, d_max)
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
        centres = recognise(measurement, p, located).robot_centres
        targets = np.column_stack([located.positions, np.asarray(located.class_ids, float)]).reshape(-1, 3)
        t, spent["observation"] = clock(), spent["observation"] + clock() - t
        # target_tracker (odometry of the previous tick, as the join of the graph gives it in lockstep order)
        tt = self.p["target_tracker"]
        odom = None if self.odom_twist is None else (np.r_[0.0, 0.0, 0.0, self.odom_twist], None)
        decision = choose_neighbours(
            np.asarray(centres).reshape(-1, 2),
            targets[:, :2],
            heading=heading_from_odometry(odom, tt.moving_speed),
            d_u=tt.d_u,
            sensing_range=tt.sensing_range,
            virtual_distance=tt.virtual_distance or None,
            target_half_angle=tt.target_half_angle,
            tie_tolerance=tt.tie_tolerance,
            split_targets=tt.split_targets,
        )
        chosen = []
        if decision.s1 is not None:
            chosen.append([*decision.s1, 1.0 if decision.s1_is_virtual else 0.0])
        if decision.s2 is not None:
            chosen.append([*decision.s2, 0.0])
        target = (
            None
            if decision.target_index is None
            else np.array([*decision.target_position, targets[decision.target_index, 2]])
        )
        t, spent["target_tracker"] = clock(), spent["target_tracker"] + clock() - t
        # nekf_estimator
        if self.last_wheel_speeds is not None:
            self.filter.predict(0.5 * (wheel_speeds + self.last_wheel_speeds), dt)
        self.last_wheel_speeds = wheel_speeds
        if len(targets):
            _, followed = gravitational_preference(targets[:, :2])
            if followed is not None:
                range_m, bearing = range_bearing(targets[followed, :2])
                self.filter.update_target(range_m, bearing, target_id=int(targets[followed, 2]))
        corrected = getattr(self.filter, "corrected_twist", None)
        self.odom_twist = corrected(wheel_speeds) if corrected else twist_from_wheel_speeds(wheel_speeds, self.geometry)
        estimate = None
        if self.filter.has_target:
            estimate = np.asarray(self.filter.target_in_robot_frame()[0][:4], float)
        t, spent["nekf_estimator"] = clock(), spent["nekf_estimator"] + clock() - t
        # local_interaction
        obstacles = measurement.points[measurement.valid]
        goal = interaction_goal_with_avoidance(
            np.array(chosen).reshape(-1, 3), target, obstacles, self.p["local_interaction"]
        )
        t, spent["local_interaction"] = clock(), spent["local_interaction"] + clock() - t
        # hybrid_servo
        row = tracked_feature(features, target)
        feature = None if row is None else (float(row["u"]), float(row["v"]), float(row["radius"]))
        out = self.servo.step(
            None if goal is None else goal[:2],
            feature,
            estimate,
            dt,
            ir_depth=ir_depth_of(target, row, self.servo.camera.mount_x),
        )
        t, spent["hybrid_servo"] = clock(), spent["hybrid_servo"] + clock() - t
        # base_driver
        setpoints = wheel_setpoints(np.asarray(out.twist, float), self.driver_geometry, self.drv.max_wheel_speed)
        torques = self.pid.step(setpoints, wheel_speeds, dt)
        spent["base_driver"] += clock() - t
        return torques


def run_floor(scenario: Scenario, ticks: int) -> dict:
    """Step the world and every robot's chain ``ticks`` times; CPU ms per tick (process time),
    and ``digest``: sha256 of every tick's robot poses and torques (pure speed work keeps it)."""
    world = World.from_scenario(scenario)
    robots = [FloorRobot(scenario, world.camera) for _ in range(world.robot_count)]
    dt = 1.0 / float(scenario.tick_rate)
    ir = scenario.ir
    torques = np.zeros((world.robot_count, 3))
    world_s = robots_s = 0.0
    digest = hashlib.sha256()
    wall = time.monotonic()
    for _ in range(ticks):
        t0 = time.process_time()
        frame = world.sense()
        t1 = time.process_time()
        for i, robot in enumerate(robots):
            torques[i] = robot.tick(frame.ir_ranges[i], frame.images[i], frame.wheel_speeds[i], ir.d_min, ir.d_max, dt)
        t2 = time.process_time()
        world.step(torques, dt, int(scenario.physics_substeps))
        t3 = time.process_time()
        world_s += (t1 - t0) + (t3 - t2)
        digest.update(world.poses().tobytes())
        digest.update(torques.tobytes())
        robots_s += t2 - t1
    n = world.robot_count
    return {
        "ticks": ticks,
        "wall_s": time.monotonic() - wall,
        "world_ms": 1e3 * world_s / ticks,
        "robot_ms": 1e3 * robots_s / ticks / n,
        "tick_ms": 1e3 * (world_s + robots_s) / ticks,
        "digest": digest.hexdigest(),
        "node_ms": {node: 1e3 * sum(r.stage_s[node] for r in robots) / ticks / n for node in NODES},
    }
