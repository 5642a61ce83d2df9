"""The whole robot across a plant stalled 1 s and then caught up, in virtual time (docs/safety.md).

The plant process stops for 1 s (SIGSTOP, a loaded host) and resumes: what arrived for it meanwhile is delivered,
and its 1 kHz step integrates the lost second in a burst, one tick every 30 us of clock time, 33 times real time
(``common.node.Stall``). The links plant -> arm and arm -> plant take 0.15 ms each, so in the burst the arm's answer
to a joint state reaches the plant 10 plant ticks after that state: beyond the PID's delay margin (8 to 9 ticks).
The robot is judged in plant time, so the burst's states are stale however fresh their stamps, the answers to
them are refused, and the gripper stays near its reference. Stalled 3 s while the base moves, the base does not carry
the braked arm away: the plant's drive interlock brings it to rest once the watchdog has latched the brakes.

The excursion: the largest ||r_g,true - r_dg|| over every plant tick from 1 s before the stall to 2 s after it
ends, r_dg the latest reference the arm published; bounded by 0.10 m, and its z part by the steady z error (the
largest |z_g,true - z_dg| in the second before the stall) + 2 cm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.bus import InMemoryBus, Link
from common.clock import PlantTime, VirtualClock
from common.messages import GripperRef
from common.node import Stall, run_virtual
from common.scenario import load
from deploy.factory import initial_q, make_node
from sim_plant.node import PlantNode

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
T_STALL, STALL_S, T_END = 3.0, 1.0, 6.5  #: [s] the stall, in plant (virtual) time
BURST_TICK_S = 3e-5  #: [s] of clock time per catch-up tick
EXCURSION_MAX = 0.10  #: [m]
Z_MARGIN = 0.02  #: [m] over the steady z error


class Trusting(PlantTime):
    """An arm's plant time that finds every state on time: the arm of before the plant-time rules."""

    def late(self, t_rx: float, t: float) -> float:
        return 0.0

    def lateness(self, t_rx: float, t: float) -> float:
        return 0.0


class ExcursionPlant(PlantNode):
    """The real plant, measuring r_g,true - r_dg at every tick (the burst's included) against the latest reference."""

    ref = None  #: the monitor's gripper_ref slot
    log: list
    base_log: list  #: (plant time [s], x, y [m] of the base, its speed [m/s], brakes on), every tick

    def step(self) -> None:
        super().step()
        w = self.world
        msg = self.ref.value if self.ref is not None else None
        if isinstance(msg, GripperRef):
            self.log.append((w.t, *(w.truth().r_g - msg.r_dg)))
        x, y, _ = w.base.pose_at(w.t)
        self.base_log.append((w.t, x, y, w.base.speed, w.arm.braked))


def run_stalled(name: str, round_trip: int = 20, stall: bool = True, arm_trusts_stamps: bool = False,
                stall_s: float = STALL_S, base_after_s: float | None = None) -> tuple[np.ndarray, dict]:
    """``name``'s scenario with the plant stalled ``stall_s`` at T_STALL, the arm's answers in the burst ``round_trip``
    plant ticks late; rows (plant time, e_x, e_y, e_z) and the plant's counters. ``arm_trusts_stamps``: an arm that
    judges its joint states by reception alone (no plant time): the plant must defend itself. ``base_after_s``: the
    base node stalled too, from T_STALL to ``base_after_s`` after the plant's stall ends (the host held both up), so
    no command of it, to rest or to move, reaches the plant before or during the burst: the plant's burst runs on
    the last command of before the stall."""
    sc = load(SCENARIOS / f"{name}.toml")
    clock = VirtualClock()
    link = Link(delay=round_trip * BURST_TICK_S / 2)
    hub = InMemoryBus(clock, links={"plant/joint_state": link, "arm/joint_torque": link})
    plant = ExcursionPlant(clock, hub.view("plant"), sc, initial_q(sc))
    plant.log, plant.base_log = [], []
    plant.ref = hub.view("monitor").latest("arm/gripper_ref")
    arm = make_node("arm", clock, hub.view("arm"), sc)
    if arm_trusts_stamps:
        arm.plant_time = arm._js_fresh.plant = arm._odom_fresh.plant = Trusting()  # type: ignore[attr-defined]
    nodes = [plant, arm, make_node("base", clock, hub.view("base"), sc)]
    stalls = {"plant": [Stall(T_STALL, stall_s, BURST_TICK_S)]} if stall else {}
    if base_after_s is not None:
        stalls["base"] = [Stall(T_STALL, stall_s + base_after_s, BURST_TICK_S)]
    run_virtual(clock, nodes, T_END - STALL_S + stall_s, stalls=stalls)
    BASE_LOGS[name, stall_s, base_after_s] = np.array(plant.base_log, dtype=float)
    return np.array(plant.log), plant.world.counters()


BASE_LOGS: dict[tuple, np.ndarray] = {}  #: the base's rows (ExcursionPlant.base_log) of each run_stalled


def excursion(rows: np.ndarray, stall_s: float = STALL_S) -> tuple[float, float, float]:
    """(excursion [m], its z part [m], the steady z error [m]) of the rows of :func:`run_stalled`."""
    t, e = rows[:, 0], rows[:, 1:]
    window = (t >= T_STALL - 1.0) & (t <= T_STALL + stall_s + 2.0)
    before = (t >= T_STALL - 1.0) & (t < T_STALL)
    return (float(np.linalg.norm(e[window], axis=1).max()), float(np.abs(e[window, 2]).max()),
            float(np.abs(e[before, 2]).max()))


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name, round_trip, arm_trusts_stamps", [
    ("paper", 20, False), ("paper", 30, True), ("tracking", 50, False), ("tracking", 50, True)])
def test_a_plant_stalled_one_second_and_caught_up_keeps_the_gripper_near_its_reference(name, round_trip,
                                                                                       arm_trusts_stamps):
    """Before the plant-time rules (the plant's step brakes released by the burst's answers, a loop closed with 20
    to 50 ticks of delay): paper 42 mm (31 mm in z) at 20 ticks, 129 mm at 30, tracking 268 mm at 50."""
    rows, counters = run_stalled(name, round_trip, arm_trusts_stamps=arm_trusts_stamps)
    t = rows[:, 0]
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(T_END, abs=0.002)  # every lost tick integrated
    ex, ex_z, steady_z = excursion(rows)
    assert ex <= EXCURSION_MAX, f"{name}: excursion {ex * 1000:.0f} mm"
    assert ex_z <= steady_z + Z_MARGIN, f"{name}: z excursion {ex_z * 1000:.0f} mm, steady {steady_z * 1000:.0f} mm"
    if arm_trusts_stamps:  # the arm answered the burst: the plant refused the answers itself
        assert counters["torque_stale"] > 500
    assert counters["braked"] == 0  # and tracks again


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["paper", "tracking"])
def test_across_a_3s_plant_stall_the_base_does_not_carry_the_braked_arm_away(name):
    """The plant stalled 3 s (twice the base's 1.5 s command timeout) while the base moves, the base node held up
    0.3 s longer (no command of it, to rest or to move, reaches the plant before or in the burst: the burst runs on
    the last command of before the stall). In the burst the watchdog brakes the arm and latches; the drive interlock
    brings the base to rest: from the stall it travels at most v_0 T_w (the silence before the latch) plus its
    braking distance v_0 tau_b + v_0^2 / (2 a_max), and stays at rest while braked. Before the interlock the base
    kept its last command 1.5 s of plant time: paper 35.0 mm (allowed 5.8 mm), tracking 45.7 mm (7.9 mm), excursion
    30.6 and 44.8 mm; with it 4.6 and 6.0 mm, excursion 16.1 and 4.7 mm."""
    stall_s = 3.0
    rows, counters = run_stalled(name, 20, stall_s=stall_s, base_after_s=0.3)
    b = BASE_LOGS[name, stall_s, 0.3]
    t = b[:, 0]
    p = load(SCENARIOS / f"{name}.toml").params
    i0 = int(np.searchsorted(t, T_STALL))
    v0 = b[i0, 3]
    assert v0 > 0.02, f"{name}: the base is not moving at the stall ({v0:.3f} m/s): the test would test nothing"
    T_w, tau_b, a_max = p.safety.torque_timeout_s, p.plant.base_lag_s, p.plant.base_accel_max
    allowed = v0 * (T_w + tau_b) + v0 ** 2 / (2.0 * a_max)
    braked = b[:, 4] > 0.5
    end = i0 + int(np.argmin(braked[i0:] | (t[i0:] < T_STALL + 0.5)))  # the first tick after the stall unbraked
    travel = float(np.hypot(b[end, 1] - b[i0, 1], b[end, 2] - b[i0, 2]))
    assert travel <= allowed + 1e-4, (f"{name}: the base went {travel * 1000:.1f} mm while the arm was braked "
                                      f"(v_0 {v0:.3f} m/s; allowed {allowed * 1000:.1f} mm)")
    assert t[end] > T_STALL + stall_s - 0.01  # braked through the burst
    assert counters["base_held_for_arm"] == 1 and counters["braked"] == 0 and counters["base_held"] == 0
    assert b[-1, 3] > 0.01, f"{name}: the base never moved again after the stall"  # fresh commands drive it
    ex, ex_z, steady_z = excursion(rows, stall_s)
    assert ex <= EXCURSION_MAX and ex_z <= steady_z + Z_MARGIN


if __name__ == "__main__":  # docs/safety.md: PYTHONPATH=. python tests/sim_plant/test_stall_closed_loop.py
    for case in [("paper", 20, False), ("paper", 30, True), ("tracking", 50, False), ("tracking", 50, True)]:
        ex, ex_z, steady_z = excursion(run_stalled(*case[:2], arm_trusts_stamps=case[2])[0])
        print(f"{case[0]:9s} {case[1]:3d} ticks  arm trusts stamps: {case[2]!s:5s}  excursion {ex * 1000:5.1f} mm  "
              f"z {ex_z * 1000:5.1f} mm  steady z {steady_z * 1000:4.1f} mm")
    for name in ("paper", "tracking"):  # stalled 3 s, the base moving, its node held up 0.3 s longer
        rows, _ = run_stalled(name, 20, stall_s=3.0, base_after_s=0.3)
        b = BASE_LOGS[name, 3.0, 0.3]
        i0 = int(np.searchsorted(b[:, 0], T_STALL))
        end = i0 + int(np.argmin((b[i0:, 4] > 0.5) | (b[i0:, 0] < T_STALL + 0.5)))
        ex, ex_z, steady_z = excursion(rows, 3.0)
        print(f"{name:9s} 3 s stall, v_0 {b[i0, 3]:.3f} m/s: base travel while braked "
              f"{np.hypot(*(b[end, 1:3] - b[i0, 1:3])) * 1000:5.1f} mm  excursion {ex * 1000:5.1f} mm  "
              f"z {ex_z * 1000:5.1f} mm  steady z {steady_z * 1000:4.1f} mm")
