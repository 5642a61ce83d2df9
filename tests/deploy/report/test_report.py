"""``remanip report``: the paper's figures from a recording on disk."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from deploy.report.figures import make_report
from deploy.telemetry.recording import RecordingError


def _image(p):
    import matplotlib.image as mpimg

    return mpimg.imread(str(p))


@pytest.mark.timeout(120)
def test_report_writes_three_figures_from_the_recording(synthetic, tmp_path):
    run = tmp_path / "copy"
    shutil.copytree(synthetic.run_dir, run)  # only the files: nothing of the run is in memory here
    files = make_report(run)
    assert [f.name for f in files] == ["paths.png", "distance.png", "error.png"]
    for f in files:
        assert f.parent == run and f.stat().st_size > 20_000, f
        img = _image(f)
        assert img.shape[0] > 300 and img.shape[1] > 800
        rgb = img[..., :3].reshape(-1, 3)
        assert rgb.std() > 0.05 and len(np.unique((rgb * 255).astype(np.uint8), axis=0)) > 20, f


def test_report_into_another_directory(synthetic, tmp_path):
    files = make_report(synthetic.run_dir, out_dir=tmp_path / "figs")
    assert all(f.parent == tmp_path / "figs" and f.exists() for f in files)


def test_report_needs_the_scenario_and_the_recording(synthetic, tmp_path):
    with pytest.raises(RecordingError, match="scenario.json"):
        make_report(tmp_path)
    shutil.copy(synthetic.run_dir / "scenario.json", tmp_path)
    with pytest.raises(RecordingError, match="no such recording"):
        make_report(tmp_path)


def test_report_of_a_recording_without_the_reference_says_what_is_missing(recorder, tmp_path):
    run = recorder(tmp_path, t_end=0.5, arm_first=True)
    (run.run_dir / "paths.png").unlink(missing_ok=True)
    import rerun as rr

    # a recording that only holds the clearance: the figures cannot be drawn
    rec = rr.RecordingStream("remanip-test", recording_id="x")
    rec.save(str(run.rrd))
    rec.send_columns("metrics/clearance", indexes=[rr.TimeColumn("sim_time", duration=[0.0, 1.0])],
                     columns=rr.Scalars.columns(scalars=[1.0, 1.0]))
    rec.flush()
    rec.disconnect()
    with pytest.raises(RecordingError, match="state/base"):
        make_report(run.run_dir)
