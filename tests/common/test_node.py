"""The node pattern and its two runners.

Claims: on a virtual clock every periodic task ticks exactly at its rate from its phase, at
equal deadlines in node then registration order, and a run is reproducible; message-triggered
tasks run per accepted message under the node lock and not after stop; health carries the
task statistics, counters and drops; on the wall clock ``run_wall`` keeps absolute deadlines
(a catch-up task runs every deadline even across a stall, a normal one skips and counts),
records lateness, obeys its stop event and always calls ``node.stop()``.
"""

from __future__ import annotations

import gc
import math
import threading
import time

import numpy as np
import pytest

from common.bus import InMemoryBus, Link
from common.clock import VirtualClock, WallClock
from common.messages import Health, JointState
from common.node import SLACK_GUARD_S, Node, Stall, Task, answer_wait, pick, protected, run_virtual, run_wall

JS = "plant/joint_state"


class Probe(Node):
    """A node that only counts: tasks at given rates, start/stop flags."""

    name = "probe"

    def __init__(self, clock, bus, rates=(1000.0, 65.0), log=None, tag="", **kw) -> None:
        super().__init__(clock, bus)
        self.ticks = {r: 0 for r in rates}
        self.log = log
        self.tag = tag
        self.started = self.stopped = 0
        for r in rates:
            self.every(r, lambda r=r: self._tick(r), name=f"t{r:g}", **kw)

    def _tick(self, r: float) -> None:
        self.ticks[r] += 1
        if self.log is not None:
            self.log.append((self.clock.now(), self.tag, r))

    def start(self) -> None:
        self.started += 1

    def stop(self) -> None:
        self.stopped += 1


def expected_ticks(duration: float, rate: float) -> int:
    """Deadlines k / rate in [0, duration] (duration chosen off the tick grid)."""
    return math.floor(duration * rate) + 1


# ---------------------------------------------------------------- virtual runner

def test_virtual_tasks_tick_at_their_rates():
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    health: list[Health] = []
    hub.view("listener").subscribe("probe/health", health.append)
    node = Probe(clock, hub.view("probe"))
    t_end = 2.0005
    assert run_virtual(clock, [node], t_end) == t_end
    assert node.ticks == {1000.0: expected_ticks(t_end, 1000), 65.0: expected_ticks(t_end, 65)}
    assert node.started == 1
    assert [h.stamp for h in health] == [0.0, 1.0, 2.0]  # the 1 Hz health task
    last = health[-1].tasks
    assert set(last) == {"t1000", "t65"}
    assert expected_ticks(2.0, 65) - 1 <= last["t65"]["n"] <= expected_ticks(2.0, 65)  # published at t = 2.0,
    assert 2000 <= last["t1000"]["n"] <= 2001  # before or after the same-time ticks


def test_phase_offsets_the_first_tick():
    clock = VirtualClock()
    log: list = []
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=(10.0,), log=log, phase=0.05)
    run_virtual(clock, [node], 0.31)
    assert [round(t, 9) for t, _, _ in log] == [0.05, 0.15, 0.25]


def test_equal_deadlines_run_in_scheduling_order():
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    log: list = []
    a = Probe(clock, hub.view("a"), rates=(10.0, 20.0), log=log, tag="a")
    b = Probe(clock, hub.view("b"), rates=(10.0,), log=log, tag="b")
    run_virtual(clock, [a, b], 0.25)
    at_zero = [(tag, r) for t, tag, r in log if t == 0.0]
    assert at_zero == [("a", 10.0), ("a", 20.0), ("b", 10.0)]
    at_tenth = [(tag, r) for t, tag, r in log if abs(t - 0.1) < 1e-12]
    assert at_tenth == [("a", 10.0), ("b", 10.0), ("a", 20.0)]  # a's 20 Hz tick was scheduled last, at 0.05


class Talker(Node):
    name = "plant"

    def __init__(self, clock, bus) -> None:
        super().__init__(clock, bus)
        self.pub = self.publisher(JS)
        self.k = 0
        self.every(500.0, self.send)

    def send(self) -> None:
        self.k += 1
        self.pub.put(JointState(q=np.full(6, float(self.k)), dq=np.zeros(6)))


class Listener(Node):
    name = "arm"

    def __init__(self, clock, bus) -> None:
        super().__init__(clock, bus)
        self.got: list[tuple[float, int]] = []
        self.on_message(JS, self.on_js)

    def on_js(self, msg: JointState) -> None:
        assert not self.lock.acquire(blocking=False) or _release(self.lock)  # reentrant: we own it
        self.got.append((self.clock.now(), msg.seq))


def _release(lock) -> bool:
    lock.release()
    return True


def _talk(seed: int) -> tuple[list, dict]:
    clock = VirtualClock()
    hub = InMemoryBus(clock, link=Link(delay=0.001, jitter=0.003, loss=0.1, seed=seed))
    talker, listener = Talker(clock, hub.view("plant")), Listener(clock, hub.view("arm"))
    run_virtual(clock, [talker, listener], 1.0)
    return listener.got, dict(listener.bus.drops)


def test_virtual_runs_are_reproducible_even_with_link_emulation():
    got, drops = _talk(5)
    assert got and drops
    assert _talk(5) == (got, drops)
    assert _talk(6) != (got, drops)


# ---------------------------------------------------------------- message-triggered tasks and health

def test_on_message_runs_per_accepted_message_under_the_node_lock():
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    listener = Listener(clock, hub.view("arm"))
    held: list[bool] = []
    listener.on_message(JS, lambda m: held.append(_held_elsewhere(listener.lock)), name="probe_lock")
    pub = hub.view("plant").publisher(JS)
    for _ in range(5):
        pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))
    pub.seq -= 1
    pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))  # a duplicate: dropped, triggers nothing
    assert [s for _, s in listener.got] == [1, 2, 3, 4, 5]
    assert held == [True] * 5
    h = listener.health()
    assert h.tasks["on_js"]["n"] == 5 and h.tasks["probe_lock"]["n"] == 5
    assert h.counters[f"{JS}:duplicate"] == 1
    listener.stopping = True  # what run_wall sets before stop(): nothing runs after the final command
    pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))
    assert len(listener.got) == 5


def _held_elsewhere(lock) -> bool:
    """True if another thread cannot take ``lock`` right now."""
    out: list[bool] = []
    t = threading.Thread(target=lambda: out.append(lock.acquire(blocking=False)))
    t.start()
    t.join()
    if out[0]:
        lock.release()
    return not out[0]


def test_health_carries_counters_and_is_a_valid_message():
    clock = VirtualClock()
    hub = InMemoryBus(clock, codec=True)
    node = Probe(clock, hub.view("probe"), rates=(100.0,))
    got: list[Health] = []
    hub.view("x").subscribe("probe/health", got.append)
    node.count("stale_odom")
    node.count("stale_odom", 2)
    run_virtual(clock, [node], 1.5)
    assert [h.stamp for h in got] == [0.0, 1.0]  # it went through the codec: a valid Health
    assert got[-1].counters["stale_odom"] == 3 and got[-1].node == "probe"


def test_bad_rates_are_refused():
    clock = VirtualClock()
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=())
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError):
            node.every(bad, lambda: None)
    with pytest.raises(ValueError):
        Task("t", 0.0, lambda: None)


# ---------------------------------------------------------------- wall runner

def _wall_probe(rates=(200.0,), **kw) -> Probe:
    clock = WallClock()
    return Probe(clock, InMemoryBus(clock).view("probe"), rates=rates, **kw)


@pytest.mark.timeout(20)
def test_run_wall_ticks_records_lateness_and_calls_stop():
    node = _wall_probe(rates=(200.0,))
    duration = 0.3025
    run_wall(node, node.clock, threading.Event(), duration=duration)
    task = next(t for t in node.tasks if t.name == "t200")
    n, skipped = node.ticks[200.0], task.stats.skipped
    deadlines = expected_ticks(duration, 200)
    assert 1 <= n <= deadlines  # a shared machine can stall a process for most of 0.3 s; never more ticks
    assert n + skipped >= deadlines  # each deadline ran or was counted as skipped
    lat = task.stats.lateness
    assert lat.n == n and lat.total >= 0.0  # sleep_until never returns early
    assert task.stats.exec.n == n
    assert node.started == 1 and node.stopped == 1 and node.stopping
    assert gc.isenabled()


@pytest.mark.timeout(20)
def test_catch_up_task_runs_every_deadline_across_a_stall():
    clock = WallClock()
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=(1000.0,), catch_up=True)
    stall = node.every(1000.0 / 37, lambda: time.sleep(0.03) if stall.stats.exec.n == 2 else None, name="stall")
    duration = 0.2505
    run_wall(node, clock, threading.Event(), duration=duration)
    assert node.ticks[1000.0] == expected_ticks(duration, 1000)  # exact: fixed-step physics never loses a step
    fast = node.tasks[1]
    assert fast.stats.lateness.max >= 0.02  # the stall made some ticks late rather than lost


@pytest.mark.timeout(20)
def test_normal_task_skips_missed_deadlines_and_counts_them():
    clock = WallClock()
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=(1000.0,))
    node.every(10.0, lambda: time.sleep(0.05), name="stall", phase=0.02)
    run_wall(node, clock, threading.Event(), duration=0.2005)
    fast = node.tasks[1]
    assert fast.stats.skipped >= 20  # two 50 ms stalls at 1 kHz
    assert node.ticks[1000.0] + fast.stats.skipped >= expected_ticks(0.2005, 1000)


@pytest.mark.timeout(20)
def test_stop_event_ends_run_wall():
    node = _wall_probe(rates=(100.0,))
    stop = threading.Event()
    runner = threading.Thread(target=run_wall, args=(node, node.clock, stop), kwargs={"gc_in_slack": False})
    runner.start()
    time.sleep(0.1)
    stop.set()
    runner.join(5.0)
    assert not runner.is_alive()
    assert node.stopped == 1 and node.ticks[100.0] >= 1


@pytest.mark.timeout(20)
def test_a_failing_task_still_stops_the_node_and_restores_gc():
    node = _wall_probe(rates=(100.0,))

    def boom() -> None:
        raise RuntimeError("task failed")

    node.every(50.0, boom, phase=0.03)
    with pytest.raises(RuntimeError, match="task failed"):
        run_wall(node, node.clock, threading.Event(), duration=1.0)
    assert node.stopped == 1 and gc.isenabled()


# ---------------------------------------------------------------- slower tasks out of the fast loop's way

def _tasks(**periods: float) -> dict[str, Task]:
    return {n: Task(n, p, lambda: None) for n, p in periods.items()}


def test_only_a_fast_task_faster_than_every_other_is_protected():
    plant = _tasks(step=0.001, odom=0.2, scan=0.1, truth=0.02, health=1.0)
    assert protected(list(plant.values())) is plant["step"]
    assert protected(list(_tasks(step=0.5, health=1.0).values())) is None  # the base: nothing that fast
    assert protected(list(_tasks(a=0.001, b=0.001, health=1.0).values())) is None  # no single fastest
    assert protected(list(_tasks(step=0.001).values())) is None  # nothing to protect it from


def test_a_slow_task_that_would_overrun_the_next_fast_tick_runs_after_it_and_only_once_deferred():
    t = _tasks(step=0.001, scan=0.1)
    step, scan = t["step"], t["scan"]
    tasks = [step, scan]
    step.next_t, scan.next_t, scan.exec_est = 1.000, 0.9997, 0.0005  # due 0.7 ms after a step, 0.5 ms of work
    assert pick(tasks, step, now=0.9996) is step and scan.deferred  # it would end 0.2 ms past the next step
    step.next_t = 1.001  # the step ran
    assert pick(tasks, step, now=1.00013) is scan  # at once after it: deferred once, never twice
    scan.deferred, scan.next_t = False, 1.1001
    step.next_t = 1.101
    assert pick(tasks, step, now=1.1001) is scan and not scan.deferred  # it fits: 0.5 ms before the step
    scan.exec_est = 0.002  # longer than the whole period: deferred once, then run right after a step
    assert pick(tasks, step, now=1.1001) is step
    step.next_t = 1.102
    assert pick(tasks, step, now=1.1011) is scan


def test_the_guard_and_an_unknown_execution_time():
    t = _tasks(step=0.001, truth=0.02)
    step, truth = t["step"], t["truth"]
    step.next_t, truth.next_t = 1.0, 0.9995
    assert pick([step, truth], step, now=0.9995) is truth  # never run yet: no estimate, nothing to defer for
    truth.exec_est = 0.0005 - SLACK_GUARD_S / 2  # ends inside the guard
    assert pick([step, truth], step, now=0.9995) is step
    assert pick([step, truth], None, now=0.9995) is truth  # nothing protected: earliest deadline first


@pytest.mark.timeout(20)
@pytest.mark.parametrize("protect", [True, False])
def test_run_wall_protects_the_fast_task_only_when_asked(protect):
    """A 0.6 ms task due 0.5 ms after each 1 kHz tick would overrun the next: protected, it waits for that tick
    (deferred) and runs right after it; with ``protect=False`` (``--tune '{"protect": false}'``) plain earliest
    deadline first: never deferred, it runs before that tick.

    Judged on what the runner decided (the order of the runs), not on wall-clock luck: the run ends itself after
    8 runs of the task, however late a loaded machine makes them (run_wall's start-up ``gc.collect()`` alone takes
    about 0.3 s on the heap of the whole suite, after ``t0``: a fixed 0.3 s run then saw a single run)."""
    clock = WallClock()
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=(1000.0,), catch_up=True)
    tick = next(t for t in node.tasks if t.name == "t1000")
    stop = threading.Event()
    runs = 8
    seen: list[tuple[bool, float]] = []  # per run: deferred, and [ms] from its deadline to the next 1 kHz deadline

    def work() -> None:
        seen.append((slow.deferred, round(1e3 * (tick.next_t - slow.next_t), 3)))
        time.sleep(0.0006)
        if len(seen) == runs:
            stop.set()

    slow = node.every(50.0, work, name="work", phase=0.0005)
    run_wall(node, clock, stop, duration=10.0, protect=protect)
    assert len(seen) == runs
    first = seen[0]  # its execution time not known yet: deferred only if it started late
    assert first in ((True, 1.5), (False, 0.5)), seen
    # from the second run on, its execution time is known; the tick due 0.5 ms after its deadline ran first
    # (the next one is 1.5 ms away) exactly when it was deferred
    assert seen[1:] == [(True, 1.5) if protect else (False, 0.5)] * (runs - 1), seen


@pytest.mark.timeout(20)
def test_run_wall_learns_the_execution_time_and_runs_every_task():
    """A 0.4 ms task at 50 Hz, due with each 20th tick of a 1 kHz one. The run ends 1.5 ms after the task's last
    deadline: where a loaded machine makes its start late or one of its runs long (0.95 ms together), :func:`pick`
    defers it behind the tick due 1 ms after its deadline, and that tick and the deferred run must still fall
    inside the run (ending 0.5 ms after the deadline, before that tick, it would end with the task left deferred).
    Which of the two goes first at their shared deadline depends on the rounding of the summed deadlines, so on
    the clock's magnitude (the machine's uptime): on a machine up about 25 minutes, the tick."""
    clock = WallClock()
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=(1000.0,), catch_up=True)
    work = node.every(50.0, lambda: time.sleep(0.0004), name="work")
    duration = 0.2015
    run_wall(node, clock, threading.Event(), duration=duration)
    assert work.exec_est >= 0.0004 and not work.deferred  # measured; nothing left deferred
    assert work.stats.exec.n + work.stats.skipped >= expected_ticks(duration, 50)  # every deadline ran or was counted
    assert node.ticks[1000.0] == expected_ticks(duration, 1000)


# ---------------------------------------------------------------- a message-triggered fast task (the arm's PID)
def test_answer_wait_runs_a_task_now_when_it_ends_before_the_next_arrival_or_there_is_no_stream():
    period, e = 0.001, 0.0006
    assert answer_wait(1.0001, e, t_last=1.0, period=period) is None  # right after an answer: it fits
    assert answer_wait(1.0004, e, t_last=1.0, period=period) == pytest.approx(1.002)  # across 1.001: wait
    assert answer_wait(1.0005, e, t_last=1.0, period=period, guard=0.0) == pytest.approx(1.002)
    assert answer_wait(1.00034, e, t_last=1.0, period=period, guard=0.0) is None  # ends exactly before it
    assert answer_wait(1.0021, e, t_last=1.0, period=period) is None  # two periods without one: no stream
    assert answer_wait(5.0, e, t_last=float("-inf"), period=period) is None  # never an arrival: never waits
    assert answer_wait(1.0004, 0.0, t_last=1.0, period=period) is None  # no execution time known yet
    # with a protected fast task (the plant's step at t_fast): never waited for so long that it runs into it
    assert answer_wait(1.0004, e, t_last=1.0, period=period, t_fast=1.003) == pytest.approx(1.002)
    assert answer_wait(1.0004, e, t_last=1.0, period=period, t_fast=1.0015) == pytest.approx(
        1.0015 - e - SLACK_GUARD_S)
    assert answer_wait(1.0004, e, t_last=1.0, period=period, t_fast=1.001) is None  # no room: run now (pick's call)


class Answering(Node):
    """A node answering ``JS`` (declared with a period) and running one slow periodic task of ``work_s``."""

    name = "answering"

    def __init__(self, clock, bus, period: float, slow_hz: float, work_s: float) -> None:
        super().__init__(clock, bus)
        self.answers: list[float] = []  #: [s] how long each message waited for its answer to start
        self.slow: list[tuple[float, float]] = []  #: (start, end) of each slow run
        self.on_message(JS, self._answer, name="answer", period=period)
        self.work_s = work_s
        self.every(slow_hz, self._work, name="work")

    def _answer(self, msg: JointState) -> None:
        self.answers.append(self.clock.now() - msg.stamp)  # stamp: when it was put, on the same clock

    def _work(self) -> None:
        t0 = self.clock.now()
        while self.clock.now() - t0 < self.work_s:
            pass
        self.slow.append((t0, self.clock.now()))


def _feed(bus, clock, period: float, stop: threading.Event) -> None:
    pub = bus.view("feeder").publisher(JS)
    t = clock.now()
    while not stop.is_set():
        t += period
        clock.sleep_until(t)
        pub.put(JointState(q=np.zeros(6), dq=np.zeros(6)))


@pytest.mark.timeout(30)
@pytest.mark.parametrize("protect_answer", [True, False])
def test_run_wall_starts_a_slow_task_after_an_answer_not_across_one_only_when_asked(protect_answer):
    """Messages every 50 ms, answered on the feeder's thread; a 35 ms task at 7 Hz. Run across an arrival, the
    answer waits for the node lock (and the GIL) until the task ends. With ``protect_answer`` the task
    waits for the answer and runs in the 50 ms after it (counted ``answer_waits``); without (``--tune
    '{"protect_answer": false}'``) it runs where it falls due."""
    clock = WallClock()
    bus = InMemoryBus(clock)
    period = 0.05
    node = Answering(clock, bus.view("answering"), period=period, slow_hz=7.0, work_s=0.035)
    assert node.arrivals is not None and node.arrivals.period == period
    stop = threading.Event()
    feeder = threading.Thread(target=_feed, args=(bus, clock, period, stop), daemon=True)
    feeder.start()
    try:
        run_wall(node, clock, threading.Event(), gc_in_slack=False, duration=3.0, protect_answer=protect_answer)
    finally:
        stop.set()
        feeder.join(5)
    runs = node.slow[1:]  # from the second run on, its execution time is known
    assert len(runs) >= 15 and len(node.answers) >= 40
    across = sum(d > 0.001 for d in node.answers)  # answers held up by a slow run (an answer's own wait: 0.1 ms)
    waits = node.counters.get("answer_waits", 0)
    # measured: protected 0 of 22 runs, 12 waits; unprotected 9 of 22 (the phases of 7 Hz and 20 Hz repeat
    # every 7 runs); a stall of this VM may still put one run across an arrival
    if protect_answer:
        assert waits >= len(runs) // 3, (waits, len(runs))
        assert across <= len(runs) // 8, (across, len(runs))
    else:
        assert waits == 0
        assert across > len(runs) // 8, (across, len(runs))


def test_only_one_message_triggered_task_may_declare_a_period():
    clock = WallClock()
    node = Probe(clock, InMemoryBus(clock).view("probe"), rates=(10.0,))
    node.on_message(JS, lambda m: None, name="a", period=0.001)
    with pytest.raises(ValueError, match="only one"):
        node.on_message("plant/odom", lambda m: None, name="b", period=0.2)
    with pytest.raises(ValueError, match="period must be > 0"):
        Probe(clock, InMemoryBus(clock).view("p2"), rates=(10.0,)).on_message(JS, lambda m: None, period=0.0)


# ---------------------------------------------------------------- an emulated stall in a virtual run

class _Stalling(Node):
    """A 1 kHz catch-up task, a 10 Hz ordinary one, and a message-triggered one, each logging clock times."""

    name = "stalling"

    def __init__(self, clock, bus):
        super().__init__(clock, bus)
        self.fast: list[float] = []
        self.slow: list[float] = []
        self.got: list[tuple[float, int]] = []
        self.every(1000.0, lambda: self.fast.append(self.clock.now()), name="fast", catch_up=True)
        self.every(10.0, lambda: self.slow.append(self.clock.now()), name="slow")
        self.on_message("plant/joint_state", lambda m: self.got.append((self.clock.now(), m.seq)))


def test_a_stalled_node_runs_nothing_then_catches_up_back_to_back_and_gets_what_waited():
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    node = _Stalling(clock, hub.view("stalling"))
    pub = hub.view("plant").publisher("plant/joint_state")
    for k in range(20):  # one message every 0.1 s
        clock.call_at(0.1 * k + 0.05, lambda: pub.put(JointState(q=np.zeros(6), dq=np.zeros(6))))
    run_virtual(clock, [node], 2.0, stalls={"stalling": [Stall(0.5, 0.5, burst_tick_s=1e-4)]})
    fast = np.array(node.fast)
    assert not np.any((fast > 0.5) & (fast < 1.0))  # stopped
    burst = fast[(fast >= 1.0) & (fast < 1.055)]  # 500 lost ticks, caught up at 0.9 ms a tick: 555 ticks
    assert len(burst) > 500 and np.allclose(np.diff(burst), 1e-4)  # the lost ticks, back to back
    assert len(fast) == 2001  # every tick of 2 s ran, none lost
    slow = np.array(node.slow)
    assert not np.any((slow > 0.5) & (slow < 1.0)) and np.isclose(slow, 1.0).sum() == 1  # the missed ones skipped
    assert node.tasks[2].stats.skipped == 5  # 0.6 to 1.0 s (the tick of 0.5 s ran late, at 1.0 s)
    waited = [seq for t, seq in node.got if t == 1.0]
    assert waited == [6, 7, 8, 9, 10]  # sent during the stall, delivered at its end, in order
    assert all(t == pytest.approx(0.1 * (seq - 1) + 0.05) for t, seq in node.got if seq not in waited)


def test_a_stall_needs_a_duration():
    with pytest.raises(ValueError, match="duration"):
        Stall(1.0, 0.0)
