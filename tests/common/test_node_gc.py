"""Health reports the old garbage-collector generations of a node run with its heap frozen (issue 19: the soak
checks that they do not grow), and nothing of the kind on a virtual clock; run_wall's slack collector collects
every generation (issue 18), each only where its measured cost fits before the next deadline."""

from __future__ import annotations

import gc
import threading
import weakref

import pytest

from common.bus import InMemoryBus
from common.clock import VirtualClock, WallClock
from common.node import GC_STARVE_S, Node, SlackCollector, run_wall


class Quiet(Node):
    name = "quiet"


def test_old_generations_are_counted_only_with_the_heap_frozen():
    clock = VirtualClock()
    node = Quiet(clock, InMemoryBus(clock).view("quiet"))
    gc.freeze()  # another runner's freeze in the same process (a test, an embedding) is not this node's
    try:
        assert "gc_gen1" not in node.health().counters  # in-process: the collector runs as usual
    finally:
        gc.unfreeze()
    gc.collect()
    gc.freeze()
    node.heap_frozen = True  # as run_wall sets it with gc_in_slack
    try:
        c0 = node.health().counters
        kept = [[i] for i in range(500)]  # tracked objects that survive a young collection
        gc.collect(0)
        c1 = node.health().counters
        assert c1["gc_gen1"] + c1["gc_gen2"] >= c0["gc_gen1"] + c0["gc_gen2"] + len(kept)
    finally:
        gc.unfreeze()


class _Cycle:
    __slots__ = ("me", "__weakref__")

    def __init__(self) -> None:
        self.me = self


class Churn(Node):
    """A 200 Hz task that leaves 800 reference cycles behind per tick, and, at its first tick, one cycle that it
    keeps alive across a collection of generation 1 (so it sits in generation 2) and then lets go."""

    name = "churn"

    def __init__(self, clock, bus) -> None:
        super().__init__(clock, bus)
        self.old: weakref.ref | None = None
        self.old_alive: list[bool] = []
        self.done = threading.Event()
        self.every(200.0, self.tick)

    def tick(self) -> None:
        if self.old is None:
            keep = _Cycle()
            self.old = weakref.ref(keep)
            gc.collect(1)  # survives into generation 2
            del keep  # now garbage that only a collection of generation 2 frees
        for _ in range(800):
            _Cycle()
        self.old_alive.append(self.old() is not None)
        if not self.old_alive[-1]:
            self.done.set()


@pytest.mark.timeout(60)
def test_run_wall_collects_the_old_generations_in_slack():
    """Garbage that reached generation 2 is freed while the node runs (run_wall used to collect only generation 0,
    so it stayed for good): the node stops itself once it is (at least 111 ticks: 100 collections of generation
    0, 10 of 1, then one of 2), else after 30 s."""
    clock = WallClock()
    node = Churn(clock, InMemoryBus(clock).view("churn"))
    run_wall(node, clock, node.done, duration=30.0)
    col = node.collector
    assert col is not None and col.runs[0] > 0 and col.runs[1] > 0 and col.runs[2] > 0, col.counters()
    assert node.old_alive[0] and not node.old_alive[-1], "the cycle in generation 2 was never collected"
    c = node.health().counters if node.heap_frozen else col.counters()
    assert c["gc_runs_2"] == col.runs[2] and c["gc_max_us_2"] == round(1e6 * col.max_s[2])


def test_slack_collector_takes_the_oldest_due_generation_that_fits():
    gc.collect()
    was = gc.isenabled()
    gc.disable()
    try:
        col = SlackCollector()
        assert col.slack(0.0, 1.0) is None  # nothing due
        junk = [[] for _ in range(col.threshold[0] + 10)]  # generation 0 due
        assert col.slack(0.0, col.cost[0]) is None and col.deferred[0] == 1  # no time for it
        assert col.slack(0.0, 1.0) == 0 and col.runs == [1, 0, 0] and col.cost[0] == col.max_s[0]
        while gc.get_count()[1] < col.threshold[1]:  # ten collections of 0: generation 1 due
            gc.collect(0)
        junk += [[] for _ in range(col.threshold[0] + 10)]  # and generation 0 due as well
        col.cost[1] = 0.5  # generation 1 known to take longer than the time left: the younger one instead
        assert col.slack(0.0, 0.1) == 0 and col.deferred[1] == 1
        assert gc.get_count()[1] >= col.threshold[1]  # still due
        assert col.slack(GC_STARVE_S, 0.1) is None  # deferred GC_STARVE_S: the estimate is halved
        assert col.cost[1] == pytest.approx(0.25) and col.deferred[1] == 2
        assert col.slack(GC_STARVE_S, 1.0) == 1 and col.cost[1] < 0.25  # fits: collected, its time the estimate
        del junk
    finally:
        if was:
            gc.enable()
