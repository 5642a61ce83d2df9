"""``remanip sweep`` from the command line: its help, usage errors (one line, exit 2, before any run), a sweep
printed as markdown, and Ctrl-C leaving the directory consistent and resumable (a real process, a real SIGINT)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from deploy.cli import app

CLI = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]


def invoke(args):
    return CliRunner().invoke(app, ["sweep", *args])


def test_help_explains_every_option_with_units_and_defaults():
    res = invoke(["--help"])
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    for opt in ("--scenario", "--plan", "--seeds", "--set", "--workers", "--scheduler", "--out", "--record",
                "--column", "--table", "--markdown", "--quiet"):
        assert opt in text
    for fact in ("default: paper", "default: the plan's seeds, else 1-10", "default: the cores", "tcp://HOST:PORT",
                 "errors in mm, times in s", "5.5 MB", "130 interrupted", "deploy/scenarios/plans/",
                 "default: the plan's table, else variants", "default: none, the scenario as its file has it",
                 "default: off, the summaries only"):
        assert fact in text, fact


@pytest.mark.parametrize("args, words", [
    (["--set", "arm.feedforwad=true,false"], ["arm.feedforwad", "unknown key", "known:", "feedforward"]),
    (["--set", "nosuch.key=0.1"], ["nosuch", "unknown key", "known:"]),
    (["--set", "arm.feedforward=yes"], ["arm.feedforward", "must be a bool"]),
    (["--set", "arm.feedforward"], ["KEY=V1"]),
    (["--seeds", "3-1"], ["--seeds", "backwards"]),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], ["--workers or --scheduler"]),
    (["--workers", "0"], ["--workers", ">= 1"]),
    (["--column", "gripper_eror_max"], ["--column", "gripper_eror_max", "known:", "gripper_error_max"]),
    (["-s", "nosuch"], ["no shipped scenario"]),
    (["--plan", "nosuch"], ["--plan", "no shipped plan 'nosuch'", "robustness"]),
    (["--plan", "robustness", "-s", "paper"], ["--plan or --scenario"]),
    (["--plan", "robustness", "--set", "localisation.landmarks=true"], ["localisation.landmarks", "two --set"]),
    (["--plan", "robustness", "--set", "world.start_error=[0.0, 0.0, 0.0]"], ["world.start_error",
                                                                              "variant 'start'"]),
    (["--table", "moon"], ["--table", "no table 'moon'", "robustness"]),
    (["-s", "paper", "--table", "robustness"], ["--table robustness", "'paper' is not a row"]),
])
def test_usage_errors_are_one_line_exit_2_and_nothing_runs(tmp_path, args, words):
    res = invoke(["--out", str(tmp_path / "sw"), *args])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    for w in words:
        assert w in lines[0]
    assert not (tmp_path / "sw" / "runs").exists()


def test_unreachable_scheduler_is_a_backend_error():
    pytest.importorskip("distributed")
    from deploy.sweep.backends import BackendError, DaskCluster

    with pytest.raises(BackendError, match="--scheduler tcp://127.0.0.1:9: cannot connect"):
        with DaskCluster("tcp://127.0.0.1:9", timeout_s=0.5):
            pass  # pragma: no cover - not reached


def test_ctrl_c_leaves_the_directory_consistent_and_the_same_command_resumes(tmp_path):
    out = tmp_path / "sw"
    args = CLI + ["sweep", "-s", "paper", "--seeds", "1-3", "--set", "duration=2", "-j", "1", "--out", str(out)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # SIGINT as a terminal's Ctrl-C sends it; a shell's background job inherits SIGINT ignored, and Python keeps that
    p = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    err = []
    for line in p.stderr:  # a line a run (stderr is not a terminal): interrupt after the first
        err.append(line)
        if line.startswith("[1/3]"):
            p.send_signal(signal.SIGINT)
            break
    rest_out, rest_err = p.communicate(timeout=60)
    assert p.returncode == 130, "".join(err) + rest_err
    assert "interrupted" in rest_err and "resumes" in rest_err
    dirs = sorted(d for d in (out / "runs").iterdir())
    done = [d for d in dirs if (d / "summary.json").exists()]
    assert 1 <= len(done) <= 2 and all(not d.name.startswith(".tmp-") for d in dirs)
    for d in dirs:  # every run directory is whole
        assert json.loads((d / "run.json").read_text())["status"] == "ok"
        json.loads((d / "summary.json").read_text())
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert sorted(r["run_id"] for r in rows) == sorted(d.name for d in done)
    # the same command again: the runs done are skipped, the others made
    again = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert f"{len(done)} done before" in again.stderr
    assert len(list(csv.DictReader((out / "results.csv").open()))) == 3


def test_markdown_prints_only_the_table(tmp_path):
    args = CLI + ["sweep", "-s", "paper", "-s", "tracking", "--seeds", "1", "--set", "duration=1", "--out",
                  str(tmp_path), "--markdown"]
    res = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert len(lines) == 4 and all(ln.startswith("| ") and ln.endswith(" |") for ln in lines)
    assert lines[2].startswith("| paper, duration=1 | 1 | 0 | 0 |")
    assert lines[3].startswith("| tracking, duration=1 | 1 | 0 | 0 |")
    assert "results:" in res.stderr
    again = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert again.stdout == res.stdout and "2 done before" in again.stderr


def test_a_plan_swept_into_the_robustness_table(tmp_path):
    """A plan of two of the table's rows (short runs), landmarks on and off: the table is printed from results.csv,
    its figures those of the runs' summary.json, and the same command again prints it from the runs done."""
    f = tmp_path / "rows.toml"
    f.write_text('seeds = "1"\ntable = "robustness"\nset = ["localisation.landmarks=true,false"]\n'
                 '[[variant]]\nname = "nominal"\nscenario = "tracking"\n'
                 '[[variant]]\nname = "off10"\nscenario = "tracking"\n[variant.set]\n'
                 '"world.obstacles" = [{ type = "circle", centre = [1.3, -0.15], radius = 0.1 }]\n')
    out = tmp_path / "sw"
    args = CLI + ["sweep", "--plan", str(f), "--set", "duration=2", "--out", str(out), "--markdown"]
    res = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "Seeds 1; figures are min / median / max over the seeds."
    rows = [ln for ln in lines if ln.startswith("| ") and "---" not in ln][1:]
    assert [r.split(" | ")[:2] for r in rows] == [["| nominal `tracking`", "on"], ["| nominal `tracking`", "off"],
                                                 ["| landmark 10 cm off its mapped place", "on"],
                                                 ["| landmark 10 cm off its mapped place", "off"]]
    summary = json.loads((out / "runs" / "off10__localisation.landmarks=true__duration=2__seed=001" /
                          "summary.json").read_text())
    mx = summary["gripper_error_max"] * 1e3
    assert f"| {mx:.1f} / {mx:.1f} / {mx:.1f} |" in rows[2]
    table = list(csv.DictReader((out / "results.csv").open()))
    assert [(r["variant"], r["localisation.landmarks"]) for r in table] == [
        ("nominal", "true"), ("nominal", "false"), ("off10", "true"), ("off10", "false")]
    assert table[2]["world.obstacles"] == '[{type = "circle", centre = [1.3, -0.15], radius = 0.1}]'
    again = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert again.stdout == res.stdout and "4 done before" in again.stderr
