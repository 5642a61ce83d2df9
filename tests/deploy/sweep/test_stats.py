"""Each variant's median / p95 / max, the table's cells, and the line saying where a run's time went."""

from __future__ import annotations

import pytest

from common.errors import ScenarioError
from deploy.scenarios import resolve
from deploy.sweep.engine import SweepResult, timing_line
from deploy.sweep.stats import DEFAULT_COLUMNS, column, known_figures, markdown, number, variant_stats


def test_numbers_keep_three_figures_and_their_zeros():
    assert [number(x) for x in (22.0, 0.2, 1.754, 51.71, 111.46, 0.000123)] == \
        ["22.0", "0.200", "1.75", "51.7", "111.5", "0.000123"]


def test_statistics_over_the_runs_that_have_the_figure():
    runs = [{"gripper_error_rms": e, "t_completed": t, "completed": t is not None}
            for e, t in [(0.001, 90.0), (0.002, None), (0.003, 92.0), (0.010, 91.0)]] + [None]  # one failed
    v = variant_stats("x", runs, DEFAULT_COLUMNS)
    assert (v.runs, v.failed, v.completed) == (5, 1, 3)
    med, p95, mx = v.stats["gripper_error_rms"]
    assert med == pytest.approx(2.5) and mx == pytest.approx(10.0)
    assert p95 == pytest.approx(3.0 + 0.85 * 7.0)  # numpy's linear percentile: rank 0.95 * 3 = 2.85
    assert v.stats["t_completed"] == pytest.approx((91.0, 91.9, 92.0))
    assert v.stats["gripper_error_est_max"] is None
    table = markdown([v], DEFAULT_COLUMNS).splitlines()
    assert table[2] == "| x | 5 | 1 | 3 | 2.50 / 8.95 / 10.0 | - | - | - | 91.0 / 91.9 / 92.0 |"


def test_columns_are_figures_of_the_summary():
    known = known_figures(resolve("paper"))
    assert column("pose_est_error_rms", known)[2:] == ("mm", 1e3)
    assert column("clearance_min", known)[2:] == ("m", 1.0)
    with pytest.raises(ScenarioError, match="no figure 'clearance' .*clearance_min"):
        column("clearance", known)


def test_timing_line_says_where_the_time_went():
    res = SweepResult(runs=[], timings=[{"sim_s": 5.0, "summary_s": 0.3, "process_s": 0.05, "write_s": 0.01}] * 3)
    assert timing_line(res) == ("a run (median of 3): simulation 5.00 s, its summary 0.30 s, overhead (process "
                                "start, outcome back, files) 0.060 s = 1.2 % of the simulation")
    res.overhead_measured = False
    assert timing_line(res) == "a run (median of 3): simulation 5.00 s, its summary 0.30 s"
    assert timing_line(SweepResult(runs=[])) is None
