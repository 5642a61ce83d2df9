"""The soak's ping-pong floor (deploy/run/floors.py): two real processes over a real Zenoh mesh. A pair
that cannot run (here: its ports taken since they were chosen) is tried again on fresh ports, and says why; one
that keeps failing raises with every try's reason."""

from __future__ import annotations

import socket

import pytest

from common.zenoh_config import LOOPBACK, free_port
from deploy.run import floors

pytestmark = pytest.mark.integration


def _hold(port: int, span: int) -> list[socket.socket]:
    held = []
    for k in range(span):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.bind((LOOPBACK, port + k))
        s.listen()
        held.append(s)
    return held


@pytest.mark.timeout(120)
def test_a_pair_whose_ports_were_taken_is_tried_again_on_fresh_ones_and_says_why():
    port = free_port(span=2)
    held = _hold(port, 2)
    try:
        res = floors.run_pingpong(1.0, port=port)
    finally:
        for s in held:
            s.close()
    assert res["tries"] == 2 and len(res["failed"]) == 1
    assert "Address already in use" in res["failed"][0] and str(port) in res["failed"][0]
    assert res["rtt"]["n"] > 0 and res["echoed"] and res["echoed"] >= res["rtt"]["n"]


@pytest.mark.timeout(120)
def test_a_floor_that_keeps_failing_raises_with_every_reason(monkeypatch):
    port = free_port(span=2)
    held = _hold(port, 2)
    monkeypatch.setattr("common.zenoh_config.free_port", lambda host=LOOPBACK, span=1: port)  # every try: taken
    try:
        with pytest.raises(RuntimeError, match=f"failed {floors.PINGPONG_TRIES} times") as e:
            floors.run_pingpong(1.0, port=port)
    finally:
        for s in held:
            s.close()
    assert str(e.value).count("Address already in use") >= floors.PINGPONG_TRIES
