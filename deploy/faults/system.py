"""The real distributed system under fault: processes, probes, and (two hosts) namespaces and relay.

:class:`System` starts the processes ``remanip run`` starts, from its topology (:class:`deploy.run.topology.Topology`:
``remanip plant|arm|base|telemetry|router``, each in its own session and process group, ``--parent-pid`` so none
outlives the tool), in one of four layouts, on random ports:

- ``mesh``: the default loopback mesh of peers (docs/design.md, "Zenoh deployment"); one probe.
- ``tcp``: the two-host profile (``deploy/run/zenoh/two_host/``) with each host a network namespace
  (``deploy.netsim.netns``): rt = router_rt, plant, arm; linux = router_linux, base, telemetry. router_linux
  reaches router_rt through the TCP relay (``deploy.netsim.relay``) on the linux host; one probe per host.
- ``udp``: the same, the routers linked by a UDP Zenoh endpoint through the relay (datagram loss).
- ``secure``: the secured profile of ``remanip run --secure`` (docs/security.md: one router, mutual TLS, access
  control), certificates made in the work directory; one probe, joined as the launcher's subject, which reads
  everything and may publish nothing: only faults made by signals run here (no injection, no reach test).

Unlike the launcher, the system does not stop when a process dies: the fault tool kills, freezes
(SIGSTOP), thaws (SIGCONT) and restarts processes by name, sets the link down (a partition) and
shapes the relay. :meth:`System.close` stops everything in the topology's stages (controllers, plant, telemetry,
routers; SIGTERM then SIGKILL), then the relay, the probes and the namespaces; it runs on exit from
``with`` whatever happened, and at interpreter exit.
"""

from __future__ import annotations

import atexit
import os
import signal
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from common.bus import STREAM_DROPS
from common.topics import NODES
from common.zenoh_config import free_port
from deploy.faults.check import RECEIVERS
from deploy.faults.timeline import Probe
from deploy.netsim.netns import RT_ADDR, TwoHosts
from deploy.netsim.relay import RelayProcess
from deploy.run.child import Supervised, stop_stage
from deploy.run.options import RunOptions
from deploy.run.topology import HOST_OF, Spec, Topology, two_host

KINDS = ("mesh", "tcp", "udp", "secure")
STOP_TIMEOUT_S = 5.0
#: SCHED_FIFO priority of the relay (it stands for the network): above the base (40), below the 1 kHz loops (50)
RELAY_PRIORITY = 45
#: SCHED_FIFO priority of the probes (observers): below every node, above ordinary processes
PROBE_PRIORITY = 30
#: [s] how long a probe may go without data from a running node at start-up before it is started again
LINK_WAIT_S = 8.0
#: the probes' reach test at start-up: a replayed copy of each, whose receivers (RECEIVERS) cover every node
REACH = ("plant/odom", "base/cmd_vel")
REACH_WAIT_S = 6.0  #: [s] for the copies to show in every receiver's health (1 Hz)
LINK_ATTEMPTS = 3  #: probe starts at the most before the system counts as not started

class Proc(Supervised):
    """One process of the system (:class:`deploy.run.child.Supervised`): its topology's :class:`Spec`, host, argv
    (with its namespace prefix), log file."""

    def __init__(self, spec: Spec, host: str, argv: list[str], log: Path) -> None:
        super().__init__(spec.name, argv, log)
        self.spec, self.host = spec, host


class System:
    """The distributed system of ``kind`` (mesh, tcp, udp) running ``scenario``; a context manager."""

    def __init__(self, kind: str = "mesh", scenario: Path | None = None, workdir: Path | None = None,
                 telemetry: bool = True, robot: str = "xr4000", rt: bool = True,  # as `remanip run` (--rt)
                 echo: Callable[[str], None] | None = None) -> None:
        if kind not in KINDS:
            raise ValueError(f"system kind must be one of {KINDS}, got {kind!r}")
        self.kind, self.robot, self.telemetry, self.rt = kind, robot, telemetry, rt
        self.echo = echo or (lambda s: None)
        self.workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix=f"remanip-fault-{kind}-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        if scenario is None:
            from deploy.faults.registry import write_scenario

            scenario = write_scenario(self.workdir)
        self.scenario = Path(scenario)
        self.procs: dict[str, Proc] = {}
        self.probes: dict[str, Probe] = {}
        self.net: TwoHosts | None = None
        self.relay: RelayProcess | None = None
        self.recordings: list[Path] = []
        self.topo: Topology | None = None
        self._logs: list = []
        self._closed = False

    # ---------------------------------------------------------------- layout
    def host(self, name: str) -> str:
        return HOST_OF[name] if self.kind in ("tcp", "udp") else "local"

    def _prefix(self, host: str) -> list[str]:
        return [] if self.net is None else self.net.argv(host, [])

    def _add(self, spec: Spec) -> Proc:
        host = self.host(spec.name)
        p = Proc(spec, host, self._argv(spec), self.workdir / f"{spec.name}.log")
        self.procs[spec.name] = p
        return p

    def members(self) -> list[str]:
        return [*NODES, *(["telemetry"] if self.telemetry else [])]

    def _argv(self, spec: Spec, wait: bool = True) -> list[str]:
        """The topology's argv of ``spec`` in its host's namespace; the telemetry bridge records each start in a file
        of its own; ``wait=False`` (a restart): no waiting for the others."""
        argv = list(spec.argv)
        if spec.name == "telemetry":
            rrd = self.workdir / f"telemetry-{len(self.recordings) + 1}.rrd"
            self.recordings.append(rrd)
            argv[argv.index("--save") + 1] = str(rrd)
        if not wait and "--wait-for" in argv:
            i = argv.index("--wait-for")
            del argv[i:i + 2]
        return self._prefix(self.host(spec.name)) + argv

    def _layout(self) -> None:
        """The topology of ``remanip run`` for this kind (:class:`Topology`); two hosts: in network namespaces,
        router_rt's link on the rt host's address, router_linux reaching it through the relay on its own host."""
        opts = RunOptions(scenario_arg=str(self.scenario), robot=self.robot, rt=self.rt,
                          record=self.workdir if self.telemetry else None)
        if self.kind == "mesh":
            self.topo = Topology.make(opts)
        elif self.kind == "secure":
            opts.secure = self.workdir / "pki"
            self.topo = Topology.make(opts)
        else:
            self.net = TwoHosts().create()
            # each namespace has its own ports: rt router, the link (on RT_ADDR), linux router, relay (linux host)
            opts.port = port = free_port(span=4)
            proto = "udp" if self.kind == "udp" else "tcp"
            self.topo = two_host(opts, link=f"{proto}/{RT_ADDR}:{port + 1}", via=f"{proto}/127.0.0.1:{port + 3}")
            self.topo.ports["relay"] = port + 3
            fwd = [(f"127.0.0.1:{port + 3}", f"{RT_ADDR}:{port + 1}")]
            self.relay = RelayProcess(tcp=fwd if proto == "tcp" else [], udp=fwd if proto == "udp" else [],
                                      prefix=self._prefix("linux"), log=self._log("relay.log"),
                                      rt_priority=RELAY_PRIORITY if self.rt else 0)
        self.ports = self.topo.ports
        for spec in self.topo.specs:
            if spec.role != "gateway":  # the matrix injects into the control system; outside clients are not its part
                self._add(spec)

    # ---------------------------------------------------------------- life cycle
    def start(self, timeout: float = 90.0) -> System:
        """Start every process and wait until all are alive and ground truth flows (once; raises on failure)."""
        if self.procs:
            raise RuntimeError("this system was started already")
        atexit.register(self.close)
        try:
            self._start(timeout)
        except BaseException:
            self.close()
            raise
        return self

    def _start(self, timeout: float) -> None:
        self._layout()
        deadline = time.monotonic() + timeout
        for r in [p for p in self.procs.values() if p.spec.role == "router"]:
            r.start()
            self._wait(lambda r=r: "routing (zid" in r.text(), deadline, f"{r.name} routing")
        for host in self.topo.host_bus:
            self.probes[host] = self._probe(host)
        for name in self.members():
            self.procs[name].start()
        self._wait(lambda: all(self.alive(n) for n in self.members()), deadline, "every node alive")
        self._wait(lambda: self.truth_probe.timeline.last("truth") is not None, deadline, "ground truth")
        self._wait_links(deadline)
        self.echo(f"{self.kind} system up ({', '.join(f'{k} {v}' for k, v in self.ports.items())}); "
                  f"logs in {self.workdir}")

    def _wait_links(self, deadline: float) -> None:
        """Wait until each probe and every node of its view reach each other: the probe receives the node's health
        (1 Hz), and the node receives the probe's messages (:meth:`_unreached`). Alive tokens and ground truth
        alone prove neither, and in the mesh a peer forwards no data between two others. A probe that fails either
        test is started again, then also the nodes it cannot reach, up to ``LINK_ATTEMPTS`` tries in all, before any
        fault is injected: a probe can receive a node's health while nothing it sends reaches that node, and then
        every injection towards the node goes nowhere (docs/reliability.md, finding 12). The probe opens its session
        with the system's own transport, so the stalled links of a joiner on Zenoh's default transport cannot occur
        here; under heavy load the reach test can still fail for the unprioritised telemetry bridge (its health not
        showing the probe's replays within REACH_WAIT_S), and a retry brings it up (docs/reliability.md, "A late
        joiner got nothing")."""
        for attempt in range(1, LINK_ATTEMPTS + 1):
            t_try = time.monotonic()
            end = min(deadline, t_try + LINK_WAIT_S * (1 if attempt <= 2 else 3))  # a restarted node takes longer
            missing = self._unlinked(t_try)
            while missing and time.monotonic() < end:
                time.sleep(0.1)
                missing = self._unlinked(t_try)
            if not missing and self.kind != "secure":  # there the probe may not publish: it observes only
                missing = self._unreached()
            if not missing:
                return
            if attempt < LINK_ATTEMPTS:
                self.echo(f"probe and {', '.join(missing)} do not reach each other yet: starting the probe(s) "
                          + ("again" if attempt == 1 else "and those nodes again"))
                for host in {self.host(n) for n in missing}:
                    self.probes[host].close()
                    self.probes[host] = self._probe(host)
                if attempt > 1:  # a new probe did not help: the node's side of the link is the stuck one
                    for n in missing:
                        self.kill(n)
                        self.restart(n)
        raise TimeoutError(f"the probe(s) and {', '.join(missing)} do not reach each other: see the logs in "
                           f"{self.workdir}")

    def _unreached(self) -> list[str]:
        """Nodes that the probes' own messages do not reach: one replayed copy of the latest odometry and base
        command (a duplicate, which every receiver drops and counts) must show in each node's health. A probe
        can receive a node's health while nothing it sends reaches that node (nor its later subscriptions), and
        then every injection towards it goes nowhere."""
        t0 = time.monotonic()
        before = {n: self.health(n) for n in self.members()}
        for pr in self.probes.values():
            for topic in REACH:
                try:
                    pr.command("replay", topic=topic, back=0, n=1, fresh=True, timeout=10.0)
                except RuntimeError:
                    pass  # that host's probe has not seen the topic: its nodes show as unreached below
        out = []
        for n in self.members():
            keys = [f"{t}:{r}" for t in REACH if n in RECEIVERS[t] for r in STREAM_DROPS]
            got = False
            while not got and time.monotonic() < t0 + REACH_WAIT_S:
                rec = self.health(n, after=t0)
                got = rec is not None and sum(rec["c"].get(k, 0) for k in keys) > sum(
                    (before[n] or {"c": {}})["c"].get(k, 0) for k in keys)
                if not got:
                    time.sleep(0.1)
            if not got:
                out.append(n)
        return out

    def _unlinked(self, since: float) -> list[str]:
        """Nodes whose health has not reached their probe since ``since`` [s, monotonic]."""
        return [n for n in self.members() if self.health(n, after=since) is None]

    def _probe(self, host: str) -> Probe:
        rt = ["--rt-priority", str(PROBE_PRIORITY)] if self.rt else []
        return Probe(host, [*self.topo.host_bus[host].argv(), *rt], prefix=self._prefix(host),
                     log=self._log(f"probe-{host}.log"))

    def _log(self, name: str):
        f = open(self.workdir / name, "ab")  # closed by close(), after the child it serves
        self._logs.append(f)
        return f

    def _wait(self, cond: Callable[[], bool], deadline: float, what: str) -> None:
        while not cond():
            dead = [p.name for p in self.procs.values() if p.proc is not None and not p.running()]
            if dead:
                raise RuntimeError(f"{', '.join(dead)} died while waiting for {what}: see {self.workdir}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out waiting for {what}: see the logs in {self.workdir}")
            time.sleep(0.05)

    def close(self) -> None:
        """Stop every process in stages, then the relay, the probes and the namespaces (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for p in self.procs.values():
            p.signal(signal.SIGCONT)  # a frozen process cannot handle SIGTERM
        for stage in sorted({p.spec.stage for p in self.procs.values()}):
            stop_stage([p for p in self.procs.values() if p.spec.stage == stage], STOP_TIMEOUT_S)
        for p in self.procs.values():
            for po in p.history:
                if po.poll() is None:
                    try:
                        os.killpg(po.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    po.wait()
        if self.relay is not None:
            self.relay.close()
        for pr in self.probes.values():
            pr.close()
        if self.net is not None:
            self.net.close()
        for f in self._logs:
            f.close()

    def __enter__(self) -> System:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- observation
    def probe_of(self, name: str) -> Probe:
        return self.probes[self.host(name)]

    @property
    def truth_probe(self) -> Probe:
        return self.probe_of("plant")

    def alive(self, node: str) -> bool:
        """Whether ``node``'s liveliness token is up, as its own host's probe sees it."""
        rec = self.probe_of(node).timeline.last("alive", node=node)
        return bool(rec and rec["up"])

    def health(self, node: str, after: float = -1e18) -> dict | None:
        """The latest health counters of ``node`` received after ``after`` [s, monotonic] (None: none yet)."""
        rec = self.probe_of(node).timeline.last("health", node=node)
        return rec if rec is not None and rec["t"] > after else None

    def wait_health(self, node: str, after: float, timeout: float = 5.0) -> dict | None:
        """Wait for a health message of ``node`` sent after ``after``; returns its record (None on timeout)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            rec = self.health(node, after)
            if rec is not None:
                return rec
            time.sleep(0.05)
        return None

    def running(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.running()]

    # ---------------------------------------------------------------- faults
    def signal(self, name: str, sig: int) -> float:
        """Send ``sig`` to process ``name``; returns the time [s, monotonic] just before."""
        t = time.monotonic()
        self.procs[name].signal(sig)
        return t

    def kill(self, name: str) -> float:
        t = self.signal(name, signal.SIGKILL)
        self.procs[name].proc.wait()  # type: ignore[union-attr]
        return t

    def restart(self, name: str) -> float:
        """Start ``name`` again (it must have exited); returns the time [s, monotonic] of the start."""
        p = self.procs[name]
        if p.running():
            raise RuntimeError(f"{name} is still running")
        if name in self.members():  # no waiting for the others; the bridge starts a new recording (the old one stays)
            p.argv = self._argv(p.spec, wait=False)
        t = time.monotonic()
        p.start()
        return t

    def link(self, up: bool) -> float:
        """Set the inter-host link up or down (two-host layouts); returns the time [s, monotonic]."""
        if self.net is None:
            raise RuntimeError("a partition needs the two-host layout (tcp or udp)")
        t = time.monotonic()
        self.net.link(up)
        return t

    def shape(self, **cmd: float) -> dict:
        """Relay command (delay=, jitter=, loss=, stall= [s]); returns its reply."""
        if self.relay is None:
            raise RuntimeError("link shaping needs the two-host layout (tcp or udp)")
        return self.relay.command(**cmd)
