"""Checks of a fault row (deploy/faults/check.py) on a made-up probe timeline: no processes, no Zenoh."""

from __future__ import annotations

import threading
import time

from deploy.faults.check import Deadlines, Trial
from deploy.faults.timeline import Timeline

RATE = 65.0  #: [Hz] ground truth, as the plant publishes it


class _Sys:
    """What the checks read of a system: the truth probe's timeline."""

    def __init__(self, tl: Timeline) -> None:
        self.truth_probe = self
        self.timeline = tl


def _truth(tl: Timeline, t0: float, t1: float, behind) -> None:
    """Ground truth sent over [t0, t1) on the probe's clock, stamped on it, with plant time ``behind(t)`` [s] behind
    the plant's own clock; received 1 ms later."""
    for k in range(int((t1 - t0) * RATE)):
        t = t0 + k / RATE
        tl.add({"k": "truth", "t": t + 0.001, "st": t, "pt": t - behind(t), "snd": "plant", "inc": 1})


def _stalled(stretch: float) -> tuple[Trial, float, float]:
    """A plant stalled 1 s (no truth sent in it) that then runs ``stretch`` [s] behind its clock; a window long past."""
    t_b = time.monotonic() - 60.0
    t_a = t_b + 1.0
    tl = Timeline()
    _truth(tl, t_b - 3.0, t_b, lambda t: 0.0)
    _truth(tl, t_a, t_a + 6.0, lambda t: stretch)
    return Trial(_Sys(tl), "made up", "", Deadlines(0.05, 1.5, 0.7, 1.0, 0.5)), t_b, t_a


def test_a_plant_that_caught_up_holds_and_one_that_stretched_its_time_fails():
    T, t_b, t_a = _stalled(0.0)
    T.plant_time(t_b, t_a)
    assert T.row().status == "holds" and "0 ms behind its clock" in T.row().observed
    T, t_b, t_a = _stalled(1.0)  # the stall's second lost, not integrated
    T.plant_time(t_b, t_a)
    assert T.row().status == "fails" and "plant time did not catch up: 1.00 s" in T.row().problems[0]


def test_without_ground_truth_a_second_after_the_stall_plant_time_is_not_checked_never_a_pass():
    """The check once ran only if the sample a second after the stall happened to be in already (a row that
    recovered within the second skipped it in silence)."""
    t_b = time.monotonic() - 60.0
    tl = Timeline()
    _truth(tl, t_b - 3.0, t_b, lambda t: 0.0)  # nothing after the stall
    T = Trial(_Sys(tl), "made up", "", Deadlines(0.05, 1.5, 0.7, 1.0, 0.5))
    T.plant_time(t_b, t_b + 1.0)
    row = T.row()
    assert row.status == "not checked" and row.ok
    assert row.unchecked == ["plant time: no ground truth a second after the stall"]


def test_the_plant_time_check_waits_for_the_sample_a_second_after_the_stall():
    """Called 0.7 s after the stall cleared (a quick recovery): the sample a second after it arrives while the check
    waits, and is judged."""
    t_b = time.monotonic() - 1.1
    t_a = t_b + 0.4
    tl = Timeline()
    _truth(tl, t_b - 3.0, t_b, lambda t: 0.0)
    T = Trial(_Sys(tl), "made up", "", Deadlines(0.05, 1.5, 0.7, 1.0, 0.5))
    late = threading.Timer(0.4, _truth, (tl, t_a, t_a + 3.0, lambda t: 0.0))  # the probe receives them meanwhile
    late.start()
    T.plant_time(t_b, t_a)
    late.join()
    assert T.row().status == "holds" and "0 ms behind its clock" in T.row().observed


class _ArmSys(_Sys):
    """A system whose every probe is one timeline (the arm's references among it)."""

    def probe_of(self, _name: str):
        return self


def _refs(tl: Timeline, t0: float, t1: float, C) -> None:
    """The arm's references sent over [t0, t1) at 65 Hz with coordination factor ``C(t)``, received 2 ms later."""
    for k in range(int((t1 - t0) * RATE)):
        t = t0 + k / RATE
        tl.add({"k": "ref", "t": t + 0.002, "st": t, "snd": "arm", "inc": 1, "C": C(t), "s": 0.1})


def test_the_arm_holds_from_the_hold_that_lasts_to_the_end_of_the_fault_not_a_passing_c_zero_before_it():
    """The stale odometry row once judged the arm's pose from a C = 0 10 ms after the injection (a passing hold on a
    late joint state), while the arm still tracked for 0.4 s: 0.035 rad moved. The hold the fault causes is the
    one that lasts until the fault ends."""
    t0 = time.monotonic() - 60.0
    t1 = t0 + 2.0
    tl = Timeline()
    _refs(tl, t0 - 1.0, t1, lambda t: 0.0 if t0 + 0.005 <= t < t0 + 0.03 or t >= t0 + 0.4 else 0.8)
    T = Trial(_ArmSys(tl), "made up", "", Deadlines(0.05, 1.5, 0.7, 1.0, 0.5))
    T.mark(t0)
    assert T.c_zero() - t0 < 0.05  # the first C = 0 is the passing one
    t_hold = T.c_zero(until=t1)
    assert 0.4 <= t_hold - t0 < 0.4 + 1.5 / RATE
    assert T.row().status == "holds" and "C = 0 after 0.4" in T.row().observed


def test_a_hold_that_ends_before_the_fault_does_is_no_hold():
    t0 = time.monotonic() - 60.0
    t1 = t0 + 2.0
    tl = Timeline()
    _refs(tl, t0 - 1.0, t1, lambda t: 0.0 if t0 + 0.4 <= t < t0 + 1.5 else 0.8)  # tracking again 0.5 s early
    T = Trial(_ArmSys(tl), "made up", "", Deadlines(0.05, 1.5, 0.7, 1.0, 0.5))
    T.mark(t0)
    assert T.c_zero(until=t1) is None
    assert T.row().status == "fails" and T.row().problems == ["C = 0: never seen"]
