"""Laser localisation in closed loop (issue 14): the real plant, arm and base in-process, the odometry drifting
five times faster than the default, judged from the recording (Rerun's reader), never from the run's memory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.params import LocalisationParams
from deploy.scenarios import resolve
from deploy.simulate import simulate
from deploy.telemetry.recording import read_all

pytestmark = pytest.mark.timeout(600)
RUN_S = 25.0  #: [s] simulated


def _run(tmp_path, landmarks: bool):
    sc = resolve("tracking")
    p = sc.params
    sc = sc.with_params(plant=dataclasses.replace(p.plant, odom_drift_scale=0.05, odom_drift_theta_rate=0.01),
                        localisation=dataclasses.replace(p.localisation, landmarks=landmarks))
    d = tmp_path / ("on" if landmarks else "off")
    simulate(sc, duration=RUN_S, record=d)
    return read_all(d / "telemetry.rrd")


def _pose_error(data, entity):
    """[m] planar distance of ``entity``'s (x, y) from the true base at the entity's own times."""
    t, v = data[entity]
    tb, b = data["state/base"]
    return np.hypot(v[:, 0] - np.interp(t, tb, b[:, 0]), v[:, 1] - np.interp(t, tb, b[:, 1]))


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_the_laser_removes_the_odometry_drift_in_closed_loop(tmp_path):
    on, off = _run(tmp_path, True), _run(tmp_path, False)
    odom = _pose_error(on, "state/odom")
    assert odom[-1] > 0.02, "the odometry should have drifted by more than 2 cm"
    est = _pose_error(on, "state/base_est")
    assert _rms(est) < 0.004 and est[-1] < 0.005, (_rms(est), est[-1])
    e_on, e_off = on["metrics/gripper_error"][1][:, 0], off["metrics/gripper_error"][1][:, 0]
    late = slice(len(e_on) // 2, None)  # once the drift has grown
    assert _rms(e_on[late]) < 0.5 * _rms(e_off[late]), (_rms(e_on[late]), _rms(e_off[late]))
    assert on["health/base/counters/loc_matched"][1][-1, 0] > 100
    assert "state/base_est" not in off and "health/base/counters/loc_matched" not in off
    raw = on.get("health/arm/counters/pose_est_raw")
    assert raw is None or raw[1][-1, 0] < 10, "the arm ran on raw odometry beyond its first steps"


def test_the_switch_is_a_scenario_field():
    assert resolve("tracking").params.localisation.landmarks
    assert not resolve("paper").params.localisation.landmarks
    assert LocalisationParams().landmarks is False
