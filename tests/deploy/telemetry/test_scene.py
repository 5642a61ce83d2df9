"""Scene geometry: field circles at the right distance, laser points where the rays end, distances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.frames import base_positions
from common.obstacles import CircleObstacle, WallObstacle
from deploy.telemetry import scene

coord = st.floats(-5.0, 5.0)


@settings(max_examples=50, deadline=None)
@given(cx=coord, cy=coord, r=st.floats(0.05, 1.0), margin=st.floats(0.0, 1.0))
def test_circle_outline_lies_at_the_margin_from_the_surface(cx, cy, r, margin):
    o = CircleObstacle((cx, cy), r)
    for p in scene.outline(o, margin):
        assert o.distance(p) == pytest.approx(margin, abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(ax=coord, ay=coord, bx=coord, by=coord, th=st.floats(0.02, 0.5), margin=st.floats(0.0, 1.0))
def test_wall_outline_lies_at_the_margin_from_the_surface(ax, ay, bx, by, th, margin):
    if math.hypot(bx - ax, by - ay) < 0.05:
        return
    o = WallObstacle((ax, ay), (bx, by), th)
    pts = scene.outline(o, margin)
    assert np.allclose(pts[0], pts[-1])  # closed
    for p in pts:
        assert o.distance(p) == pytest.approx(margin, abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(x=coord, y=coord, theta=st.floats(-3.2, 3.2), k=st.integers(0, 719), rng=st.floats(0.1, 7.9))
def test_a_laser_return_is_where_its_ray_ends(x, y, theta, k, rng):
    ranges = np.full(720, 8.0)
    ranges[k] = rng
    pts = scene.scan_points(-math.pi, 2 * math.pi / 720, ranges, 8.0, np.array([x, y, theta]))
    assert pts.shape == (1, 3)  # rays at range_max are no return
    a = theta - math.pi + k * 2 * math.pi / 720
    np.testing.assert_allclose(pts[0, :2], [x + rng * math.cos(a), y + rng * math.sin(a)], atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(theta=st.floats(-3.2, 3.2), mx=st.floats(-0.3, 0.3), my=st.floats(-0.3, 0.3))
def test_the_joint1_axis_turns_with_the_base(theta, mx, my):
    rb = base_positions(np.array([[1.0, 2.0, theta]]), (mx, my))[0]
    assert math.hypot(rb[0] - 1.0, rb[1] - 2.0) == pytest.approx(math.hypot(mx, my), abs=1e-12)
    assert rb[2] == 0.0
    if math.hypot(mx, my) > 1e-6:
        bearing = math.atan2(rb[1] - 2.0, rb[0] - 1.0)
        expected = theta + math.atan2(my, mx)
        # compare angles on the circle: pi and -pi are the same bearing
        assert math.remainder(bearing - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_cylindrical_distance_never_exceeds_spherical():
    rng = np.random.default_rng(1)
    cyl, sph = scene.ref_base_distances(rng.normal(size=(100, 3)), rng.normal(size=(100, 3)))
    assert np.all(cyl <= sph + 1e-15)
    c0, s0 = scene.ref_base_distances(np.array([0.3, 0.4, 1.2]), np.zeros(3))
    assert c0[0] == pytest.approx(0.5) and s0[0] == pytest.approx(1.3)
