"""Reproduction for an upstream report: zenoh's universal transport without QoS never leaves congestion.

Three processes of plain zenoh-python (nothing of remanip): a subscriber (listens), a publisher (connects, puts
4 to 8 kB at 1 kHz with CongestionControl.DROP), and this parent, which SIGSTOPs the subscriber for a while so
that the publisher's link congests, lets it go on, and prints what the subscriber received per 0.5 s:

    python docs/repro/zenoh_noqos_stall.py --qos off   # universal transport without QoS: nothing after the stop
    python docs/repro/zenoh_noqos_stall.py --qos on    # the same with QoS: delivery resumes at once

Both sessions set the same transport (low-latency off; QoS as asked; shared memory and multicast off).
Measured with eclipse-zenoh 1.10.2 on 2 cores: `--qos off` stalled in 3 of 3 runs, `--qos on` resumed in 3 of 3.

The cause, read in eclipse-zenoh/zenoh (io/zenoh-transport/src/common/pipeline.rs, main of 2026-08):
without QoS the transmission pipeline has one queue. ``TransmissionPipelineProducer::push_network_message``
maps every message to ``(idx, priority) = (0, Priority::DEFAULT)``; a droppable message that finds no free
batch within ``wait_before_drop`` sets the congested flag of ``priority`` (bit 5, Data). The consumer refills a
sent batch with ``refill(batch, prio)``, ``prio`` being the queue index 0, and ``set_congested(0, false)``
clears bit 0, never bit 5. Every later droppable message returns at the shortcut
``if self.status.is_congested(priority) { return Ok(false) }``: the link is silent for good, with no error.
With QoS the index is the priority, so the next refill clears the flag. Fix: clear the flag of the priority
the producer set (``Priority::DEFAULT`` when the pipeline has one queue), or set it by index.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time


def config(qos: bool, listen: str | None, connect: str | None):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    c.insert_json5("transport/unicast/lowlatency", "false")
    c.insert_json5("transport/unicast/qos/enabled", "true" if qos else "false")
    c.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    c.insert_json5("connect/endpoints", json.dumps([connect] if connect else []))
    return c


def subscriber(args) -> None:
    import zenoh
    s = zenoh.open(config(args.qos == "on", f"tcp/127.0.0.1:{args.port}", None))
    t0 = time.monotonic()
    bins = [0] * int(args.seconds / 0.5 + 4)

    def cb(sample):
        i = int((time.monotonic() - t0) / 0.5)
        if i < len(bins):
            bins[i] += 1
    sub = s.declare_subscriber("repro/stream", cb)
    print("ready", flush=True)
    time.sleep(args.seconds + 1.0)
    sub.undeclare()
    print(json.dumps(bins), flush=True)
    s.close()


def publisher(args) -> None:
    import zenoh
    s = zenoh.open(config(args.qos == "on", None, f"tcp/127.0.0.1:{args.port}"))
    pub = s.declare_publisher("repro/stream", congestion_control=zenoh.CongestionControl.DROP)
    payload = bytes(args.size)
    time.sleep(0.5)
    period, t = 1e-3, time.monotonic()
    end = t + args.seconds
    while t < end:
        pub.put(payload)
        t += period
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)
    s.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--qos", choices=("on", "off"), default="off")
    p.add_argument("--port", type=int, default=17447)
    p.add_argument("--size", type=int, default=8192, help="payload [bytes] (default 8192)")
    p.add_argument("--seconds", type=float, default=8.0, help="publishing time [s] (default 8)")
    p.add_argument("--stop-at", type=float, default=2.0, help="SIGSTOP the subscriber at [s] (default 2)")
    p.add_argument("--stop-for", type=float, default=1.5, help="for [s] (default 1.5)")
    p.add_argument("--role", choices=("parent", "sub", "pub"), default="parent", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.role == "sub":
        return subscriber(args)
    if args.role == "pub":
        return publisher(args)
    base = [sys.executable, __file__, "--qos", args.qos, "--port", str(args.port), "--size", str(args.size),
            "--seconds", str(args.seconds)]
    sub = subprocess.Popen([*base, "--role", "sub"], stdout=subprocess.PIPE, text=True)
    assert sub.stdout.readline().strip() == "ready"
    t0 = time.monotonic()
    pub = subprocess.Popen([*base, "--role", "pub"])
    time.sleep(args.stop_at)
    os.kill(sub.pid, signal.SIGSTOP)
    time.sleep(args.stop_for)
    os.kill(sub.pid, signal.SIGCONT)
    pub.wait()
    bins = json.loads(sub.stdout.readline())
    sub.wait()
    stop0, stop1 = args.stop_at, args.stop_at + args.stop_for
    after = [n for i, n in enumerate(bins) if stop1 + 1.0 <= i * 0.5 and (i + 1) * 0.5 <= args.seconds]
    print(f"qos {args.qos}: messages per 0.5 s (subscriber stopped {stop0:.1f} to {stop1:.1f} s): {bins}")
    verdict = "RESUMED" if after and min(after) > 0 else "STALLED: nothing after the stop"
    print(f"qos {args.qos}: {verdict} (bins from {stop1 + 1.0:.1f} s on: {after}); t0 {t0:.0f}")


if __name__ == "__main__":
    main()
