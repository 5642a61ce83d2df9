"""The bus: publish, latest-value slots and callbacks, on topics of ``common.messages``.

Nodes cannot tell which implementation they have (STYLE.md, habit 5):

- :class:`InMemoryBus`: one process, virtual or wall clock, deterministic; optional
  emulated link delay, jitter and loss from a seeded generator (:class:`Link`). It hands
  message objects over without serialising them (``codec=True`` round-trips every
  message through the msgpack codec instead, to exercise the wire path).
- ``common.zenoh_bus.ZenohBus``: Eclipse Zenoh between processes and hosts.

Both apply the same receive rules in :meth:`Bus._deliver`: a message older than or equal
to the last one from the same sender (``seq``, duplicates, reordering) is dropped and
counted, unless it comes from a restarted sender (:func:`restarted`: numbered afresh after a
silence, with a newer stamp), which is accepted and counted in ``restarts``. A seq that jumps
ahead counts the skipped numbers as ``missed`` (messages this receiver never saw: lost on
the way, or reordered and then dropped); with the publishers' own counts (``sent``) these
are the loss figures every node's health carries (:meth:`Bus.link_counts`).
"""

from __future__ import annotations

import logging
import random
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from common.clock import Clock, VirtualClock
from common.errors import BusError, MessageError
from common.messages import Message, decoder, encode, message_type

log = logging.getLogger("remanip.bus")

#: a seq this far below the last one from a sender, stamped no earlier, means that sender restarted
RESTART_WINDOW = 1000
#: [s] a sender silent this long that resumes with a lower seq and a newer stamp is a restarted process
RESTART_GAP_S = 0.25
#: [s] a sender silent this long that resumes with a lower seq is a new process whatever its stamps (a rebooted
#: host: a new clock)
REBOOT_GAP_S = 5.0


def restarted(seq: int, last_seq: int, stamp: float, last_stamp: float, silence: float) -> bool:
    """Whether a message numbered ``seq`` <= ``last_seq`` comes from a new process of its sender, not from the past.

    restarted = (silence >= RESTART_GAP_S and stamp > last_stamp)
                or (last_seq - seq >= RESTART_WINDOW and stamp >= last_stamp)
                or silence >= REBOOT_GAP_S

    ``silence`` [s] is the receiver's time since it accepted that sender's last message. A restart takes far longer
    than RESTART_GAP_S, and a restarted process on the same host stamps with the same monotonic clock, so its stamps
    are newer; a duplicate or a late copy carries the stamp it was sent with, no newer than the last accepted one,
    however late it arrives.
    """
    if silence >= REBOOT_GAP_S:
        return True
    if silence >= RESTART_GAP_S and stamp > last_stamp:
        return True
    return last_seq - seq >= RESTART_WINDOW and stamp >= last_stamp


class Slot:
    """Latest value of a topic: ``value`` (None until the first message), ``t_rx`` [s] on the
    receiver's clock, ``count`` of accepted messages."""

    __slots__ = ("topic", "value", "t_rx", "count")

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.value: Message | None = None
        self.t_rx = float("-inf")
        self.count = 0

    def age(self, now: float) -> float:
        """Seconds since the last accepted message (inf if none)."""
        return now - self.t_rx


class Publisher:
    """Stamps and numbers messages of one topic, then hands them to the bus."""

    __slots__ = ("topic", "_bus", "_sender", "seq", "_now", "_send")

    def __init__(self, bus: "Bus", topic: str, sender: str) -> None:
        self.topic = topic
        self._bus = bus
        self._sender = sender
        self.seq = 0
        self._now = bus.clock.now  # bound once: put runs 1000 times a second
        self._send = bus._send

    def put(self, msg: Message) -> Message:
        """Fill the header (seq, stamp = clock now, sender) and publish; returns ``msg``."""
        self.seq = seq = self.seq + 1
        msg.seq = seq  # type: ignore[attr-defined]
        msg.stamp = self._now()  # type: ignore[attr-defined]
        msg.sender = self._sender  # type: ignore[attr-defined]
        self._send(self.topic, msg)
        return msg


class Bus:
    """Interface and shared receive logic. ``drops`` counts refused messages by (topic, reason)."""

    def __init__(self, clock: Clock, node: str = "") -> None:
        self.clock = clock
        self.node = node
        self.drops: Counter[tuple[str, str]] = Counter()
        self.missed: Counter[str] = Counter()  #: per topic: seq numbers skipped by the senders' streams
        self.received: Counter[str] = Counter()  #: per topic: messages accepted
        self._publishers: list[Publisher] = []
        self._slots: dict[str, Slot] = {}
        self._callbacks: dict[str, list[Callable[[Message], None]]] = {}
        self._decoders: dict[str, Callable[[bytes], Message]] = {}  #: topic -> messages.decoder of its type
        #: (topic, sender) -> (seq, sender's stamp, time accepted on this receiver's clock) of its last accepted message
        self._last: dict[tuple[str, str], tuple[int, float, float]] = {}
        self.restarts: Counter[str] = Counter()  #: per topic: senders recognised as restarted (lower seq)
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
        """Loss figures for health: ``"<topic>:sent"`` (published here), ``"<topic>:received"`` (accepted here)
        and ``"<topic>:missed"`` (seq numbers this receiver never saw, summed over senders). Loss ratio: missed
        over the sender's sent; a stream that stopped altogether shows as received falling behind sent."""
        out: dict[str, int] = {}
        for p in self._publishers:
            key = f"{p.topic}:sent"
            out[key] = out.get(key, 0) + p.seq
        out.update({f"{t}:received": n for t, n in self.received.items()})
        out.update({f"{t}:missed": n for t, n in self.missed.items()})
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
        seq, stamp, now = msg.seq, msg.stamp, self.clock.now()  # type: ignore[attr-defined]
        if prev is not None and seq != prev[0] + 1:  # not the next one: old (dropped), restarted, or after a gap
            last_seq, last_stamp, last_rx = prev
            if seq > last_seq:
                self.missed[topic] += seq - last_seq - 1
            elif restarted(seq, last_seq, stamp, last_stamp, now - last_rx):
                self.restarts[topic] += 1
            else:
                self.drop(topic, "duplicate" if seq == last_seq else "reordered", f"seq {seq} after {last_seq}")
                return
        last[key] = (seq, stamp, now)
        self.received[topic] += 1
        slot = self._slots.get(topic)
        if slot is not None:
            slot.value = msg
            slot.t_rx = now
            slot.count += 1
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
