"""The sweep's speed-up on local cores:
``python -m deploy.bench.bench_sweep [--scenario paper] [--seeds 1-6] [--workers 2] [--floor-s 3]``.

In one sitting, so that both see the same machine and the same load (in this order: the sweep at 1 worker, the
floor at 1 and at ``--workers`` processes, the sweep at ``--workers``):

- floor: as many plain Python CPU loops as the sweep has runs (each about ``--floor-s`` seconds on one core,
  calibrated first), in a process pool of 1 process and then of ``--workers``: what this machine's cores give
  work that shares nothing (on a VM whose vCPUs contend, well under ``--workers`` x);
- sweep: the real command, ``remanip sweep -s SCENARIO --seeds SEEDS -j 1`` and then ``-j WORKERS``, each into a
  fresh temporary directory, timed from its start to its exit (the command's own imports, the fork server, every
  run, results.csv and the figure).

Printed: wall [s] and runs (loops) per minute of each, the speed-up of ``--workers`` over 1 and, for the sweep,
its share of the floor's speed-up, both for the sweep's runs (the time the sweep prints, from its first run handed
out to its last written: its runs per minute) and for the whole command; the overhead of a run in the ``-j 1``
sweep, its runs' wall over their number less the run in its worker (run.json ``run_s``: the simulation and its
summary read back from the recording), against the simulation (summary.json ``wall_s``), and the command's own
start and end, once a sweep; the load average before and after, and the cores other processes kept busy during
each part (the machine's busy CPU time, /proc/stat, less the part's own: 0 on a quiet machine). Figures, never
assertions (docs/performance.md, "Sweeps"). The targets (docs/performance.md, "Targets"): ``--workers 2`` at least
1.8x the runs per minute of 1 worker; a run's overhead at most 10 % of the run itself.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

TARGET_SPEEDUP = 1.8  #: [-] runs per minute of 2 local workers over 1 (the 2-core VM)
TARGET_OVERHEAD = 0.10  #: [-] a run's overhead over the run itself
CLI = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]


def spin(n: int) -> float:
    """A plain Python CPU loop of ``n`` iterations (no memory traffic to speak of, no I/O, no shared state); returns
    the CPU time [s] it took."""
    c0 = time.process_time()
    x = 0
    for i in range(n):
        x = (x + i * i) % 1000003
    return time.process_time() - c0 + 0.0 * x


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


class Part(NamedTuple):
    """One part of the sitting."""

    wall: float  #: [s]
    cpu: float  #: [s] the CPU time of the part's own processes


def floor(loops: int, n: int, workers: int) -> Part:
    """``loops`` loops of ``n`` iterations in a pool of ``workers`` processes (forkserver, as the sweep's pool; the
    pool's start is outside the timing)."""
    ctx = mp.get_context("forkserver")
    with ctx.Pool(workers) as pool:
        pool.map(spin, [1] * workers)  # every worker process up before the clock starts
        t0 = time.perf_counter()
        cpu = sum(pool.map(spin, [n] * loops, chunksize=1))
        return Part(time.perf_counter() - t0, cpu)


class Sweep(NamedTuple):
    """One sweep's times [s] and its runs' files."""

    wall: float  #: the whole command, from its start to its exit
    cpu: float  #: the CPU time of the command and of its runs (run.json cpu_s)
    runs_wall: float  #: the sweep's own, from its first run handed out to its last written (what it prints)
    summaries: list[dict]  #: each run's summary.json
    infos: list[dict]  #: each run's run.json


def sweep(scenario: str, seeds: str, workers: int, out: Path, duration: float | None = None) -> Sweep:
    """Run ``remanip sweep`` into ``out`` and time it."""
    args = [*CLI, "sweep", "-s", scenario, "--seeds", seeds, "-j", str(workers), "--out", str(out), "--quiet",
            *(["--set", f"duration={duration}"] if duration else [])]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the command itself (its runs' processes are not its own)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(args[3:])} exited {res.returncode}:\n{res.stderr[-2000:]}")
    m = re.search(r"ran now \(0 failed\) in ([0-9.]+) s", res.stdout + res.stderr)
    if m is None:
        raise SystemExit(f"the sweep did not say how long its runs took:\n{res.stdout[-2000:]}")
    runs = sorted((out / "runs").iterdir())
    infos = [json.loads((d / "run.json").read_text()) for d in runs]
    cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime + sum(i["timing"]["cpu_s"] for i in infos)
    return Sweep(wall, cpu, float(m[1]), [json.loads((d / "summary.json").read_text()) for d in runs], infos)


def busy() -> float:
    """[s] CPU time the whole machine has been busy (every core, every process) since boot (/proc/stat)."""
    import psutil

    t = psutil.cpu_times()
    return sum(t) - t.idle - getattr(t, "iowait", 0.0)


def timed(f, *args):
    """(f's result, the other work's cores while it ran: the machine's busy CPU time less the part's own, over the
    wall time; 0 on a quiet machine)."""
    b0, t0 = busy(), time.perf_counter()
    out = f(*args)
    return out, max(0.0, busy() - b0 - out.cpu) / (time.perf_counter() - t0)


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.bench.bench_sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", "-s", default="paper", help="the scenario swept (default: %(default)s)")
    p.add_argument("--seeds", default="1-6", help="the sweep's seeds, as remanip sweep --seeds; an even count keeps "
                   "every worker busy to the end (default: %(default)s)")
    p.add_argument("--workers", "-j", type=int, default=2, help="the workers compared with 1 (default: %(default)s)")
    p.add_argument("--duration", type=float, default=None, help="[s] simulated time of each run, a check of the "
                   "bench itself (default: the scenario's, until its path is done)")
    p.add_argument("--floor-s", type=float, default=3.0, help="[s] one floor loop on one core (default: %(default)s)")
    a = p.parse_args(argv)
    j = a.workers
    before = load()
    print(f"sweep speed-up, {j} workers against 1, {os.cpu_count()} CPUs; load average before: {before}")
    with tempfile.TemporaryDirectory(prefix="remanip-bench-sweep-") as tmp:
        s1, c_s1 = timed(sweep, a.scenario, a.seeds, 1, Path(tmp) / "j1", a.duration)
        runs = len(s1.summaries)
        n = calibrate(a.floor_s)
        f1, c_f1 = timed(floor, runs, n, 1)
        fj, c_fj = timed(floor, runs, n, j)
        sj, c_sj = timed(sweep, a.scenario, a.seeds, j, Path(tmp) / f"j{j}", a.duration)
    after = load()

    def rate(wall: float) -> float:
        return runs / wall * 60.0

    floor_x, sweep_x, cmd_x = f1.wall / fj.wall, s1.runs_wall / sj.runs_wall, s1.wall / sj.wall
    print(f"  {'':52s}{'wall [s]':>10s}{'per min':>9s}{f'{j} / 1':>8s}{'/ floor':>9s}{'others':>8s}")
    print(f"  {f'floor: {runs} CPU loops of {f1.wall / runs:.1f} s, 1 process':52s}{f1.wall:10.1f}"
          f"{rate(f1.wall):9.1f}{'':17s}{c_f1:8.2f}")
    print(f"  {f'floor: the same, {j} processes':52s}{fj.wall:10.1f}{rate(fj.wall):9.1f}{floor_x:8.2f}{'':9s}"
          f"{c_fj:8.2f}")
    for w, sw, c in ((1, s1, c_s1), (j, sj, c_sj)):
        name = f"sweep -s {a.scenario} --seeds {a.seeds} -j {w}"
        x = f"{'':17s}" if w == 1 else f"{sweep_x:8.2f}{sweep_x / floor_x:9.2f}"
        print(f"  {name + ', its runs':52s}{sw.runs_wall:10.1f}{rate(sw.runs_wall):9.1f}{x}")
        x = f"{'':17s}" if w == 1 else f"{cmd_x:8.2f}{cmd_x / floor_x:9.2f}"
        print(f"  {'  the whole command':52s}{sw.wall:10.1f}{rate(sw.wall):9.1f}{x}{c:8.2f}")
    print("  (others: the cores other processes kept busy meanwhile, the machine's busy CPU time less the part's "
          "own; 0 on a quiet machine, and with more the figures are not the sweep's alone)")
    sim = statistics.median(s["wall_s"] for s in s1.summaries)
    run_s = statistics.median(i["timing"]["run_s"] for i in s1.infos)
    per_run = s1.runs_wall / runs
    over = per_run - run_s
    fixed = s1.wall - s1.runs_wall
    print(f"  a run, -j 1 (median of {runs}): its simulation (summary.json wall_s) {sim:.2f} s; with its summary "
          f"from the recording (run.json run_s) {run_s:.2f} s; the sweep's runs' wall / runs {per_run:.2f} s")
    print(f"  overhead a run (process start, outcome back, files): {over:.3f} s = {100 * over / sim:.1f} % of its "
          f"simulation; the command's own start and end (imports, fork server, results.csv, figure): {fixed:.1f} s "
          f"once, {100 * fixed / runs / sim:.1f} % of a simulation shared over these {runs} runs")
    print(f"  load average after: {after}")
    met = "met" if sweep_x >= TARGET_SPEEDUP else "NOT met"
    print(f"  target: -j {j} >= {TARGET_SPEEDUP:g}x the runs per minute of -j 1 -> {met} ({sweep_x:.2f}x its runs, "
          f"{cmd_x:.2f}x the whole command; the floor {floor_x:.2f}x)")
    met = "met" if over <= TARGET_OVERHEAD * sim else "NOT met"
    print(f"  target: a run's overhead <= {100 * TARGET_OVERHEAD:.0f} % of its simulation -> {met} "
          f"({100 * over / sim:.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
