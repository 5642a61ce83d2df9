"""The robustness table's verdicts and figures (deploy/report/robustness.py) on synthetic results and recordings:
no simulation here (the table itself is `remanip robustness`, minutes of CPU)."""

import numpy as np
import pytest
from typer.testing import CliRunner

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


def test_the_figures_come_from_the_recorded_error_the_estimate_and_the_alarm():
    sc = rb.scenario_of(next(r for r in rb.ROWS if r.key == "start"), 3, True)
    assert sc.seed == 3 and sc.start_error == rb.START_ERROR and len(sc.obstacles) == 2
    t = np.arange(0.0, 20.0, 0.1)
    e = np.where(t < 2.0, 0.1, 0.002)
    truth = np.column_stack((t * 0.01, np.zeros_like(t), np.zeros_like(t)))
    est = truth + np.where(t[:, None] < 1.0, 0.05, 0.001) * np.array([1.0, 0.0, 0.0])
    alarm = (np.array([5.0, 6.0, 7.0]), np.array([[1.0], [1.0], [0.0]]))
    data = {"metrics/gripper_error": (t, e[:, None]), "state/base": (t, truth), "state/base_est": (t, est),
            "health/base/counters/loc_map_mismatch_active": alarm}
    f = rb.figures(data, sc)
    assert f["max"] == pytest.approx(0.1) and f["max_settled"] == pytest.approx(0.002)
    assert f["t_within_5mm"] == pytest.approx(1.0)
    assert f["map_mismatch_s"] == pytest.approx(2.0)
    off = rb.figures({}, rb.scenario_of(rb.ROWS[0], 1, False))
    assert off["max"] is None and off["map_mismatch_s"] is None  # landmarks off: not checked, not zero


def test_the_markdown_table_shows_both_halves_and_the_verdict():
    md = rb.markdown([res("post", 1, True, mx=0.013), res("post", 1, False, mx=0.02)])
    lines = [ln for ln in md.splitlines() if ln.startswith("| unmapped post")]
    assert len(lines) == 2 and "| met |" in lines[0] and "13.0 / 13.0 / 13.0" in lines[0]


@pytest.mark.parametrize("args, msg", [(["--seeds", "x"], "--seeds"), (["--seeds", ""], "--seeds"),
                                       (["--rows", "nominal,moon"], "unknown row 'moon'")])
def test_bad_arguments_are_one_line_errors(args, msg):
    from deploy.cli import app

    r = CliRunner().invoke(app, ["robustness", *args])
    assert r.exit_code == 2 and msg in r.output


def test_the_table_is_printed_from_committed_figures_without_running(tmp_path):
    import json

    from deploy.cli import app

    f = tmp_path / "r.json"
    f.write_text(json.dumps([res("post", 1, True, mx=0.013), res("post", 1, False, mx=0.02)]))
    r = CliRunner().invoke(app, ["robustness", "--from-json", str(f), "--markdown"])
    assert r.exit_code == 0 and r.output.strip() == rb.markdown(json.loads(f.read_text()))
    f.write_text('{"row": 1}')
    r = CliRunner().invoke(app, ["robustness", "--from-json", str(f)])
    assert r.exit_code == 2 and "not a list of run figures" in r.output
