"""The robustness table's verdicts and its results read from a sweep's results.csv rows
(deploy/report/robustness.py), on synthetic results: no simulation here (the table itself is `remanip sweep --plan
robustness`, minutes of CPU; its figures are summary.json's, tests/deploy/report/test_summary.py)."""

import pytest

from common.errors import ScenarioError
from deploy.report import robustness as rb


def res(row, seed, lm, mx=0.010, rms=0.0015, mm=0.0, t5=None, mx5=None, rms5=None):
    return {"row": row, "seed": seed, "landmarks": lm, "max": mx, "rms": rms, "map_mismatch_s": mm,
            "t_within_5mm": t5, "max_settled": mx5, "rms_settled": rms5}


def test_a_row_is_met_only_when_every_seed_meets_it():
    ok = [res("nominal", s, True) for s in (1, 2, 3)]
    assert rb.verdicts(ok)["nominal"] is True
    assert rb.verdicts(ok + [res("nominal", 4, True, mx=0.0128)])["nominal"] is False
    assert rb.verdicts(ok + [res("nominal", 4, True, rms=None)])["nominal"] is None  # a missing figure: not checked


def test_a_moved_landmark_is_judged_against_the_same_seed_without_landmarks_and_needs_the_alarm():
    rows = [res("off3", 1, True, rms=0.0150, mm=90.0), res("off3", 1, False, rms=0.0145, mm=None)]
    assert rb.verdicts(rows)["off3"] is True  # 1.034 x
    rows[0]["rms"] = 0.0153  # 1.055 x
    assert rb.verdicts(rows)["off3"] is False
    rows[0]["rms"], rows[0]["map_mismatch_s"] = 0.0150, 0.0  # no alarm
    assert rb.verdicts(rows)["off3"] is False
    assert rb.verdicts([res("off3", 1, True, rms=0.0150, mm=90.0)])["off3"] is None  # no landmarks-off run: not checked
    assert "1: 1.034" in rb.ratio_lines([res("off3", 1, True, rms=0.0150, mm=90.0), res("off3", 1, False, rms=0.0145)])


def test_the_unknown_start_needs_the_fix_in_time_and_nominal_figures_after_it():
    good = res("start", 1, True, mx=0.17, rms=0.012, t5=0.2, mx5=0.0115, rms5=0.0016)
    assert rb.verdicts([good])["start"] is True
    assert rb.verdicts([{**good, "t_within_5mm": 6.0}])["start"] is False
    assert rb.verdicts([{**good, "t_within_5mm": None}])["start"] is False  # never within 5 mm: not met
    assert rb.verdicts([{**good, "rms_settled": 0.0021}])["start"] is False


def test_nominal_means_within_the_spread_of_nominal_seeds_not_a_round_number():
    """"unchanged" and "as nominal" are nominal tracking's spread over seeds 1-6 (max 12.75 mm, RMS 1.993 mm), and the
    requirement says so with the figures."""
    assert rb.verdicts([res("nominal", 1, True, mx=0.01275, rms=0.001993)])["nominal"] is True
    assert rb.verdicts([res("nominal", 1, True, mx=0.0126, rms=0.00201)])["nominal"] is False
    start = res("start", 1, True, mx=0.17, rms=0.012, t5=0.2, mx5=0.0126, rms5=0.0019)
    assert rb.verdicts([start])["start"] is True
    assert rb.verdicts([{**start, "max_settled": 0.0128}])["start"] is False
    for key in ("nominal", "start"):
        req = rb.REQUIREMENTS[key]
        assert "12.75 mm" in req and "1.993 mm" in req and "spread" in req


def test_the_markdown_table_shows_both_halves_and_the_verdict():
    md = rb.markdown([res("post", 1, True, mx=0.013), res("post", 1, False, mx=0.02)])
    lines = [ln for ln in md.splitlines() if ln.startswith("| unmapped post")]
    assert len(lines) == 2 and "| met |" in lines[0] and "13.0 / 13.0 / 13.0" in lines[0]


def csv_row(variant, seed, lm, status="ok", **fig):
    figures = {col: 0.001 for col in rb.FIGURES.values()}
    return {"run_id": f"{variant}-{seed}-{lm}", "status": status, "variant": variant, "seed": seed,
            rb.LANDMARKS: lm, **figures, **fig}


def test_results_come_from_the_sweeps_rows_and_a_failed_run_is_not_checked():
    rows = [csv_row("nominal", 1, True, gripper_error_max=0.0115, gripper_error_rms_from_5s=0.0016,
                    t_pose_est_within_5mm=0.2),
            csv_row("nominal", 2, True, status="failed", gripper_error_max=None)]
    got = rb.results_of(rows)
    assert got[0] == {"row": "nominal", "seed": 1, "landmarks": True, "max": 0.0115, "rms": 0.001,
                      "max_settled": 0.001, "rms_settled": 0.0016, "map_mismatch_s": 0.001, "t_within_5mm": 0.2}
    assert got[1]["max"] is got[1]["rms"] is None
    assert rb.verdicts(got[:1])["nominal"] is True
    assert rb.verdicts(got)["nominal"] is None  # seed 2 failed: not checked, not a pass


@pytest.mark.parametrize("row, why", [({"variant": "moon"}, "'moon' is not a row"),
                                      ({rb.LANDMARKS: None}, "no localisation.landmarks"),
                                      ({rb.LANDMARKS: "yes"}, "no localisation.landmarks")])
def test_a_sweep_that_is_not_of_the_table_is_refused(row, why):
    with pytest.raises(ScenarioError, match=why):
        rb.results_of([{**csv_row("post", 1, True), **row}])
