"""Two hosts as network namespaces joined by a veth pair (deploy/netsim/netns.py): reachable over the link only, a
partition cuts it, and nothing is left behind. Skipped, with the reason, where namespaces cannot be made."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from deploy.netsim import netns

WHY = netns.unavailable()
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"network namespaces: {WHY}")

SERVER = ("import socket, sys; s = socket.create_server((sys.argv[1], 7460)); print('up', flush=True)\n"
          "while True:\n    c, _ = s.accept(); c.sendall(b'hello'); c.close()\n")
CLIENT = ("import socket, sys\ntry:\n"
          "    c = socket.create_connection((sys.argv[1], 7460), timeout=float(sys.argv[2]))\n"
          "    print(c.recv(10).decode())\nexcept OSError as e:\n    print('failed', type(e).__name__)\n")


def _listed() -> str:
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout


def _client(h: netns.TwoHosts, host: str, addr: str, timeout: float = 5.0) -> str:
    r = subprocess.run(h.argv(host, [sys.executable, "-c", CLIENT, addr, str(timeout)]), capture_output=True,
                       text=True, timeout=60)
    return r.stdout.strip()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_the_hosts_talk_over_the_link_only_and_a_partition_cuts_it():
    with netns.TwoHosts() as h:
        assert set(h.rt.ns.split("-")) & set(h.linux.ns.split("-"))  # one creator, one tag
        assert h.rt.ns in _listed() and h.linux.ns in _listed()
        server = subprocess.Popen(h.argv("linux", [sys.executable, "-c", SERVER, h.linux.addr]),
                                  stdout=subprocess.PIPE, text=True)
        try:
            assert server.stdout.readline().strip() == "up"
            assert server.pid in h.pids("linux") and server.pid not in h.pids("rt")
            assert _client(h, "rt", h.linux.addr) == "hello"
            assert _client(h, "rt", "127.0.0.1").startswith("failed")  # the other host's loopback is not ours
            h.link(False)
            assert not h.link_up()
            assert _client(h, "rt", h.linux.addr, timeout=1.0).startswith("failed")
            h.link(True)
            assert h.link_up()
            assert _client(h, "rt", h.linux.addr) == "hello"
        finally:
            server.kill()
            server.wait()
    assert h.rt.ns not in _listed() and h.linux.ns not in _listed()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_close_kills_what_still_runs_in_the_namespaces():
    h = netns.TwoHosts().create()
    p = subprocess.Popen(h.argv("rt", ["sleep", "600"]))
    try:
        # `ip netns exec` enters the namespace a moment after it starts: close() kills what runs *in* it, so wait
        # for that (seen in CI: closed first, the process was not yet listed, and ran on outside)
        deadline = time.monotonic() + 10.0
        while str(p.pid) not in subprocess.run(["ip", "netns", "pids", h.rt.ns], capture_output=True,
                                                text=True).stdout.split() and time.monotonic() < deadline:
            time.sleep(0.01)
        h.close()
        assert p.wait(10) == -9
        assert h.rt.ns not in _listed()
        h.close()  # idempotent
    finally:
        if p.poll() is None:
            p.kill()


def test_stale_namespaces_of_a_dead_creator_are_swept():
    with open("/proc/sys/kernel/pid_max") as f:
        dead = int(f.read()) + 1  # a pid the kernel never hands out
    name = f"{netns.PREFIX}{dead}-0-rt"
    subprocess.run(["ip", "netns", "add", name], check=True)
    try:
        assert name in netns.sweep_stale()
        assert name not in _listed()
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def test_an_unknown_host_is_a_clear_error():
    with pytest.raises(netns.NetnsError, match="rt or linux"):
        netns.TwoHosts().host("db")
