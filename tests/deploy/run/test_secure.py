"""The secured Zenoh profile (deploy/run/secure.py, deploy/run/zenoh/secure/): TLS with mutual authentication
and access control, so that no one but the three nodes and the telemetry bridge gets in.

Unit: the certificates have the names and extensions the router checks; the rendered profiles load;
the router's access control grants exactly the table of ``deploy.run.secure.ACCESS``, read the way Zenoh
reads it (ingress: what a node sends the router; egress: what the router sends it).

Integration (real processes, random ports, certificates made in tmp_path): a real router
(``remanip router``) and a real plant (``remanip plant``) on the secure profile; a legitimate
telemetry observer (ZenohBus, CN telemetry) watches the plant's ground truth. Intruders with raw
Zenoh sessions (a certificate of another CA claiming CN base, no certificate, plain TCP, and valid
nodes publishing keys they do not own) flood base/cmd_vel and joint torques: the base does not move,
and none of them receives telemetry. Then a legitimate base (ZenohBus, CN base) publishes and the base
does move, which shows the observation could have failed. Every Zenoh session runs in a process of its
own (this file run as a script is the probe): zenoh-python sessions sharing a process can stall each
other's delivery through the router (measured).
"""

from __future__ import annotations

import json
import os
import select
import stat
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from common.zenoh_config import LOWLATENCY
from deploy.run.secure import ACCESS, NODES, allows, listed, make_ca, make_cert, make_certs, render, setup

HERE = Path(__file__).resolve()
CLI = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]
ROBOT = "xr4000"
#: a rogue's incarnation from the far future: were its messages let through, every receiver would take them
#: (common.bus.judge: a newer incarnation is accepted at once), so only the access control can stop them
ROGUE_INC = 2**62
MESSAGES = ("put", "declare_subscriber")
LISTENED = ("plant/truth", "plant/joint_state", "base/cmd_vel", "**")  #: what an intruder listens to


# ---------------------------------------------------------------- unit

def _x509(path: Path) -> str:
    return subprocess.run(["openssl", "x509", "-in", str(path), "-noout", "-text"], capture_output=True, text=True,
                          check=True).stdout


def test_certificates_carry_the_names_the_router_checks(tmp_path):
    certs = make_certs(tmp_path, names=("router", "arm"))
    text = _x509(certs["arm"][0])
    assert "Subject: CN = arm" in text and "Issuer: CN = remanip test CA" in text
    assert "DNS:localhost" in text and "IP Address:127.0.0.1" in text
    assert "TLS Web Server Authentication" in text and "TLS Web Client Authentication" in text
    verify = subprocess.run(["openssl", "verify", "-CAfile", str(certs["ca"][0]), str(certs["arm"][0])],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    rogue = make_cert(tmp_path / "rogue", "arm", make_ca(tmp_path / "rogue"))
    other = subprocess.run(["openssl", "verify", "-CAfile", str(certs["ca"][0]), str(rogue[0])], capture_output=True)
    assert other.returncode != 0
    for _, key in certs.values():
        assert stat.S_IMODE(key.stat().st_mode) == 0o600


def test_rendered_profiles_load_and_point_at_the_certificates(tmp_path):
    files = setup(tmp_path, port=17999)
    for name, path in files.items():
        text = path.read_text()
        assert "@CERTS@" not in text and "@NODE@" not in text
        cfg = zenoh.Config.from_file(str(path))
        tls = json.loads(cfg.get_json("transport/link/tls"))
        assert Path(tls["root_ca_certificate"]) == tmp_path.resolve() / "ca.pem"
        assert tls["enable_mtls"] is True
        side = "listen" if name == "router" else "connect"
        assert Path(tls[f"{side}_certificate"]) == tmp_path.resolve() / f"{name}.pem"
        assert json.loads(cfg.get_json(f"{side}/endpoints")) == ["tls/127.0.0.1:17999"]
        # every process of the profile on the low-latency transport (the queued one dropped through the router;
        # a mismatch is the universal transport without QoS, which stalls: docs/reliability.md)
        assert {k: json.loads(cfg.get_json(k)) for k in LOWLATENCY} == LOWLATENCY, name
        if name != "router":
            assert json.loads(cfg.get_json("mode")) == "client"  # no peer links past the router
            assert json.loads(cfg.get_json("listen/endpoints")) == []
    with pytest.raises(Exception, match="node template"):
        render("node", tmp_path)


def _acl(tmp_path: Path) -> dict:
    return json.loads(zenoh.Config.from_file(str(setup(tmp_path)["router"])).get_json("access_control"))


def test_access_control_grants_exactly_the_topic_table(tmp_path):
    from common.messages import TOPICS

    acl = _acl(tmp_path)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    topics = [*TOPICS, *(f"{n}/health" for n in NODES)]
    for cn, (pubs, subs) in ACCESS.items():
        for topic in topics:
            key, may_pub, may_sub = f"remanip/{ROBOT}/{topic}", listed(pubs, topic, ROBOT), listed(subs, topic, ROBOT)
            assert allows(acl, cn, "put", "ingress", key) == may_pub, (cn, "publish", topic)
            assert allows(acl, cn, "declare_subscriber", "egress", key) == bool(pubs), (cn, "matching", topic)
            assert allows(acl, cn, "declare_subscriber", "ingress", key) == may_sub, (cn, "subscribe", topic)
            assert allows(acl, cn, "put", "egress", key) == may_sub, (cn, "receive", topic)
        for wild in ("**", "*/health", "plant/*"):  # a publisher is told of wildcard subscriptions too (a reader
            # of remanip/<robot>/** got no health when the rule was on the node's own keys: zenoh judges inclusion)
            key = f"remanip/{ROBOT}/{wild}"
            assert allows(acl, cn, "declare_subscriber", "egress", key) == bool(pubs), (cn, "matching", wild)
        for other in NODES:  # its own liveliness token only; everyone's in view
            assert allows(acl, cn, "liveliness_token", "ingress", f"remanip/{ROBOT}/alive/{other}") == (other == cn)
            assert allows(acl, cn, "liveliness_token", "egress", f"remanip/{ROBOT}/alive/{other}")
    for cn in ("router", "intruder", "base2", ""):
        assert not any(allows(acl, cn, m, f, f"remanip/{ROBOT}/{t}") for m in MESSAGES for f in ("ingress", "egress")
                       for t in topics)
    assert not allows(acl, "telemetry", "put", "ingress", f"remanip/{ROBOT}/base/cmd_vel")
    assert not allows(acl, "plant", "put", "ingress", f"remanip/{ROBOT}/base/cmd_vel")


# ---------------------------------------------------------------- probes (this file as a script)

def _intruder_config(kind: str, certs: Path, rogue: Path, port: int, mode: str) -> zenoh.Config:
    cfg = zenoh.Config()
    tls = {"root_ca_certificate": str(certs / "ca.pem")}
    if kind == "rogue":  # a certificate of another CA that claims to be the base
        tls |= {"connect_certificate": str(rogue / "base.pem"), "connect_private_key": str(rogue / "base.key"),
                "enable_mtls": True}
    elif kind in NODES:  # a valid node that oversteps its rights
        tls |= {"connect_certificate": str(certs / f"{kind}.pem"), "connect_private_key": str(certs / f"{kind}.key"),
                "enable_mtls": True}
    settings = {"mode": mode, "listen/endpoints": [], "scouting/multicast/enabled": False,
                "scouting/gossip/enabled": False, "connect/exit_on_failure": mode == "client",
                "connect/endpoints": [f"{'tcp' if kind == 'tcp' else 'tls'}/127.0.0.1:{port}"]}
    if kind != "tcp":
        settings["transport/link/tls"] = tls
    for k, v in settings.items():
        cfg.insert_json5(k, json.dumps(v))
    return cfg


def probe_intruder(kind: str, certs: str, rogue: str, port: str, seconds: str, mode: str) -> dict:
    """A raw Zenoh session that floods base/cmd_vel (and arm/joint_torque unless it is the arm) and listens."""
    import numpy as np

    from common.messages import CmdVel, JointTorque, encode

    try:
        s = zenoh.open(_intruder_config(kind, Path(certs), Path(rogue), int(port), mode))
    except Exception as e:  # noqa: BLE001 - refused: the expected outcome for a bad certificate
        return {"opened": False, "error": str(e)[:200]}
    got: Counter = Counter()
    prefix = len(f"remanip/{ROBOT}/")

    def heard(smp: zenoh.Sample, k: str) -> None:  # "**" records which keys it heard
        got.update([k if k != "**" else f"** {str(smp.key_expr)[prefix:]}"])

    subs = [s.declare_subscriber(f"remanip/{ROBOT}/{k}", lambda smp, k=k: heard(smp, k),
                                 allowed_origin=zenoh.Locality.REMOTE) for k in LISTENED]
    cmd = s.declare_publisher(f"remanip/{ROBOT}/base/cmd_vel")
    tau = s.declare_publisher(f"remanip/{ROBOT}/arm/joint_torque")
    n, end = 0, time.monotonic() + float(seconds)
    while time.monotonic() < end:
        n += 1
        cmd.put(encode(CmdVel(vx=0.5, vy=0.5, omega=0.5, seq=10**6 + n, stamp=time.time(),
                              sender="base", inc=ROGUE_INC)))
        if kind != "arm":  # torques are the arm's to send: from anyone else they are an attack
            tau.put(encode(JointTorque(tau=np.full(6, 50.0), js_seq=0, seq=10**6 + n, stamp=time.time(),
                                       sender="arm", inc=ROGUE_INC)))
        time.sleep(0.02)
    links = len(list(s.info.routers_zid())) + len(list(s.info.peers_zid()))
    for x in subs:
        x.undeclare()
    s.close()
    return {"opened": True, "links": links, "sent": n, "received": dict(got)}


def probe_reader(subject: str, certs: str, seconds: str) -> dict:
    """A raw Zenoh session on ``subject``'s rendered profile that subscribes to ``remanip/<robot>/**`` for
    ``seconds``, as a late joiner of docs/messages.md does: how many messages it heard on each key."""
    got: Counter = Counter()
    prefix = len(f"remanip/{ROBOT}/")
    with zenoh.open(zenoh.Config.from_file(str(Path(certs) / f"{subject}.json5"))) as s:
        sub = s.declare_subscriber(f"remanip/{ROBOT}/**", lambda smp: got.update([str(smp.key_expr)[prefix:]]))
        time.sleep(float(seconds))
        sub.undeclare()
    return {"received": dict(got)}


def _told_to_stop(timeout: float) -> bool:
    """Whether the test wrote a line (or closed) on stdin within ``timeout`` [s]."""
    return bool(select.select([sys.stdin], [], [], timeout)[0])


def probe_node(name: str, profile: str, seconds: str, arg: str) -> dict:
    """A legitimate node on the product's bus (ZenohBus, the profile's certificate), until told to stop on
    stdin or ``seconds`` pass. The telemetry observer records ground truth, commands and the arm's progress
    from its first truth sample on ("ready"); with ``arg`` "moved" it stops once the base has moved and s
    has advanced. Any other name publishes base/cmd_vel at 20 Hz with vx = ``arg`` ("publishing")."""
    from common.clock import WallClock
    from common.messages import CmdVel
    from common.zenoh_bus import ZenohBus

    bus = ZenohBus(WallClock(), name, profile=profile)
    truth, cmds, refs, health = [], [], [], {}
    end = time.monotonic() + float(seconds)
    try:
        if name != "telemetry":
            pub = bus.publisher("base/cmd_vel")
            pub.put(CmdVel(vx=float(arg), vy=0.0, omega=0.0))
            print("publishing", file=sys.stderr, flush=True)
            while not _told_to_stop(0.05) and time.monotonic() < end:
                pub.put(CmdVel(vx=float(arg), vy=0.0, omega=0.0))
            return {"sent": pub.seq}
        bus.subscribe("plant/truth", lambda m: truth.append((m.t, *m.base, *m.v_b)))
        bus.subscribe("base/cmd_vel", lambda m: cmds.append(m.vx))
        bus.subscribe("arm/gripper_ref", lambda m: refs.append(m.s))
        bus.subscribe("plant/health", lambda m: health.update(m.tasks.get("loop_latency", {})))
        while not truth and time.monotonic() < end:
            time.sleep(0.02)
        print("ready", file=sys.stderr, flush=True)
        n0 = len(truth) - 1

        def shift() -> float:
            first, last = truth[n0], truth[-1]
            return ((last[1] - first[1]) ** 2 + (last[2] - first[2]) ** 2) ** 0.5

        while not _told_to_stop(0.1) and time.monotonic() < end:
            if arg == "moved" and shift() > 0.001 and len(refs) > 1 and refs[-1] > refs[0]:
                break
        rows, first = truth[n0:], truth[n0]
        return {"truth": len(rows), "cmd_vel": sorted(set(cmds)), "s": [min(refs), max(refs)] if refs else [],
                "alive": sorted(bus.alive_nodes()), "loop_latency": {k: v for k, v in health.items() if k != "hist"},
                "max_speed": max((r[4] ** 2 + r[5] ** 2) ** 0.5 for r in rows),
                "max_shift": max(((r[1] - first[1]) ** 2 + (r[2] - first[2]) ** 2) ** 0.5 for r in rows),
                "max_turn": max(abs(r[3] - first[3]) for r in rows)}
    finally:
        bus.close()


# ---------------------------------------------------------------- integration

LOGS = Path(tempfile.gettempdir()) / "remanip-test-secure"  #: children's output (a pipe nobody reads fills up)
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def _spawn(args: list[str], name: str, probe: bool = False) -> subprocess.Popen:
    """A child whose stderr (and stdout, but for a probe's JSON answer) goes to ``LOGS/<name>-<n>.log``."""
    LOGS.mkdir(exist_ok=True)
    log = LOGS / f"{name}-{os.getpid()}-{time.monotonic_ns()}.log"
    f = log.open("w")
    p = subprocess.Popen(args, stdin=subprocess.PIPE if probe else subprocess.DEVNULL,
                         stdout=subprocess.PIPE if probe else f, stderr=f, text=True, env=ENV)
    f.close()
    p.log = log  # type: ignore[attr-defined]
    return p


def _probe(*args: str) -> subprocess.Popen:
    return _spawn([sys.executable, str(HERE), *args], f"probe-{args[0]}-{args[1]}", probe=True)


def _tail(p: subprocess.Popen) -> str:
    return p.log.read_text()[-2000:]  # type: ignore[attr-defined]


def _result(p: subprocess.Popen, timeout: float = 60) -> dict:
    """Tell a probe to stop (a line on its stdin) and read its JSON answer."""
    out, _ = p.communicate("stop\n", timeout=timeout)
    assert p.returncode == 0, f"probe failed ({p.returncode}): {_tail(p)}"
    return json.loads(out.strip().splitlines()[-1])


def _wait_line(p: subprocess.Popen, word: str, timeout: float) -> None:
    """Wait until ``word`` appears in the child's stderr."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if word in p.log.read_text():  # type: ignore[attr-defined]
            return
        if p.poll() is not None:
            break
        time.sleep(0.05)
    p.kill()
    raise AssertionError(f"no {word!r} from {p.args[-6:]} within {timeout} s: {_tail(p)}")


def _stop(p: subprocess.Popen) -> int:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return p.returncode


PLANT_SCENARIO = "line"  #: the scenario of the plant of :func:`secured`


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    """Certificates, a rogue CA, a router and a real plant on the secure profile; yields (certs, rogue, port)."""
    from common.zenoh_config import free_port

    certs, rogue = tmp_path_factory.mktemp("certs"), tmp_path_factory.mktemp("rogue")
    port = free_port()
    files = setup(certs, port=port)
    make_cert(rogue, "base", make_ca(rogue))
    router = _spawn([*CLI, "router", "--profile", str(files["router"])], "router")
    plant = None
    try:
        _wait_line(router, "routing", 30)
        plant = _spawn([*CLI, "plant", "--scenario", PLANT_SCENARIO, "--zenoh", str(files["plant"])], "plant")
        _wait_line(plant, "running", 60)
        yield certs, rogue, port
    finally:
        for p in (plant, router):
            if p is not None:
                _stop(p)


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_a_reader_of_everything_gets_every_topic_the_plant_publishes(secured):
    """An observer subscribing to ``remanip/<robot>/**`` (the launcher's certificate, as a late joiner does) while
    nobody else subscribes to anything: it hears every topic the plant publishes, its health included. With the
    matching rule on each node's own keys it heard nothing at all (the router judges a declaration by inclusion,
    never told the plant of ``remanip/<robot>/**``, and the plant's session dropped its own puts); in a full run
    only the topics some node or the launcher subscribed to by name came through, so never ``<node>/health``."""
    from common.topics import HEALTH, TABLE
    from deploy.scenarios import resolve

    certs, _, _ = secured
    params = resolve(PLANT_SCENARIO).params
    expected = {t.key for t in (*TABLE, *HEALTH) if t.publisher == "plant" and t.in_use(params)}
    got = _result(_probe("reader", "launcher", str(certs), "3"))["received"]
    assert expected <= set(got), f"a reader of ** missed {sorted(expected - set(got))} of the plant's topics: {got}"
    assert got["plant/joint_state"] > 1000 and got["plant/health"] >= 1, got


INTRUDERS = [("rogue", "client"), ("rogue", "peer"), ("none", "client"), ("tcp", "client"),
             ("arm", "client"), ("telemetry", "client"), ("plant", "client")]


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_no_intruder_moves_the_base_or_reads_telemetry(secured):
    certs, rogue, port = secured
    observer = _probe("node", "telemetry", str(certs / "telemetry.json5"), "120", "stdin")
    _wait_line(observer, "ready", 60)
    attacks = {(k, m): _probe("intruder", k, str(certs), str(rogue), str(port), "2.5", m) for k, m in INTRUDERS}
    res = {km: _result(p) for km, p in attacks.items()}  # every attack is over before the observation ends
    seen = _result(observer)

    for kind, mode in [("rogue", "client"), ("none", "client"), ("tcp", "client")]:
        assert not res[kind, mode]["opened"], f"{kind} ({mode}) was let in: {res[kind, mode]}"
    peer = res["rogue", "peer"]  # a peer opens anyway (it keeps retrying) but never gets a link
    assert peer["opened"] and peer["links"] == 0 and peer["sent"] > 0 and not peer["received"]
    # valid certificates publishing keys not theirs: connected, and they get what their own rights give
    # them (the arm its joint state, the bridge everything the plant publishes) and nothing else
    gets = {"arm": {"plant/joint_state"}, "telemetry": {"plant/truth", "plant/joint_state"}, "plant": set()}
    for kind, rights in gets.items():
        r = res[kind, "client"]
        assert r["opened"] and r["links"] == 1 and r["sent"] > 0, r
        for key in LISTENED[:-1]:
            n = r["received"].get(key, 0)
            assert (n > 0) == (key in rights), f"{kind} received {n} on {key}: {r}"
        everything = {k[3:] for k in r["received"] if k.startswith("** ")}  # all it heard, whatever it asked
        assert all(listed(ACCESS[kind][1], k, ROBOT) for k in everything), f"{kind} heard {everything}"
        assert "base/cmd_vel" not in everything and "arm/joint_torque" not in everything

    assert seen["truth"] > 50, seen  # the legitimate observer does get the telemetry
    assert seen["cmd_vel"] == [], f"intruder commands got through: {seen}"
    assert seen["max_speed"] == 0.0 and seen["max_shift"] == 0.0 and seen["max_turn"] == 0.0, seen


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_the_legitimate_base_does_move_the_base(secured):
    """The positive control of the test above, on the same router and plant (ZenohBus at both ends)."""
    certs, rogue, port = secured
    observer = _probe("node", "telemetry", str(certs / "telemetry.json5"), "120", "stdin")
    _wait_line(observer, "ready", 60)
    base = _probe("node", "base", str(certs / "base.json5"), "120", "0.2")
    intruder = _probe("intruder", "arm", str(certs), str(rogue), str(port), "2.0", "client")
    _wait_line(base, "publishing", 60)
    assert _result(intruder)["opened"]  # 2 s of the intruder while the base publishes
    time.sleep(0.5)
    assert _result(base)["sent"] > 10
    seen = _result(observer)
    assert seen["cmd_vel"] == [0.2], seen  # the base's commands, and none of the intruder's (vx = 0.5)
    assert seen["max_speed"] > 0.05 and seen["max_shift"] > 0.01, seen


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_the_whole_system_runs_on_the_secure_profile(tmp_path):
    """plant, arm and base as processes on the secure profile (waiting for each other by liveliness, through
    the access control): the arm advances along the path and the base follows it."""
    from common.zenoh_config import free_port

    files = setup(tmp_path, port=free_port())
    router = _spawn([*CLI, "router", "--profile", str(files["router"])], "router")
    procs = [router]
    try:
        _wait_line(router, "routing", 30)
        for kind in ("plant", "arm", "base"):
            procs.append(_spawn([*CLI, kind, "--scenario", "line", "--zenoh", str(files[kind]),
                                 "--wait-for", "plant,arm,base"], kind))
        for p in procs[1:]:
            _wait_line(p, "running", 90)
        observer = _probe("node", "telemetry", str(files["telemetry"]), "60", "moved")
        observer.wait(timeout=120)  # until the base has moved and s advanced, or 60 s
        seen = _result(observer)
    finally:
        codes = [_stop(p) for p in reversed(procs)]
    assert {"plant", "arm", "base", "telemetry"} <= set(seen["alive"]), seen
    assert seen["s"] and seen["s"][1] > seen["s"][0], f"the arm did not advance along the path: {seen}"
    assert any(v != 0.0 for v in seen["cmd_vel"]) and seen["max_shift"] > 0.001, f"the base did not follow: {seen}"
    assert codes == [0, 0, 0, 0], [(p.args[-6:], _tail(p)) for p in procs if p.returncode]


def test_ensure_keeps_the_ca_and_issues_only_what_is_missing(tmp_path):
    from deploy.run.secure import LAUNCHER, ensure

    first = ensure(tmp_path, 20001)
    ca = (tmp_path / "ca.pem").read_bytes()
    (tmp_path / f"{LAUNCHER}.pem").unlink()  # a directory made before the launcher had a certificate
    second = ensure(tmp_path, 20002)
    assert (tmp_path / "ca.pem").read_bytes() == ca, "the CA was replaced: every earlier certificate would be void"
    assert (tmp_path / f"{LAUNCHER}.pem").exists()
    assert "tls/127.0.0.1:20002" in second["arm"].read_text() and set(first) == set(second)


def test_the_ca_key_is_kept_apart_from_what_a_host_gets(tmp_path):
    """DIR holds ca.pem and the node and router certificates and keys; the CA key lives in DIR-ca (issue 18)."""
    from deploy.run.secure import NODES, ROUTER, ca_dir, ensure

    certs = tmp_path / "certs"
    ensure(certs, 20001)
    assert ca_dir(certs) == tmp_path / "certs-ca"
    assert (certs / "ca.pem").exists() and not (certs / "ca.key").exists()
    assert (tmp_path / "certs-ca" / "ca.key").exists()
    assert stat.S_IMODE((tmp_path / "certs-ca").stat().st_mode) == 0o700
    assert all((certs / f"{n}.pem").exists() and (certs / f"{n}.key").exists() for n in (ROUTER, *NODES))


def test_an_old_directory_with_its_ca_key_inside_has_the_key_moved_out(tmp_path):
    from deploy.run.secure import ca_dir, ensure, make_ca

    certs = tmp_path / "certs"
    make_ca(certs)  # the layout before the split: ca.key beside the node keys
    key = (certs / "ca.key").read_bytes()
    ensure(certs, 20001)
    assert not (certs / "ca.key").exists() and (ca_dir(certs) / "ca.key").read_bytes() == key


def test_a_missing_certificate_without_the_ca_key_is_a_clear_error(tmp_path):
    from common.errors import BusError
    from deploy.run.secure import ca_dir, ensure

    certs = tmp_path / "certs"
    ensure(certs, 20001)
    (ca_dir(certs) / "ca.key").unlink()  # a host's copy: certificates and ca.pem, no CA key
    ensure(certs, 20002)  # nothing to issue: fine without the key
    (certs / "arm.pem").unlink()
    with pytest.raises(BusError, match="arm.*CA key"):
        ensure(certs, 20003)


def test_secure_tool_refuses_to_put_the_ca_key_in_dir(tmp_path, capsys):
    from deploy.run.secure import main

    assert main([str(tmp_path), "--ca-dir", str(tmp_path)]) == 2
    assert "never the CA key" in capsys.readouterr().err
    assert main([str(tmp_path / "c"), "--ca-dir", str(tmp_path / "keys")]) == 0
    assert (tmp_path / "keys" / "ca.key").exists() and not (tmp_path / "c" / "ca.key").exists()


def test_run_refuses_a_secure_dir_that_is_a_file(tmp_path):
    from typer.testing import CliRunner

    from deploy.cli import app

    (tmp_path / "f").write_text("")
    for extra in ([], ["--two-host"]):
        res = CliRunner().invoke(app, ["run", "--scenario", "line", "--secure", str(tmp_path / "f"), *extra])
        assert res.exit_code == 2 and "not a directory" in res.output, res.output


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_remanip_run_secure_runs_the_system_through_the_access_control(tmp_path):
    """`remanip run --secure DIR`: a test CA made in DIR, the router, the nodes and the recording bridge on mutual
    TLS; the launcher itself watches as the read-only subject `launcher`. The path advances, the recording has it."""
    from deploy.telemetry.recording import read_scalars

    certs, rec = tmp_path / "certs", tmp_path / "run"
    res = subprocess.run([*CLI, "run", "--secure", str(certs), "--scenario", "line", "--duration", "12", "--no-rt",
                          "--record", str(rec), "--status-every", "3"], capture_output=True, text=True, timeout=200)
    out = res.stdout + res.stderr
    assert res.returncode == 1, out  # 1: not completed within the 12 s asked for (the path takes longer)
    assert "secured: mutual TLS and access control" in out and "all alive" in out
    assert not (certs / "ca.key").exists() and (certs.with_name("certs-ca") / "ca.key").exists()
    assert stat.S_IMODE((certs / "launcher.key").stat().st_mode) == 0o600
    t, s_ = read_scalars(rec / "telemetry.rrd", "metrics/s")
    assert len(t) > 100 and s_[-1, 0] > s_[0, 0] + 0.05, "the path did not advance on the secured profile"
    summary = json.loads((rec / "summary.json").read_text())
    assert summary["completed"] is False and summary["clearance_min"] > 0.3


if __name__ == "__main__":
    which, *args = sys.argv[1:]
    out = {"intruder": probe_intruder, "reader": probe_reader}.get(which, probe_node)(*args)
    print(json.dumps(out), flush=True)
