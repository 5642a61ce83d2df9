"""Laser localisation in closed loop (issue 14): the real plant, arm and base in-process, the odometry drifting
five times faster than the default, judged from the recording (Rerun's reader), never from the run's memory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.params import LocalisationParams
from deploy.report.summary import pose_error
from deploy.scenarios import resolve
from deploy.simulate import simulate
from deploy.telemetry import scene
from deploy.telemetry.bridge import LANDMARK_LIFT
from deploy.telemetry.recording import entity_paths, read_all, read_strips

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
    return pose_error(data, entity)[1]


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


def test_the_matched_landmarks_are_drawn_in_the_3d_view_at_the_estimate_rate(tmp_path):
    """A short tracking run with every message through the wire codec, read back with Rerun's reader:
    ``world/landmarks/matched`` has one row per estimate (5 Hz, on the times of ``state/base_est``); the rows
    after the first name the scenario's one obstacle, drawn as its outline just above the floor; with the
    switch off there is no such entity."""
    sc = resolve("tracking")
    run_s = 8.0
    simulate(sc, duration=run_s, record=tmp_path / "on", codec=True)
    rrd = tmp_path / "on" / "telemetry.rrd"
    rows = read_strips(rrd, "world/landmarks/matched")
    t_est = read_all(rrd)["state/base_est"][0]
    assert len(rows) == len(t_est) == pytest.approx(5 * run_s, abs=2)
    np.testing.assert_allclose([r[0] for r in rows], t_est, atol=1e-9)
    (c, radius), = [(np.array(o.centre), o.radius) for o in sc.obstacles]
    drawn = [r for r in rows if r[1]]
    assert len(drawn) >= len(rows) - 2, "the obstacle is in view all along: nearly every estimate fused it"
    for _, strips, labels in drawn:
        assert labels == ["landmark: obstacle 0"] and len(strips) == 1
        pts = strips[0]
        np.testing.assert_allclose(np.hypot(*(pts[:, :2] - c).T), radius, atol=1e-5)
        np.testing.assert_allclose(pts[:, 2], scene.FLOOR_Z + LANDMARK_LIFT, atol=1e-5)
    off = sc.with_params(localisation=dataclasses.replace(sc.params.localisation, landmarks=False))
    simulate(off, duration=2.0, record=tmp_path / "off")
    assert "world/landmarks/matched" not in entity_paths(tmp_path / "off" / "telemetry.rrd")
    assert "world/landmarks/matched" in entity_paths(rrd)


def test_the_switch_is_a_scenario_field():
    assert resolve("tracking").params.localisation.landmarks
    assert not resolve("paper").params.localisation.landmarks
    assert LocalisationParams().landmarks is False


def test_a_moved_landmark_raises_map_mismatch_in_health_summary_and_viewer_and_the_run_keeps_to_odometry(tmp_path):
    """The tracking scenario with its one obstacle 10 cm off its mapped place in the world ([world] obstacles), 12 s
    simulated: the alarm stands from its first second on (base health, summary.json's map_mismatch_s, the viewer's
    marker and a WARN event), nothing is fused, and the published estimate is the odometry."""
    from common.obstacles import CircleObstacle
    from deploy.report.summary import summarise

    sc = resolve("tracking")
    o = sc.obstacles[0]
    sc = dataclasses.replace(sc, world_obstacles=(CircleObstacle((o.centre[0] + 0.1, o.centre[1]), o.radius),))
    d = tmp_path / "moved"
    simulate(sc, duration=12.0, record=d)
    data = read_all(d / "telemetry.rrd")
    s = summarise(data, sc, 1.0)
    assert 8.0 <= s["map_mismatch_s"] <= 12.5, s["map_mismatch_s"]
    assert data["health/base/counters/loc_map_mismatch"][1][-1, 0] == 1
    assert "health/base/counters/loc_matched" not in data
    assert "world/alarms/map_mismatch" in entity_paths(d / "telemetry.rrd")
    est, odom = data["state/base_est"], data["state/odom"]
    t = est[0][est[0] > 2.0]
    assert np.allclose(np.interp(t, est[0], est[1][:, 0]), np.interp(t, odom[0], odom[1][:, 0]), atol=0.002)
