"""The secured two-host profile across a real network link (issue 18): two hosts as network namespaces joined by a veth
pair (deploy.netsim.netns.TwoHosts), the rt host at 10.42.0.1 running router_rt and a real plant, the linux host
running router_linux, a legitimate observer (ZenohBus, CN telemetry) and, at the end, a legitimate base (CN base),
every one on the profiles ``deploy.run.secure_two_host.ensure`` writes (mutual TLS everywhere, the router-to-router
link included, both routers access-controlled).

Rogues on the inter-host network (the linux namespace, connecting to the rt router's link endpoint
``tls/10.42.0.1:P+1``) flood ``base/cmd_vel`` and ``arm/joint_torque`` and listen to everything: plain TCP, TLS with no
certificate, a forged certificate (another CA) claiming to be the linux router, and the real certificates of the
telemetry bridge and of the plant (a node's key taken to the network, which also forges ``plant/truth``). Judged by
ground truth: the plant never applies a base command (``Truth.cmd_age`` stays -1), the base never moves (and no forged
truth arrives), the observer sees no command, no rogue hears any data; and the run goes on: ground truth keeps
crossing the link after the attacks, and the legitimate base's commands then do cross it and move the base (which
shows the observation could have failed). With the access control off, or with node certificates honoured on any
interface (``LOCAL_INTERFACES = ()``), it fails. Every Zenoh session is a process of its own (this file run as a
script is the probe).
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import pytest

from deploy.netsim import netns

HERE = Path(__file__).resolve()
CLI = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]
ROBOT = "xr4000"
#: a rogue's incarnation from the far future: were its messages let through, every receiver would take them
#: (common.bus.judge: a newer incarnation is accepted at once), so only the access control can stop them
ROGUE_INC = 2**62
LOGS = Path(tempfile.gettempdir()) / "remanip-test-secure-netns"
ENV = dict(os.environ, PYTHONUNBUFFERED="1")
#: (certificate, mode) of each rogue: tcp = plain TCP to the TLS port, none = TLS without a client certificate,
#: forged = another CA's certificate with CN router_linux, telemetry / plant = the real node certificates
ROGUES = [("tcp", "client"), ("none", "client"), ("forged", "client"), ("forged", "peer"),
          ("telemetry", "client"), ("plant", "client")]


# ---------------------------------------------------------------- probes (this file as a script)

def _stop_asked(timeout: float) -> bool:
    return bool(select.select([sys.stdin], [], [], timeout)[0])


def probe_rogue(kind: str, certs: str, forged: str, endpoint: str, seconds: str, mode: str) -> dict:
    """A raw Zenoh session on ``endpoint`` that floods base/cmd_vel and arm/joint_torque and listens to everything."""
    import numpy as np
    import zenoh

    from common.messages import CmdVel, JointTorque, Truth, encode

    tls = {"root_ca_certificate": f"{certs}/ca.pem"}
    own = f"{forged}/router_linux" if kind == "forged" else f"{certs}/{kind}"
    if kind in ("forged", "telemetry", "plant"):
        tls |= {"connect_certificate": f"{own}.pem", "connect_private_key": f"{own}.key", "enable_mtls": True}
    ep = endpoint.replace("tls/", "tcp/") if kind == "tcp" else endpoint
    cfg = zenoh.Config()
    settings = {"mode": mode, "listen/endpoints": [], "scouting/multicast/enabled": False,
                "scouting/gossip/enabled": False, "connect/exit_on_failure": mode == "client",
                "connect/endpoints": [ep]}
    if kind != "tcp":
        settings["transport/link/tls"] = tls
    for k, v in settings.items():
        cfg.insert_json5(k, json.dumps(v))
    try:
        s = zenoh.open(cfg)
    except Exception as e:  # noqa: BLE001 - refused: the expected outcome for a bad certificate
        return {"opened": False, "error": str(e)[:200]}
    got: Counter = Counter()
    prefix = len(f"remanip/{ROBOT}/")
    sub = s.declare_subscriber(f"remanip/{ROBOT}/**", lambda smp: got.update([str(smp.key_expr)[prefix:]]),
                               allowed_origin=zenoh.Locality.REMOTE)  # not its own puts
    cmd = s.declare_publisher(f"remanip/{ROBOT}/base/cmd_vel")
    tau = s.declare_publisher(f"remanip/{ROBOT}/arm/joint_torque")
    fake = s.declare_publisher(f"remanip/{ROBOT}/plant/truth")  # what the plant's key could forge: ground truth
    n, end = 0, time.monotonic() + float(seconds)
    while time.monotonic() < end:
        n += 1
        cmd.put(encode(CmdVel(vx=0.5, vy=0.5, omega=0.5, seq=10**6 + n, stamp=time.time(),
                              sender="base", inc=ROGUE_INC)))
        tau.put(encode(JointTorque(tau=np.full(6, 50.0), js_seq=0, seq=10**6 + n, stamp=time.time(), sender="arm",
                                   inc=ROGUE_INC)))
        fake.put(encode(Truth(t=0.0, base=np.array([5.0, 5.0, 1.0]), v_b=np.array([1.0, 0.0]),
                              r_g=np.zeros(3), q=np.zeros(6), clearance=1.0, seq=10**6 + n, stamp=time.time(),
                              sender="plant", inc=ROGUE_INC)))
        time.sleep(0.02)
    links = len(list(s.info.routers_zid())) + len(list(s.info.peers_zid()))
    sub.undeclare()
    s.close()
    return {"opened": True, "links": links, "sent": n, "received": dict(got)}


def probe_observer(profile: str, seconds: str) -> dict:
    """CN telemetry on the linux host: ground truth rows (arrival time on the system's monotonic clock, x, y, theta,
    speed, cmd_age, largest joint motion) and the base commands it sees, until told to stop on stdin."""
    import numpy as np

    from common.clock import WallClock
    from common.zenoh_bus import ZenohBus

    bus = ZenohBus(WallClock(), "telemetry", profile=profile)
    rows, cmds, q0 = [], [], []

    def on_truth(m) -> None:
        if not q0:
            q0.append(np.array(m.q))
        rows.append((time.monotonic(), *map(float, m.base), float(np.hypot(*m.v_b[:2])), float(m.cmd_age),
                     float(np.max(np.abs(np.array(m.q) - q0[0])))))

    bus.subscribe("plant/truth", on_truth)
    bus.subscribe("base/cmd_vel", lambda m: cmds.append((time.monotonic(), m.vx)))
    end = time.monotonic() + float(seconds)
    try:
        while not rows and time.monotonic() < end:
            time.sleep(0.02)
        print("ready", file=sys.stderr, flush=True)
        while not _stop_asked(0.1) and time.monotonic() < end:
            pass
        return {"rows": rows, "cmd_vel": cmds, "alive": sorted(bus.alive_nodes())}
    finally:
        bus.close()


def probe_base(profile: str, seconds: str, vx: str) -> dict:
    """CN base on the linux host: base/cmd_vel at 20 Hz with ``vx`` until told to stop on stdin."""
    from common.clock import WallClock
    from common.messages import CmdVel
    from common.zenoh_bus import ZenohBus

    bus = ZenohBus(WallClock(), "base", profile=profile)
    end = time.monotonic() + float(seconds)
    try:
        pub = bus.publisher("base/cmd_vel")
        print("publishing", file=sys.stderr, flush=True)
        while not _stop_asked(0.05) and time.monotonic() < end:
            pub.put(CmdVel(vx=float(vx), vy=0.0, omega=0.0))
        return {"sent": pub.seq}
    finally:
        bus.close()


# ---------------------------------------------------------------- the test

class Procs:
    """Children on the two hosts, their output in LOGS; stopped (SIGTERM, then SIGKILL) in reverse order."""

    def __init__(self, net: netns.TwoHosts) -> None:
        self.net, self.all = net, []

    def start(self, host: str, name: str, argv: list[str], probe: bool = False) -> subprocess.Popen:
        LOGS.mkdir(exist_ok=True)
        log = LOGS / f"{name}-{os.getpid()}-{time.monotonic_ns()}.log"
        with log.open("w") as f:
            p = subprocess.Popen(self.net.argv(host, argv), stdin=subprocess.PIPE if probe else subprocess.DEVNULL,
                                 stdout=subprocess.PIPE if probe else f, stderr=f, text=True, env=ENV)
        p.log = log  # type: ignore[attr-defined]
        self.all.append(p)
        return p

    def probe(self, host: str, *args: str) -> subprocess.Popen:
        return self.start(host, f"probe-{args[0]}-{args[1][-12:].replace('/', '_')}",
                          [sys.executable, str(HERE), *args], probe=True)

    @staticmethod
    def wait_line(p: subprocess.Popen, word: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if word in p.log.read_text():  # type: ignore[attr-defined]
                return
            if p.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no {word!r} from {p.args[4:9]} within {timeout} s: "
                             f"{p.log.read_text()[-2000:]}")  # type: ignore[attr-defined]

    @staticmethod
    def result(p: subprocess.Popen, timeout: float = 60) -> dict:
        out, _ = p.communicate("stop\n", timeout=timeout)
        assert p.returncode == 0, f"probe failed ({p.returncode}): {p.log.read_text()[-2000:]}"  # type: ignore
        return json.loads(out.strip().splitlines()[-1])

    def close(self) -> list[int | None]:
        for p in reversed(self.all):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        return [p.returncode for p in self.all]


@pytest.fixture
def namespaces() -> None:
    """Skip where network namespaces cannot be made (not root, no ip); asked only when the test runs."""
    why = netns.unavailable()
    if why is not None:
        pytest.skip(why)


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_rogues_on_the_inter_host_link_move_nothing_and_the_run_goes_on(tmp_path, namespaces):
    from deploy.run import secure_two_host as s2
    from deploy.run.secure import make_ca, make_cert

    port = 7446
    certs, forged = tmp_path / "certs", tmp_path / "forged"
    files = s2.ensure(certs, port, netns.RT_ADDR)
    make_cert(forged, "router_linux", make_ca(forged), hosts=("localhost", "127.0.0.1", netns.LINUX_ADDR))
    link = s2.endpoints(port, netns.RT_ADDR)["link"]
    with netns.TwoHosts() as net:
        procs = Procs(net)
        try:
            routers = [procs.start(h, s2.ROUTERS[h], [*CLI, "router", "--profile", str(files[s2.ROUTERS[h]])])
                       for h in ("rt", "linux")]
            for r in routers:
                procs.wait_line(r, "routing", 30)
            plant = procs.start("rt", "plant", [*CLI, "plant", "--scenario", "line", "--zenoh", str(files["plant"])])
            procs.wait_line(plant, "running", 60)
            observer = procs.probe("linux", "observer", str(files["telemetry"]), "150")
            procs.wait_line(observer, "ready", 60)  # ground truth crosses the link: rt router -> linux router
            t_attack = time.monotonic()
            rogues = {(k, m): procs.probe("linux", "rogue", k, str(certs), str(forged), link, "3", m)
                      for k, m in ROGUES}
            res = {km: procs.result(p) for km, p in rogues.items()}
            t_after = time.monotonic()
            time.sleep(1.5)  # the run goes on after the attacks
            base = procs.probe("linux", "base", str(files["base"]), "60", "0.2")
            procs.wait_line(base, "publishing", 60)
            t_base = time.monotonic()
            time.sleep(2.5)
            sent = procs.result(base)["sent"]
            time.sleep(0.5)
            seen = procs.result(observer)
        finally:
            codes = procs.close()
    for kind, mode in (("tcp", "client"), ("none", "client"), ("forged", "client")):
        assert not res[kind, mode]["opened"], f"{kind} ({mode}) was let in: {res[kind, mode]}"
    peer = res["forged", "peer"]  # a peer opens anyway (it keeps retrying) but never gets a link
    assert peer["opened"] and peer["links"] == 0 and peer["sent"] > 0 and not peer["received"], peer
    for kind in ("telemetry", "plant"):  # a real certificate of the CA: linked, but no subject of the link's router
        r = res[kind, "client"]
        assert r["opened"] and r["sent"] > 0, r
        assert r["received"] == {}, f"the {kind} certificate on the link heard {r['received']}"

    rows, cmds = seen["rows"], seen["cmd_vel"]
    during = [r for r in rows if r[0] < t_base]
    assert len([r for r in during if r[0] >= t_attack]) > 100, "too little ground truth crossed during the attacks"
    x0, y0, th0 = during[0][1:4]
    assert all(r[5] == -1.0 for r in during), "the plant applied a base command before the legitimate base sent one"
    assert max(r[4] for r in during) == 0.0, "ground truth moved during the attacks (a rogue's command, or its forgery)"
    assert max(abs(r[1] - x0) + abs(r[2] - y0) + abs(r[3] - th0) for r in during) == 0.0
    assert [c for c in cmds if c[0] < t_base] == [], f"rogue commands reached the linux host: {cmds[:5]}"
    assert len([r for r in rows if t_after < r[0] < t_base]) > 50, "ground truth stopped after the attacks"
    # the positive control: the legitimate base's commands cross both routers and the link, and move the base
    after = [r for r in rows if r[0] >= t_base]
    assert sent > 10 and {c[1] for c in cmds} == {0.2}, (sent, cmds[:5])
    assert any(r[5] >= 0.0 for r in after) and max(r[4] for r in after) > 0.05, "the base's commands did not arrive"
    assert codes[:3] == [0, 0, 0], f"router_rt, router_linux, plant exit codes {codes[:3]}"


if __name__ == "__main__":
    which, *args = sys.argv[1:]
    fn = {"rogue": probe_rogue, "observer": probe_observer, "base": probe_base}[which]
    print(json.dumps(fn(*args)), flush=True)
