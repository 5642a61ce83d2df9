"""Clocks: the virtual clock's event queue (order, ties, never back in time, run_until, stop) and
the wall clock's monotonic time and sleep_until (never early)."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.clock import DRIFT, Clock, PlantTime, VirtualClock, WallClock


def test_events_run_in_time_order_and_ties_in_scheduling_order():
    clock = VirtualClock()
    log: list[tuple[float, str]] = []
    for t, name in [(0.3, "c"), (0.1, "a"), (0.2, "b1"), (0.2, "b2"), (0.1, "a2"), (0.2, "b3")]:
        clock.call_at(t, lambda t=t, name=name: log.append((clock.now(), name)))
    clock.run_until(1.0)
    assert log == [(0.1, "a"), (0.1, "a2"), (0.2, "b1"), (0.2, "b2"), (0.2, "b3"), (0.3, "c")]


@settings(max_examples=60, deadline=None)
@given(times=st.lists(st.floats(0.0, 10.0), max_size=50), seed=st.integers(0, 2**32))
def test_time_never_goes_backwards_and_every_due_event_runs_once(times, seed):
    clock = VirtualClock()
    seen: list[float] = []
    rng = random.Random(seed)

    def event(t: float) -> None:
        seen.append(clock.now())
        if rng.random() < 0.3:  # events schedule more events, some of them in the past
            later = t + rng.uniform(-1.0, 1.0)
            clock.call_at(later, lambda: seen.append(clock.now()))

    for t in times:
        clock.call_at(t, lambda t=t: event(t))
    clock.run_until(12.0)
    assert seen == sorted(seen)
    assert len(seen) >= len(times)
    assert clock.now() == 12.0


def test_an_event_in_the_past_runs_now():
    clock = VirtualClock(t0=5.0)
    got = []
    clock.call_at(1.0, lambda: got.append(clock.now()))
    clock.run_until(5.0)
    assert got == [5.0]


def test_run_until_includes_its_end_and_leaves_later_events_queued():
    clock = VirtualClock()
    got = []
    for t in (1.0, 2.0, 3.0):
        clock.call_at(t, lambda t=t: got.append(t))
    assert clock.run_until(2.0) == 2.0
    assert got == [1.0, 2.0]
    assert clock.run_until(2.5) == 2.5 and got == [1.0, 2.0]
    clock.run_until(10.0)
    assert got == [1.0, 2.0, 3.0] and clock.now() == 10.0


def test_stop_is_polled_and_ends_the_run_early():
    clock = VirtualClock()
    ticks = []
    progress = []

    def tick(k: int = 0) -> None:
        ticks.append(clock.now())
        clock.call_at((k + 1) * 0.01, lambda: tick(k + 1))

    clock.call_at(0.0, tick)
    reached = clock.run_until(100.0, stop=lambda: clock.now() >= 0.5, every=0.1, on_progress=progress.append)
    assert 0.5 <= reached < 0.7
    assert ticks[-1] == reached
    assert progress and all(b - a >= 0.1 - 1e-9 for a, b in zip(progress, progress[1:]))


def _scenario(seed: int) -> list[tuple[float, int]]:
    clock = VirtualClock()
    rng = random.Random(seed)
    log: list[tuple[float, int]] = []

    def ev(k: int) -> None:
        log.append((clock.now(), k))
        if k < 300:
            clock.call_at(clock.now() + rng.choice([0.0, 0.001, 0.002]), lambda: ev(k + 1))
            if rng.random() < 0.2:
                clock.call_at(clock.now() + 0.001, lambda: log.append((clock.now(), -k)))

    clock.call_at(0.0, lambda: ev(0))
    clock.run_until(10.0)
    return log


def test_virtual_runs_are_deterministic():
    assert _scenario(7) == _scenario(7)
    assert _scenario(7) != _scenario(8)


def test_clock_interface_and_flags():
    with pytest.raises(TypeError):  # an interface: only WallClock and VirtualClock can be made
        Clock()
    assert VirtualClock.virtual and not WallClock.virtual


def test_wall_clock_is_monotonic_from_zero():
    clock = WallClock()
    samples = [clock.now() for _ in range(1000)]
    assert samples[0] >= 0.0
    assert samples == sorted(samples)


@pytest.mark.timeout(10)
def test_sleep_until_never_returns_early():
    clock = WallClock(spin_s=0.0005)
    for k in range(20):
        target = clock.now() + 0.002 * (k % 4)
        clock.sleep_until(target)
        assert clock.now() >= target
    past = clock.now() - 1.0
    clock.sleep_until(past)  # a deadline in the past returns at once (no error, no wait for it)
    assert clock.now() >= past


# ---------------------------------------------------------------- PlantTime: a receiver's estimate of plant time

def test_plant_time_lateness_is_relative_to_the_quickest_delivery_whatever_the_clock_offset():
    pt = PlantTime()
    offset = 1234.5  # the receiver's clock is not the plant's time line
    assert pt.late(0.0 + offset + 0.0003, 0.0) == 0.0
    assert pt.late(0.001 + offset + 0.0002, 0.001) == 0.0  # quicker: the new least transit
    assert pt.late(0.002 + offset + 0.0052, 0.002) == pytest.approx(0.005, abs=1e-6)
    assert pt.lateness(0.002 + offset + 0.0052, 0.002) == pytest.approx(0.005, abs=1e-6)  # (no update)


def test_the_catch_up_burst_after_a_plant_stall_is_late_by_the_age_of_its_content():
    """A plant stalled 1 s and caught up: its states arrive back to back, stamped fresh, holding the lost second."""
    pt = PlantTime()
    for k in range(100):  # 1 kHz, 0.3 ms transit
        assert pt.late(k * 1e-3 + 3e-4, k * 1e-3) == 0.0
    late = [pt.late(1.1 + j * 3e-5, 0.1 + j * 1e-3) for j in range(1000)]  # the burst, 30 us a tick
    assert late[0] == pytest.approx(1.0, abs=1e-3)
    assert all(x > 0.1 for x in late[:800])
    assert pt.late(1.2 + 3e-4, 1.2) == 0.0  # caught up: live again


def test_a_backlog_found_after_the_receivers_own_freeze_is_late_although_it_arrives_now():
    pt = PlantTime()
    for k in range(100):
        pt.late(k * 1e-3 + 3e-4, k * 1e-3)
    late = [pt.late(2.1 + j * 1e-5, 0.1 + j * 1e-3) for j in range(2000)]  # sent during a 2 s freeze
    assert late[0] == pytest.approx(2.0, abs=1e-3) and all(x > 0.05 for x in late[:1900])


def test_a_restarted_plant_whose_time_starts_over_starts_the_estimate_over():
    pt = PlantTime()
    pt.late(100.0, 99.9997)
    assert pt.late(100.1, 0.0003) == 0.0  # plant time went backwards: a new plant, not a late message
    assert pt.late(100.101, 0.0013) == 0.0


def test_the_least_transit_may_creep_up_with_clock_drift():
    pt = PlantTime()
    pt.late(0.0, 0.0)
    t = 1000.0
    assert pt.late(t + DRIFT * t * 0.5, t) == 0.0  # drift within 100 ppm is no lateness
    assert pt.late(t + 1.0 + 0.2, t + 1.0) > 0.1


def test_a_message_stating_no_plant_time_is_not_judged():
    pt = PlantTime()
    pt.late(1.0, 1.0)
    assert pt.late(5.0, -1.0) == 0.0 and pt.lateness(5.0, -1.0) == 0.0
    assert pt.late(5.0, 4.9) == pytest.approx(0.1, abs=1e-3)  # the estimate was left as it was
