"""The fault suite: the real distributed system (processes over Zenoh), each fault of deploy/faults/registry.py
injected and its safe behaviour judged from ground truth (plant/truth, the .rrd recording, health counters).

One system per layout serves every fault of that layout, in the catalogue's order (each fault must leave it
running; the runner heals what a failed one left). The two-host layouts run in network namespaces and are
skipped, with the reason, where those cannot be made (not root, no ip, a kernel without veth). The matrix of
every row run is printed at the end of the module (docs/reliability.md keeps one).

Long variants (a 15 s partition, ...) run with --runslow or REMANIP_LONG=1 (the root conftest.py).
"""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from common.scenario import load
from deploy.faults.check import Deadlines, Row
from deploy.faults.runner import FAULTS, matrix, recording_row, run_one
from deploy.faults.system import System
from deploy.netsim import netns

pytestmark = pytest.mark.integration
ROWS: list[Row] = []


def _long(config: pytest.Config) -> bool:
    return bool(config.getoption("--runslow"))  # or REMANIP_LONG=1: the root conftest.py


@pytest.fixture(scope="module", autouse=True)
def _print_matrix(request):
    yield
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    cm = request.config.pluginmanager.get_plugin("capturemanager")
    if ROWS and tr is not None and cm is not None:
        with cm.global_and_fixture_disabled():  # a teardown's output is captured (and dropped) otherwise
            tr.write_line("")
            tr.write_line(f"fault matrix ({sum(r.ok for r in ROWS)} of {len(ROWS)} rows hold):")
            for line in matrix(ROWS).splitlines():
                tr.write_line(line)


class Systems:
    """One running system at a time (three at once would starve each other's start on two CPUs): asking for
    another layout closes the current one. The module's teardown closes the last."""

    def __init__(self, tmp_path_factory) -> None:
        self.tmp = tmp_path_factory
        self.current: System | None = None
        self.failed: dict[str, str] = {}

    def get(self, layout: str) -> System:
        if self.current is not None and self.current.kind == layout:
            return self.current
        self.close()
        if layout in self.failed:
            pytest.fail(f"the {layout} system did not start: {self.failed[layout]}")
        if layout in ("tcp", "udp"):
            why = netns.unavailable()
            if why:
                pytest.skip(f"two-host faults need network namespaces: {why}")
        S = System(layout, workdir=self.tmp.mktemp(f"fault-{layout}"))
        try:
            S.start()
        except BaseException as e:
            self.failed[layout] = f"{type(e).__name__}: {e}"
            raise
        self.current = S
        return S

    def close(self) -> None:
        if self.current is not None:
            self.current.close()
            self.current = None


@pytest.fixture(scope="module")
def systems(tmp_path_factory):
    sy = Systems(tmp_path_factory)
    try:
        yield sy
    finally:
        sy.close()


def _params(layout: str) -> list:
    return [pytest.param(f.name, id=f.name.replace(" ", "_"), marks=[pytest.mark.slow] if f.long else [])
            for f in FAULTS.values() if f.layout == layout]


def _check(systems: Systems, name: str, config: pytest.Config) -> None:
    f = FAULTS[name]
    if f.long and not _long(config):  # before a system of its layout is started for it
        pytest.skip("long variant: run with --runslow or REMANIP_LONG=1")
    S = systems.get(f.layout)
    row = run_one(S, f, Deadlines.of(load(S.scenario)))
    ROWS.append(row)
    assert all(p.running() for p in S.procs.values()), "the runner did not leave the system running"
    if f.known and not row.ok:
        pytest.xfail(f"known defect (reported): {f.known}; {'; '.join(row.problems[:-1])}")
    assert row.ok, f"{name}: {'; '.join(row.problems)}\n  observed: {row.observed}\n  logs: {S.workdir}\n{_tails(S)}"
    assert row.status == "holds", f"{name}: not checked: {'; '.join(row.unchecked)} (excursion {row.excursion})"


def _tails(S: System, n: int = 12) -> str:
    """The last lines of every process log: a clean-clone CI run keeps nothing else of a failed row."""
    out = []
    for log in sorted(S.workdir.glob("*.log")):
        lines = log.read_text(errors="replace").splitlines()[-n:]
        out.append(f"--- {log.name} (last {len(lines)} lines)\n" + "\n".join(lines))
    return "\n".join(out)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("name", _params("mesh"))
def test_mesh_fault(systems, name, request):
    _check(systems, name, request.config)


@pytest.mark.timeout(120)
def test_mesh_recording_shows_no_contact(systems):
    """After the mesh faults: the telemetry recordings (one per bridge incarnation) show no contact anywhere."""
    mesh = systems.get("mesh")
    tele = mesh.procs["telemetry"]
    tele.signal(signal.SIGTERM)  # it flushes and closes its .rrd
    tele.proc.wait(60)
    try:
        row = recording_row(mesh.recordings, load(mesh.scenario))
        ROWS.append(row)
        assert row.ok, f"{'; '.join(row.problems)} ({row.observed})"
        assert len(mesh.recordings) == tele.starts, "each start of the bridge writes a recording of its own"
    finally:
        mesh.restart("telemetry")


@pytest.mark.timeout(240)
@pytest.mark.parametrize("name", _params("tcp"))
def test_two_host_fault(systems, name, request):
    _check(systems, name, request.config)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("name", _params("udp"))
def test_lossy_link_fault(systems, name, request):
    _check(systems, name, request.config)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("name", _params("secure"))
def test_secured_fault(systems, name, request):
    _check(systems, name, request.config)


@pytest.mark.timeout(120)
def test_closing_a_system_leaves_nothing_behind(systems):
    """The last system of the module, closed while a process is frozen (SIGSTOP) and (two hosts) the link is down:
    no process and no namespace is left behind."""
    S = systems.get("udp" if netns.unavailable() is None else "mesh")
    S.signal("arm", signal.SIGSTOP)
    names = []
    if S.net is not None:
        S.link(False)
        names = [h.ns for h in S.net.hosts]
    pids = [po.pid for p in S.procs.values() for po in p.history] + [pr.proc.pid for pr in S.probes.values()]
    if S.relay is not None:
        pids.append(S.relay.proc.pid)
    S.close()
    deadline = time.monotonic() + 10
    while any(_exists(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in pids if _exists(p)], "processes outlived System.close()"
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout if names else ""
    assert not [n for n in names if n in listed], f"namespaces outlived System.close(): {listed}"


def _exists(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return False
