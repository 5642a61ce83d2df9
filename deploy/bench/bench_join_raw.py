"""The late-join stall with nothing of remanip: one raw Zenoh publisher at 1 kHz, late subscribers joining it.

``python -m deploy.bench.bench_join_raw [--joins K] [--seconds S]``

For each pairing of transports (publisher's, subscriber's) a publisher process is started (a peer listening on
a free loopback port, an ``express`` publisher putting a counter every 1 ms), then ``--joins`` subscribers join
it one after the other, each a fresh peer that connects, subscribes, and counts what arrives per 0.5 s for
``--seconds``. A join *stalls* when, after its first message, a 0.5 s bin is empty although the publisher runs
on; ``deliv`` is what arrived over the counter's span from the first to the last message that arrived
(losses before a stall; a stall itself shows in the bins). The pairings:

- ``lowlatency -> default``: the mesh's transport (low-latency, so QoS off) and Zenoh's default (QoS on): the
  link is negotiated down to the universal transport without QoS, what a joiner on Zenoh's defaults gets;
- ``lowlatency -> lowlatency``: the mesh's transport at both ends (the low-latency transport);
- ``qos off -> qos off``: the universal transport without QoS at both ends, no low-latency anywhere;
- ``default -> default``: Zenoh's default at both ends (universal, QoS on).

docs/reliability.md ("A late joiner got nothing") has the figures this prints.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

import zenoh

from common.zenoh_config import LOOPBACK, LOWLATENCY, free_port, tcp

KEY = "bench/join_raw"
TRANSPORTS = {"default": {}, "lowlatency": LOWLATENCY, "qos off": {"transport/unicast/qos/enabled": False}}
PAIRS = (("lowlatency", "default"), ("lowlatency", "lowlatency"), ("qos off", "qos off"), ("default", "default"))
BIN_S = 0.5  #: [s] counting bin


def config(transport: str, listen: list[str], connect: list[str]) -> zenoh.Config:
    cfg = zenoh.Config()
    for k, v in {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": listen,
                 "connect/endpoints": connect, **TRANSPORTS[transport]}.items():
        cfg.insert_json5(k, json.dumps(v))
    return cfg


def publish(transport: str, port: int) -> None:
    """The publisher process: a counter every 1 ms (absolute deadlines) until killed."""
    with zenoh.open(config(transport, [tcp(LOOPBACK, port)], [])) as s:
        pub = s.declare_publisher(KEY, express=True)
        n, t = 0, time.monotonic()
        while True:
            n += 1
            pub.put(str(n))
            t += 0.001
            d = t - time.monotonic()
            if d > 0:
                time.sleep(d)


def join(transport: str, port: int, seconds: float) -> tuple[list[int], float]:
    """One late subscriber: arrivals per BIN_S, and the fraction of the counter's span that arrived."""
    bins = [0] * int(seconds / BIN_S)
    seen: list[int] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        k = int((time.monotonic() - t0) / BIN_S)
        with lock:
            if k < len(bins):
                bins[k] += 1
                seen[1:] = [int(sample.payload.to_string())]
                if len(seen) == 1:
                    seen.insert(0, seen[0])

    with zenoh.open(config(transport, [], [tcp(LOOPBACK, port)])) as s:
        t0 = time.monotonic()
        sub = s.declare_subscriber(KEY, on_sample)
        time.sleep(seconds + 0.05)
        sub.undeclare()
    with lock:
        deliv = sum(bins) / (seen[1] - seen[0] + 1) if seen else 0.0
    return bins, deliv


def stalled(bins: list[int]) -> bool:
    """An empty bin after the first message arrived."""
    first = next((k for k, n in enumerate(bins) if n), None)
    return first is None or 0 in bins[first:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_join_raw", description=__doc__.split("\n\n")[0])
    ap.add_argument("--joins", type=int, default=8, help="late subscribers per pairing (default 8)")
    ap.add_argument("--seconds", type=float, default=4.0, help="[s] each subscriber counts this long (default 4)")
    ap.add_argument("--publisher", nargs=2, metavar=("TRANSPORT", "PORT"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.publisher:
        publish(a.publisher[0], int(a.publisher[1]))
        return 0
    import os
    from importlib.metadata import version

    print(f"eclipse-zenoh {version('eclipse-zenoh')}; uptime: {os.popen('uptime').read().strip()}")
    for pub_t, sub_t in PAIRS:
        port = free_port()
        proc = subprocess.Popen([sys.executable, "-m", "deploy.bench.bench_join_raw", "--publisher", pub_t, str(port)])
        try:
            time.sleep(1.5)
            runs = [join(sub_t, port, a.seconds) for _ in range(a.joins)]
        finally:
            proc.kill()
            proc.wait()
        n = sum(stalled(b) for b, _ in runs)
        print(f"{pub_t:>10s} -> {sub_t:10s}: {n}/{len(runs)} joins stalled; delivered (of the span that arrived) "
              + " ".join(f"{100 * d:.0f}%" for _, d in runs))
        for b, _ in runs:
            if stalled(b):
                print(f"{'':27s}per {BIN_S:g} s: {b}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
