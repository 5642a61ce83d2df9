"""BaseNode: safety behaviour, frames, and closed-loop runs on the in-memory bus with a kinematic base.

The closed loops use two small test doubles: a kinematic plant (integrates cmd_vel exactly, publishes
exact odometry and a ray-cast scan) and a test arm (a virtual vehicle that moves the reference along a
path at v_ref while C = 1, C from docs/method.md's bounds on the odometry it receives).
"""

import math
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from base_host import node as node_mod
from base_host.node import BaseNode
from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.messages import CmdVel, GripperRef, Odom, PoseEst, Scan
from common.node import Node, run_virtual
from common.obstacles import CircleObstacle, WallObstacle
from common.params import BaseParams, LocalisationParams, PaperParams, Params, PlantParams, Rates
from common.paths import Line, Path
from common.scenario import Scenario

P = PaperParams()
RATES, BASE, PLANT = Rates(), BaseParams(), PlantParams()


# ---------------------------------------------------------------- test doubles

class KinematicPlant(Node):
    """Integrates the latest cmd_vel at ``hz``; publishes exact odometry and a scan (the ``cast`` fixture)."""

    name = "plant"

    def __init__(self, clock, bus, pose, obstacles, cast, rates=RATES, hz=50.0, noise=0.0):
        super().__init__(clock, bus)
        self.pose = np.array(pose, dtype=float)
        self.obstacles, self.cast, self.noise, self.dt = list(obstacles), cast, noise, 1.0 / hz
        self.rng = np.random.default_rng(7)
        self._cmd = self.latest("base/cmd_vel")
        self._odom = self.publisher("plant/odom")
        self._scan = self.publisher("plant/scan")
        self.trace = [self.pose[:2].copy()]
        self.every(hz, self.integrate)
        self.every(rates.odom_hz, self.publish_odom)
        self.every(rates.scan_hz, self.publish_scan)

    def integrate(self):
        c = self._cmd.value
        if c is not None:
            self.pose[0] += c.vx * self.dt
            self.pose[1] += c.vy * self.dt
        self.trace.append(self.pose[:2].copy())

    def publish_odom(self):
        self._odom.put(Odom(*self.pose))

    def publish_scan(self):
        self._scan.put(self.cast(tuple(self.pose), self.obstacles, noise=self.noise, rng=self.rng))

    def clearance(self) -> np.ndarray:
        """True distance [m] from the base centre to the nearest obstacle surface, every integration step."""
        return np.array([min(o.distance(p) for o in self.obstacles) for p in self.trace])


class TestArm(Node):
    """Virtual vehicle: ds/dt = C v_ref / ||p'(s)||, C = 1 while d_cyl > R_min and d_sph < R_max."""

    name = "arm"
    __test__ = False  # not a pytest class

    def __init__(self, clock, bus, path: Path, hz=20.0):
        super().__init__(clock, bus)
        self.path, self.dt, self.s = path, 1.0 / hz, 0.0
        self._odom = self.latest("plant/odom")
        self._ref = self.publisher("arm/gripper_ref")
        self.log: list[tuple[float, float, float]] = []  # (t, s, C)
        self.every(hz, self.tick)

    def tick(self):
        odom = self._odom.value
        r_dg = self.path.p(self.s)
        C = 0.0
        r_b = np.zeros(3)
        if odom is not None:
            r_b = np.array([odom.x, odom.y, 0.0])
            d = r_dg - r_b
            C = 1.0 if math.hypot(d[0], d[1]) > P.R_min and np.linalg.norm(d) < P.R_max else 0.0
            self.s = min(1.0, self.s + C * P.v_ref * self.dt / self.path.speed(self.s))
        self.log.append((self.clock.now(), self.s, C))
        self._ref.put(GripperRef(r_dg=self.path.p(self.s), s=self.s, C=C, r_g=r_dg, r_b=r_b, done=self.s >= 1.0))

    def waits(self) -> list[float]:
        """Durations [s] of the episodes with C = 0 (after the first odometry)."""
        out, start = [], None
        for t, _, C in self.log[1:]:
            if C == 0.0 and start is None:
                start = t
            elif C == 1.0 and start is not None:
                out.append(t - start)
                start = None
        if start is not None:
            out.append(math.inf)
        return out


def closed_loop(cast, path, obstacles, base_pose, t_end, B=BASE, noise=0.0):
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    sc = Scenario(name="t", path=path, obstacles=tuple(obstacles), base_start=base_pose,
                  params=Params(base=B))
    plant = KinematicPlant(clock, hub.view("plant"), base_pose, obstacles, cast, noise=noise)
    arm = TestArm(clock, hub.view("arm"), path)
    base = BaseNode(clock, hub.view("base"), sc)
    run_virtual(clock, [plant, arm, base], t_end, stop=lambda: arm.s >= 1.0)
    return plant, arm, base


def entered_R_L_after_outside(clearance: np.ndarray) -> float:
    """Least clearance [m] after the first time it exceeded R_L (inf if it never did)."""
    out = np.flatnonzero(clearance > P.R_L)
    return float(clearance[out[0]:].min()) if out.size else math.inf


RECEDING = Line((0.6, 0.0, 0.0), (2.6, 0.0, 0.0))


# ---------------------------------------------------------------- closed loop

@pytest.mark.timeout(60)
@pytest.mark.parametrize("noise", [0.0, 0.005])
def test_obstacle_exactly_between_base_and_receding_reference_no_deadlock(cast, noise):
    """(a) The sum alone stalls in front of the obstacle; the rule takes the base round it, the reference
    regains (R_min, R_max) after every wait in finite time and reaches the end of the path."""
    obs = CircleObstacle((1.0, 0.0), 0.1)
    plant, arm, base = closed_loop(cast, RECEDING, [obs], (0.0, 0.0, 0.0), 150.0, noise=noise)
    assert base.counters.get("boundary_entries", 0) >= 1, "the anti-deadlock rule never fired"
    assert arm.s == 1.0, f"deadlock: the reference stopped at s = {arm.s:.3f}"
    waits = arm.waits()
    assert waits and max(waits) < 20.0, f"waits for the base: {waits}"
    assert plant.pose[0] > 1.5  # past the obstacle
    assert entered_R_L_after_outside(plant.clearance()) >= P.R_L - 0.005  # (c)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("dy, radius", [(0.02, 0.3), (0.1, 0.1), (0.1, 0.3), (0.2, 0.3), (0.3, 0.1)])
def test_obstacle_off_the_line_never_entered_and_passed(cast, dy, radius):
    """(c) Obstacles a little off the line: whether the rule fires or the sum slides round, R_L holds."""
    obs = CircleObstacle((1.0 + radius, dy), radius)
    plant, arm, _ = closed_loop(cast, RECEDING, [obs], (0.0, 0.0, 0.0), 150.0, noise=0.005)
    assert arm.s == 1.0 and max(arm.waits() or [0.0]) < 20.0
    assert entered_R_L_after_outside(plant.clearance()) >= P.R_L - 0.005


@pytest.mark.timeout(60)
@pytest.mark.parametrize("side", [1, -1])
def test_wall_between_two_regions_is_followed_not_crossed(cast, side):
    """(b) A wall between the base and the reference: the base follows it round its end, never through."""
    wall = WallObstacle((1.0, -1.0), (1.0, 1.4), 0.1)
    plant, arm, base = closed_loop(cast, RECEDING, [wall], (0.0, 0.0, 0.0), 200.0,
                                   B=BaseParams(boundary_side=side))
    tr = np.array(plant.trace)
    assert np.all(plant.clearance() > 0.0)
    left = tr[:, 0] < 1.0
    crossings = np.flatnonzero(left[:-1] != left[1:])
    for i in crossings:  # every passage from one region to the other goes round an end of the wall
        y = tr[i, 1]
        assert y < -1.0 - 0.05 or y > 1.4 + 0.05, f"crossed the wall at y = {y:.2f}"
    assert tr[-1, 0] > 1.2 and arm.s == 1.0
    # the side kept: it went round the end on the side the rule picked (symmetric set-up: boundary_side)
    assert (np.min(tr[:, 1]) < -1.0) == (side == 1) and (np.max(tr[:, 1]) > 1.4) == (side == -1)
    assert entered_R_L_after_outside(plant.clearance()) >= P.R_L - 0.005  # (c)


@pytest.mark.timeout(60)
def test_without_the_hold_the_base_dithers_in_front_of_a_wall(cast):
    """Why the rule is held while the wall blocks: active in the band only, it cannot get the base round."""
    wall = WallObstacle((1.0, -1.0), (1.0, 1.4), 0.1)
    plant, arm, base = closed_loop(cast, RECEDING, [wall], (0.0, 0.0, 0.0), 120.0,
                                   B=BaseParams(boundary_hold=False))
    assert arm.s < 1.0 and plant.pose[0] < 1.0
    assert base.counters.get("boundary_entries", 0) > 5  # in and out of the band again and again


@pytest.mark.timeout(60)
def test_open_field_tracking_stays_in_bounds(cast):
    """No obstacle: the base keeps the reference in (R_min, R_max) all the way; C never drops."""
    path = Line((0.0, 0.0, 0.0), (1.5, 0.0, 0.0))
    plant, arm, base = closed_loop(cast, path, [CircleObstacle((5.0, 5.0), 0.1)], (0.0, -0.6, 0.0), 60.0)
    assert arm.s == 1.0 and arm.waits() == []


# ---------------------------------------------------------------- the node's own behaviour

class Harness:
    """A BaseNode on a virtual clock, fed by hand; ``cmd()`` is the last command it published (the paper's
    translation-only base unless ``heading``: then ``omega()`` is its turn rate)."""

    def __init__(self, plant=PLANT, heading=False):
        self.clock = VirtualClock()
        hub = InMemoryBus(self.clock)
        self.heading = heading
        sc = Scenario(name="t", path=RECEDING, params=Params(plant=plant, base=BaseParams(heading_control=heading)))
        self.base = BaseNode(self.clock, hub.view("base"), sc)
        feed = hub.view("feed")
        self.odom, self.scan, self.ref = (feed.publisher(t) for t in ("plant/odom", "plant/scan", "arm/gripper_ref"))
        self._cmd = hub.view("sink").latest("base/cmd_vel")

    def feed(self, odom=(0.0, 0.0, 0.0), r_dg=(1.0, 0.0, 0.0), scan=None, done=False, r_g=None):
        if odom is not None:
            self.odom.put(Odom(*odom))
        if r_dg is not None:
            self.ref.put(GripperRef(r_dg=np.array(r_dg), s=0.5, C=1.0, r_g=np.array(r_g if r_g is not None else r_dg),
                                    r_b=np.zeros(3), done=done))
        self.scan.put(scan if scan is not None else Scan(-math.pi, 2 * math.pi / 720, np.full(720, 8.0)))

    def step(self, at=None):
        if at is not None:
            self.clock.t = at
        self.base.step()
        return self.cmd()

    def cmd(self):
        c = self._cmd.value
        assert isinstance(c, CmdVel) and (self.heading or c.omega == 0.0)
        return np.array([c.vx, c.vy])

    def omega(self):
        return self._cmd.value.omega


def test_far_reference_means_full_speed_towards_it():
    h = Harness()
    h.feed(r_dg=(0.0, 2.0, 0.1))
    assert h.step() == pytest.approx([0.0, P.V_max])
    assert h.base.last.rule == "sum" and h.base.last.reason == ""


def test_heading_turns_the_base_towards_a_reference_round_the_side_and_leaves_translation_alone():
    """Issue 19: a reference 120 degrees round (joint 1 would need ~133 of its 160 degrees) turns the base at the
    full rate, the way that brings it to the front; the translation command is the paper's, unchanged."""
    paper, h = Harness(), Harness(heading=True)
    b = math.radians(120.0)
    r_dg = (0.6 * math.cos(b), 0.6 * math.sin(b), 0.0)  # in the dead zone: no translation
    for x in (paper, h):
        x.feed(r_dg=r_dg)
    assert np.all(paper.step() == 0.0) and np.all(h.step() == 0.0)
    assert h.omega() == BaseParams().omega_max and h.base.counters["heading"] == 1
    assert h.base.last.q1_ref == pytest.approx(b + math.asin(0.15005 / 0.6))
    h.feed(r_dg=(0.6, 0.1, 0.0))  # well in front: no turn
    h.step()
    assert h.omega() == 0.0 and h.base.counters["heading"] == 1
    # a wound arm (gripper at joint 1 = -160 deg) and a reference across the sector: turn the other way (round
    # the front), not the short way across
    b_g = math.radians(-160.0) - math.asin(0.15005 / 0.6)
    h.feed(r_dg=(0.64 * math.cos(math.radians(149)), 0.64 * math.sin(math.radians(149)), 0.0),
           r_g=(0.6 * math.cos(b_g), 0.6 * math.sin(b_g), 0.0))
    h.step()
    assert h.omega() == -BaseParams().omega_max
    h.feed(odom=None, r_dg=None)  # a safety stop: no turn either
    h.step(at=10.0)
    assert h.omega() == 0.0 and h.base.last.reason


def test_no_odometry_yet_is_zero_and_counted():
    h = Harness()
    h.feed(odom=None)
    assert np.all(h.step() == 0.0) and h.base.counters["no_odom"] == 1


@pytest.mark.parametrize("stale, reason", [("ref", "ref_stale"), ("scan", "scan_stale"), ("odom", "odom_stale")])
def test_stale_inputs_give_zero_velocity(stale, reason):
    h = Harness()
    h.feed(r_dg=(2.0, 0.0, 0.0))
    assert np.linalg.norm(h.step(at=0.3)) == pytest.approx(P.V_max)  # fresh enough: moving
    h.clock.t = 0.4
    if stale != "odom":
        h.odom.put(Odom(0.0, 0.0, 0.0))
    if stale != "ref":
        h.ref.put(GripperRef(r_dg=np.array([2.0, 0, 0]), s=0.5, C=1.0, r_g=np.zeros(3), r_b=np.zeros(3)))
    if stale != "scan":
        h.scan.put(Scan(-math.pi, 2 * math.pi / 720, np.full(720, 8.0)))
    assert np.all(h.step(at=0.6) == 0.0)  # the stale one is 0.6 s old (> 0.5 s)
    assert h.base.counters[reason] == 1


def test_frozen_odometry_with_fresh_stamps_stops_the_base_then_it_tries_again():
    """The same pose re-sent, freshly stamped, while the base keeps commanding motion: after odom_frozen_s the
    command is zero (odom_frozen), held while the pose stays the same, judged again after odom_frozen_retry_s;
    odometry that moves again clears it at once."""
    h = Harness()
    sf = h.base.safety
    t, moving = 0.0, []
    while t < sf.odom_frozen_s + sf.odom_frozen_retry_s + 0.6:
        h.clock.t = t
        h.feed(odom=(0.0, 0.0, 0.0), r_dg=(2.0, 0.0, 0.0))  # fresh stamps, one pose: frozen values
        moving.append((t, bool(np.linalg.norm(h.step()) > 0)))
        t += 0.5
    stopped = [t for t, m in moving if not m]
    assert moving[0][1] and stopped[0] == pytest.approx(sf.odom_frozen_s, abs=0.5)
    assert h.base.counters["odom_frozen"] >= 2
    assert [t for t, m in moving if m and t > stopped[0]][0] >= stopped[0] + sf.odom_frozen_retry_s  # tried again
    h.clock.t = t
    h.feed(odom=(0.02, 0.0, 0.0), r_dg=(2.0, 0.0, 0.0))  # the pose moves: live odometry
    assert np.linalg.norm(h.step()) > 0


def test_a_base_told_to_stand_still_never_takes_its_unchanging_odometry_for_frozen():
    h = Harness()
    for k in range(20):  # 10 s in the dead zone: zero commands, one pose
        h.clock.t = 0.5 * k
        h.feed(odom=(0.0, 0.0, 0.0), r_dg=(0.6, 0.0, 0.0))
        assert np.all(h.step() == 0.0)
    assert "odom_frozen" not in h.base.counters


def test_missing_reference_and_malformed_scan_are_zero_and_counted():
    h = Harness()
    h.feed(r_dg=None)
    assert np.all(h.step() == 0.0) and h.base.counters["ref_stale"] == 1
    h.feed(scan=Scan(0.0, 0.0, np.ones(10)))  # no angular resolution: a broken sensor is not free space
    assert np.all(h.step() == 0.0) and h.base.counters["scan_angles"] == 1


def test_mount_offset_moves_r_b_onto_the_joint_1_axis():
    """r_b = (x, y, 0) + Rz(theta) (mount_xy, 0): a reference 0.6 m from the axis is in the dead zone."""
    h = Harness(PlantParams(mount_xy=(0.2, 0.0)))
    th = math.pi / 2
    h.feed(odom=(1.0, 1.0, th), r_dg=(1.0 + 0.6, 1.0 + 0.2, 0.0))  # axis at (1.0, 1.2)
    assert np.all(h.step() == 0.0)
    h.feed(odom=(1.0, 1.0, 0.0), r_dg=(1.0 + 0.6, 1.0 + 0.2, 0.0))  # axis at (1.2, 1.0): 0.45 m, back off
    assert h.step() @ np.array([0.6, 0.2]) < 0.0


def test_path_done_keeps_coordinating_then_rests_in_the_dead_zone():
    h = Harness()
    h.feed(r_dg=(2.0, 0.0, 0.0), done=True)
    assert np.linalg.norm(h.step()) == pytest.approx(P.V_max)
    h.feed(odom=(1.4, 0.0, 0.0), r_dg=(2.0, 0.0, 0.0), done=True)
    assert np.all(h.step() == 0.0)


def test_obstacle_in_the_scan_pushes_the_base_away(cast):
    h = Harness()
    obs = CircleObstacle((0.0, 0.35), 0.1)  # 0.25 m from the base centre: inside R_L
    h.feed(odom=(0.0, 0.0, 0.4), r_dg=(0.6, 0.0, 0.0), scan=cast((0.0, 0.0, 0.4), [obs]))
    v = h.step()
    assert v == pytest.approx([0.0, -P.V_max], abs=0.01)
    assert h.base.last.d_obstacle == pytest.approx(0.25, abs=0.005)


def test_stop_publishes_zero():
    h = Harness()
    h.feed(r_dg=(2.0, 0.0, 0.0))
    assert np.linalg.norm(h.step()) > 0
    h.base.stop()
    assert np.all(h.cmd() == 0.0)


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture], max_examples=60)
@given(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-1e3, 1e3)),
       st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-10, 10)),
       st.lists(st.floats(-1.0, 10.0), min_size=0, max_size=800), st.floats(-4, 4), st.floats(-0.1, 0.1))
def test_never_nan_never_above_V_max(odom, r_dg, ranges, a0, step):
    h = Harness()
    h.feed(odom=odom, r_dg=r_dg, scan=Scan(a0, step, np.array(ranges, dtype=float), 8.0))
    v = h.step()
    assert np.all(np.isfinite(v)) and np.linalg.norm(v) <= P.V_max * (1 + 1e-9)


# ---------------------------------------------------------------- the laser localisation in the node (finding 15)

LANDMARK = CircleObstacle((1.5, -0.4), 0.1)


class LocHarness:
    """A BaseNode with the laser localisation on, on a virtual clock, fed odometry and scans by hand; ``estimates``
    are the ``base/pose_est`` messages published, with the clock time each went out."""

    def __init__(self, cast, obstacles=(LANDMARK,)):
        self.clock = VirtualClock()
        self.hub = hub = InMemoryBus(self.clock)
        self.obstacles, self.cast = list(obstacles), cast
        sc = Scenario(name="t", path=RECEDING, obstacles=tuple(obstacles),
                      params=Params(localisation=LocalisationParams(landmarks=True)))
        self.base = BaseNode(self.clock, hub.view("base"), sc)
        feed = hub.view("feed")
        self.odom, self.scan = feed.publisher("plant/odom"), feed.publisher("plant/scan")
        self.estimates: list[tuple[float, PoseEst]] = []
        hub.view("arm").subscribe("base/pose_est", lambda m: self.estimates.append((self.clock.now(), m)))

    def put(self, t, pose=(0.0, 0.0, 0.0), scan=True, odom=True):
        self.clock.t = t
        if odom:
            self.odom.put(Odom(*pose))
        if scan:
            self.scan.put(self.cast(pose, self.obstacles, noise=0.005, rng=np.random.default_rng(int(10 * t))))


def test_an_odometry_delivery_is_only_stored_and_the_localise_task_fuses_it(cast):
    """Finding 15: the fusion used to run inside the plant/odom callback, on the transport thread. Now a delivery
    stores the message and nothing else; the node's ``localise`` task fuses what came in, in arrival order, and
    publishes one estimate per odometry sample."""
    h = LocHarness(cast)
    assert "localise" in [t.name for t in h.base.tasks]
    h.put(0.0)
    h.put(0.1, pose=(0.01, 0.0, 0.0), odom=False)
    h.put(0.2, pose=(0.02, 0.0, 0.0))
    assert h.estimates == [] and h.base.loc.counts["estimates"] == 0, "the delivery fused: work on the link's thread"
    h.base.localise()
    assert [round(m.odom_x, 6) for _, m in h.estimates] == [0.0, 0.02]
    assert h.base.loc.counts["scans"] == 2 and h.base.loc.counts["matched"] == 2
    h.base.localise()
    assert len(h.estimates) == 2, "each sample is fused once"


def test_a_delivery_never_waits_for_the_node_lock(cast):
    """While the node's lock is held (a fusion, a step in progress) odometry and scans are still delivered: the
    transport thread, which carries every other topic of the link as well, is never held up by the node."""
    h = LocHarness(cast)
    held, release, delivered = threading.Event(), threading.Event(), threading.Event()

    def hold():
        with h.base.lock:
            held.set()
            release.wait(10.0)

    def deliver():
        h.put(0.0)
        delivered.set()

    holder = threading.Thread(target=hold)
    holder.start()
    assert held.wait(10.0)
    link = threading.Thread(target=deliver, daemon=True)
    link.start()
    try:
        assert delivered.wait(5.0), "the delivery waited for the node lock"
    finally:
        release.set()
        holder.join()
        link.join(10.0)
    h.base.localise()
    assert len(h.estimates) == 1


def test_the_step_acts_on_the_estimate_of_the_latest_odometry(cast):
    """Odometry delivered after the last localise tick (on the wall clock, any time): the step fuses it first, so
    the command uses the correction of that very sample, and the estimate goes out before the command."""
    h = LocHarness(cast)
    h.put(0.0)
    h.base.localise()
    order: list[str] = []
    for topic in ("base/pose_est", "base/cmd_vel"):
        h.hub.view("probe-" + topic).subscribe(topic, lambda m, topic=topic: order.append(topic))
    h.put(0.2, pose=(0.02, 0.0, 0.0))
    h.base.step()
    assert h.base.correction.t_rx == h.base._odom.t_rx == 0.2
    assert order == ["base/pose_est", "base/cmd_vel"]


def test_each_odometry_sample_gets_its_estimate_at_its_own_instant_in_a_closed_loop(cast):
    """The kinematic plant, the test arm and the base with the localisation on, on one virtual clock: one
    ``base/pose_est`` per odometry sample, out at the sample's own instant (the localise ticks fall on the odometry
    ticks), for that sample's pose; every base step acts on the correction of the latest odometry it has."""
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    obstacles = [LANDMARK]
    sc = Scenario(name="t", path=RECEDING, obstacles=tuple(obstacles), base_start=(0.0, 0.0, 0.0),
                  params=Params(localisation=LocalisationParams(landmarks=True)))
    plant = KinematicPlant(clock, hub.view("plant"), (0.0, 0.0, 0.0), obstacles, cast, noise=0.005)
    arm = TestArm(clock, hub.view("arm"), RECEDING)
    base = BaseNode(clock, hub.view("base"), sc)
    probe = hub.view("probe")
    odoms: list[tuple[float, Odom]] = []
    ests: list[tuple[float, PoseEst]] = []
    probe.subscribe("plant/odom", lambda m: odoms.append((clock.now(), m)))
    probe.subscribe("base/pose_est", lambda m: ests.append((clock.now(), m)))
    steps: list[tuple[float | None, float]] = []
    compute = base.compute

    def watched(now):
        steps.append((base.correction.t_rx, base._odom.t_rx))
        return compute(now)

    base.compute = watched
    run_virtual(clock, [plant, arm, base], 6.0)
    assert len(ests) == len(odoms) > 25
    for (t_o, o), (t_e, e) in zip(odoms, ests, strict=True):
        assert t_e == t_o and (e.odom_x, e.odom_y, e.odom_theta) == (o.x, o.y, o.theta)
    assert sum(e.landmarks > 0 for _, e in ests) > 20
    assert len(steps) > 10 and all(t_c == t_o for t_c, t_o in steps), steps


def test_a_stalled_localisation_holds_a_bounded_inbox_and_counts_what_it_pushed_out(cast):
    """Deliveries with no localise tick for a long while (a stalled node): the inbox keeps the latest INBOX_MAX,
    counts the rest (``loc_inbox_dropped`` in health), and the filter then fuses what it kept."""
    h = LocHarness(cast)
    n = node_mod.INBOX_MAX + 10
    for k in range(n):
        h.put(0.2 * k, pose=(0.02 * k, 0.0, 0.0), scan=False)
    assert h.base.health().counters["loc_inbox_dropped"] == 10
    h.base.localise()
    assert len(h.estimates) == node_mod.INBOX_MAX
    assert h.estimates[-1][1].odom_x == pytest.approx(0.02 * (n - 1))
