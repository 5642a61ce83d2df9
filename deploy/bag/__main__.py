"""``python -m deploy.bag``: the bus recorder process of ``remanip run --record`` (deploy.bag.record.ZenohRecorder
in a process shell of deploy.run.process: signals, the parent's death, the ready token the nodes wait for)."""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

from deploy.bag.record import DRAIN_S, BagWriter, ZenohRecorder

#: [s] longest the recorder waits for the subscriber's undeclare, then for the bus's close, on its way out
CLOSE_S = 3.0


def _bounded(fn, seconds: float) -> bool:
    """Run ``fn()`` in a daemon thread; whether it returned within ``seconds`` (a Zenoh close that hangs must not
    keep the recording from being finished, nor the process from exiting)."""
    t = threading.Thread(target=fn, daemon=True)
    t.start()
    t.join(seconds)
    return not t.is_alive()


def main(argv: list[str] | None = None) -> int:
    """The recorder process of ``remanip run --record`` (started by the launcher; SIGTERM stops it)."""
    ap = argparse.ArgumentParser(prog="python -m deploy.bag",
                                 description="Record every message on remanip/<robot>/** to an MCAP file until "
                                             "SIGINT / SIGTERM (remanip run --record starts it).")
    ap.add_argument("--out", required=True, type=Path, help="the MCAP file to write")
    ap.add_argument("--scenario", required=True, help="the run's scenario (name or file), kept in the file")
    ap.add_argument("--seed", type=int, default=None, help="the run's noise seed (default: the scenario's)")
    ap.add_argument("--robot", default="xr4000", help="robot name in remanip/<robot>/... (default xr4000)")
    ap.add_argument("--port", type=int, default=7447, help="first port of the loopback mesh (default 7447)")
    ap.add_argument("--zenoh", default=None, help="Zenoh JSON5 profile instead of the mesh")
    ap.add_argument("--listen", action="append", default=None, help="Zenoh endpoint to listen on (repeatable)")
    ap.add_argument("--connect", action="append", default=None, help="Zenoh endpoint (repeatable; with --zenoh)")
    ap.add_argument("--lowlatency", action="store_true", help="the run's low-latency transport")
    ap.add_argument("--parent-pid", type=int, default=None, help="exit when this process dies")
    a = ap.parse_args(argv)
    import dataclasses

    from common.clock import WallClock
    from deploy.run.process import BusOptions, ReadyBarrier, Stopper, die_with_parent, say
    from deploy.scenarios import resolve
    from deploy.telemetry.recording import scenario_to_dict

    name = "recorder"
    stopper = Stopper(name).install()
    if a.parent_pid is not None:
        die_with_parent(a.parent_pid)
    sc = resolve(a.scenario)
    if a.seed is not None:
        sc = dataclasses.replace(sc, seed=a.seed)
    bus = BusOptions(robot=a.robot, profile=a.zenoh, port=a.port, listen=tuple(a.listen) if a.listen else None,
                     connect=tuple(a.connect) if a.connect else None, lowlatency=a.lowlatency).open(WallClock(), name)
    writer = BagWriter(a.out, a.robot, "run", "monotonic", scenario_to_dict(sc))
    rec = ZenohRecorder(bus.session, writer)
    barrier = ReadyBarrier(bus, a.robot, name)
    say(name, f"recording remanip/{a.robot}/** to {a.out} (pid {os.getpid()})")
    try:
        while not stopper.event.is_set():
            stopper.event.wait(DRAIN_S)
            rec.drain()
    finally:
        t_stop = time.monotonic()
        say(name, f"stopping ({stopper.signal or 'error'}): {rec.queued} messages queued, {writer.n} written")
        if not _bounded(rec.close, CLOSE_S):  # the subscriber: undeclared, what it queued written
            say(name, f"the subscriber's undeclare did not return within {CLOSE_S:g} s: closing the file without it")
            rec.drain()
        writer.close()  # the file is whole from here on, whatever the bus's close does
        t_file = time.monotonic()
        if not _bounded(lambda: (barrier.close(), bus.close()), CLOSE_S):
            say(name, f"the bus did not close within {CLOSE_S:g} s; {a.out} is complete: exiting now")
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)
    missed = sum(writer.missed.values())
    say(name, f"stopped by {stopper.signal}: {writer.n} messages, {missed} seq numbers missed "
        f"({', '.join(f'{t} {n}' for t, n in sorted(writer.missed.items())) or 'none'}); "
        f"{a.out.stat().st_size / 1e6:.1f} MB; file closed {t_file - t_stop:.2f} s after the signal, the bus "
        f"{time.monotonic() - t_file:.2f} s after that")
    return 0


if __name__ == "__main__":
    sys.exit(main())
