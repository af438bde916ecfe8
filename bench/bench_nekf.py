"""Benchmark: NEKF against the plain EKF and dead reckoning (issue 6; paper §6; docs/algorithms.md E).

Seeded core-only runs (no ROS) of the five cases of bench/estimation_cases.py: no model mismatch,
wheel radius 10 % off, wheel slip, a target on a circle, the swarm world's per-wheel mismatch.
For each case and estimator:

- pose RMSE: robot position error (m) in the odom frame against the truth (the world pose
  relative to the start pose), over the whole run;
- velocity RMSE: target velocity error (m/s) in base_link axes (what nekf_estimator publishes
  and the servo's feed-forward uses), over the run after a 2 s settling time;
- update time: CPU time of the calling thread per filter step (predict + update), mean over
  the run (choice: these machines are shared, so wall time measures the neighbours' load; the
  wall-clock mean is in the JSON beside it, ``*_update_wall_ms``).

Both filters get the same noise figures, core.ekf.EkfNoise's defaults (``--target-accel-std``
overrides the CV model's, 0.05 m/s^2 by default; the swarm's config/robot.yaml uses 0.3 for the
targets' wall bounces), and the NEKF its NekfConfig defaults (config/robot.yaml's nekf_estimator should match
them: wheel_weight_std 0.06 and the evidence gate's evidence_noise 30, evidence_threshold 2,
target_evidence_threshold 4; see core.nekf).

Dead reckoning: the encoder odometry alone; its target velocity is the finite difference of the
measured target positions (odometry + range/bearing) over a 1 s window (choice: no filter).

The headline ratio ``nekf_over_ekf_rmse`` per case (choice, argued): the RMSE the case's
mismatch acts on, i.e. pose RMSE for wheel_radius and slip (odometry mismatch), target velocity
RMSE for manoeuvre (target-model mismatch), pose RMSE for per_wheel, and for none the worse of the two ratios (the NEKF
must lose on neither). Every ratio is in the table and the JSON.

    .venv/bin/python bench/bench_nekf.py [--seeds 4] [--duration 60] [--hidden 8] [--target-accel-std 0.05]
        [--cases none per_wheel] [--nekf per_wheel=true evidence_noise=30]

Last stdout line: one JSON object with all figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np
from estimation_cases import CASES, CaseSettings, simulate  # bench/estimation_cases.py, beside this script

from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf
from swarm_tracking.core.geometry import rotation, wrap_angle
from swarm_tracking.core.nekf import NekfConfig, NeuralEkf
from swarm_tracking.core.omni import OmniGeometry

SETTLE = 2.0  # s before the target velocity counts
DR_WINDOW = 1.0  # s of the dead-reckoning velocity difference


def run_filter(filt, run, predict_only=False):
    """Feed one CaseRun to a filter; (poses (K,3), target estimates (K,4) in base_link, step s)."""
    ticks = len(run.measurements)
    poses, targets = np.zeros((ticks, 3)), np.full((ticks, 4), np.nan)
    elapsed = wall = 0.0
    for k in range(ticks):
        start, start_wall = time.thread_time(), time.perf_counter()
        if k > 0:
            filt.predict(run.wheel_speeds[k], run.tick)
        if not predict_only:
            filt.update_target(*run.measurements[k])
        elapsed += time.thread_time() - start
        wall += time.perf_counter() - start_wall
        poses[k] = filt.pose
        if filt.has_target:
            targets[k] = filt.target_in_robot_frame()[0]
    return poses, targets, elapsed / ticks, wall / ticks


def dead_reckoning_velocity(poses, run):
    """Target velocity in base_link axes from odometry + measurements, differenced over DR_WINDOW."""
    rho, bearing = run.measurements[:, 0], run.measurements[:, 1]
    world = np.column_stack(
        [poses[:, 0] + rho * np.cos(poses[:, 2] + bearing), poses[:, 1] + rho * np.sin(poses[:, 2] + bearing)]
    )
    lag = int(round(DR_WINDOW / run.tick))
    out = np.full((len(poses), 4), np.nan)
    for k in range(lag, len(poses)):
        v = (world[k] - world[k - lag]) / DR_WINDOW
        out[k, 2:] = rotation(poses[k, 2]).T @ v
    return out


def errors(poses, targets, run):
    pose_rmse = float(np.sqrt(np.mean(np.sum((poses[:, :2] - run.true_pose[:, :2]) ** 2, axis=1))))
    heading_rmse = float(np.sqrt(np.mean(wrap_angle(poses[:, 2] - run.true_pose[:, 2]) ** 2)))
    settle = int(round(SETTLE / run.tick))
    dv = targets[settle:, 2:] - run.true_target_base[settle:, 2:]
    velocity_rmse = float(np.sqrt(np.nanmean(np.sum(dv**2, axis=1))))
    return pose_rmse, heading_rmse, velocity_rmse


def make_filters(hidden: int, noise: EkfNoise, nekf_config: NekfConfig):
    geometry = OmniGeometry()
    return {
        "dead_reckoning": lambda: TargetTrackingEkf(geometry, noise),
        "ekf": lambda: TargetTrackingEkf(geometry, noise),
        "nekf": lambda: NeuralEkf(geometry, noise, replace(nekf_config, hidden=hidden)),
    }


def benchmark(seeds: int, duration: float, hidden: int, noise: EkfNoise, nekf_config: NekfConfig, cases=CASES):
    settings = CaseSettings(duration=duration)
    filters = make_filters(hidden, noise, nekf_config)
    results = {}
    for case in cases:
        per = {name: {"pose": [], "heading": [], "velocity": [], "step_ms": [], "step_wall_ms": []} for name in filters}
        for seed in range(seeds):
            run = simulate(case, seed, settings)
            for name, factory in filters.items():
                poses, targets, step, step_wall = run_filter(factory(), run, predict_only=(name == "dead_reckoning"))
                if name == "dead_reckoning":
                    targets = dead_reckoning_velocity(poses, run)
                p, h, v = errors(poses, targets, run)
                for key, value in (
                    ("pose", p),
                    ("heading", h),
                    ("velocity", v),
                    ("step_ms", step * 1e3),
                    ("step_wall_ms", step_wall * 1e3),
                ):
                    per[name][key].append(value)
        results[case] = {
            name: {
                k: float(np.sqrt(np.mean(np.square(v)))) if not k.startswith("step") else float(np.mean(v))
                for k, v in d.items()
            }
            for name, d in per.items()
        }
    return results


def headline(results):
    ratios = {}
    for case, r in results.items():
        pose = r["nekf"]["pose"] / r["ekf"]["pose"]
        velocity = r["nekf"]["velocity"] / r["ekf"]["velocity"]
        r["ratios"] = {"pose": pose, "velocity": velocity}
        ratios[case] = {
            "none": max(pose, velocity),
            "wheel_radius": pose,
            "slip": pose,
            "manoeuvre": velocity,
            "per_wheel": pose,
        }[case]
    return ratios


def _field(item: str):
    key, _, text = item.partition("=")
    default = getattr(NekfConfig(), key)  # AttributeError names an unknown field
    if isinstance(default, bool):
        return key, text.lower() in ("1", "true", "yes")
    return key, type(default)(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--hidden", type=int, default=NekfConfig.hidden)
    parser.add_argument("--target-accel-std", type=float, default=EkfNoise.target_accel_std)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    parser.add_argument(
        "--nekf", nargs="+", default=[], metavar="FIELD=VALUE", help="NekfConfig fields to override (per_wheel=true)"
    )
    options = parser.parse_args(argv)
    noise = EkfNoise(target_accel_std=options.target_accel_std)
    config = replace(NekfConfig(), **dict(_field(item) for item in options.nekf))
    start = time.perf_counter()
    results = benchmark(options.seeds, options.duration, options.hidden, noise, config, options.cases)
    ratios = headline(results)
    print(
        f"NEKF benchmark: {options.seeds} seeds x {options.duration:.0f} s per case, hidden {options.hidden}, "
        f"{time.perf_counter() - start:.1f} s wall"
    )
    print(
        f"{'case':<13}{'estimator':<16}{'pose RMSE m':>12}{'heading rad':>12}"
        f"{'vel RMSE m/s':>13}{'step ms':>9}{'wall ms':>9}"
    )
    for case, r in results.items():
        for name in ("dead_reckoning", "ekf", "nekf"):
            e = r[name]
            print(
                f"{case:<13}{name:<16}{e['pose']:>12.4f}{e['heading']:>12.4f}{e['velocity']:>13.4f}{e['step_ms']:>9.3f}{e['step_wall_ms']:>9.3f}"
            )
        print(f"{'':<13}{'nekf / ekf':<16}{r['ratios']['pose']:>12.3f}{'':>12}{r['ratios']['velocity']:>13.3f}")
    nekf_ms = float(np.mean([r["nekf"]["step_ms"] for r in results.values()]))
    print(
        "headline nekf/ekf RMSE: "
        + ", ".join(f"{k} {v:.3f}" for k, v in ratios.items())
        + f"; NEKF step {nekf_ms:.3f} ms CPU"
    )
    summary = {
        "seeds": options.seeds,
        "duration_s": options.duration,
        "hidden": options.hidden,
        "nekf_overrides": options.nekf,
        "target_accel_std": options.target_accel_std,
        "nekf_over_ekf_rmse": ratios,
        "nekf_update_ms": nekf_ms,
        "nekf_update_wall_ms": float(np.mean([r["nekf"]["step_wall_ms"] for r in results.values()])),
        "ekf_update_ms": float(np.mean([r["ekf"]["step_ms"] for r in results.values()])),
        "cases": {
            case: {name: r[name] for name in ("dead_reckoning", "ekf", "nekf")} | {"ratios": r["ratios"]}
            for case, r in results.items()
        },
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
