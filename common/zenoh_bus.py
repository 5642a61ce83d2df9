"""The Zenoh implementation of :class:`~common.bus.Bus` (docs/design.md, "Bus", "Zenoh deployment").

Key expressions are ``remanip/<robot>/<topic>`` (topic ``plant/joint_state``, ``arm/health``...),
payloads the msgpack maps of :mod:`common.messages`. Receiving goes through the shared
rules of :class:`~common.bus.Bus`: decode and validate, count and drop what is refused,
drop duplicates and reordered messages, fill the slot, call the callbacks. Zenoh calls
the subscriber callbacks on its own threads; one lock per bus serialises delivery, so
the seq bookkeeping and the drop counters never race. An exception in a node's callback
is counted (reason ``"callback"``) and logged, never propagated into Zenoh.

Restarts: a restarted process numbers its messages from 1 again under a new incarnation
(the header's ``inc``), which the shared rule :func:`common.bus.judge` accepts at once
(counted in ``restarts``). A node's liveliness token going away (here) also lets in any
other incarnation of it, even an older one (a host whose real-time clock was set back),
while its own incarnation keeps the seq rule (a cut link that comes back).

Publishers are declared ``express`` (no batching delay). No warm-up put is made: the
first put on a fresh publisher costs about 20 us more than the next ones (1 to 2 us,
measured by the bus bench), which the first tick of a loop absorbs, and a warm-up would
have to publish a message nobody asked for. What does lose messages at start is publishing
before the remote subscription has arrived: :meth:`ZenohBus.wait_for_subscribers`.

Every bus declares the liveliness token ``remanip/<robot>/alive/<node>`` and watches
``remanip/<robot>/alive/*`` (with history, so tokens declared before it are seen):
:meth:`ZenohBus.alive_nodes` and :meth:`ZenohBus.wait_for_nodes` tell which nodes are up.

:meth:`ZenohBus.close` undeclares everything and closes the session. It also runs by
itself at interpreter exit, *before* Python joins its non-daemon threads: zenoh-python
runs callbacks on a non-daemon "pyo3-closure" thread that ends only when the
subscriber is undeclared, so a process that returned from ``main`` with a bus still open
would hang forever at exit (measured with zenoh 1.10). The hook is
``threading._register_atexit`` (what ``concurrent.futures`` uses); plain ``atexit``
runs too late.
A mesh member (a bus that listens) watches the sessions that link to it: every remanip bus holds the token
``remanip/<robot>/zid/<its zid>``, and a session without one after :data:`OUTSIDE_GRACE_S` is an outside client on
the node's own port, counted (``zenoh:outside_links`` in health) and warned about, since with Zenoh's default
transport its link stalls (docs/messages.md, "Joining from outside"). Zenoh 1.10 cannot tell from this side which
transport such a link negotiated (``Transport.is_qos`` is false for a low-latency link too).
Endpoints and profiles: :mod:`common.zenoh_config`.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

from common.bus import Bus
from common.clock import Clock
from common.errors import BusError
from common.messages import MAX_PAYLOAD, Message, encode
from common.zenoh_config import DEFAULT_PORT, mesh_endpoints, zenoh_config

log = logging.getLogger("remanip.zenoh")

ROBOT = "xr4000"  #: default robot name in key expressions


def key_expr(robot: str, topic: str) -> str:
    """The Zenoh key expression of ``topic``: ``remanip/<robot>/<topic>``."""
    return f"remanip/{robot}/{topic}"


def alive_key(robot: str, node: str) -> str:
    """The liveliness token key of ``node``: ``remanip/<robot>/alive/<node>``."""
    return f"remanip/{robot}/alive/{node}"


OUTSIDE_GRACE_S = 3.0  #: [s] a session linked to a listening node without a remanip zid token by then is outside


class Tokens:
    """The names holding a liveliness token ``remanip/<robot>/<kind>/<name>``, kept up to date by a liveliness
    subscriber with history (tokens declared before it are seen); ``on_gone(name)`` runs when one goes away.
    ZenohBus watches ``alive`` with it, deploy.run.process's ready barrier ``ready``."""

    def __init__(self, session: zenoh.Session, robot: str, kind: str,
                 on_gone: Callable[[str], None] | None = None) -> None:
        self._names: set[str] = set()
        self._cv = threading.Condition()
        self._on_gone = on_gone
        self._sub = session.liveliness().declare_subscriber(f"remanip/{robot}/{kind}/*", self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        put = sample.kind == zenoh.SampleKind.PUT
        with self._cv:
            (self._names.add if put else self._names.discard)(name)
            self._cv.notify_all()
        if not put and self._on_gone is not None:
            self._on_gone(name)

    def names(self) -> set[str]:
        with self._cv:
            return set(self._names)

    def wait(self, names: Iterable[str], timeout: float, present: bool = True) -> bool:
        """Wait up to ``timeout`` [s, wall] until all ``names`` hold their token (``present=False``: none does);
        returns whether that holds."""
        want = set(names)
        with self._cv:
            return self._cv.wait_for(lambda: want <= self._names if present else not (want & self._names), timeout)

    def close(self) -> None:
        """Undeclare the subscriber (a callback subscriber left declared would hang the interpreter's exit)."""
        try:
            self._sub.undeclare()
        except zenoh.ZError:  # already gone with the session
            pass


def _close_at_exit(bus: ZenohBus) -> None:
    ref = weakref.ref(bus)

    def close() -> None:
        b = ref()
        if b is not None:
            b.close()

    register = getattr(threading, "_register_atexit", None)
    if register is None:  # pragma: no cover - CPython has had it since 3.9
        import atexit

        atexit.register(close)
    else:
        register(close)


class ZenohBus(Bus):
    """A node's bus over one Zenoh session.

    Configuration, first match wins: ``config`` (used as given); else ``profile`` (a JSON5
    file, None for the built-in loopback peer profile) with ``listen`` / ``connect``
    replacing its endpoints when given; with neither a profile nor endpoints, the node's
    place in the loopback mesh starting at ``port`` (:func:`~common.zenoh_config.mesh_endpoints`).
    ``overrides`` and ``lowlatency`` are passed to :func:`~common.zenoh_config.zenoh_config`.
    Raises :class:`BusError` if the session cannot be opened (a port in use, a bad profile).
    """

    def __init__(self, clock: Clock, node: str, robot: str = ROBOT, config: zenoh.Config | None = None,
                 profile: str | Path | None = None, listen: Iterable[str] | None = None,
                 connect: Iterable[str] | None = None, port: int = DEFAULT_PORT,
                 overrides: dict[str, Any] | None = None, lowlatency: bool = False) -> None:
        super().__init__(clock, node)
        if not node or "/" in node or "*" in node:
            raise BusError(f"node name {node!r} must be non-empty without '/' or '*'")
        self.robot = robot
        if config is None:
            if profile is None and listen is None and connect is None:
                listen, connect = mesh_endpoints(node, port=port)
            config = zenoh_config(profile, listen, connect, overrides, lowlatency)
        try:
            self.session = zenoh.open(config)
        except Exception as e:
            raise BusError(f"{node}: cannot open a zenoh session: {e}") from None
        self._lock = threading.Lock()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[Any] = []
        self._closed = False
        self._alive = Tokens(self.session, robot, "alive", on_gone=self._forget)
        self._token = self.session.liveliness().declare_token(alive_key(robot, node))
        self._zids = Tokens(self.session, robot, "zid")  #: the sessions of remanip processes, by zid
        self._zid_token = self.session.liveliness().declare_token(f"remanip/{robot}/zid/{self.session.info.zid()}")
        self.outside_links = 0  #: sessions that linked to this node directly and are no remanip process
        self._outside_seen: set[str] = set()
        self._transports = None
        if json.loads(config.get_json("listen/endpoints") or "[]"):  # a mesh member: others may link to it
            self._transports = self.session.info.declare_transport_events_listener(self._on_transport)
        _close_at_exit(self)

    # ---- Bus hooks
    def _declare_publisher(self, topic: str) -> None:
        if topic not in self._pubs:
            self._check_open()
            self._pubs[topic] = self.session.declare_publisher(key_expr(self.robot, topic), express=True)

    def _declare_subscriber(self, topic: str) -> None:
        self._check_open()
        lock, on_bytes = self._lock, self._receive_bytes

        def on_sample(sample: zenoh.Sample) -> None:
            data = sample.payload.to_bytes()
            with lock:
                if self._closed:  # closing: no node callback may publish while publishers are undeclared
                    return
                try:
                    on_bytes(topic, data)
                except Exception as e:  # a node callback failed: count it, keep the transport alive
                    self.drop(topic, "callback", f"{type(e).__name__}: {e}")
                    log.debug("callback on %s failed", topic, exc_info=True)

        self._subs.append(self.session.declare_subscriber(key_expr(self.robot, topic), on_sample))

    def _send(self, topic: str, msg: Message) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            self._declare_publisher(topic)
            pub = self._pubs[topic]
        data = encode(msg)
        if len(data) > MAX_PAYLOAD:  # no receiver would take it, and the low-latency transport cannot carry it
            self.drop(topic, "send", f"refused to send {len(data)} bytes (over {MAX_PAYLOAD})")
            return
        try:
            pub.put(data)
        except zenoh.ZError as e:
            if self._closed:
                raise BusError(f"{self.node}: publish on {topic} after close") from None
            self.drop(topic, "send", str(e))

    # ---- outside sessions on a node's own port
    def _on_transport(self, event) -> None:
        if event.kind == zenoh.SampleKind.PUT:
            timer = threading.Timer(OUTSIDE_GRACE_S, self._judge_link, (str(event.transport.zid),))
            timer.daemon = True
            timer.start()

    def _judge_link(self, zid: str) -> None:
        """A session linked to this node: if it holds no remanip zid token, count it and say what it risks."""
        if self._closed or zid in self._zids.names() or zid in self._outside_seen:
            return
        self._outside_seen.add(zid)
        self.outside_links += 1
        log.warning("%s: an outside Zenoh session (zid %s) linked to this node's own port. With Zenoh's default "
                    "transport its link stalls for good at its first congestion (zenoh 1.10: docs/reliability.md, "
                    "\"A default client's link stalled\"); connect it to the run's public endpoint instead "
                    "(docs/messages.md, \"Joining from outside\") [%d so far]", self.node, zid, self.outside_links)

    def link_counts(self) -> dict[str, int]:
        out = super().link_counts()
        if self._transports is not None:
            out["zenoh:outside_links"] = self.outside_links
        return out

    # ---- liveliness
    def _forget(self, name: str) -> None:
        """``name``'s token went away: whatever incarnation it comes back with is accepted at once, even an older
        one (its host's clock set back); its own incarnation keeps the seq rule (a link cut and restored)."""
        with self._lock:
            for key, (inc, seq, t_rx, _gone) in list(self._last.items()):
                if key[1] == name:
                    self._last[key] = (inc, seq, t_rx, True)

    def alive_nodes(self) -> set[str]:
        """Names of the nodes whose liveliness token is currently seen (this node included)."""
        return self._alive.names()

    def wait_for_nodes(self, names: Iterable[str], timeout: float, alive: bool = True) -> bool:
        """Wait up to ``timeout`` [s, wall] until all ``names`` are alive (``alive=False``: all gone).

        Returns whether the condition holds.
        """
        return self._alive.wait(names, timeout, present=alive)

    def wait_for_subscribers(self, topic: str, timeout: float) -> bool:
        """Wait up to ``timeout`` [s, wall] until some session subscribes to ``topic``; returns whether one does.

        Zenoh sends a put only along routes it knows, so what is published before a remote
        subscription has arrived is not delivered; a node that must not lose its first
        messages waits here first.
        """
        self._declare_publisher(topic)
        pub = self._pubs[topic]
        deadline = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.002)
        return True

    # ---- life cycle
    def _check_open(self) -> None:
        if self._closed:
            raise BusError(f"{self.node}: the zenoh bus is closed")

    def close(self) -> None:
        """Undeclare publishers, subscribers and the token, then close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        with self._lock:  # wait out a delivery in flight (its callback may be publishing: "Already borrowed")
            pass
        for entity in [*self._subs, *self._pubs.values(), self._token, self._zid_token,
                       *([self._transports] if self._transports is not None else [])]:
            try:
                entity.undeclare()
            except zenoh.ZError:  # already gone with the session
                pass
        self._alive.close()
        self._zids.close()
        self._subs.clear()
        self._pubs.clear()
        try:
            self.session.close()
        except zenoh.ZError as e:  # pragma: no cover - nothing more to do on the way out
            log.debug("%s: session close: %s", self.node, e)

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
