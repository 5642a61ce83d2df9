"""Sweeps of real, short runs (the paper scenario cut to a few simulated seconds) through the one in-process code
path: the same summary alone, in the local pool and on a Dask LocalCluster; resumption; a failed run recorded
while the sweep goes on; statistics, results.csv and the figure."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

from deploy.scenarios import resolve
from deploy.simulate import simulate
from deploy.sweep import plan
from deploy.sweep.backends import DaskCluster, LocalPool
from deploy.sweep.engine import run_sweep
from deploy.sweep.stats import DEFAULT_COLUMNS
from deploy.sweep.store import TIMING_KEYS, SweepDir

SHORT = "duration=3"  #: [s] of simulated time: long enough for every figure but t_completed, short to run


def figures(summary: dict) -> dict:
    """A summary without its timing fields."""
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


def _runs(seeds=(1, 2), sets=(SHORT,)):
    return plan.plan([resolve("paper")], seeds, [plan.parse_set(s) for s in sets])


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory):
    """Four runs (two variants x seeds 1, 2) on a pool of 2 local worker processes."""
    out = SweepDir(tmp_path_factory.mktemp("pool"))
    runs = _runs(sets=(SHORT, "arm.feedforward=false,true"))
    res = run_sweep(runs, out, LocalPool(2), DEFAULT_COLUMNS)
    return runs, out, res


def test_pool_runs_every_run_in_a_process_of_its_own(pool_sweep):
    runs, out, res = pool_sweep
    assert (res.ran, res.skipped, res.failed, res.interrupted) == (4, 0, [], False)
    infos = [out.info(r) for r in runs]
    assert all(i["status"] == "ok" for i in infos)
    assert len({i["pid"] for i in infos}) == 4  # a process a run
    assert all(out.summary(r)["seed"] == r.seed for r in runs)
    for t in res.timings:  # where the time went, each part measured
        assert t["total_s"] >= t["run_s"] >= t["sim_s"] > 0


def test_the_overrides_change_the_runs(pool_sweep):
    runs, out, _ = pool_sweep
    off, on = (out.summary(r)["gripper_error_est_rms"] for r in runs[0::2][:2])
    assert off != on  # arm.feedforward=false against true, seed 1


def test_alone_pool_and_cluster_give_identical_summaries(pool_sweep, tmp_path):
    runs, out, _ = pool_sweep
    distributed = pytest.importorskip("distributed")
    mine = runs[:2]
    # alone: the scenario as `remanip simulate -s paper --seed N` builds it, with the same duration
    for r in mine:
        sc = dataclasses.replace(resolve("paper"), seed=r.seed, duration=3.0)
        alone = simulate(sc, record=tmp_path / f"alone{r.seed}").summary
        assert figures(json.loads(json.dumps(alone))) == figures(out.summary(r))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        cluster = SweepDir(tmp_path / "cluster")
        res = run_sweep(mine, cluster, DaskCluster(lc.scheduler_address), DEFAULT_COLUMNS, figure=False)
    assert (res.ran, res.failed) == (2, [])
    for r in mine:
        assert figures(cluster.summary(r)) == figures(out.summary(r))
    assert {cluster.info(r)["pid"] for r in mine} != {out.info(r)["pid"] for r in mine}


def test_resume_skips_every_run_with_a_summary(pool_sweep):
    runs, out, _ = pool_sweep
    before = {r.run_id: (out.run_dir(r) / "summary.json").stat().st_mtime_ns for r in runs}
    res = run_sweep(runs, out, LocalPool(2), DEFAULT_COLUMNS, figure=False)
    assert (res.ran, res.skipped) == (0, 4)
    assert {r.run_id: (out.run_dir(r) / "summary.json").stat().st_mtime_ns for r in runs} == before


def test_results_csv_and_statistics(pool_sweep):
    runs, out, res = pool_sweep
    rows = list(csv.DictReader((out.root / "results.csv").open()))
    assert [r["run_id"] for r in rows] == [r.run_id for r in runs]
    assert {r["arm.feedforward"] for r in rows} == {"true", "false"} and {r["duration"] for r in rows} == {"3"}
    for row, r in zip(rows, runs):
        assert float(row["gripper_error_max"]) == out.summary(r)["gripper_error_max"]
    assert [v.label for v in res.variants] == ["paper, duration=3, arm.feedforward=false",
                                               "paper, duration=3, arm.feedforward=true"]
    v = res.variants[0]
    vals = [out.summary(r)["gripper_error_rms"] * 1e3 for r in runs[:2]]
    med, p95, mx = v.stats["gripper_error_rms"]
    assert med == pytest.approx(np.median(vals)) and mx == pytest.approx(max(vals))
    assert min(vals) <= med <= p95 <= mx
    assert v.stats["t_completed"] is None and (v.runs, v.failed, v.completed) == (2, 0, 0)  # 3 s: not completed
    stats = json.loads((out.root / "sweep.json").read_text())
    assert stats["seeds"] == [1, 2] and stats["overrides"] == {"duration": ["3"], "arm.feedforward": ["false",
                                                                                                      "true"]}
    assert stats["variants"][0]["stats"]["gripper_error_rms"]["median"] == med
    png = (out.root / "sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_a_failed_run_is_recorded_and_the_sweep_goes_on(tmp_path):
    good, other = _runs()
    bad_map = json.loads(json.dumps(other.scenario))
    bad_map["arm"]["kp"] = "stiff"  # the worker cannot build this run: it fails there, with its error
    bad = dataclasses.replace(other, scenario=bad_map)
    out = SweepDir(tmp_path)
    res = run_sweep([bad, good], out, LocalPool(1), DEFAULT_COLUMNS, figure=False)
    assert res.ran == 2 and [s.run_id for s, _ in res.failed] == [bad.run_id]
    assert "ScenarioError" in res.failed[0][1] and "arm.kp" in res.failed[0][1]
    assert out.done(good) and not out.done(bad)
    info = out.info(bad)
    assert info["status"] == "failed" and "Traceback" in info["traceback"]
    assert [v.failed for v in res.variants] == [1]
    # tried again on the next sweep (here it fails again: the same error, still recorded)
    res2 = run_sweep([bad, good], out, LocalPool(1), DEFAULT_COLUMNS, figure=False)
    assert (res2.ran, res2.skipped) == (1, 1)


def test_record_keeps_each_runs_recording(tmp_path):
    from deploy.telemetry.recording import load_run_metadata, read_scalars

    (run,) = plan.plan([resolve("paper")], (3,), [plan.parse_set("duration=1")], record=True)
    out = SweepDir(tmp_path)
    res = run_sweep([run], out, LocalPool(1), DEFAULT_COLUMNS, figure=False)
    assert res.failed == []
    d = out.run_dir(run)
    assert dataclasses.replace(load_run_metadata(d), source="") == dataclasses.replace(run.build(), source="")
    t, e = read_scalars(d / "telemetry.rrd", "metrics/gripper_error")
    assert len(t) > 10 and float(e.max()) == out.summary(run)["gripper_error_max"]
