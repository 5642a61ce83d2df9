"""Cost per message of the 1 kHz loop, stage by stage: ``python -m deploy.bench.bench_msgcost [--n N]``.

The CPU time (``time.thread_time``: this thread only, so other processes on a shared machine cost it little)
of each stage of the plant's step and of the arm's answer, measured on the real nodes of the ``loop`` scenario
(``deploy.factory.make_node``) on real Zenoh sessions (a plant and an arm session in this process, connected over
loopback TCP, so a put is a real send). Two figures per stage, in microseconds per call: back to
back (the best of ``--repeat`` batches of ``--n`` calls: warm caches) and paced (the median of ``--paced`` calls,
each after a 0.8 ms sleep, as the 1 kHz loop runs them: what the stage costs when the machine ran other work
between two calls). The whole step and the whole answer are timed in the distributed run (``remanip soak``:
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


def paced(fn: Callable[[], object], n: int, period: float = 1e-3) -> float:
    """[us] median CPU time of one call of ``fn`` called once per ``period`` [s], as the 1 kHz loop calls it:
    a sleep before every call, so the call finds the caches as the loop does (other processes ran meanwhile)."""
    out = []
    for _ in range(n):
        time.sleep(period * 0.8)
        t0 = time.thread_time()
        fn()
        out.append(time.thread_time() - t0)
    return float(np.median(out)) * 1e6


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
    ap.add_argument("--paced", type=int, default=500, help="calls paced at 1 kHz per stage (the median is kept)")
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
        stages = [
            ("plant step, 1 kHz (main thread)", None),
            ("  physics: one Arm substep (pin.aba, friction, stops)", arm_q._substep),
            ("  JointState built (q, dq copied)", lambda: JointState(arm_q.q.copy(), arm_q.dq.copy())),
            ("  encode (to_wire + msgpack)", lambda: encode(js)),
            ("  zenoh put of the bytes", lambda: raw_js.put(js_bytes)),
            ("  the runner's wrapper (node lock, two clock reads, TaskStats.record)",
             wrapped(_nothing, plant.lock, stats, clock.now)),
            ("torque received by the plant (Zenoh's callback thread)", None),
            ("  decode + validate JointTorque", lambda: decode(JointTorque, jt_bytes)),
            ("  _on_torque body (clip, watchdog, latency)", lambda: plant._on_torque(jt)),
            ("arm answer to a joint state (Zenoh's callback thread)", None),
            ("  decode + validate JointState", lambda: decode(JointState, js_bytes)),
            ("  PID step (6 joints, floats)", lambda: arm.pid.step(arm.q_set, q, dq, arm.tau_ff)),
            ("  JointTorque built", lambda: JointTorque(tau=np.array(q), js_seq=5, brake=False)),
            ("  encode", lambda: encode(jt)),
            ("  zenoh put of the bytes", lambda: raw_jt.put(jt_bytes)),
            ("  the whole answer: ArmNode._pid (PID, JointTorque, encode, put)", lambda: arm._pid(js_live)),
            ("the bus receive path (common.bus, a latest-value slot, no callback)", None),
            ("  _receive_bytes: decode + validate + seq rule + slot", _receiver(js, n * r + a.paced)),
        ]
        rows = [(label, None if fn is None else (cost(fn, n, r), paced(fn, a.paced))) for label, fn in stages]
    finally:
        pbus.close()
        abus.close()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"CPU per message [us, thread time] (load average {load}, {os.cpu_count()} CPUs): back to back (best "
          f"of {a.repeat} x {a.n}) and paced at 1 kHz (median of {a.paced}, a sleep before each call)")
    print(f"  {'':72s}{'b2b':>8s}{'paced':>8s}")
    for label, us in rows:
        print(f"  {label:72s}" + ("" if us is None else f"{us[0]:8.2f}{us[1]:8.2f}"))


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
