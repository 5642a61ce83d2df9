"""ZenohBus and its configuration, over real Zenoh sessions and, for the integration tests, across
two real OS processes (tests/common/zenoh_child.py).

Claims: the shipped loopback profile is the built-in one; endpoints follow the mesh rule; a bad
profile, key or taken port is a BusError naming it; messages cross between processes in order;
malformed raw puts (not msgpack, NaN, wrong version) are dropped and counted, never fatal; a
peer's liveliness token is seen and is lost when it exits or is killed; a process that returns
without closing its bus still exits; a restarted sender is heard again at once (by
its liveliness token going away, and by its new incarnation alone), a late copy from its predecessor never.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from common.clock import WallClock
from common.errors import BusError
from common.messages import MAX_PAYLOAD, JointState, Scan
from common.zenoh_bus import ZenohBus, alive_key, key_expr
from common.zenoh_config import DEFAULT_PORT, LOWLATENCY, MESH_NODES, free_port, mesh_endpoints, tcp, zenoh_config

ROOT = Path(__file__).resolve().parents[2]
PEER_PROFILE = ROOT / "deploy" / "run" / "zenoh" / "peer.json5"
CHILD = Path(__file__).with_name("zenoh_child.py")
JS = "plant/joint_state"
KEYS = ["mode", "listen/endpoints", "connect/endpoints", "listen/exit_on_failure", "connect/exit_on_failure",
        "connect/retry", "scouting/multicast/enabled", "scouting/gossip/enabled", "scouting/gossip/multihop",
        "scouting/gossip/autoconnect",
        "transport/link/tx/lease", "transport/link/tx/keep_alive", "transport/unicast/lowlatency",
        "transport/unicast/qos/enabled"]


def until(pred: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def pair(lowlatency: bool = False) -> tuple[ZenohBus, ZenohBus]:
    """Two sessions in this process, ``a`` listening and ``b`` connecting, on a fresh port."""
    ep = tcp("127.0.0.1", free_port())
    a = ZenohBus(WallClock(), "a", robot="test", listen=[ep], connect=[], lowlatency=lowlatency)
    b = ZenohBus(WallClock(), "b", robot="test", listen=[], connect=[ep], lowlatency=lowlatency)
    return a, b


# ---------------------------------------------------------------- configuration (no session)

def test_shipped_peer_profile_is_the_built_in_default():
    shipped = zenoh_config(PEER_PROFILE)
    built = zenoh_config(None, *mesh_endpoints("plant"))
    for key in KEYS:
        assert json.loads(shipped.get_json(key)) == json.loads(built.get_json(key)), key
    listen = json.loads(shipped.get_json("listen/endpoints"))
    assert listen == [f"tcp/127.0.0.1:{DEFAULT_PORT}"]


def test_mesh_endpoints():
    listen, connect = mesh_endpoints("arm", port=9000)
    assert listen == ["tcp/127.0.0.1:9001"]
    assert connect == ["tcp/127.0.0.1:9000"]  # one dial per pair, the later member's (finding 20)
    assert mesh_endpoints("plant", port=9000) == (["tcp/127.0.0.1:9000"], [])
    assert mesh_endpoints("telemetry", port=9000)[1] == ["tcp/127.0.0.1:9000", "tcp/127.0.0.1:9001",
                                                          "tcp/127.0.0.1:9002"]
    dials = {(n, c) for n in MESH_NODES for c in mesh_endpoints(n, port=9000)[1]}
    ports = {n: f"tcp/127.0.0.1:{9000 + k}" for k, n in enumerate(MESH_NODES)}
    for a in MESH_NODES:  # every pair linked, by exactly one of its two members
        for b in MESH_NODES:
            if a < b:
                assert ((a, ports[b]) in dials) != ((b, ports[a]) in dials), (a, b)
    listen, connect = mesh_endpoints("monitor", port=9000)
    assert listen == [] and len(connect) == len(MESH_NODES)
    with pytest.raises(BusError):
        mesh_endpoints("a", nodes=("a", "a"))
    with pytest.raises(BusError):
        tcp("127.0.0.1", 70000)


def test_overrides_and_lowlatency_apply_and_bad_input_is_a_bus_error(tmp_path):
    cfg = zenoh_config(listen=["tcp/127.0.0.1:1234"], overrides={"transport/link/tx/lease": 5000}, lowlatency=True)
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 5000
    for key, value in LOWLATENCY.items():
        assert json.loads(cfg.get_json(key)) == value
    with pytest.raises(BusError, match="does not exist"):
        zenoh_config(tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(BusError, match="bad.json5"):
        zenoh_config(bad)
    with pytest.raises(BusError, match="no/such/key"):
        zenoh_config(overrides={"no/such/key": 1})


def test_key_expressions():
    assert key_expr("xr4000", JS) == "remanip/xr4000/plant/joint_state"
    assert alive_key("xr4000", "arm") == "remanip/xr4000/alive/arm"


# ---------------------------------------------------------------- sessions in this process

@pytest.mark.integration
@pytest.mark.timeout(60)
@pytest.mark.parametrize("lowlatency", [False, True], ids=["default", "lowlatency"])
def test_two_sessions_exchange_messages_and_see_each_other(lowlatency):
    a, b = pair(lowlatency)
    try:
        assert a.wait_for_nodes(["a", "b"], 10.0) and b.wait_for_nodes(["a", "b"], 10.0)
        slot = b.latest(JS)
        got: list[int] = []
        b.subscribe(JS, lambda m: got.append(m.seq))
        assert a.wait_for_subscribers(JS, 10.0)
        pub = a.publisher(JS)
        for k in range(20):
            pub.put(JointState(q=np.full(6, float(k)), dq=np.zeros(6)))
        assert until(lambda: slot.count == 20, 10.0)
        assert got == list(range(1, 21))
        assert slot.value.sender == "a" and slot.value.q[0] == 19.0
        b.close()
        assert a.wait_for_nodes(["b"], 10.0, alive=False)
    finally:
        a.close()
        b.close()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_on_the_low_latency_transport_an_oversized_payload_arrives_to_be_refused_and_the_link_goes_on():
    """The payload limit sits below one unfragmented Zenoh batch: one byte over it still travels on the low-latency
    transport (which cannot fragment) and is refused by the receiver's rule (size); a message over the limit is
    never put by a sender (counted as a send drop); the link carries the next message either way."""
    a, b = pair(lowlatency=True)
    try:
        assert b.wait_for_nodes(["a"], 10.0)
        got: list[int] = []
        b.subscribe(JS, lambda m: got.append(m.seq))
        b.subscribe("plant/scan", lambda m: got.append(-m.seq))
        assert a.wait_for_subscribers(JS, 10.0)
        a.session.put(key_expr(a.robot, JS), b"\x00" * (MAX_PAYLOAD + 1))
        assert until(lambda: b.drops[(JS, "size")] == 1, 10.0)
        too_big = Scan(angle_min=0.0, angle_step=0.001, ranges=np.ones(2 * MAX_PAYLOAD // 9), range_max=10.0)
        a.publisher("plant/scan").put(too_big)
        assert a.drops[("plant/scan", "send")] == 1
        a.publisher(JS).put(JointState(q=np.zeros(6), dq=np.zeros(6)))
        assert until(lambda: got == [1], 10.0), got
    finally:
        a.close()
        b.close()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_a_failing_callback_is_counted_and_delivery_goes_on():
    a, b = pair()
    try:
        assert b.wait_for_nodes(["a"], 10.0)
        seen: list[int] = []

        def flaky(m: JointState) -> None:
            seen.append(m.seq)
            if m.seq == 2:
                raise RuntimeError("node bug")

        b.subscribe(JS, flaky)
        assert a.wait_for_subscribers(JS, 10.0)
        pub = a.publisher(JS)
        for _ in range(4):
            pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))
        assert until(lambda: len(seen) == 4, 10.0)
        assert b.drops[(JS, "callback")] == 1
    finally:
        a.close()
        b.close()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_taken_port_bad_names_and_use_after_close_are_bus_errors():
    ep = tcp("127.0.0.1", free_port())
    a = ZenohBus(WallClock(), "a", robot="test", listen=[ep], connect=[])
    try:
        assert not a.wait_for_subscribers("plant/odom", 0.05)  # nobody listens
        with pytest.raises(BusError, match="cannot open"):
            ZenohBus(WallClock(), "a2", robot="test", listen=[ep], connect=[])
        for bad in ("", "x/y", "x*"):
            with pytest.raises(BusError):
                ZenohBus(WallClock(), bad, robot="test", listen=[], connect=[])
        pub = a.publisher(JS)
        a.close()
        a.close()  # idempotent
        with pytest.raises(BusError):
            pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))
        with pytest.raises(BusError):
            a.latest("plant/odom")
    finally:
        a.close()


# ---------------------------------------------------------------- two processes

class Child:
    """tests/common/zenoh_child.py in its own process; killed on the way out whatever happens."""

    def __init__(self, node: str, listen: list[str], connect: list[str], *flags: str) -> None:
        self.proc = subprocess.Popen([sys.executable, str(CHILD), node, json.dumps(listen), json.dumps(connect),
                                      *flags], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)

    def expect(self, line: str) -> None:
        assert self.proc.stdout is not None
        got = self.proc.stdout.readline().strip()
        assert got == line, f"child said {got!r}, rc {self.proc.poll()}"

    def finish(self, timeout: float = 20.0) -> int:
        """Close its stdin (it then returns from main) and wait for it to exit."""
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        return self.proc.wait(timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


@pytest.fixture
def children():
    started: list[Child] = []
    yield lambda *a: started.append(Child(*a)) or started[-1]
    for c in started:
        c.kill()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_messages_cross_processes_garbage_is_counted_and_exit_is_seen(children):
    port = free_port(span=2)
    here, there = tcp("127.0.0.1", port), tcp("127.0.0.1", port + 1)
    bus = ZenohBus(WallClock(), "listener", robot="test", listen=[here], connect=[there])
    try:
        slot = bus.latest(JS)
        seqs: list[int] = []
        bus.subscribe(JS, lambda m: seqs.append(m.seq))
        child = children("talker", [there], [here], "--garbage", "--n", "50")
        assert bus.wait_for_nodes(["talker"], 20.0), "the child's liveliness token never appeared"
        child.expect("sent")
        assert until(lambda: len(seqs) >= 50, 10.0), seqs
        assert seqs[:50] == list(range(1, 51)), seqs  # in order, none lost, none from the garbage
        assert slot.value.sender == "talker"
        assert until(lambda: bus.drops[(JS, "version")] == 1, 10.0), bus.drops
        assert bus.drops[(JS, "format")] == 1 and bus.drops[(JS, "nonfinite")] == 1, bus.drops
        assert child.finish() == 0  # it returns without closing its bus: the exit hook closes it
        assert bus.wait_for_nodes(["talker"], 10.0, alive=False)
        time.sleep(0.2)  # samples already queued on our side drain
        n = slot.count
        time.sleep(0.3)
        assert slot.count == n  # and then nothing more: the talker is gone
    finally:
        bus.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_killed_peer_is_lost_and_its_restart_is_heard_at_once(children):
    port = free_port(span=len(MESH_NODES))
    arm_listen, arm_connect = mesh_endpoints("arm", port=port)
    plant_listen, plant_connect = mesh_endpoints("plant", port=port)
    bus = ZenohBus(WallClock(), "arm", robot="test", listen=arm_listen, connect=arm_connect)
    try:
        slot = bus.latest(JS)
        first = children("plant", plant_listen, plant_connect, "--n", "300", "--wait", "arm")
        first.expect("sent")
        assert until(lambda: slot.count >= 300, 10.0)
        last_seq = slot.value.seq
        first.kill()  # SIGKILL: no goodbye
        assert bus.wait_for_nodes(["plant"], 10.0, alive=False)
        second = children("plant", plant_listen, plant_connect, "--n", "20", "--wait", "arm", "--close")
        assert bus.wait_for_nodes(["plant"], 20.0), "the restarted plant never came back"
        second.expect("sent")
        assert until(lambda: slot.value.seq < last_seq and slot.count >= 300 + 10, 10.0), \
            "the restarted sender's messages were refused as old"
        assert not bus.drops.get((JS, "reordered"))
        assert second.finish() == 0
    finally:
        bus.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_restarted_process_is_heard_at_once_and_its_predecessors_late_copies_never(children):
    """Two real processes of one node in turn, the second started after the first was SIGKILLed. The receiver's
    liveliness reset is switched off, so only the header decides (as when the old token outlives the process:
    a hung process's lease, a route the token takes elsewhere): the new process's first messages, numbered from 1
    and stamped on its own clock, are accepted at once; copies of the old process's messages put again
    afterwards, numbered ahead of the new stream, are refused as old_incarnation and do not disturb it."""
    port = free_port()
    here = tcp("127.0.0.1", port)
    bus = ZenohBus(WallClock(), "listener", robot="test", listen=[here], connect=[])
    bus._alive._on_gone = None  # no liveliness reset: the incarnation alone must tell
    old: list[bytes] = []
    capture = bus.session.declare_subscriber(key_expr("test", JS), lambda smp: old.append(smp.payload.to_bytes()))
    try:
        got: list[JointState] = []
        bus.subscribe(JS, got.append)
        first = children("plant", [], [here], "--n", "50", "--wait", "listener")
        first.expect("sent")
        time.sleep(5.0)  # it goes on publishing at 50 Hz: its stamps grow well past the new process's first ones
        first.kill()
        capture.undeclare()
        assert until(lambda: len(got) >= 100, 10.0), len(got)
        time.sleep(0.2)
        n1, last1 = len(got), got[-1]
        second = children("plant", [], [here], "--n", "50", "--wait", "listener")
        second.expect("sent")
        assert until(lambda: len(got) >= n1 + 50, 10.0), \
            f"the restarted process's messages were refused: {bus.drops}, {len(got) - n1} of 50 accepted"
        assert [m.seq for m in got[n1:n1 + 50]] == list(range(1, 51)) and not bus.drops, bus.drops
        inc2 = got[n1].inc
        assert inc2 > last1.inc and bus.restarts[JS] == 1
        for data in old[-3:]:  # late copies of the old process's last messages (numbered far ahead of the new)
            bus.session.put(key_expr("test", JS), data)
        time.sleep(0.5)
        assert last1.seq > 100 and bus.drops[(JS, "old_incarnation")] == 3, bus.drops
        tail = got[n1:]
        assert all(m.inc == inc2 for m in tail), "a copy of the old process was accepted"
        assert [m.seq for m in tail] == list(range(1, len(tail) + 1)), "the new process's stream was disturbed"
        assert not bus.drops.get((JS, "reordered")) and bus.link_counts()[f"{JS}:restarts"] == 1
        assert second.finish() == 0
    finally:
        bus.close()


@pytest.mark.integration
def test_an_outside_default_client_on_a_nodes_port_is_counted_and_a_remanip_joiner_is_not(monkeypatch):
    """A mesh member counts the sessions that link to its own port and are no remanip process."""
    import zenoh

    import common.zenoh_bus as zb

    monkeypatch.setattr(zb, "OUTSIDE_GRACE_S", 1.5)
    port = free_port(span=2)
    node = ZenohBus(WallClock(), "plant", robot="outsidetest", listen=[tcp("127.0.0.1", port)], connect=[])
    joiner = ZenohBus(WallClock(), "tool", robot="outsidetest", listen=[], connect=[tcp("127.0.0.1", port)])
    try:
        assert node.link_counts()["zenoh:outside_links"] == 0
        assert "zenoh:outside_links" not in joiner.link_counts()  # listens on nothing: nobody links to it
        time.sleep(2.5)  # past the grace: the joiner holds its zid token, so it is not counted
        assert node.link_counts()["zenoh:outside_links"] == 0
        cfg = zenoh.Config()  # Zenoh's defaults
        cfg.insert_json5("connect/endpoints", json.dumps([tcp("127.0.0.1", port)]))
        with zenoh.open(cfg):
            assert until(lambda: node.link_counts()["zenoh:outside_links"] == 1, 6.0), node.link_counts()
    finally:
        joiner.close()
        node.close()
