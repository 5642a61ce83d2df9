"""The report's figures judged by what they plot (matplotlib artists), not by their files."""

from __future__ import annotations

import numpy as np

from deploy.report import figures
from deploy.telemetry.recording import load_run_metadata, read_all


def _load(run):
    return read_all(run.rrd), load_run_metadata(run.run_dir)


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_figure_7_is_drawn_against_the_reference_x_with_time_as_a_second_panel(synthetic):
    data, sc = _load(synthetic)
    fig = figures.error_figure(data, sc)
    ax_x, ax_t, ax_f = fig.axes
    assert ax_x.get_xlabel() == "reference x [m]" and ax_t.get_xlabel() == "time [s]"
    assert ax_f.get_xlabel() == "frequency [Hz]"
    t, e = data["metrics/gripper_error"]
    true_x = _lines(ax_x)["true ||r_dg - r_g||"]
    tr, r_dg = data["state/ref"]
    np.testing.assert_allclose(true_x.get_xdata(), np.interp(t, tr, r_dg[:, 0]))
    np.testing.assert_allclose(true_x.get_ydata(), 1e3 * e[:, 0])
    np.testing.assert_allclose(_lines(ax_t)["true ||r_dg - r_g||"].get_xdata(), t)


def test_the_estimate_and_the_truth_are_both_readable(synthetic):
    """The estimate lies under the truth as a wide light band, the truth a thin line on top."""
    data, sc = _load(synthetic)
    for ax in figures.error_figure(data, sc).axes[:2]:
        lines = _lines(ax)
        est, true = lines["arm's estimate ||r_dg - r_g,est||"], lines["true ||r_dg - r_g||"]
        assert est.get_zorder() < true.get_zorder()
        assert est.get_linewidth() >= 3 * true.get_linewidth() and est.get_alpha() < 1
        assert len(est.get_ydata()) == len(data["metrics/gripper_error_est"][0])


def test_coinciding_distances_stay_visible(synthetic):
    data, sc = _load(synthetic)
    cyl, sph = data["metrics/ref_base_cyl"][1][:, 0], data["metrics/ref_base_sph"][1][:, 0]
    assert np.allclose(cyl, sph)  # the synthetic reference is at shoulder height: the series coincide
    lines = _lines(figures.distance_figure(data, sc).axes[0])
    band, line = lines["cylindrical ||r~_dgb||"], lines["spherical ||r_dgb||"]
    np.testing.assert_allclose(band.get_ydata(), cyl)
    np.testing.assert_allclose(line.get_ydata(), sph)
    assert band.get_zorder() < line.get_zorder() and band.get_linewidth() >= 3 * line.get_linewidth()


def test_a_partial_run_says_so_in_its_titles(recorder, synthetic, tmp_path):
    data, sc = _load(synthetic)  # the path is completed (s = 1): no such note
    assert all("partial" not in ax.get_title() for ax in figures.error_figure(data, sc).axes)
    run = recorder(tmp_path, t_end=10.0)  # half of the synthetic path (20 s)
    data, sc = _load(run)
    titles = [figures.paths_figure(data, sc).axes[0].get_title(), figures.distance_figure(data, sc).axes[0].get_title(),
              figures.error_figure(data, sc).axes[0].get_title()]
    for t in titles:
        assert "partial run: path not completed, s reached 0.50" in t, t
