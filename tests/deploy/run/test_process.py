"""One node as one OS process (deploy/run/process.py): real processes, a real Zenoh mesh on random loopback ports.

A probe in the test process joins the mesh as a non-member (it connects to every member port) and
watches liveliness tokens and messages.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from common.clock import WallClock
from common.errors import BusError
from common.zenoh_bus import ZenohBus
from common.zenoh_config import free_port
from deploy.run.process import ZENOH_DIR, BusOptions, resolve_profile
from deploy.run.topology import CLI

pytestmark = pytest.mark.integration


def start(*args: str, log: Path, env: dict | None = None) -> subprocess.Popen:
    with open(log, "ab") as out:
        return subprocess.Popen(CLI + list(args), stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env, start_new_session=True)


def stop(p: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
    if p.poll() is None:
        p.send_signal(sig)
    try:
        return p.wait(timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def cli(*args: str, env: dict | None = None, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(args), capture_output=True, text=True, env=env, timeout=timeout,
                          stdin=subprocess.DEVNULL)


# ---------------------------------------------------------------- profiles and options (no processes)

def test_shipped_profiles_resolve_by_name_and_unknown_ones_are_refused(tmp_path):
    assert resolve_profile("two_host/node") == ZENOH_DIR / "two_host" / "node.json5"
    assert resolve_profile("two_host/router_rt.json5") == ZENOH_DIR / "two_host" / "router_rt.json5"
    own = tmp_path / "mine.json5"
    own.write_text('{ mode: "peer" }')
    assert resolve_profile(own) == own
    with pytest.raises(BusError, match="two_host/router_linux"):  # the message lists what is shipped
        resolve_profile("no_such_profile")


def test_the_two_host_routers_queue_16_batches_of_data():
    """Both routers of the two-host profile keep 16 data batches per link (with Zenoh's default 2, 6 of 20 late joins
    got every topic whole, with 16, 16 of 20: docs/reliability.md, "A late joiner got nothing")."""
    import zenoh

    for name in ("router_rt", "router_linux"):
        cfg = zenoh.Config.from_file(str(resolve_profile(f"two_host/{name}")))
        assert cfg.get_json("transport/link/tx/queue/size/data") == "16", name
        assert cfg.get_json("transport/link/tx/lease") == "3000", name


def test_nothing_the_two_host_profile_sends_or_forwards_is_express():
    """The two-host profile's transport is Zenoh's queued one, where an express message takes a transmit batch of its
    own: a queue held up for a moment filled after 2 messages at a node and 16 at a router, and Zenoh dropped the rest
    after 1 ms (2 to 4 % of the plant's streams to a late joiner). So every publication of a node's profile is
    overridden to not express (remanip's bus declares them express), every message a router forwards too, whoever
    published it, and batching has no time limit (a batch goes out as soon as the transmit thread is free):
    docs/reliability.md, "A late joiner got nothing". Fails on the old files (express, batching time limit 1 ms)."""
    import json

    import zenoh

    for name in ("node", "router_rt", "router_linux"):
        cfg = zenoh.Config.from_file(str(resolve_profile(f"two_host/{name}")))
        assert json.loads(cfg.get_json("transport/link/tx/queue/batching")) == {"enabled": True, "time_limit": 0}, name
        assert cfg.get_json("transport/link/tx/lease") == "3000", name
        if name == "node":
            rules = json.loads(cfg.get_json("qos/publication"))
            assert [(r["key_exprs"], r["config"]["express"]) for r in rules] == [(["remanip/**"], False)]
        else:
            rules = json.loads(cfg.get_json("qos/network"))
            assert len(rules) == 1, name
            r = rules[0]
            assert r["overwrite"]["express"] is False and r["flows"] == ["egress"], name
            assert {"put", "delete"} <= set(r["messages"]), name
            # on every link, every key, every message whatever its QoS: no filter narrows it
            assert all(r[k] is None for k in ("zids", "interfaces", "link_protocols", "key_exprs", "qos",
                                              "payload_size")), name


def test_bus_options_round_trip_through_the_command_line():
    from typer.testing import CliRunner

    from deploy.cli import app

    opts = BusOptions(robot="r2", profile="two_host/node", port=23456, connect=("tcp/127.0.0.1:1",), lowlatency=True)
    argv = opts.argv()
    assert argv[argv.index("--port") + 1] == "23456" and argv[argv.index("--connect") + 1] == "tcp/127.0.0.1:1"
    # the node command accepts exactly these options (a bad profile would fail later, at open)
    res = CliRunner().invoke(app, ["base", "--scenario", "no_such_scenario", *argv])
    assert res.exit_code == 2 and "no_such_scenario" in res.output


# ---------------------------------------------------------------- real processes

@pytest.mark.timeout(180)
def test_nodes_as_processes_hold_tokens_publish_health_and_stop_safely(tmp_path):
    """plant, arm and base as three processes: alive, health from each, and on SIGTERM each sends its final safe
    command (the arm: brakes; the plant: braked joint state; the base: zero velocity), drops its token, exits 0."""
    port = free_port(span=4)
    common = ["--scenario", "line", "--port", str(port), "--wait-for", "plant,arm,base"]
    procs = {k: start(k, *common, log=tmp_path / f"{k}.log") for k in ("plant", "arm", "base")}
    probe = ZenohBus(WallClock(), "probe", port=port)
    try:
        torques: list = []
        probe.subscribe("arm/joint_torque", torques.append)
        health = {k: probe.latest(f"{k}/health") for k in procs}
        js, cmd = probe.latest("plant/joint_state"), probe.latest("base/cmd_vel")
        assert probe.wait_for_nodes(procs, timeout=90), (probe.alive_nodes(), _logs(tmp_path))
        deadline = time.monotonic() + 30
        while not all(s.count >= 2 for s in health.values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert all(s.count >= 2 for s in health.values()), {k: s.count for k, s in health.items()}
        assert "step" in health["plant"].value.tasks and "cart" in health["arm"].value.tasks
        while not any(not m.brake for m in torques[-50:]) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert any(not m.brake for m in torques), "the arm never drove the joints"

        assert stop(procs["arm"]) == 0
        time.sleep(0.3)
        assert torques[-1].brake and not torques[-1].tau.any(), "the arm's last command is not brakes + zero torque"
        assert probe.wait_for_nodes(["arm"], timeout=10, alive=False), "the arm's token outlived it"

        n_cmd = cmd.count
        assert stop(procs["base"]) == 0
        time.sleep(0.3)
        assert cmd.count > n_cmd and cmd.value.vx == 0 and cmd.value.vy == 0 and cmd.value.omega == 0

        assert stop(procs["plant"]) == 0
        time.sleep(0.3)
        assert js.value.braked
        assert probe.wait_for_nodes(procs, timeout=10, alive=False)
    finally:
        probe.close()
        for p in procs.values():
            stop(p, signal.SIGKILL)
    for k in procs:
        text = (tmp_path / f"{k}.log").read_text()
        assert "stopped by SIGTERM" in text and "final safe command sent" in text and "Traceback" not in text


@pytest.mark.timeout(120)
def test_a_node_waits_for_its_peers_and_a_second_signal_is_not_needed(tmp_path):
    """--wait-for holds the loop (alive token up, no health) until the peers are ready; SIGINT there exits 0."""
    port = free_port(span=4)
    p = start("base", "--scenario", "line", "--port", str(port), "--wait-for", "plant", log=tmp_path / "base.log")
    probe = ZenohBus(WallClock(), "probe", port=port)
    try:
        health = probe.latest("base/health")
        assert probe.wait_for_nodes(["base"], timeout=60), _logs(tmp_path)
        time.sleep(2.5)  # more than two health periods
        assert health.count == 0, "the node ran before its peer was alive"
        assert stop(p, signal.SIGINT) == 0
    finally:
        probe.close()
        stop(p, signal.SIGKILL)
    text = (tmp_path / "base.log").read_text()
    assert "waiting for plant" in text and "stopped by SIGINT before starting" in text


@pytest.mark.timeout(120)
def test_duration_ends_the_process_and_a_taken_port_is_a_clear_error(tmp_path):
    port = free_port(span=4)
    p = start("base", "--scenario", "line", "--port", str(port), "--duration", "4", log=tmp_path / "a.log")
    try:
        probe = ZenohBus(WallClock(), "probe", port=port)
        try:
            assert probe.wait_for_nodes(["base"], timeout=60), _logs(tmp_path)
        finally:
            probe.close()
        second = cli("base", "--scenario", "line", "--port", str(port))
        assert second.returncode == 2 and "error:" in second.stderr and str(port + 2) in second.stderr
        assert "Traceback" not in second.stderr
        assert p.wait(60) == 0
    finally:
        stop(p, signal.SIGKILL)
    assert "at the end of its duration" in (tmp_path / "a.log").read_text()


@pytest.mark.timeout(120)
def test_a_node_dies_with_the_process_that_started_it(tmp_path):
    """--parent-pid: SIGKILL of the parent (a launcher) makes the kernel stop the node; it exits cleanly."""
    port = free_port(span=4)
    log = tmp_path / "base.log"
    parent = subprocess.Popen([sys.executable, "-c", (
        "import os, subprocess, sys, time\n"
        f"cmd = {CLI!r} + ['base', '--scenario', 'line', '--port', '{port}', '--parent-pid', str(os.getpid())]\n"
        f"p = subprocess.Popen(cmd, stdout=open({str(log)!r}, 'ab'), stderr=subprocess.STDOUT)\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(120)\n")], stdout=subprocess.PIPE, text=True)
    child = psutil.Process(int(parent.stdout.readline()))
    try:
        probe = ZenohBus(WallClock(), "probe", port=port)
        try:
            assert probe.wait_for_nodes(["base"], timeout=60), _logs(tmp_path)
        finally:
            probe.close()
        parent.kill()
        parent.wait()
        child.wait(timeout=20)
    finally:
        if child.is_running():
            child.kill()
    assert "stopped by SIGTERM" in log.read_text()


def test_spawn_without_a_display_says_so_and_does_not_hang():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    t0 = time.monotonic()
    res = cli("telemetry", "--spawn", "--scenario", "line", env=env)
    assert res.returncode == 2 and "no display" in res.stderr
    assert "--serve" in res.stderr and "--save" in res.stderr
    run = cli("run", "--scenario", "line", "--viewer", "spawn", env=env)
    assert run.returncode == 2 and "no display" in run.stderr
    assert time.monotonic() - t0 < 50


def test_router_command_refuses_a_profile_that_is_not_a_router():
    res = cli("router", "--profile", "two_host/node")
    assert res.returncode == 2 and "router" in res.stderr and "client" in res.stderr


def test_telemetry_needs_a_destination():
    res = cli("telemetry", "--scenario", "line")
    assert res.returncode == 2 and "--save" in res.stderr


def _logs(d: Path) -> str:
    return "\n".join(f"--- {f.name}\n{f.read_text()}" for f in sorted(d.glob("*.log")))
