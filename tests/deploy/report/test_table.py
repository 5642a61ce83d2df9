"""The end-of-run tables: units, 3 significant figures, the JSON behind --json."""

from __future__ import annotations

import json
import re
import subprocess

from deploy.report.table import run_table, sig3
from deploy.run.topology import CLI

SUMMARY = {"scenario": "paper", "seed": 1, "duration_s": 113.72300000000001, "wall_s": 106.98824807599999,
           "real_time_factor": 1.0512930347275316, "completed": True, "t_completed": 111.46100000000001,
           "s_final": 1.0, "gripper_error_max": 0.05180211896826005, "gripper_error_rms": 0.02187254876255926,
           "R_L_entries": 0, "clearance_min": 0.3974290882420367}


def test_sig3():
    assert [sig3(v) for v in (113.72300000000001, 0.0218725, 4.96104, 0, None, True)] == \
        ["114", "0.0219", "4.96", "0", "-", "yes"]


def test_the_run_table_has_units_and_three_significant_figures():
    text = run_table(SUMMARY)
    assert text.splitlines()[0] == "paper (seed 1): path completed at t = 111 s"
    assert re.search(r"simulated / plant time\s+114 s$", text, re.M)
    assert re.search(r"gripper error, max\s+51\.8 mm$", text, re.M)  # [m] in the JSON, mm here
    assert re.search(r"clearance, min\s+0\.397 m$", text, re.M)
    assert re.search(r"gripper error, final\s+- mm$", text, re.M)  # not in this summary: "-"
    assert "113.72300000000001" not in text and len(text.splitlines()) < 20
    partial = run_table({**SUMMARY, "completed": False, "s_final": 0.4391})
    assert "path NOT completed: s reached 0.439" in partial


def test_simulate_prints_the_table_and_json_on_request(tmp_path):
    args = CLI + ["simulate", "-s", "line", "--duration", "3", "-q", "--record"]
    r = subprocess.run(args + [str(tmp_path / "a")], capture_output=True, text=True, timeout=300)
    assert re.search(r"gripper error, RMS\s+[\d.e+-]+ mm$", r.stdout, re.M), r.stdout + r.stderr
    assert "{" not in r.stdout
    r = subprocess.run(args + [str(tmp_path / "b"), "--json"], capture_output=True, text=True, timeout=300)
    body = r.stdout[r.stdout.index("{"): r.stdout.rindex("}") + 1]
    assert json.loads(body) == json.loads((tmp_path / "b" / "summary.json").read_text())
