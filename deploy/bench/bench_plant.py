"""Cost of the plant's 1 kHz tick: ``python -m deploy.bench.bench_plant [--seconds S]``.

Measures, in one run on this machine (figures, never assertions: the VM is shared and noisy):

- floor: a bare ``pin.aba`` call loop on the Puma 560 model [us per call];
- arm: ``PlantWorld.step`` (friction on, brakes off, gravity-holding torque) [us per tick];
- tick: what one 1 kHz tick of the plant node costs: receiving one torque command, the step, publishing
  the joint state, plus the sensors amortised at their rates (odometry, laser scan, ground truth) [us];

and prints each against the floor. Target: tick <= 50 us (so an in-process run with the arm's PID in
the loop reaches >= 30x real time). Best of ``--repeat`` runs, each of ``--seconds`` simulated seconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from common import puma560
from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.messages import JointTorque
from common.obstacles import CircleObstacle, WallObstacle
from common.paths import Line
from common.scenario import Scenario
from sim_plant.node import PlantNode
from sim_plant.world import PlantWorld

Q0 = np.array([0.0, 0.6, -0.3, 0.2, 0.4, 0.1])


def scenario() -> Scenario:
    """A scenario with one circle and one wall (the laser has something to hit)."""
    return Scenario(name="bench", path=Line((0.5, 0.0, 0.0), (1.5, 0.0, 0.0)),
                    obstacles=(CircleObstacle((1.5, -0.6), 0.1), WallObstacle((-1.0, -2.0), (3.0, -2.0))),
                    base_start=(0.0, -0.6, 0.0), seed=1)


def interleaved_best(fns: dict[str, tuple], repeat: int) -> dict[str, float]:
    """Best mean wall time [s] per call of each ``(fn, n)`` over ``repeat`` rounds; the rounds interleave
    the candidates so the floor and the plant see the same machine load."""
    best = {k: float("inf") for k in fns}
    for _ in range(repeat):
        for k, (fn, n) in fns.items():
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / n)
    return best


def bench(seconds: float = 2.0, repeat: int = 5) -> dict[str, float]:
    """Figures [us]: floor, arm step, odom, scan, truth calls and the amortised node tick."""
    sc = scenario()
    rates = sc.params.rates
    n = int(seconds * rates.plant_hz)

    model = puma560.build_model()
    data = model.createData()
    q, dq, tau = Q0.copy(), np.zeros(6), puma560.gravity(Q0)

    world = PlantWorld(sc, Q0)
    world.command_torque(puma560.gravity(Q0))

    def arm_tick() -> None:
        world.command_torque(tau)
        world.step()

    clock = VirtualClock()
    hub = InMemoryBus(clock)
    node = PlantNode(clock, hub.view("plant"), sc, Q0)
    sink = hub.view("arm")  # a subscriber, so joint states are really delivered
    sink.latest("plant/joint_state")
    node.start()
    msg = JointTorque(puma560.gravity(Q0))

    def node_tick() -> None:
        msg.js_seq = node._js_pub.seq
        msg.seq += 1
        node._on_torque(msg)
        node.step()

    b = interleaved_best({
        "floor_aba": (lambda: pin.aba(model, data, q, dq, tau), n),
        "arm_step": (arm_tick, n),
        "node_tick": (node_tick, n),
        "odom": (node.publish_odom, 100),
        "scan": (node.publish_scan, 50),
        "truth": (node.publish_truth, 200),
    }, repeat)
    sensors = (b["odom"] * rates.odom_hz + b["scan"] * rates.scan_hz + b["truth"] * rates.truth_hz) / rates.plant_hz
    r = {k: v * 1e6 for k, v in b.items()}
    r["sensors_amortised"] = sensors * 1e6
    r["tick_total"] = r["node_tick"] + r["sensors_amortised"]
    return r


def main() -> None:  # pragma: no cover - manual tool
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per loop")
    ap.add_argument("--repeat", type=int, default=5, help="loops; the best is reported")
    a = ap.parse_args()
    r = bench(a.seconds, a.repeat)
    f = r["floor_aba"]
    print(f"plant 1 kHz tick cost (best of {a.repeat} x {a.seconds:.1f} s simulated)")
    print(f"  floor: bare pin.aba call            {f:8.2f} us")
    for key, label in (("arm_step", "arm step (friction, stops)"), ("node_tick", "node tick (torque in, step, js out)"),
                       ("odom", "odom publish (per call)"), ("scan", "scan publish (per call, 720 rays)"),
                       ("truth", "truth publish (per call)"), ("sensors_amortised", "sensors amortised per tick"),
                       ("tick_total", "TOTAL per 1 kHz tick")):
        print(f"  {label:36s}{r[key]:8.2f} us   {r[key] / f:6.1f} x floor")
    print(f"  target: total <= 50 us -> {'met' if r['tick_total'] <= 50 else 'NOT met'}; "
          f"plant alone would run at {1e6 / r['tick_total'] / 1000:.0f}x real time")


if __name__ == "__main__":  # pragma: no cover
    main()
