"""The topic table (common/topics.py) against the code: the nodes and the telemetry bridge, built by the one
factory and run in-process for a few simulated seconds, subscribe to what the table says they receive and publish
its topics at its rates; and every copy that derives from it agrees."""

from __future__ import annotations

import pytest

from common import topics as T
from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.messages import TOPICS
from common.node import run_virtual

RUN_S = 4.0  #: [s] simulated


@pytest.fixture(scope="module")
def run():
    from deploy.factory import make_node
    from deploy.scenarios import resolve
    from deploy.telemetry.bridge import Sink, TelemetryBridge

    sc = resolve("tracking")  # every topic on: base/pose_est needs [localisation] landmarks
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    nodes = {k: make_node(k, clock, hub.view(k), sc) for k in T.NODES}
    nodes[T.TELEMETRY] = TelemetryBridge(clock, hub.view(T.TELEMETRY), sc, Sink())
    run_virtual(clock, list(nodes.values()), RUN_S)
    sent = {k: n.bus.link_counts() for k, n in nodes.items()}  # before the final safe commands of stop()
    for n in nodes.values():
        n.stop()
    return sc, hub, nodes, sent


def test_the_table_covers_every_topic_of_the_codec():
    assert [t.key for t in T.TABLE] == list(TOPICS)
    assert all(t.publisher == t.key.split("/")[0] for t in (*T.TABLE, *T.HEALTH))
    assert set(T.HOST) == {*T.NODES, T.TELEMETRY}


def test_every_process_receives_exactly_what_the_table_says(run):
    _, _, nodes, _ = run
    for name, node in nodes.items():
        wants = {t for t in [*TOPICS, *(h.key for h in T.HEALTH)] if node.bus.wants(t)}
        health = {h.key for h in T.HEALTH if name in h.all_receivers}
        assert wants == set(T.subscriptions(name)) | health, name


def test_every_topic_is_published_by_its_node_at_its_rate(run):
    sc, hub, nodes, counts = run
    for t in T.TABLE:
        sent = counts[t.publisher].get(f"{t.key}:sent", 0)
        assert sent > 0 and all(f"{t.key}:sent" not in c for k, c in counts.items() if k != t.publisher), t.key
        hz = getattr(sc.params.rates, t.rate)
        assert abs(sent - hz * RUN_S) <= 0.05 * hz * RUN_S + 1, (t.key, sent / RUN_S, hz)
    assert {t.key: t.nominal_hz for t in T.TABLE} == {
        "plant/joint_state": 1000.0, "arm/joint_torque": 1000.0, "plant/odom": 5.0, "plant/scan": 10.0,
        "arm/gripper_ref": 65.0, "base/cmd_vel": 2.0, "base/pose_est": 5.0, "plant/truth": 65.0}  # docs/design.md


def test_what_crosses_the_inter_host_link():
    assert [t.key for t in T.TABLE if t.crosses_hosts] == [
        "plant/odom", "plant/scan", "arm/gripper_ref", "base/cmd_vel", "base/pose_est", "plant/truth"]
    assert T.cross_host_inputs() == ("plant/odom", "plant/scan", "arm/gripper_ref", "base/cmd_vel", "base/pose_est")
    assert T.hosted("rt") == ("plant", "arm") and T.hosted("linux") == ("base", "telemetry")


def test_the_copies_derive_from_the_table():
    from deploy.factory import CROSS_HOST_TOPICS
    from deploy.faults.check import RECEIVERS, SLOW_TOPICS
    from deploy.run.secure import ACCESS
    from deploy.run.topology import LINUX_HOST, RT_HOST
    from deploy.soak.checks import RECEIVERS as SOAK_RECEIVERS
    from deploy.soak.checks import TELEMETRY_RECEIVES

    assert CROSS_HOST_TOPICS == T.cross_host_inputs()
    assert (RT_HOST, LINUX_HOST) == (T.hosted("rt"), T.hosted("linux"))
    for t in (*T.TABLE, *T.HEALTH):
        assert set(RECEIVERS[t.key]) == set(t.all_receivers)
    assert SOAK_RECEIVERS == {t.key: t.receivers for t in T.TABLE}
    assert set(TELEMETRY_RECEIVES) == {t.key for t in T.TABLE if t.telemetry}
    # the loss judged by the fault checks: the slow links (no 1 kHz stream between plant and arm)
    assert SLOW_TOPICS == {"plant/odom": ("base",), "plant/scan": ("base",), "arm/gripper_ref": ("base",),
                           "base/cmd_vel": ("plant",), "base/pose_est": ("arm",)}
    for n in T.NODES:  # a node publishes its own topics and subscribes to what it receives
        pubs, subs = ACCESS[n]
        assert pubs == (f"{n}/*",) and set(subs) == {t.key for t in T.TABLE if n in t.receivers}
