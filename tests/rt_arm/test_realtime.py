"""The real-time set-up runs in a child process: SCHED_FIFO or mlockall must never leak into the test runner."""

import json
import os
import subprocess
import sys

import pytest

from rt_arm import realtime

CHILD = """
import json, sys
from rt_arm import realtime
kw = json.loads(sys.argv[1])
notices = realtime.apply_realtime(warn=False, **kw)
print(json.dumps({"notices": notices, "state": realtime.current_state()}))
"""


def _child(**kw):
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(kw)], capture_output=True, text=True, timeout=60,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.timeout(60)
def test_impossible_requests_give_one_notice_each_and_do_not_raise():
    r = _child(priority=1000, cpus=[4096], lock_memory=False)
    assert len(r["notices"]) == 2
    assert any("affinity" in n and "4096" in n for n in r["notices"])
    assert any("SCHED_FIFO" in n and "1000" in n for n in r["notices"])
    assert r["state"]["policy"] == "SCHED_OTHER"
    assert r["state"]["cpus"] == sorted(os.sched_getaffinity(0))


@pytest.mark.timeout(60)
def test_possible_requests_are_granted_or_explained():
    cpu = min(os.sched_getaffinity(0))
    r = _child(priority=10, cpus=[cpu], lock_memory=True)
    assert r["state"]["cpus"] == [cpu]
    fifo_ok = not any("SCHED_FIFO" in n for n in r["notices"])
    assert (r["state"]["policy"] == "SCHED_FIFO") == fifo_ok
    if fifo_ok:
        assert r["state"]["priority"] == 10
    # every notice names its step and says the loop goes on without it
    for n in r["notices"]:
        assert n.split(":")[0] in ("SCHED_FIFO", "mlockall")
        assert "running" in n or "stays" in n


def test_nothing_requested_changes_nothing():
    before = realtime.current_state()
    assert realtime.apply_realtime(priority=None, cpus=None, lock_memory=False) == []
    assert realtime.current_state() == before


def test_empty_cpu_set_is_a_notice():
    assert "empty" in realtime.set_affinity([])
