"""Cost of the bus: ``python -m deploy.bench.bench_bus [--n N] [--no-zenoh]``.

Figures, never assertions (the VM is shared and noisy), all measured in one run:

- codec: encode and decode [us per message] of every message type, p50 / p99 over batches;
- in-memory bus: ``Publisher.put`` to the receiving slot, without and with the codec [us];
- round trip between two OS processes, a JointState-sized message each way [us], p50 / p99 / max:
  a raw TCP socket ping-pong (the floor), raw Zenoh bytes (express publishers), and the full
  ZenohBus path (JointState out, JointTorque back, encode + validate + decode on both sides:
  what the 1 kHz joint_state -> joint_torque loop pays), each with Zenoh's queued transport
  (``QUEUED``, Zenoh's own default) and with the low-latency one (the mesh profile's default since
  docs/performance.md, "Tuning"); with their ratios to the floor. The variants take turns, one round trip each, so
  they share the machine's load.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from common.bus import InMemoryBus
from common.clock import VirtualClock, WallClock
from common.messages import (
    CmdVel,
    GripperRef,
    Health,
    JointState,
    JointTorque,
    Message,
    Odom,
    Scan,
    Truth,
    decode,
    encode,
)
from common.stats import TaskStats
from common.zenoh_config import QUEUED, free_port, tcp

JS, JT = "plant/joint_state", "arm/joint_torque"
NO_GOSSIP = {"scouting/gossip/enabled": False}


def samples() -> dict[str, Message]:
    """One realistic message of each type (the plant's scan has 360 rays; health one loop's stats)."""
    r = np.random.default_rng(0)
    stats = TaskStats("pid", 0.001)
    for x in r.exponential(2e-4, 1000):
        stats.record(float(x), 5e-5)
    return {
        "JointState": JointState(q=r.normal(size=6), dq=r.normal(size=6)),
        "JointTorque": JointTorque(tau=r.normal(size=6), js_seq=123456),
        "Odom": Odom(1.0, 2.0, 0.3, 0.1, 0.0, 0.01),
        "Scan": Scan(-np.pi, np.pi / 180, r.uniform(0.1, 8.0, 360)),
        "GripperRef": GripperRef(r.normal(size=3), 0.5, 1.0, r.normal(size=3), r.normal(size=3)),
        "CmdVel": CmdVel(0.1, -0.05, 0.02),
        "Truth": Truth(1.0, r.normal(size=3), r.normal(size=2), r.normal(size=3), r.normal(size=6), 0.7),
        "Health": Health("arm", tasks={"pid": stats.to_dict(), "ik": stats.to_dict()}, counters={"drops": 3}),
    }


def per_call(fn: Callable[[], object], batches: int, batch: int = 20) -> np.ndarray:
    """Per-call durations [us]: ``batches`` timings of ``batch`` back-to-back calls each."""
    out = np.empty(batches)
    clock = time.perf_counter
    for i in range(batches):
        t0 = clock()
        for _ in range(batch):
            fn()
        out[i] = (clock() - t0) / batch * 1e6
    return out


def codec_figures(batches: int) -> None:
    print("codec [us per message]        bytes   encode p50/p99    decode p50/p99")
    for name, msg in samples().items():
        msg.seq, msg.stamp, msg.sender = 42, 12.5, "plant"  # type: ignore[attr-defined]
        data, cls = encode(msg), type(msg)
        e = per_call(lambda msg=msg: encode(msg), batches)
        d = per_call(lambda cls=cls, data=data: decode(cls, data), batches)
        print(f"  {name:12s}               {len(data):6d}   {np.median(e):6.2f} {np.percentile(e, 99):6.2f}"
              f"     {np.median(d):6.2f} {np.percentile(d, 99):6.2f}")


def inmemory_figures(batches: int) -> None:
    print("in-memory bus: put -> slot [us]      p50     p99")
    for codec in (False, True):
        hub = InMemoryBus(VirtualClock(), codec=codec)
        slot = hub.view("arm").latest(JS)
        pub = hub.view("plant").publisher(JS)
        msg = JointState(q=np.zeros(6), dq=np.zeros(6))
        t = per_call(lambda pub=pub, msg=msg: pub.put(msg), batches)
        assert slot.count > 0
        print(f"  {'with codec' if codec else 'objects':20s}          {np.median(t):6.2f}  {np.percentile(t, 99):6.2f}")


# ---------------------------------------------------------------- the pong side (a child process)

def pong_tcp(port: int) -> None:
    srv = socket.create_server(("127.0.0.1", port))
    print("ready", flush=True)
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    size = int.from_bytes(_recv(conn, 4), "little")
    while True:
        data = _recv(conn, size)
        if not data:
            return
        conn.sendall(data)


def _recv(conn: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            return b""
        buf += chunk
    return buf


def pong_zenoh(port: int, robot: str, lowlatency: bool) -> None:
    from common.zenoh_bus import ZenohBus, key_expr

    bus = ZenohBus(WallClock(), "bench_pong", robot=robot, listen=[tcp("127.0.0.1", port)], connect=[],
                   overrides=NO_GOSSIP | ({} if lowlatency else QUEUED), lowlatency=lowlatency)
    torque = bus.publisher(JT)
    bus.subscribe(JS, lambda m: torque.put(JointTorque(tau=m.q, js_seq=m.seq)))
    raw = bus.session.declare_publisher(key_expr(robot, "bench/pong"), express=True)
    bus.session.declare_subscriber(key_expr(robot, "bench/ping"), lambda s: raw.put(s.payload))
    print("ready", flush=True)
    sys.stdin.read()  # until the parent closes the pipe
    bus.close()


# ---------------------------------------------------------------- the ping side

class Child:
    """A pong process; it lives until its stdin closes (or it is killed on the way out)."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "deploy.bench.bench_bus", "--pong", *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline() if self.proc.stdout else ""
        if line.strip() != "ready":
            self.close()
            raise RuntimeError(f"pong {args} did not start")

    def close(self) -> None:
        try:
            if self.proc.stdin:
                self.proc.stdin.close()
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class TcpPing:
    def __init__(self, port: int, size: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.sendall(size.to_bytes(4, "little"))
        self.data = b"x" * size

    def once(self) -> bool:
        self.sock.sendall(self.data)
        return len(_recv(self.sock, len(self.data))) == len(self.data)


class ZenohPing:
    """``bus``: JointState out, JointTorque back through ZenohBus; else raw bytes of the same size."""

    def __init__(self, port: int, robot: str, lowlatency: bool) -> None:
        from common.zenoh_bus import ZenohBus, key_expr

        self.bus = ZenohBus(WallClock(), "bench_ping", robot=robot, listen=[], connect=[tcp("127.0.0.1", port)],
                            overrides=NO_GOSSIP | ({} if lowlatency else QUEUED), lowlatency=lowlatency)
        if not self.bus.wait_for_nodes(["bench_pong"], 10.0):
            raise RuntimeError("the pong session never came up")
        self.event = threading.Event()
        self.want = 0
        self.js = self.bus.publisher(JS)
        self.bus.subscribe(JT, self._on_torque)
        self.msg = JointState(q=np.linspace(0, 1, 6), dq=np.zeros(6))
        self.raw = self.bus.session.declare_publisher(key_expr(robot, "bench/ping"), express=True)
        self.bus.session.declare_subscriber(key_expr(robot, "bench/pong"), lambda s: self.event.set())
        self.payload = encode(self.msg)
        time.sleep(0.3)  # let the declarations settle both ways

    def _on_torque(self, m: Message) -> None:
        if m.js_seq == self.want:  # type: ignore[attr-defined]
            self.event.set()

    def once_bus(self) -> bool:
        self.event.clear()
        self.want = self.js.seq + 1
        self.js.put(self.msg)
        return self.event.wait(1.0)

    def once_raw(self) -> bool:
        self.event.clear()
        self.raw.put(self.payload)
        return self.event.wait(1.0)

    def first_puts(self) -> list[float]:
        """The first few puts on a fresh publisher [us]."""
        from common.zenoh_bus import key_expr

        pub = self.bus.session.declare_publisher(key_expr(self.bus.robot, "bench/fresh"), express=True)
        out = []
        for _ in range(6):
            t0 = time.perf_counter()
            pub.put(self.payload)
            out.append((time.perf_counter() - t0) * 1e6)
        pub.undeclare()
        return out


def round_trips(n: int) -> None:
    size = len(encode(JointState(q=np.zeros(6), dq=np.zeros(6))))
    ports = [free_port() for _ in range(3)]
    children: list[Child] = []
    pings: list[ZenohPing] = []
    try:
        children.append(Child("tcp", str(ports[0])))
        children.append(Child("zenoh", str(ports[1]), "bench"))
        children.append(Child("zenoh", str(ports[2]), "bench_ll", "--lowlatency"))
        tcp_ping = TcpPing(ports[0], size)
        pings = [ZenohPing(ports[1], "bench", False), ZenohPing(ports[2], "bench_ll", True)]
        variants: dict[str, Callable[[], bool]] = {
            "tcp socket (floor)": tcp_ping.once,
            "zenoh raw bytes": pings[0].once_raw,
            "zenoh raw, lowlatency": pings[1].once_raw,
            "ZenohBus JS -> JT": pings[0].once_bus,
            "ZenohBus, lowlatency": pings[1].once_bus,
        }
        for fn in variants.values():  # warm up every path
            for _ in range(100):
                fn()
        rtt: dict[str, list[float]] = {k: [] for k in variants}
        lost = dict.fromkeys(variants, 0)
        clock = time.perf_counter
        for _ in range(n):  # one round trip of each variant in turn: they all see the same load
            for name, fn in variants.items():
                t0 = clock()
                ok = fn()
                dt = (clock() - t0) * 1e6
                if ok:
                    rtt[name].append(dt)
                else:
                    lost[name] += 1
        print(f"round trip, two processes, {size} B each way [us]   (n = {n} per variant, interleaved)")
        print("                              p50      p99      max    p50/floor  p99/floor  lost")
        floor = np.array(rtt["tcp socket (floor)"])
        f50, f99 = np.median(floor), np.percentile(floor, 99)
        for name, xs in rtt.items():
            a = np.array(xs)
            p50, p99 = np.median(a), np.percentile(a, 99)
            print(f"  {name:24s} {p50:7.1f}  {p99:7.1f}  {a.max():7.0f}    {p50 / f50:6.2f}     {p99 / f99:6.2f}"
                  f"   {lost[name]}")
        first = pings[0].first_puts()
        print("first puts on a fresh zenoh publisher [us]: " + ", ".join(f"{x:.0f}" for x in first))
    finally:
        for p in pings:
            p.bus.close()
        for c in children:
            c.close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_bus", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=4000, help="round trips per variant")
    ap.add_argument("--batches", type=int, default=2000, help="timed batches per codec figure")
    ap.add_argument("--no-zenoh", action="store_true", help="codec and in-memory figures only")
    ap.add_argument("--pong", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--lowlatency", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.pong:
        kind, port, *robot = args.pong
        if kind == "tcp":
            pong_tcp(int(port))
        else:
            pong_zenoh(int(port), robot[0], args.lowlatency)
        return
    codec_figures(args.batches)
    inmemory_figures(args.batches)
    if not args.no_zenoh:
        round_trips(args.n)


if __name__ == "__main__":
    main()
