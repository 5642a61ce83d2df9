"""Headline figures of a run: from the recording, and the spectral peak of the gripper error."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.frames import base_positions
from deploy.report.summary import spectral_line, spectral_peak, spectrum, summarise, write_summary
from deploy.telemetry import scene
from deploy.telemetry.recording import read_all

FS = 65.0  #: [Hz] the rate of the recorded metrics


def _published(run) -> dict:
    """The entities the summary uses, computed here from what the fake nodes published."""
    tr, ref = run.truth, run.ref
    t = tr[:, 0]
    rb = base_positions(tr[:, 1:4], run.mount_xy)
    cyl, sph = scene.ref_base_distances(ref[:, 1:4], rb)
    col = lambda v: np.asarray(v, dtype=float).reshape(len(t), -1)  # noqa: E731
    return {"metrics/clearance": (t, col(tr[:, 9])), "metrics/base_speed": (t, col(np.hypot(tr[:, 4], tr[:, 5]))),
            "metrics/gripper_error": (t, col(tr[:, 10])), "metrics/gripper_error_est": (t, col(np.full(len(t), 1e-3))),
            "metrics/ref_base_cyl": (t, col(cyl)), "metrics/ref_base_sph": (t, col(sph)),
            "metrics/s": (t, col(ref[:, 4])), "metrics/C": (t, col(ref[:, 5])), "state/base": (t, tr[:, 1:4]),
            "state/odom": (t[::13], tr[::13, 1:4] + [0.01, 0.0, 0.0])}  # 5 Hz, 1 cm ahead in x (FakePlant.odo)


def test_summary_of_the_recording_gives_the_known_figures(synthetic):
    s = summarise(read_all(synthetic.rrd), synthetic.scenario, wall_seconds=2.0)
    dt = 1 / FS
    assert s["completed"] is True
    assert s["t_completed"] == pytest.approx(synthetic.t_path, abs=1.5 * dt)
    assert s["duration_s"] == pytest.approx(synthetic.t_end, abs=1.5 * dt)
    assert s["real_time_factor"] == pytest.approx(s["duration_s"] / 2.0)
    A = synthetic.ripple_a
    e = synthetic.truth[:, 10]  # the ripple as published
    assert s["gripper_error_max"] == pytest.approx(e.max(), rel=1e-12) and e.max() == pytest.approx(2 * A, rel=1e-2)
    assert s["gripper_error_rms"] == pytest.approx(A * math.sqrt(1.5), rel=1e-2)  # mean of (1 + sin)^2 = 3/2
    assert s["gripper_error_est_max"] == pytest.approx(1e-3)
    assert s["error_peak_hz"] == pytest.approx(synthetic.ripple_hz, abs=0.1)
    assert s["error_peak_amplitude"] == pytest.approx(A, rel=0.1)
    assert s["error_line_hz"] == pytest.approx(synthetic.ripple_hz, abs=0.1)
    assert s["error_odom_peak_hz"] == pytest.approx(synthetic.ripple_hz, abs=0.1)
    assert s["clearance_min"] == pytest.approx(1.0 - 0.02 * synthetic.t_end, abs=0.02 * 1.5 * dt)
    assert s["R_L_entries"] == 0
    assert s["still_s"] == pytest.approx(synthetic.t_end - synthetic.t_path, abs=2 * dt)
    assert s["C_zero_s"] == pytest.approx(synthetic.c_zero[1] - synthetic.c_zero[0], abs=2 * dt)
    # the odometry is 1 cm ahead of the truth in x all along; no laser-corrected pose in this stream
    assert (s["odom_error_rms"], s["odom_error_max"], s["odom_error_final"]) == pytest.approx((0.01,) * 3, abs=1e-9)
    assert s["pose_est_error_rms"] is s["pose_est_error_max"] is s["pose_est_error_final"] is None


def test_summary_from_the_recording_equals_summary_from_the_published_values(synthetic):
    """The .rrd says what the stream said: both give the same headline figures (times are exact to 1 ns)."""
    from_rrd = summarise(read_all(synthetic.rrd), synthetic.scenario, 1.0)
    direct = summarise(_published(synthetic), synthetic.scenario, 1.0)
    assert from_rrd.keys() == direct.keys()
    for k, v in direct.items():
        if isinstance(v, float):
            assert from_rrd[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
        else:
            assert from_rrd[k] == v, k


def test_write_summary_is_strict_json(tmp_path):
    p = write_summary(tmp_path, {"a": float("inf"), "b": [1.0, float("nan")], "c": {"d": 2}})
    assert json.loads(p.read_text()) == {"a": None, "b": [1.0, None], "c": {"d": 2}}


def test_missing_entities_give_none_not_a_crash(synthetic_sc):
    s = summarise({}, synthetic_sc, 1.0)
    assert s["completed"] is False and s["gripper_error_max"] is None and s["error_peak_hz"] is None


def test_sine_amplitude_shows_as_itself():
    t = np.arange(0, 30, 1 / FS)
    f, a = spectrum(t, 0.003 * np.sin(2 * np.pi * 5.0 * t))
    k = np.argmax(a)
    assert f[k] == pytest.approx(5.0, abs=FS / len(t))
    assert a[k] == pytest.approx(0.003, rel=0.2)  # Hann scalloping loss is at most 15 %


@settings(max_examples=40, deadline=None)
@given(f0=st.floats(1.0, 25.0), amp=st.floats(1e-4, 1e-2), drift=st.floats(-1e-3, 1e-3),
       slow=st.floats(0.0, 5e-2), phase=st.floats(0.0, 6.28))
def test_peak_is_the_ripple_not_the_drift(f0, amp, drift, slow, phase):
    """A ripple on top of a linear drift and a slow (0.2 Hz) swing up to 500x larger: the peak is the ripple."""
    t = np.arange(0, 40, 1 / FS)
    e = drift * t + slow * np.sin(2 * np.pi * 0.2 * t) + amp * np.sin(2 * np.pi * f0 * t + phase)
    fp, ap = spectral_peak(t, e)
    assert fp == pytest.approx(f0, abs=2 * FS / len(t))


def test_non_uniform_samples_are_put_on_a_grid():
    rng = np.random.default_rng(0)
    t = np.sort(np.concatenate([np.arange(0, 20, 1 / FS), rng.uniform(0, 20, 50)]))
    fp, _ = spectral_peak(t, 0.002 * np.sin(2 * np.pi * 5.0 * t))
    assert fp == pytest.approx(5.0, abs=0.1)


@settings(max_examples=30, deadline=None)
@given(f0=st.sampled_from([2.0, 5.0, 7.5, 10.0]), amp=st.floats(2e-4, 2e-3), wander=st.floats(5e-3, 3e-2),
       seed=st.integers(0, 10_000))
def test_a_sawtooth_ripple_is_the_line_under_a_larger_slow_wander(f0, amp, wander, seed):
    """Odometry-like steps (a sawtooth at f0) under a slow wander (20 random sines below 0.5 Hz) up to 150x larger,
    and white noise: the largest peak above 0.5 Hz may sit in the wander, the largest *line* is the ripple."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 60, 1 / FS)
    fw, pw, aw = rng.uniform(0.02, 0.45, 20), rng.uniform(0, 2 * np.pi, 20), rng.uniform(0, 1, 20)
    slow = (aw[:, None] * np.sin(2 * np.pi * fw[:, None] * t + pw[:, None])).sum(axis=0)
    e = wander * slow / np.abs(slow).max() + amp * ((t * f0) % 1.0) + rng.normal(scale=0.05 * amp, size=len(t))
    f, prominence = spectral_line(t, e)
    assert f == pytest.approx(f0, abs=2 * FS / len(t))
    assert prominence >= 5.0


def test_no_line_in_white_noise():
    rng = np.random.default_rng(7)
    t = np.arange(0, 60, 1 / FS)
    f, prominence = spectral_line(t, rng.normal(size=len(t)), min_prominence=20.0)
    assert f is None and prominence is None


def test_the_error_from_5s_and_when_the_estimate_came_within_5mm():
    """From t = 5 s the start's transient is left out; the estimate's first sample within 5 mm of the truth; the
    alarm's time from its 1 Hz gauge (the robustness table's figures, deploy/report/robustness.py)."""
    from deploy.report.summary import MISMATCH_ENTITY
    from deploy.scenarios import resolve

    t = np.arange(0.0, 20.0, 0.1)
    e = np.where(t < 2.0, 0.1, np.where(t < 8.0, 0.002, 0.001))
    truth = np.column_stack((t * 0.01, np.zeros_like(t), np.zeros_like(t)))
    est = truth + np.where(t[:, None] < 1.0, 0.05, 0.001) * np.array([1.0, 0.0, 0.0])
    alarm = (np.array([5.0, 6.0, 7.0]), np.array([[1.0], [1.0], [0.0]]))
    data = {"metrics/gripper_error": (t, e[:, None]), "state/base": (t, truth), "state/base_est": (t, est),
            MISMATCH_ENTITY: alarm}
    s = summarise(data, resolve("tracking"), 1.0)
    assert s["gripper_error_max"] == pytest.approx(0.1) and s["gripper_error_max_from_5s"] == pytest.approx(0.002)
    late = e[t >= 5.0]
    assert s["gripper_error_rms_from_5s"] == pytest.approx(float(np.sqrt(np.mean(late**2))))
    assert s["t_pose_est_within_5mm"] == pytest.approx(1.0)
    assert s["map_mismatch_s"] == pytest.approx(2.0)
    never = summarise({**data, "state/base_est": (t, truth + 0.01)}, resolve("tracking"), 1.0)
    assert never["t_pose_est_within_5mm"] is None  # never within 5 mm: no time, not 0
    short = summarise({"metrics/gripper_error": (t[:40], e[:40, None])}, resolve("tracking"), 1.0)
    assert short["gripper_error_max_from_5s"] is short["gripper_error_rms_from_5s"] is None  # a run under 5 s
    off = summarise({}, resolve("paper"), 1.0)
    assert off["t_pose_est_within_5mm"] is None and off["map_mismatch_s"] is None  # no landmarks: not checked
