"""In-process speed: ``python -m deploy.bench.bench_sim [--scenario paper] [--repeat N] [--profile]``.

The real-time factor (simulated seconds per wall second) of ``remanip simulate`` (target >= 30x
with the 1 kHz arm dynamics and the PID in the loop), next to a floor measured in the same run (figures,
never assertions: the VM is shared and noisy):

- floor: a bare loop, one iteration per simulated millisecond, of the two things an in-process run cannot
  do without: one joint PID step (:class:`rt_arm.pid.JointPID`, floats) and one forward-dynamics call
  (``pin.aba`` on the Puma 560 model) with a semi-implicit Euler update, the state handed between them as the
  arm and the plant hand it (arrays to lists and back);
- sim: :func:`deploy.simulate.simulate` of the scenario (default ``paper``) until its path is done: the plant,
  arm and base nodes, the in-memory bus, the virtual clock's event queue, no recording.

Each is timed on the wall clock and on this process's CPU time (``time.process_time``: less sensitive to
other processes on a shared machine); best of ``--repeat``, floor and sim interleaved so both see the same
load. ``--profile`` adds a cProfile of one sim run (top functions by own time).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import time

import numpy as np
import pinocchio as pin

from common import puma560
from common.params import ArmParams, PlantParams
from rt_arm.pid import JointPID

TARGET_RTF = 30.0  #: [-] the paper scenario at >= 30x real time (wall)
TARGET_RTF_CPU = 50.0  #: [-] the paper scenario at >= 50x real time on CPU time


def floor(seconds: float = 10.0, hz: float = 1000.0) -> tuple[float, float]:
    """(wall, cpu) seconds of ``seconds`` simulated seconds of PID step + pin.aba at ``hz``."""
    model = puma560.build_model()
    data = model.createData()
    pid = JointPID.from_params(ArmParams(), PlantParams(), hz)
    q = np.array([0.0, 0.6, -0.3, 0.2, 0.4, 0.1])
    dq = np.zeros(6)
    tau = np.zeros(6)
    q_set = (q + 0.05).tolist()
    h = 1.0 / hz
    n = int(seconds * hz)
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        tau[:] = pid.step(q_set, q.tolist(), dq.tolist())
        ddq = pin.aba(model, data, q, dq, tau)
        dq += h * ddq
        q += h * dq
    return time.perf_counter() - w0, time.process_time() - c0


def sim(scenario: str = "paper", duration: float | None = None) -> tuple[float, float, float, bool]:
    """(simulated s, wall s, cpu s, path completed) of one in-process run of ``scenario``."""
    from deploy.scenarios import resolve
    from deploy.simulate import simulate

    sc = resolve(scenario)
    c0 = time.process_time()
    res = simulate(sc, duration=duration)
    return res.t_end, res.wall_s, time.process_time() - c0, res.completed


def profile(scenario: str, duration: float | None, top: int = 25) -> str:
    """cProfile of one run: the ``top`` functions by own time (profiling roughly doubles the cost)."""
    pr = cProfile.Profile()
    pr.enable()
    sim(scenario, duration)
    pr.disable()
    out = io.StringIO()
    pstats.Stats(pr, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: until done)")
    ap.add_argument("--floor-seconds", type=float, default=10.0, help="simulated seconds of the floor loop")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="cProfile one sim run after the timing")
    a = ap.parse_args(argv)
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"in-process real-time factor, best of {a.repeat} (load average {load}, {os.cpu_count()} CPUs)")
    best = {"floor_wall": 0.0, "floor_cpu": 0.0, "sim_wall": 0.0, "sim_cpu": 0.0}
    t_sim, done = 0.0, False
    for _ in range(a.repeat):
        fw, fc = floor(a.floor_seconds)
        best["floor_wall"] = max(best["floor_wall"], a.floor_seconds / fw)
        best["floor_cpu"] = max(best["floor_cpu"], a.floor_seconds / fc)
        t_sim, sw, sc, done = sim(a.scenario, a.duration)
        best["sim_wall"] = max(best["sim_wall"], t_sim / sw)
        best["sim_cpu"] = max(best["sim_cpu"], t_sim / sc)
    print(f"  {'':44s}{'wall':>9s}{'cpu':>9s}   [x real time]")
    print(f"  {'floor: PID step + pin.aba at 1 kHz':44s}{best['floor_wall']:9.1f}{best['floor_cpu']:9.1f}")
    print(f"  {f'sim: {a.scenario} ({t_sim:.1f} s simulated, ' + ('done)' if done else 'not done)'):44s}"
          f"{best['sim_wall']:9.1f}{best['sim_cpu']:9.1f}")
    print(f"  {'floor / sim':44s}{best['floor_wall'] / best['sim_wall']:9.2f}{best['floor_cpu'] / best['sim_cpu']:9.2f}"
          "   (how many times the floor's cost the whole run takes)")
    met = "met" if best["sim_wall"] >= TARGET_RTF else "NOT met"
    print(f"  target: sim >= {TARGET_RTF:g}x real time (wall) -> {met}")
    met = "met" if best["sim_cpu"] >= TARGET_RTF_CPU else "NOT met"
    print(f"  target: sim >= {TARGET_RTF_CPU:g}x real time (cpu) -> {met}")
    if a.profile:
        print(profile(a.scenario, a.duration))


if __name__ == "__main__":
    main()
