"""The public endpoint: the running system served to any Zenoh client with Zenoh's default configuration.

Why a gateway, and not the nodes' own ports (docs/reliability.md, "A default client's link stalled"):

- The nodes run Zenoh's low-latency transport (no loss under CPU starvation: docs/performance.md). Zenoh
  negotiates each of low-latency and QoS as the AND of both ends, so a client with Zenoh's defaults (QoS on,
  low-latency off) that connects to a node gets the *universal transport without QoS*.
- In zenoh 1.10 that transport's sending side stops for good at its first congestion (one moment of a loaded
  machine is enough): with a single queue it marks ``Priority::DEFAULT`` congested and, on refill, clears the
  flag of queue index 0, so every later message is dropped at the congestion shortcut
  (io/zenoh-transport/src/common/pipeline.rs; reproduction: docs/repro/zenoh_noqos_stall.py).
- A low-latency node also writes each message to every linked socket itself: an outside client on a node's port
  is on the 1 kHz loop's path.

So every run starts a gateway (:func:`serve_gateway`): one session on the mesh with the run's transport, like any
remanip joiner, and one *public* session with Zenoh's defaults (QoS on, low-latency off: what a default client
negotiates to, a transport that recovers from congestion) listening on the public endpoint, in router mode (any
number of clients), shared memory off (the scans lost in it: common/zenoh_config.py). For every topic of
:mod:`common.topics` (data and health) the public session has a publisher; while some public subscriber matches
it, a mesh subscriber forwards each sample unchanged (same key, same msgpack bytes). With no outside subscriber
the gateway subscribes to nothing on the mesh, so it costs the nodes nothing. It is read-only: what a public
client publishes reaches no node.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Iterable, Mapping
from typing import Any

import zenoh

from common.errors import BusError
from common.topics import HEALTH, TABLE
from common.zenoh_bus import key_expr

NAME = "gateway"  #: its process, log and liveliness name

#: what the public session sets beyond Zenoh's defaults; the transport (QoS on, low-latency off) stays Zenoh's own
PUBLIC: dict[str, Any] = {
    "mode": "router",
    "scouting/multicast/enabled": False,
    "transport/shared_memory/enabled": False,
    "listen/exit_on_failure": True,
}


def public_keys() -> tuple[str, ...]:
    """Every topic the gateway serves, after ``remanip/<robot>/``: the data topics, then each process's health."""
    return tuple(t.key for t in (*TABLE, *HEALTH))


def public_config(listen: Iterable[str], tls: Mapping[str, str] | None = None) -> zenoh.Config:
    """The public session's config: Zenoh's defaults, :data:`PUBLIC`, the ``listen`` endpoints and, for the
    secured profiles, ``tls`` (``transport/link/tls/<key>`` values: certificate, key, CA, mutual TLS)."""
    cfg = zenoh.Config()
    items: dict[str, Any] = {**PUBLIC, "listen/endpoints": list(listen), "connect/endpoints": []}
    for k, v in (tls or {}).items():
        items[f"transport/link/tls/{k}"] = v
    for key, value in items.items():
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as e:
            raise BusError(f"gateway: public config {key} = {value!r}: {e}") from None
    return cfg


class Relay:
    """Forwards ``keys`` from the ``mesh`` session to the ``public`` one while a public subscriber wants them.

    ``forwarded[key]`` counts the samples passed on; ``active()`` names the keys subscribed on the mesh now."""

    def __init__(self, mesh: zenoh.Session, public: zenoh.Session, robot: str, keys: Iterable[str]) -> None:
        self._mesh = mesh
        self._lock = threading.Lock()
        self._subs: dict[str, Any] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._listeners: list[Any] = []
        self.forwarded: dict[str, int] = {}
        self.robot = robot
        for key in keys:
            pub = public.declare_publisher(key_expr(robot, key), express=True,
                                           congestion_control=zenoh.CongestionControl.DROP)
            self._pubs[key] = pub
            self.forwarded[key] = 0
            self._listeners.append(pub.declare_matching_listener(
                lambda status, k=key: self._matching(k, status.matching)))
            self._matching(key, pub.matching_status.matching)

    def _matching(self, key: str, matching: bool) -> None:
        with self._lock:
            if matching and key not in self._subs:
                pub, counts = self._pubs[key], self.forwarded

                def forward(sample: zenoh.Sample, pub=pub, key=key) -> None:
                    pub.put(sample.payload, encoding=sample.encoding)
                    counts[key] += 1

                self._subs[key] = self._mesh.declare_subscriber(key_expr(self.robot, key), forward)
            elif not matching and key in self._subs:
                self._subs.pop(key).undeclare()

    def active(self) -> list[str]:
        with self._lock:
            return sorted(self._subs)

    def close(self) -> None:
        with self._lock:
            for sub in self._subs.values():
                sub.undeclare()
            self._subs.clear()
        for listener in self._listeners:
            listener.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()


def serve_gateway(bus_opts, public: list[str], tls: Mapping[str, str] | None = None, parent_pid: int | None = None,
                  rt_priority: int | None = None, duration: float | None = None) -> int:
    """The gateway process: join the mesh with ``bus_opts`` (:class:`deploy.run.process.BusOptions`), serve
    ``public`` until a signal (or ``duration`` [s]); returns 0. A status line every 10 s names what it forwards."""
    from common.clock import WallClock
    from deploy.run.process import Stopper, die_with_parent, say

    stopper = Stopper(NAME).install()
    if parent_pid is not None:
        die_with_parent(parent_pid)
    if rt_priority is not None:  # before any session opens, so that every Zenoh thread inherits it
        from rt_arm.realtime import set_fifo

        notice = set_fifo(rt_priority)
        if notice:
            say(NAME, notice)
    bus = bus_opts.open(WallClock(), NAME)
    try:
        pub_session = zenoh.open(public_config(public, tls))
    except Exception as e:
        bus.close()
        raise BusError(f"{NAME}: cannot open the public session on {public}: {e}") from None
    relay = Relay(bus.session, pub_session, bus_opts.robot, public_keys())
    say(NAME, f"serving {len(relay.forwarded)} topics of remanip/{bus_opts.robot}/** on {', '.join(public)} "
        f"(Zenoh's default transport; pid {os.getpid()})")
    end = None if duration is None else time.monotonic() + duration
    last, total = time.monotonic(), 0
    try:
        while not stopper.event.is_set() and (end is None or time.monotonic() < end):
            time.sleep(0.1)
            if time.monotonic() - last >= 10.0:
                n = sum(relay.forwarded.values())
                active = relay.active()
                if active or n != total:
                    say(NAME, f"forwarding {len(active)} topics to outside subscribers, {n - total} messages "
                        f"in the last {time.monotonic() - last:.0f} s")
                last, total = time.monotonic(), n
        say(NAME, f"stopped by {stopper.signal}" if stopper.signal else "stopped")
    finally:
        relay.close()
        pub_session.close()
        bus.close()
        stopper.restore()
    return 0


def tls_settings(certs, name: str = "router") -> dict[str, Any]:
    """The public endpoint's TLS in a secured profile: the certificate and key ``name`` (its host's router's), the
    CA of ``certs`` (the directory of ``remanip run --secure DIR``), mutual TLS (a client presents a certificate
    of that CA)."""
    from pathlib import Path

    d = Path(certs).resolve()
    files = {"root_ca_certificate": d / "ca.pem", "listen_certificate": d / f"{name}.pem",
             "listen_private_key": d / f"{name}.key"}
    missing = [str(f) for f in files.values() if not f.is_file()]
    if missing:
        raise BusError(f"{d}: no {', '.join(missing)} (make them with python -m deploy.run.secure {d})")
    return {**{k: str(v) for k, v in files.items()}, "enable_mtls": True}
