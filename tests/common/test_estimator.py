"""common.estimator: the base-pose predictor shared by the arm and the base (issues 10 and 13)."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.estimator import BLEND_MAX, PosePredictor, angle_diff, predict_pose

num = st.floats(-10, 10)


@given(pose=st.tuples(num, num, num), vel=st.tuples(num, num, num), tau=st.floats(-1, 2))
def test_prediction_is_linear_and_bounded(pose, vel, tau):
    p = predict_pose(pose, vel, tau, 0.5)
    t = min(max(tau, 0.0), 0.5)
    assert p == pytest.approx(tuple(a + b * t for a, b in zip(pose, vel)))
    assert predict_pose(pose, vel, 0.0, 0.5) == pose


def test_angle_diff_wraps():
    assert angle_diff(math.pi - 0.1, -math.pi + 0.1) == pytest.approx(-0.2)
    assert angle_diff(0.3, 0.1) == pytest.approx(0.2)


def _feed(pr, t, x, v):
    pr.add((x, 0.0, 0.0), (v, 0.0, 0.0), t, t)


def test_a_missed_guess_is_blended_in_continuously_and_then_gone():
    pr = PosePredictor(0.5, blend_s=0.2)
    _feed(pr, 0.0, 0.0, 0.1)
    assert pr.at(0.2)[0] == pytest.approx(0.02)
    _feed(pr, 0.2, 0.025, 0.1)  # the base went 5 mm further than the guess
    assert pr.at(0.2)[0] == pytest.approx(0.02)  # continuous at the sample
    assert pr.at(0.3)[0] == pytest.approx(0.025 + 0.01 - 0.0025)  # half of the 5 mm innovation left
    assert pr.at(0.4)[0] == pytest.approx(0.045)  # the new sample's own prediction from here on
    # without blending the same samples jump at once
    pj = PosePredictor(0.5, blend_s=0.0)
    _feed(pj, 0.0, 0.0, 0.1)
    _feed(pj, 0.2, 0.025, 0.1)
    assert pj.at(0.2)[0] == pytest.approx(0.025)


def test_a_pose_jump_or_a_silence_is_taken_at_once():
    pr = PosePredictor(0.5, blend_s=0.2)
    _feed(pr, 0.0, 0.0, 0.0)
    _feed(pr, 0.2, 2 * BLEND_MAX, 0.0)  # a restarted plant: no blending of a jump
    assert pr.at(0.2)[0] == pytest.approx(2 * BLEND_MAX)
    _feed(pr, 1.0, 0.11, 0.0)  # after 0.8 s of silence (> tau_max): at once too
    assert pr.at(1.0)[0] == pytest.approx(0.11)
    with pytest.raises(ValueError):
        PosePredictor(0.5, blend_s=0.2).at(0.0)


@settings(deadline=None)
@given(x=st.lists(st.floats(-0.01, 0.01), min_size=2, max_size=30), v=st.floats(-0.2, 0.2))
def test_blended_estimate_never_jumps_by_more_than_the_base_moves(x, v):
    """Whatever the innovations (within BLEND_MAX), between two 65 Hz steps the estimate moves by no more than the
    prediction's own step plus the innovation spread over blend_s."""
    pr = PosePredictor(0.5, blend_s=0.2)
    T, prev = 1 / 65, None
    for k, xi in enumerate(x):
        t0 = 0.2 * k
        pr.add((v * t0 + xi, 0.0, 0.0), (v, 0.0, 0.0), t0, t0)
        for j in range(13):
            p = pr.at(t0 + j * T)[0]
            if prev is not None:
                assert abs(p - prev) <= abs(v) * T + 0.02 * T / 0.2 + 1e-12
            prev = p
