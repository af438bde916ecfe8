"""world_sim's per-sensor CDR writers (ros.cdr LaserScanWriter, ImageWriter, JointStateWriter:
the fixed fields serialised once, issue 9) write exactly the bytes of ros.cdr's one-shot builders,
which world_sim published before, and what rclpy's own serialisation decodes to (test_cdr's
``same``); a wrong size is a ValueError naming it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_cdr import FRAMES, STAMPS, same

from swarm_tracking.ros import cdr, convert

stamps = st.sampled_from(STAMPS) | st.integers(0, 2**31 * 1_000_000_000 - 1)


@settings(max_examples=40, deadline=None)
@given(frame=st.sampled_from(FRAMES), cells=st.integers(1, 400), stamp=stamps, seed=st.integers(0, 2**32 - 1))
def test_laser_scan_writer(frame, cells, stamp, seed):
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(-0.5, 3.0, cells).astype(np.float32)  # <= 0: no return (+inf on the wire)
    ranges[rng.random(cells) < 0.1] = np.nan
    ranges[0] = 0.0
    writer = cdr.LaserScanWriter(frame, cells, 0.05, 3.0, 0.05)
    ours = writer(ranges, stamp)
    assert ours == cdr.laser_scan(ranges, stamp, frame, 0.05, 3.0, 0.05)
    clean = np.nan_to_num(ranges, nan=0.0)
    assert same(writer(clean, stamp), convert.laser_scan(clean, convert.stamp_from_ns(stamp), frame, 0.05, 3.0, 0.05))


@settings(max_examples=30, deadline=None)
@given(
    frame=st.sampled_from(FRAMES),
    height=st.integers(1, 40),
    width=st.integers(1, 40),
    stamp=stamps,
    seed=st.integers(0, 2**32 - 1),
)
def test_image_writer(frame, height, width, stamp, seed):
    pixels = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    writer = cdr.ImageWriter(frame, height, width)
    assert writer(pixels, stamp) == cdr.image_rgb8(pixels, stamp, frame)
    assert writer(pixels[:, ::-1], stamp) == cdr.image_rgb8(pixels[:, ::-1], stamp, frame)  # not contiguous
    assert same(writer(pixels, stamp), convert.image_rgb8(pixels, convert.stamp_from_ns(stamp), frame))


@settings(max_examples=40, deadline=None)
@given(
    names=st.lists(st.text("abcxyz_0", min_size=0, max_size=9), min_size=1, max_size=6),
    stamp=stamps,
    seed=st.integers(0, 2**32 - 1),
)
def test_joint_state_writer(names, stamp, seed):
    position, velocity, effort = np.random.default_rng(seed).normal(size=(3, len(names)))
    writer = cdr.JointStateWriter(names)
    ours = writer(stamp, position, velocity, effort)
    assert ours == cdr.joint_state(stamp, names, position, velocity, effort)
    assert same(ours, convert.joint_state(convert.stamp_from_ns(stamp), position, velocity, effort, names=names))


def test_wheel_state_of_world_sim():
    writer = cdr.JointStateWriter(convert.WHEEL_NAMES)
    values = np.arange(9.0).reshape(3, 3) - 4.5
    assert writer(20 * 50_000_000, *values) == cdr.joint_state(20 * 50_000_000, convert.WHEEL_NAMES, *values)


def test_a_wrong_size_is_an_error():
    with pytest.raises(ValueError, match="180 cells: ranges of shape"):
        cdr.LaserScanWriter("f", 180, 0.05, 3.0, 0.05)(np.zeros(179), 0)
    with pytest.raises(ValueError, match=r"ImageWriter of \(2, 3, 3\)"):
        cdr.ImageWriter("f", 2, 3)(np.zeros((3, 2, 3), np.uint8), 0)
    with pytest.raises(ValueError, match="3 joints"):
        cdr.JointStateWriter(convert.WHEEL_NAMES)(0, np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="at least one joint"):
        cdr.JointStateWriter([])
