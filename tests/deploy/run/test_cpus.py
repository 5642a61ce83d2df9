"""``--cpus`` on a node command pins the process, every thread of it (the Zenoh transport threads too), with or
without ``--rt`` (it used to be ignored without ``--rt``, silently)."""

from __future__ import annotations

import os
import re
import subprocess
import time

import pytest

from common.zenoh_config import free_port
from deploy.run.topology import CLI

pytestmark = pytest.mark.integration


def _threads_cpus(pid: int) -> dict[int, set[int]]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = os.sched_getaffinity(int(tid))
        except OSError:  # a thread that ended meanwhile
            continue
    return out


@pytest.mark.timeout(120)
@pytest.mark.parametrize("rt", [False, True])
def test_cpus_pins_every_thread_of_the_node_with_or_without_rt(tmp_path, rt):
    mine = sorted(os.sched_getaffinity(0))
    if len(mine) < 2:
        pytest.skip(f"pinning to a subset needs two CPUs, this process has {mine}")
    cpu = mine[-1]
    log = tmp_path / "base.log"
    args = ["base", "-s", "line", "--port", str(free_port(span=4)), "--robot", f"cpus{os.getpid()}",
            "--duration", "30", "--cpus", str(cpu), *(["--rt"] if rt else [])]
    with open(log, "wb") as out:
        p = subprocess.Popen(CLI + args, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while "running" not in log.read_text(errors="replace") and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        text = log.read_text(errors="replace")
        assert re.search(r"^base: running", text, flags=re.M), text
        threads = _threads_cpus(p.pid)
        assert len(threads) > 1, threads  # the transport's threads exist by now
        assert all(c == {cpu} for c in threads.values()), (threads, text)
    finally:
        p.terminate()
        p.wait(30)
