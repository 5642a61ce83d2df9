"""The run file: how joining tools find a running system (deploy/run/runfile.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from common.zenoh_config import DEFAULT_PORT
from deploy.run import runfile


@pytest.fixture(autouse=True)
def _run_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("REMANIP_RUN_DIR", str(tmp_path / "runs"))


def test_a_live_run_is_found_and_removed_by_its_writer():
    p = runfile.write("r1", ["--port", "24000"], {"plant": 24000}, "paper", "loopback mesh")
    assert p.parent == runfile.run_dir() and p.name == "r1.json"
    bus, where = runfile.join_bus("r1")
    assert bus.port == 24000 and bus.robot == "r1" and bus.profile is None and f"pid {os.getpid()}" in where
    runfile.remove("r1")
    assert not p.exists()
    bus, where = runfile.join_bus("r1")
    assert bus.port == DEFAULT_PORT and "no run of r1" in where


def test_explicit_options_win_over_the_run_file():
    runfile.write("r2", ["--port", "24000"], {}, "paper", "loopback mesh")
    bus, where = runfile.join_bus("r2", port=25000)
    assert bus.port == 25000 and where == "as given"
    bus, _ = runfile.join_bus("r2", zenoh="two_host/node", connect=["tcp/127.0.0.1:1"])
    assert bus.profile == "two_host/node" and bus.connect == ("tcp/127.0.0.1:1",)


def test_a_profile_run_gives_its_profile_and_endpoints():
    runfile.write("r3", ["--zenoh", "two_host/node", "--connect", "tcp/127.0.0.1:24002", "--lowlatency"], {}, "paper",
                  "two hosts")
    bus, _ = runfile.join_bus("r3")
    assert bus.profile == "two_host/node" and bus.connect == ("tcp/127.0.0.1:24002",)
    assert bus.lowlatency  # the run's transport


def test_a_stale_run_file_is_ignored_and_a_newer_run_is_not_removed():
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    path = runfile.path_of("r4")
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"robot": "r4", "pid": int(dead.stdout), "attach_args": ["--port", "24000"]}))
    assert runfile.read("r4") is None  # its launcher is gone
    assert runfile.join_bus("r4")[0].port == DEFAULT_PORT
    runfile.remove("r4")  # not ours: left alone
    assert path.exists()
    path.write_text("{not json")
    assert runfile.read("r4") is None
