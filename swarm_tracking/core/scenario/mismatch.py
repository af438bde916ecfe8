"""Each robot's unmodelled dynamics drawn from the scenario (key ``mismatch``, docs/algorithms.md F)."""

from __future__ import annotations

import numpy as np

from swarm_tracking.core.scenario.model import Scenario
from swarm_tracking.core.scenario.schema import MISMATCH_CLIP


def robot_mismatch(scenario: Scenario) -> dict[str, np.ndarray] | None:
    """Each robot's unmodelled dynamics (scenario key ``mismatch``, docs/algorithms.md F), or None when off.

    Per robot and wheel, from the scenario seed (its own stream, so the placement and the sensor
    noise do not change when the mismatch does): the true wheel radius ``wheel_radius (1 + e)``,
    e ~ N(0, wheel_radius_error^2); the torque that reaches the floor ``(1 - s)``, s ~ U(0, wheel_slip);
    the encoder scale ``1 + k``, k ~ N(0, encoder_scale_error^2). Normal draws are clipped at
    MISMATCH_CLIP std. Returns arrays (N, 3): 'wheel_radius' (m), 'traction', 'encoder_scale'.
    """
    m = scenario.mismatch
    if not m.enabled:
        return None
    n = int(scenario.robots.count)
    rng = np.random.default_rng(np.random.SeedSequence([int(scenario.seed), 3]))
    return _draw(scenario, rng, n)


def added_robot_mismatch(scenario: Scenario, index: int) -> dict[str, np.ndarray] | None:
    """The mismatch (arrays (1, 3)) of robot ``index`` added mid-run (an ``add`` fault): its own
    stream (seed, 3, index), so the first robots.count robots keep theirs."""
    if not scenario.mismatch.enabled:
        return None
    return _draw(scenario, np.random.default_rng(np.random.SeedSequence([int(scenario.seed), 3, int(index)])), 1)


def _draw(scenario: Scenario, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    m = scenario.mismatch
    radius_error = np.clip(rng.standard_normal((n, 3)), -MISMATCH_CLIP, MISMATCH_CLIP) * m.wheel_radius_error
    slip = rng.uniform(0.0, 1.0, (n, 3)) * m.wheel_slip
    scale_error = np.clip(rng.standard_normal((n, 3)), -MISMATCH_CLIP, MISMATCH_CLIP) * m.encoder_scale_error
    return {
        "wheel_radius": float(scenario.robot.wheel_radius) * (1.0 + radius_error),
        "traction": 1.0 - slip,
        "encoder_scale": 1.0 + scale_error,
    }
