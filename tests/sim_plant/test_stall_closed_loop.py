"""The whole robot across a plant stalled 1 s and then caught up, in virtual time (docs/safety.md).

The plant process stops for 1 s (SIGSTOP, a loaded host) and resumes: what arrived for it meanwhile is delivered,
and its 1 kHz step integrates the lost second in a burst, one tick every 30 us of clock time, 33 times real time
(``common.node.Stall``). The links plant -> arm and arm -> plant take 0.15 ms each, so in the burst the arm's answer
to a joint state reaches the plant 10 plant ticks after that state: beyond the PID's delay margin (8 to 9 ticks).
The robot is judged in plant time, so the burst's states are stale however fresh their stamps, the answers to
them are refused, and the gripper stays near its reference.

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

    def step(self) -> None:
        super().step()
        msg = self.ref.value if self.ref is not None else None
        if isinstance(msg, GripperRef):
            self.log.append((self.world.t, *(self.world.truth().r_g - msg.r_dg)))


def run_stalled(name: str, round_trip: int = 20, stall: bool = True, arm_trusts_stamps: bool = False
                ) -> tuple[np.ndarray, dict]:
    """``name``'s scenario with the plant stalled STALL_S at T_STALL, the arm's answers in the burst ``round_trip``
    plant ticks late; rows (plant time, e_x, e_y, e_z) and the plant's counters. ``arm_trusts_stamps``: an arm that
    judges its joint states by reception alone (no plant time): the plant must defend itself."""
    sc = load(SCENARIOS / f"{name}.toml")
    clock = VirtualClock()
    link = Link(delay=round_trip * BURST_TICK_S / 2)
    hub = InMemoryBus(clock, links={"plant/joint_state": link, "arm/joint_torque": link})
    plant = ExcursionPlant(clock, hub.view("plant"), sc, initial_q(sc))
    plant.log = []
    plant.ref = hub.view("monitor").latest("arm/gripper_ref")
    arm = make_node("arm", clock, hub.view("arm"), sc)
    if arm_trusts_stamps:
        arm.plant_time = arm._js_fresh.plant = arm._odom_fresh.plant = Trusting()  # type: ignore[attr-defined]
    nodes = [plant, arm, make_node("base", clock, hub.view("base"), sc)]
    stalls = {"plant": [Stall(T_STALL, STALL_S, BURST_TICK_S)]} if stall else None
    run_virtual(clock, nodes, T_END, stalls=stalls)
    return np.array(plant.log), plant.world.counters()


def excursion(rows: np.ndarray) -> tuple[float, float, float]:
    """(excursion [m], its z part [m], the steady z error [m]) of the rows of :func:`run_stalled`."""
    t, e = rows[:, 0], rows[:, 1:]
    window = (t >= T_STALL - 1.0) & (t <= T_STALL + STALL_S + 2.0)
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


if __name__ == "__main__":  # docs/safety.md: PYTHONPATH=. python tests/sim_plant/test_stall_closed_loop.py
    for case in [("paper", 20, False), ("paper", 30, True), ("tracking", 50, False), ("tracking", 50, True)]:
        ex, ex_z, steady_z = excursion(run_stalled(*case[:2], arm_trusts_stamps=case[2])[0])
        print(f"{case[0]:9s} {case[1]:3d} ticks  arm trusts stamps: {case[2]!s:5s}  excursion {ex * 1000:5.1f} mm  "
              f"z {ex_z * 1000:5.1f} mm  steady z {steady_z * 1000:4.1f} mm")
