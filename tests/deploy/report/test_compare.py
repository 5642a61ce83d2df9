"""Issue 10: odometry compensation against the paper's arm, same scenario and seed, judged from the recordings."""

from __future__ import annotations

import json

import pytest

from deploy.report.compare import compare
from deploy.scenarios import resolve


@pytest.mark.timeout(600)
def test_compensation_removes_the_5_hz_jerk_and_keeps_the_paper_properties(tmp_path):
    sc = resolve("paper")
    assert not sc.params.arm.odometry_compensation, "paper.toml reproduces the original: no compensation"
    cmp = compare(sc, tmp_path)
    assert json.loads((tmp_path / "comparison.json").read_text()) == json.loads(json.dumps(cmp))
    assert (tmp_path / "comparison.png").stat().st_size > 10_000
    off, on = cmp["off"], cmp["on"]
    # the paper's flaw is there without compensation: the largest peak of the whole spectrum (0.5 Hz up to Nyquist,
    # not a window round 5 Hz) is at the odometry rate, and it is a line standing out of its surroundings; and
    # compensation cuts it at least 5x
    whole = json.loads((tmp_path / "off" / "summary.json").read_text())
    odom = sc.params.rates.odom_hz
    assert whole["error_peak_hz"] == pytest.approx(odom, abs=0.1), whole["error_peak_hz"]
    assert whole["error_line_hz"] == pytest.approx(odom, abs=0.1), whole["error_line_hz"]
    assert off["error_odom_peak_hz"] == pytest.approx(whole["error_peak_hz"])  # the window found that peak
    assert cmp["odom_peak_cut"] >= 5.0, f"5 Hz amplitude only cut {cmp['odom_peak_cut']:.1f}x"
    # the largest error is lower; the RMS is not made worse by more than the measured few percent (see
    # docs/performance.md, "Odometry compensation": the stale estimate partly offsets the gripper law's own lag)
    assert cmp["max_ratio"] < 1.0
    assert cmp["rms_ratio"] < 1.10
    # every property of the paper scenario still holds with compensation
    for run in (off, on):
        assert run["completed"] and run["R_L_entries"] == 0
        assert run["clearance_min"] > sc.params.paper.R_L
        assert run["dead_zone_still_s"] > 2.0
    # and the base does not notice the arm's estimator
    assert cmp["base_path_gap_m"] < 0.05
