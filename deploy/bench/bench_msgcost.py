"""Cost per message of the 1 kHz loop, stage by stage: ``python -m deploy.bench.bench_msgcost [--n N]``.

The CPU time (``time.thread_time``: this thread only, so other processes on a shared machine cost it little)
of each stage of the plant's step and of the arm's answer, measured on the real nodes of the ``loop`` scenario
(``deploy.factory.make_node``) on real Zenoh sessions (a plant and an arm session in this process, connected over
loopback TCP, so a put is a real send). Each figure is the best of ``--repeat`` batches of ``--n`` calls, in
microseconds per call. The whole step and the whole answer are timed in the distributed run (``remanip soak``:
exec p50), not here: with both nodes in one process a put wakes the other node's callback thread in this
process. What a message costs there beyond these stages (the GIL hand-over between Zenoh's callback thread and
the loop, wake-ups, preemption) is the difference (docs/performance.md, "Cost per message").
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np

from common.bus import Bus
from common.clock import WallClock
from common.messages import JointState, JointTorque, decode, encode
from common.stats import TaskStats
from common.zenoh_bus import ZenohBus
from common.zenoh_config import free_port, tcp
from deploy.factory import make_node
from deploy.scenarios import resolve


def cost(fn: Callable[[], object], n: int, repeat: int) -> float:
    """[us] CPU time of one call of ``fn``, best of ``repeat`` batches of ``n``."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        best = min(best, (time.thread_time() - t0) / n)
    return best * 1e6


def wrapped(fn: Callable[[], None], lock: object, stats: TaskStats, clock: Callable[[], float]) -> Callable[[], None]:
    """``fn`` as the runners call it: under the node lock, timed, recorded (common.node)."""
    def run() -> None:
        with lock:  # type: ignore[attr-defined]
            t0 = clock()
            fn()
            stats.record(0.0, clock() - t0)
    return run


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="calls per batch")
    ap.add_argument("--repeat", type=int, default=5, help="batches (the best is kept)")
    a = ap.parse_args(argv)
    sc = resolve("loop")
    port = free_port()
    robot = f"bench{os.getpid()}"
    clock = WallClock()
    pbus = ZenohBus(clock, "plant", robot=robot, listen=[tcp("127.0.0.1", port)], connect=[])
    abus = ZenohBus(clock, "arm", robot=robot, listen=[], connect=[tcp("127.0.0.1", port)])
    plant, arm = make_node("plant", clock, pbus, sc), make_node("arm", clock, abus, sc)
    try:
        pbus.wait_for_subscribers("plant/joint_state", 5.0)
        abus.wait_for_subscribers("arm/joint_torque", 5.0)
        plant.start()
        arm.start()
        for _ in range(200):  # the arm answers, the plant releases its brakes
            plant.step()
            time.sleep(0.001)
        n, r = a.n, a.repeat
        arm_q = plant.world.arm
        js = JointState(arm_q.q.copy(), arm_q.dq.copy(), False, seq=1, stamp=1.0, sender="plant")
        js_bytes = encode(js)
        jt = JointTorque(tau=np.zeros(6), js_seq=1, seq=1, stamp=1.0, sender="arm")
        jt_bytes = encode(jt)
        raw_js = pbus._pubs["plant/joint_state"]
        raw_jt = abus._pubs["arm/joint_torque"]
        js_live = arm.js.value  # a real one: fresh stamp and receive time, so the arm answers it
        q, dq = js.q.tolist(), js.dq.tolist()
        stats = TaskStats("x", 0.001)
        rows = [
            ("plant step, 1 kHz (main thread)", None),
            ("  physics: one Arm substep (pin.aba, friction, stops)", cost(arm_q._substep, n, r)),
            ("  JointState built (q, dq copied)", cost(lambda: JointState(arm_q.q.copy(), arm_q.dq.copy()), n, r)),
            ("  encode (to_wire + msgpack)", cost(lambda: encode(js), n, r)),
            ("  zenoh put of the bytes", cost(lambda: raw_js.put(js_bytes), n, r)),
            ("  the runner's wrapper (node lock, two clock reads, TaskStats.record)",
             cost(wrapped(_nothing, plant.lock, stats, clock.now), n, r)),
            ("torque received by the plant (Zenoh's callback thread)", None),
            ("  decode + validate JointTorque", cost(lambda: decode(JointTorque, jt_bytes), n, r)),
            ("  _on_torque body (clip, watchdog, latency)", cost(lambda: plant._on_torque(jt), n, r)),
            ("arm answer to a joint state (Zenoh's callback thread)", None),
            ("  decode + validate JointState", cost(lambda: decode(JointState, js_bytes), n, r)),
            ("  PID step (6 joints, floats)", cost(lambda: arm.pid.step(arm.q_set, q, dq, arm.tau_ff), n, r)),
            ("  JointTorque built", cost(lambda: JointTorque(tau=np.array(q), js_seq=5, brake=False), n, r)),
            ("  encode", cost(lambda: encode(jt), n, r)),
            ("  zenoh put of the bytes", cost(lambda: raw_jt.put(jt_bytes), n, r)),
            ("  the whole answer: ArmNode._pid (PID, JointTorque, encode, put)", cost(lambda: arm._pid(js_live), n, r)),
            ("the bus receive path (common.bus, a latest-value slot, no callback)", None),
            ("  _receive_bytes: decode + validate + seq rule + slot", cost(_receiver(js, n * r), n, r)),
        ]
    finally:
        pbus.close()
        abus.close()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"CPU per message [us, thread time, best of {a.repeat} x {a.n}] (load average {load}, "
          f"{os.cpu_count()} CPUs)")
    for label, us in rows:
        print(f"  {label:72s}" + ("" if us is None else f"{us:8.2f}"))


def _nothing() -> None:
    pass


def _receiver(js: JointState, count: int) -> Callable[[], None]:
    """One call per message of ``count`` in sequence (seq 1, 2, ...) into a bus with a latest-value slot."""
    bus = Bus(WallClock(), "arm")
    bus.latest("plant/joint_state")
    wires = []
    for seq in range(1, count + 1):
        js.seq = seq
        wires.append(encode(js))
    it = iter(wires)
    return lambda: bus._receive_bytes("plant/joint_state", next(it))


if __name__ == "__main__":
    main()
