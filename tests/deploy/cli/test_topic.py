"""``remanip topic list|echo|hz`` and ``remanip top`` against a real ``remanip run`` (real processes, real Zenoh),
which they find through its run file (no --port given)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
import uuid

import pytest

from deploy.run import runfile
from deploy.run.topology import CLI

pytestmark = pytest.mark.integration


def remanip(args: list[str], env: dict, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + args, env=env, capture_output=True, text=True, timeout=timeout)


def retry(args: list[str], env: dict, ok, attempts: int = 3) -> subprocess.CompletedProcess:
    """A late joiner sometimes gets no plant data on this machine (issue 20, being fixed apart): retry."""
    for _ in range(attempts):
        r = remanip(args, env)
        if ok(r):
            return r
    return r


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """`remanip run -s line` (no --port: random ports, no --record) of a random robot, found by its run file."""
    d = tmp_path_factory.mktemp("topic")
    env = {**os.environ, "REMANIP_RUN_DIR": str(d / "runs"), "PYTHONUNBUFFERED": "1"}
    robot = f"t{uuid.uuid4().hex[:8]}"
    log = open(d / "run.log", "wb")
    p = subprocess.Popen(CLI + ["run", "-s", "line", "--robot", robot, "--no-rt", "--duration", "240"], env=env,
                         stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 120
    while "all alive" not in (d / "run.log").read_text():
        assert p.poll() is None and time.monotonic() < deadline, (d / "run.log").read_text()
        time.sleep(0.2)
    yield robot, env, d
    os.killpg(p.pid, signal.SIGINT)
    p.wait(60)
    log.close()
    assert not (d / "runs" / f"{robot}.json").exists(), "the run file is removed at exit"


def test_the_run_file_names_the_run(running):
    robot, env, d = running
    rec = json.loads((d / "runs" / f"{robot}.json").read_text())
    assert rec["robot"] == robot and rec["attach_args"][0] == "--port" and rec["kind"] == "loopback mesh"


def test_topic_hz_measures_the_joint_state_rate(running):
    robot, env, _ = running
    r = retry(["topic", "hz", "plant/joint_state", "--robot", robot, "--duration", "3"], env,
              lambda r: r.returncode == 0)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"joining the run of {robot}" in r.stderr
    m = re.search(r"plant/joint_state: ([\d.]+) Hz over ([\d.]+) s \((\d+) messages", r.stdout)
    assert m, r.stdout
    hz, n = float(m.group(1)), int(m.group(3))
    assert n > 100 and hz > 100  # 1 kHz nominal; this shared machine's load only lowers it


def test_topic_echo_prints_decoded_messages(running):
    robot, env, _ = running
    r = retry(["topic", "echo", "base/cmd_vel", "--robot", robot, "-n", "2", "--duration", "20", "--json"], env,
              lambda r: r.returncode == 0)
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert len(lines) == 2, r.stdout + r.stderr
    for m in lines:
        assert m["sender"] == "base" and {"vx", "vy", "omega", "seq", "stamp"} <= set(m)
    assert lines[1]["seq"] > lines[0]["seq"]
    # the default: a block per message, its stamp as seconds since the run started (the run file's start)
    r = retry(["topic", "echo", "base/cmd_vel", "--robot", robot, "-n", "1", "--duration", "20"], env,
              lambda r: r.returncode == 0)
    head, *fields = r.stdout.strip().splitlines()
    m = re.fullmatch(r"base/cmd_vel #\d+ from base at ([\d.]+) s since the run started", head)
    assert m and 0 < float(m.group(1)) < 600, r.stdout
    assert [f.split()[0] for f in fields] == ["vx", "vy", "omega", "t_odom"], r.stdout
    assert [f.split()[-1] for f in fields] == ["m/s", "m/s", "rad/s", "s"], r.stdout  # each with its unit


def test_topic_list_shows_the_topics_and_nodes(running):
    robot, env, _ = running
    topics = ("plant/joint_state", "arm/joint_torque", "base/cmd_vel", "plant/health", "arm/health")
    r = retry(["topic", "list", "--robot", robot, "--duration", "3"], env,
              lambda r: all(t in r.stdout for t in topics))
    assert "nodes alive: " in r.stdout and all(n in r.stdout for n in ("arm", "base", "plant"))
    for topic in topics:
        assert topic in r.stdout, r.stdout


def test_top_once_lists_every_node_with_its_tasks(running):
    robot, env, _ = running
    r = retry(["top", "--once", "--robot", robot, "--timeout", "20"], env, lambda r: r.returncode == 0)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = {}
    node = None
    for line in r.stdout.splitlines():
        if not line.startswith("│"):
            continue
        cells = [c.strip() for c in line.strip()[1:-1].split("│")]
        if len(cells) >= 3 and cells[2] and cells[2] != "task":
            node = cells[0] or node
            rows.setdefault(node, []).append(cells[2])
    assert {"plant", "arm", "base"} <= set(rows), r.stdout
    assert {"step", "truth", "scan", "odom"} <= set(rows["plant"])
    assert "cart" in rows["arm"] and "step" in rows["base"]


def test_unknown_topic_is_a_one_line_error(running):
    robot, env, _ = running
    r = remanip(["topic", "hz", "plant/nothing", "--robot", robot], env)
    assert r.returncode == 2 and r.stderr.startswith("error: unknown topic 'plant/nothing'")


def test_no_run_joins_the_default_port(tmp_path):
    env = {**os.environ, "REMANIP_RUN_DIR": str(tmp_path)}
    r = remanip(["topic", "list", "--robot", f"none{uuid.uuid4().hex[:6]}", "--duration", "0.5"], env)
    assert r.returncode == 1 and "the default mesh port 7447" in r.stderr
    assert runfile.DEFAULT_PORT == 7447
