"""Servo benchmark (issue 5; paper §5, eq. 2, Figs. 14-15; docs/algorithms.md D): one robot, one target.

A core-only closed loop, no ROS: the simulated world (core.world: Table 1 dynamics, wheel
torques, noisy IR and encoders, rendered camera images) -> target detection in the pixels
(core.vision) -> the IR range at the target's bearing (core.observation.locate_targets) -> the
plain EKF of the estimator (core.ekf, the `tracking/target_estimate` it publishes) -> the servo
(core.servo.HybridServo) -> wheel PID (core.base_control) -> world. The same chain as the nodes,
tick for tick (sensors of tick k -> command held over k..k+1).

Runs: a target moving at constant velocity (a straight line) and one on a circle; strategies
pure IBVS (eq. 2), pure PBVS and hybrid; each with and without the feed-forward v_p_hat (for
PBVS / hybrid "with" also feeds v_p_hat into the translation). The robot's task (choice, a
single robot has no swarm goal): keep the target ``desired_range`` straight ahead. IBVS servoes
s_d = (0, y_d(desired_range)); PBVS / hybrid get the goal r_ti = p_hat - d* p_hat / |p_hat| from
the estimate, i.e. the point d* short of the target, as the local interaction would hand it.

Per run (from ground truth, not from what the servo believes):
- steady-state feature error: the image of the target centre (noise-free projection) minus
  s_d over the last ``--steady`` seconds: "lag" = |mean error vector| (the systematic part the
  feed-forward removes) and its RMS; px;
- range error: mean and RMS of |p| - d* over the same window, m;
- settling time: first time after which the feature error stays below 3 px and the range error
  below 0.1 m to the end (NaN: never).
``ibvs_ff_lag_ratio`` = lag without / lag with feed-forward, IBVS on the constant-velocity
target (issue 5 asks >= 10); same for hybrid and PBVS, ``*_circle`` on the circle, and
``*_rms_ratio*`` the same with the RMS error (noise included).

    .venv/bin/python bench/bench_servo.py [--duration 60] [--figures DIR]

Prints a table, and as the very last line one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from swarm_tracking.core import vision
from swarm_tracking.core.base_control import WheelPid, wheel_setpoints
from swarm_tracking.core.config_files import node_parameter_defaults
from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf, range_bearing
from swarm_tracking.core.observation import locate_targets, measurement_arrays, update_measurement
from swarm_tracking.core.scenario import Target, load_scenario
from swarm_tracking.core.servo import (
    DepthObserver,
    HybridServo,
    ServoConfig,
    feature_velocity_of_target,
    project_point,
)
from swarm_tracking.core.world import World

TARGETS = {
    # robot at (4, 10) facing +x; target 1.3 m ahead and a little to the left
    "line": dict(
        robot=[4.0, 10.0, 0.0], trajectory={"type": "line", "start": [5.2, 10.5], "velocity": [0.12, 0.09]}
    ),  # 0.15 m/s
    "circle": dict(
        robot=[10.0, 6.0, 1.2],
        trajectory={
            "type": "circle",
            "center": [10.0, 10.0],
            "radius": 2.5,
            "speed": 0.15,
            "phase": -1.9,
            "clockwise": False,
        },
    ),
}
STRATEGIES = ("ibvs", "pbvs", "hybrid")


def defaults(node: str) -> dict:
    return {k: v for k, (v, _, _) in node_parameter_defaults(node).items()}


def make_servo(camera, strategy: str, feedforward: bool, desired_range: float) -> HybridServo:
    p = defaults("hybrid_servo")  # config/robot.yaml: the node's section over the common /** keys
    observer = DepthObserver(
        process_std=p["depth_process_std"], ir_std=p["depth_ir_std"], radius_std_px=p["depth_radius_std_px"]
    )
    config = ServoConfig(
        camera,
        position_gain=p["position_gain"],
        max_speed=p["max_speed"],
        ibvs_gain=p["ibvs_gain"],
        bearing_gain=p["bearing_gain"],
        max_yaw_rate=p["max_yaw_rate"],
        search_yaw_rate=p["search_yaw_rate"],
        margin_enter_px=p["margin_enter_px"],
        margin_exit_px=p["margin_exit_px"],
        min_dwell_ticks=p["min_dwell_ticks"],
        lost_after_ticks=p["lost_after_ticks"],
        memory_ticks=p["memory_ticks"],
        target_radius=p["target_radius"],
        strategy=strategy,
        feedforward=feedforward,
        translation_feedforward=feedforward,
        desired_range=desired_range,
        gain_at_infinity=p["ibvs_gain_at_infinity"] if p["ibvs_gain_at_infinity"] >= 0 else None,
        gain_slope=p["ibvs_gain_slope"],
    )
    return HybridServo(config, depth_observer=observer)


def run(
    target: str, strategy: str, feedforward: bool, duration: float = 60.0, desired_range: float = 1.0, seed: int = 1
) -> dict:
    """One closed-loop run; returns per-tick series (numpy arrays) by name."""
    spec = TARGETS[target]
    scenario = load_scenario(
        "default",
        {
            "robots.count": 1,
            "targets.count": 1,
            "arena.width": 20.0,
            "arena.height": 20.0,
            "duration": duration,
            "seed": seed,
        },
    )
    scenario = dataclasses.replace(  # a hand-placed robot and this target's path (not re-validated)
        scenario,
        robots=dataclasses.replace(scenario.robots, placement="explicit", poses=(tuple(spec["robot"]),)),
        targets=(Target.from_dict({**scenario.targets[0].to_dict(), "trajectory": dict(spec["trajectory"])}),),
    )
    world = World.from_scenario(scenario)
    camera, robot = world.camera, scenario.robot
    dt = 1.0 / scenario.tick_rate
    substeps = int(scenario.physics_substeps)
    target_radius = float(scenario.targets[0].radius)
    target_class = int(world.target_class[0])

    est = defaults("nekf_estimator")
    ekf = TargetTrackingEkf(
        world.geometry,
        EkfNoise(
            wheel_speed_std=est["wheel_speed_std"],
            target_accel_std=est["target_accel_std"],
            range_std=est["range_std"],
            bearing_std=est["bearing_std"],
        ),
        reinit_after=est["lost_after"],
    )
    obs, scan = defaults("observation"), defaults("ir_scanner")
    pid = WheelPid.from_robot_config(robot.to_dict(), world.geometry)
    servo = make_servo(camera, strategy, feedforward, desired_range)
    ir = scenario.ir

    rows = []
    last_speeds = np.zeros(3)
    ticks = int(round(duration / dt))
    for k in range(ticks):
        t = k * dt
        frame = world.sense()
        # camera node: detections; observation: the IR range at the target's bearing
        detections = [
            d for d in vision.detect_targets(frame.images[0], camera, min_area_px=6) if d.class_id == target_class
        ]
        measurement = update_measurement(
            measurement_arrays(frame.ir_ranges[0], ir.d_min, ir.d_max),
            scan["calibration_offset"],
            scan["calibration_scale"],
            ir.d_min,
            ir.d_max,
            scan["dropout_fill_tolerance"],
        )
        feature = ir_depth = None
        tracked = None
        if detections:
            d = max(detections, key=lambda d: d.area)
            centre = vision.target_position_from_feature(d.u, d.v, max(d.radius, 1e-3), target_radius, camera)
            located = locate_targets(
                [math.atan2(centre[1], centre[0])],
                [math.hypot(centre[0], centre[1])],
                measurement.distances,
                measurement.angles,
                [target_class],
                obs["target_ir_radius"],
                obs["target_range_tolerance"],
                obs["target_cell_tolerance"],
            )
            tracked = located.positions[0]
            feature = (d.u, d.v, d.radius)
            if located.from_ir[0]:
                ir_depth = float(tracked[0] - camera.mount_x)
        # estimator
        speeds = frame.wheel_speeds[0]
        if k > 0:
            ekf.predict(0.5 * (speeds + last_speeds), dt)
        last_speeds = speeds
        if tracked is not None:
            ekf.update_target(*range_bearing(tracked), target_id=target_class)
        estimate = ekf.target_in_robot_frame()[0] if ekf.has_target else None
        # the swarm goal stand-in: d* short of the estimated target
        goal = None
        if estimate is not None and strategy != "ibvs":
            p = estimate[:2]
            goal = p - desired_range * p / max(np.linalg.norm(p), 1e-6)
        out = servo.step(goal, feature, estimate, dt, ir_depth=ir_depth)
        torques = pid.step(wheel_setpoints(out.twist, world.geometry, robot.max_wheel_speed), speeds, dt)

        # ground truth of this tick
        pose = world.poses()[0]
        target_xy, target_v = world.targets_at()
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rel = np.array([[c, s], [-s, c]]) @ (target_xy[0] - pose[:2])
        v_true = np.array([[c, s], [-s, c]]) @ target_v[0]
        x, y, z = project_point(np.r_[rel, target_radius], camera)
        vp_true = (
            camera.fx * feature_velocity_of_target(x, y, z, camera.mount_x, v_true) if z > 0.05 else np.full(2, np.nan)
        )
        rows.append(
            dict(
                t=t,
                u=camera.fx * x,
                v=camera.fx * y,
                range=float(np.hypot(*rel)),
                depth_true=z,
                depth=out.depth,
                mode=out.mode,
                depth_source=out.depth_source,
                error_px=out.error_px,
                vp_true_x=v_true[0],
                vp_true_y=v_true[1],
                vp_hat_x=out.vp_hat[0],
                vp_hat_y=out.vp_hat[1],
                vpi_true_u=vp_true[0],
                vpi_true_v=vp_true[1],
                vpi_hat_u=out.vp_image_hat[0],
                vpi_hat_v=out.vp_image_hat[1],
                seen=feature is not None,
            )
        )
        world.step(torques[None, :], dt, substeps)
    series = {key: np.array([r[key] for r in rows]) for key in rows[0]}
    series["v_d"] = camera.fx * servo.desired_y
    series["switches"] = servo.switch_count
    return series


def metrics(series: dict, desired_range: float, steady: float) -> dict:
    t = series["t"]
    e = np.column_stack([series["u"], series["v"] - series["v_d"]])
    e = np.where(np.isfinite(e), e, 80.0)  # out of view: counted as a large error
    norm = np.hypot(e[:, 0], e[:, 1])
    range_err = series["range"] - desired_range
    window = t >= t[-1] - steady
    settled = (norm < 3.0) & (np.abs(range_err) < 0.1)
    unsettled = np.flatnonzero(~settled)
    if not len(unsettled):
        settling = 0.0
    elif unsettled[-1] == len(t) - 1:
        settling = math.nan
    else:
        settling = float(t[unsettled[-1] + 1])
    modes = series["mode"][window]
    return dict(
        lag_px=float(np.linalg.norm(e[window].mean(axis=0))),
        rms_px=float(np.sqrt(np.mean(norm[window] ** 2))),
        range_err_m=float(np.mean(range_err[window])),
        range_rms_m=float(np.sqrt(np.mean(range_err[window] ** 2))),
        settling_s=settling,
        seen=float(np.mean(series["seen"])),
        main_mode=max(set(modes.tolist()), key=modes.tolist().count),
        switches=int(series["switches"]),
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    parser.add_argument(
        "--steady", type=float, default=20.0, help="steady-state window: the last seconds of a run (default 20)"
    )
    parser.add_argument("--desired-range", type=float, default=1.0, help="target distance to keep, m (default 1.0)")
    parser.add_argument(
        "--figures", type=Path, default=None, help="write sample PNGs (Fig. 15, feature error) into this directory"
    )
    parser.add_argument("--targets", nargs="+", default=list(TARGETS), choices=list(TARGETS))
    parser.add_argument("--strategies", nargs="+", default=list(STRATEGIES), choices=list(STRATEGIES))
    options = parser.parse_args(argv)

    results, all_series = {}, {}
    start = time.perf_counter()
    for target in options.targets:
        for strategy in options.strategies:
            for ff in (False, True):
                name = f"{target}/{strategy}/{'ff' if ff else 'no_ff'}"
                series = run(target, strategy, ff, options.duration, options.desired_range)
                all_series[name] = series
                results[name] = metrics(series, options.desired_range, options.steady)
    wall = time.perf_counter() - start

    print(
        f"servo benchmark: one robot, one target, {options.duration:.0f} s per run, steady state = last "
        f"{options.steady:.0f} s, "
        f"desired range {options.desired_range} m ({len(results)} runs, {wall:.1f} s wall)"
    )
    header = (
        f"{'run':<24} {'lag px':>8} {'rms px':>8} {'range m':>8} {'rng rms':>8} {'settle s':>9} "
        f"{'seen':>6} {'mode':>7} {'switch':>6}"
    )
    print(header)
    print("-" * len(header))
    for name, m in results.items():
        print(
            f"{name:<24} {m['lag_px']:8.3f} {m['rms_px']:8.3f} {m['range_err_m']:+8.3f} {m['range_rms_m']:8.3f} "
            f"{m['settling_s']:9.2f} {m['seen']:6.2f} {m['main_mode']:>7} {m['switches']:6d}"
        )
    summary = {}
    for target in options.targets:
        for strategy in options.strategies:
            no_ff, ff = results.get(f"{target}/{strategy}/no_ff"), results.get(f"{target}/{strategy}/ff")
            if no_ff and ff:
                suffix = "" if target == "line" else f"_{target}"
                summary[f"{strategy}_ff_lag_ratio{suffix}"] = no_ff["lag_px"] / max(ff["lag_px"], 1e-9)
                summary[f"{strategy}_ff_rms_ratio{suffix}"] = no_ff["rms_px"] / max(ff["rms_px"], 1e-9)
    print()
    for key, value in summary.items():
        print(f"{key:<32} {value:8.1f}")

    if options.figures is not None:
        from swarm_tracking.report.servo_figures import plot_feature_error, plot_feature_velocity

        options.figures.mkdir(parents=True, exist_ok=True)
        panels = []
        for name in ("line/ibvs/ff", "line/hybrid/ff", "circle/hybrid/ff"):
            if name in all_series:
                s = all_series[name]
                panels.append(
                    dict(
                        label=f"{name} target",
                        t=s["t"],
                        vp_true=np.column_stack([s["vpi_true_u"], s["vpi_true_v"]]),
                        vp_hat=np.column_stack([s["vpi_hat_u"], s["vpi_hat_v"]]),
                        velocity_true=np.column_stack([s["vp_true_x"], s["vp_true_y"]]),
                        velocity_hat=np.column_stack([s["vp_hat_x"], s["vp_hat_y"]]),
                    )
                )
        if panels:
            plot_feature_velocity(
                options.figures / "servo_fig15_feature_velocity.png",
                panels,
                "Fig. 15: point feature velocity v_p and its estimate v_p_hat (bench_servo, one robot)",
            )
        error_panels = []
        for target in options.targets:
            names = [n for n in all_series if n.startswith(target + "/")]
            if names:
                colours, styles = {}, {}
                for n in names:
                    strategy, ff = n.split("/")[1:]
                    colours[n] = {"ibvs": "tab:blue", "pbvs": "tab:orange", "hybrid": "tab:green"}[strategy]
                    styles[n] = "-" if ff == "ff" else "--"
                errors = {n: np.hypot(all_series[n]["u"], all_series[n]["v"] - all_series[n]["v_d"]) for n in names}
                error_panels.append(
                    dict(
                        label=f"{target} target: ground-truth image error of the target centre "
                        "(solid: ff, dashed: no ff)",
                        t=all_series[names[0]]["t"],
                        errors=errors,
                        colours=colours,
                        styles=styles,
                    )
                )
        if error_panels:
            plot_feature_error(
                options.figures / "servo_feature_error.png",
                error_panels,
                "Image feature error |s - s_d| over time, with and without feed-forward (bench_servo)",
            )
        print(f"figures written to {options.figures}")

    record = {
        **{k: round(v, 3) for k, v in summary.items()},
        "runs": {
            name: {
                k: (round(v, 4) if isinstance(v, float) and math.isfinite(v) else (None if isinstance(v, float) else v))
                for k, v in m.items()
            }
            for name, m in results.items()
        },
        "duration_s": options.duration,
        "steady_s": options.steady,
        "wall_s": round(wall, 1),
    }
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())
