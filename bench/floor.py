"""The floor of bench_scale (issue 9 §2): the world and the eight nodes' core work for N robots,
stepped in one Python process without ROS (no rclpy context, no DDS, no executor, no messages).

Per tick, as the graph does it: ``World.sense`` (IR sweep, camera images, encoders), then for each
robot the core calls of its eight nodes in the chain's order, fed with what the upstream node
would have published (each node joins its inputs by exact stamp in lockstep, so every input is
of the same tick):

    ir_scanner   measurement_arrays + update_measurement + edge_gradient
    camera       vision.detect_targets + nodes.camera.features_of
    observation  measurement_arrays + locate_targets + recognise
    nekf_estimator  filter.predict + gravitational_preference + update_target + corrected_twist
    target_tracker  choose_neighbours (heading from the estimator's odometry of this tick)
    local_interaction  nodes.local_interaction.interaction_goal_with_avoidance
    hybrid_servo  HybridServo.step (tracked feature, IR depth: the node's helpers)
    base_driver  wheel_setpoints + WheelPid.step

then ``World.step`` with every robot's torques. Parameters are the graph's: config/robot.yaml
merged with what the launcher derives from the scenario (launcher.plan.robot_parameters).
The node modules are imported for their message-free helpers only: each node's "parameters ->
core config" function (nodes.observation.observation_params, nodes.hybrid_servo.servo_from_parameters,
...), so the floor cannot drift from what the nodes build.

    python bench/floor.py [--scenario default] [--robots 7] [--ticks 100] [--seed 1] [--ground-truth FILE.npz]

prints per-node CPU ms per robot per tick, then as its last line
``{"robots": .., "ticks": .., "robot_ms": .., "world_ms": .., "tick_ms": .., "node_ms": {..}, "digest": ..,
"ground_truth_sha256": ..}``. ``ground_truth_sha256`` is world_sim's digest of the same run (its
``summary.json``): a lockstep run of the graph for as many ticks must give the same
(test/test_floor_matches_graph.py). ``--ground-truth`` writes the ground truth of every stamp
(``robots`` (T, N, 3), ``targets`` (T, M, 3), ``stamp_ns`` (T,)), to compare with a bag's
/world/robots tick by tick.

What the floor leaves out, and the graph pays: message construction and parsing, DDS
(serialisation, shared memory, discovery), executors and joins, input checks, diagnostics,
TF, servo/status, ground-truth topics, markers, the recorder.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import time
from types import SimpleNamespace

import numpy as np

from swarm_tracking.core import vision
from swarm_tracking.core.base_control import wheel_setpoints
from swarm_tracking.core.camera import CameraIntrinsics, PinholeCamera
from swarm_tracking.core.config_files import node_parameter_defaults, node_section
from swarm_tracking.core.estimator_tick import EstimatorTick, make_filter
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds
from swarm_tracking.core.run_summary import GroundTruthDigest
from swarm_tracking.core.scenario import Scenario
from swarm_tracking.core.tracking import target_assignment
from swarm_tracking.core.world import World
from swarm_tracking.launcher.plan import robot_parameters
from swarm_tracking.nodes.base_driver import wheel_pid
from swarm_tracking.nodes.camera import features_of
from swarm_tracking.nodes.hybrid_servo import ir_depth_of, servo_from_parameters, tracked_feature
from swarm_tracking.nodes.ir_scanner import updated_scan
from swarm_tracking.nodes.local_interaction import interaction_goal_with_avoidance
from swarm_tracking.nodes.observation import observation_params, observe_scan
from swarm_tracking.nodes.target_tracker import decide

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
    """One robot's eight nodes as core objects, with the state each node keeps between ticks.

    Each node's core config comes from the node module's own "parameters -> config" function
    (observation_params, make_filter, servo_from_parameters, wheel_pid, ...), so the floor runs
    what the graph runs.
    """

    def __init__(self, scenario: Scenario, camera: PinholeCamera, overrides: dict[str, dict] | None = None):
        self.p = {node: node_params(node, scenario) for node in NODES}
        for node, values in (overrides or {}).items():  # before the configs below are built from them
            if node not in self.p:
                raise ValueError(f"unknown node {node!r}")
            for name, value in values.items():
                if not hasattr(self.p[node], name):
                    raise ValueError(f"{node} has no parameter {name!r}")
                setattr(self.p[node], name, value)
        self.stage_s = dict.fromkeys(NODES, 0.0)  # CPU seconds spent in each node's core work
        cam, est = self.p["camera"], self.p["nekf_estimator"]
        self.intrinsics = CameraIntrinsics.from_camera_info(
            [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0],
            camera.width,
            camera.height,
            cam.camera_mount_x,
            cam.camera_mount_z,
        )
        self.observation_params = observation_params(self.p["observation"])
        self.geometry = OmniGeometry(est.wheel_radius, est.wheel_distance)
        self.filter = make_filter(est.filter, vars(est))  # nekf imports torch
        # the plain EKF the node runs beside the NEKF on the same inputs (never for control)
        self.shadow = make_filter("ekf", vars(est)) if est.filter == "nekf" and est.shadow_ekf else None
        self.filters = [self.filter] if self.shadow is None else [self.filter, self.shadow]
        self.estimator_tick = EstimatorTick()
        self.servo = servo_from_parameters(self.p["hybrid_servo"], camera.width, camera.height, camera.fx)
        # target_tracker's and nekf_estimator's assignments step on the same inputs: one stands for both
        tracker = self.p["target_tracker"]
        self.assignment = target_assignment(tracker.target_choice, tracker.target_memory, tracker.assignment_hysteresis)
        self.pid = wheel_pid(self.p["base_driver"])

    def tick(
        self,
        stamp_ns: int,
        sweep: np.ndarray,
        image: np.ndarray,
        wheel_speeds: np.ndarray,
        d_min: float,
        d_max: float,
        dt: float,
    ):
        """One tick of the chain: the robot's sensors in, its wheel torques (3,) out."""
        clock, spent = time.process_time, self.stage_s
        t = clock()
        # ir_scanner
        updated, _ = updated_scan(np.asarray(sweep, np.float64), d_min, d_max, self.p["ir_scanner"])
        scan = np.where(updated.valid, updated.distances, 0.0).astype(np.float32).astype(np.float64)
        t, spent["ir_scanner"] = _lap(clock, t, spent["ir_scanner"])
        # camera
        cam = self.p["camera"]
        detections = vision.detect_targets(image, self.intrinsics, min_area_px=cam.min_area_px)
        features = features_of(detections, self.intrinsics, cam.target_radius)
        t, spent["camera"] = _lap(clock, t, spent["camera"])
        # observation
        result, located = observe_scan(scan, d_min, d_max, features, self.observation_params)
        measurement, centres = result.measurement, result.robot_centres
        targets = np.column_stack([located.positions, np.asarray(located.class_ids, float)]).reshape(-1, 3)
        t, spent["observation"] = _lap(clock, t, spent["observation"])
        # nekf_estimator (and its shadow EKF)
        flagged = np.column_stack([targets, located.occluded]) if len(targets) else targets  # + occlusion flag
        followed = None
        if self.assignment is not None:  # targets: the assigned one appended when remembered only
            targets, followed = self.assignment.step(stamp_ns, targets, centres)
        self.estimator_tick.step(self.filters, stamp_ns, wheel_speeds, flagged, followed)
        corrected = getattr(self.filter, "corrected_twist", None)
        odom_twist = corrected(wheel_speeds) if corrected else twist_from_wheel_speeds(wheel_speeds, self.geometry)
        if self.assignment is not None:
            self.assignment.record_twist(odom_twist)
        estimate = velocity_covariance = None
        if self.filter.has_target:
            state, covariance = self.filter.target_in_robot_frame()
            estimate = np.asarray(state[:4], float)
            velocity_covariance = np.asarray(covariance[2:4, 2:4], float)
        t, spent["nekf_estimator"] = _lap(clock, t, spent["nekf_estimator"])
        # target_tracker: the graph joins odom by exact stamp, so the heading comes from the estimator's
        # odometry of this very tick (the estimator needs the wheels and observation's outputs, not the tracker)
        odom = (np.r_[0.0, 0.0, 0.0, odom_twist], None)
        decision = decide(np.asarray(centres).reshape(-1, 2), targets, odom, self.p["target_tracker"], followed)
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
        t, spent["target_tracker"] = _lap(clock, t, spent["target_tracker"])
        # local_interaction
        obstacles = measurement.points[measurement.valid]
        goal = interaction_goal_with_avoidance(
            np.array(chosen).reshape(-1, 3),
            target,
            obstacles,
            self.p["local_interaction"],
            None if estimate is None else estimate[2:4],
        )
        t, spent["local_interaction"] = _lap(clock, t, spent["local_interaction"])
        # hybrid_servo
        row = tracked_feature(features, target)
        feature = None if row is None else (float(row["u"]), float(row["v"]), float(row["radius"]))
        out = self.servo.step(
            None if goal is None else goal[:2],
            feature,
            estimate,
            dt,
            ir_depth=ir_depth_of(target, row, self.servo.camera.mount_x),
            velocity_covariance=velocity_covariance,
            measured_yaw_rate=float(odom_twist[2]),
            target_position=None if target is None else target[:2],
        )
        t, spent["hybrid_servo"] = _lap(clock, t, spent["hybrid_servo"])
        # base_driver
        setpoints = wheel_setpoints(
            np.asarray(out.twist, float), self.pid.geometry, self.p["base_driver"].max_wheel_speed
        )
        torques = self.pid.step(setpoints, wheel_speeds, dt)
        spent["base_driver"] += clock() - t
        return torques


def _lap(clock, start: float, total: float) -> tuple[float, float]:
    """(now, total + now - start): one clock reading closes a stage and opens the next."""
    now = clock()
    return now, total + now - start


def ground_truth(world: World) -> tuple[np.ndarray, np.ndarray]:
    """What world_sim publishes on /world/robots and /world/targets (and hashes) at a tick: robot
    poses (N, 3) x, y, yaw and targets (M, 3) x, y, heading of motion."""
    target_xy, target_v = world.targets_at()
    yaw = np.arctan2(target_v[:, 1], target_v[:, 0]) if len(target_v) else np.zeros(0)
    return world.poses(), (np.column_stack([target_xy, yaw]) if len(yaw) else np.zeros((0, 3)))


def run_floor(scenario: Scenario, ticks: int, per_tick: bool = False) -> dict:
    """Step the world and every robot's chain ``ticks`` times; CPU ms per tick (process time),
    ``digest``: sha256 of every tick's robot poses and torques (pure speed work keeps it), and
    ``ground_truth_sha256``: world_sim's digest of the same ticks (core.run_summary.GroundTruthDigest
    over the ground truth of every tick's stamp, then the final state), which a lockstep run of the
    graph for ``ticks`` ticks must reproduce. ``per_tick``: also ``robots`` (ticks + 1, N, 3) and
    ``targets`` (ticks + 1, M, 3), the ground truth at each stamp, as a bag's /world/robots has it
    (a robot added mid-run NaN before it enters), ``min_clearances`` (ticks, 3) after each step (world_sim's
    MinClearance order), the stepped ``world`` (its contact counters), ``fault_applied_tick`` per scenario
    fault and ``dead_ns`` (killed robot -> simulated ns of its death), what world_sim's summary says.

    The scenario's faults (kill, freeze, add, ...) are applied as world_sim applies them: ``World.begin_tick``
    before the tick's sensors, a killed or frozen robot's torques masked by ``World.step``, an added robot's
    chain started at its tick (test/test_fault_recovery.py checks a kill and a freeze against the graph bit for
    bit)."""
    world = World.from_scenario(scenario)
    robots = [FloorRobot(scenario, world.camera) for _ in range(world.robot_count)]
    dt = 1.0 / float(scenario.tick_rate)
    # the sweep's limits as the graph's nodes read them: LaserScan.range_min/max are float32
    d_min, d_max = (float(np.float32(limit)) for limit in (scenario.ir.d_min, scenario.ir.d_max))
    torques = np.zeros((world.robot_count, 3))
    world_s = robots_s = 0.0
    digest = hashlib.sha256()
    truth = GroundTruthDigest()
    truth_robots, truth_targets = [], []
    applied: list[int | None] = [None] * len(scenario.faults)
    dead_ns: dict[int, int] = {}
    gaps = []
    wall = time.monotonic()
    tick_ns = round(1e9 * dt)
    for tick in range(ticks):
        if world.faults is not None:  # as world_sim.apply_faults, before the tick's sensors
            for index in world.begin_tick(tick):
                applied[index] = tick
                if scenario.faults[index].kind == "kill":  # the barrier's kill: dead from this tick
                    for r in scenario.faults[index].robot_indices:
                        dead_ns.setdefault(r, tick * tick_ns)
            while len(robots) < world.robot_count:  # an add fault: the new robot's nodes start now
                robots.append(FloorRobot(scenario, world.camera))
                torques = np.vstack([torques, np.zeros((1, 3))])
        robots_gt, targets_gt = ground_truth(world)  # world_sim publishes it with the tick's sensors
        truth.update(robots_gt, targets_gt)
        if per_tick:
            truth_robots.append(robots_gt)
            truth_targets.append(targets_gt)
        t0 = time.process_time()
        frame = world.sense()
        t1 = time.process_time()
        for i, robot in enumerate(robots):
            torques[i] = robot.tick(
                tick * tick_ns, frame.ir_ranges[i], frame.images[i], frame.wheel_speeds[i], d_min, d_max, dt
            )
        t2 = time.process_time()
        world.step(torques, dt, int(scenario.physics_substeps))
        t3 = time.process_time()
        world_s += (t1 - t0) + (t3 - t2)
        if per_tick:
            gaps.append(world.min_clearances())
        digest.update(world.poses().tobytes())
        digest.update(torques.tobytes())
        robots_s += t2 - t1
    robots_gt, targets_gt = ground_truth(world)  # the final state, as world_sim publishes it
    truth.update(robots_gt, targets_gt)
    n = world.robot_count
    extra = {}
    if per_tick:
        extra = {
            "robots": _padded([*truth_robots, robots_gt]),
            "targets": np.array([*truth_targets, targets_gt]),
            "min_clearances": np.array(gaps).reshape(-1, 3),
            "world": world,
            "fault_applied_tick": applied,
            "dead_ns": dead_ns,
        }
    return {
        "ticks": ticks,
        "wall_s": time.monotonic() - wall,
        "world_ms": 1e3 * world_s / ticks,
        "robot_ms": 1e3 * robots_s / ticks / n,
        "tick_ms": 1e3 * (world_s + robots_s) / ticks,
        "digest": digest.hexdigest(),
        "ground_truth_sha256": truth.hexdigest(),
        "node_ms": {node: 1e3 * sum(r.stage_s[node] for r in robots) / ticks / n for node in NODES},
        **extra,
    }


def _padded(poses: list[np.ndarray]) -> np.ndarray:
    """(T, N, 3) of per-tick (N_t, 3) poses, a robot added mid-run NaN before it enters (as the
    report reads a bag's /world/robots)."""
    width = max(len(p) for p in poses)
    return np.array([np.vstack([p, np.full((width - len(p), 3), np.nan)]) for p in poses]).reshape(len(poses), -1, 3)


def main() -> None:
    from swarm_tracking.core.scenario import load_scenario

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, default=None, help="robot count (default: the scenario's)")
    parser.add_argument("--ticks", type=int, default=100, help="ticks to step (default 100, 5 s simulated)")
    parser.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    parser.add_argument("--scenario", default="default", help="scenario name or YAML path (default 'default')")
    parser.add_argument(
        "--ground-truth", metavar="FILE.npz", help="write the ground truth of every stamp (robots, targets, stamp_ns)"
    )
    options = parser.parse_args()
    overrides = {"seed": options.seed} | ({} if options.robots is None else {"robots.count": options.robots})
    scenario = load_scenario(options.scenario, overrides)
    result = run_floor(scenario, options.ticks, per_tick=bool(options.ground_truth))
    if options.ground_truth:
        tick_ns = round(1e9 / float(scenario.tick_rate))
        robots, targets = result.pop("robots"), result.pop("targets")
        np.savez(options.ground_truth, robots=robots, targets=targets, stamp_ns=tick_ns * np.arange(len(robots)))
    robots = scenario.robots.count
    print(
        f"floor: {options.scenario}, {robots} robots, {options.ticks} ticks, seed {options.seed} (CPU ms, process time)"
    )
    print(f"{'node':<18} {'ms/robot/tick':>14}")
    for node, ms in result["node_ms"].items():
        print(f"{node:<18} {ms:>14.3f}")
    print(f"{'robot chain':<18} {result['robot_ms']:>14.3f}")
    print(f"{'world (per tick)':<18} {result['world_ms']:>14.3f}")
    print(f"{'whole tick':<18} {result['tick_ms']:>14.3f}")
    print(json.dumps({"robots": robots, "seed": options.seed, **result}))


if __name__ == "__main__":
    main()
