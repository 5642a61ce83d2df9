import pytest

from common.errors import ParamError
from sim_plant.watchdog import TorqueWatchdog

DT, TIMEOUT, TOL, RAW = 0.001, 0.05, 0.005, 1.0


def wd():
    return TorqueWatchdog(TIMEOUT, TOL, DT, RAW)


def ticks_until_due(w, lateness=0.0, limit=10_000):
    for n in range(1, limit + 1):
        if w.tick(lateness):
            return n
    return None


def test_on_time_silence_trips_after_the_timeout():
    w = wd()
    w.feed()
    assert ticks_until_due(w) == round(TIMEOUT / DT)
    assert w.counters()["torque_silence_ontime_ms"] == 50


def test_feeding_keeps_it_quiet_and_records_the_gaps():
    w = wd()
    w.feed()
    for _ in range(1000):
        assert not w.tick(0.0)
        w.feed()
    for _ in range(30):
        w.tick(0.0)
    w.feed()
    w.flush()
    assert w.max_raw == 30 and w.max_ontime == 30
    assert w.gap_raw.n == 1001 and w.gap_raw.max == pytest.approx(0.030)
    assert w.gap_raw.quantile(0.5) == pytest.approx(DT, rel=0.26)  # the one-tick gaps, recorded in bulk
    assert w.gap_raw.total == pytest.approx(1000 * DT + 0.030)
    w.flush()
    assert w.gap_raw.n == 1001
    c = w.counters()
    assert c["torque_silence_raw_max_ms"] == 30 and c["torque_silence_raw_ms"] == 0


def test_late_ticks_are_not_blamed_on_the_sender():
    """A plant stall: 100 late catch-up ticks in a row, no torque among them. Raw silence reaches 100 ms,
    on-time silence does not grow, so no brakes; on-time ticks after it count again."""
    w = wd()
    w.feed()
    for n in range(100):
        lateness = 0.1 - n * DT * 0.9  # the catch-up ticks run back to back, getting less late
        assert not w.tick(lateness)
    assert w.silence_raw == 100 and w.silence_ontime == 0 and w.late_ticks == 100
    assert ticks_until_due(w) == round(TIMEOUT / DT)


def test_lateness_just_below_the_tolerance_counts():
    w = wd()
    w.feed()
    assert ticks_until_due(w, lateness=TOL * 0.99) == 50
    w = wd()
    w.feed()
    assert ticks_until_due(w, lateness=TOL) == round(RAW / DT)  # only the raw backstop


def test_a_plant_late_on_every_tick_still_brakes_by_the_raw_backstop():
    w = wd()
    w.feed()
    assert ticks_until_due(w, lateness=0.2) == round(RAW / DT)


def test_bad_thresholds_are_refused():
    with pytest.raises(ParamError):
        TorqueWatchdog(0.05, 0.005, 0.001, raw_timeout_s=0.01)
    with pytest.raises(ParamError):
        TorqueWatchdog(0.0, 0.005, 0.001, 1.0)
