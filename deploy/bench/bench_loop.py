"""The floors of the distributed run on their own: ``python -m deploy.bench.bench_loop [--seconds S] [--rt]
[--lowlatency] [--json FILE]``: the bare 1 kHz loop and the zenoh ping-pong of :mod:`deploy.run.floors` (the soak
runs the same on each side of its run), printed as a table."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from common.clock import WallClock
from common.stats import EDGES
from deploy.run.floors import RATE_HZ, run_loop, run_pingpong


def _fmt_us(x: float) -> str:
    return f"{1e6 * x:9.1f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="recorded seconds of each floor")
    ap.add_argument("--lowlatency", action="store_true", help="zenoh low-latency transport for the ping-pong")
    ap.add_argument("--spin-s", type=float, default=None, help="WallClock.spin_s [s] (default: the product's)")
    ap.add_argument("--rt", action="store_true", help="SCHED_FIFO and mlockall in the floor processes (as --rt)")
    ap.add_argument("--json", type=Path, default=None, help="write both results here")
    ap.add_argument("--zenoh-json", default="", help="zenoh config overrides for the ping-pong, a JSON map")
    a = ap.parse_args(argv)
    spin = WallClock().spin_s if a.spin_s is None else a.spin_s
    overrides = json.loads(a.zenoh_json) if a.zenoh_json else None
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"floors, {a.seconds:g} s each at {RATE_HZ:g} Hz (load average {load})")
    loop = run_loop(a.seconds, spin, a.rt)
    pp = run_pingpong(a.seconds, a.lowlatency, spin_s=spin, rt=a.rt, overrides=overrides)
    lt, lc, rt = loop["task"], loop["task_catch_up"], pp["rtt"]
    print(f"  {'':34s} {'p50':>9s} {'p99':>9s} {'p99.9':>9s} {'max':>9s}  [us]")
    print(f"  {'bare 1 kHz loop: lateness':34s}{_fmt_us(lt['late_p50'])}{_fmt_us(lt['late_p99'])}"
          f"{_fmt_us(lt['late_p999'])}{_fmt_us(lt['late_max'])}   overruns {lt['overruns']}/{lt['n']}")
    print(f"  {'  the same, catch-up view':34s}{_fmt_us(lc['late_p50'])}{_fmt_us(lc['late_p99'])}"
          f"{_fmt_us(lc['late_p999'])}{_fmt_us(lc['late_max'])}   ticks {lc['n']}")
    print(f"  {'zenoh ping-pong: round trip':34s}{_fmt_us(rt['p50'])}{_fmt_us(rt['p99'])}{_fmt_us(rt['p999'])}"
          f"{_fmt_us(rt['max'])}   answered {pp['answered']}/{pp['sent']}, {pp['payload_bytes']} B payload"
          f"{', lowlatency' if a.lowlatency else ''}")
    print(f"  (histogram bins are {10 ** 0.1:.2f}x wide: a percentile is the upper edge of its bin, {len(EDGES)} "
          "bins from 1 us to 10 s)")
    if a.json:
        a.json.write_text(json.dumps({"loop": loop, "pingpong": pp}, indent=2))


if __name__ == "__main__":
    main()
