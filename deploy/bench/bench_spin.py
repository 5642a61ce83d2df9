"""The sleep / spin split of :meth:`common.clock.WallClock.sleep_until`:
``python -m deploy.bench.bench_spin [--spins 0,50,100,200] [--chunks 10] [--rt-priority N]``.

A bare 1 kHz loop (absolute deadlines, as :func:`common.node.run_wall`) in this process, at SCHED_FIFO where
permitted, run in 1 s chunks that take the spin values in turn (so a load that comes and goes falls on every
value alike), and per value: the lateness p50 / p99 / p99.9 [us] and the CPU it cost [core] (process time over
wall time). Figures, never assertions (docs/performance.md, "Sleep / spin split").
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from common.clock import WallClock
from deploy.run.options import LOOP_PRIORITY


def chunk(spin_s: float, ticks: int = 1000, period: float = 0.001) -> tuple[list[float], float, float]:
    """``ticks`` deadlines of a bare loop with ``spin_s`` [s]: (lateness per tick [s], CPU [s], wall [s])."""
    clock = WallClock(spin_s)
    late = []
    t = clock.now() + period
    cpu0, wall0 = time.process_time(), time.monotonic()
    for _ in range(ticks):
        clock.sleep_until(t)
        late.append(clock.now() - t)
        t += period
    return late, time.process_time() - cpu0, time.monotonic() - wall0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.bench.bench_spin", description=__doc__.split("\n\n")[0])
    p.add_argument("--spins", default="0,50,100,200", help="spin values [us], comma-separated (default: %(default)s)")
    p.add_argument("--chunks", type=int, default=10, help="1 s chunks per value (default: %(default)s)")
    p.add_argument("--rt-priority", type=int, default=LOOP_PRIORITY,
                   help="SCHED_FIFO priority, 0 for none (default: %(default)s, the 1 kHz loops')")
    a = p.parse_args(argv)
    try:
        spins = [float(s) * 1e-6 for s in a.spins.split(",")]
    except ValueError:
        p.error(f"--spins must be numbers in us, comma-separated; got {a.spins!r}")
    if a.chunks < 1 or any(not 0.0 <= s < 0.001 for s in spins):
        p.error("--chunks must be >= 1 and every spin in [0, 1000) us")
    if a.rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
        except (OSError, AttributeError) as e:
            print(f"bench_spin: no SCHED_FIFO ({e}): measured without", file=sys.stderr)
    load0 = os.getloadavg()[0]
    res: dict[float, tuple[list[float], float, float]] = {s: ([], 0.0, 0.0) for s in spins}
    for k in range(a.chunks * len(spins)):
        s = spins[k % len(spins)]
        late, cpu, wall = chunk(s)
        acc = res[s]
        res[s] = (acc[0] + late, acc[1] + cpu, acc[2] + wall)
        print(f"\rbench_spin: {k + 1}/{a.chunks * len(spins)} s", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    print(f"load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after")
    print("spin [us]   lateness p50     p99   p99.9 [us]   CPU [core]")
    for s, (late, cpu, wall) in res.items():
        us = np.array(late) * 1e6
        print(f"{s * 1e6:9.0f}   {np.percentile(us, 50):12.1f} {np.percentile(us, 99):7.1f} "
              f"{np.percentile(us, 99.9):7.1f}   {cpu / wall:10.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
