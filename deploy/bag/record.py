"""Recording the bus to ``bus.mcap`` (:mod:`deploy.bag.schema` for the layout).

- :class:`BagWriter`: one file; a channel per (topic, sender), the wire bytes unchanged, zstd-compressed chunks;
  counts per topic what it received and the seq numbers it never saw (``missed``: the recording's own loss).
- :class:`BusTap`: ``remanip simulate --record``: a view of the in-memory bus, made before the nodes' views so it
  receives each message first, before any node answers it (the file's order is then the order things happened);
  each message is encoded by the wire codec, as a Zenoh bus would send it.
- :class:`ZenohRecorder`: ``remanip run --record``'s recorder, its own process (``python -m deploy.bag``; the 1 kHz
  loops never run its code): a Zenoh subscriber to ``remanip/<robot>/**`` whose callback only appends (key, bytes,
  receive time) to a list; the process's main loop parses the headers and writes the file.
"""

from __future__ import annotations

import json
import sys
import time
from array import array
from collections import Counter
from pathlib import Path
from typing import Any

import msgpack
from mcap.writer import CompressionType, Writer

from common.bus import InMemoryBus
from common.messages import SCHEMA_VERSION, TOPICS, Message, encode, message_type
from common.topics import HEALTH
from deploy.bag import schema

#: [s] the recorder process's writer thread drains its queue this often
DRAIN_S = 0.05
#: [bytes] uncompressed chunk size (MCAP's default is 1 MiB; smaller chunks lose less of a killed recording)
CHUNK = 256 * 1024


def all_topics() -> list[str]:
    """Every topic of the table and every node's health."""
    return [*TOPICS, *(h.key for h in HEALTH)]


class BagWriter:
    """Writes one ``bus.mcap``. ``clock``: ``"virtual"`` (exact receive times kept, :data:`schema.RX_TIME`) or
    ``"monotonic"``; ``scenario``: the run's scenario as a dict (``deploy.telemetry.recording.scenario_to_dict``);
    ``delayed``: the topics an emulated link delays (their receive time is not their send time)."""

    def __init__(self, path: Path, robot: str, mode: str, clock: str, scenario: dict[str, Any],
                 delayed: list[str] | None = None) -> None:
        self.path = Path(path)
        self.robot = robot
        self._prefix = f"remanip/{robot}/"
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._w = Writer(self._f, chunk_size=CHUNK, compression=CompressionType.ZSTD)
        self._w.start(profile=schema.PROFILE, library="remanip")
        self._schemas = {cls: self._w.register_schema(schema.schema_name(cls), schema.SCHEMA_ENCODING,
                                                      schema.schema_bytes(cls)) for cls in schema.message_types()}
        self._w.add_metadata(schema.META, {
            "bag_version": str(schema.BAG_VERSION), "schema_version": str(SCHEMA_VERSION), "robot": robot,
            "mode": mode, "clock": clock, "scenario": json.dumps(scenario), "delayed": json.dumps(delayed or [])})
        self._channels: dict[tuple[str, str], int] = {}
        self._last: dict[tuple[str, str], tuple[int, int]] = {}  #: (topic, sender) -> (inc, seq) last seen
        self.n = 0  #: messages written
        self.received: Counter[str] = Counter()
        self.missed: Counter[str] = Counter()
        self.rx: array | None = array("d") if clock == "virtual" else None
        self.ev: array | None = array("q") if clock == "virtual" else None
        self.run_end: tuple[int, float] | None = None  #: (messages before the run loop ended, time then [s])
        self._closed = False

    def _channel(self, topic: str, sender: str) -> int:
        key = (topic, sender)
        cid = self._channels.get(key)
        if cid is None:
            try:
                sid = self._schemas[message_type(topic)]
                source = "t_plant" if "t_plant" in message_type(topic).SPEC else (
                    "plant stamp" if topic.startswith("plant/") else "sender stamp")
            except KeyError:  # a key no remanip node uses: recorded, without a schema
                sid, source = 0, "log time"
            cid = self._channels[key] = self._w.register_channel(
                self._prefix + topic, schema.MESSAGE_ENCODING, sid,
                {"sender": sender, "robot": self.robot, "publish_time": source})
        return cid

    def write(self, topic: str, data: bytes, t_rx: float, log_ns: int, sender: str, seq: int, inc: int,
              t_pub: float | None, event: int = -1) -> None:
        """One message: ``topic`` after ``remanip/<robot>/``, the wire ``data``, receive time ``t_rx`` [s] (and
        ``log_ns``, the same in ns), header ``sender``, ``seq``, ``inc`` (-1: unreadable), ``t_pub`` the plant
        time it carries [s] (None: the receive time), ``event`` the virtual clock's event it was sent in."""
        self.received[topic] += 1
        key = (topic, sender)
        last = self._last.get(key)
        if last is not None and last[0] == inc and seq > last[1] + 1:
            self.missed[topic] += seq - last[1] - 1
        if inc >= 0:
            self._last[key] = (inc, seq)
        pub_ns = log_ns if t_pub is None or not t_pub >= 0 else round(t_pub * 1e9)
        self._w.add_message(self._channel(topic, sender), log_time=log_ns, data=data, publish_time=pub_ns,
                            sequence=self.n & 0xFFFFFFFF)
        if self.rx is not None:
            self.rx.append(t_rx)
            self.ev.append(event)  # type: ignore[union-attr]
        self.n += 1

    def close(self) -> None:
        """The end record, the exact receive times, the summary; closes the file (once)."""
        if self._closed:
            return
        self._closed = True
        end = {"messages": str(self.n), "received": json.dumps(dict(self.received)),
               "missed": json.dumps(dict(self.missed))}
        if self.run_end is not None:
            end["run_end_seq"], end["run_end_t"] = str(self.run_end[0]), repr(self.run_end[1])
        self._w.add_metadata(schema.META_END, end)
        if self.rx is not None:
            self._w.add_attachment(0, 0, schema.RX_TIME, "application/octet-stream", self.rx.tobytes())
            self._w.add_attachment(0, 0, schema.RX_EVENT, "application/octet-stream", self.ev.tobytes())  # type: ignore[union-attr]
        self._w.finish()
        self._f.close()


class BusTap:
    """``remanip simulate``'s recorder on ``hub`` (make it before the nodes' views: see the module docstring)."""

    def __init__(self, hub: InMemoryBus, path: Path, robot: str, scenario: dict[str, Any]) -> None:
        self.clock = hub.clock
        delayed = [t for t in all_topics() if not hub.links.get(t, hub.link).ideal]  # recorded when delivered
        self.writer = BagWriter(path, robot, "simulate", "virtual" if hub.clock.virtual else "monotonic", scenario,
                                delayed)
        self.view = hub.view("recorder")
        for topic in all_topics():
            self.view.subscribe(topic, self._on(topic))

    def _on(self, topic: str):
        clock, write = self.clock, self.writer.write
        tp = "t_plant" if "t_plant" in message_type(topic).SPEC else None

        def on(msg: Message) -> None:
            t = clock.now()
            pt = getattr(msg, tp) if tp else msg.stamp  # type: ignore[attr-defined]
            write(topic, encode(msg), t, round(t * 1e9), msg.sender, msg.seq, msg.inc, pt,  # type: ignore[attr-defined]
                  getattr(clock, "events", -1))

        return on

    def end_of_run(self) -> None:
        """Mark the end of the run loop: what follows are the nodes' final safe commands (``node.stop()``)."""
        self.writer.run_end = (self.writer.n, self.clock.now())

    def close(self) -> None:
        self.writer.close()


def tap(hub: InMemoryBus, run_dir: Path, scenario) -> BusTap:
    """The recorder of ``remanip simulate --record run_dir``: ``run_dir/bus.mcap``."""
    from deploy.telemetry.recording import make_run_dir, scenario_to_dict

    make_run_dir(run_dir)
    return BusTap(hub, Path(run_dir) / schema.FILE, "xr4000", scenario_to_dict(scenario))


# ---------------------------------------------------------------- the recorder process of `remanip run`

class ZenohRecorder:
    """Subscribes to ``remanip/<robot>/**`` on ``session``; :meth:`drain` (the writer thread) writes what came."""

    def __init__(self, session, writer: BagWriter) -> None:
        self.writer = writer
        self._queue: list[tuple[str, bytes, int]] = []
        prefix = f"remanip/{writer.robot}/"
        self._cut = len(prefix)
        q, mono = self._queue, time.monotonic_ns

        def on_sample(sample) -> None:  # a Zenoh thread: as little as possible
            q.append((str(sample.key_expr), sample.payload.to_bytes(), mono()))

        self._sub = session.declare_subscriber(prefix + "**", on_sample)

    @property
    def queued(self) -> int:
        """Messages received and not yet written."""
        return len(self._queue)

    def drain(self) -> int:
        """Write what the subscriber queued; returns how many."""
        q = self._queue
        n = len(q)
        if not n:
            return 0
        batch = q[:n]
        del q[:n]
        cut, write = self._cut, self.writer.write
        for key, data, ns in batch:
            topic = key[cut:]
            sender, seq, inc, pt = "?", 0, -1, None
            try:
                d = msgpack.unpackb(data, raw=False)
                if type(d) is dict:
                    s = d.get("sender")
                    sender = s if type(s) is str and s else "?"
                    seq = d["seq"] if type(d.get("seq")) is int else 0
                    inc = d["inc"] if type(d.get("inc")) is int and d["inc"] >= 0 else -1
                    pt = schema.plant_time(topic, d)[0]
            except Exception:  # noqa: BLE001 - not msgpack: recorded as it came, sender unknown
                pass
            write(topic, data, ns / 1e9, ns, sender, seq, inc, pt)
        return n

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - the session went first
            pass
        self.drain()


def recorder_argv(out: Path, scenario_arg: str, seed: int | None, bus_argv: list[str]) -> list[str]:
    """The command line of ``remanip run --record``'s recorder process (``deploy/bag/__main__.py``), joining with
    ``bus_argv`` (``deploy.run.process.BusOptions.argv``)."""
    return [sys.executable, "-m", "deploy.bag", "--out", str(Path(out).resolve()), "--scenario", scenario_arg,
            *(["--seed", str(seed)] if seed is not None else []), *bus_argv]
