"""The paper's experiment and the other shipped scenarios, in-process, judged from their recordings.

Every assertion reads the real ``telemetry.rrd`` back with Rerun's own reader (deploy.telemetry.recording);
nothing is taken from the memory of the run.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from deploy.scenarios import resolve
from deploy.simulate import simulate
from deploy.telemetry.recording import read_all

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One recorded in-process run per scenario name, made on first use."""
    made: dict[str, tuple] = {}

    def get(name: str):
        if name not in made:
            d = tmp_path_factory.mktemp(name)
            sc = resolve(name)
            res = simulate(sc, record=d)
            made[name] = (sc, res, read_all(d / "telemetry.rrd"), json.loads((d / "summary.json").read_text()))
        return made[name]

    return get


def _v(data, entity):
    t, v = data[entity]
    return t, v[:, 0] if v.shape[1] == 1 else v


def _at(data, entity, t):
    """A scalar entity sampled at times ``t`` (the entities start at different times: truth before the first
    gripper reference)."""
    te, v = _v(data, entity)
    return np.interp(t, te, v)


SCENARIOS = ("paper", "tracking")  #: the paper's controller and the improved one on the same experiment


@pytest.mark.parametrize("name", SCENARIOS)
def test_paper_path_is_completed(runs, name):
    sc, res, data, summary = runs(name)
    t, s = _v(data, "metrics/s")
    assert s.max() >= 1.0 - 1e-9, "s never reached 1: the reference deadlocked"
    assert np.all(np.diff(s) >= -1e-12), "s went backwards"
    assert summary["completed"] and res.completed


@pytest.mark.parametrize("name", SCENARIOS)
def test_paper_base_never_reenters_R_L(runs, name):
    sc, _, data, _ = runs(name)
    _, clearance = _v(data, "metrics/clearance")
    R_L = sc.params.paper.R_L
    outside = np.flatnonzero(clearance >= R_L)
    assert len(outside), "the base started inside R_L and never left"
    after = clearance[outside[0]:]
    assert after.min() >= R_L, f"the base came to {after.min():.3f} m of the obstacle, inside R_L = {R_L} m"
    # the obstacle did act: the base came inside the field R_U
    assert clearance.min() < sc.params.paper.R_U


def _held(t, cond, settle):
    """True where ``cond`` has held for at least ``settle`` [s]."""
    held = np.zeros_like(cond)
    start = None
    for i, ok in enumerate(cond):
        start = (t[i] if start is None else start) if ok else None
        held[i] = ok and t[i] - start >= settle
    return held


@pytest.mark.parametrize("name", SCENARIOS)
def test_paper_base_stands_still_in_the_dead_zone(runs, name):
    """Whenever the reference-base distance, as the base sees it (odometry: the *_est entities), has sat inside
    the dead zone, with the base outside every obstacle field, for longer than the base loop needs to act (two
    2 Hz periods plus five base lags), the true base speed is zero."""
    sc, _, data, _ = runs(name)
    P, rates, plant = sc.params.paper, sc.params.rates, sc.params.plant
    t, cyl = _v(data, "metrics/ref_base_cyl_est")
    sph, speed, clearance = (_at(data, e, t) for e in ("metrics/ref_base_sph_est", "metrics/base_speed",
                                                        "metrics/clearance"))
    m = 0.005  # [m] the base samples odometry and the reference at 2 Hz, the recording at 65 Hz
    laser = 0.02  # [m] the field is judged on a noisy scan; stay this far outside R_U
    inside = (cyl > P.R_LG + m) & (sph < P.R_UG - m) & (clearance > P.R_U + laser)
    held = _held(t, inside, 2.0 / rates.base_hz + 5 * plant.base_lag_s)
    assert held.sum() / rates.truth_hz >= 2.0, "the run spends too little time in the dead zone to judge"
    assert speed[held].max() < 1e-3, f"the base moved at {speed[held].max():.4f} m/s inside the dead zone"
    # and the true distance agrees with the base's view within the odometry drift of the run
    cyl_true = _at(data, "metrics/ref_base_cyl", t)
    assert np.abs(cyl_true - cyl).max() < 0.05


def test_paper_gripper_error_bounded_with_a_5_hz_peak(runs):
    sc, _, data, summary = runs("paper")
    _, err = _v(data, "metrics/gripper_error")
    assert err.max() < 0.06, f"true gripper error reached {err.max():.3f} m"
    assert summary["error_peak_hz"] == pytest.approx(sc.params.rates.odom_hz, abs=0.5), (
        f"largest spectral peak at {summary['error_peak_hz']:.2f} Hz, not at the odometry rate")


def test_deadlock_scenario_completes_by_the_boundary_rule(runs):
    sc, res, data, summary = runs("deadlock")
    assert summary["completed"], "the anti-deadlock scenario did not complete"
    _, clearance = _v(data, "metrics/clearance")
    assert clearance.min() > sc.params.plant.base_radius, "contact with the obstacle"
    assert res.nodes["base"].counters.get("boundary_entries", 0) >= 1, "the boundary rule never fired"


def test_wait_scenario_holds_s_while_out_of_bounds(runs):
    sc, _, data, summary = runs("wait")
    P = sc.params.paper
    t, s = _v(data, "metrics/s")
    C, cyl, sph, cyl_true, sph_true = (_at(data, e, t) for e in (
        "metrics/C", "metrics/ref_base_cyl_est", "metrics/ref_base_sph_est", "metrics/ref_base_cyl",
        "metrics/ref_base_sph"))
    assert summary["completed"], "the waiting scenario never finished: deadlock"
    waiting = C == 0
    assert waiting.sum() / sc.params.rates.truth_hz >= 1.0, "the reference never had to wait"
    # s does not move across a step that starts with C = 0
    assert np.all(np.abs(np.diff(s)[waiting[:-1]]) < 1e-12), "s moved while C = 0"
    # C = 0 exactly when the distance the arm sees (odometry) is outside (R_min, R_max)
    outside = (cyl <= P.R_min) | (sph >= P.R_max)
    assert np.array_equal(waiting, outside), "C and the distance bounds disagree"
    # the true distance was outside too, up to the odometry drift and the 0.2 s age of a 5 Hz sample
    tol = 0.03 + P.V_max / sc.params.rates.odom_hz
    assert np.all(((cyl_true < P.R_min + tol) | (sph_true > P.R_max - tol))[waiting])
    # and the wait ended: s moved again after the last C = 0 sample
    last = np.flatnonzero(waiting)[-1]
    assert s[-1] > s[last]


def test_same_seed_gives_identical_recordings(tmp_path):
    sc = resolve("line")
    a = simulate(sc, duration=8.0, record=tmp_path / "a")
    b = simulate(sc, duration=8.0, record=tmp_path / "b")
    da, db = read_all(tmp_path / "a" / "telemetry.rrd"), read_all(tmp_path / "b" / "telemetry.rrd")
    assert da.keys() == db.keys() and "metrics/gripper_error" in da
    for k in da:
        np.testing.assert_array_equal(da[k][0], db[k][0], err_msg=k)
        np.testing.assert_array_equal(da[k][1], db[k][1], err_msg=k)
    skip = {"wall_s", "real_time_factor"}
    same = {k: v for k, v in a.summary.items() if k not in skip}
    assert same == {k: v for k, v in b.summary.items() if k not in skip}
    # a different seed changes the noise, hence the recording
    c = simulate(dataclasses.replace(sc, seed=sc.seed + 1), duration=8.0, record=tmp_path / "c")
    assert c.summary["gripper_error_rms"] != a.summary["gripper_error_rms"]
