"""deploy.report.progress: the progress check fails a stalled path or a lasting gripper error, counts laps, and says
'not checked' when the run is too short to tell."""

from deploy.report.progress import E_MAX_M, STALL_MAX_S, Progress

L = 3.6  #: [m] the loop rectangle


def feed(p: Progress, t0: float, t1: float, s_of, e=0.01, faulted=False, dt=1.0):
    t = t0
    while t <= t1 + 1e-9:
        p.add(t, s_of(t), e, faulted)
        t += dt


def test_a_lapping_path_passes_and_counts_its_laps():
    p = Progress(L, repeat=True)
    feed(p, 0.0, 300.0, lambda t: (t / 80.0) % 1.0)
    passed, detail = p.verdict()
    assert passed is True and p.laps == 3 and "3 laps" in detail
    assert [round(x) for x in p.lap_times] == [80, 160, 240]


def test_a_stalled_path_fails_with_when_and_how_long():
    p = Progress(L, repeat=True)
    feed(p, 0.0, 100.0, lambda t: t / 400.0)
    feed(p, 101.0, 200.0, lambda t: 0.25)  # stands still (the deadlock of issue 19)
    passed, detail = p.verdict()
    assert passed is False and p.longest_stall_s >= 99.0 and 95.0 <= p.stall_at <= 100.0
    assert f"stood still {p.longest_stall_s:.0f} s from t = {p.stall_at:.0f} s" in detail


def test_a_crawl_below_the_bound_is_a_stall():
    """The issue's run crawled 0.29 -> 0.36 in 200 s: 1.3 mm/s of a 3.6 m path, 3.8 cm per 30 s -- not a stall by
    the distance bound, but its gripper error grew to 458 mm: the error bound catches it."""
    p = Progress(L, repeat=True)
    feed(p, 0.0, 200.0, lambda t: 0.29 + 0.07 * t / 200.0, e=0.3)
    passed, detail = p.verdict()
    assert passed is False and "true gripper error above" in detail


def test_faulted_samples_are_not_blamed():
    p = Progress(L, repeat=True)
    feed(p, 0.0, 50.0, lambda t: t / 400.0)
    feed(p, 51.0, 150.0, lambda t: 50.0 / 400.0, e=2 * E_MAX_M, faulted=True)  # a fault's hold
    feed(p, 151.0, 200.0, lambda t: (t - 100.0) / 400.0)
    assert p.verdict()[0] is True


def test_a_run_faulted_most_of_the_time_is_not_checked_rather_than_passed():
    p = Progress(L, repeat=True)
    feed(p, 0.0, 20.0, lambda t: t / 400.0)
    feed(p, 21.0, 200.0, lambda t: 0.05, faulted=True)  # the observer never gets a fresh reference again
    passed, detail = p.verdict()
    assert passed is None and "faulted" in detail and p.faulted_s >= 179.0


def test_a_completed_path_is_not_a_stall():
    p = Progress(L, repeat=False)
    feed(p, 0.0, 100.0, lambda t: min(1.0, t / 50.0))
    assert p.verdict()[0] is True


def test_too_short_is_not_checked_not_passed():
    p = Progress(L, repeat=True)
    feed(p, 0.0, STALL_MAX_S - 5.0, lambda t: 0.1)
    passed, detail = p.verdict()
    assert passed is None and detail.startswith("not checked")
    assert Progress(L).verdict()[0] is None


def test_the_soak_reports_progress_laps_and_ik_refusals_per_lap_and_says_not_checked_when_it_could_not():
    from types import SimpleNamespace

    from deploy.soak.analysis import progress_rows

    p = Progress(L, repeat=True)
    feed(p, 0.0, 250.0, lambda t: (t / 80.0) % 1.0)
    w = SimpleNamespace(progress=p, progress_series=[], last={
        "arm": {"counters": {"ik_failed": 4, "ik_jump": 2, "ik_blocked": 0, "reseed": 1, "laps": 3}},
        "plant": {"counters": {"watchdog_trips": 0}}})
    r = progress_rows(w)
    assert r["passed"] is True and r["laps"] == 3 and r["ik_refused"] == 6 and r["ik_refused_per_lap"] == 2.0
    assert r["watchdog_trips"] == 0 and r["arm_laps"] == 3
    nothing = progress_rows(SimpleNamespace(last={}))
    assert nothing["passed"] is None and nothing["detail"].startswith("not checked")
