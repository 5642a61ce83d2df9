"""ArmNode against the real plant (sim_plant.PlantNode) on the in-memory bus, base at rest (no base node)."""

import dataclasses
import threading

import numpy as np
import pytest

from common.bus import InMemoryBus
from common.clock import VirtualClock, WallClock
from common.frames import world_to_base
from common.messages import CmdVel, JointTorque
from common.node import run_virtual, run_wall
from common.params import PaperParams
from common.paths import Circle, Line
from common.puma560 import Q_LIMITS, wrist_centre
from common.scenario import Scenario
from rt_arm import ik
from rt_arm.node import ArmNode
from sim_plant.node import PlantNode

LINE = Line((0.5, -0.25, -0.1), (0.5, 0.25, 0.1))  # 0.54 m, cylindrical 0.50 to 0.56 m from the base


class Plant(PlantNode):
    """The real plant with switches to silence its outputs (fault injection)."""

    odom_on = True
    js_on = True

    def publish_odom(self):
        if self.odom_on:
            super().publish_odom()

    def _publish_joint_state(self):
        if self.js_on:
            super()._publish_joint_state()


class FreezableArm(ArmNode):
    """The real arm, freezable as by SIGSTOP: while ``frozen`` its ticks do nothing and what arrives for it is
    queued (as in its socket); :meth:`backlog` then delivers the queue, as the resumed process reads it."""

    frozen = False

    def __init__(self, *a):
        super().__init__(*a)
        self.queued: list = []
        deliver = self._deliver_now = self.bus._deliver
        self.bus._deliver = lambda topic, msg: self.queued.append((topic, msg)) if self.frozen else deliver(topic, msg)

    def cart_step(self):
        if not self.frozen:
            super().cart_step()

    def backlog(self, n=None):
        """Deliver the first ``n`` queued messages (None: all); how many."""
        n = len(self.queued) if n is None else n
        queued, self.queued = self.queued[:n], self.queued[n:]
        for topic, msg in queued:
            self._deliver_now(topic, msg)
        return len(queued)


def _q0(sc):
    p = world_to_base(sc.path.p(0.0), sc.base_start)
    return ik.nearest_position(p, ik.Q_HOME)


class Rig:
    """Plant + arm on one virtual clock; every gripper_ref is logged with the plant's ground truth."""

    def __init__(self, sc, q0=None, arm_first=False, arm_cls=ArmNode):
        self.sc = sc
        self.clock = VirtualClock()
        self.hub = InMemoryBus(self.clock)
        self.plant = Plant(self.clock, self.hub.view("plant"), sc, _q0(sc) if q0 is None else q0)
        self.arm = arm_cls(self.clock, self.hub.view("arm"), sc)
        mon = self.hub.view("monitor")
        self.ref = mon.latest("arm/gripper_ref")
        self.torques: list[JointTorque] = []
        mon.subscribe("arm/joint_torque", self.torques.append)
        mon.subscribe("arm/gripper_ref", self._on_ref)
        self.log: list[tuple] = []
        self.nodes = [self.arm, self.plant] if arm_first else [self.plant, self.arm]
        self._started = False

    def _on_ref(self, r):
        tr = self.plant.world.truth()
        self.log.append((self.clock.now(), r.s, r.C, r.done, r.r_dg.copy(), tr.r_g.copy()))

    def run(self, t_end):
        if not self._started:
            self._started = True
            run_virtual(self.clock, self.nodes, t_end)
        else:
            self.clock.run_until(t_end)

    @property
    def r_g(self):
        return self.plant.world.truth().r_g

    def arrays(self, t0=0.0):
        rows = [x for x in self.log if x[0] >= t0]
        t = np.array([x[0] for x in rows])
        s = np.array([x[1] for x in rows])
        C = np.array([x[2] for x in rows])
        e = np.array([np.linalg.norm(x[4] - x[5]) for x in rows])
        return t, s, C, e


def _scenario(path=LINE, repeat=False, **paper):
    sc = Scenario(name="arm-test", path=path, repeat=repeat)
    return sc.with_params(paper=PaperParams(**paper)) if paper else sc


# ---------------------------------------------------------------- closed loop

@pytest.mark.timeout(120)
def test_tracks_a_half_metre_line_within_a_centimetre():
    # v_ref = 0.02 m/s: the gripper law's own lag is v_ref T / gamma ~ 6 mm (Theorem 4.5)
    rig = Rig(_scenario(v_ref=0.02))
    rig.run(29.0)
    t, s, C, e = rig.arrays(t0=2.0)
    assert (C == 1.0).all()
    assert np.all(np.diff(s) >= 0) and s[-1] == 1.0 and rig.ref.value.done
    assert e.max() < 0.01, f"steady-state error {e.max() * 1000:.1f} mm"
    w = rig.plant.world
    assert w.watchdog_trips == 0 and w.arm.limit_hits == 0
    assert not any(k.startswith("ik_") for k in rig.arm.counters)
    assert all(np.all(np.isfinite(m.tau)) for m in rig.torques)
    # the final pose is the end of the line
    assert np.linalg.norm(rig.r_g - LINE.p(1.0)) < 0.01


@pytest.mark.timeout(120)
@pytest.mark.parametrize("joint_ff", [False, True])
def test_feedforward_removes_the_lag_of_theorem_4_5(joint_ff):
    """The same line at v_ref with the reference feed-forward (issue 13): the lag v T / gamma = 15 mm is gone; what
    is left is the servo's own lag (less with joint_ff) and the odometry noise the arm believes."""
    sc = _scenario()
    sc = sc.with_params(arm=dataclasses.replace(sc.params.arm, feedforward=True, joint_ff=joint_ff))
    rig = Rig(sc)
    rig.run(8.0)
    t, s, C, e = rig.arrays(t0=2.0)
    assert (C == 1.0).all() and s[-1] > 0.6
    bound = sc.params.paper.v_ref / sc.params.rates.cart_hz / sc.params.paper.gamma
    assert e.mean() < 0.15 * bound, f"mean error {e.mean() * 1000:.2f} mm vs the old lag {bound * 1000:.1f} mm"
    assert e.max() < 0.004
    assert rig.arm.ramp is not None if joint_ff else rig.arm.ramp is None
    assert all(np.all(np.isfinite(m.tau)) for m in rig.torques)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("trigger", ["joint_state", "clock"])
def test_paper_speed_lag_stays_within_theorem_4_5(trigger):
    sc = _scenario()  # the paper's law: no reference or joint feed-forward
    sc = sc.with_params(arm=dataclasses.replace(sc.params.arm, pid_trigger=trigger, feedforward=False, joint_ff=False))
    rig = Rig(sc, arm_first=trigger == "clock")
    rig.run(8.0)
    t, s, C, e = rig.arrays(t0=2.0)
    P = sc.params.paper
    bound = P.v_ref / sc.params.rates.cart_hz / P.gamma  # v T / gamma, ~15 mm
    servo_and_odometry = 0.005  # PID lag plus the 2 mm odometry noise the arm believes
    assert e.max() < bound + servo_and_odometry, f"{e.max() * 1000:.1f} mm vs {bound * 1000:.1f} mm"
    assert e.mean() > 0.5 * bound  # the lag is there: the law, not a shortcut, does the tracking
    # the reference moves at most at v_ref
    r = np.array([x[4] for x in rig.log])
    assert np.linalg.norm(np.diff(r, axis=0), axis=1).max() <= P.v_ref / 65 * 1.01
    if trigger == "clock":
        assert rig.arm.tasks[-2].name == "pid"


@pytest.mark.timeout(60)
def test_closed_path_repeats():
    path = Circle((0.55, 0.0, 0.0), 0.05)  # 0.31 m around, in front of the arm
    rig = Rig(_scenario(path=path, repeat=True, v_ref=0.1, alpha=0.0))
    rig.run(8.0)
    t, s, C, e = rig.arrays(t0=1.0)
    assert rig.arm.counters.get("laps", 0) >= 2
    assert np.sum(np.diff(s) < -0.5) >= 2  # s wrapped from ~1 back to ~0
    assert not rig.ref.value.done
    assert e.max() < 0.04


# ---------------------------------------------------------------- safety

@pytest.mark.timeout(60)
def test_brake_requests_before_the_first_joint_state_and_on_stop():
    sc = _scenario()
    rig = Rig(sc)
    rig.plant.js_on = False
    rig.run(0.5)
    assert len(rig.torques) >= 0.5 * 65 - 2
    assert all(m.brake and not np.any(m.tau) for m in rig.torques)
    assert rig.ref.value is None  # nothing to coordinate yet
    assert rig.plant.world.arm.braked
    rig.plant.js_on = True
    rig.run(1.0)
    assert not rig.torques[-1].brake and not rig.plant.world.arm.braked
    n = len(rig.torques)
    rig.arm.stop()
    assert len(rig.torques) == n + 1
    last = rig.torques[-1]
    assert last.brake and not np.any(last.tau) and np.all(np.isfinite(last.tau))


@pytest.mark.timeout(60)
def test_stale_odometry_stops_the_reference_and_holds_the_arm():
    rig = Rig(_scenario())
    rig.run(2.0)
    rig.plant.odom_on = False
    rig.run(2.6)  # the last odometry is now older than 0.5 s
    q_hold = list(rig.arm.q_set)
    r_g_hold = rig.r_g.copy()
    rig.run(4.0)
    t, s, C, _ = rig.arrays(t0=2.75)
    assert (C == 0.0).all() and np.ptp(s) == 0.0
    assert rig.arm.q_set == q_hold
    assert np.linalg.norm(rig.r_g - r_g_hold) < 0.002
    assert rig.arm.counters["odom_stale"] == 1
    rig.plant.odom_on = True
    rig.run(5.0)
    t, s, C, _ = rig.arrays(t0=4.5)
    assert (C == 1.0).all() and s[-1] > s[0]


@pytest.mark.timeout(60)
def test_joint_state_silence_holds_then_brakes_then_resumes():
    sc = _scenario()
    rig = Rig(sc)
    rig.run(2.0)
    # a short silence (30 ms > joint_state_stale_s): hold, no brake request
    rig.plant.js_on = False
    n = len(rig.torques)
    s0 = rig.arm.s
    rig.run(2.03)
    rig.plant.js_on = True
    assert rig.arm.counters.get("joint_state_stale", 0) >= 1
    assert not any(m.brake for m in rig.torques[n:])
    assert rig.arm.s - s0 < 2 * sc.params.paper.v_ref / 65 / LINE.arc_length  # s stood still (at most a tick)
    rig.run(3.0)
    # a long silence (300 ms > js_brake_s): brake requests, the plant brakes
    rig.plant.js_on = False
    n = len(rig.torques)
    rig.run(3.3)
    assert rig.arm.counters.get("joint_state_lost", 0) == 1
    assert any(m.brake for m in rig.torques[n:]) and rig.plant.world.arm.braked
    rig.plant.js_on = True
    s1 = rig.arm.s
    rig.run(4.5)
    assert not rig.plant.world.arm.braked and rig.arm.s > s1
    _, _, _, e = rig.arrays(t0=4.0)
    assert e.max() < 0.03


@pytest.mark.timeout(60)
def test_after_its_own_freeze_the_arm_neither_brakes_nor_answers_the_queued_joint_states():
    """SIGSTOP 2 s, in virtual time: the plant brakes on its watchdog and keeps publishing; the resumed arm's first
    tick comes before it reads the backlog (the worst order). Its own freeze is not plant silence (no brake mode),
    and the states queued during it are not answered with torques (joint_state_late)."""
    rig = Rig(_scenario(v_ref=0.02), arm_cls=FreezableArm)
    rig.run(2.0)
    arm = rig.arm
    arm.frozen = True
    rig.run(4.0)
    assert rig.plant.world.arm.braked, "the plant's torque watchdog did not brake a frozen arm"
    n_tau = len(rig.torques)
    arm.frozen = False
    with arm.lock:
        arm.cart_step()
        n = arm.backlog(len(arm.queued) // 2)  # the backlog read while its ticks run: a tick amid it
        arm.cart_step()
        n += arm.backlog()
    assert n > 1900  # 2 s of 1 kHz joint states (and odometry)
    assert arm.counters.get("joint_state_lost", 0) == 0, "the arm took its own freeze for silent joint states"
    late = arm.counters.get("joint_state_late", 0)
    answered = [m for m in rig.torques[n_tau:] if not m.brake]
    assert late > 1900 and len(answered) <= 10  # only the last few (within torque_age_max_s)
    rig.run(6.0)
    assert not rig.plant.world.arm.braked and arm.counters.get("joint_state_lost", 0) == 0
    assert rig.ref.value.C > 0 and rig.ref.value.s > 0.0


@pytest.mark.timeout(60)
def test_frozen_odometry_of_a_moving_base_makes_the_arm_hold_and_live_odometry_releases_it():
    """The plant re-sends one odometry sample with fresh stamps while the base drives at 3 cm/s: the odometry's
    own velocity says the base moves, its pose does not: after odom_frozen_s the arm holds (C = 0)."""
    rig = Rig(_scenario(v_ref=0.02))
    drive = rig.hub.view("base").publisher("base/cmd_vel")

    def tick():
        drive.put(CmdVel(vx=0.0, vy=0.03, omega=0.0))  # along the line: the reference stays in range
        rig.clock.call_at(rig.clock.now() + 0.5, tick)

    rig.clock.call_at(0.0, tick)
    rig.run(3.0)
    assert rig.ref.value.C > 0 and "odom_frozen" not in rig.arm.counters
    rig.plant.freeze_odom = True
    limit = rig.arm.safety.odom_frozen_s
    rig.run(3.0 + limit - 0.1)
    assert rig.ref.value.C > 0  # not yet: a still pose alone is no verdict
    rig.run(3.0 + limit + 0.3)
    assert rig.arm.counters["odom_frozen"] == 1 and rig.ref.value.C == 0.0 and rig.arm.mode == "hold_frozen_odom"
    assert rig.plant.counters["odom_frozen_sent"] >= 5
    rig.plant.freeze_odom = False
    rig.run(3.0 + limit + 1.0)
    assert rig.ref.value.C > 0 and rig.arm.mode == "run", (rig.arm.mode, rig.arm.counters, rig.ref.value)


@pytest.mark.timeout(60)
def test_an_arm_started_with_its_gripper_on_the_path_takes_it_up_there():
    """A restarted arm finds its gripper where its predecessor left it (the brakes held it): it goes on from there
    rather than from s = 0, which may lie behind a base that has moved on."""
    sc = _scenario(v_ref=0.02)
    q0 = ik.nearest_position(world_to_base(sc.path.p(0.4), sc.base_start), ik.Q_HOME)
    rig = Rig(sc, q0=q0)
    rig.run(1.0)
    assert rig.arm.counters["resumed"] == 1
    assert 0.4 <= rig.ref.value.s < 0.45
    _, _, _, e = rig.arrays()
    assert e.max() < 0.01  # no swing back to p(0)
    fresh = Rig(sc)  # a first start: the gripper is put at p(0)
    fresh.run(1.0)
    assert "resumed" not in fresh.arm.counters and fresh.ref.value.s < 0.05


@pytest.mark.timeout(60)
def test_a_restarted_plant_back_at_its_start_pose_is_taken_up_where_its_gripper_stands():
    """kill -9 of the plant, restarted: the robot is back at its start pose (gripper at p(0)) while the arm held
    s = 0.4; the arm takes the path up anew from the gripper (plant_restart), as a restarted arm does, instead of
    driving the command at a reference that now stands far away (CI: IK refusing for 10 s and more)."""
    sc = _scenario(v_ref=0.02)
    rig = Rig(sc)
    rig.run(11.0)
    s_held = rig.ref.value.s
    assert s_held > 0.3 and "plant_restart" not in rig.arm.counters
    rig.plant.js_on = rig.plant.odom_on = False  # the plant process is gone ...
    rig.run(13.0)
    assert rig.arm.mode == "brake"
    fresh = Plant(rig.clock, rig.hub.view("plant"), sc, _q0(sc))  # ... and restarted: a new incarnation
    rig.plant = fresh
    run_virtual(rig.clock, [fresh], 14.0)
    assert rig.ref.value.s < 0.05  # from where the gripper stands, not from s = 0.4
    assert rig.arm.counters["plant_restart"] == 1
    t0 = rig.clock.now()
    rig.run(t0 + 5.0)
    t, s, C, e = rig.arrays(t0=t0 + 1.0)
    assert (C > 0).all() and s[-1] > s[0] + 0.1  # tracking again, at once
    assert e.max() < 0.01
    assert rig.arm.counters["plant_restart"] == 1  # the old plant's silence and its successor's stream: one restart


@pytest.mark.timeout(60)
def test_an_unreachable_reference_is_clamped_never_nan():
    path = Line((1.0, 0.0, 0.1), (1.2, 0.0, 0.1))  # beyond the 0.877 m reach from a base at rest
    rig = Rig(_scenario(path=path), q0=ik.Q_HOME)
    rig.run(3.0)
    _, s, C, _ = rig.arrays()
    assert (C == 0.0).all() and (s == 0.0).all()  # the reference waits for a base that never comes
    assert rig.arm.counters["ik_clamped"] > 0
    assert all(np.all(np.isfinite(m.tau)) for m in rig.torques)
    q = rig.plant.world.arm.q
    assert np.all(q >= Q_LIMITS[:, 0]) and np.all(q <= Q_LIMITS[:, 1])
    # the arm stretched towards the reference, as far as the workspace allows
    p = wrist_centre(q)
    assert np.linalg.norm(p) > 0.85 and p[0] > 0.8


@pytest.mark.timeout(60)
def test_runs_on_the_wall_clock_and_stops_safely():
    """run_wall (the process runner's loop): without a plant the arm only asks for brakes, then stops braked."""
    clock = WallClock()
    hub = InMemoryBus(clock)
    arm = ArmNode(clock, hub.view("arm"), _scenario())
    got: list[JointTorque] = []
    health = hub.view("monitor")
    health.subscribe("arm/joint_torque", got.append)
    h = health.latest("arm/health")
    run_wall(arm, clock, threading.Event(), gc_in_slack=False, duration=1.2)
    assert len(got) >= 10  # ~65 Hz brake requests (loose: the machine is shared)
    assert all(m.brake and not np.any(m.tau) for m in got)
    assert got[-1].js_seq == 0  # the final one from stop(): nothing was ever answered
    assert h.value is not None and "cart" in h.value.tasks
    # the PID's joint states are declared periodic (run_wall starts the Cartesian step after an answer), and a
    # plant that never sent one holds nothing up
    assert arm.arrivals is not None and arm.arrivals.period == pytest.approx(1.0 / arm.scenario.params.rates.pid_hz)
    assert "answer_waits" not in arm.counters


@pytest.mark.timeout(60)
def test_gravity_feed_forward_takes_the_load_off_the_integral():
    from common.puma560 import gravity

    held = {}
    for ff in (False, True):
        sc = _scenario(v_ref=1e-4)  # the reference all but stands still: the arm holds its start pose
        sc = sc.with_params(arm=dataclasses.replace(sc.params.arm, gravity_ff=ff))
        rig = Rig(sc)
        rig.run(1.5)
        held[ff] = list(rig.arm.pid.integral)
        g = gravity(rig.plant.world.arm.q)
    assert abs(g[1]) > 10.0  # joint 2 carries the upper arm
    # same run, same noise: with feed-forward the integral no longer carries the gravity torque (what is
    # left is Coulomb friction, about 14 N m on joint 2, as the odometry noise keeps the set-point moving)
    assert held[False][1] - held[True][1] == pytest.approx(g[1], abs=2.0)
    assert abs(held[True][1]) < abs(held[False][1])


@pytest.mark.timeout(120)
def test_a_jump_of_the_base_pose_restarts_the_command_and_tracking_resumes():
    """A restarted plant comes back at its start pose: the arm's world-frame command is then out of reach. The IK
    refuses it, and after RESEED_AFTER_S the arm restarts the command from where it is and tracks again."""
    from rt_arm.node import RESEED_AFTER_S

    rig = Rig(_scenario(v_ref=0.02))
    rig.run(6.0)
    s_before = rig.ref.value.s
    w = rig.plant.world
    for o in (w.base, w.odometry):  # the base (and what odometry says of it) is 0.2 m back at once; the
        o.x -= 0.2                   # reference stays inside (R_min, R_max), so it need not wait for a base
    rig.run(6.0 + 1.0)
    assert rig.arm.counters.get("reseed", 0) >= 1, "the refused command was never restarted"
    assert rig.arm.counters.get("ik_jump", 0) * rig.arm.dt_cart < 2 * RESEED_AFTER_S + 0.1
    rig.run(6.0 + 10.0)
    t, s, C, e = rig.arrays(t0=6.0 + 6.0)
    assert s[-1] > s_before + 0.05, "the reference did not move again"
    assert e.max() < 0.02, f"tracking did not resume: error {e.max() * 1000:.1f} mm"


@pytest.mark.timeout(60)
def test_an_arm_holding_before_it_has_taken_the_path_up_publishes_no_reference():
    """A (re)started arm whose first Cartesian steps hold (here: a joint state older than joint_state_stale_s, as
    on a loaded machine while the process starts) does not yet know where on the path it is: it publishes no
    gripper_ref until it has taken the path up where its gripper stands (CI: a restarted arm's first reference
    said s = 0 while its gripper stood 0.34 m along the path, and the base was told the reference was there)."""
    sc = _scenario(v_ref=0.02)
    q0 = ik.nearest_position(world_to_base(sc.path.p(0.4), sc.base_start), ik.Q_HOME)
    rig = Rig(sc, q0=q0)
    clock, plant, arm = rig.clock, rig.plant, rig.arm
    plant.step()
    plant.publish_odom()
    clock.run_until(0.001)
    clock.run_until(0.001 + 2 * arm.safety.joint_state_stale_s)  # the joint state goes stale, the odometry not
    arm.cart_step()
    assert arm.mode == "hold_joint_state" and rig.ref.count == 0
    plant.world.arm.engage_brakes()  # the plant's time ran on meanwhile, the arm held where it stands
    plant.world.run(clock.now() - plant.world.t - plant.dt)
    plant.step()  # a fresh joint state, in plant time too
    clock.run_until(clock.now() + 0.001)
    arm.cart_step()
    assert rig.ref.count == 1 and 0.4 <= rig.ref.value.s < 0.45  # taken up where the gripper stands
