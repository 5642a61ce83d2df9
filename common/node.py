"""The node pattern (docs/design.md, "One node, two ways to run it").

A node is a thin shell: typed inputs (latest-value :class:`~common.bus.Slot` objects),
periodic tasks registered with :meth:`Node.every`, message-triggered tasks registered
with :meth:`Node.on_message`, and publishers. It gets a clock and a bus and never
touches time or transport itself. The scheduler owns the rate (docs/style.md, habit 3).

Two runners execute the same node objects:

- :func:`run_virtual`: every node of one process on one :class:`~common.clock.VirtualClock`;
- :func:`run_wall`: one node in its own process on a :class:`~common.clock.WallClock`,
  absolute deadlines, sleep-then-spin, overrun counting, garbage collection only in slack
  (:class:`SlackCollector`: every generation, each only where its measured cost fits before the next
  deadline), and the slower tasks kept out of the fast loop's way (:func:`pick` for a periodic fast task,
  :func:`answer_wait` for a message-triggered one such as the arm's PID answer).

All task bodies of one node run under the node's re-entrant lock, so a message-triggered
task (on a transport thread) never interleaves with a periodic one.
"""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from common.bus import Bus, Publisher, Slot
from common.clock import Clock, VirtualClock, WallClock
from common.messages import Health, Message
from common.stats import Histogram, TaskStats

#: [s] a collection runs only if the next deadline is further away than its generation's cost estimate plus this
GC_MARGIN_S = 0.0002
#: [s] a generation's cost estimate before it was ever measured (a gen-2 collection of a frozen node's few thousand
#: survivors takes about 0.1 ms on the 2-core VM, docs/performance.md)
GC_FIRST_COST_S = 0.0003
#: [s] a due generation deferred this long (its estimate never fitted) has its estimate halved: a heap grown while
#: there was no slack must not keep the collector away for good
GC_STARVE_S = 10.0
GC_RECENT = 5  #: a generation's cost estimate is the median of its last this many collections


class SlackCollector:
    """The cyclic garbage collector of a wall-clock node, in slack time only (:func:`run_wall` with
    ``gc_in_slack``): the start-up heap frozen (``gc.freeze``), automatic collection off.

    Before each sleep, :meth:`slack` looks at the oldest generation that is *due* by CPython's own rule
    (``gc.get_count()[g] >= gc.get_threshold()[g]``: generation 0 after 700 net allocations, 1 after 10
    collections of 0, 2 after 10 of 1) and collects it if the time left before the next deadline exceeds its cost
    estimate plus GC_MARGIN_S; if it does not fit, the next younger due one that fits, else nothing. A
    generation's estimate is the median of its last GC_RECENT collections (a collection the scheduler preempted
    does not count for the cost of the next ones), GC_FIRST_COST_S before the first; a generation deferred
    GC_STARVE_S has its estimate halved. Per generation it counts collections, deferrals, collections that ran
    past the next deadline (``late``: the tick they delayed) and keeps their times (``hist``; the longest in
    :meth:`counters`, in the node's health).
    """

    __slots__ = ("threshold", "cost", "runs", "deferred", "late", "max_s", "hist", "_due_since", "_recent")

    def __init__(self) -> None:
        self.threshold = gc.get_threshold()
        self.cost = [GC_FIRST_COST_S] * 3  #: [s] per generation: the time a collection is expected to take
        self.runs = [0, 0, 0]
        self.deferred = [0, 0, 0]  #: checks at which the generation was due but did not fit
        self.late = [0, 0, 0]  #: collections that ended after the next deadline
        self.max_s = [0.0, 0.0, 0.0]  #: [s] the longest collection of each generation
        self.hist = [Histogram(), Histogram(), Histogram()]  #: [s] collection times, per generation
        self._due_since: list[float | None] = [None, None, None]
        self._recent: list[list[float]] = [[], [], []]  #: [s] the last GC_RECENT collection times, per generation

    def slack(self, now: float, left: float) -> int | None:
        """``left`` [s] to the next deadline at ``now`` [s]: collect the oldest due generation that fits;
        returns the generation collected, or None."""
        count, threshold = gc.get_count(), self.threshold
        for g in (2, 1, 0):
            if count[g] < threshold[g]:
                self._due_since[g] = None
                continue
            if left > self.cost[g] + GC_MARGIN_S:
                t0 = time.perf_counter()
                gc.collect(g)
                dt = time.perf_counter() - t0
                self.runs[g] += 1
                self.max_s[g] = max(self.max_s[g], dt)
                self.hist[g].add(dt)
                if dt > left:
                    self.late[g] += 1
                recent = self._recent[g]
                recent.append(dt)
                if len(recent) > GC_RECENT:
                    del recent[0]
                self.cost[g] = sorted(recent)[len(recent) // 2]
                for k in range(g + 1):
                    self._due_since[k] = None
                return g
            self.deferred[g] += 1
            since = self._due_since[g]
            if since is None:
                self._due_since[g] = now
            elif now - since >= GC_STARVE_S:
                self.cost[g] *= 0.5
                self._due_since[g] = now
        return None

    def counters(self) -> dict[str, int]:
        """For health: ``gc_runs_<g>``, ``gc_deferred_<g>``, ``gc_late_<g>``, ``gc_max_us_<g>`` (the longest
        collection [us])."""
        out: dict[str, int] = {}
        for g in range(3):
            out[f"gc_runs_{g}"] = self.runs[g]
            out[f"gc_deferred_{g}"] = self.deferred[g]
            out[f"gc_late_{g}"] = self.late[g]
            out[f"gc_max_us_{g}"] = round(1e6 * self.max_s[g])
        return out


@dataclass
class Task:
    """A periodic task: ``fn()`` every ``period`` [s], first at ``phase`` [s].

    ``catch_up``: after a stall, run every missed tick back to back (fixed-step physics);
    otherwise skip to the next future deadline and count the skipped ones.
    """

    name: str
    period: float
    fn: Callable[[], None]
    phase: float = 0.0
    catch_up: bool = False
    stats: TaskStats | None = None
    next_t: float = 0.0
    exec_est: float = 0.0  #: [s] expected execution time on the wall clock (recent peaks; :func:`run_wall`)
    deferred: bool = False  #: run_wall let the fast task go first at this deadline (:func:`pick`)

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise ValueError(f"task {self.name}: period must be > 0, got {self.period}")
        self.stats = TaskStats(self.name, self.period)


class Arrivals:
    """A message-triggered task with a known arrival ``period`` [s] (the arm's PID answer to the 1 kHz joint
    states): when its last run started (``t_last``, [s] on the node's wall clock) and how many runs have ended
    (``n``), so that :func:`run_wall` can start a slower task right after an answer instead of across the next
    arrival (:func:`answer_wait`). ``answered`` is set after each run while ``waiting``."""

    __slots__ = ("period", "t_last", "n", "waiting", "answered")

    def __init__(self, period: float) -> None:
        if not period > 0:
            raise ValueError(f"arrival period must be > 0, got {period}")
        self.period = period
        self.t_last = float("-inf")
        self.n = 0
        self.waiting = False
        self.answered = threading.Event()


class Node:
    """Base of PlantNode, ArmNode, BaseNode. Subclasses register tasks in ``__init__``."""

    name = "node"

    def __init__(self, clock: Clock, bus: Bus, health_hz: float = 1.0) -> None:
        self.clock = clock
        self.bus = bus
        self.tasks: list[Task] = []
        self.triggered: dict[str, TaskStats] = {}
        self.counters: dict[str, int] = {}
        self.lock = threading.RLock()
        self.stopping = False  #: set by run_wall before stop(): message-triggered tasks no longer run
        self._timed = not clock.virtual  # virtual runs stay deterministic: no exec-time measurement
        self.heap_frozen = False  #: set by run_wall with gc_in_slack: health then counts the old gc generations
        self.collector: SlackCollector | None = None  #: run_wall's, with gc_in_slack (its counters in health)
        #: the message-triggered task declared with a ``period`` (at most one; :func:`answer_wait`)
        self.arrivals: Arrivals | None = None
        self._health_pub = bus.publisher(f"{self.name}/health")
        self.every(health_hz, self.publish_health, name="health")

    # ---- declaration helpers
    def every(self, rate_hz: float, fn: Callable[[], None], name: str | None = None,
              phase: float = 0.0, catch_up: bool = False) -> Task:
        """Register ``fn`` to run at ``rate_hz`` [Hz]."""
        if not rate_hz > 0:
            raise ValueError(f"{self.name}: rate must be > 0 Hz, got {rate_hz}")
        task = Task(name or fn.__name__, 1.0 / rate_hz, fn, phase, catch_up)
        self.tasks.append(task)
        return task

    def on_message(self, topic: str, fn: Callable[[Message], None], name: str | None = None,
                   period: float | None = None) -> None:
        """Run ``fn(msg)`` on every accepted message of ``topic`` (under the node lock, timed). ``period`` [s]: the
        messages come at this period (the arm's 1 kHz joint states): on the wall clock the slower tasks then start
        in the slack after an answer, not across the next arrival (:attr:`arrivals`, :func:`answer_wait`)."""
        stats = TaskStats(name or fn.__name__, 1.0)
        self.triggered[stats.name] = stats
        timed = self._timed
        lock = self.lock
        if not timed:  # a virtual clock: nothing to time (deterministic runs)
            lateness = stats.lateness

            def run_untimed(msg: Message) -> None:
                with lock:
                    if not self.stopping:
                        fn(msg)
                        lateness.n += 1  # TaskStats.tick(), inlined: this runs 1000 times per simulated second

            self.bus.subscribe(topic, run_untimed)
            return

        arrivals = None
        if period is not None:
            if self.arrivals is not None:
                raise ValueError(f"{self.name}: only one message-triggered task may declare a period")
            arrivals = self.arrivals = Arrivals(period)
        now = self.clock.now

        def run(msg: Message) -> None:
            with lock:
                if self.stopping:  # nothing may follow the final safe command of stop()
                    return
                if arrivals is not None:
                    arrivals.t_last = now()
                t0 = time.perf_counter()
                fn(msg)
                stats.record(0.0, time.perf_counter() - t0)
                if arrivals is not None:
                    arrivals.n += 1
                    if arrivals.waiting:
                        arrivals.answered.set()

        self.bus.subscribe(topic, run)

    def latest(self, topic: str) -> Slot:
        return self.bus.latest(topic)

    def publisher(self, topic: str) -> Publisher:
        return self.bus.publisher(topic)

    def count(self, name: str, n: int = 1) -> None:
        """Increment the counter ``name`` (published in health)."""
        self.counters[name] = self.counters.get(name, 0) + n

    # ---- life cycle hooks
    def start(self) -> None:
        """Called once before the first tick (warm publishers up here)."""

    def stop(self) -> None:
        """Called once on shutdown: publish a final safe command."""

    def health(self) -> Health:
        tasks = {t.name: {**t.stats.to_dict(), "catch_up": True} if t.catch_up else t.stats.to_dict()
                 for t in self.tasks if t.name != "health"}
        tasks.update({n: {**s.to_dict(), "trigger": "message"} for n, s in self.triggered.items()})  # no lateness
        counters = dict(self.counters)
        counters.update(self.bus.drop_counts())
        counters.update(self.bus.link_counts())
        if self.heap_frozen:  # run_wall froze the start-up heap and collects in slack (SlackCollector): the
            # objects in the old generations, whose number must not grow, and what the collector did
            counters["gc_gen1"], counters["gc_gen2"] = len(gc.get_objects(1)), len(gc.get_objects(2))
            if self.collector is not None:
                counters.update(self.collector.counters())
        return Health(node=self.name, tasks=tasks, counters=counters)

    def publish_health(self) -> None:
        self._health_pub.put(self.health())


# ---------------------------------------------------------------- runners

@dataclass(frozen=True)
class Stall:
    """An emulated stall of one node's process in a virtual run (SIGSTOP and SIGCONT, a scheduler hold-up): from
    ``at`` [s] for ``duration`` [s] none of its tasks runs and what arrives for it waits (as in its socket). Then the
    waiting messages are delivered, and its ``catch_up`` tasks run their missed ticks back to back, one every
    ``burst_tick_s`` [s] of clock time (a process catching up runs many times faster than real time, not infinitely
    fast: 30 us a plant tick is 33 times real time), until they are on time again; its other tasks skip the ticks
    they missed, as :func:`run_wall` does."""

    at: float
    duration: float
    burst_tick_s: float = 3e-5

    def __post_init__(self) -> None:
        if not (self.duration > 0 and self.burst_tick_s > 0):
            raise ValueError(f"a stall needs duration and burst_tick_s > 0 s, got {self.duration}, {self.burst_tick_s}")

    @property
    def end(self) -> float:
        return self.at + self.duration


def run_virtual(clock: VirtualClock, nodes: list[Node], t_end: float,
                stop: Callable[[], bool] | None = None, poll_every: float = 0.1,
                on_progress: Callable[[float], None] | None = None,
                stalls: dict[str, list[Stall]] | None = None) -> float:
    """Run ``nodes`` on ``clock`` until ``t_end`` [s] or ``stop()``; returns the time reached.

    Nodes are started in the order given and their first ticks run in node, then registration
    order. Later, events due at the same time run in the order they were scheduled: a tick is
    scheduled when the previous tick of its task runs, so at a shared deadline a slow task (last
    run long ago) runs before a fast one, and a message delivered by the link at that instant
    runs before the tick of a task that ran after it was sent. Deterministic either way.

    ``stalls``: node name -> the :class:`Stall` periods of that node (an in-process run never stalls otherwise).
    """
    start_virtual(clock, nodes, stalls)
    return clock.run_until(t_end, stop=stop, every=poll_every, on_progress=on_progress)


def start_virtual(clock: VirtualClock, nodes: list[Node], stalls: dict[str, list[Stall]] | None = None) -> None:
    """Start ``nodes`` in the order given and schedule their tasks' first ticks at now + phase (what
    :func:`run_virtual` does before it runs the clock; a replay then runs the clock itself); ``stalls`` as in
    :func:`run_virtual`."""
    for node in nodes:
        node.start()
    t0 = clock.now()
    for node in nodes:
        periods = sorted((stalls or {}).get(node.name, ()), key=lambda st: st.at)
        if periods:
            _stall_inbox(clock, node, periods)
        for task in node.tasks:
            if periods:
                _schedule_stalling(clock, node, task, t0 + task.phase, periods)
            else:
                _schedule_virtual(clock, node, task, t0 + task.phase)


def _stalled(periods: list[Stall], t: float) -> Stall | None:
    for st in periods:
        if st.at <= t < st.end:
            return st
    return None


def _stall_inbox(clock: VirtualClock, node: Node, periods: list[Stall]) -> None:
    """While ``node`` is stalled, what its bus delivers waits; at each stall's end the backlog is delivered (before
    the node's first tick after it: the resume event is scheduled first)."""
    deliver = node.bus._deliver
    inbox: list[tuple[str, Message]] = []

    def held(topic: str, msg: Message) -> None:
        if _stalled(periods, clock.now()) is not None:
            inbox.append((topic, msg))
        else:
            deliver(topic, msg)

    def resume() -> None:
        backlog = inbox[:]
        inbox.clear()
        for topic, msg in backlog:
            deliver(topic, msg)

    node.bus._deliver = held  # type: ignore[method-assign]
    for st in periods:
        clock.call_at(st.end, resume)


def _schedule_stalling(clock: VirtualClock, node: Node, task: Task, t: float, periods: list[Stall]) -> None:
    """:func:`_schedule_virtual` for a node with stalls: a tick due in a stall waits for its end; after it a
    ``catch_up`` task runs its missed ticks ``burst_tick_s`` apart, any other skips them (counted)."""
    fn, stats, period, lock = task.fn, task.stats, task.period, node.lock
    assert stats is not None
    k = 0
    burst = periods[0].burst_tick_s

    def tick() -> None:
        nonlocal k, burst
        now = clock.now()
        st = _stalled(periods, now)
        if st is not None:
            burst = st.burst_tick_s
            clock.call_at(st.end, tick)  # the process is stopped: the tick waits
            return
        with lock:
            fn()
        stats.lateness.n += 1
        k += 1
        due = t + k * period
        if due < now and task.catch_up:  # behind, resumed from a stall: the next lost tick, back to back
            due = now + burst
        while due <= now and not task.catch_up:  # the deadlines lost in the stall are skipped
            stats.skipped += 1
            k += 1
            due = t + k * period
        clock.call_at(due, tick)

    clock.call_at(t, tick)


def _schedule_virtual(clock: VirtualClock, node: Node, task: Task, t: float) -> None:
    fn, stats, period = task.fn, task.stats, task.period
    assert stats is not None
    lateness, call_at, lock = stats.lateness, clock.call_at, node.lock
    k = 0
    t_first = t

    def tick() -> None:
        nonlocal k
        with lock:
            fn()
        lateness.n += 1  # TaskStats.tick(), inlined
        k += 1
        call_at(t_first + k * period, tick)  # no drift: deadlines from the first one

    clock.call_at(t, tick)


def run_wall(node: Node, clock: WallClock, stop: threading.Event, gc_in_slack: bool = True,
             duration: float | None = None, protect: bool = True, protect_answer: bool = True) -> None:
    """Run one node's periodic tasks on the wall clock until ``stop`` is set (or ``duration`` [s]).

    Absolute deadlines ``t_k = t_0 + phase + k * period``; sleep-then-spin up to each; lateness
    and execution time recorded per task. With ``gc_in_slack`` the start-up heap is frozen, the cyclic
    garbage collector disabled, and a :class:`SlackCollector` collects the generations that are due, each
    only when its measured cost fits before the next deadline. With ``protect`` the fastest task (a 1 kHz
    step) keeps its ticks clear of the slower ones (:func:`pick`); without, plain earliest deadline first
    (a measurement switch: ``--tune '{"protect": false}'``). With ``protect_answer`` and a message-triggered task
    declared with a period (``node.arrivals``: the arm's PID), a slower task that would run across the next
    arrival waits for that arrival's answer and runs in the slack after it (:func:`answer_wait`; ``--tune
    '{"protect_answer": false}'``). ``node.stop()`` is always called on the way
    out, after ``node.stopping`` is set under the node lock, so no message-triggered task (a PID answering a
    joint state) runs after the final safe command.
    """
    node.start()
    tasks = node.tasks
    t0 = clock.now()
    for task in tasks:
        task.next_t = t0 + task.phase
    collector = None
    if gc_in_slack:
        gc.collect()
        gc.freeze()
        gc.disable()
        collector = node.collector = SlackCollector()
        node.heap_frozen = True
    t_stop = t0 + duration if duration is not None else float("inf")
    lock = node.lock
    fast = protected(tasks) if protect else None
    arrivals = node.arrivals if protect_answer else None
    try:
        while not stop.is_set():
            task = pick(tasks, fast, clock.now())
            t = task.next_t
            if t > t_stop:
                break
            if collector is not None:
                now = clock.now()
                collector.slack(now, t - now)
            clock.sleep_until(t)
            waited = arrivals is not None and task is not fast and _wait_for_answer(arrivals, task, clock, fast)
            start = clock.now()
            with lock:
                if waited:
                    node.count("answer_waits")
                task.fn()
            end = clock.now()
            stats = task.stats
            assert stats is not None
            stats.record(start - t, end - start)
            task.exec_est = max(end - start, EXEC_DECAY * task.exec_est)
            task.deferred = False
            task.next_t = t + task.period
            if not task.catch_up and task.next_t < end:
                missed = int((end - task.next_t) / task.period) + 1
                stats.skipped += missed
                task.next_t += missed * task.period
    finally:
        if gc_in_slack:
            gc.enable()
            gc.unfreeze()
            node.heap_frozen = False
        with lock:  # no message-triggered task is running, and none will, once stop() has spoken
            node.stopping = True
        node.stop()


def _deadline(task: Task) -> float:
    return task.next_t


def _wait_for_answer(arrivals: Arrivals, task: Task, clock: WallClock, fast: Task | None) -> bool:
    """Hold ``task`` until the answer :func:`answer_wait` says it must not run across has ended (or its limit);
    whether it was held (run_wall counts it ``answer_waits`` in the node's health, under the task's lock). With a
    protected fast task (the plant's step), never so long that ``task`` would then run into its next tick."""
    n0 = arrivals.n
    until = answer_wait(clock.now(), task.exec_est, arrivals.t_last, arrivals.period,
                        t_fast=fast.next_t if fast is not None else None)
    if until is None:
        return False
    arrivals.answered.clear()
    arrivals.waiting = True
    try:
        while arrivals.n == n0:
            left = until - clock.now()
            if left <= 0.0 or not arrivals.answered.wait(left):
                break
    finally:
        arrivals.waiting = False
    return True


#: [s] the fastest task is protected when its period is at most this (the 1 kHz plant step, a clocked PID)
PROTECTED_PERIOD_S = 0.005
#: [s] a slower task starts only if its expected run ends at least this long before the protected task's tick
SLACK_GUARD_S = 50e-6
#: [-] the expected execution time follows recent peaks: e <- max(this run, EXEC_DECAY e) after each run
EXEC_DECAY = 0.95


def answer_wait(now: float, e: float, t_last: float, period: float, guard: float = SLACK_GUARD_S,
                t_fast: float | None = None) -> float | None:
    """When a slower task of expected run ``e`` [s], due at ``now``, must wait for the next answer of a
    message-triggered task whose last answer started at ``t_last`` and whose messages come every ``period``:

        t_next = t_last + period                        (the next arrival, predicted)
        run now          if now + e <= t_next - guard   (it ends before the next arrival)
                         or now - t_last > 2 period     (no stream: a plant that is down must not hold the arm)
        else wait for the answer, at most until
            limit = min(t_next + period, t_fast - e - guard)   (t_fast: a protected task's next tick, the
                                                              plant's step, that the task must not run into)
        and run now if limit <= now

    Returns None (run now) or the limit [s]. Run right after an answer, a 0.6 ms Cartesian step fits in the
    1 ms before the next joint state; run across it, that joint state waits for the node lock (and the GIL)
    for the rest of the step: its loop latency grows by up to the step's length (docs/performance.md)."""
    t_next = t_last + period
    if now + e <= t_next - guard or now - t_last > 2.0 * period:
        return None
    limit = t_next + period if t_fast is None else min(t_next + period, t_fast - e - guard)
    return limit if limit > now else None


def protected(tasks: list[Task]) -> Task | None:
    """The task :func:`pick` protects: the one of shortest period, if that is at most ``PROTECTED_PERIOD_S`` and
    shorter than every other's; else None."""
    if len(tasks) < 2:
        return None
    fast = min(tasks, key=lambda t: t.period)
    if fast.period > PROTECTED_PERIOD_S or any(t.period <= fast.period for t in tasks if t is not fast):
        return None
    return fast


def pick(tasks: list[Task], fast: Task | None, now: float) -> Task:
    """The task to run next: the earliest deadline, except that a slower task whose expected run would not end
    ``SLACK_GUARD_S`` before the protected task's next tick (``max(t_d, now) + e > t_fast - guard``) lets the
    protected task go first, and runs in the slack after it. A task is deferred so at most once per deadline, so
    one longer than the slack still runs, right after the fast tick. Without this, a 0.5 ms laser scan started
    0.7 ms after a plant step delays the next step by 0.2 ms: with scan, truth and odometry run wherever they fall
    due, the plant's step lateness p99 is about 1 ms (one step in a hundred, over a 30-minute soak)."""
    task = min(tasks, key=_deadline)
    if fast is None or task is fast or task.deferred:
        return task
    if max(task.next_t, now) + task.exec_est > fast.next_t - SLACK_GUARD_S:
        task.deferred = True
        return fast
    return task
