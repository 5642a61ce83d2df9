"""The garbage collector in slack time against the bare-loop floor:
``python -m deploy.bench.bench_gc [--seconds S] [--churn N] [--keep K] [--json FILE]``.

Two 1 kHz loops, each in a child process of its own, one after the other in the same run:

- **floor**: the bare loop of :mod:`deploy.run.floors` (run_wall's timing code, an empty body, the
  collector frozen and off);
- **node**: a :class:`~common.node.Node` run by :func:`~common.node.run_wall` as the plant, arm and base are
  (``gc_in_slack``: the start-up heap frozen, :class:`~common.node.SlackCollector` collecting every
  generation in slack), with one 1 kHz task that encodes a JointState as the plant does, leaves ``N`` reference
  cycles behind (garbage only the cyclic collector frees) and keeps the last ``K`` objects it made alive (a
  history, as the nodes' deques: survivors that reach generations 1 and 2). With the defaults (N = 20,
  K = 2000) generation 0 is due about every 35 ticks, 1 every 0.35 s, 2 every 4 s.

Printed: the lateness of both loops (p50, p99, p99.9, max) and the node's ratio to the floor; per generation the
collections, their times (p50, p99, max), how many ended after the next deadline (``late``: a tick they delayed)
and the checks at which a due generation did not fit (``deferred``). Figures of a shared VM, never assertions.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
from collections import deque

import numpy as np

from common.bus import InMemoryBus
from common.clock import WallClock
from common.messages import JointState, encode
from common.node import Node, run_wall
from common.stats import TaskStats
from deploy.run.floors import WARMUP_S, run_loop


class _Cycle:
    __slots__ = ("me",)

    def __init__(self) -> None:
        self.me = self


class Churn(Node):
    """One 1 kHz task: a JointState encoded, ``churn`` reference cycles left behind, the last ``keep`` kept."""

    name = "churn"

    def __init__(self, clock: WallClock, churn: int, keep: int) -> None:
        super().__init__(clock, InMemoryBus(clock).view("churn"))
        self.churn = churn
        self.kept: deque = deque(maxlen=max(keep, 1))
        self.q = np.linspace(-1.0, 1.0, 6)
        self.task = self.every(1000.0, self.tick, name="tick")
        self.t_rec: float | None = None  #: [s] the end of the warm-up: statistics start afresh there

    def tick(self) -> None:
        now = self.clock.now()
        if self.t_rec is None:
            self.t_rec = now + WARMUP_S
        elif now >= self.t_rec > 0:  # as the floor: the warm-up not recorded (the collections are, all of them)
            self.task.stats = TaskStats("tick", self.task.period)
            self.t_rec = -1.0
        encode(JointState(self.q.copy(), self.q.copy()))
        for _ in range(self.churn):
            _Cycle()
        self.kept.append([self.q[0]])


def role_node(seconds: float, churn: int, keep: int) -> dict:
    clock = WallClock()
    node = Churn(clock, churn, keep)
    run_wall(node, clock, threading.Event(), gc_in_slack=True, duration=WARMUP_S + seconds)
    col = node.collector
    assert col is not None
    gens = {g: {"runs": col.runs[g], "late": col.late[g], "deferred": col.deferred[g], **col.hist[g].summary()}
            for g in range(3)}
    return {"node": node.task.stats.to_dict(), "gc": gens, "churn": churn, "keep": keep}


def run_node(seconds: float, churn: int, keep: int) -> dict:
    p = subprocess.run([sys.executable, "-m", "deploy.bench.bench_gc", "--role", "node", "--seconds", str(seconds),
                        "--churn", str(churn), "--keep", str(keep)], capture_output=True, text=True,
                       timeout=seconds + 60)
    if p.returncode != 0:
        raise RuntimeError(f"node child exited {p.returncode}: {p.stderr.strip()[-400:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _us(x: float) -> str:
    return f"{1e6 * x:8.0f}"


def report(floor: dict, node: dict) -> str:
    f, n = floor["task"], node["node"]
    keys = ("late_p50", "late_p99", "late_p999", "late_max")
    lines = [f"{'lateness [us]':24s}{'p50':>8s}{'p99':>8s}{'p99.9':>8s}{'max':>8s}{'ticks':>8s}",
             f"{'floor (bare loop)':24s}" + "".join(_us(f[k]) for k in keys) + f"{f['n']:8d}",
             f"{'node (gc in slack)':24s}" + "".join(_us(n[k]) for k in keys) + f"{n['n']:8d}",
             f"{'node / floor':24s}" + "".join(f"{n[k] / f[k]:7.2f}x" if f[k] > 0 else f"{'-':>8s}" for k in keys),
             "",
             f"{'collections':24s}{'n':>8s}{'p50 us':>8s}{'p99 us':>8s}{'max us':>8s}{'late':>8s}{'deferred':>9s}"]
    for g, c in node["gc"].items():
        lines.append(f"{'generation ' + str(g):24s}{c['runs']:8d}" + "".join(_us(c[k]) for k in ("p50", "p99", "max"))
                     + f"{c['late']:8d}{c['deferred']:9d}")
    lines.append(f"(churn {node['churn']} cycles per tick, {node['keep']} objects kept; floor and node one after "
                 "the other in this run)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_gc", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="recorded seconds of each loop (default 20)")
    ap.add_argument("--churn", type=int, default=20, help="reference cycles left behind per tick (default 20)")
    ap.add_argument("--keep", type=int, default=2000, help="objects kept alive, the last made (default 2000)")
    ap.add_argument("--json", default=None, help="also write both results to this file")
    ap.add_argument("--role", choices=("node",), default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == "node":
        print(json.dumps(role_node(args.seconds, args.churn, args.keep)), flush=True)
        return 0
    floor = run_loop(args.seconds)
    node = run_node(args.seconds, args.churn, args.keep)
    print(report(floor, node))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"floor": floor, "node": node}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
