"""The end-of-run text: each figure once, in words, at its unit's precision; the JSON behind --json."""

from __future__ import annotations

import json
import re
import subprocess

from deploy.report.progress import Progress
from deploy.report.table import fmt, instant, outcome, progress_line, run_table
from deploy.run.topology import CLI

SUMMARY = {"scenario": "paper", "seed": 1, "duration_s": 113.72300000000001, "wall_s": 106.98824807599999,
           "real_time_factor": 1.0512930347275316, "completed": True, "t_completed": 111.46100000000001,
           "s_final": 1.0, "gripper_error_max": 0.05180211896826005, "gripper_error_rms": 0.02187254876255926,
           "R_L_entries": 0, "clearance_min": 0.3974290882420367, "error_peak_amplitude": 0.000933}


def test_figures_take_their_units_precision():
    assert [fmt(v, u) for v, u in ((113.723, "s"), (21.8725, "mm"), (0.39743, "m"), (4.96104, "Hz"), (0, ""),
                                   (None, "m"), (True, ""))] == ["113.7", "21.9", "0.397", "4.96", "0", "-", "yes"]
    assert instant(111.46100000000001) == "t = 111.46 s"


def test_the_outcome_line_says_completion_and_the_runs_end_apart():
    line = outcome(SUMMARY, t_end=112.48, wall_s=117.3, note="exit 0")
    assert line == ("paper (seed 1): path completed at t = 111.46 s; the run ended at t = 112.48 s; "
                    "117.3 s of wall time, 1.0x real time; exit 0")
    partial = outcome({**SUMMARY, "completed": False, "s_final": 0.4391})
    assert partial == "paper (seed 1): path NOT completed (s reached 0.439 of 1)"


def test_the_run_table_has_units_and_no_figure_of_the_outcome_line():
    text = run_table(SUMMARY)
    assert re.search(r"gripper error, max\s+51\.8 mm$", text, re.M)  # [m] in the JSON, mm here
    assert re.search(r"clearance to the obstacles, min\s+0\.397 m$", text, re.M)
    assert re.search(r"its amplitude\s+0\.93 mm$", text, re.M)
    assert re.search(r"gripper error, final\s+- mm$", text, re.M)  # not in this summary: "-"
    assert "111" not in text and "wall" not in text and "real time" not in text  # the outcome line's figures
    assert "113.72300000000001" not in text and len(text.splitlines()) < 20


def test_the_progress_line_names_each_figure_in_words_with_its_unit():
    p = Progress(arc_length=3.0)
    for i in range(401):  # 40 s; s stands still from 10 to 11 s
        t = 0.1 * i
        p.add(t, min(1.0, 0.02 * (t if t < 10 else max(10.0, t - 1.0))), 0.02)
    line = progress_line(p)
    assert line.startswith("progress check: PASS: longest wait of the reference (under 2 cm of path): ")
    assert re.search(r"longest wait of the reference \(under 2 cm of path\): \d+\.\d s \(at most 30 s\)", line)
    assert "longest spell of true gripper error above 100 mm: 0.0 s (at most 30 s)" in line
    assert line.endswith("peak true gripper error: 20.0 mm")
    assert "peak" not in progress_line(p, peak=False)
    assert "s_u" not in line and "stall" not in line  # the abbreviations are --json's
    assert progress_line(Progress(arc_length=3.0)).startswith("progress check: not checked (0 samples")


def test_simulate_tells_one_story_and_json_on_request(tmp_path):
    args = CLI + ["simulate", "-s", "line", "-q", "--record"]
    r = subprocess.run(args + [str(tmp_path / "a")], capture_output=True, text=True, timeout=300)
    out = r.stdout
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    first = out.splitlines()[0]
    assert first.startswith(f"line (seed {summary['seed']}): path completed at t = {summary['t_completed']:.2f} s; "
                            "the run ended at t = "), out
    # each figure once: the completion time, the wall time and the real-time factor are on the first line only
    assert out.count(f"{summary['t_completed']:.2f}") == 1 and out.count("real time") == 1, out
    assert out.splitlines()[1].startswith("progress check: PASS: longest wait of the reference"), out
    assert re.search(r"gripper error, RMS\s+\d+\.\d mm$", out, re.M), out
    assert "{" not in out and "s_u" not in out
    r = subprocess.run(args + [str(tmp_path / "b"), "--json", "--duration", "3"], capture_output=True, text=True,
                       timeout=300)
    body = json.loads(r.stdout)  # the whole of stdout is one JSON object
    assert {k: v for k, v in body.items() if k not in ("t_end", "wall_s", "progress")} == \
        {k: v for k, v in json.loads((tmp_path / "b" / "summary.json").read_text()).items() if k != "wall_s"}
    assert body["progress"]["passed"] is None and "longest_stall_s" in body["progress"]  # 3 s: too short to check
