"""``python -m deploy.soak [--two-host] [--duration S] ...``: the soak of ``remanip soak`` (:mod:`deploy.soak.runner`),
with the profile as an option: ``--two-host`` soaks the two-host profile on loopback, the arm-plant loop through
router_rt, against the same bare floors (a 1 kHz loop, a direct zenoh ping-pong) measured in the same run, so the
loop latency's ratio to the ping-pong says what the routers cost (docs/reliability.md, issue 20). Prints the
soak's table; exit 0 passed, 1 a check failed, 3 not checked (as ``remanip soak``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from deploy.soak.analysis import table
from deploy.soak.runner import SoakOptions, soak


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--two-host", action="store_true", help="the two-host profile (a router per host)")
    ap.add_argument("--duration", type=float, default=60.0, help="[s] of the system once every node is alive")
    ap.add_argument("--scenario", default="loop", help="shipped scenario name or TOML file (default loop)")
    ap.add_argument("--no-rt", dest="rt", action="store_false", help="no SCHED_FIFO / mlockall")
    ap.add_argument("--lowlatency", action="store_true", help="Zenoh low-latency transport (system and ping-pong)")
    ap.add_argument("--floor-seconds", type=float, default=None, help="[s] of each floor, before and after")
    ap.add_argument("--warmup", type=float, default=5.0, help="[s] after start left out of the statistics")
    ap.add_argument("--json", type=Path, default=None, help="write the whole report here")
    a = ap.parse_args(argv)
    rep = soak(SoakOptions(scenario=a.scenario, duration=a.duration, rt=a.rt, lowlatency=a.lowlatency,
                           two_host=a.two_host, floor_s=a.floor_seconds, warmup_s=a.warmup))
    print(table(rep))
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rep, indent=1, default=str))
    return {True: 0, False: 1, None: 3}[rep["passed"]]


if __name__ == "__main__":
    sys.exit(main())
