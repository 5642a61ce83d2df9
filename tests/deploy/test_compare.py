"""Issue 13: paper mode against the tracking controller, same seed, judged from the recordings (and issue 10's
compensation pair, kept as an option)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from deploy.compare import compare, compensation_pair, table
from deploy.scenarios import resolve

pytestmark = pytest.mark.long_sim  # two whole runs in-process per test


@pytest.mark.timeout(900)
def test_tracking_beats_paper_mode_in_its_own_figure(tmp_path):
    paper, tracking = resolve("paper"), resolve("tracking")
    arm = paper.params.arm
    assert not (arm.odometry_compensation or arm.feedforward or arm.joint_ff), "paper.toml: the paper's controller"
    # the same experiment: only the controllers' switches differ (the arm's, the base's heading control and its
    # perception's isolated-return filter, and the laser localisation), nothing of the robot, the path or the
    # constants
    assert (paper.path, paper.obstacles, paper.base_start, paper.seed) == \
        (tracking.path, tracking.obstacles, tracking.base_start, tracking.seed)
    assert not paper.params.base.heading_control and tracking.params.base.heading_control
    assert not paper.params.base.isolated_filter and tracking.params.base.isolated_filter
    same_base = dataclasses.replace(tracking.params.base, heading_control=False, isolated_filter=False)
    assert (paper.params.paper, paper.params.rates, paper.params.plant, paper.params.base) == \
        (tracking.params.paper, tracking.params.rates, tracking.params.plant, same_base)
    cmp = compare(paper, tracking, tmp_path)
    assert json.loads((tmp_path / "comparison.json").read_text()) == json.loads(json.dumps(cmp))
    assert (tmp_path / "comparison.png").stat().st_size > 10_000
    a, b = cmp["paper"], cmp["tracking"]
    # paper mode as issue 13 measured it: the estimate's max ~48 mm, RMS ~14 mm, with a 5 Hz line
    assert a["gripper_error_est_max"] > 0.03 and a["gripper_error_est_rms"] > 0.01
    # the paper's flaw: the largest peak of the whole spectrum (0.5 Hz up to Nyquist, not a window round 5 Hz) is
    # at the odometry rate, and it is a line standing out of its surroundings
    whole = json.loads((tmp_path / "paper" / "summary.json").read_text())
    odom = paper.params.rates.odom_hz
    assert whole["error_peak_hz"] == pytest.approx(odom, abs=0.1), whole["error_peak_hz"]
    assert whole["error_line_hz"] == pytest.approx(odom, abs=0.1), whole["error_line_hz"]
    assert a["error_odom_peak_hz"] == pytest.approx(whole["error_peak_hz"])  # the window found that peak
    # the targets of issue 13 on the arm's own estimate (the paper's Figure 7)
    assert b["gripper_error_est_max"] <= 0.005, f"estimate max {b['gripper_error_est_max'] * 1e3:.2f} mm"
    assert b["gripper_error_est_rms"] <= 0.002, f"estimate RMS {b['gripper_error_est_rms'] * 1e3:.2f} mm"
    # the 5 Hz line at least 10x below paper mode, in the estimate and in the true error
    assert cmp["est_odom_peak_cut"] >= 10.0 and cmp["odom_peak_cut"] >= 10.0, cmp
    # the true error is not made worse (it is bounded below by the odometry drift)
    assert cmp["rms_ratio"] < 1.0 and cmp["max_ratio"] < 1.0
    for run in (a, b):
        assert run["completed"] and run["R_L_entries"] == 0
        assert run["clearance_min"] > paper.params.paper.R_L
        assert run["dead_zone_still_s"] > 2.0
    text = table(cmp)
    assert text.count("\n") == 11 and "arm's error estimate, max" in text and "| paper (paper) |" in text


@pytest.mark.timeout(600)
def test_compensation_pair_cuts_the_5_hz_line(tmp_path):
    """Issue 10's comparison, on the first 30 s of paper mode (the base follows at up to 0.05 m/s there)."""
    off, on = compensation_pair(resolve("paper"))
    assert not off.params.arm.odometry_compensation and on.params.arm.odometry_compensation
    cmp = compare(off, on, tmp_path, duration=30.0, labels=("off", "on"))
    assert set(cmp["labels"]) == {"off", "on"} and (tmp_path / "off" / "telemetry.rrd").exists()
    assert cmp["off"]["error_odom_peak_hz"] == pytest.approx(5.0, abs=0.5)
    assert cmp["odom_peak_cut"] >= 3.0, cmp
    assert cmp["base_path_gap_m"] < 0.05


def test_every_axis_of_the_comparison_names_a_quantity_and_its_unit(synthetic, tmp_path, monkeypatch):
    import re

    from matplotlib.figure import Figure

    from deploy.compare import plot
    from deploy.telemetry.recording import read_all
    from tests.deploy.report.test_report import AXIS_LABEL

    saved = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **kw: saved.append(fig))
    data = read_all(synthetic.rrd)
    plot({"a": data, "b": data}, ("a", "b"), synthetic.scenario, tmp_path / "comparison.png")
    (fig,) = saved
    labels = [lab for ax in fig.axes for lab in (ax.get_xlabel(), ax.get_ylabel())]
    assert len(labels) == 8
    for label in labels:
        assert re.fullmatch(AXIS_LABEL, label), f"axis label {label!r}"
