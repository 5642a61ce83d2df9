"""Zenoh session configuration: JSON5 profiles plus per-node endpoint overrides.

The default deployment (docs/design.md, "Zenoh deployment") is a **loopback mesh of peers**:

- every process is a Zenoh peer, multicast scouting is off, nothing listens beyond 127.0.0.1;
- each known node owns one port, ``port + k`` for the k-th name of :data:`MESH_NODES`
  (plant, arm, base, telemetry from :data:`DEFAULT_PORT` on, by default) and listens on it; each pair of
  members is linked by **one dial**, the later member's: node k connects to the ports of nodes 0 .. k-1
  (the plant dials nobody, the telemetry bridge dials the three control nodes);
- a process that is not in the mesh (a monitor, a fault injector, a test) listens on
  nothing and connects to every mesh port.

Why a mesh rather than one hub that everyone connects to: Zenoh peers do not forward
between other peers, so a hub would need gossip to introduce the others to each other,
and a process that restarts while the hub is down finds nobody (measured: a restarted
peer stayed alone until the hub came back). In the mesh every pair has its own link, so
whichever process restarts, the pair's dialler retries it (Zenoh re-dials a configured endpoint of a
transport that closes; connect retry starts at 100 ms, backs off to 1 s) and the system heals in about
a second whatever the start or restart order. A node's port being taken is a clear error at open time
(two plants started by mistake), not a silent split. Gossip stays on (single hop), but a session of
this profile does not *autoconnect* to the peers it learns of: that would dial the pair a second time
(below). A process outside the mesh connects to every member itself; one joining with Zenoh's defaults
(:data:`JOINER`) still autoconnects to the others.

Why one dial per pair (docs/reliability.md, finding 20): the low-latency transport carries one link,
so when both members dial each other one dial wins and the other is refused ("Received a close message
in response to an OpenSyn"), and the loser re-dials every second for as long as the link lives. A
refused re-dial that meets the link's own close and reopen (a peer stopped for about the lease) left
one direction of the pair dead for good, with both liveliness tokens still seen: reproduced with
``docs/repro/zenoh_lease_stall.py``. With one dial per pair nothing is refused and nothing re-dials a
live link. Gossip's autoconnect would dial a learnt peer again (after a stop on the lease the plant
re-dialled the base and the telemetry bridge that dial it): it is off.

The lease is 3 s (keep-alive every 0.75 s): a process that dies without closing its
socket (SIGKILL closes it; a frozen or unplugged one does not) is declared gone, and its
liveliness token dropped, within 3 s; a stall of a few hundred ms does not cut the link.

The mesh profile uses Zenoh's **low-latency** unicast transport (no batching, no QoS
priorities; :data:`LOWLATENCY`), chosen by measurement (docs/performance.md, "Tuning"): with
the default transport, a 1 kHz publisher whose transmit thread is starved (a loaded machine)
fills the two-batch queue and, after waiting 1 ms inside ``put``, drops: 26 of 28 soaks lost
joint states and torques (up to 19 % of the joint states), and the plant stalled in ``put``; in
the low-latency transport the caller writes the socket itself, and 10 of 10 soaks lost nothing.
``lowlatency=True`` applies the same keys to any profile (the two-host one, where they are off unless
asked for). Measured with ``python -m deploy.bench.bench_bus`` on the
shared 2-core VM, over four runs: the median two-process round trip of raw Zenoh bytes
drops by 13 to 34 %, that of the full ZenohBus path (codec and validation on both sides
included) by 7 to 20 %; p99 is usually lower too. Caveats (zenoh 1.10): a link between a
low-latency and a normal peer opens, but as a normal transport without QoS, so use the
setting on every process; and ``session.info.transports()`` / ``links()`` panic in this
mode (remanip never calls them). On in the mesh profile and in the secured profile's templates
(``deploy/run/zenoh/secure/``: through its router the queued transport lost 2 to 4 % of the plant's streams to
late joiners, docs/reliability.md); off in the two-host profile's files unless ``--lowlatency``.

**An outside session must use the same transport** (:data:`JOINER`: low-latency on, QoS off). One with
Zenoh's defaults (QoS on) still connects, but its links to the mesh are negotiated down to the universal
transport *without* QoS, and in zenoh 1.10.2 the sending side of such a link stops for good within 0 to 4 s
of the first message (silently: the publisher still reports a match): measured, 4 to 7 of 8 late joins
stalled, with remanip or with a raw zenoh publisher alike (``python -m deploy.bench.bench_join_raw``), while
low-latency at both ends stalled in 0 of 8, and QoS on at both ends (the two-host profile's
default) in 0 of 8. docs/reliability.md, "A late joiner got nothing".

**No shared memory**, in every profile (built-in and files): Zenoh's default puts a payload of 3072 bytes or more
into shared memory on a link between two processes of one host, and its receive path drops such a message silently
when the buffer is no longer valid as it is mapped (eclipse-zenoh/zenoh#2628). The scan (3.3 kB) is the only
remanip message that large, and the only one late joiners still lost (about half of a window's scans, every other
topic whole, in 2 of 48 joins of the router profiles): docs/reliability.md, "A late joiner got nothing". Shared
memory needs both ends, so with it off at every process no link of the system uses it, whatever an outside session
sets.

``deploy/run/zenoh/peer.json5`` is this default profile written out as a file (the plant's
view of the mesh); ``tests/common/test_zenoh_bus.py`` checks they agree.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from common.errors import BusError
from common.topics import NODES, TELEMETRY

DEFAULT_PORT = 7447  #: [-] TCP port of the first mesh node; node k listens on DEFAULT_PORT + k
LOOPBACK = "127.0.0.1"
#: the nodes of the default mesh, in port order
MESH_NODES: tuple[str, ...] = (*NODES, TELEMETRY)  # (common.topics)

#: the default profile (the same settings as deploy/run/zenoh/peer.json5, minus the endpoints)
LOOPBACK_PEER: dict[str, Any] = {
    "mode": "peer",
    "scouting/multicast/enabled": False,
    "scouting/gossip/enabled": True,
    "scouting/gossip/multihop": False,
    "scouting/gossip/autoconnect": {"router": [], "peer": []},  # dial only the configured endpoints (finding 20)
    "connect/retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2},
    "connect/exit_on_failure": False,
    "listen/exit_on_failure": True,
    "transport/link/tx/lease": 3000,
    "transport/link/tx/keep_alive": 4,
    "transport/unicast/lowlatency": True,  # no loss under CPU starvation (docs/performance.md)
    "transport/unicast/qos/enabled": False,  # (the low-latency transport has no QoS)
    "transport/shared_memory/enabled": False,  # late joiners lost scans in it (module docstring)
}

LOWLATENCY: dict[str, Any] = {
    "transport/unicast/lowlatency": True,
    "transport/unicast/qos/enabled": False,
}
#: what an outside session joining the mesh sets: the mesh's transport (docs/messages.md, "Joining from outside");
#: without it the session's links are universal without QoS, which stall in zenoh 1.10 (module docstring)
JOINER: dict[str, Any] = dict(LOWLATENCY)
#: Zenoh's own default, the queued transport (batching, QoS priorities): as overrides, for comparisons
QUEUED: dict[str, Any] = {
    "transport/unicast/lowlatency": False,
    "transport/unicast/qos/enabled": True,
}


def tcp(host: str, port: int) -> str:
    """A Zenoh TCP locator ``tcp/<host>:<port>``."""
    if not 0 < port < 65536:
        raise BusError(f"port {port} is not a TCP port (1..65535)")
    return f"tcp/{host}:{port}"


def mesh_endpoints(node: str, nodes: Sequence[str] = MESH_NODES, port: int = DEFAULT_PORT,
                   host: str = LOOPBACK) -> tuple[list[str], list[str]]:
    """``(listen, connect)`` endpoints of ``node`` in the mesh of ``nodes`` starting at ``port``.

    A member listens on ``port + index`` and connects to the members before it (one dial per pair, the later
    member's: module docstring); a non-member listens on nothing and connects to every member.
    """
    if len(set(nodes)) != len(nodes):
        raise BusError(f"mesh node names must be unique, got {list(nodes)}")
    ports = {n: port + k for k, n in enumerate(nodes)}
    listen = [tcp(host, ports[node])] if node in ports else []
    before = list(nodes).index(node) if node in ports else len(nodes)
    connect = [tcp(host, ports[n]) for n in nodes[:before]]
    return listen, connect


def _insert(cfg: zenoh.Config, key: str, value: Any, source: str) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except Exception as e:  # zenoh raises ZError with the parser's message
        raise BusError(f"{source}: cannot set zenoh config {key} = {value!r}: {e}") from None


def zenoh_config(profile: str | Path | None = None, listen: Iterable[str] | None = None,
                 connect: Iterable[str] | None = None, overrides: Mapping[str, Any] | None = None,
                 lowlatency: bool = False) -> zenoh.Config:
    """Build a ``zenoh.Config`` from a JSON5 ``profile`` file (None: :data:`LOOPBACK_PEER`).

    ``listen`` / ``connect`` replace the profile's endpoint lists when given; ``overrides``
    maps config paths (``"transport/link/tx/lease"``) to JSON-able values; ``lowlatency``
    applies :data:`LOWLATENCY`. Raises :class:`BusError` naming the file or key at fault.
    """
    if profile is None:
        cfg = zenoh.Config()
        source = "default loopback profile"
        for key, value in LOOPBACK_PEER.items():
            _insert(cfg, key, value, source)
    else:
        path = Path(profile)
        source = str(path)
        if not path.is_file():
            raise BusError(f"zenoh profile {path} does not exist")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as e:
            raise BusError(f"zenoh profile {path} is invalid: {e}") from None
    if listen is not None:
        _insert(cfg, "listen/endpoints", list(listen), source)
    if connect is not None:
        _insert(cfg, "connect/endpoints", list(connect), source)
    if lowlatency:
        for key, value in LOWLATENCY.items():
            _insert(cfg, key, value, source)
    if overrides:
        check_overrides(overrides, secured=is_secured(cfg), source=source)
        for key, value in overrides.items():
            _insert(cfg, key, value, source)
    return cfg


#: config paths a tuning override may set on a secured session: timings and buffers only. Everything else
#: (mode, listen/connect endpoints, TLS, access control, authentication, scouting, routing, plugins, shared
#: memory) could open a way round the router's access control and is refused (docs/security.md)
SECURED_TUNABLE = ("transport/link/tx/", "transport/link/rx/", "transport/unicast/open_timeout",
                   "transport/unicast/accept_timeout", "transport/unicast/accept_pending",
                   "transport/unicast/lowlatency", "transport/unicast/qos/", "queries_default_timeout")


def is_secured(cfg: zenoh.Config) -> bool:
    """True when ``cfg`` authenticates its links (TLS with a CA) or enforces access control."""
    tls = json.loads(cfg.get_json("transport/link/tls") or "{}") or {}
    acl = json.loads(cfg.get_json("access_control/enabled") or "false")
    return bool(tls.get("root_ca_certificate")) or bool(acl)


def check_overrides(overrides: Mapping[str, Any], secured: bool, source: str = "zenoh config") -> None:
    """Refuse, on a ``secured`` session, any override outside :data:`SECURED_TUNABLE`; raises BusError."""
    if not secured:
        return
    bad = sorted(k for k in overrides if not any(k.strip("/").startswith(p) for p in SECURED_TUNABLE))
    if bad:
        raise BusError(f"{source}: secured session: tuning may not set {', '.join(bad)} (only timings and "
                       f"buffers: {', '.join(SECURED_TUNABLE)})")


#: ports free_port() picks from: below the kernel's ephemeral range (32768-60999 here), which any outgoing
#: connection on the machine may take as its source port between our check and a node's bind (the
#: node then fails with "address already in use" on a port free_port has just found)
PORT_RANGE = (20000, 32767)


def free_port(host: str = LOOPBACK, span: int = 1) -> int:
    """A TCP port such that ``port .. port + span - 1`` were all free a moment ago (for tests and tools)."""
    import random
    import socket

    lo, hi = PORT_RANGE
    for _ in range(200):
        base = random.randint(lo, hi - span + 1)
        socks = []
        try:
            for k in range(span):
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise BusError(f"no run of {span} free TCP ports found on {host}")
