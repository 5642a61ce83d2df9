"""The gateway's relay over real Zenoh sessions in one process: a mesh publisher on the low-latency transport, the
gateway's two sessions, and an outside client with nothing but ``zenoh.Config()`` and the public endpoint."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh

from common.zenoh_config import LOOPBACK_PEER, free_port, tcp, zenoh_config
from deploy.run.gateway import PUBLIC, Relay, public_config, public_keys

ROBOT = "gwtest"


def _wait(cond, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_public_config_keeps_zenohs_default_transport_and_turns_shared_memory_off():
    cfg = public_config([tcp("127.0.0.1", free_port())])
    default = zenoh.Config()
    for key in ("transport/unicast/lowlatency", "transport/unicast/qos/enabled"):
        assert cfg.get_json(key) == default.get_json(key)  # what a default client negotiates to
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False
    assert json.loads(cfg.get_json("mode")) == PUBLIC["mode"]


def test_public_keys_are_the_topic_table_and_every_health():
    keys = public_keys()
    assert "plant/joint_state" in keys and "arm/joint_torque" in keys and "telemetry/health" in keys
    assert len(keys) == len(set(keys))


@pytest.fixture
def mesh_and_gateway():
    node_port, public_port = free_port(), free_port()
    node = zenoh.open(zenoh_config(None, [tcp("127.0.0.1", node_port)], []))  # a mesh node: low-latency peer
    mesh = zenoh.open(zenoh_config(None, [], [tcp("127.0.0.1", node_port)]))  # the gateway's mesh side
    public = zenoh.open(public_config([tcp("127.0.0.1", public_port)]))
    relay = Relay(mesh, public, ROBOT, public_keys())
    yield node, relay, tcp("127.0.0.1", public_port)
    relay.close()
    for s in (public, mesh, node):
        s.close()


@pytest.mark.integration
def test_a_default_client_gets_the_mesh_bytes_and_the_gateway_subscribes_only_while_it_listens(mesh_and_gateway):
    node, relay, endpoint = mesh_and_gateway
    assert LOOPBACK_PEER["transport/unicast/lowlatency"] is True  # the mesh side really is the other transport
    assert relay.active() == []  # nobody outside: nothing subscribed on the mesh
    pub = node.declare_publisher(f"remanip/{ROBOT}/plant/joint_state", express=True)
    cfg = zenoh.Config()  # Zenoh's defaults, plus only where to connect
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    client = zenoh.open(cfg)
    got: list[bytes] = []
    lock = threading.Lock()

    def on(sample):
        with lock:
            got.append(sample.payload.to_bytes())

    sub = client.declare_subscriber(f"remanip/{ROBOT}/**", on)
    try:
        assert _wait(lambda: "plant/joint_state" in relay.active()), relay.active()
        assert set(relay.active()) == set(public_keys())  # the wildcard matches every public publisher
        sent = [f"js {i}".encode() for i in range(200)]
        time.sleep(0.3)  # the mesh-side subscription reaches the node
        for data in sent:
            pub.put(data)
            time.sleep(0.001)
        assert _wait(lambda: len(got) >= len(sent)), len(got)
        with lock:
            assert got == sent  # unchanged bytes, in order, none lost
        assert relay.forwarded["plant/joint_state"] == len(sent)
    finally:
        sub.undeclare()
        client.close()
    assert _wait(lambda: relay.active() == []), relay.active()  # the client gone: the mesh subscriptions too
