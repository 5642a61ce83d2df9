"""The heading behaviour (base_host.heading, issue 19): its bound, its dead band, its direction, the arm model."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from base_host.heading import Q1_MAX, heading_edges, heading_rate, joint1_angle, reference_joint1
from common.frames import wrap_angle as wrap
from common.params import BaseParams
from common.puma560 import Q_LIMITS
from rt_arm import ik

B0 = BaseParams()
angles = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)


@st.composite
def base_params(draw):
    """Any valid heading set-up: turn-rate bound, margin and band."""
    return BaseParams(omega_max=draw(st.floats(1e-3, 2.0)), heading_margin=draw(st.floats(0.0, 2.0)),
                      heading_band=draw(st.floats(1e-2, 2.0)))


@given(angles, base_params())
def test_never_faster_than_its_bound(q, B):
    w = heading_rate(q, B)
    assert math.isfinite(w) and abs(w) <= B.omega_max


@given(st.floats(0.0, 1.0), st.booleans(), base_params())
def test_zero_well_inside_the_sector(frac, neg, B):
    """|q| <= q_G (the dead band) -> exactly zero: the paper's base, no turning."""
    q_g, _ = heading_edges(B)
    q = frac * q_g * (-1.0 if neg else 1.0)
    assert heading_rate(q, B) == 0.0


@given(angles, base_params())
def test_turns_so_the_joint_angle_shrinks_and_is_odd(q, B):
    """Turning by +omega moves the needed joint angle by -omega: omega has the sign of q, and w(-q) = -w(q)."""
    w = heading_rate(q, B)
    assert w * q >= 0.0
    assert heading_rate(-q, B) == -w


def test_full_rate_at_and_beyond_the_edge_and_the_edges_come_from_the_arm_model():
    assert Q1_MAX == pytest.approx(float(Q_LIMITS[0][1]))
    q_g, q_a = heading_edges(B0)
    assert q_a == pytest.approx(Q1_MAX - B0.heading_margin) and q_g == pytest.approx(q_a - B0.heading_band)
    assert 0.0 < q_g < q_a < Q1_MAX
    assert heading_rate(q_a, B0) == heading_rate(3.0, B0) == B0.omega_max
    assert heading_rate(-q_a - 0.1, B0) == -B0.omega_max
    assert heading_rate(0.5 * (q_g + q_a), B0) == pytest.approx(0.5 * B0.omega_max)
    assert heading_rate(None, B0) == heading_rate(math.nan, B0) == 0.0


@pytest.mark.parametrize("bearing_deg", [-150.0, -90.0, 0.0, 45.0, 120.0, 140.0])
@pytest.mark.parametrize("rho", [0.45, 0.6, 0.75])
def test_joint1_angle_is_the_iks(bearing_deg, rho):
    """joint1_angle agrees with the arm's own IK (the forward branch it starts on from Q_HOME)."""
    b = math.radians(bearing_deg)
    p = np.array([rho * math.cos(b), rho * math.sin(b), 0.0])
    q = ik.nearest_position(p, ik.Q_HOME)
    assert joint1_angle(p, 0.0) == pytest.approx(q[0], abs=1e-9)
    # the same point seen from a base turned by theta: the needed joint angle turns by -theta
    th = 0.4
    c, s = math.cos(th), math.sin(th)
    pw = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], 0.0])
    assert joint1_angle(pw, th) == pytest.approx(q[0], abs=1e-9)


def test_a_reference_across_the_sector_from_a_wound_arm_reads_beyond_its_limit():
    """The issue's case: arm wound to q1 = -160 deg, reference at bearing +149 deg (0.64 m): the base must turn
    the way that brings it round the front (omega < 0, q grows), not the short way across the sector."""
    rho = 0.64
    b_ref = math.radians(149.0)
    r_dgb = np.array([rho * math.cos(b_ref), rho * math.sin(b_ref), 0.0])
    # the gripper where a wound arm holds it: q1 = -160 deg -> bearing q1 - asin(d3 / rho)
    q_arm = math.radians(-160.0)
    b_g = q_arm - math.asin(0.15005 / 0.6)
    r_gb = np.array([0.6 * math.cos(b_g), 0.6 * math.sin(b_g), 0.0])
    q = reference_joint1(r_dgb, r_gb, 0.0)
    assert q < -Q1_MAX  # beyond the limit the arm is wound towards
    assert q == pytest.approx(math.radians(149.0) + math.asin(0.15005 / rho) - 2 * math.pi)
    assert heading_rate(q, B0) == -B0.omega_max
    # an arm near the reference (tracking) reads the same point on the short side
    r_gb2 = r_dgb * 0.95
    assert reference_joint1(r_dgb, r_gb2, 0.0) == pytest.approx(wrap(b_ref + math.asin(0.15005 / rho)))
    assert heading_rate(reference_joint1(r_dgb, r_gb2, 0.0), B0) > 0.0


def test_no_direction_no_turn():
    assert reference_joint1(np.zeros(3), None, 0.0) is None
    assert heading_rate(reference_joint1(np.zeros(3), None, 0.0), B0) == 0.0
