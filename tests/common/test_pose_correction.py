"""The odometry correction from base/pose_est as arm and base apply it: the transform, staleness, the jump gate."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.messages import PoseEst
from common.pose_correction import Correction, corrected, correction

pose = st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi))


@given(pose, pose)
def test_the_correction_maps_the_odometry_pose_onto_the_estimate(est, odom):
    T = correction(est, odom)
    x, y, th = corrected(T, odom)
    assert (x, y) == pytest.approx(est[:2], abs=1e-9)
    assert math.remainder(th - est[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def msg(est, odom, seq=1):
    m = PoseEst(*est, *odom)
    m.seq = seq
    return m


def test_a_rigid_correction_moves_later_odometry_rigidly():
    """est = odom rotated 0.01 rad about the origin and shifted: a later odometry pose gets the same transform."""
    c = Correction(1.0, 0.05, 0.05)
    assert c.offer(msg((1.0 * math.cos(0.01) + 0.02, 1.0 * math.sin(0.01), 0.01), (1.0, 0.0, 0.0)), 10.0)
    x, y, th = c.apply((2.0, 0.0, 0.0), 10.5)
    assert (x, y, th) == pytest.approx((2.0 * math.cos(0.01) + 0.02, 2.0 * math.sin(0.01), 0.01), abs=1e-12)


def test_missing_or_stale_correction_gives_the_raw_odometry():
    c = Correction(1.0, 0.05, 0.05)
    assert c.raw(0.0) and c.apply((1.0, 2.0, 0.3), 0.0) == (1.0, 2.0, 0.3)
    assert c.offer(msg((1.01, 2.0, 0.3), (1.0, 2.0, 0.3)), 5.0)
    assert not c.raw(5.9) and c.apply((1.0, 2.0, 0.3), 5.9)[0] == pytest.approx(1.01)
    assert c.raw(6.01) and c.apply((1.0, 2.0, 0.3), 6.01) == (1.0, 2.0, 0.3)


def test_a_jump_beyond_the_gate_is_refused_and_the_last_correction_kept():
    c = Correction(1.0, 0.05, 0.05)
    assert not c.offer(msg((1.2, 0.0, 0.0), (1.0, 0.0, 0.0)), 1.0)  # 20 cm against the raw odometry
    assert c.raw(1.0)
    assert c.offer(msg((1.03, 0.0, 0.0), (1.0, 0.0, 0.0), seq=2), 1.2)
    assert c.offer(msg((1.07, 0.0, 0.0), (1.0, 0.0, 0.0), seq=3), 1.4)  # 4 cm on from the last accepted
    assert not c.offer(msg((1.07, 0.0, 0.08), (1.0, 0.0, 0.0), seq=4), 1.6)  # heading jump
    assert not c.offer(msg((math.nan, 0.0, 0.0), (1.0, 0.0, 0.0), seq=5), 1.8)
    assert c.apply((1.0, 0.0, 0.0), 1.9)[0] == pytest.approx(1.07)


def test_the_first_correction_may_be_as_far_off_as_the_start_search_and_later_ones_not():
    """Global localisation (LocalisationParams.start_search = (0.25 m, 0.15 rad)): its first estimate may lie that far
    from the raw odometry; once taken, the usual gate holds again."""
    c = Correction(1.0, 0.05, 0.05, first=(0.25, 0.15))
    assert not c.offer(msg((1.35, 0.0, 0.0), (1.0, 0.0, 0.0)), 1.0)  # 35 cm: beyond the search and the gate
    assert c.offer(msg((1.2, 0.1, 0.12), (1.0, 0.0, 0.0), seq=2), 1.2)  # 22 cm and 0.12 rad: the search's
    assert not c.offer(msg((1.3, 0.1, 0.12), (1.0, 0.0, 0.0), seq=3), 1.4)  # then 10 cm on is a jump
    assert c.offer(msg((1.22, 0.1, 0.12), (1.0, 0.0, 0.0), seq=4), 1.6)



def test_reset_forgets_the_correction_and_judges_the_next_one_as_the_first():
    """A plant restart: the old world's 4 cm correction is dropped (raw odometry at once, not after stale_s), and
    the new world's first estimate, 3 cm from its raw odometry and 7 cm from the old correction, is judged against
    the raw odometry: taken after the reset, refused without it."""
    new_world = msg((-0.03, -0.6, 0.0), (0.0, -0.6, 0.0), seq=2)
    kept = Correction(1.0, 0.05, 0.05)
    assert kept.offer(msg((1.04, 0.0, 0.0), (1.0, 0.0, 0.0)), 1.0)
    assert not kept.offer(new_world, 1.2)
    c = Correction(1.0, 0.05, 0.05)
    assert c.offer(msg((1.04, 0.0, 0.0), (1.0, 0.0, 0.0)), 1.0) and not c.raw(1.1)
    c.reset()
    assert c.raw(1.1) and c.apply((0.0, -0.6, 0.0), 1.1) == (0.0, -0.6, 0.0)
    assert c.offer(new_world, 1.2) and c.apply((0.0, -0.6, 0.0), 1.3)[0] == pytest.approx(-0.03)
