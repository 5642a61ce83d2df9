"""Cost of the closed-form IK: ``python -m deploy.bench.bench_ik [--calls N] [--repeat R]``.

Times each call on its own (``perf_counter_ns``, garbage collector off) over N calls that follow a
circle in the task workspace (each answer is the next call's ``q_ref``, as in the 65 Hz loop), and
prints p50 / p99 [us] of:

- floors measured in the same run: a bare numpy 3x3 matmul, ``puma560.forward`` (closed form);
- ``ik.nearest`` (full pose, all 8 branches), ``ik.nearest_position`` (wrist centre with the default
  gripper orientation), ``ik.arm_angles`` (joints 1 to 3 only), ``ik.solutions``;

with each p50 against both floors. Target: nearest <= 20 us on this machine. Figures, not assertions:
the VM is shared and noisy; the rounds interleave the candidates and the best round's p50 is kept.
"""

from __future__ import annotations

import argparse
import gc
import math
import time

import numpy as np

from common import puma560
from rt_arm import ik


def targets(n: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """n wrist centres on a tilted circle around (0.6, 0, 0) [m] and their frame-6 poses with R_FORWARD."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    P = np.c_[0.6 + 0.15 * np.cos(t), 0.2 * np.sin(t), 0.25 * np.sin(t)]
    Ts = []
    for p in P:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = ik.R_FORWARD, p
        Ts.append(T)
    return P, Ts


def time_calls(fn, n: int) -> np.ndarray:
    """Per-call wall times [us] of fn(i) for i in range(n)."""
    out = np.empty(n)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for i in range(n):
            t0 = clock()
            fn(i)
            out[i] = clock() - t0
    finally:
        gc.enable()
    return out * 1e-3


def bench(calls: int = 20000, repeat: int = 3) -> dict[str, tuple[float, float]]:
    """(p50, p99) [us] per candidate: the best round by p50."""
    P, Ts = targets(calls)
    q_prev = [ik.Q_HOME]
    q_pos = [ik.Q_HOME]
    M = np.eye(3)
    qs = [ik.nearest(T, ik.Q_HOME) for T in Ts]

    def nearest(i: int) -> None:
        q_prev[0] = ik.nearest(Ts[i], q_prev[0])

    def nearest_position(i: int) -> None:
        q_pos[0] = ik.nearest_position(P[i], q_pos[0])

    cands = {
        "numpy 3x3 matmul (floor)": lambda i: M @ M,
        "puma560.forward (floor)": lambda i: puma560.forward(qs[i]),
        "ik.nearest": nearest,
        "ik.nearest_position": nearest_position,
        "ik.arm_angles": lambda i: ik.arm_angles(P[i], qs[i]),
        "ik.solutions": lambda i: ik.solutions(Ts[i]),
    }
    best: dict[str, tuple[float, float]] = {k: (math.inf, math.inf) for k in cands}
    for _ in range(repeat):
        for k, fn in cands.items():
            us = time_calls(fn, calls)
            p50, p99 = float(np.percentile(us, 50)), float(np.percentile(us, 99))
            if p50 < best[k][0]:
                best[k] = (p50, p99)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="calls per candidate and round (>= 10000)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds; the best p50 is kept")
    a = ap.parse_args()
    res = bench(a.calls, a.repeat)
    mm = res["numpy 3x3 matmul (floor)"][0]
    fk = res["puma560.forward (floor)"][0]
    print(f"{'call':28s} {'p50 [us]':>9s} {'p99 [us]':>9s} {'/matmul':>8s} {'/forward':>9s}")
    for k, (p50, p99) in res.items():
        print(f"{k:28s} {p50:9.2f} {p99:9.2f} {p50 / mm:8.1f} {p50 / fk:9.1f}")
    p50 = res["ik.nearest"][0]
    print(f"target: ik.nearest p50 <= 20 us: {'met' if p50 <= 20.0 else 'NOT met'} ({p50:.1f} us)")


if __name__ == "__main__":
    main()
