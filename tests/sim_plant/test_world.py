import math

import numpy as np
import pytest

from common import puma560
from common.obstacles import CircleObstacle, WallObstacle
from common.params import Params, PlantParams
from common.paths import Line
from common.scenario import Scenario
from sim_plant.world import NO_OBSTACLE_CLEARANCE, PlantWorld

Q0 = np.array([0.2, 0.6, -0.4, 0.3, 0.5, -0.2])


def scenario(obstacles=(), base=(0.0, 0.0, 0.0), **plant):
    return Scenario(name="t", path=Line((0.5, 0.0, 0.0), (1.0, 0.0, 0.0)), obstacles=tuple(obstacles),
                    params=Params(plant=PlantParams(**plant)), base_start=base, seed=2)


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_truth_gripper_position_follows_the_frames():
    base = (1.0, -2.0, 0.7)
    w = PlantWorld(scenario(base=base, mount_xy=(0.1, -0.05), mount_yaw=0.3), Q0)
    tr = w.truth()
    r_b = np.array([1.0, -2.0, 0.0]) + Rz(0.7) @ np.array([0.1, -0.05, 0.0])
    np.testing.assert_allclose(tr.r_b, r_b, atol=1e-12)
    # independent path: the full forward kinematics' translation (DH frame 6 origin = wrist centre)
    wc = puma560.forward(Q0)[:3, 3]
    np.testing.assert_allclose(tr.r_g, r_b + Rz(0.7 + 0.3) @ wc, atol=1e-12)
    assert tr.base == pytest.approx(base) and tr.v_b == (0.0, 0.0) and tr.t == 0.0


def test_clearance_and_contact():
    obstacles = (CircleObstacle((1.0, 0.0), 0.1), WallObstacle((-3.0, 2.0), (3.0, 2.0), thickness=0.2))
    w = PlantWorld(scenario(obstacles, base_radius=0.3), Q0)
    tr = w.truth()
    assert tr.clearance == pytest.approx(0.9) and not tr.contact
    w = PlantWorld(scenario(obstacles, base=(0.0, 1.65, 0.0), base_radius=0.3), Q0)
    assert w.truth().clearance == pytest.approx(0.25) and w.truth().contact
    assert PlantWorld(scenario(), Q0).truth().clearance == NO_OBSTACLE_CLEARANCE


def test_base_drives_into_contact_and_truth_tracks_it():
    w = PlantWorld(scenario((CircleObstacle((1.0, 0.0), 0.1),), base_radius=0.3), Q0)
    w.command_base(0.2, 0.0, 0.0)
    contact_at = None
    for _ in range(6000):
        w.step()
        if w.k % 50 == 0:
            w.command_base(0.2, 0.0, 0.0)
            tr = w.truth()
            if tr.contact and contact_at is None:
                contact_at = tr.base[0]
    assert contact_at == pytest.approx(0.6, abs=0.02)
    assert w.truth().v_b[0] == pytest.approx(0.2, rel=1e-3)


def test_torque_silence_brakes_within_the_timeout_and_fresh_torque_releases():
    w = PlantWorld(scenario(), Q0)
    assert w.arm.braked  # until the first command
    g = puma560.gravity(Q0)
    w.command_torque(g)
    assert not w.arm.braked
    ticks = 0
    while not w.arm.braked:
        w.step()
        ticks += 1
        assert ticks <= 50
    assert ticks * w.dt == pytest.approx(0.05) and w.watchdog_trips == 1
    q_held = w.arm.q.copy()
    w.run(0.5)
    np.testing.assert_array_equal(w.arm.q, q_held)
    assert w.watchdog_trips == 1  # one trip per silence
    w.command_torque(g)
    assert not w.arm.braked


def test_catch_up_ticks_are_silence_and_the_trip_latches_until_a_fresh_torque():
    """The plant's own stall (late ticks) is plant time all the same: the brakes come after 50 silent ticks, late
    or not, and stay until a torque answering a fresh state arrives: a stale one neither releases nor feeds."""
    w = PlantWorld(scenario(), Q0)
    g = puma560.gravity(Q0)
    w.command_torque(g)
    w.run(0.049, lateness=0.08)  # 49 late catch-up ticks, no torque in between
    assert not w.arm.braked
    w.run(0.001, lateness=0.08)
    assert w.arm.braked and w.watchdog_trips == 1
    c = w.counters()
    assert c["torque_silence_raw_ms"] == 50 and c["torque_silence_ontime_ms"] == 0 and c["late_ticks"] == 50
    K = w.torque_age_max
    assert not w.command_torque(g, age=K + 1)  # the answer to a state K + 1 ticks old: refused
    assert w.arm.braked and w.torque_stale == 1 and w.watchdog.silence_raw == 50  # not fed
    w.run(0.01)
    assert w.arm.braked and w.watchdog_trips == 1  # latched: one trip per silence
    assert w.command_torque(g, age=K)  # K ticks old: accepted
    assert not w.arm.braked and w.watchdog.silence_raw == 0


def test_a_stale_torque_keeps_the_last_fresh_one():
    w = PlantWorld(scenario(), Q0)
    g = puma560.gravity(Q0)
    w.command_torque(g)
    w.command_torque(np.zeros(6), age=w.torque_age_max + 1)
    np.testing.assert_allclose(w.arm.tau, g)


def test_a_base_command_on_stale_odometry_is_refused_a_stop_never():
    """cmd_vel by plant time: a command to move computed from odometry older than odom_stale_s + a base period (1 s;
    or from after now: another plant's) is refused and does not reset the command timeout; a command to rest is
    always obeyed."""
    w = PlantWorld(scenario(), Q0)
    w.run(2.0)
    assert w.cmd_age_max == pytest.approx(1.0)
    assert w.command_base(0.2, 0.0, 0.0, t_odom=1.01)
    assert w.base.cmd == (0.2, 0.0, 0.0)
    assert not w.command_base(0.1, 0.0, 0.0, t_odom=0.99) and w.cmd_stale == 1
    assert not w.command_base(0.1, 0.0, 0.0, t_odom=5.0) and w.cmd_stale == 2
    assert not w.command_base(0.1, 0.0, 0.0, t_odom=-0.01) and w.cmd_stale == 3
    assert w.base.cmd == (0.2, 0.0, 0.0)
    assert w.command_base(0.0, 0.0, 0.0, t_odom=-0.01) and w.base.cmd == (0.0, 0.0, 0.0)
    assert w.counters()["cmd_stale"] == 3


def test_brake_requests_and_bad_commands():
    w = PlantWorld(scenario(), Q0)
    g = puma560.gravity(Q0)
    w.command_torque(g)
    w.command_torque(g, brake=True)
    assert w.arm.braked and w.brake_requests == 1
    w.run(0.01)
    assert w.arm.braked
    assert not w.command_torque(np.array([np.nan] * 6))
    assert w.arm.braked and w.torque_rejected == 1
    w.command_torque(g)
    assert not w.arm.braked
    assert not w.command_base(float("inf"), 0.0, 0.0) and w.cmd_rejected == 1
    assert w.command_base(3.0, 4.0, 5.0) and w.cmd_limited == 1
    assert w.base.cmd == pytest.approx((0.6, 0.8, 1.0))


def test_hold_brakes_and_stops_the_base():
    w = PlantWorld(scenario(), Q0)
    w.command_torque(puma560.gravity(Q0))
    w.command_base(0.2, 0.0, 0.0)
    w.run(1.0)
    w.command_torque(puma560.gravity(w.arm.q))
    w.hold()
    assert w.arm.braked
    w.run(2.0)
    assert w.truth().v_b == pytest.approx((0.0, 0.0), abs=1e-6)


def test_sensors_are_deterministic_per_seed():
    obs = (CircleObstacle((1.0, 0.5), 0.1),)
    runs = []
    for _ in range(2):
        w = PlantWorld(scenario(obs), Q0)
        w.command_base(0.1, 0.05, 0.1)
        w.run(1.0)
        runs.append((w.odom(), w.scan().copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_the_plant_senses_and_collides_with_the_world_not_the_map():
    import dataclasses

    mapped = CircleObstacle((1.0, 0.0), 0.1)
    moved = CircleObstacle((1.1, 0.0), 0.1)
    sc = dataclasses.replace(scenario([mapped], laser_noise=0.0), world_obstacles=(moved,),
                             start_error=(0.2, -0.1, 0.05))
    w = PlantWorld(sc, Q0)
    r = w.scan()
    assert r[360] == pytest.approx(1.0, abs=1e-9)  # straight ahead: the moved post's surface at 1.0 m
    assert w.truth().clearance == pytest.approx(1.0)
    x, y, th, *_ = w.odom()
    assert (x, y, th) == pytest.approx((0.2, -0.1, 0.05), abs=0.003)  # the odometry starts off the truth
    assert w.truth().base == pytest.approx((0.0, 0.0, 0.0))


def test_the_watchdog_latch_brings_a_commanded_base_to_rest_and_only_a_command_after_the_release_moves_it():
    """The drive interlock (docs/safety.md): the arm's torques fall silent while the base is commanded at 2 Hz. From
    the tick the watchdog latches the brakes the base decelerates to rest through its lag and acceleration limit
    (never a step), within its braking distance v_0 tau_b + v_0^2 / (2 a_max); it stays there, commands to move
    refused (cmd_held), past its own 1.5 s command timeout; a fresh torque releases the brakes, and the base moves
    again only on the next command."""
    w = PlantWorld(scenario(), Q0)
    g = puma560.gravity(Q0)
    v0, period = 0.3, 0.5  # [m/s], [s]: the base's command and its 2 Hz period
    speeds: list[float] = []

    def run(seconds, torque):
        for _ in range(round(seconds / w.dt)):
            if w.k % round(period / w.dt) == 0:
                w.command_base(v0, 0.0, 0.0, t_odom=w.t)
            if torque:
                w.command_torque(g)
            w.step()
            if w.k % 10 == 0:  # a base step
                speeds.append(w.truth().v_b[0])

    run(2.0, torque=True)
    assert w.truth().v_b[0] == pytest.approx(v0, rel=1e-3) and not w.arm.braked
    silent = 0
    while not w.arm.braked:
        run(w.dt, torque=False)
        silent += 1
    assert silent + 1 == w.watchdog.timeout_ticks and w.watchdog_trips == 1  # (the last torque's tick counts one)
    x_trip, n_trip = w.truth().base[0], len(speeds)
    run(3.0, torque=False)  # past the base's own 1.5 s timeout, commands to move still coming at 2 Hz
    p = w.params
    braking = v0 * p.base_lag_s + v0 ** 2 / (2.0 * p.base_accel_max)
    travel = w.truth().base[0] - x_trip
    assert 0.0 < travel <= braking, f"travelled {travel:.3f} m after the latch, braking distance {braking:.3f} m"
    assert abs(w.truth().v_b[0]) < 1e-6
    dv = np.abs(np.diff(speeds[n_trip - 1:]))
    assert dv.max() <= p.base_accel_max * 0.01 + 1e-12  # decelerated under the acceleration limit, no step
    c = w.counters()
    assert c["base_held_for_arm"] == 1 and c["base_held"] == 1 and c["cmd_held"] == 6
    assert w.command_base(0.0, 0.0, 0.0, t_odom=w.t)  # a command to rest is obeyed
    assert w.command_torque(g) and not w.arm.braked and w.counters()["base_held"] == 0  # a fresh torque releases
    x_release = w.truth().base[0]
    for _ in range(100):  # brakes off, no command since: the base stays at rest
        w.command_torque(g)
        w.step()
    assert w.truth().base[0] == pytest.approx(x_release, abs=1e-9)
    assert w.command_base(v0, 0.0, 0.0, t_odom=w.t)  # the next command drives it again
    run(0.5, torque=True)
    assert w.truth().v_b[0] > 0.1 and w.base_held_for_arm == 1


def test_a_brake_request_before_the_silence_latches_too_and_starting_braked_does_not():
    """Brakes requested by the arm, then silence: the watchdog finds them on and latches them (no trip counted), and
    the base is held. A plant that has never heard a torque (it starts braked) holds no base."""
    w = PlantWorld(scenario(), Q0)
    w.run(0.2)
    assert w.command_base(0.2, 0.0, 0.0)  # no arm yet: the base drives
    w.run(0.5)
    assert w.truth().v_b[0] > 0.15
    g = puma560.gravity(Q0)
    w.command_torque(g)
    w.command_torque(g, brake=True)
    x = w.truth().base[0]
    w.run(1.0)
    assert abs(w.truth().v_b[0]) < 1e-3 and w.truth().base[0] - x < 0.1  # held, not 0.2 m on
    assert w.watchdog_trips == 0 and w.counters()["base_held_for_arm"] == 1
    w.command_torque(g, brake=True)  # a brake request feeds the watchdog, ends no latch
    assert not w.command_base(0.2, 0.0, 0.0) and w.counters()["cmd_held"] == 1
