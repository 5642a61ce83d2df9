"""The sweep's speed-up on local cores:
``python -m deploy.bench.bench_sweep [--scenario paper] [--seeds 1-6] [--workers 2] [--floor-s 3]``.

In one sitting, so that both see the same machine and the same load:

- floor: as many plain Python CPU loops as the sweep has runs (each about ``--floor-s`` seconds on one core,
  calibrated first), in a process pool of 1 process and then of ``--workers``: what this machine's cores give
  work that shares nothing (on a VM whose vCPUs contend, well under ``--workers`` x);
- sweep: the real command, ``remanip sweep -s SCENARIO --seeds SEEDS -j 1`` and then ``-j WORKERS``, each into a
  fresh temporary directory, timed from its start to its exit (the command's own imports, the fork server, every
  run, results.csv and the figure).

Printed: wall [s] and runs (loops) per minute of each, the speed-up of ``--workers`` over 1 and, for the sweep,
its share of the floor's speed-up; the per-run overhead of the ``-j 1`` sweep, its wall over its runs against the
runs' own ``wall_s`` (summary.json: the simulation loop) and ``run_s`` (run.json: the whole run in its worker,
the summary read back from the recording included); the load average before and after. Figures, never
assertions (docs/performance.md, "Sweeps"). The targets (docs/performance.md, "Targets"): ``--workers 2`` at least
1.8x the runs per minute of 1 worker; a run's overhead at most 10 % of the run itself.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_SPEEDUP = 1.8  #: [-] runs per minute of 2 local workers over 1 (the 2-core VM)
TARGET_OVERHEAD = 0.10  #: [-] a run's overhead over the run itself
CLI = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]


def spin(n: int) -> int:
    """A plain Python CPU loop of ``n`` iterations (no memory traffic to speak of, no I/O, no shared state)."""
    x = 0
    for i in range(n):
        x = (x + i * i) % 1000003
    return x


def calibrate(seconds: float) -> int:
    """Iterations of :func:`spin` that take about ``seconds`` on one core here."""
    n = 200_000
    while True:
        t0 = time.perf_counter()
        spin(n)
        dt = time.perf_counter() - t0
        if dt > 0.2:
            return max(1, int(n * seconds / dt))
        n *= 4


def floor(loops: int, n: int, workers: int) -> float:
    """Wall [s] of ``loops`` loops of ``n`` iterations in a pool of ``workers`` processes (forkserver, as the
    sweep's pool; the pool's start is outside the timing)."""
    ctx = mp.get_context("forkserver")
    with ctx.Pool(workers) as pool:
        pool.map(spin, [1] * workers)  # every worker process up before the clock starts
        t0 = time.perf_counter()
        pool.map(spin, [n] * loops, chunksize=1)
        return time.perf_counter() - t0


def sweep(scenario: str, seeds: str, workers: int, out: Path) -> tuple[float, list[dict], list[dict]]:
    """(wall [s] of the whole command, the runs' summary.json, the runs' run.json) of one sweep into ``out``."""
    args = [*CLI, "sweep", "-s", scenario, "--seeds", seeds, "-j", str(workers), "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    res = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(args[3:])} exited {res.returncode}:\n{res.stderr[-2000:]}")
    runs = sorted((out / "runs").iterdir())
    return (wall, [json.loads((d / "summary.json").read_text()) for d in runs],
            [json.loads((d / "run.json").read_text()) for d in runs])


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.bench.bench_sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", "-s", default="paper", help="the scenario swept (default: %(default)s)")
    p.add_argument("--seeds", default="1-6", help="the sweep's seeds, as remanip sweep --seeds; an even count keeps "
                   "every worker busy to the end (default: %(default)s)")
    p.add_argument("--workers", "-j", type=int, default=2, help="the workers compared with 1 (default: %(default)s)")
    p.add_argument("--floor-s", type=float, default=3.0, help="[s] one floor loop on one core (default: %(default)s)")
    a = p.parse_args(argv)
    from deploy.sweep.plan import parse_seeds

    runs = len(parse_seeds(a.seeds))
    j = a.workers
    before = load()
    print(f"sweep speed-up, {j} workers against 1, {os.cpu_count()} CPUs; load average before: {before}")
    n = calibrate(a.floor_s)
    f1 = floor(runs, n, 1)
    fj = floor(runs, n, j)
    with tempfile.TemporaryDirectory(prefix="remanip-bench-sweep-") as tmp:
        s1, sum1, info1 = sweep(a.scenario, a.seeds, 1, Path(tmp) / "j1")
        sj, _, _ = sweep(a.scenario, a.seeds, j, Path(tmp) / f"j{j}")
    after = load()

    def rate(wall: float) -> float:
        return runs / wall * 60.0

    floor_x, sweep_x = f1 / fj, s1 / sj
    print(f"  {'':46s}{'wall [s]':>10s}{'per min':>10s}{f'{j} / 1':>9s}")
    print(f"  {f'floor: {runs} CPU loops of {f1 / runs:.1f} s, 1 process':46s}{f1:10.1f}{rate(f1):10.1f}")
    print(f"  {f'floor: the same, {j} processes':46s}{fj:10.1f}{rate(fj):10.1f}{floor_x:9.2f}")
    print(f"  {f'remanip sweep -s {a.scenario} --seeds {a.seeds} -j 1':46s}{s1:10.1f}{rate(s1):10.1f}")
    print(f"  {f'remanip sweep -s {a.scenario} --seeds {a.seeds} -j {j}':46s}{sj:10.1f}{rate(sj):10.1f}{sweep_x:9.2f}")
    print(f"  sweep's speed-up over the floor's: {sweep_x / floor_x:.2f}")
    wall_s = statistics.median(s["wall_s"] for s in sum1)
    run_s = statistics.median(i["timing"]["run_s"] for i in info1)
    per_run = s1 / runs
    print(f"  a run, -j 1 (median of {runs}): its simulation (summary.json wall_s) {wall_s:.2f} s, the whole run in "
          f"its worker (run.json run_s) {run_s:.2f} s, the sweep's wall / runs {per_run:.2f} s")
    over_sim = per_run / wall_s - 1.0
    over_run = per_run / run_s - 1.0
    print(f"  overhead a run: {per_run - wall_s:.2f} s = {100 * over_sim:.1f} % of its simulation; "
          f"{per_run - run_s:.2f} s = {100 * over_run:.1f} % of the whole run (the command's start and end shared out)")
    print(f"  load average after: {after}")
    met = "met" if sweep_x >= TARGET_SPEEDUP else "NOT met"
    print(f"  target: -j {j} >= {TARGET_SPEEDUP:g}x the runs per minute of -j 1 -> {met} ({sweep_x:.2f}x; the floor "
          f"{floor_x:.2f}x)")
    met = "met" if over_sim <= TARGET_OVERHEAD else "NOT met"
    print(f"  target: a run's overhead <= {100 * TARGET_OVERHEAD:.0f} % of its simulation -> {met} "
          f"({100 * over_sim:.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
