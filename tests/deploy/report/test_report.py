"""``remanip report``: the paper's figures from a recording on disk."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from deploy.report.figures import make_report
from deploy.telemetry.recording import RecordingError


def _image(p):
    import matplotlib.image as mpimg

    return mpimg.imread(str(p))


@pytest.fixture
def drawn(monkeypatch):
    """file name -> the matplotlib Figure saved as it: what the report plotted, read back from its Line2D objects."""
    from matplotlib.figure import Figure

    figures, save = {}, Figure.savefig

    def keep(fig, fname, *a, **kw):
        figures[Path(fname).name] = fig
        return save(fig, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", keep)
    return figures


def _line(ax, label: str):
    """The one line of ``ax`` whose legend label contains ``label``: its (x, y) data."""
    found = [ln for ln in ax.get_lines() if label in str(ln.get_label())]
    assert len(found) == 1, (label, [ln.get_label() for ln in ax.get_lines()])
    return np.asarray(found[0].get_xdata(), dtype=float), np.asarray(found[0].get_ydata(), dtype=float)


def _rb(truth: np.ndarray, mount_xy) -> np.ndarray:
    """r_b (x, y) by hand: base (x, y) + Rz(theta) mount_xy."""
    x, y, th = truth[:, 1], truth[:, 2], truth[:, 3]
    mx, my = mount_xy
    return np.column_stack([x + np.cos(th) * mx - np.sin(th) * my, y + np.sin(th) * mx + np.cos(th) * my])


@pytest.mark.timeout(120)
def test_report_plots_the_recorded_run(synthetic, tmp_path, drawn):
    """Each figure plots the run that was published (the synthetic stream's own log, not the recording), read back
    from the figure's lines: paths, reference-base distances against the reference's x, and the gripper error with
    its 5 Hz ripple as the largest spectral line, of the ripple's amplitude."""
    run = tmp_path / "copy"
    shutil.copytree(synthetic.run_dir, run)  # only the files: nothing of the run is in memory here
    files = make_report(run)
    assert [f.name for f in files] == ["paths.png", "distance.png", "error.png"]
    for f in files:  # and they were rendered: a real image, not an empty canvas
        assert f.parent == run and f.is_file(), f
        img = _image(f)
        assert img.shape[0] > 300 and img.shape[1] > 800 and img[..., :3].std() > 0.05, f
    tr, ref, sc = synthetic.truth, synthetic.ref, synthetic.scenario
    rb = _rb(tr, synthetic.mount_xy)

    (ax,) = drawn["paths.png"].axes
    x, y = _line(ax, "base r_b")
    np.testing.assert_allclose(np.column_stack([x, y]), rb, atol=1e-9)
    x, y = _line(ax, "gripper r_g")
    np.testing.assert_allclose(np.column_stack([x, y]), tr[:, 6:8], atol=1e-9)
    x, y = _line(ax, "reference path")
    assert x[0] == pytest.approx(sc.path.p(0.0)[0]) and x[-1] == pytest.approx(sc.path.p(1.0)[0])
    (o,) = sc.obstacles  # the paper's one obstacle, with its R_L circle R_L from the surface
    x, y = _line(ax, "R_L =")
    np.testing.assert_allclose(np.hypot(x - o.centre[0], y - o.centre[1]), o.radius + sc.params.paper.R_L, atol=1e-3)

    (ax,) = drawn["distance.png"].axes
    d = ref[:, 1:3] - rb
    x, y = _line(ax, "cylindrical")
    np.testing.assert_allclose(x, ref[:, 1], atol=1e-9)  # against the reference's x
    np.testing.assert_allclose(y, np.hypot(d[:, 0], d[:, 1]), atol=1e-9)
    x, y = _line(ax, "spherical")
    np.testing.assert_allclose(y, np.linalg.norm(ref[:, 1:4] - np.column_stack([rb, np.zeros(len(rb))]), axis=1),
                               atol=1e-9)

    ax_e, ax_t, ax_f = drawn["error.png"].axes  # against the reference's x (Figure 7), against time, spectrum
    x, y = _line(ax_e, "true")
    np.testing.assert_allclose(x, ref[:, 1], atol=1e-9)
    np.testing.assert_allclose(y, 1e3 * tr[:, 10], atol=1e-9)  # [mm]: the ripple A (1 + sin(2 pi 5 t))
    x, _ = _line(ax_t, "true")
    np.testing.assert_allclose(x, tr[:, 0], atol=1e-9)
    x, y = _line(ax_f, "largest line")
    assert x[0] == pytest.approx(synthetic.ripple_hz, abs=0.1)
    assert y[0] == pytest.approx(1e3 * synthetic.ripple_a, rel=0.1)  # a sine of amplitude A shows as A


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


#: an axis label: a quantity in words, then its unit in brackets ("reference x [m]", "gripper error [mm]")
AXIS_LABEL = r"[A-Za-z][\w'|,. -]*\S \[[^\]]+\]"


def test_every_axis_of_every_figure_names_a_quantity_and_its_unit(synthetic, tmp_path, drawn):
    import re

    make_report(synthetic.run_dir, out_dir=tmp_path)
    assert set(drawn) == {"paths.png", "distance.png", "error.png"}
    for name, fig in drawn.items():
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                assert re.fullmatch(AXIS_LABEL, label), f"{name}: axis label {label!r}"
