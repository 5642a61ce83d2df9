"""The gripper's excursion (deploy/report/excursion.py) on synthetic series, and its verdict in a fault row
(deploy/faults/check.py, Trial.excursion) on a made-up probe timeline: no processes, no Zenoh."""

from __future__ import annotations

import math
import time

import pytest

from common.params import Params
from deploy.faults.check import Deadlines, Trial
from deploy.faults.runner import matrix, summary
from deploy.faults.timeline import Timeline
from deploy.report import excursion as ex

P = Params()
RATE = 65.0  #: [Hz] truth and references, as the plant and the arm publish them


def _series(t0: float, t1: float, gripper, reference, inc: int = 1, lag: float = 0.002):
    """Truth ``(t, stamp, inc, r_g)`` and references ``(t_plant, r_dg)`` at 65 Hz over [t0, t1): the gripper at
    ``gripper(t)``, the reference at ``reference(t)`` computed from the joint state ``lag`` before each truth."""
    n = int((t1 - t0) * RATE)
    ts = [t0 + k / RATE for k in range(n)]
    return [(t, t, inc, gripper(t)) for t in ts], [(t - lag, reference(t - lag)) for t in ts]


def _line(t: float) -> list[float]:
    return [0.1 * t, 0.0, 0.5]


def test_a_gripper_on_its_reference_has_no_excursion_and_a_fling_is_measured_with_its_z_part():
    def flung(t: float) -> list[float]:
        x = _line(t)
        return [x[0] + 0.3, x[1] + 0.4, x[2] + 0.2] if 10.0 <= t < 10.5 else x

    truth, refs = _series(5.0, 15.0, flung, _line)
    s = ex.pair(truth, refs)
    assert len(s) == len(truth)
    calm = ex.excursion(s, 5.0, 9.9)
    assert calm.e < 1e-3 and calm.e_z < 1e-9
    x = ex.excursion(s, 9.0, 15.0)
    assert x.e == pytest.approx(math.sqrt(0.3 ** 2 + 0.4 ** 2 + 0.2 ** 2), abs=1e-3)
    assert x.e_z == pytest.approx(0.2, abs=1e-9)
    assert 10.0 <= x.t_max < 10.5
    assert ex.excursion(s, 20.0, 30.0) is None  # nothing in the window: not measured


def test_each_truth_is_paired_with_the_newest_reference_computed_before_it_not_a_later_one():
    truth = [(1.0, 1.0, 1, [0.0, 0.0, 0.0])]
    refs = [(0.5, [1.0, 0.0, 0.0]), (0.9, [0.0, 0.0, 0.1]), (1.1, [5.0, 0.0, 0.0])]
    (s,) = ex.pair(truth, refs)
    assert s.e == pytest.approx(0.1) and s.e_z == pytest.approx(0.1)
    assert ex.pair(truth, [(1.2, [0.0, 0.0, 0.0])]) == []  # no reference yet: left out, not an error of 0


def test_a_restarted_plant_is_not_paired_with_references_of_the_process_before():
    """A new plant starts at the scenario's start pose: its truth against the held reference of the old world would
    read as metres of excursion. It pairs only with references computed from its own joint states."""
    truth_a, refs_a = _series(0.0, 5.0, _line, _line, inc=1)
    start = lambda t: [0.0, -0.6, 0.5]  # noqa: E731
    truth_b = [(t, t, 2, start(t)) for t in (7.0 + k / RATE for k in range(130))]
    refs_b = [(t - 0.002, start(t)) for t, *_ in truth_b[10:]]  # the arm answers the new plant from its 10th tick
    s = ex.pair(truth_a + truth_b, refs_a + refs_b)
    assert len(s) == len(truth_a) + len(truth_b) - 10
    assert ex.excursion(s, 0.0, 10.0).e < 1e-3


def test_the_bound_is_the_steady_error_plus_the_base_travel_while_the_arm_holds_plus_braking():
    b = ex.bound(P, 0.015, 0.004, 0.1)
    s, base_hz = P.safety, P.rates.base_hz
    t_h = max(max(s.ref_stale_s, s.scan_stale_s, s.odom_stale_s) + 1 / base_hz,
              s.odom_frozen_s + 1 / P.rates.odom_hz + 1 / base_hz, s.base_cmd_timeout_periods / base_hz) + ex.SLACK_S
    assert ex.hold_time(P) == pytest.approx(t_h) == pytest.approx(2.0)  # frozen odometry's detection, defaults
    travel = 0.1 * (t_h + P.plant.base_lag_s) + 0.1 ** 2 / (2 * P.plant.base_accel_max)
    assert b.travel == pytest.approx(travel)
    assert b.brake == pytest.approx((P.paper.v_ref + P.paper.V_max) * s.torque_timeout_s)
    assert b.total == pytest.approx(0.015 + travel + b.brake)
    assert b.z == pytest.approx(0.004 + ex.DZ)
    assert ex.bound(P, 0.0, 0.0, 10.0).travel == ex.bound(P, 0.0, 0.0, P.paper.V_max).travel  # at most V_max
    assert ex.bound(P, 0.0, 0.0, 0.0).travel == 0.0  # a base at rest travels nowhere


def test_the_issues_figures_fail_the_bound_a_base_carrying_the_held_gripper_does_not():
    """The two excursions of the report (63 mm, 46 mm of it in z, steady 15 mm; and 1.2 m) fail; a held gripper
    carried 0.15 m by the base at 0.1 m/s, z unchanged, holds."""
    b = ex.bound(P, 0.015, 0.005, 0.1)
    assert not ex.Excursion(0.063, 0.046, 0.0, 100).within(b)  # in z: 46 mm > 5 + 20 mm
    assert not ex.Excursion(1.2, 0.86, 0.0, 100).within(b)
    assert ex.Excursion(0.15, 0.006, 0.0, 100).within(b)


# ---------------------------------------------------------------- in a fault row (made-up probe timeline)

class _Sys:
    """What Trial.excursion reads of a system: one probe's timeline, the scenario's parameters."""

    def __init__(self, tl: Timeline) -> None:
        self.truth_probe = self
        self.timeline = tl

    def probe_of(self, _name: str):
        return self


def _trial(gripper, t_fault: float, tl: Timeline | None = None) -> Trial:
    tl = tl or Timeline()
    truth, refs = _series(t_fault - 5.0, t_fault + 6.0, gripper, _line)
    for t, st, inc, rg in truth:
        tl.add({"k": "truth", "t": t + 0.001, "st": st, "snd": "plant", "inc": inc, "v": 0.1, "rg": rg})
    for tp, rdg in refs:
        tl.add({"k": "ref", "t": tp + 0.004, "st": tp + 0.003, "snd": "arm", "inc": 1, "tp": tp, "rdg": rdg, "C": 1})
    T = Trial(_Sys(tl), "made up", "", Deadlines(0.05, 1.5, 0.7, 1.0, 0.5))
    T.mark(t_fault)
    T.t_recovered = t_fault + 1.0
    return T


def test_a_row_whose_gripper_went_beyond_its_bound_fails_and_says_by_how_much():
    t_f = time.monotonic() - 50.0  # a window that has passed: nothing to wait for

    def flung(t: float) -> list[float]:
        x = _line(t)
        return [x[0], x[1] + 0.9, x[2] + 0.3] if t_f + 0.2 <= t < t_f + 0.6 else x

    T = _trial(flung, t_f)
    T.excursion(0.0, P)
    row = T.row()
    assert row.status == "fails"
    assert row.excursion.startswith("0.949 m (z 0.300 m)"), row.excursion
    assert any("gripper excursion 0.949 m > bound" in p for p in row.problems), row.problems
    assert any("in z 0.300 m" in p for p in row.problems), row.problems


def test_a_row_on_its_path_holds_with_its_excursion_and_bound_in_the_matrix():
    T = _trial(_line, time.monotonic() - 50.0)
    T.excursion(0.0, P)
    row = T.row()
    assert row.status == "holds", row.problems
    assert "bound 0.2" in row.excursion  # 0.21 m of base travel at 0.1 m/s, + 0.015 m braking
    assert row.excursion in matrix([row])


def test_a_row_without_ground_truth_in_its_window_is_not_checked_never_a_pass():
    T = _trial(_line, time.monotonic() - 500.0)
    T.mark(time.monotonic() - 50.0)  # long after the made-up series
    T.t_recovered = None
    T.excursion(0.0, P)
    row = T.row()
    assert row.status == "not checked" and row.ok
    assert row.excursion.startswith("not checked")
    assert "1 not checked" in summary([row]) and "0 hold" in summary([row])


def test_a_gripper_already_off_its_path_before_the_fault_gives_no_bound_and_no_pass():
    """A row after one that left the arm stuck 0.7 m off its reference: a bound from that "steady" error would pass
    anything; the row is not checked instead (never a pass)."""
    T = _trial(lambda t: [x + d for x, d in zip(_line(t), (0.0, 0.7, 0.0))], time.monotonic() - 50.0)
    T.excursion(0.0, P)
    row = T.row()
    assert row.status == "not checked" and "0.700 m off its reference before the fault" in row.unchecked[0]
    assert row.excursion.startswith("0.700 m (z 0.000 m), not checked")
