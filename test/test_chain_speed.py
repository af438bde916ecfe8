"""The robot chain's speed paths (issue 9) against the plain forms they replace, bit for bit.

Each fast path here skips or shares work whose result is the same by construction; these tests
compare them with the arithmetic they stand in for on random inputs, exactly (array_equal on the
float64 bits, not approx): the shared cell-angle table of the IR measurement, the cached inverse of
the omni Jacobian, and the EKF's update without filterpy's copies.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_tracking.core.ekf import TargetTrackingEkf, _Filter, _measurement_residual
from swarm_tracking.core.observation import cell_angles, measurement_arrays, update_measurement
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds

RANGES = st.integers(4, 400).flatmap(
    lambda k: arrays(np.float64, k, elements=st.floats(0.0, 4.0, allow_nan=False) | st.just(np.inf))
)


def _bits_equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@settings(max_examples=60, deadline=None)
@given(RANGES)
def test_measurement_geometry_from_the_shared_table_is_the_computed_one(ranges):
    measurement = update_measurement(measurement_arrays(ranges, 0.05, 2.5), 0.0, 1.0, 0.05, 2.5)
    angles = cell_angles(len(ranges))  # the plain form: a fresh array, not the shared table
    assert _bits_equal(measurement.angles, angles)
    cos_sin = np.column_stack([np.cos(angles), np.sin(angles)])
    assert _bits_equal(measurement.rays, cos_sin)
    assert _bits_equal(measurement.points, measurement.distances[:, None] * cos_sin)
    assert measurement.uniform_angles
    # given angles (not the table) take the computed path, with the same results
    given_angles = measurement_arrays(ranges, 0.05, 2.5, angles=angles)
    assert given_angles.angles is not measurement.angles
    assert given_angles.uniform_angles
    assert _bits_equal(given_angles.rays, cos_sin)
    assert not measurement_arrays(ranges, 0.05, 2.5, angles=angles + 1e-3).uniform_angles


def test_the_shared_cell_angle_table_is_read_only():
    measurement = measurement_arrays(np.ones(180), 0.05, 2.5)
    with pytest.raises(ValueError):
        measurement.angles[0] = 0.0
    with pytest.raises(ValueError):
        measurement.rays[0, 0] = 0.0
    measurement.points[0, 0] = 0.0  # points are the sweep's own array


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, st.sampled_from([(3,), (5, 3)]), elements=st.floats(-50.0, 50.0, allow_nan=False)),
    st.floats(0.01, 0.2),
    st.floats(0.05, 0.5),
)
def test_forward_kinematics_with_the_cached_inverse_is_the_inverted_one(speeds, radius, distance):
    geometry = OmniGeometry(wheel_radius=radius, wheel_distance=distance)
    plain = geometry.wheel_radius * (speeds @ np.linalg.inv(geometry.jacobian).T)
    assert _bits_equal(twist_from_wheel_speeds(speeds, geometry), plain)
    assert not geometry.inverse_jacobian.flags.writeable


def _random_filter(rng: np.random.Generator, n: int) -> _Filter:
    kf = _Filter(dim_x=n, dim_z=2)
    a = rng.normal(size=(n, n))
    kf.x = rng.normal(size=n)
    kf.P = a @ a.T + np.eye(n) * rng.uniform(0.01, 1.0)
    return kf


@pytest.mark.parametrize("seed", range(40))
def test_ekf_update_with_is_filterpys_update(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(7, 40))
    ours = _random_filter(np.random.default_rng(seed), n)
    theirs = _random_filter(np.random.default_rng(seed), n)
    assert isinstance(theirs, ExtendedKalmanFilter)
    x = ours.x
    H = TargetTrackingEkf.measurement_jacobian(x)
    predicted = TargetTrackingEkf.measurement_model(x)
    z = predicted + rng.normal(scale=[0.05, 0.1])
    b = rng.normal(size=(2, 2))
    R = b @ b.T + np.eye(2) * 1e-3
    ours.update_with(z, H, predicted, R, _measurement_residual)
    ExtendedKalmanFilter.update(
        theirs, z, HJacobian=lambda _x: H, Hx=lambda _x: predicted, R=R, residual=_measurement_residual
    )
    for name in ("x", "P", "S", "SI", "K", "y"):
        assert _bits_equal(getattr(ours, name), getattr(theirs, name)), name


def test_wheel_state_parsed_once_per_message_object():
    from swarm_tracking.ros import cdr, parse
    from swarm_tracking.ros.robot_node import DropInput

    def parsed(data):
        view = cdr.body(data)
        _, _, pos = cdr.read_header(view)
        return parse.wheel_state_cdr(data, view, pos)

    first = cdr.joint_state(10, ["a", "b", "c"], [1.0, 2.0, 3.0], [0.5, -0.25, 4.0], None)
    position, velocity = parsed(first)
    assert position.tolist() == [1.0, 2.0, 3.0] and velocity.tolist() == [0.5, -0.25, 4.0]
    assert parsed(first)[1] is velocity  # the fan-out's second receiver: the same result
    with pytest.raises(ValueError):
        velocity[0] = 0.0  # shared: read-only
    second = cdr.joint_state(20, ["a", "b", "c"], None, [7.0, 8.0, 9.0], None)
    position, velocity = parsed(second)
    assert position is None and velocity.tolist() == [7.0, 8.0, 9.0]
    bad = cdr.joint_state(30, ["a", "b"], None, [1.0, float("nan"), 2.0], None)
    for _ in range(2):  # a dropped message is not kept
        with pytest.raises(DropInput):
            parsed(bad)
    assert parsed(second)[1].tolist() == [7.0, 8.0, 9.0]


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 12).flatmap(lambda n: arrays(np.float64, (n, n + 1), elements=st.floats(-1e3, 1e3))))
def test_solve_vector_is_numpys_solve(ab):
    from swarm_tracking.core.observation.fits import solve_vector

    a, b = np.ascontiguousarray(ab[:, :-1]), np.ascontiguousarray(ab[:, -1])
    try:
        expected = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        with pytest.raises(np.linalg.LinAlgError):
            solve_vector(a, b)
        return
    assert _bits_equal(solve_vector(a, b), expected)


def test_solve_vector_raises_on_a_singular_matrix():
    from swarm_tracking.core.observation.fits import solve_vector

    with pytest.raises(np.linalg.LinAlgError):
        solve_vector(np.zeros((2, 2)), np.ones(2))
