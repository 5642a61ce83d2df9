import numpy as np
import pytest

from common import puma560
from common.bus import InMemoryBus
from common.clock import Clock, VirtualClock
from common.messages import CmdVel, Health, JointState, JointTorque, decode, encode
from common.node import Node, run_virtual
from common.obstacles import CircleObstacle
from common.params import Params
from common.paths import Line
from common.scenario import Scenario
from sim_plant.node import PlantNode

Q0 = np.array([0.2, 0.6, -0.4, 0.3, 0.5, -0.2])
KP = np.array([2500.0, 5000.0, 2500.0, 200.0, 150.0, 120.0])
KD = np.array([150.0, 300.0, 120.0, 8.0, 6.0, 5.0])


def scenario(**kw):
    return Scenario(name="t", path=Line((0.5, 0.0, 0.0), (1.0, 0.0, 0.0)),
                    obstacles=(CircleObstacle((1.5, 0.0), 0.1),), base_start=(0.0, 0.0, 0.0), seed=5,
                    params=Params(**kw))


class PDArm(Node):
    """A test driver on the other end of the bus: joint PD + gravity at 1 kHz, answering each joint state."""

    name = "arm"

    def __init__(self, clock, bus, q_ref, silent=(), brake_at=None):
        super().__init__(clock, bus)
        self.js = self.latest("plant/joint_state")
        self.pub = self.publisher("arm/joint_torque")
        self.q_ref, self.silent, self.brake_at = q_ref, silent, brake_at
        self.every(1000.0, self.tick)

    def tick(self):
        m = self.js.value
        t = self.clock.now()
        if m is None or any(a <= t < b for a, b in self.silent):
            return
        tau = KP * (self.q_ref - m.q) - KD * m.dq + puma560.gravity(m.q)
        brake = self.brake_at is not None and t >= self.brake_at
        self.pub.put(JointTorque(tau, js_seq=m.seq, brake=brake))


class Recorder(Node):
    """Keeps every message of the given topics."""

    name = "rec"

    def __init__(self, clock, bus, topics):
        super().__init__(clock, bus)
        self.got = {t: [] for t in topics}
        for t in topics:
            bus.subscribe(t, self.got[t].append)


def rig(codec=False, **kw):
    clock = VirtualClock()
    hub = InMemoryBus(clock, codec=codec)
    sc = scenario(**kw)
    plant = PlantNode(clock, hub.view("plant"), sc, Q0)
    rec = Recorder(clock, hub.view("rec"), ["plant/joint_state", "plant/odom", "plant/scan", "plant/truth",
                                            "plant/health"])
    return clock, hub, plant, rec


@pytest.mark.timeout(60)
def test_publishes_at_its_rates_and_holds_a_pd_arm():
    clock, hub, plant, rec = rig(codec=True)  # every message through the wire codec
    arm = PDArm(clock, hub.view("arm"), Q0 + 0.05)
    run_virtual(clock, [plant, arm, rec], 2.0)
    g = rec.got
    assert len(g["plant/joint_state"]) == pytest.approx(2001, abs=1)
    assert len(g["plant/odom"]) == pytest.approx(11, abs=1)
    assert len(g["plant/scan"]) == pytest.approx(21, abs=1)
    assert len(g["plant/truth"]) == pytest.approx(2 * 65 + 1, abs=1)
    assert len(g["plant/health"]) == pytest.approx(3, abs=1)
    js = g["plant/joint_state"]
    assert js[0].braked and not js[-1].braked  # braked until the first torque command
    np.testing.assert_allclose(js[-1].q, Q0 + 0.05, atol=0.01)
    tr = g["plant/truth"][-1]
    assert tr.t == pytest.approx(2.0, abs=1e-3) and tr.clearance == pytest.approx(1.4) and not tr.contact
    same_time = [m for m in js if abs(m.stamp - tr.t) < 1e-9]  # joint states are stamped with plant time
    np.testing.assert_array_equal(tr.q, same_time[0].q)
    sc = g["plant/scan"][-1]
    assert len(sc.ranges) == 720 and sc.angle_min == pytest.approx(-np.pi)
    assert sc.ranges[360] == pytest.approx(1.4, abs=0.03)  # the obstacle dead ahead
    h = plant.health()
    assert h.counters["watchdog_trips"] == 0 and h.counters["braked"] == 0
    lat = h.tasks["loop_latency"]
    assert lat["n"] == pytest.approx(2000, abs=2) and lat["max"] < 1e-3  # virtual time: answered within a tick
    assert h.tasks["torque_gap_ontime"]["max"] <= 0.001 + 1e-12
    assert isinstance(decode(Health, encode(h)), Health)  # health is valid on the wire


@pytest.mark.timeout(60)
def test_torque_silence_brakes_within_50ms_and_fresh_torque_releases():
    clock, hub, plant, rec = rig()
    arm = PDArm(clock, hub.view("arm"), Q0, silent=[(1.0, 1.5)])
    run_virtual(clock, [plant, arm, rec], 2.0)
    js = rec.got["plant/joint_state"]
    braked = [m.stamp for m in js if m.braked and m.stamp > 0.5]
    assert braked, "the brakes never engaged"
    assert 1.0 < braked[0] <= 1.0 + 0.05 + 1e-9
    assert braked[-1] < 1.5 + 0.002  # released by the first fresh torque
    held = [m.q for m in js if m.braked and m.stamp > 0.5]
    np.testing.assert_array_equal(held[0], held[-1])
    c = plant.health().counters
    assert c["watchdog_trips"] == 1 and c["torque_silence_ontime_max_ms"] == pytest.approx(500, abs=2)


def test_brake_request_holds_the_arm():
    clock, hub, plant, rec = rig()
    arm = PDArm(clock, hub.view("arm"), Q0, brake_at=0.5)
    run_virtual(clock, [plant, arm, rec], 1.0)
    assert plant.world.arm.braked and plant.world.watchdog_trips == 0
    assert plant.health().counters["brake_requests"] == pytest.approx(500, abs=2)


def test_cmd_vel_moves_the_base_and_silence_brings_it_to_rest():
    clock, hub, plant, rec = rig()
    base_pub = hub.view("base").publisher("base/cmd_vel")
    for k in range(4):  # 2 Hz commands for 2 s
        clock.call_at(0.5 * k, lambda k=k: base_pub.put(CmdVel(0.1, 0.0, 0.0, t_odom=0.5 * k)))
    run_virtual(clock, [plant, rec], 2.95)
    tr = rec.got["plant/truth"][-1]
    assert tr.v_b[0] == pytest.approx(0.1, rel=1e-3)  # last command at 1.5 s, timeout 3 periods = 1.5 s
    run_virtual(clock, [], 6.0)
    tr = rec.got["plant/truth"][-1]
    assert abs(tr.v_b[0]) < 1e-4 and plant.health().counters["base_cmd_timeouts"] == 1
    odom = rec.got["plant/odom"][-1]
    assert odom.x == pytest.approx(tr.base[0], abs=0.02)


class ManualClock(Clock):
    """A wall-like clock the test moves by hand (lateness is measured on non-virtual clocks)."""

    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t


class StallRig:
    """A plant stepped by hand (``tick(now)``: plant time ``now``) and an arm answering by hand (``answer``)."""

    def __init__(self) -> None:
        self.clock = ManualClock()
        hub = InMemoryBus(self.clock)
        self.plant = PlantNode(self.clock, hub.view("plant"), scenario(), Q0)
        self.torque = hub.view("arm").publisher("arm/joint_torque")
        self.plant.start()
        self.dt, self.n = self.plant.dt, 0

    def tick(self, now: float) -> None:
        self.clock.t = now
        self.plant.step()
        self.n += 1

    def answer(self, seq: int, brake: bool = False) -> None:
        self.torque.put(JointTorque(puma560.gravity(self.plant.world.arm.q), js_seq=seq, brake=brake))

    def on_time(self, ticks: int) -> None:
        """``ticks`` ticks at their nominal time, each answered at once."""
        for _ in range(ticks):
            self.tick(self.n * self.dt)
            self.answer(self.plant._js_pub.seq)


def test_a_plant_stall_is_plant_time_the_burst_answers_are_refused_and_fresh_ones_release():
    """The plant process stalls 120 ms; the runner catches up back to back, and the arm answers each state of the
    burst 10 ticks late (its answers reach the plant in the middle of the burst): refused (torque_stale), so the
    silence runs on, the watchdog brakes during the catch-up and keeps the brakes until the first fresh answer."""
    r = StallRig()
    plant = r.plant
    r.on_time(100)
    t_stall = r.n * r.dt + 0.12
    for _ in range(120):
        r.tick(t_stall)
        r.answer(plant._js_pub.seq - 10)  # the answer to the state of 10 ticks ago
    c = plant.health().counters
    assert c["torque_stale"] == 120 and c["watchdog_trips"] == 1 and plant.world.arm.braked
    assert c["late_ticks"] >= 110
    r.on_time(1)  # on time again: a fresh answer
    assert not plant.world.arm.braked


@pytest.mark.parametrize("brake_first", [True, False])
def test_across_a_long_plant_stall_the_watchdog_trips_at_most_once_and_the_brakes_stay_on(brake_first):
    """The plant process stalls 3 s (the fault matrix's longest); the arm's brake requests queued meanwhile are
    taken before the burst's first tick or after it (the bus's thread and the catch-up race for the node lock). Either
    way the brakes are on through all 3000 catch-up ticks, whose answers come 10 ticks late (refused), and the
    watchdog trips at most once (deploy/faults/mesh.py, MAX_STALL_TRIPS): 0 when the brake request came first, 1
    when the burst reached the timeout first; the first fresh answer releases them."""
    from deploy.faults.mesh import MAX_STALL_TRIPS

    r = StallRig()
    plant = r.plant
    r.on_time(100)
    t_resume = r.n * r.dt + 3.0
    if brake_first:
        r.answer(plant._js_pub.seq, brake=True)  # queued during the stall
    braked = []
    for _ in range(3000):
        r.tick(t_resume)
        braked.append(plant.world.arm.braked)
        r.answer(plant._js_pub.seq - 10)
    c = plant.health().counters
    assert c["watchdog_trips"] == (0 if brake_first else 1) <= MAX_STALL_TRIPS
    assert c["torque_stale"] == 3000
    tail = braked if brake_first else braked[plant.world.watchdog.timeout_ticks:]
    assert all(tail), "the brakes came off in the burst"
    r.on_time(1)  # on time again
    assert not plant.world.arm.braked


def test_stop_brakes_and_says_so():
    clock, hub, plant, rec = rig()
    arm = PDArm(clock, hub.view("arm"), Q0)
    run_virtual(clock, [plant, arm, rec], 0.2)
    assert not plant.world.arm.braked
    plant.stop()
    assert plant.world.arm.braked and rec.got["plant/joint_state"][-1].braked
    assert plant.world.base.cmd == (0.0, 0.0, 0.0)


def test_bad_torque_objects_are_counted_not_applied():
    clock, hub, plant, rec = rig()
    pub = hub.view("arm").publisher("arm/joint_torque")
    plant.start()
    plant.step()
    pub.put(JointTorque(np.array([np.nan] * 6), js_seq=plant._js_pub.seq))
    pub.put(JointTorque(np.zeros(4), js_seq=plant._js_pub.seq))
    assert plant.world.arm.braked and plant.health().counters["torque_rejected"] == 2
    assert np.all(np.isfinite(plant.world.arm.tau))


def test_runs_are_deterministic():
    def run():
        clock, hub, plant, rec = rig()
        arm = PDArm(clock, hub.view("arm"), Q0 + 0.1)
        base_pub = hub.view("base").publisher("base/cmd_vel")
        clock.call_at(0.1, lambda: base_pub.put(CmdVel(0.1, 0.05, 0.2)))
        run_virtual(clock, [plant, arm, rec], 1.0)
        return ([(m.base.tolist(), m.r_g.tolist()) for m in rec.got["plant/truth"]],
                [(m.x, m.y, m.theta) for m in rec.got["plant/odom"]],
                [m.ranges.tolist() for m in rec.got["plant/scan"]])

    assert run() == run()


def test_joint_state_messages_are_snapshots():
    clock, hub, plant, rec = rig()
    arm = PDArm(clock, hub.view("arm"), Q0 + 0.1)
    run_virtual(clock, [plant, arm, rec], 0.1)
    js: list[JointState] = rec.got["plant/joint_state"]
    assert not np.array_equal(js[10].q, js[-1].q)  # later steps did not overwrite earlier messages


@pytest.mark.timeout(30)
def test_runs_on_the_wall_clock():
    """The same node under run_wall (no arm: it stays braked); no timing is asserted."""
    import threading

    from common.clock import WallClock
    from common.node import run_wall

    clock = WallClock()
    hub = InMemoryBus(clock)
    plant = PlantNode(clock, hub.view("plant"), scenario(), Q0)
    rec = Recorder(clock, hub.view("rec"), ["plant/joint_state", "plant/truth"])
    run_wall(plant, clock, threading.Event(), duration=0.2)
    js = rec.got["plant/joint_state"]
    assert len(js) > 10 and all(m.braked for m in js)
    assert plant.world.k == len(js) - 2  # one integration per tick after the first; stop() adds one more
    np.testing.assert_array_equal(js[-1].q, Q0)
    c = plant.health().counters
    assert c["late_ticks"] >= 0 and c["braked"] == 1
    # the torques are declared periodic (its slower tasks run after one, run_wall); no arm: nothing held up
    assert plant.arrivals is not None and plant.arrivals.period == pytest.approx(1e-3)
    assert "answer_waits" not in c


def test_substeps_are_honoured():
    from common.params import Rates

    clock, hub, plant, rec = rig(rates=Rates(plant_substeps=4))
    assert plant.world.arm.h == pytest.approx(0.00025)
    arm = PDArm(clock, hub.view("arm"), Q0 + 0.05)
    run_virtual(clock, [plant, arm, rec], 0.5)
    np.testing.assert_allclose(plant.world.arm.q, Q0 + 0.05, atol=0.01)
