"""An outside listener, written from docs/messages.md alone: Zenoh's default configuration, the run's public
endpoint, every topic of ``remanip/<robot>/**`` counted for a window. Nothing of remanip is imported.

    python docs/examples/outside_listener.py tcp/127.0.0.1:7451 [--robot xr4000] [--seconds 5] [--settle 2]
        [--tls-ca ca.pem --tls-cert me.pem --tls-key me.key]

Prints one JSON object: the seconds from opening the session to its first link (``linked_s``, None: not within
the settle time), and for each topic (after ``remanip/<robot>/``) the messages received in the window, the
messages its sender numbered in that window (``seq`` of the header: last - first + 1, per sender and
incarnation), the share received, and the seconds from subscribing to its first message.
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import msgpack
import zenoh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("endpoint", help="the run's public endpoint (the launcher prints it; the run file's \"public\")")
    ap.add_argument("--robot", default="xr4000")
    ap.add_argument("--seconds", type=float, default=5.0, help="counting window [s] (default 5)")
    ap.add_argument("--settle", type=float, default=2.0, help="[s] after subscribing before the window (default 2)")
    ap.add_argument("--tls-ca"), ap.add_argument("--tls-cert"), ap.add_argument("--tls-key")
    a = ap.parse_args()

    cfg = zenoh.Config()  # Zenoh's defaults
    cfg.insert_json5("connect/endpoints", json.dumps([a.endpoint]))
    for key, value in (("root_ca_certificate", a.tls_ca), ("connect_certificate", a.tls_cert),
                       ("connect_private_key", a.tls_key)):
        if value:
            cfg.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    if a.tls_cert:  # mutual TLS: without this on the connecting side no client certificate is sent
        cfg.insert_json5("transport/link/tls/enable_mtls", "true")
    prefix = f"remanip/{a.robot}/"
    lock = threading.Lock()
    first: dict[str, float] = {}
    seen: dict[str, dict[tuple, list[int]]] = {}  # topic -> (sender, inc) -> [first seq, last seq, count]
    window = [float("inf"), float("inf")]

    def on(sample: zenoh.Sample) -> None:
        now = time.monotonic()
        topic = str(sample.key_expr)[len(prefix):]
        msg = msgpack.unpackb(sample.payload.to_bytes())
        with lock:
            first.setdefault(topic, now)
            if not window[0] <= now < window[1]:
                return
            s = seen.setdefault(topic, {}).setdefault((msg.get("sender"), msg.get("inc")), [msg["seq"], 0, 0])
            s[1] = max(s[1], msg["seq"])
            s[2] += 1

    t_open = time.monotonic()
    with zenoh.open(cfg) as session:
        t_sub = time.monotonic()
        session.declare_subscriber(prefix + "**", on)
        linked = None  # [s] from opening the session to its first link (to the endpoint's router)
        while linked is None and time.monotonic() - t_sub < a.settle:
            if list(session.info.routers_zid()) or list(session.info.peers_zid()):
                linked = time.monotonic() - t_open
            else:
                time.sleep(0.01)
        time.sleep(max(0.0, t_sub + a.settle - time.monotonic()))
        with lock:
            window[0] = time.monotonic()
            window[1] = window[0] + a.seconds
        time.sleep(a.seconds + 0.2)
        with lock:
            out = {}
            for topic in sorted(first):
                streams = seen.get(topic, {}).values()
                numbered = sum(last - f + 1 for f, last, _ in streams)
                got = sum(n for *_, n in streams)
                out[topic] = {"received": got, "numbered": numbered, "share": got / numbered if numbered else 0.0,
                              "first_s": round(first[topic] - t_sub, 3)}
    print(json.dumps({"window_s": a.seconds, "linked_s": None if linked is None else round(linked, 3), "topics": out}))


if __name__ == "__main__":
    main()
