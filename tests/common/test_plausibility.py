"""common.plausibility: frozen odometry (a pose that stops changing while the base moves)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.plausibility import FrozenPose


def test_a_still_pose_is_frozen_only_after_limit_s_of_motion():
    f = FrozenPose(limit_s=1.0, retry_s=3.0)
    assert not f.update(0.0, (1.0, 2.0, 0.0), moving=True)
    assert not f.update(0.9, (1.0, 2.0, 0.0), moving=True)
    assert f.update(1.0, (1.0, 2.0, 0.0), moving=True)


def test_the_limit_counts_from_the_later_of_the_last_change_and_the_start_of_the_motion():
    f = FrozenPose(limit_s=1.0, retry_s=3.0)
    f.update(0.0, (0.0, 0.0, 0.0), moving=False)
    assert not f.update(5.0, (0.0, 0.0, 0.0), moving=True)  # motion begins: the base may take a while to move
    assert not f.update(5.9, (0.0, 0.0, 0.0), moving=True)
    assert f.update(6.0, (0.0, 0.0, 0.0), moving=True)


def test_the_verdict_holds_until_the_pose_changes_or_for_retry_s():
    f = FrozenPose(limit_s=1.0, retry_s=3.0)
    f.update(0.0, (0.0, 0.0, 0.0), moving=True)
    assert f.update(1.0, (0.0, 0.0, 0.0), moving=True)
    assert f.update(2.0, (0.0, 0.0, 0.0), moving=False)  # the base stopped on it: still frozen
    assert f.update(3.9, (0.0, 0.0, 0.0), moving=False)
    assert not f.update(4.0, (0.0, 0.0, 0.0), moving=False)  # judged again: no motion, no verdict
    g = FrozenPose(limit_s=1.0, retry_s=3.0)
    g.update(0.0, (0.0, 0.0, 0.0), moving=True)
    assert g.update(1.0, (0.0, 0.0, 0.0), moving=True)
    assert not g.update(1.2, (0.001, 0.0, 0.0), moving=True)  # the pose moved: live again at once


@given(st.lists(st.floats(-10, 10, allow_nan=False), min_size=2, max_size=60))
def test_a_pose_that_changes_every_sample_is_never_frozen(xs):
    f = FrozenPose(limit_s=1.0, retry_s=3.0)
    for k, x in enumerate(xs):
        assert not f.update(0.2 * k, (x, float(k), 0.0), moving=True)


@pytest.mark.parametrize("t_end", [0.5, 10.0])
def test_a_base_that_is_not_moving_is_never_frozen(t_end):
    f = FrozenPose(limit_s=1.0, retry_s=3.0)
    t = 0.0
    while t <= t_end:
        assert not f.update(t, (0.0, 0.0, 0.0), moving=False)
        t += 0.2
