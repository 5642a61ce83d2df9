"""``remanip run``: the distributed system as real processes over real Zenoh (no mocks), judged from its recording.

- the paper scenario runs to completion in real time, its recording passes the in-process run's assertions
  (tests/deploy/test_simulate.py: completed, R_L kept, bounded error) and its end state is within
  END_TOLERANCE of the in-process run of the same scenario;
- a second telemetry bridge attached to the running paper run records it;
- the two-host profile on loopback (two routers) runs, a bridge attaches through the "linux" router, a
  SIGKILLed node is restarted under ``--restart on-failure``, and Ctrl-C (SIGINT) stops it all cleanly:
  exit 0, no process left behind (a repeating path, so only the signal ends the run);
- a node that cannot start stops the run with exit 3.

Every .rrd passes ``rerun rrd verify``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from common.topics import TABLE
from common.zenoh_config import free_port
from deploy.run.topology import CLI, SPAN
from deploy.scenarios import resolve
from deploy.simulate import simulate
from deploy.telemetry.recording import read_all

pytestmark = pytest.mark.integration

#: end state of a distributed run against the in-process run of the same scenario (docs/operations.md): the two
#: differ by the real machine's timing (stalls, message latency), so the base can settle a little elsewhere
END_TOLERANCE = {"base_xy_m": 0.10, "s": 1e-6, "t_completed_s": 10.0}
#: the true gripper error (metrics/gripper_error) of the distributed run against the in-process run's, relative
#: (docs/operations.md): RMS within 25 %, max within 15 % (ERROR_BOUND allows the in-process max + 16 %)
ERROR_TOLERANCE = {"rms": 0.25, "max": 0.15}
ERROR_BOUND = 0.06  #: [m] the in-process paper test's bound on the true gripper error
RERUN = Path(sys.executable).parent / "rerun"


class Proc:
    """A ``remanip ...`` process with its output in a file (never a pipe that could fill up)."""

    def __init__(self, args: list[str], log: Path) -> None:
        self.log = log
        with open(log, "wb") as out:
            self.p = subprocess.Popen(CLI + args, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, pattern: str, timeout: float, count: int = 1) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.text()
            if len(re.findall(pattern, text)) >= count:
                return text
            if self.p.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"{pattern!r} not seen (exit {self.p.poll()}):\n{self.text()}")

    def signal(self, sig: int) -> None:
        self.p.send_signal(sig)

    def wait(self, timeout: float) -> int:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise

    def kill(self) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait()


def alive_pids(text: str) -> dict[str, int]:
    """``name -> pid`` from the launcher's "  <name> alive   pid <pid>" lines."""
    return {m[0]: int(m[1]) for m in re.findall(r"^\s+(\w+)\s+alive\s+pid (\d+)", text, flags=re.M)}


def left_behind(launcher_pid: int, pids: dict[str, int]) -> list[str]:
    """Processes of a finished run still there: the children seen, and anything started by that launcher."""
    left = []
    for proc in psutil.process_iter(["pid", "cmdline", "status"]):
        cmd = proc.info["cmdline"] or []
        ours = proc.info["pid"] in pids.values() or ("--parent-pid" in cmd and str(launcher_pid) in cmd)
        if ours and proc.info["status"] != psutil.STATUS_ZOMBIE:
            left.append(" ".join(cmd))
    return left


def wait_no_leftovers(launcher_pid: int, pids: dict[str, int], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while left_behind(launcher_pid, pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left_behind(launcher_pid, pids), left_behind(launcher_pid, pids)


def verify_rrd(path: Path) -> None:
    res = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def series(data, entity):
    t, v = data[entity]
    return t, v[:, 0] if v.shape[1] == 1 else v


# ---------------------------------------------------------------- the paper experiment, distributed

@pytest.mark.timeout(420)
def test_paper_run_completes_in_real_time_and_agrees_with_the_in_process_run(tmp_path):
    """The full paper run; meanwhile a second telemetry bridge attaches to it for a few seconds and records."""
    sc = resolve("paper")
    ref = simulate(sc, record=tmp_path / "in-process")  # the same node classes on a virtual clock
    assert ref.completed
    ref_base = np.array(ref.nodes["plant"].world.truth().base[:2])
    ref_s = ref.nodes["arm"].s

    port = free_port(span=SPAN["mesh"])
    run_dir = tmp_path / "paper"
    run = Proc(["run", "--scenario", "paper", "--record", str(run_dir), "--port", str(port)], tmp_path / "run.log")
    attached = None
    try:
        run.wait_for(r"all alive after", 120)
        # the telemetry place of the mesh is taken by the run's own bridge: this one joins as a non-member
        attached = Proc(["telemetry", "--scenario", "paper", "--port", str(port), "--save", str(tmp_path / "att.rrd"),
                         "--duration", "5"], tmp_path / "attached.log")
        assert attached.wait(120) == 0, attached.text()
        code = run.wait(360)
    finally:
        run.kill()
        if attached is not None:
            attached.kill()
    out = run.text()
    assert code == 0, out
    pids = alive_pids(out)
    assert set(pids) - {"recorder"} == {"plant", "arm", "base", "telemetry", "gateway"}, out  # recorder: unwatched
    wait_no_leftovers(run.p.pid, pids)
    assert "path completed" in out and f"remanip report {run_dir}" in out

    assert "joining as telemetry-" in attached.text()
    verify_rrd(tmp_path / "att.rrd")
    t, s = series(read_all(tmp_path / "att.rrd"), "metrics/s")
    assert len(t) > 65 and s[-1] > s[0], "the attached bridge did not record the path advancing"

    rrd = run_dir / "telemetry.rrd"
    verify_rrd(rrd)
    data = read_all(rrd)
    summary = json.loads((run_dir / "summary.json").read_text())
    # completed, in real time: plant time advanced as fast as the wall clock
    t, s = series(data, "metrics/s")
    assert s.max() >= 1.0 - 1e-9 and summary["completed"], "s never reached 1"
    assert np.all(np.diff(s) >= -1e-12), "s went backwards"
    assert 0.8 < summary["real_time_factor"] < 1.25, summary["real_time_factor"]
    # clearance: the base never enters R_L of the obstacle after having been outside it
    _, clearance = series(data, "metrics/clearance")
    R_L = sc.params.paper.R_L
    outside = np.flatnonzero(clearance >= R_L)
    assert len(outside) and clearance[outside[0]:].min() >= R_L, clearance.min()
    assert clearance.min() < sc.params.paper.R_U, "the obstacle never acted"
    # bounded gripper error
    _, err = series(data, "metrics/gripper_error")
    assert err.max() < ERROR_BOUND, f"true gripper error reached {err.max():.3f} m"
    # end state against the in-process run
    base = np.array(summary["base_final"][:2])
    assert np.linalg.norm(base - ref_base) < END_TOLERANCE["base_xy_m"], (base, ref_base)
    assert abs(summary["s_final"] - ref_s) < END_TOLERANCE["s"]
    t_ref = ref.t_end - 1.0  # simulate stops SETTLE_S after the path is done
    assert abs(summary["t_completed"] - t_ref) < END_TOLERANCE["t_completed_s"], (summary["t_completed"], t_ref)
    # and the error figures: the gripper tracks the same way, not only ends in the same place
    for k in ("rms", "max"):
        got, want = summary[f"gripper_error_{k}"], ref.summary[f"gripper_error_{k}"]
        print(f"gripper_error_{k}: distributed {got:.5f} m, in-process {want:.5f} m, ratio {got / want:.3f}")
        assert abs(got / want - 1.0) <= ERROR_TOLERANCE[k], f"gripper error {k}: {got:.4f} m against {want:.4f} m"
    # and the report works on it as on an in-process recording
    from deploy.report.figures import make_report

    assert all(Path(f).is_file() for f in make_report(run_dir))
    check_bus_recording(run_dir)


def check_bus_recording(run_dir: Path) -> None:
    """The run's bus.mcap (deploy.bag), read with the mcap package's own reader: every topic of the run from its
    sender, and of the joint states at least what the plant's last health says it had sent by then."""
    import msgpack
    from mcap.reader import make_reader

    with open(run_dir / "bus.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {}
        for cid, ch in summary.channels.items():
            key = (ch.topic.removeprefix("remanip/xr4000/"), ch.metadata["sender"])
            counts[key] = summary.statistics.channel_message_counts[cid]
        last_health = None
        for _s, _c, msg in reader.iter_messages(topics=["remanip/xr4000/plant/health"]):
            last_health = msgpack.unpackb(msg.data, raw=False)
    want = {(t.key, t.publisher) for t in TABLE if t.in_use(resolve("paper").params)} | \
        {(f"{n}/health", n) for n in ("plant", "arm", "base", "telemetry")}
    assert want <= set(counts), sorted(want - set(counts))
    sent = last_health["counters"]["plant/joint_state:sent"]
    assert counts[("plant/joint_state", "plant")] >= 0.99 * sent, (counts, sent)


# ---------------------------------------------------------------- two hosts on loopback: attach, restart, Ctrl-C

@pytest.mark.timeout(240)
def test_two_host_run_survives_a_restart_records_an_attached_bridge_and_stops_cleanly_on_sigint(tmp_path):
    """Two routers on loopback; a bridge attaches through the "linux" router; the base, SIGKILLed, is restarted
    (--restart on-failure); SIGINT then stops everything: exit 0, nothing left, routers included."""
    port = free_port(span=SPAN["two_host"])
    run_dir = tmp_path / "loop"  # a repeating path: the run can only end by the signal
    run = Proc(["run", "--scenario", "loop", "--two-host", "--port", str(port), "--record", str(run_dir),
                "--restart", "on-failure", "--max-restarts", "2", "--status-every", "1"], tmp_path / "run.log")
    attached = None
    try:
        out = run.wait_for(r"all alive after", 120)
        pids = alive_pids(out)
        assert set(pids) - {"recorder"} == {"plant", "arm", "base", "telemetry", "gateway"}, out  # recorder: unwatched
        linux_router = f"tcp/127.0.0.1:{port + 2}"
        assert linux_router in out  # the attach hint names the "linux" host's router
        attached = Proc(["telemetry", "--scenario", "loop", "--zenoh", "two_host/node", "--connect", linux_router,
                         "--save", str(tmp_path / "att.rrd")], tmp_path / "attached.log")
        attached.wait_for(r"telemetry: running", 60)
        base_log = run_dir / "logs" / "base.log"
        # "alive" is the liveliness token, declared before the ready barrier: the base may still be waiting for
        # its peers; kill it only once it has run, so that the count below tells a restart from a late start
        deadline = time.monotonic() + 60
        while "base: running" not in base_log.read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert "base: running" in base_log.read_text(), base_log.read_text()
        os.kill(pids["base"], signal.SIGKILL)
        run.wait_for(r"base killed by SIGKILL: restarting \(1/2", 30)
        deadline = time.monotonic() + 60
        while base_log.read_text().count("base: running") < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(3.0)
        attached.signal(signal.SIGTERM)
        assert attached.wait(60) == 0, attached.text()
        run.signal(signal.SIGINT)
        code = run.wait(90)
    finally:
        run.kill()
        if attached is not None:
            attached.kill()
    out = run.text()
    assert code == 0, out
    assert "stopped by SIGINT" in out
    wait_no_leftovers(run.p.pid, pids)  # routers included: they carry --parent-pid too
    base_text = base_log.read_text()
    assert "---- start 2:" in base_text and base_text.count("base: running") == 2, base_text
    for rrd in (run_dir / "telemetry.rrd", tmp_path / "att.rrd"):
        verify_rrd(rrd)
        data = read_all(rrd)
        t, s = series(data, "metrics/s")
        assert len(t) > 65 and s[-1] > s[0], f"{rrd}: the path did not advance while recording"
        assert "state/base" in data and "metrics/gripper_error" in data
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["completed"] is False and summary["duration_s"] > 3.0


# ---------------------------------------------------------------- a node that cannot start

@pytest.mark.timeout(120)
def test_a_node_that_dies_at_start_up_stops_the_run_with_exit_3(tmp_path):
    """The base's mesh port is taken by a stranger: the base exits at once, the launcher shows its log, stops the
    others and exits 3, leaving nothing behind."""
    import socket

    port = free_port(span=SPAN["mesh"])
    stranger = socket.socket()  # bound, not listening: the base cannot bind, the others' connects are refused
    stranger.bind(("127.0.0.1", port + 2))
    run = Proc(["run", "--scenario", "line", "--port", str(port)], tmp_path / "run.log")
    try:
        code = run.wait(90)
    finally:
        run.kill()
        stranger.close()
    out = run.text()
    assert code == 3, out
    assert "base exited with status 2 during start-up" in out and "Address already in use" in out
    wait_no_leftovers(run.p.pid, {})
