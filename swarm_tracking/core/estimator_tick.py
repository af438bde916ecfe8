"""What nekf_estimator does with one tick's inputs, for any number of filters (docs/algorithms.md E).

One home for the node (swarm_tracking.nodes.nekf_estimator: the configured filter and its shadow
EKF) and for offline replays of a recorded run's inputs (bench/nekf_replay.py), so that a replay
feeds a filter exactly what the node fed it.

Per tick: predict over the interval since the last tick with the *mean* of the encoder speeds at
both ends (encoders give instantaneous speeds: their mean over the interval is the better input);
then, if the observation function saw targets, update with the range and bearing of the one the
tracker follows (the largest 1/d^2 preference, core.tracking.gravitational_preference, or the target
core.tracking.TargetAssignment gives this robot: ``followed``), its class id as the filter's target
identity, and its occlusion flag (A.5 "Occlusion": a neighbour on its line of sight; the filter's
``occluded_measurement`` says what that changes, docs/algorithms.md E).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf, range_bearing
from swarm_tracking.core.omni import OmniGeometry
from swarm_tracking.core.tracking import gravitational_preference


def make_filter(kind: str, params: Mapping, **nekf_overrides) -> TargetTrackingEkf:
    """The estimator's filter from nekf_estimator's parameters (config/robot.yaml names):
    ``nekf`` the NeuralEkf (imports torch), ``ekf`` the plain EKF. ``nekf_overrides``: further
    NekfConfig fields (replays that try settings the node does not expose)."""
    geometry = OmniGeometry(params["wheel_radius"], params["wheel_distance"])
    # the occlusion keys are absent from older parameter sets (replays of recorded runs): then the
    # filter's own defaults, the behaviour before the flag
    ekf_kwargs = {"reinit_after": params["lost_after"]}
    for key in ("occluded_measurement", "occluded_noise_scale"):
        if key in params:
            ekf_kwargs[key] = params[key]
    noise = EkfNoise(
        wheel_speed_std=params["wheel_speed_std"],
        target_accel_std=params["target_accel_std"],
        range_std=params["range_std"],
        bearing_std=params["bearing_std"],
    )
    if kind == "ekf":
        return TargetTrackingEkf(geometry, noise, **ekf_kwargs)
    if kind != "nekf":
        raise ValueError(f"filter must be 'nekf' or 'ekf', got {kind!r}")
    from swarm_tracking.core.nekf import NekfConfig, NeuralEkf  # imports torch

    config = NekfConfig(
        hidden=params["hidden"],
        weight_noise=params["weight_noise"],
        wheel_weight_std=params["wheel_weight_std"],
        target_weight_std=params["target_weight_std"],
        seed=params["network_seed"],
        **{
            "per_wheel": bool(params.get("per_wheel_network", False)),
            "per_target": bool(params.get("per_target_network", False)),
            **nekf_overrides,
        },
    )
    return NeuralEkf(geometry, noise, config, **ekf_kwargs)


class EstimatorTick:
    """The previous tick's stamp and wheel speeds, and the per-tick step of the filters."""

    def __init__(self) -> None:
        self.last_stamp_ns: int | None = None
        self.last_wheel_speeds = np.zeros(3)

    def step(
        self,
        filters: Sequence[TargetTrackingEkf],
        stamp_ns: int,
        wheel_speeds: np.ndarray | None,
        targets: np.ndarray | None,
        followed: int | None = None,
    ) -> np.ndarray:
        """Advance every filter to ``stamp_ns`` on the same inputs; returns the wheel speeds used.

        wheel_speeds (3,) rad/s (None: this tick had none, the last ones hold); targets (n, 3)
        x, y in base_link and the class id, or (n, 4) with the occlusion flag (nonzero: partly
        occluded, core.observation.partly_occluded) as a fourth column (None or empty: nothing seen);
        followed: the row of targets to update with (the assignment's; a row past the end is a target
        out of view, so no update), or None (the largest 1/d^2)."""
        speeds = self.last_wheel_speeds if wheel_speeds is None else np.asarray(wheel_speeds, float)
        if self.last_stamp_ns is not None and stamp_ns > self.last_stamp_ns:
            dt = (stamp_ns - self.last_stamp_ns) * 1e-9
            mean_speeds = 0.5 * (speeds + self.last_wheel_speeds)
            for f in filters:
                f.predict(mean_speeds, dt)
        self.last_stamp_ns, self.last_wheel_speeds = stamp_ns, speeds
        if targets is not None and len(targets):
            if followed is None:
                _, followed = gravitational_preference(targets[:, :2])
            if followed is not None and followed < len(targets):
                range_m, bearing = range_bearing(targets[followed, :2])
                target_id = int(targets[followed, 2])
                occluded = targets.shape[1] > 3 and bool(targets[followed, 3])
                for f in filters:
                    f.update_target(range_m, bearing, target_id=target_id, occluded=occluded)
        return speeds
