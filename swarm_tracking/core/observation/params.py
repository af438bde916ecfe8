"""Parameters of the observation function (docs/algorithms.md A): one frozen dataclass for every step."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObservationParams:
    """Everything the observation function depends on (SI units).

    Defaults match config/default.yaml (robot radius 0.185 m, d_min 0.05, d_max 2.5, 5 mm range
    noise); thresholds are derived below from that noise level.
    """

    robot_radius: float = 0.185  # rho, also half the "controller reference diameter" of A.4
    d_min: float = 0.05
    d_max: float = 2.5
    #: A.2 calibration: corrected = scale * raw + offset, scalars or one value per cell.
    calibration_offset: float | Sequence[float] = 0.0
    calibration_scale: float | Sequence[float] = 1.0
    #: A.2: a single missing cell between two returns closer than this (m) is filled.
    dropout_fill_tolerance: float = 0.15
    #: A.3: a cell is an edge candidate if |G| > edge_threshold + edge_threshold_rel * S.
    #: The absolute part is ~10 sigma of G for 5 mm noise (sigma_G = 0.4 sigma); the relative part
    #: keeps steep but continuous surfaces (disc flanks, walls seen at grazing angles, whose slope
    #: per cell grows with range) from being cut; smaller depth steps are found by the shape split.
    edge_threshold: float = 0.02
    edge_threshold_rel: float = 0.15
    #: A.4: RMS residual (m) under which a line / circle "fits" (~2.5 sigma of the range noise).
    fit_tolerance: float = 0.0125
    #: A.4: a single robot's segment has chord <= 2 rho + chord_tolerance.
    chord_tolerance: float = 0.05
    #: A.4: segments with fewer cells are 'unknown' (2 points fit any line and any small circle).
    min_segment_cells: int = 3
    #: A.4 visibility check: a robot hypothesis is rejected if a ray through its disc (shrunk by
    #: visibility_margin, so rays that only graze the fitted edge are not judged) returns more than
    #: visibility_tolerance beyond the disc's surface, or returns nothing although the surface is
    #: within d_max - except at most max_unseen_end_cells rays right next to the segment's ends
    #: (a dropped edge cell), and only if the arc's own radius does not say "smaller disc".
    visibility_margin: float = 0.02
    visibility_tolerance: float = 0.03
    max_unseen_end_cells: int = 1
    #: A.4 size check: an arc of >= 4 cells whose free-radius fit gives
    #: radius + 2 s.e. < min_radius_ratio * rho is a smaller disc (a target), not a robot.
    min_radius_ratio: float = 0.8
    #: A.5 target model: disc radius in the IR plane (a 0.15 m ball cut at the IR height 0.05 m
    #: is ~0.11 m, sensors.sphere_section_radius).
    target_radius: float = 0.11
    #: A.5: IR range consistent with the size-based range if within this fraction of it.
    target_range_tolerance: float = 0.3
    #: A.5: an IR return within target_radius + this (m) of the target centre is the target's.
    target_cell_tolerance: float = 0.04
    #: A.5 occlusion flag: a recognised neighbour whose disc, widened by this (m), covers part of a
    #: target's angular extent from nearer than it marks the target partly occluded (partly_occluded).
    occlusion_margin: float = 0.0

    @classmethod
    def from_scenario(cls, scenario: dict, **overrides) -> ObservationParams:
        """Parameters from a scenario mapping (config/default.yaml layout: robot.*, ir.*).

        Optional keys ir.calibration_offset / ir.calibration_scale (scalar or per-cell list) are
        read when present; the fit tolerance scales with ir.range_noise_std. The target disc
        radius is the cross-section at ir.height of the scenario's target balls (resting on the
        floor; the mean if they differ).
        """
        robot = scenario.get("robot", {})
        ir = scenario.get("ir", {})
        values: dict = {}
        radii = [float(t["radius"]) for t in scenario.get("targets", []) or [] if "radius" in t]
        if radii and "height" in ir:
            ball = np.asarray(radii)
            section = np.sqrt(np.clip(ball**2 - (float(ir["height"]) - ball) ** 2, 0.0, None))
            values["target_radius"] = float(section.mean())
        if "radius" in robot:
            values["robot_radius"] = float(robot["radius"])
        for key in ("d_min", "d_max", "calibration_offset", "calibration_scale"):
            if key in ir:
                values[key] = ir[key]
        if "range_noise_std" in ir:
            values["fit_tolerance"] = max(2.5 * float(ir["range_noise_std"]), 0.005)
        values.update(overrides)
        return cls(**values)
