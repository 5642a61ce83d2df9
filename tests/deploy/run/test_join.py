"""A late joiner gets every topic at full rate (docs/reliability.md, "A late joiner got nothing").

One ``remanip run`` (the default loopback mesh, ``--rt`` as shipped, scenario ``loop``); once every node is
alive, ``JOINS`` outside sessions, one every ``STAGGER_S`` (so two overlap at any time), each a fresh Zenoh
peer built as docs/messages.md "Joining from outside" shows (plain ``zenoh`` + ``msgpack``), all in one outside
process (:mod:`deploy.bench.joiner`, at SCHED_FIFO 30 where permitted, as the fault probes: so that on a loaded
machine it measures the system, not its own starvation). Each join
must, for every topic of the run: get its first message within ``SETTLE_S`` (2 s) of subscribing, then over a
``WINDOW_S`` window receive at least 98 % of what the sender published in it (seq gaps), the sender having
published at least 98 % of the nominal count (less one, for a slow topic's phase).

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
from pathlib import Path

import pytest

from common.zenoh_config import JOINER, LOOPBACK_PEER, free_port
from deploy.bench.bench_join import Run
from deploy.bench.joiner import run_joiners
from deploy.run.launcher import RunOptions
from deploy.run.topology import Topology

JOINS, STAGGER_S, WINDOW_S = 14, 2.5, 3.0


@pytest.mark.integration
def test_every_late_joiner_gets_every_topic_at_full_rate():
    with tempfile.TemporaryDirectory(prefix="remanip-join-test-") as d, Run("mesh", True, False, Path(d)) as run:
        run.wait_alive()
        results = run_joiners("mesh", run.port, run.robot, joins=JOINS, stagger=STAGGER_S, window=WINDOW_S)
        assert run.proc.poll() is None, "remanip run ended during the joins"
    assert len(results) == JOINS
    bad = {k: [f"{r.topic} {r.fault}: {r.got}/{r.sent} (first {r.first}, sender {r.rate})" for r in res if not r.ok]
           for k, res in enumerate(results)}
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"{len(bad)} of {len(results)} late joins did not get every topic at full rate: {bad}"


def test_a_joiner_is_told_the_runs_transport():
    """JOINER is the mesh profile's transport, and the launcher's attach hint passes --lowlatency when the run uses
    it (a joiner on another transport gets stalled links: docs/reliability.md)."""
    assert JOINER and all(LOOPBACK_PEER[k] == v for k, v in JOINER.items())
    for two_host in (False, True):
        for low in (False, True):
            topo = Topology.make(RunOptions("paper", port=free_port(span=4), two_host=two_host, lowlatency=low))
            assert ("--lowlatency" in topo.attach_args()) == low, (two_host, low, topo.attach_args())
