"""The bus: publish, latest-value slots and callbacks, on topics of ``common.messages``.

Nodes cannot tell which implementation they have (docs/style.md, habit 5):

- :class:`InMemoryBus`: one process, virtual or wall clock, deterministic; optional
  emulated link delay, jitter and loss from a seeded generator (:class:`Link`). It hands
  message objects over without serialising them (``codec=True`` round-trips every
  message through the msgpack codec instead, to exercise the wire path).
- ``common.zenoh_bus.ZenohBus``: Eclipse Zenoh between processes and hosts.

Both apply the same receive rules in :meth:`Bus._deliver` (:func:`judge`): per (topic, sender),
a message of the same incarnation (``inc``, the sending bus's, :func:`new_incarnation`) numbered
at or below the last accepted one (``seq``: duplicates, reordering) is dropped and counted, so is
one of an older incarnation (a late copy from a process gone since); one of a newer incarnation
(a restarted sender) is accepted at once and counted in ``restarts``. A seq that jumps
ahead counts the skipped numbers as ``missed`` (messages this receiver never saw: lost on
the way, or reordered and then dropped); with the publishers' own counts (``sent``) these
are the loss figures every node's health carries (:meth:`Bus.link_counts`).
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from common.clock import Clock, VirtualClock
from common.errors import BusError, MessageError
from common.messages import Message, decoder, encode, message_type

log = logging.getLogger("remanip.bus")

#: the reasons a valid message is dropped by the stream rules (:func:`judge`), after the decoder's
STREAM_DROPS = ("duplicate", "reordered", "old_incarnation")
#: [s] an incarnation of a sender silent this long no longer holds off an older one (it was no real process: a forged
#: or corrupted ``inc`` from the future would otherwise silence the real sender for good)
INCARNATION_TIMEOUT_S = 5.0

_inc_lock = threading.Lock()
_inc_last = 0


def new_incarnation() -> int:
    """A new incarnation id: microseconds since the epoch (the host's real-time clock), strictly increasing within
    the process. A process's bus takes one when it is made, so a restarted process has a larger one than its
    predecessor, as long as the real-time clock was not set back by more than the restart took (then the
    liveliness token's loss lets the new one in, or :data:`INCARNATION_TIMEOUT_S`, :func:`judge`)."""
    global _inc_last
    with _inc_lock:
        _inc_last = max(time.time_ns() // 1000, _inc_last + 1)
        return _inc_last


def judge(inc: int, seq: int, last_inc: int, last_seq: int, silence: float, gone: bool = False) -> str:
    """What a message ``(inc, seq)`` is, after the last accepted ``(last_inc, last_seq)`` of its (topic, sender):

    - the same incarnation: ``"next"`` if ``seq > last_seq`` (accepted; the numbers between are missed), else
      ``"duplicate"`` (``seq == last_seq``) or ``"reordered"`` (``seq < last_seq``), dropped;
    - a newer incarnation (``inc > last_inc``): ``"restart"``, accepted at once whatever its seq;
    - an older one: ``"old_incarnation"`` (a late copy), dropped; unless the sender's token went away (``gone``)
      or its last incarnation has been silent ``INCARNATION_TIMEOUT_S`` (``silence`` [s], the receiver's time
      since it accepted that sender's last message): then ``"restart"`` (a host whose clock was set back, or a
      forged incarnation from the future).

    Stamps play no part: a late copy keeps its incarnation and its seq however late it comes, on any host.
    """
    if inc == last_inc:
        if seq > last_seq:
            return "next"
        return "duplicate" if seq == last_seq else "reordered"
    if inc > last_inc or gone or silence >= INCARNATION_TIMEOUT_S:
        return "restart"
    return "old_incarnation"


class Slot:
    """Latest value of a topic: ``value`` (None until the first message), ``t_rx`` [s] on the
    receiver's clock, ``count`` of accepted messages, ``restarts``: of them, those from a sender recognised as
    restarted (:func:`judge`'s ``"restart"``: a new incarnation of a sender already heard)."""

    __slots__ = ("topic", "value", "t_rx", "count", "restarts")

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.value: Message | None = None
        self.t_rx = float("-inf")
        self.count = 0
        self.restarts = 0

    def age(self, now: float) -> float:
        """Seconds since the last accepted message (inf if none)."""
        return now - self.t_rx


class Publisher:
    """Stamps and numbers messages of one topic, then hands them to the bus."""

    __slots__ = ("topic", "_bus", "_sender", "_inc", "seq", "_now", "_send")

    def __init__(self, bus: "Bus", topic: str, sender: str) -> None:
        self.topic = topic
        self._bus = bus
        self._sender = sender
        self._inc = bus.inc
        self.seq = 0
        self._now = bus.clock.now  # bound once: put runs 1000 times a second
        self._send = bus._send

    def put(self, msg: Message) -> Message:
        """Fill the header (seq, stamp = clock now, sender, incarnation) and publish; returns ``msg``."""
        self.seq = seq = self.seq + 1
        msg.seq = seq  # type: ignore[attr-defined]
        msg.stamp = self._now()  # type: ignore[attr-defined]
        msg.sender = self._sender  # type: ignore[attr-defined]
        msg.inc = self._inc  # type: ignore[attr-defined]
        self._send(self.topic, msg)
        return msg


class Bus:
    """Interface and shared receive logic. ``drops`` counts refused messages by (topic, reason)."""

    def __init__(self, clock: Clock, node: str = "") -> None:
        self.clock = clock
        self.node = node
        self.inc = new_incarnation()  #: this bus's incarnation, in the header of all it publishes
        self.drops: Counter[tuple[str, str]] = Counter()
        self.missed: Counter[str] = Counter()  #: per topic: seq numbers skipped by the senders' streams
        self.received: Counter[str] = Counter()  #: per topic: messages accepted
        self._publishers: list[Publisher] = []
        self._slots: dict[str, Slot] = {}
        self._callbacks: dict[str, list[Callable[[Message], None]]] = {}
        self._decoders: dict[str, Callable[[bytes], Message]] = {}  #: topic -> messages.decoder of its type
        #: (topic, sender) -> (incarnation, seq, time accepted on this receiver's clock, token gone) of its last
        #: accepted message
        self._last: dict[tuple[str, str], tuple[int, int, float, bool]] = {}
        self.restarts: Counter[str] = Counter()  #: per topic: senders recognised as restarted (a new incarnation)
        self._warned: dict[tuple[str, str], float] = {}
        self.warn_interval = 5.0  #: [s] at most one warning per (topic, reason) in this interval

    # ---- interface used by nodes
    def publisher(self, topic: str) -> Publisher:
        """A publisher for ``topic`` (the topic must be known to ``common.messages``)."""
        message_type(topic)
        self._declare_publisher(topic)
        pub = Publisher(self, topic, self.node)
        self._publishers.append(pub)
        return pub

    def latest(self, topic: str) -> Slot:
        """The latest-value slot of ``topic`` (one per topic per bus)."""
        if topic not in self._slots:
            message_type(topic)
            self._slots[topic] = Slot(topic)
            self._declare_subscriber(topic)
        return self._slots[topic]

    def subscribe(self, topic: str, callback: Callable[[Message], None]) -> None:
        """Call ``callback(msg)`` for every accepted message (on a transport thread for Zenoh: keep it short)."""
        message_type(topic)
        first = topic not in self._callbacks and topic not in self._slots
        self._callbacks.setdefault(topic, []).append(callback)
        if first:
            self._declare_subscriber(topic)

    def close(self) -> None:
        """Release transport resources."""

    def drop_counts(self) -> dict[str, int]:
        """Drops as ``{"<topic>:<reason>": n}`` (for health)."""
        return {f"{t}:{r}": n for (t, r), n in self.drops.items()}

    def link_counts(self) -> dict[str, int]:
        """Loss figures for health: ``"<topic>:sent"`` (published here), ``"<topic>:received"`` (accepted here),
        ``"<topic>:missed"`` (seq numbers this receiver never saw, summed over senders) and ``"<topic>:restarts"``
        (senders heard with a new incarnation). Loss ratio: missed over the sender's sent; a stream that stopped
        altogether shows as received falling behind sent."""
        out: dict[str, int] = {}
        for p in self._publishers:
            key = f"{p.topic}:sent"
            out[key] = out.get(key, 0) + p.seq
        out.update({f"{t}:received": n for t, n in self.received.items()})
        out.update({f"{t}:missed": n for t, n in self.missed.items()})
        out.update({f"{t}:restarts": n for t, n in self.restarts.items()})
        return out

    # ---- implementation hooks
    def _declare_publisher(self, topic: str) -> None:
        pass

    def _declare_subscriber(self, topic: str) -> None:
        pass

    def _send(self, topic: str, msg: Message) -> None:  # pragma: no cover - interface
        raise BusError(f"{type(self).__name__} cannot send")

    # ---- shared receive path
    def drop(self, topic: str, reason: str, detail: str = "") -> None:
        """Count a refused message and warn, rate-limited per (topic, reason)."""
        key = (topic, reason)
        self.drops[key] += 1
        now = self.clock.now()
        if now - self._warned.get(key, float("-inf")) >= self.warn_interval:
            self._warned[key] = now
            log.warning("%s: dropped message on %s (%s) %s [%d so far]", self.node or "bus", topic, reason,
                        detail, self.drops[key])

    def _receive_bytes(self, topic: str, data: bytes) -> None:
        """Decode, validate and deliver wire bytes; invalid input is counted, never raised."""
        dec = self._decoders.get(topic)
        if dec is None:
            dec = self._decoders[topic] = decoder(message_type(topic))
        try:
            msg = dec(data)
        except MessageError as e:
            self.drop(topic, e.reason, e.detail)
            return
        self._deliver(topic, msg)

    def _deliver(self, topic: str, msg: Message) -> None:
        key = (topic, msg.sender)  # type: ignore[attr-defined]
        last = self._last
        prev = last.get(key)
        inc, seq, now = msg.inc, msg.seq, self.clock.now()  # type: ignore[attr-defined]
        restart = False
        if prev is not None and (seq != prev[1] + 1 or inc != prev[0]):  # not the next one: judge it
            last_inc, last_seq, last_rx, gone = prev
            verdict = judge(inc, seq, last_inc, last_seq, now - last_rx, gone)
            if verdict == "next":
                self.missed[topic] += seq - last_seq - 1
            elif verdict == "restart":
                self.restarts[topic] += 1
                restart = True
            else:
                self.drop(topic, verdict, f"inc {inc} seq {seq} after inc {last_inc} seq {last_seq}")
                return
        last[key] = (inc, seq, now, False)
        self.received[topic] += 1
        slot = self._slots.get(topic)
        if slot is not None:
            slot.value = msg
            slot.t_rx = now
            slot.count += 1
            if restart:
                slot.restarts += 1
        cbs = self._callbacks.get(topic)
        if cbs:
            for cb in cbs:
                cb(msg)


@dataclass(frozen=True)
class Link:
    """Emulated link for the in-memory bus: delay [s], uniform jitter [s] in [0, jitter], loss probability."""

    delay: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.delay < 0 or self.jitter < 0 or not 0 <= self.loss < 1:
            raise BusError(f"bad link emulation {self}: need delay, jitter >= 0 and 0 <= loss < 1")

    @property
    def ideal(self) -> bool:
        return self.delay == 0 and self.jitter == 0 and self.loss == 0


class InMemoryBus(Bus):
    """All nodes of one process share one InMemoryBus; each node gets a :meth:`view` with its own name.

    With an ideal link, delivery is synchronous inside ``put``. Otherwise delivery is an
    event on the (virtual) clock at ``now + delay + U(0, jitter)``, lost with probability ``loss``.
    ``link``, ``links`` and ``codec`` are fixed at construction (the route is chosen once).
    """

    def __init__(self, clock: Clock, link: Link | None = None, codec: bool = False,
                 links: dict[str, Link] | None = None) -> None:
        super().__init__(clock, node="")
        self.link = link or Link()
        self.links = links or {}  #: per-topic overrides of ``link``
        self.codec = codec
        self._rng = random.Random(self.link.seed)
        self._views: list[_View] = []
        self._receivers: dict[str, list[_View]] = {}  #: topic -> views subscribed to it (rebuilt on subscribe)
        self.sent: Counter[str] = Counter()
        self.lost: Counter[str] = Counter()
        #: ideal links everywhere and no codec: put() hands the message object straight to the receivers
        self._direct = self.link.ideal and not any(not lk.ideal for lk in self.links.values()) and not codec

    def view(self, node: str) -> "Bus":
        """The bus as seen by ``node``: publishers stamped with its name, its own slots."""
        v = _View(self, node)
        self._views.append(v)
        return v

    def _route(self, topic: str, msg: Message) -> None:
        self.sent[topic] += 1
        if self._direct:  # the in-process run's hot path: one call per receiver, nothing else
            views = self._receivers.get(topic)
            if views is None:
                views = self._receivers[topic] = [v for v in self._views if v.wants(topic)]
            for v in views:
                v._deliver(topic, msg)
            return
        link = self.links.get(topic, self.link) if self.links else self.link
        if link.ideal:
            self._fanout(topic, msg)
            return
        if link.loss and self._rng.random() < link.loss:
            self.lost[topic] += 1
            return
        if not isinstance(self.clock, VirtualClock):
            raise BusError("link emulation needs a VirtualClock")
        t = self.clock.now() + link.delay + (self._rng.random() * link.jitter if link.jitter else 0.0)
        self.clock.call_at(t, lambda: self._fanout(topic, msg))

    def _fanout(self, topic: str, msg: Message) -> None:
        views = self._receivers.get(topic)
        if views is None:
            views = self._receivers[topic] = [v for v in self._views if v.wants(topic)]
        if self.codec:
            data = encode(msg)
            for v in views:
                v._receive_bytes(topic, data)
            return
        for v in views:
            v._deliver(topic, msg)

    def _send(self, topic: str, msg: Message) -> None:
        self._route(topic, msg)


class _View(Bus):
    """One node's handle on an :class:`InMemoryBus`."""

    def __init__(self, hub: InMemoryBus, node: str) -> None:
        super().__init__(hub.clock, node)
        self._hub = hub
        self._send = hub._route  # type: ignore[method-assign]  # publishers call the hub directly

    def wants(self, topic: str) -> bool:
        return topic in self._slots or topic in self._callbacks

    def _declare_subscriber(self, topic: str) -> None:
        self._hub._receivers.pop(topic, None)  # the hub rebuilds this topic's receiver list on the next message

    def _send(self, topic: str, msg: Message) -> None:
        self._hub._route(topic, msg)
