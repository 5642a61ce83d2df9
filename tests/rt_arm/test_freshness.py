"""rt_arm.freshness: input age net of the receiver's own stalls, and late arrivals."""

from __future__ import annotations

import numpy as np
import pytest

from common.bus import Slot
from common.clock import PlantTime
from common.messages import JointState
from rt_arm.freshness import Freshness, OwnStalls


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


def test_a_stale_state_stamped_fresh_gets_no_credit():
    """Judged in plant time: a state received now whose content is 0.5 s older than the quickest delivery seen is
    0.5 s old, however fresh its reception; a fresh one is as old as its reception."""
    slot, stalls = Slot("plant/joint_state"), OwnStalls()
    plant = PlantTime()
    f = Freshness(slot, stalls, plant)
    for k in range(10):
        slot.t_rx, slot.value = k * 1e-3, JointState(np.zeros(6), np.zeros(6), t=k * 1e-3)
        plant.late(slot.t_rx, k * 1e-3)
    assert f.age(0.0095) == pytest.approx(0.0005)
    slot.t_rx, slot.value = 1.0, JointState(np.zeros(6), np.zeros(6), t=0.5)
    plant.late(1.0, 0.5)
    assert f.age(1.0) == pytest.approx(0.5, abs=1e-3)
    assert Freshness(slot, stalls).age(1.0) == 0.0  # without plant time: the old verdict


def test_the_backlog_found_after_the_receivers_own_freeze_is_credited_the_freeze_after_its_content():
    """The arm frozen 2 s (detected at 3 s: the freeze lies in (1, 3] s); a joint state of its backlog, produced 1 s
    into the freeze, arrives just after it: late by 1 s in plant time, all of it the arm's own freeze."""
    slot, stalls = Slot("plant/joint_state"), OwnStalls()
    plant = PlantTime()
    f = Freshness(slot, stalls, plant)
    for k in range(1000):  # 1 kHz, on time
        plant.late(k * 1e-3, k * 1e-3)
    stalls.add(3.0, 2.0)
    slot.t_rx, slot.value = 3.001, JointState(np.zeros(6), np.zeros(6), t=2.0)
    plant.late(3.001, 2.0)
    assert f.age(3.01) == pytest.approx(0.01, abs=1e-3)  # not 1 s: the freeze was the arm's
    assert stalls.since(2.0) == pytest.approx(1.0) and stalls.since(0.5) == pytest.approx(2.0)
