import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.errors import ParamError
from sim_plant.base import Base, BaseDynamics, wrap_angle

LAG, ACC, ALPHA, DT = 0.1, 0.5, 1.0, 0.01


def make(timeout=1.5, pose=(0.0, 0.0, 0.0)):
    return Base(pose, BaseDynamics(LAG, ACC, ALPHA, DT), timeout)


def test_small_step_follows_the_first_order_lag_time_constant():
    b = make()
    v_c = 0.02  # small: the lag, not the acceleration limit, shapes the response
    b.command(0.0, v_c, 0.0, 0.0)
    b.advance_to(LAG)
    assert b.vx == pytest.approx(v_c * (1 - math.exp(-1)), rel=1e-6)
    b.advance_to(5 * LAG)
    assert b.vx == pytest.approx(v_c * (1 - math.exp(-5)), rel=1e-6)
    assert b.vy == 0.0


def test_large_step_is_acceleration_limited_then_settles_at_the_command():
    b = make(timeout=100.0)
    b.command(0.0, 0.3, 0.4, 0.0)  # 0.5 m/s at 53 degrees
    speeds = []
    for k in range(1, 300):
        b.advance_to(k * DT)
        speeds.append(b.speed)
    accel = [(s1 - s0) / DT for s0, s1 in zip([0.0] + speeds, speeds)]
    assert max(accel) <= ACC + 1e-9
    assert max(accel) == pytest.approx(ACC)  # the limit binds at the start
    # the direction is kept while the acceleration is limited
    assert math.atan2(b.vy, b.vx) == pytest.approx(math.atan2(0.4, 0.3))
    assert b.speed == pytest.approx(0.5, rel=1e-3)
    # a speed of 0.5 m/s needs at least 1 s at 0.5 m/s^2
    assert speeds[int(0.9 / DT)] < 0.5 * 0.95


def test_rotation_is_alpha_limited():
    b = make(timeout=100.0)
    b.command(0.0, 0.0, 0.0, 2.0)
    b.advance_to(0.5)
    assert b.omega == pytest.approx(ALPHA * 0.5, rel=1e-6)


def test_decelerates_to_rest_when_commands_stop():
    timeout = 1.5
    b = make(timeout=timeout)
    b.command(0.0, 0.2, 0.0, 0.0)
    b.advance_to(timeout - 0.05)
    v_before = b.vx
    assert v_before == pytest.approx(0.2, rel=1e-3)
    assert not b.timed_out and b.timeouts == 0
    b.advance_to(timeout + 0.05)
    assert b.timed_out and b.timeouts == 1
    b.advance_to(timeout + 2.0)
    assert abs(b.vx) < 1e-6 and b.speed < 1e-6
    x_rest = b.x
    b.advance_to(timeout + 3.0)
    assert b.x == pytest.approx(x_rest, abs=1e-6)


def test_a_fresh_command_keeps_the_base_moving():
    b = make(timeout=1.5)
    for k in range(8):  # 2 Hz commands for 4 s
        b.command(0.5 * k, 0.1, 0.0, 0.0)
        b.advance_to(0.5 * (k + 1) - 1e-3)
    assert b.vx == pytest.approx(0.1, rel=1e-3) and b.timeouts == 0


def test_pose_integrates_velocity_and_pose_at_interpolates():
    b = make(timeout=100.0)
    b.command(0.0, 0.1, -0.05, 0.0)
    b.advance_to(10.0)
    x0, y0, _ = b.pose_at(10.0)
    x1, y1, _ = b.pose_at(10.005)  # mid-step: exact for the constant velocity of the step
    assert x1 - x0 == pytest.approx(0.1 * 0.005, rel=1e-6)
    assert y1 - y0 == pytest.approx(-0.05 * 0.005, rel=1e-6)
    # sampling does not change the trajectory
    b2 = make(timeout=100.0)
    b2.command(0.0, 0.1, -0.05, 0.0)
    assert b2.pose_at(10.005) == pytest.approx((x1, y1, 0.0))


@given(st.floats(-100, 100))
@settings(max_examples=50, deadline=None)
def test_wrap_angle(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_bad_parameters_are_refused():
    with pytest.raises(ParamError):
        BaseDynamics(0.0, ACC, ALPHA, DT)
    with pytest.raises(ParamError):
        Base((0.0, float("nan"), 0.0), BaseDynamics(LAG, ACC, ALPHA, DT), 1.0)


cmds = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-3, 3))


@given(st.lists(cmds, min_size=1, max_size=6))
@settings(max_examples=25, deadline=None)
def test_acceleration_limits_hold_for_any_command_sequence(seq):
    b = make(timeout=100.0)
    for k, c in enumerate(seq):
        b.command(0.3 * k, *c)
        for j in range(30):
            v0 = (b.vx, b.vy, b.omega)
            b.advance_to(0.3 * k + (j + 1) * DT)
            assert math.hypot(b.vx - v0[0], b.vy - v0[1]) <= ACC * DT * (1 + 1e-9)
            assert abs(b.omega - v0[2]) <= ALPHA * DT * (1 + 1e-9)
    # and a held command is reached: the lag converges once the limits stop binding
    b.command(b.t, *seq[-1])
    b.advance_to(b.t + 10.0)  # 2.83 m/s at 0.5 m/s^2 takes 5.7 s
    assert (b.vx, b.vy, b.omega) == pytest.approx(seq[-1], abs=1e-6)
