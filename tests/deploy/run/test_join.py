"""A late joiner gets every topic at full rate (docs/reliability.md, "A late joiner got nothing").

One ``remanip run`` (the default loopback mesh, ``--rt`` as shipped, scenario ``loop``); once every node is
alive, ``JOINS`` outside sessions, one every ``STAGGER_S`` (so two overlap at any time), each a fresh Zenoh
peer built as docs/messages.md "Joining from outside" shows (plain ``zenoh`` + ``msgpack``), all in one outside
process (:mod:`deploy.bench.joiner`, at SCHED_FIFO 30 where permitted, as the fault probes: so that on a loaded
machine it measures the system, not its own starvation). Each join
must, for every topic of the run, receive it as its sender publishes it: the first message within ``SETTLE_S``
(2 s) of subscribing, then over a ``WINDOW_S`` window (of the sender's clock) at least 98 % of what the sender
published in it (seq gaps), with no stall (the stream arriving to the window's end: the zenoh stall this
test guards against delivers every message up to the moment it stops, so a seq count alone would pass it).

The sender's own rate against its nominal one (within 2 %) is the node's, not the join's: it is asserted only
to be above half (a node that stopped), and printed. On the shared VM at load 21 to 35 the nodes' 65 Hz
tasks ran at 60 to 63 Hz by their own stamps (they skip ticks after a stall, by design) and the arm answered
2048 of 3000 joint states in one window, with every message delivered to every joiner: asserting 2 % there
would fail on others' load. ``python -m deploy.bench.bench_join`` reports both.

Counting: by seq, not by wall rate (:mod:`deploy.bench.joiner` gives the measurements behind this). The VM
stalls 5-40 ms at random and a stalled 1 kHz stream arrives in a burst, so a wall count over a few seconds
moves by a few % with nothing lost (seen: 6071 joint states in a 5 s window, every one in sequence); seq gaps
count losses exactly. A 3 s window holds 3000 joint states, so 2 % is 60 messages, far above the counting's
+-1; a 1 Hz topic has 2 or 3 messages in it, hence the "less one".

Repetition: 14 joins. Before the fix a join failed in 4 to 6 of 8 (``--no-rt``) and 1 of 11 (``--rt``); a
1-in-5 failure escapes 14 joins with probability 0.8^14 = 4.4 %. Two joins overlap at a time, which the system
must also serve; each is its own set of links, the unit that stalled. Not more at once: with five joiners at
once on the loaded 2-core VM the plant itself fell behind (its 1 Hz health came 2 to 6 s apart: each
low-latency subscriber costs the plant's loop one socket write per message). Run time about 50 s; the long
repetitions (20 systems per profile) are ``python -m deploy.bench.bench_join``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest

from common.zenoh_config import JOINER, LOOPBACK_PEER, free_port
from deploy.bench.bench_join import Run
from deploy.bench.joiner import JOIN_FAULTS, run_joiners
from deploy.run.launcher import RunOptions
from deploy.run.topology import SPAN, Topology

JOINS, STAGGER_S, WINDOW_S = 14, 2.5, 3.0
JOIN_AFTER_S = 2.0  #: [s] after every node is alive: the loops start together a moment after the tokens


@pytest.mark.integration
def test_every_late_joiner_gets_every_topic_at_full_rate():
    with tempfile.TemporaryDirectory(prefix="remanip-join-test-") as d, Run("mesh", True, False, Path(d)) as run:
        run.wait_alive()
        time.sleep(JOIN_AFTER_S)
        results = run_joiners("mesh", run.port, run.robot, joins=JOINS, stagger=STAGGER_S, window=WINDOW_S)
        assert run.proc.poll() is None, "remanip run ended during the joins"
    assert len(results) == JOINS
    bad = {k: [f"{r.topic} {r.fault}: {r.got}/{r.sent} (first {r.first}, sender {r.rate})" for r in res
               if r.fault in JOIN_FAULTS or r.sent < 0.5 * r.nominal * r.window - 1]
           for k, res in enumerate(results)}
    bad = {k: v for k, v in bad.items() if v}
    slow = sorted({r.topic for res in results for r in res if r.fault == "sender"})
    print(f"senders under 98 % of their nominal count in some window (the machine's load, not judged): {slow}")
    assert not bad, f"{len(bad)} of {len(results)} late joins did not get every topic as sent: {bad}"


def test_a_joiner_is_told_the_runs_transport():
    """JOINER is the mesh profile's transport, and the launcher's attach hint passes --lowlatency when the run uses
    it (a joiner on another transport gets stalled links: docs/reliability.md)."""
    assert JOINER and all(LOOPBACK_PEER[k] == v for k, v in JOINER.items())
    for two_host in (False, True):
        for low in (False, True):
            span = SPAN["two_host" if two_host else "mesh"]
            topo = Topology.make(RunOptions("paper", port=free_port(span=span), two_host=two_host, lowlatency=low))
            assert ("--lowlatency" in topo.attach_args()) == low, (two_host, low, topo.attach_args())
