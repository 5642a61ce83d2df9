"""The sweep directory: a run appears whole, resumption, results.csv."""

from __future__ import annotations

import csv
import json

from deploy.scenarios import resolve
from deploy.sweep import plan
from deploy.sweep.run import Outcome
from deploy.sweep.store import SweepDir

SUMMARY = {"scenario": "paper", "seed": 1, "wall_s": 1.5, "completed": True, "gripper_error_max": 0.0123456789012,
           "t_completed": None, "base_final": [1.0, 2.0, 0.5]}


def _runs():
    return plan.plan([resolve("paper")], (1, 2), [plan.parse_set("arm.feedforward=true,false")])


def test_runs_written_whole_then_done(tmp_path):
    d = SweepDir(tmp_path)
    d.prepare()
    runs = _runs()
    assert not any(d.done(r) for r in runs)
    d.write(runs[0], Outcome(runs[0].run_id, ok=True, summary=SUMMARY, timing={"sim_s": 1.0}), {"total_s": 1.2})
    d.write(runs[1], Outcome(runs[1].run_id, ok=False, error="ValueError: boom", detail="Traceback..."), {})
    assert d.done(runs[0]) and not d.done(runs[1])
    assert d.summary(runs[0]) == SUMMARY
    info = d.info(runs[1])
    assert info["status"] == "failed" and info["error"] == "ValueError: boom" and info["traceback"]
    assert info["overrides"] == {"arm.feedforward": "true"} and info["seed"] == 2
    assert d.info(runs[0])["timing"] == {"sim_s": 1.0, "total_s": 1.2}
    assert sorted(p.name for p in d.runs.iterdir()) == sorted(r.run_id for r in runs[:2])  # no .tmp left
    # the failed run, tried again and successful, replaces its directory
    d.write(runs[1], Outcome(runs[1].run_id, ok=True, summary=SUMMARY), {})
    assert d.done(runs[1]) and d.info(runs[1])["status"] == "ok"


def test_leftovers_of_an_interrupted_write_are_removed(tmp_path):
    d = SweepDir(tmp_path)
    d.prepare()
    (d.runs / ".tmp-paper__seed=001.123").mkdir()
    (d.runs / ".tmp-paper__seed=001.123" / "summary.json").write_text("{")
    (tmp_path / ".tmp-results.csv.9").write_text("x")
    d.prepare()
    assert list(d.runs.iterdir()) == [] and not list(tmp_path.glob(".tmp-*"))


def test_results_csv_one_row_a_run(tmp_path):
    d = SweepDir(tmp_path)
    d.prepare()
    runs = _runs()
    d.write(runs[0], Outcome(runs[0].run_id, ok=True, summary=SUMMARY), {})
    d.write(runs[2], Outcome(runs[2].run_id, ok=False, error="RuntimeError: x"), {})
    rows = list(csv.DictReader((d.write_results(runs)).open()))
    assert [r["run_id"] for r in rows] == [runs[0].run_id, runs[2].run_id]  # runs[1], [3]: not run yet
    ok, bad = rows
    assert ok["status"] == "ok" and ok["seed"] == "1" and ok["arm.feedforward"] == "true" and ok["error"] == ""
    assert float(ok["gripper_error_max"]) == SUMMARY["gripper_error_max"]  # full precision
    assert ok["completed"] == "true" and ok["t_completed"] == "" and json.loads(ok["base_final"]) == [1.0, 2.0, 0.5]
    assert bad["status"] == "failed" and bad["arm.feedforward"] == "false" and bad["error"] == "RuntimeError: x"
    assert bad["gripper_error_max"] == ""


def test_results_csv_reads_back_and_names_a_plans_variant_and_its_own_overrides(tmp_path):
    from deploy.sweep.store import read_results

    d = SweepDir(tmp_path)
    d.prepare()
    sc = resolve("paper")
    variants = [plan.Variant("near", sc, (("world.start_error", [0.05, 0.0, 0.01]),)), plan.Variant("plain", sc)]
    runs = plan.plan_variants(variants, (1,), [plan.parse_set("arm.feedforward=true")])
    for r in runs:
        d.write(r, Outcome(r.run_id, ok=True, summary=SUMMARY), {})
    assert d.info(runs[0])["variant"] == "near"
    assert d.info(runs[0])["overrides"] == {"world.start_error": "[0.05, 0.0, 0.01]", "arm.feedforward": "true"}
    near, plain = read_results(d.write_results(runs))
    assert (near["variant"], near["scenario"], near["seed"], near["status"]) == ("near", "paper", 1, "ok")
    assert near["world.start_error"] == [0.05, 0.0, 0.01] and near["arm.feedforward"] is True
    assert plain["variant"] == "plain" and plain["world.start_error"] is None  # not set: an empty cell
    assert near["gripper_error_max"] == SUMMARY["gripper_error_max"] and near["t_completed"] is None
    assert near["base_final"] == [1.0, 2.0, 0.5] and near["run_id"] == runs[0].run_id and near["error"] is None
