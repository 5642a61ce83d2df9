"""Health reports the old garbage-collector generations of a node run with its heap frozen (issue 19: the soak
checks that they do not grow), and nothing of the kind on a virtual clock."""

from __future__ import annotations

import gc

from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.node import Node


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
