"""What the late joiner (``deploy.bench.joiner.measure_join``) reports of a stream with losses, with a real Zenoh
publisher: the missing seqs, those that arrived outside the window anyway, the callback's exceptions, and the
messages that came in Zenoh's shared memory (issue 20: a lost scan must be told from a miscount or a sample the
callback could not read, and the one message large enough for Zenoh's shared memory from the others)."""

from __future__ import annotations

import json
import threading
import time

import msgpack
import pytest
import zenoh

from common.zenoh_config import LOOPBACK, free_port, tcp
from deploy.bench.joiner import measure_join

RATE_HZ = 100.0
WINDOW_S = 1.0
TOPIC = "plant/scan"


def publish(port: int, robot: str, stop: threading.Event) -> None:
    """Every 10th seq is held back and sent later with a stamp far outside any window; three payloads that are
    not msgpack go out on the same key."""
    cfg = zenoh.Config()
    keys = {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": [tcp(LOOPBACK, port)]}
    for k, v in keys.items():
        cfg.insert_json5(k, json.dumps(v))
    with zenoh.open(cfg) as s:
        pub = s.declare_publisher(f"remanip/{robot}/{TOPIC}")
        held: list[int] = []
        seq, t0, bad = 0, time.monotonic(), 0
        while not stop.is_set():
            seq += 1
            now = time.monotonic()
            if seq % 10 == 0:
                held.append(seq)
            else:  # every other one as large as a scan (3.3 kB)
                pad = bytes(3300 if seq % 2 else 0)
                pub.put(msgpack.packb({"seq": seq, "stamp": now, "sender": "plant", "pad": pad}))
            if now - t0 > 3.5 and held:
                for q in held:
                    pub.put(msgpack.packb({"seq": q, "stamp": now + 1000.0, "sender": "plant"}))
                held = []
                if bad < 3:
                    pub.put(b"\xc1")  # never valid msgpack
                    bad += 1
            time.sleep(1 / RATE_HZ)


@pytest.mark.integration
def test_holes_strays_and_callback_errors_are_reported():
    port, robot, stop = free_port(), "countjoin", threading.Event()
    th = threading.Thread(target=publish, args=(port, robot, stop), daemon=True)
    th.start()
    try:
        time.sleep(0.5)
        cfg = zenoh.Config()
        for k, v in {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": [],
                     "connect/endpoints": [tcp(LOOPBACK, port)]}.items():
            cfg.insert_json5(k, json.dumps(v))
        (r,) = measure_join(cfg, robot, {TOPIC: RATE_HZ}, WINDOW_S)
    finally:
        stop.set()
        th.join(5)
    assert r.sent > 50 and r.got < r.sent
    assert r.holes and all(a == b and a % 10 == 0 for a, b in r.holes)  # single seqs, every 10th
    assert len(r.holes) == r.sent - r.got
    assert r.strays == len(r.holes)  # each came later, outside the window's stamps
    assert r.errors == 3 and r.error  # not counted, but reported
    assert 0 < r.rx_gap < 0.5
    assert r.shm > 0  # the 3.3 kB ones came in Zenoh's shared memory (its default for 3072 bytes or more)
