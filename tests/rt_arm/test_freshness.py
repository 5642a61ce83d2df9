"""rt_arm.freshness: input age net of the receiver's own stalls, and late arrivals."""

from __future__ import annotations

import pytest

from common.bus import Slot
from rt_arm.freshness import DRIFT, Freshness, OwnStalls, Transit


def _fresh() -> tuple[Slot, OwnStalls, Freshness]:
    slot, stalls = Slot("plant/joint_state"), OwnStalls()
    return slot, stalls, Freshness(slot, stalls)


def test_nothing_received_is_infinitely_old():
    _, _, f = _fresh()
    assert f.age(0.0) == float("inf")


def test_a_stall_after_the_reception_is_not_blamed_on_the_sender():
    slot, stalls, f = _fresh()
    slot.t_rx = 1.0
    assert f.age(1.004) == pytest.approx(0.004)
    stalls.add(1.06, 0.05)  # the tick at 1.06 s found itself 50 ms late
    assert f.age(1.06) == pytest.approx(0.01)


def test_an_input_received_just_before_a_freeze_is_credited_the_whole_freeze():
    """The SIGSTOP case: ticks at 1.000 s, messages until 1.010 s, frozen 2 s, the first tick after it."""
    slot, stalls, f = _fresh()
    slot.t_rx = 1.000
    assert f.age(1.000) == pytest.approx(0.0)
    slot.t_rx = 1.010  # received after the last tick, before the freeze
    stalls.add(3.015, 1.995)
    assert f.age(3.015) < 0.1  # not mistaken for 2 s of silence from the plant
    assert f.age(3.015) == pytest.approx(0.01)


def test_an_input_received_after_the_stall_gets_no_credit_and_real_silence_still_counts():
    slot, stalls, f = _fresh()
    stalls.add(1.0, 0.5)
    slot.t_rx = 1.2
    assert f.age(1.3) == pytest.approx(0.1)
    assert f.age(2.2) == pytest.approx(1.0)  # the sender fell silent: its age grows with on-time ticks


def test_only_the_last_stalls_are_remembered_and_forgetting_only_makes_inputs_older():
    stalls = OwnStalls(keep=2)
    for k in range(4):
        stalls.add(float(k + 1), 0.1)
    assert stalls.total == pytest.approx(0.4)
    assert stalls.since(3.5) == pytest.approx(0.1)
    assert stalls.since(0.0) == pytest.approx(0.2)  # the two stalls at 1 s and 2 s are forgotten


def test_transit_lateness_is_relative_to_the_quickest_transit_whatever_the_clock_offset():
    tr = Transit()
    offset = 1234.5  # the sender's clock is not the receiver's
    assert tr.late(0.0 + offset + 0.0003, 0.0) == 0.0
    assert tr.late(0.001 + offset + 0.0002, 0.001) == 0.0  # quicker: the new least transit
    assert tr.late(0.002 + offset + 0.0052, 0.002) == pytest.approx(0.005, abs=1e-6)


def test_a_backlog_found_after_a_freeze_is_seconds_late_although_it_arrives_now():
    tr = Transit()
    for k in range(100):  # 1 kHz, 0.3 ms transit
        assert tr.late(k * 1e-3 + 3e-4, k * 1e-3) == 0.0
    late = [tr.late(2.1 + j * 1e-5, 0.1 + j * 1e-3) for j in range(2000)]  # sent during the 2 s freeze
    assert late[0] == pytest.approx(2.0, abs=1e-3)
    assert all(x > 0.05 for x in late[:1900])  # the plant's watchdog has braked long before these
    assert tr.late(2.2 + 3e-4, 2.2) == 0.0  # live again


def test_a_restarted_sender_with_an_older_clock_starts_the_least_transit_over():
    tr = Transit()
    tr.late(100.0, 99.9997)
    assert tr.late(100.1, 0.0003) == 0.0  # stamps went backwards: a new clock, not a late message
    assert tr.late(100.101, 0.0013) == 0.0


def test_the_least_transit_may_creep_up_with_clock_drift():
    tr = Transit()
    tr.late(0.0, 0.0)
    t = 1000.0
    assert tr.late(t + DRIFT * t * 0.5, t) == 0.0  # drift within 100 ppm is no lateness
