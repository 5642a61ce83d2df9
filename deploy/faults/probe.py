"""The fault tool's eyes and hands on the bus: a probe process and its client.

``python -m deploy.faults.probe [--port P | --zenoh PROFILE --connect EP] [--robot R]`` joins the bus
like a node would (so it also runs inside a network namespace, on either host of the two-host
profile) and

- **observes**: one JSON object per line on stdout, ``t`` its arrival on ``time.monotonic()`` (one
  clock for every namespace of the machine, so two probes' records compare directly): ``truth``
  (plant time ``pt``, base pose, speed ``v``, clearance ``clr``, ``contact``, ``braked``, ``q``, gripper
  ``rg``), ``ref`` (s, C, done, r_dg ``rdg``, t_plant ``tp``), ``cmd`` (vx, vy), ``odom``, ``est``
  (``base/pose_est``: x, y, th, landmarks ``n``, standard deviations ``sd``), ``health`` (node, counters ``c``),
  ``alive`` (liveliness token up or down). Each carries the message's sender ``snd``, ``seq`` and incarnation ``inc``
  (one per process of the sender). It reads the
  raw payloads, so it sees each message as sent, before any receive rule (duplicates included);
  payloads that do not decode are counted, not shown. ``st`` is the sender's stamp: with the sender's
  clock offset (:meth:`Timeline.event_time`) it says when the message was *sent*, which a busy probe
  cannot delay.
- **injects**, one JSON command per line on stdin, each answered by ``{"k": "done", "id": ...}`` with
  the send times ``t0``, ``t1`` (or ``{"k": "error"}``): ``bad`` (``deploy.faults.inject.BAD_KINDS``),
  ``range`` (out-of-range values), ``replay`` (a real message seen ``back`` messages ago, as it was:
  a duplicate or a reordered one), ``forge`` (the latest real message with its seq, stamp, sender,
  incarnation or fields changed), ``put`` (raw bytes, hex).

:class:`deploy.faults.timeline.Probe` starts one (optionally under a prefix such as ``ip netns exec NS``)
and fills a :class:`~deploy.faults.timeline.Timeline` from its output.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import random
import sys
import threading
import time
from typing import Any

import zenoh

from common.errors import MessageError
from common.messages import decode, message_type
from common.topics import NODES, TELEMETRY
from common.zenoh_bus import key_expr
from common.zenoh_config import DEFAULT_PORT

OBSERVED = ("plant/truth", "arm/gripper_ref", "base/cmd_vel", "plant/odom", "plant/scan", "base/pose_est")
HEALTH_OF = (*NODES, TELEMETRY)  #: the processes whose health a probe watches (common.topics)
RING = 16  #: real messages remembered per topic, for replay and forge
FAST = ("plant/joint_state", "arm/joint_torque")  #: 1 kHz topics: subscribed to only for a replay or forge
#: [s] a "fresh" replay follows the real message by this much: late enough that a receiver a little behind has
#: the original first, as soon as a network duplicate comes (a later one is dropped all the same: it keeps its
#: incarnation and seq, common.bus.judge)
FRESH_DELAY_S = 0.08


def _record(topic: str, m: Any, t: float) -> dict | None:
    h = {"t": t, "st": m.stamp, "snd": m.sender, "seq": m.seq, "inc": m.inc}
    if topic == "plant/truth":
        return {"k": "truth", **h, "pt": m.t, "x": float(m.base[0]), "y": float(m.base[1]), "th": float(m.base[2]),
                "v": math.hypot(*m.v_b.tolist()), "clr": m.clearance, "contact": m.contact, "braked": m.braked,
                "q": [round(x, 5) for x in m.q.tolist()], "lim": m.limit_hits, "ca": m.cmd_age,
                "rg": [round(x, 5) for x in m.r_g.tolist()]}
    if topic == "arm/gripper_ref":
        return {"k": "ref", **h, "s": m.s, "C": m.C, "done": m.done, "rdg": [round(x, 5) for x in m.r_dg.tolist()],
                "tp": m.t_plant}
    if topic == "base/cmd_vel":
        return {"k": "cmd", **h, "vx": m.vx, "vy": m.vy}
    if topic == "plant/odom":
        return {"k": "odom", **h, "x": m.x, "y": m.y, "th": m.theta}
    if topic == "base/pose_est":
        return {"k": "est", **h, "x": m.x, "y": m.y, "th": m.theta, "n": m.landmarks,
                "sd": [m.std_x, m.std_y, m.std_theta]}
    if topic.endswith("/health"):
        return {"k": "health", **h, "node": m.node, "c": m.counters}
    return None


class ProbeProcess:
    """The probe's work on an open :class:`~common.zenoh_bus.ZenohBus`; ``emit(record)`` (default: a JSON line
    on stdout) receives every observation."""

    def __init__(self, bus, emit=None) -> None:
        self.bus, self.session, self.robot = bus, bus.session, bus.robot
        self._emit = emit
        self.out_lock = threading.Lock()
        self.rings: dict[str, collections.deque] = {}
        self.forged: set[tuple[str, str, int]] = set()
        self.undecodable: collections.Counter[str] = collections.Counter()
        self.rng = random.Random(os.getpid())
        self._subs: dict[str, Any] = {}
        for topic in (*OBSERVED, *(f"{n}/health" for n in HEALTH_OF)):
            self._watch(topic)

    def emit(self, rec: dict) -> None:
        if self._emit is not None:
            self._emit(rec)
            return
        line = json.dumps(rec, separators=(",", ":"))
        with self.out_lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def _watch(self, topic: str) -> None:
        if topic in self._subs:
            return
        cls = message_type(topic)
        ring = self.rings.setdefault(topic, collections.deque(maxlen=RING))

        def on_sample(sample) -> None:
            t = time.monotonic()
            data = sample.payload.to_bytes()
            try:
                m = decode(cls, data)
            except MessageError as e:
                self.undecodable[f"{topic}:{e.reason}"] += 1
                return
            if (topic, m.sender, m.seq) not in self.forged:
                ring.append((data, m))
            rec = _record(topic, m, t)
            if rec is not None:
                self.emit(rec)

        self._subs[topic] = self.session.declare_subscriber(key_expr(self.robot, topic), on_sample)

    def _latest(self, topic: str, back: int = 0, wait: float = 2.0):
        self._watch(topic)
        deadline = time.monotonic() + wait
        ring = self.rings[topic]
        while len(ring) <= back and time.monotonic() < deadline:
            time.sleep(0.01)
        if len(ring) <= back:
            raise ValueError(f"no real message on {topic} seen {back} messages back (have {len(ring)})")
        return ring[-1 - back]

    def run(self, cmd: dict) -> dict:
        """One injection command; ``topics`` (a list) may stand for ``topic``, ``kinds`` for ``kind``."""
        from deploy.faults import inject as fi

        op = cmd.get("op")
        topics = cmd.get("topics") or [cmd.get("topic", "")]
        self._t_first, self._n_sent = time.monotonic(), 0
        n, gap = int(cmd.get("n", 1)), float(cmd.get("gap", 0.0))
        extra: dict[str, Any] = {}
        out: list[tuple[str, bytes]] = []
        watched = set(topics)  #: topics watched for this command (a 1 kHz one only while it is needed)
        if op == "stats":
            return {"undecodable": dict(self.undecodable), "alive": sorted(self.bus.alive_nodes())}
        for topic in topics:
            key = key_expr(self.robot, topic)
            if op == "bad":
                ring = self.rings.get(topic)
                base = ring[-1][1] if ring else None
                out += [(key, fi.bad_payload(topic, kind, self.rng, base))
                        for kind in cmd.get("kinds") or [cmd["kind"]] for _ in range(n)]
            elif op == "range" and topic in fi.ANSWERS:
                # an answer to the newest message it answers, sent at once (the plant refuses a torque answering a
                # state more than K ticks old as stale before it looks at the values)
                asked = fi.ANSWERS[topic]
                for k in range(n):
                    self._send(out, gap)
                    self._next(asked)
                    out.append((key, fi.out_of_range(topic, seq=k + 1, answers=self._latest(asked)[1].seq)))
                    self._send(out, 0.0)
                    watched.add(asked)
            elif op == "range":
                out += [(key, fi.out_of_range(topic, seq=k + 1)) for k in range(n)]
            elif op == "replay":  # fresh: right behind the next real message, as a network duplicate would come
                if cmd.get("fresh"):
                    self._send(out, gap)
                    self._next(topic)
                    time.sleep(FRESH_DELAY_S)
                out += [(key, self._latest(topic, int(cmd.get("back", 0)))[0])] * n
            elif op == "forge":
                _data, m = self._latest(topic)
                seq0 = int(cmd["seq"]) if "seq" in cmd else m.seq + int(cmd.get("seq_offset", 0))
                stamp = m.stamp + float(cmd.get("stamp_offset", 0.0))
                sender = cmd.get("sender") or m.sender
                inc = max(0, m.inc + int(cmd.get("inc_offset", 0)))
                out += [(key, fi.forged(m, seq=seq0 + k, stamp=stamp + k * gap, sender=sender, inc=inc,
                                        fields=cmd.get("fields"))) for k in range(n)]
                self.forged.update((topic, sender, seq0 + k) for k in range(n))
                extra[topic] = {"seq": seq0, "real_seq": m.seq, "sender": sender}
            elif op == "put":
                out += [(key, bytes.fromhex(cmd["hex"]))] * n
            else:
                raise ValueError(f"unknown op {op!r}")
        self._send(out, gap)
        for topic in watched:
            if topic in FAST and topic in self._subs:  # a 1 kHz stream is watched only while it is needed
                self._subs.pop(topic).undeclare()
                self.rings.pop(topic, None)
        return {"t0": self._t_first, "t1": time.monotonic(), "sent": self._n_sent, **extra}

    def _send(self, out: list[tuple[str, bytes]], gap: float) -> None:
        """Publish and empty ``out`` (``gap`` [s] between puts); the first send time is kept for the reply."""
        for key, p in out:
            if self._n_sent and gap:
                time.sleep(gap)
            if not self._n_sent:
                self._t_first = time.monotonic()
            self.session.put(key, p, congestion_control=zenoh.CongestionControl.BLOCK)  # nothing injected is lost here
            self._n_sent += 1
        out.clear()

    def _next(self, topic: str, timeout: float = 3.0) -> None:
        """Wait until a new real message arrives on ``topic``."""
        self._watch(topic)
        ring = self.rings[topic]
        last = ring[-1][1].seq if ring else None
        end = time.monotonic() + timeout
        while time.monotonic() < end and (not ring or ring[-1][1].seq == last):
            time.sleep(0.001)

    def watch_alive(self, stop: threading.Event) -> None:
        seen: set[str] = set()
        while not stop.is_set():
            now = self.bus.alive_nodes()
            for node in sorted(now ^ seen):
                if not node.startswith("probe-"):
                    self.emit({"k": "alive", "t": time.monotonic(), "node": node, "up": node in now})
            seen = now
            stop.wait(0.02)


def main(argv: list[str] | None = None) -> int:
    from common.clock import WallClock
    from deploy.run.process import BusOptions

    p = argparse.ArgumentParser(prog="python -m deploy.faults.probe", description="fault tool probe (see docstring)")
    p.add_argument("--robot", default="xr4000")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--zenoh", default=None)
    p.add_argument("--connect", action="append", default=None)
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority where permitted (0: none)")
    args = p.parse_args(argv)
    if args.rt_priority:  # an observer the machine keeps waiting sees everything late
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, AttributeError) as e:
            print(f"probe: no SCHED_FIFO: {e}", file=sys.stderr, flush=True)
    opts = BusOptions(robot=args.robot, profile=args.zenoh, port=args.port,
                      connect=tuple(args.connect) if args.connect else None)
    bus = opts.open(WallClock(), f"probe-{os.getpid()}")
    probe = ProbeProcess(bus)
    stop = threading.Event()
    threading.Thread(target=probe.watch_alive, args=(stop,), daemon=True).start()
    probe.emit({"k": "ready", "t": time.monotonic(), "pid": os.getpid()})
    try:
        for line in sys.stdin:
            try:
                cmd = json.loads(line)
                probe.emit({"k": "done", "id": cmd.get("id"), **probe.run(cmd)})
            except Exception as e:  # a bad command is answered, never fatal
                probe.emit({"k": "error", "id": cmd.get("id") if isinstance(cmd, dict) else None,
                            "error": f"{type(e).__name__}: {e}"})
    finally:
        stop.set()
        bus.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
