"""Finding 20 (docs/reliability.md): a mesh peer stopped for as long as the Zenoh lease is heard again, and no pair
of the mesh re-dials a live link.

Both tests run the rig ``docs/repro/zenoh_lease_stall.py``: four real processes over ZenohBus on the mesh's own
endpoints (common.zenoh_config.mesh_endpoints), the plant publishing at 1 kHz and catching up after a stop, the arm
answering. The rig counts zenoh's "Received a close message ... in response to an OpenSyn" errors: a dial refused
because its pair is already linked (with both members dialling, the loser re-dials every second for as long as the
link lives, and such a re-dial meeting the link's close and reopen after a stop on the lease left one direction of
the pair dead for good).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "docs" / "repro" / "zenoh_lease_stall.py"


def rig(*args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RUST_LOG": "error"}
    out = subprocess.run([sys.executable, str(RIG), "--bus", "remanip", "--runs", "1", "--stop-at", "1.0",
                          "--settle", "1.0", *args], capture_output=True, text=True, env=env, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def refused(stdout: str) -> int:
    m = re.search(r"refused dials: before \[\] after \[(\d+)\]", stdout)
    assert m, stdout[-2000:]
    return int(m.group(1))


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_pair_dialled_both_ways_keeps_redialling_its_live_link():
    """The control: the mesh as it was (every member dialling every other one) shows refused dials within 3 s,
    so the check below can fail."""
    out = rig("--dial", "both", "--stop-for", "0", "--seconds", "3")
    assert refused(out) > 0, out


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_peer_stopped_for_the_lease_is_heard_again_and_no_dial_is_refused():
    out = rig("--stop-for", "3.0", "--burst", "--seconds", "6.5")
    assert "deaf in 0 of 1 runs" in out, out
    assert refused(out) == 0, out
