"""A mesh member counts the sessions that link to its own port and are no remanip process (real Zenoh sessions)."""

from __future__ import annotations

import json
import time

import pytest
import zenoh

import common.zenoh_bus as zb
from common.clock import WallClock
from common.zenoh_config import free_port, tcp

pytestmark = pytest.mark.integration


def _until(cond, timeout: float = 6.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        time.sleep(0.05)
    return cond()


def test_an_outside_default_client_on_a_nodes_port_is_counted_and_a_remanip_joiner_is_not(monkeypatch):
    monkeypatch.setattr(zb, "OUTSIDE_GRACE_S", 0.5)
    port = free_port(span=2)
    node = zb.ZenohBus(WallClock(), "plant", robot="outsidetest", listen=[tcp("127.0.0.1", port)], connect=[])
    joiner = zb.ZenohBus(WallClock(), "tool", robot="outsidetest", listen=[], connect=[tcp("127.0.0.1", port)])
    try:
        assert node.link_counts()["zenoh:outside_links"] == 0
        assert "zenoh:outside_links" not in joiner.link_counts()  # listens on nothing: nobody links to it
        time.sleep(1.5)  # past the grace: the joiner holds its zid token, so it is not counted
        assert node.link_counts()["zenoh:outside_links"] == 0
        cfg = zenoh.Config()  # Zenoh's defaults
        cfg.insert_json5("connect/endpoints", json.dumps([tcp("127.0.0.1", port)]))
        with zenoh.open(cfg):
            assert _until(lambda: node.link_counts()["zenoh:outside_links"] == 1), node.link_counts()
    finally:
        joiner.close()
        node.close()
