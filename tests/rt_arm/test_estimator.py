import dataclasses

import numpy as np
import pytest

from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.frames import world_to_base
from common.messages import CmdVel
from common.node import Node, run_virtual
from common.paths import Line
from common.scenario import Scenario
from rt_arm import ik
from rt_arm.node import ArmNode
from sim_plant.node import PlantNode


class Driver(Node):
    """Stands in for base_host: a constant base velocity at 2 Hz (the plant's base follows it)."""

    name = "base"

    def __init__(self, clock, bus, vx, vy):
        super().__init__(clock, bus)
        self.pub, self.v = self.publisher("base/cmd_vel"), (vx, vy)
        self.every(2.0, self.tick)

    def tick(self):
        self.pub.put(CmdVel(*self.v))


def _error_5hz(compensation):
    """Amplitude [m] of the 5 Hz (odometry-rate) component of the world-frame gripper error, and its rms [m]."""
    path = Line((0.5, -0.25, 0.0), (0.5, 0.25, 0.0))
    sc = Scenario(name="moving-base", path=path)
    sc = sc.with_params(arm=dataclasses.replace(sc.params.arm, odometry_compensation=compensation))
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    q0 = ik.nearest_position(world_to_base(path.p(0.0), sc.base_start), ik.Q_HOME)
    plant = PlantNode(clock, hub.view("plant"), sc, q0)
    arm = ArmNode(clock, hub.view("arm"), sc)
    base = Driver(clock, hub.view("base"), -0.04, 0.0)  # the base backs away from the line (a 5 Hz sawtooth)
    errs = []

    def on_ref(_):
        if clock.now() > 1.5:
            errs.append(arm.path.p(arm.s) - plant.world.truth().r_g)

    hub.view("monitor").subscribe("arm/gripper_ref", on_ref)
    run_virtual(clock, [plant, arm, base], 1.5 + 4.0)  # 4 s of 65 Hz samples: 5 Hz falls on bin 20
    e = np.array(errs[:260])  # (n, 3) error vectors
    spec = np.abs(np.fft.rfft(e - e.mean(axis=0), axis=0)) * 2 / len(e)
    f = np.fft.rfftfreq(len(e), 1 / 65)
    k = int(np.argmin(np.abs(f - sc.params.rates.odom_hz)))
    return float(np.linalg.norm(spec[k])), float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.mark.timeout(300)  # ~10 s on a quiet machine; 64 to 120 s seen with the VM at load 30
def test_compensation_removes_the_5_hz_odometry_error_of_a_moving_base():
    (plain, plain_rms), (comp, comp_rms) = _error_5hz(False), _error_5hz(True)
    assert plain > 0.2e-3  # the paper's 5 Hz peak is there without compensation
    assert comp < 0.3 * plain, f"5 Hz amplitude {comp * 1000:.2f} mm vs {plain * 1000:.2f} mm"
    assert comp_rms < plain_rms
