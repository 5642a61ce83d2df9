"""Cost of the arm's loops: ``python -m deploy.bench.bench_arm [--n N]``.

Measures, in one run on this machine (figures, never assertions: the VM is shared and noisy), each
call timed on its own with ``perf_counter``, p50 and p99 [us]:

- floor: a bare Python loop doing one numpy 6-vector op (``a + b``);
- pid: ``JointPID.step`` alone (plain floats);
- pid_node: the node's whole 1 kHz answer to one joint_state: finiteness check, PID, JointTorque, publish
  onto an in-memory bus with a subscriber (target <= 30 us);
- cart: one 65 Hz Cartesian step (odometry -> r_b, C, gripper update, IK, virtual vehicle, forward
  kinematics, GripperRef published) on a moving reference (target <= 150 us); cart_ff with gravity
  feed-forward (one Pinocchio call more);

and prints each against the floor.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.frames import world_to_base
from common.messages import JointState, Odom
from common.params import ArmParams, PlantParams
from common.paths import Circle
from common.scenario import Scenario
from rt_arm import ik
from rt_arm.node import ArmNode
from rt_arm.pid import JointPID

TARGETS_US = {"pid_node": 30.0, "cart": 150.0}


def timed(fn, n: int) -> np.ndarray:
    """Wall time [s] of each of ``n`` calls of ``fn`` (after 200 warm-up calls)."""
    for _ in range(200):
        fn()
    out = np.empty(n)
    pc = time.perf_counter
    for i in range(n):
        t0 = pc()
        fn()
        out[i] = pc() - t0
    return out


def _rig(gravity_ff: bool) -> tuple[ArmNode, JointState]:
    """An ArmNode with joint state and odometry in its slots, on a closed path it can follow forever."""
    path = Circle((0.55, 0.0, 0.0), 0.1)
    sc = Scenario(name="bench", path=path, repeat=True)
    # alpha = 0: the measured gripper in the slot does not move, the reference must keep moving regardless
    sc = sc.with_params(arm=dataclasses.replace(sc.params.arm, gravity_ff=gravity_ff),
                        paper=dataclasses.replace(sc.params.paper, alpha=0.0))
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    arm = ArmNode(clock, hub.view("arm"), sc)
    plant = hub.view("plant")
    plant.latest("arm/joint_torque")  # a subscriber: torques are really delivered
    q0 = ik.nearest_position(world_to_base(path.p(0.0), (0.0, 0.0, 0.0)), ik.Q_HOME)
    js = JointState(q0, np.zeros(6))
    plant.publisher("plant/joint_state").put(js)
    plant.publisher("plant/odom").put(Odom(0.0, 0.0, 0.0))
    return arm, js


def bench(n: int = 20000) -> dict[str, np.ndarray]:
    """Per-call times [s] of floor, pid, pid_node, cart and cart_ff."""
    a, b = np.random.default_rng(0).normal(size=(2, 6))
    res = {"floor": timed(lambda: a + b, n)}

    pid = JointPID.from_params(ArmParams(), PlantParams(), 1000.0)
    qs, q, dq = [0.1] * 6, [0.0] * 6, [0.01] * 6
    res["pid"] = timed(lambda: pid.step(qs, q, dq), n)

    arm, js = _rig(False)
    res["pid_node"] = timed(lambda: arm.on_joint_state(js), n)

    for key, ff in (("cart", False), ("cart_ff", True)):
        arm, js = _rig(ff)
        res[key] = timed(arm.cart_step, max(n // 4, 1000))
        if arm.counters.get("laps", 0) < 2 or any(k.startswith("ik_") for k in arm.counters):  # pragma: no cover
            raise RuntimeError(f"the Cartesian step did not follow its path: {arm.counters}")
    return res


def main() -> None:  # pragma: no cover - manual tool
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="timed calls per figure")
    args = ap.parse_args()
    r = bench(args.n)
    us = 1e6
    f50, f99 = (float(np.percentile(r["floor"], p)) * us for p in (50, 99))
    print(f"arm loop costs ({args.n} calls each, p50 / p99)")
    print(f"  {'floor: numpy 6-vector a + b':40s}{f50:8.2f} {f99:8.2f} us")
    labels = {"pid": "PID step (JointPID.step)", "pid_node": "1 kHz answer (check, PID, publish)",
              "cart": "65 Hz Cartesian step", "cart_ff": "65 Hz Cartesian step, gravity ff"}
    for key, label in labels.items():
        p50, p99 = (float(np.percentile(r[key], p)) * us for p in (50, 99))
        line = f"  {label:40s}{p50:8.2f} {p99:8.2f} us   {p50 / f50:6.1f} x floor (p50)"
        if key in TARGETS_US:
            line += f"   target <= {TARGETS_US[key]:.0f} us: {'met' if p50 <= TARGETS_US[key] else 'NOT met'} (p50)"
        print(line)
    cart = float(np.percentile(r["cart"], 50))
    pidn = float(np.percentile(r["pid_node"], 50))
    load = pidn * 1000 + cart * 65
    print(f"  arm CPU load at 1 kHz + 65 Hz: {load * 100:.1f} % of one core (p50 figures)")


if __name__ == "__main__":  # pragma: no cover
    main()
