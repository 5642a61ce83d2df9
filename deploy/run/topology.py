"""Which processes a ``remanip run`` starts (:class:`Spec`), with which Zenoh endpoints (docs/design.md, "Zenoh
deployment"), and one started process (:class:`Child`: its own session and process group, output to a log).

Three topologies, all on this machine:

- **loopback mesh** (default): every node a Zenoh peer on 127.0.0.1, node k listening on
  ``port + k`` (plant, arm, base, telemetry) and connecting to the others
  (:mod:`common.zenoh_config`). ``port`` is a random free run of four ports unless given, so
  two runs or parallel tests never collide. The launcher itself listens on nothing and connects
  to every node.
- **secured** (``--secure DIR``): one router on a TLS port with the access control of
  ``deploy/run/zenoh/secure/``, every node (and the launcher, subject ``launcher``: reads, never publishes) a client
  with its own certificate from DIR; a test CA and certificates are made there when DIR has none
  (docs/security.md).
- **two hosts on loopback** (``--two-host``): the profile of ``deploy/run/zenoh/two_host/`` with its
  addresses replaced by loopback ports: a router for the "rt" host (plant, arm) and one for the
  "linux" host (base, telemetry, the launcher), each node a client of its host's router, the
  routers linked on one port standing for the inter-host link. On two real machines the same
  profile files run with their own addresses (docs/operations.md, "Two hosts").
- **secured two hosts on loopback** (``--two-host --secure DIR``): the same layout, every link mutual TLS (the
  router-to-router link too: each router presents its certificate and checks the other's) and both routers with
  the access control :mod:`deploy.run.secure_two_host` derives from the topic table; each node, and the launcher
  (subject ``launcher``, on the linux host), a TLS client of its own host's router with its certificate from DIR.

With ``--rt`` the routers of both router profiles run at SCHED_FIFO :data:`ROUTER_PRIORITY` (they carry the
1 kHz loop and whatever a joiner subscribes to). An outside process joins with the run's transport
(:meth:`Topology.attach_args`; docs/messages.md, "Joining from outside").
"""

from __future__ import annotations

import socket
import sys
from dataclasses import dataclass, field
from pathlib import Path

from common.topics import HOST, NODES, hosted
from common.zenoh_config import free_port, tcp
from deploy.run.child import Supervised
from deploy.run.options import RT_PRIORITY, RunOptions
from deploy.run.process import BusOptions

RT_HOST, LINUX_HOST = hosted("rt"), hosted("linux")  #: the two-host profile (common.topics.HOST)
#: every process of the two-host profile: its host
HOST_OF = {**HOST, "router_rt": "rt", "router_linux": "linux", "gateway": "linux"}
#: how a child runs the remanip command line (the console script may not be on PATH)
CLI = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]
#: stop order: the controllers' final safe commands first, then the plant, the telemetry bridge and the gateway, the
#: bus recorder alone (it records the others' last messages, and finishes its file with the CPU to itself: in CI it
#: once shared the stage with the telemetry bridge's flush at SCHED_FIFO and was killed with the file unfinished),
#: the routers
STAGE = {"arm": 0, "base": 0, "plant": 1, "telemetry": 2, "gateway": 2, "recorder": 3}
ROUTER_STAGE = 4
#: SCHED_FIFO priority of the routers with --rt: they carry the 1 kHz loop in the two-host and secured profiles;
#: unprioritised on a loaded machine they dropped 7 to 59 % of what a late joiner subscribed to, and the arm
#: answered a fraction of the joint states (docs/reliability.md, "A late joiner got nothing"); below the loops
ROUTER_PRIORITY = 45
#: roles whose liveliness the launcher does not watch: routers hold no token; the bus recorder (deploy.bag.record), a
#: joiner connected to the nodes, holds one the nodes see (they wait for it) but the launcher, another joiner, does not
UNWATCHED = ("router", "recorder")
TAIL_LINES = 12  #: lines of a dead child's log the launcher shows
PUBLIC = "public"  #: the gateway's endpoint in ``Topology.ports`` and the run file (deploy.run.gateway)
#: the ports a profile takes from its first port on; the last one is the public endpoint
SPAN = {"mesh": 5, "two_host": 4, "secure": 2, "secure_two_host": 4}


@dataclass(frozen=True)
class Spec:
    """One child process: ``name``, full argv (without ``--parent-pid``), role and stop stage."""

    name: str
    argv: list[str]
    role: str  #: node | telemetry | recorder | router
    stage: int
    ready_port: int | None = None  #: a router is ready when this loopback TCP port accepts a connection


@dataclass
class Topology:
    """The children of a run and the launcher's own bus options."""

    specs: list[Spec]
    launcher_bus: BusOptions
    kind: str
    ports: dict[str, int] = field(default_factory=dict)
    attach_bus: BusOptions | None = None  #: a second telemetry bridge's bus, where it is not the launcher's
    #: the bus of an observer joining on each host ("local" on one host; "rt", "linux" in the two-host profile)
    host_bus: dict[str, BusOptions] = field(default_factory=dict)

    @classmethod
    def make(cls, opts: RunOptions) -> Topology:
        if opts.secure is not None:
            return _secure_two_host(opts) if opts.two_host else _secure(opts)
        return two_host(opts) if opts.two_host else _mesh(opts)

    def describe(self) -> str:
        ports = ", ".join(f"{k} {v}" for k, v in self.ports.items())
        return f"{self.kind} ({ports})"

    def attach_hint(self, scenario_arg: str, rerun_port: int) -> str:
        """The command that attaches a (second) telemetry bridge to this run, serving a viewer."""
        return (f"remanip telemetry --scenario {scenario_arg} --serve --rerun-port {rerun_port + 1} "
                + " ".join(self.attach_args()))

    def public_endpoint(self) -> str | None:
        """The gateway's endpoint, where a client with Zenoh's default configuration connects (None: no gateway)."""
        for spec in self.specs:
            if spec.role == "gateway":
                return spec.argv[spec.argv.index("--public") + 1]
        return None

    def attach_args(self) -> list[str]:
        """Bus arguments for a process that joins this run from outside (``remanip telemetry ...``)."""
        b = self.attach_bus or self.launcher_bus
        low = ["--lowlatency"] if b.lowlatency else []  # a joiner must use the run's transport (JOINER, zenoh_config)
        if b.profile:
            return ["--zenoh", str(b.profile), *sum((["--connect", c] for c in b.connect or ()), []), *low]
        return ["--port", str(b.port), *low]


class Child(Supervised):
    """One process of a run (:class:`Spec`), supervised (:class:`deploy.run.child.Supervised`), its log in
    ``log_dir``; ``restarts`` by the launcher's policy, ``killed`` when a stop stage had to SIGKILL it."""

    def __init__(self, spec: Spec, log_dir: Path) -> None:
        super().__init__(spec.name, spec.argv, log_dir / f"{spec.name}.log")
        self.spec = spec
        self.restarts = 0
        self.killed = False

    def tail(self, n: int = TAIL_LINES) -> list[str]:
        return super().tail(n)


def accepts(port: int | None) -> bool:
    """Whether a loopback TCP port accepts a connection (None: nothing to wait for)."""
    if port is None:
        return True
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
    except OSError:
        return False
    return True


def _telemetry(opts: RunOptions) -> list[str] | None:
    """Arguments of the telemetry child, or None when nothing asks for telemetry."""
    args: list[str] = []
    if opts.record is not None:
        args += ["--save", str(Path(opts.record).resolve() / "telemetry.rrd")]
    if opts.viewer == "spawn":
        args.append("--spawn")
    elif opts.viewer == "serve":
        args.append("--serve")
    if not args:
        return None
    return args + ["--rerun-port", str(opts.rerun_port)]


def _children(opts: RunOptions, bus_of: dict[str, BusOptions]) -> list[Spec]:
    tele = _telemetry(opts)
    rec = opts.record is not None and opts.bus and opts.secure is None  # the secured ACL has no recorder subject
    members = [*NODES, *(["telemetry"] if tele is not None else []), *(["recorder"] if rec else [])]
    specs = []
    if rec:  # the bus recorder (deploy.bag.record), its own process, on the rt host: the 1 kHz topics stay there
        from deploy.bag.record import recorder_argv

        specs.append(Spec("recorder", recorder_argv(Path(opts.record) / "bus.mcap", opts.scenario_arg, opts.seed,
                                                    bus_of["plant"].argv()), "recorder", STAGE["recorder"]))
    if tele is not None:
        rt = ["--rt", "--rt-priority", str(RT_PRIORITY["telemetry"])] if opts.rt else []
        specs.append(Spec("telemetry", CLI + ["telemetry", "--scenario", opts.scenario_arg,
                                              *bus_of["telemetry"].argv(), *tele, *rt], "telemetry",
                          STAGE["telemetry"]))
    for kind in NODES:
        argv = CLI + [kind, "--scenario", opts.scenario_arg, *bus_of[kind].argv(), "--wait-for", ",".join(members)]
        if opts.seed is not None:
            argv += ["--seed", str(opts.seed)]
        if opts.rt:
            argv += ["--rt", "--rt-priority", str(RT_PRIORITY[kind])]
        specs.append(Spec(kind, argv, "node", STAGE[kind]))
    return specs


def _gateway(opts: RunOptions, bus: BusOptions, public_port: int, tls_dir: Path | None = None,
             tls_name: str = "router") -> Spec:
    """The gateway child (:mod:`deploy.run.gateway`): joins with ``bus``, serves ``public_port`` on Zenoh's default
    transport (TLS with ``tls_dir``'s certificate ``tls_name`` in the secured profiles)."""
    scheme = "tls" if tls_dir is not None else "tcp"
    argv = CLI + ["gateway", "--public", f"{scheme}/127.0.0.1:{public_port}", *bus.argv()]
    if tls_dir is not None:
        argv += ["--tls-dir", str(tls_dir), "--tls-name", tls_name]
    if opts.rt:
        argv += ["--rt-priority", str(RT_PRIORITY["gateway"])]
    return Spec("gateway", argv, "gateway", STAGE["gateway"], ready_port=public_port)


def _mesh(opts: RunOptions) -> Topology:
    port = opts.port if opts.port else free_port(span=SPAN["mesh"])
    bus = BusOptions(robot=opts.robot, port=port, lowlatency=opts.lowlatency)
    specs = _children(opts, {n: bus for n in (*NODES, "telemetry")}) + [_gateway(opts, bus, port + 4)]
    return Topology(specs, bus, "loopback mesh", {"plant": port, "arm": port + 1, "base": port + 2,
                                                   "telemetry": port + 3, PUBLIC: port + 4}, host_bus={"local": bus})


def two_host(opts: RunOptions, link: str | None = None, via: str | None = None) -> Topology:
    """The two-host profile: router_rt listens on ``<port>`` for its host and on ``link`` for the inter-host link
    (default ``tcp/127.0.0.1:<port + 1>``), router_linux on ``<port> + 2`` for its host, connecting to ``via``
    (default: ``link``; the fault tool's relay in between, deploy/faults/system.py); the gateway's public endpoint
    on ``<port> + 3``."""
    port = opts.port if opts.port else free_port(span=SPAN["two_host"])
    rt_local, linux_local = tcp("127.0.0.1", port), tcp("127.0.0.1", port + 2)
    link = link or tcp("127.0.0.1", port + 1)

    def client(ep: str) -> BusOptions:
        return BusOptions(robot=opts.robot, profile="two_host/node", connect=(ep,), lowlatency=opts.lowlatency)

    bus_of = {n: client(rt_local) for n in RT_HOST} | {n: client(linux_local) for n in LINUX_HOST}
    low = ["--lowlatency"] if opts.lowlatency else []
    low += ["--rt-priority", str(ROUTER_PRIORITY)] if opts.rt else []
    routers = [
        Spec("router_rt", CLI + ["router", "--profile", "two_host/router_rt", "--listen", rt_local, "--listen", link,
                                 *low], "router", ROUTER_STAGE, ready_port=port),
        Spec("router_linux", CLI + ["router", "--profile", "two_host/router_linux", "--listen", linux_local,
                                    "--connect", via or link, *low], "router", ROUTER_STAGE, ready_port=port + 2),
    ]
    return Topology(routers + _children(opts, bus_of) + [_gateway(opts, client(linux_local), port + 3)],
                    client(linux_local), "two hosts on loopback",
                    {"rt router": port, "inter-host link": port + 1, "linux router": port + 2, PUBLIC: port + 3},
                    host_bus={"rt": client(rt_local), "linux": client(linux_local)})


def _secure(opts: RunOptions) -> Topology:
    """The secured profile (docs/security.md): one router on ``tls/127.0.0.1:<port>`` with the access control,
    every node and the launcher a client presenting its own certificate from ``opts.secure``."""
    from deploy.run import secure

    assert opts.secure is not None
    port = opts.port if opts.port else free_port(span=SPAN["secure"])
    files = secure.ensure(Path(opts.secure).resolve(), port)

    def client(name: str) -> BusOptions:
        return BusOptions(robot=opts.robot, profile=str(files[name]), lowlatency=opts.lowlatency)

    router = Spec("router", CLI + ["router", "--profile", str(files[secure.ROUTER]),
                                   *(["--lowlatency"] if opts.lowlatency else []),
                                   *(["--rt-priority", str(ROUTER_PRIORITY)] if opts.rt else [])],
                  "router", ROUTER_STAGE, ready_port=port)
    gateway = _gateway(opts, client(secure.LAUNCHER), port + 1, Path(opts.secure).resolve(), secure.ROUTER)
    return Topology([router, *_children(opts, {n: client(n) for n in (*NODES, "telemetry")}), gateway],
                    client(secure.LAUNCHER), "secured: mutual TLS and access control",
                    {"router (TLS)": port, PUBLIC: port + 1}, attach_bus=client("telemetry"),
                    host_bus={"local": client(secure.LAUNCHER)})


def _secure_two_host(opts: RunOptions) -> Topology:
    """The secured two-host profile on loopback (docs/security.md, "Two hosts"): the rt router on
    ``tls/127.0.0.1:<port>``, the inter-host link on ``<port> + 1``, the linux router on ``<port> + 2``; every node and
    the launcher a TLS client of its own host's router with its own certificate from ``opts.secure``."""
    from deploy.run import secure
    from deploy.run import secure_two_host as s2

    assert opts.secure is not None
    port = opts.port if opts.port else free_port(span=SPAN["secure_two_host"])
    files = s2.ensure(Path(opts.secure).resolve(), port)

    def client(name: str) -> BusOptions:
        return BusOptions(robot=opts.robot, profile=str(files[name]), lowlatency=opts.lowlatency)

    low = ["--lowlatency"] if opts.lowlatency else []
    low += ["--rt-priority", str(ROUTER_PRIORITY)] if opts.rt else []
    routers = [Spec(s2.ROUTERS[h], CLI + ["router", "--profile", str(files[s2.ROUTERS[h]]), *low], "router",
                    ROUTER_STAGE, ready_port=ready) for h, ready in (("rt", port), ("linux", port + 2))]
    gateway = _gateway(opts, client(secure.LAUNCHER), port + 3, Path(opts.secure).resolve(), s2.ROUTERS["linux"])
    return Topology(routers + _children(opts, {n: client(n) for n in (*NODES, "telemetry")}) + [gateway],
                    client(secure.LAUNCHER), "two hosts on loopback, secured: mutual TLS and access control",
                    {"rt router (TLS)": port, "inter-host link (TLS)": port + 1, "linux router (TLS)": port + 2,
                     PUBLIC: port + 3}, attach_bus=client("telemetry"))
