"""The whole robot across a plant killed and restarted, in virtual time (the fault matrix's row "kill -9 plant").

The fault suite's scenario (``deploy.faults.registry``: a 10 m line, the base under way at 0.1 m/s, turning, the
laser localisation on). At T_KILL the plant process dies: it never runs again and nothing sent to it arrives
(emulated as a stall without end, ``common.node.Stall``). DOWN_S later a new plant process starts, a new bus
incarnation, at the scenario's start pose, braked. The arm has been braking meanwhile (joint state lost), its
set-points those of the old robot, whose base had turned: joint 1 more than 0.8 rad, joint 4 more than 0.6 rad
from the new robot's start pose.

The new robot's brakes are released by the first torque it accepts. That torque must hold it: the gravity torque
at its pose, not the old robot's command. The arm takes the restart at the first joint state of the new
incarnation, before it answers it (``rt_arm.node``, ``plant_restart``). Before, only its next Cartesian step did:
until then, up to one Cartesian period (15 ms here; 50 ms or more on a loaded host, as in the fault matrix), the
PID answered the new joint states with the old set-points at saturated torques. Here that flung the gripper 8.8 mm
(2.7 mm in z) at 30 ms. In a recorded fault matrix it went 5.5 cm sideways and 2.2 cm down in 90 ms, beyond the
row's z bound (steady z + 2 cm).
"""

from __future__ import annotations

import numpy as np
import pytest

from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.messages import GripperRef
from common.node import Stall, run_virtual, start_virtual
from common.puma560 import gravity
from common.scenario import load
from deploy.factory import initial_q, make_node
from deploy.faults.registry import write_scenario
from sim_plant.node import PlantNode

T_KILL, DOWN_S, AFTER_S = 5.0, 2.0, 1.0  #: [s] virtual time: the kill, the outage, the time watched after it


class Watched(PlantNode):
    """The real plant, logging each tick's true gripper against the latest reference computed from one of its own
    joint states (``GripperRef.t_plant``, a joint state's stamp, at or after ``born``), and every torque it is sent."""

    ref = None  #: the monitor's gripper_ref slot
    born = 0.0  #: [s] clock time this plant started

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self.rows: list[tuple[float, ...]] = []  #: (plant time [s], r_g,true [m] x3, r_g,true - r_dg [m] x3 or nan)
        self.torques: list[tuple[np.ndarray, bool, bool]] = []  #: (tau [N m], brake request, brakes on before it)

    def _on_torque(self, msg) -> None:
        braked = self.world.arm.braked
        super()._on_torque(msg)
        self.torques.append((np.array(msg.tau), bool(msg.brake), braked))

    def step(self) -> None:
        super().step()
        w = self.world
        m = self.ref.value if self.ref is not None else None
        r_g = w.truth().r_g
        e = r_g - m.r_dg if isinstance(m, GripperRef) and m.t_plant >= self.born else np.full(3, np.nan)
        self.rows.append((w.t, *r_g, *e))


def kill_and_restart(tmp_path) -> tuple[Watched, np.ndarray, float]:
    """The fault suite's scenario with its plant killed at T_KILL and restarted DOWN_S later; the new plant, the old
    robot's last set-points and the new robot's start pose."""
    sc = load(write_scenario(tmp_path))
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    ref = hub.view("monitor").latest("arm/gripper_ref")
    old = make_node("plant", clock, hub.view("plant"), sc)
    arm = make_node("arm", clock, hub.view("arm"), sc)
    new: list[Watched] = []
    held: list[np.ndarray] = []

    def restart() -> None:
        held.append(np.array(arm.q_set))
        p = Watched(clock, hub.view("plant"), sc, initial_q(sc))  # a new process: a new bus, a new incarnation
        p.ref, p.born = ref, clock.now()
        new.append(p)
        start_virtual(clock, [p])

    clock.call_at(T_KILL + DOWN_S, restart)
    run_virtual(clock, [old, arm, make_node("base", clock, hub.view("base"), sc)], T_KILL + DOWN_S + AFTER_S,
                stalls={"plant": [Stall(T_KILL, 1e6)]})
    assert arm.counters["plant_restart"] == 1 and arm.counters["joint_state_lost"] == 1
    return new[0], held[0], initial_q(sc)


@pytest.mark.timeout(60)
def test_a_restarted_plant_is_released_onto_a_torque_that_holds_it(tmp_path):
    """Before: the first torque was saturated on five joints (the old set-points), the gripper went 4.1 mm in the
    first Cartesian period, 8.8 mm (2.7 mm in z) in 30 ms; now it holds still until the Cartesian law moves it."""
    plant, q_held, q0 = kill_and_restart(tmp_path)
    assert np.abs(q_held - q0)[[0, 3]].min() > 0.5  # the old command stood far from the new pose: a test of it
    first = next((tau, braked) for tau, brake, braked in plant.torques if not brake)
    tau, braked = first
    assert braked  # it is this torque that releases the brakes
    np.testing.assert_allclose(tau, gravity(q0), atol=1e-9)  # g(q0): what holds the arm still where it is
    rows = np.array(plant.rows)
    t, r_g = rows[:, 0], rows[:, 1:4]
    period = 1.0 / plant.world.scenario.params.rates.cart_hz
    moved = np.linalg.norm(r_g[t <= period] - r_g[0], axis=1).max()
    assert moved < 1e-4, f"the gripper moved {moved * 1e3:.1f} mm before the arm's first Cartesian step"
    e = rows[:, 4:]
    e = e[~np.isnan(e[:, 0])]
    assert len(e) > 0.9 * AFTER_S * plant.world.scenario.params.rates.plant_hz  # the new robot's references, paired
    ez = np.abs(e[:, 2]).max()
    assert ez < 1e-3, f"z excursion {ez * 1e3:.1f} mm after the restart"


@pytest.mark.timeout(120)
def test_after_a_plant_restart_base_and_arm_drop_the_old_robots_drift_correction(tmp_path):
    """Killed at 30 s (the base 3 m under way: its odometry centimetres off, which the laser localisation's
    correction removes) and restarted 2 s later at the start pose, where the new odometry is the truth again. The
    old correction applied to the new odometry put the believed base 5.8 to 6.2 mm off for the first half second
    (2 to 3 mm after it, when written); the base's localisation starts anew (``loc_plant_restart``, the drift terms
    carried over) and the arm drops its correction, so from 0.1 s on both believe the base within 2 mm of where it
    stands (0.2 to 1.3 mm when written)."""
    t_kill = 30.0
    sc = load(write_scenario(tmp_path))
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    old = make_node("plant", clock, hub.view("plant"), sc)
    arm = make_node("arm", clock, hub.view("arm"), sc)
    base = make_node("base", clock, hub.view("base"), sc)
    new: list[PlantNode] = []
    drift: list[float] = []
    seen: list[tuple[float, float]] = []  #: (base's error, arm's error) [m] of the believed base position, 0.1 s apart

    def restart() -> None:
        o = base._odom.value
        truth = old.world.truth().base
        drift.append(float(np.hypot(o.x - truth[0], o.y - truth[1])))
        p = PlantNode(clock, hub.view("plant"), sc, initial_q(sc))
        new.append(p)
        start_virtual(clock, [p])

    def look() -> None:
        now, o = clock.now(), base._odom.value
        truth = new[0].world.truth().base
        odom = (o.x, o.y, o.theta)
        errs = [float(np.hypot(*(np.array(c.apply(odom, now)[:2]) - truth[:2]))) for c in (base.correction,
                                                                                          arm.correction)]
        seen.append((errs[0], errs[1]))

    clock.call_at(t_kill + DOWN_S, restart)
    for k in range(20):
        clock.call_at(t_kill + DOWN_S + 0.1 + 0.1 * k, look)
    run_virtual(clock, [old, arm, base], t_kill + DOWN_S + 3.0, stalls={"plant": [Stall(t_kill, 1e6)]})
    assert arm.counters["plant_restart"] == 1
    assert base.counters["loc_plant_restart"] == 1
    assert base.loc.ekf is not None and base.loc.ekf.x[3] > 0.003  # the old filter's scale error b_s, carried over
    assert drift[0] > 0.01  # the old robot's odometry was off: a correction worth dropping
    worst = np.array(seen).max(axis=0)
    assert worst[0] < 0.002 and worst[1] < 0.002, (worst, drift)
