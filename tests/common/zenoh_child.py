"""A second OS process for tests/common/test_zenoh_bus.py (not a test module).

    python tests/common/zenoh_child.py NODE LISTEN_JSON CONNECT_JSON [--garbage] [--close] [--n N] [--wait NODE]

Opens a ZenohBus as NODE, waits until ``--wait`` is alive, then publishes on plant/joint_state:
with ``--garbage``, raw puts the codec must refuse (not msgpack, a NaN joint angle, a wrong
version) around ``N`` valid joint states 2 ms apart; prints ``sent`` when done, then keeps
publishing one joint state every 20 ms until its stdin closes. Exits returning from main
*without* closing the bus unless ``--close`` (the bus must then close itself at exit).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import msgpack
import numpy as np

from common.clock import WallClock
from common.messages import JointState, to_wire
from common.zenoh_bus import ZenohBus, key_expr

JS = "plant/joint_state"


def garbage() -> list[bytes]:
    nan_q = to_wire(JointState(q=np.array([0.0, np.nan, 0, 0, 0, 0]), dq=np.zeros(6), seq=10**6, sender="evil"))
    old = to_wire(JointState(q=np.zeros(6), dq=np.zeros(6), seq=10**6, sender="evil"))
    old["v"] = 99
    return [b"\xc1\xc1 not msgpack", msgpack.packb(nan_q), msgpack.packb(old)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("node")
    ap.add_argument("listen")
    ap.add_argument("connect")
    ap.add_argument("--garbage", action="store_true")
    ap.add_argument("--close", action="store_true")
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--wait", default="listener")
    args = ap.parse_args()
    bus = ZenohBus(WallClock(), args.node, robot="test", listen=json.loads(args.listen),
                   connect=json.loads(args.connect))
    bus.latest("arm/joint_torque")  # a Python-callback subscriber: what used to hang the exit
    if not bus.wait_for_nodes([args.wait], timeout=20.0):
        print("no peer", flush=True)
        sys.exit(3)
    if not bus.wait_for_subscribers(JS, timeout=20.0):  # its subscription reaches us after its token
        print("no subscriber", flush=True)
        sys.exit(3)
    pub = bus.publisher(JS)
    raw = bus.session.declare_publisher(key_expr("test", JS))
    bad = garbage() if args.garbage else []
    for data in bad[:2]:
        raw.put(data)
    for k in range(args.n):
        pub.put(JointState(q=np.full(6, 0.01 * k), dq=np.zeros(6)))
        time.sleep(0.002)
    for data in bad[2:]:
        raw.put(data)
    print("sent", flush=True)
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    while not done.wait(0.02):
        pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))
    raw.undeclare()
    if args.close:
        bus.close()


if __name__ == "__main__":
    main()
