"""The link relay (deploy/netsim/relay.py) as a child process on loopback, random ports: bytes intact and in order,
delay and stalls hold traffic back at least as long as asked, UDP loss drops about the share asked.

Only lower bounds on time are asserted (a busy machine can only make things later)."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest

from common.zenoh_config import free_port
from deploy.netsim.relay import RelayProcess

pytestmark = pytest.mark.integration  # every test runs the relay as a real process over loopback sockets


@pytest.fixture
def echo_servers():
    """A TCP and a UDP echo server on random loopback ports; yields (tcp_port, udp_port)."""
    tcp_port, udp_port = free_port(), free_port()
    srv = socket.create_server(("127.0.0.1", tcp_port))
    us = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    us.bind(("127.0.0.1", udp_port))
    stop = threading.Event()

    def tcp_loop() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            threading.Thread(target=_echo, args=(c,), daemon=True).start()

    def udp_loop() -> None:
        us.settimeout(0.2)
        while not stop.is_set():
            try:
                d, a = us.recvfrom(65536)
                us.sendto(d, a)
            except OSError:
                continue

    for fn in (tcp_loop, udp_loop):
        threading.Thread(target=fn, daemon=True).start()
    yield tcp_port, udp_port
    stop.set()
    srv.close()
    us.close()


def _echo(c: socket.socket) -> None:
    with c:
        while data := c.recv(65536):
            c.sendall(data)


@pytest.fixture
def relay(echo_servers):
    tcp_port, udp_port = echo_servers
    front_tcp, front_udp = free_port(), free_port()
    r = RelayProcess(tcp=[(f"127.0.0.1:{front_tcp}", f"127.0.0.1:{tcp_port}")],
                     udp=[(f"127.0.0.1:{front_udp}", f"127.0.0.1:{udp_port}")], seed=3)
    try:
        yield r, front_tcp, front_udp
    finally:
        r.close()
    assert r.proc.poll() is not None


def _roundtrip(c: socket.socket, data: bytes) -> float:
    t = time.monotonic()
    c.sendall(data)
    got = b""
    while len(got) < len(data):
        got += c.recv(65536)
    assert got == data
    return time.monotonic() - t


@pytest.mark.timeout(60)
def test_tcp_bytes_arrive_intact_in_order_and_no_earlier_than_the_delay(relay):
    r, port, _ = relay
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
        blob = os.urandom(300_000)
        _roundtrip(c, blob)
        r.command(delay=0.05, jitter=0.03)
        rtts = [_roundtrip(c, bytes([k]) * 100) for k in range(5)]
        assert min(rtts) >= 2 * 0.05, rtts  # one delay each way
        stream = b"".join(k.to_bytes(2, "big") for k in range(2000))
        for k in range(0, len(stream), 40):  # jitter must not reorder a byte stream
            c.sendall(stream[k:k + 40])
        got = b""
        while len(got) < len(stream):
            got += c.recv(65536)
        assert got == stream
    st = r.command(stats=True)["stats"]
    assert st["tcp_up_bytes_in"] == st["tcp_up_bytes_out"] == st["tcp_down_bytes_out"]


@pytest.mark.timeout(60)
def test_a_stall_holds_traffic_until_it_ends_then_releases_it(relay):
    r, port, _ = relay
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
        _roundtrip(c, b"warm")
        reply = r.command(stall=0.6)
        assert reply["stalled_for"] > 0.5
        assert _roundtrip(c, b"held") >= 0.55
        _roundtrip(c, b"free")  # released after the stall


@pytest.mark.timeout(60)
def test_udp_loss_drops_about_the_share_asked_both_ways(relay):
    r, _, port = relay
    r.command(loss=0.5)
    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    u.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    n, back = 400, 0
    for k in range(n):
        u.sendto(k.to_bytes(4, "big") * 500, ("127.0.0.1", port))
        if k % 10 == 9:
            time.sleep(0.005)  # no burst larger than the relay's receive buffer
    u.settimeout(0.5)
    try:
        while True:
            u.recvfrom(65536)
            back += 1
    except TimeoutError:
        pass
    st = r.command(loss=0.0, stats=True)["stats"]
    got = st["udp_up_in"]  # the kernel may drop a few before the relay reads them
    assert got > 0.9 * n and st["udp_up_lost"] + st["udp_up_out"] == got
    assert 0.38 * got < st["udp_up_lost"] < 0.62 * got  # binomial(n, 0.5): about +-4.8 sigma
    assert 0.1 * n < back < 0.4 * n  # about a quarter survive both ways
    u.sendto(b"after", ("127.0.0.1", port))
    u.settimeout(5)
    assert u.recvfrom(100)[0] == b"after"  # no loss once cleared
    u.close()


def test_a_bad_command_is_refused_and_the_relay_keeps_running(relay):
    r, port, _ = relay
    with pytest.raises(RuntimeError, match="loss"):
        r.command(loss=1.5)
    with pytest.raises(RuntimeError, match="delay"):
        r.command(delay=-1)
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
        _roundtrip(c, b"still here")
