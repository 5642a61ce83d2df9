"""Clocks: a wall clock for processes, a virtual clock for in-process runs.

A node never calls ``time.time()``: it is given a :class:`Clock` and reads ``now()``
[s]: the host's monotonic clock in a process (:class:`WallClock`), simulated time in an
in-process run. The virtual clock also owns the event queue of an in-process run, so emulated
link delays and periodic tasks of every node share one deterministic time line.
"""

from __future__ import annotations

import heapq
import time
from abc import ABC, abstractmethod
from collections.abc import Callable


class Clock(ABC):
    """What a node sees of time."""

    virtual = False

    @abstractmethod
    def now(self) -> float:
        """Current time [s] on this clock's time line."""


#: [s] WallClock's default busy-wait before each deadline. Measured (python -m deploy.bench.bench_spin, a bare
#: 1 kHz loop at SCHED_FIFO, load 2.9): 100 us gives lateness p50 1.8 us, p99 3.7 us for 0.10 core; 200 us
#: (the old default) p50 2.0, p99 24 us for 0.20 core; 50 us p99 23 to 87 us for 0.05; 0 p50 28, p99 215 us
SPIN_S = 0.0001


class WallClock(Clock):
    """The system's monotonic clock [s] (``time.monotonic()``, CLOCK_MONOTONIC on Linux: time since boot, never
    stepped); ``sleep_until`` sleeps, then spins the last ``spin_s``.

    Every process on one host reads the same time line, so a message's stamp compares with the receiver's own
    ``now()`` and with the stamps of any other process there, a restarted one included (it stamps later than its
    predecessor did). On another host it is another clock: stamps are not compared across hosts (a restart is
    told by the header's incarnation, ``common.bus``).
    """

    def __init__(self, spin_s: float = SPIN_S) -> None:
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        """Return at absolute time ``t`` [s] (or at once if it has passed): sleep, then busy-wait."""
        gap = t - time.monotonic() - self.spin_s
        if gap > 0:
            time.sleep(gap)
        while time.monotonic() < t:
            pass


class VirtualClock(Clock):
    """Time that moves only when the event queue says so; deterministic by construction.

    Events at the same time run in the order they were scheduled.
    """

    virtual = True

    def __init__(self, t0: float = 0.0) -> None:
        self.t = t0
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._order = 0
        self.events = 0  #: events run so far (a bus recording notes in which event each message was sent)

    def now(self) -> float:
        return self.t

    def call_at(self, t: float, fn: Callable[[], None]) -> None:
        """Run ``fn()`` when the clock reaches ``t`` [s] (never in the past)."""
        self._order += 1
        heapq.heappush(self._queue, (t if t > self.t else self.t, self._order, fn))

    def next_time(self) -> float | None:
        """The time [s] of the next event (None: the queue is empty)."""
        return self._queue[0][0] if self._queue else None

    def run_next(self, at: float | None = None) -> None:
        """Run the next event alone, at its time (or at ``at`` [s]: a replay runs a node's tick where its recording
        says the real one ran); a replay interleaves recorded inputs between events."""
        t, _, fn = heapq.heappop(self._queue)
        self.t = t if at is None else at
        self.events += 1
        fn()

    def run_until(self, t_end: float, stop: Callable[[], bool] | None = None,
                  every: float = 0.0, on_progress: Callable[[float], None] | None = None) -> float:
        """Process events up to and including ``t_end`` [s]; returns the time reached.

        ``stop()`` is polled every ``every`` [s] of virtual time (and ``on_progress(t)``
        called then); the run ends early when it returns True.
        """
        q = self._queue
        pop = heapq.heappop
        next_poll = self.t + every if every > 0 else float("inf")
        while q and q[0][0] <= t_end:
            t, _, fn = pop(q)
            self.t = t
            self.events += 1
            fn()
            if t >= next_poll:
                next_poll = t + every
                if on_progress is not None:
                    on_progress(t)
                if stop is not None and stop():
                    return self.t
        self.t = max(self.t, t_end) if not q or q[0][0] > t_end else self.t
        return self.t


#: [s/s] how fast a receiver's least transit is let creep up (clock drift between two hosts, 100 ppm)
DRIFT = 1e-4


class PlantTime:
    """A receiver's estimate of the plant's time, from the plant time ``t`` its messages carry (docs/safety.md).

        d_k = t_rx,k - t_k                  (receive time on this clock minus the content's plant time)
        d_min = min over k of d_k           (the quickest delivery seen; let creep up at DRIFT)
        late_k = d_k - d_min >= 0           (how much later than the quickest a message's content arrives)
        plant time at now ~ now - d_min

    Only differences count: the receiver's clock need not be the plant host's, and plant time starts at 0. A
    message stamped fresh by the plant's host clock but holding an old state (the catch-up burst after a plant stall,
    a backlog queued while the receiver was frozen) is late by this measure, by as much as its content is old. A
    plant time going backwards is a new plant (restarted, its time from 0 again): the estimate starts over. A message
    that states no plant time (``t`` < 0: an older sender's) is not judged: lateness 0.
    """

    __slots__ = ("d_min", "_t_min", "_t")

    def __init__(self) -> None:
        self.d_min = float("inf")  #: [s] the least t_rx - t seen (inf: none yet)
        self._t_min = 0.0  #: [s] receive time of that least one
        self._t = float("-inf")  #: [s] the latest plant time seen

    def late(self, t_rx: float, t: float) -> float:
        """Observe a message of plant time ``t`` [s] received at ``t_rx`` [s]; its lateness [s] (0: on time)."""
        if t < 0.0:
            return 0.0  # not stated
        if t < self._t:
            self.d_min = float("inf")  # a new plant
        self._t = t
        d = t_rx - t
        bound = self.d_min + DRIFT * (t_rx - self._t_min)
        if d <= bound:
            self.d_min, self._t_min = d, t_rx
            return 0.0
        return d - bound

    def lateness(self, t_rx: float, t: float) -> float:
        """The lateness [s] of a message already observed (or not), without changing the estimate."""
        if t < 0.0:
            return 0.0
        d = t_rx - t
        bound = self.d_min + DRIFT * (t_rx - self._t_min)
        return d - bound if d > bound else 0.0
