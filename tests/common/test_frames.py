"""The frames (common/frames.py): world, base, the shoulder frame on its mount."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.frames import base_position, base_positions, base_to_world, rotate_to_base, world_to_base

coord = st.floats(-1.5, 1.5, allow_nan=False)
vec3 = st.tuples(coord, coord, st.floats(-0.5, 0.5)).map(np.array)
pose = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))
mount = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))


@given(r=vec3, base=pose, m=mount, yaw=st.floats(-math.pi, math.pi))
def test_world_to_base_and_back_round_trip(r, base, m, yaw):
    p = world_to_base(r, base, m, yaw)
    np.testing.assert_allclose(base_to_world(p, base, m, yaw), r, atol=1e-12)
    # distances from r_b are frame-independent (C and the base behaviours only use distances)
    assert np.linalg.norm(p) == pytest.approx(np.linalg.norm(r - base_position(base, m)), abs=1e-12)
    np.testing.assert_allclose(rotate_to_base(r - base_position(base, m), base[2], yaw), p, atol=1e-12)


def test_frames_by_hand():
    # base at (1, 2) facing +y, arm mounted 0.1 m ahead of the base centre
    base = (1.0, 2.0, math.pi / 2)
    np.testing.assert_allclose(base_position(base, (0.1, 0.0)), [1.0, 2.1, 0.0], atol=1e-12)
    # a point 0.5 m further ahead of the base (world +y) is on the shoulder's x axis
    np.testing.assert_allclose(world_to_base(np.array([1.0, 2.6, 0.2]), base, (0.1, 0.0)), [0.5, 0.0, 0.2],
                               atol=1e-12)
    # with the arm yawed by -90 degrees on the base, the same point is on the shoulder's +y axis
    np.testing.assert_allclose(world_to_base(np.array([1.0, 2.6, 0.2]), base, (0.1, 0.0), -math.pi / 2),
                               [0.0, 0.5, 0.2], atol=1e-12)



@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # a loaded VM
@given(poses=st.lists(pose, min_size=1, max_size=8), m=mount)
def test_the_vectorised_base_position_is_the_scalar_one_per_row(poses, m):
    rows = base_positions(np.array(poses), m)
    assert rows.shape == (len(poses), 3)
    for row, p in zip(rows, poses):
        np.testing.assert_allclose(row, base_position(p, m), rtol=0, atol=1e-15)
