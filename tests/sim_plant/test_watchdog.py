import pytest

from common.errors import ParamError
from sim_plant.watchdog import TorqueWatchdog

DT, TIMEOUT, TOL = 0.001, 0.05, 0.005


def wd():
    return TorqueWatchdog(TIMEOUT, TOL, DT)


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


def test_catch_up_ticks_count_as_silence():
    """A plant stall: late catch-up ticks in a row, no torque among them. The robot's time ran on: the silence is
    counted on every tick and trips after the timeout; the late ticks are counted apart (statistics)."""
    w = wd()
    w.feed()
    due = None
    for n in range(100):
        lateness = 0.1 - n * DT * 0.9  # the catch-up ticks run back to back, getting less late
        if w.tick(lateness) and due is None:
            due = n + 1
    assert due == round(TIMEOUT / DT)
    assert w.silence_raw == 100 and w.silence_ontime == 0 and w.late_ticks == 100


@pytest.mark.parametrize("lateness", [0.0, TOL * 0.99, TOL, 0.2])
def test_any_lateness_trips_after_the_timeout(lateness):
    w = wd()
    w.feed()
    assert ticks_until_due(w, lateness=lateness) == 50


def test_bad_thresholds_are_refused():
    with pytest.raises(ParamError):
        TorqueWatchdog(0.0, 0.005, 0.001)
    with pytest.raises(ParamError):
        TorqueWatchdog(0.05, 0.005, 0.0)
