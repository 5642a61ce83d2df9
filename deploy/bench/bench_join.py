"""Late joiner: does a plain Zenoh session that joins a running ``remanip run`` get every topic at full rate?

``python -m deploy.bench.bench_join [--trials N] [--joins K] [--no-rt] [--two-host | --secure] ...``

Each trial starts the system the way ``remanip run`` does (the launcher, ``deploy/run/``; scenario ``loop``,
random ports and robot name; ``--secure``: certificates made in a temporary directory), waits until the
launcher reports every node alive plus ``--join-after`` seconds, then runs the outside joiner process
(:mod:`deploy.bench.joiner`: plain ``zenoh`` + ``msgpack`` as docs/messages.md "Joining from outside" shows,
subscribing to ``remanip/<robot>/**``) for ``--joins`` joins, one every ``--stagger`` seconds, and stops the
system. Each join counts every topic by seq and by the sender's stamps (:mod:`deploy.bench.joiner` says how
and why); a topic is at full rate when its first message came within 2 s of the subscription, at least 98 %
of what its sender published in the window arrived, and the sender published at least 98 % of its nominal
count in the window (less one for a slow topic).
A fault is named: ``never`` / ``late`` / ``lost`` / ``stalled`` are the join's, ``sender`` is a node off its own rate (a
starved machine), which the summary counts apart. Prints one row per join, a per-topic table (lowest
delivery, sender rate range, latest first message) and a summary line with ``uptime`` before and after.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.zenoh_config import free_port
from deploy.bench.joiner import JOIN_FAULTS, PRIORITY, SCENARIO, TopicResult, nominal_rates, run_joiners
from deploy.run.topology import CLI, SPAN


class Run:
    """``remanip run`` as a child process (own process group), until :meth:`close`."""

    def __init__(self, kind: str, rt: bool, telemetry: bool, workdir: Path, lowlatency: bool = False) -> None:
        self.kind, self.workdir = kind, workdir
        self.robot = f"join{os.getpid()}x{free_port() % 1000}"
        self.port = free_port(span=SPAN["mesh"])
        self.secure_dir = workdir / "certs" if kind == "secure" else None
        argv = [*CLI, "run", "--scenario", SCENARIO, "--port", str(self.port), "--robot", self.robot,
                "--duration", "3600", "--status-every", "1", "--startup-timeout", "150", *([] if rt else ["--no-rt"]),
                *(["--lowlatency"] if lowlatency else [])]
        if kind == "two-host":
            argv.append("--two-host")
        elif kind == "secure":
            argv += ["--secure", str(self.secure_dir)]
        if telemetry:
            argv += ["--record", str(workdir / "rec")]
        self.log = workdir / "run.log"
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                         start_new_session=True)

    def wait_alive(self, timeout: float = 200.0) -> float:
        """Wait for the launcher's "all alive after" line, then for its first status line with ground truth (the
        plant's loop running: on a machine at load 50 it started seconds after the tokens); returns the seconds
        the launcher reports for "all alive"."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            text = self.log.read_text(errors="replace")
            m = re.search(r"all alive after ([0-9.]+) s", text)
            if m and re.search(r"^t +[0-9.]+ s", text[m.end():], re.MULTILINE):
                return float(m.group(1))
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise RuntimeError(f"remanip run did not come alive: {self.log.read_text(errors='replace')[-2000:]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _fmt(r: TopicResult) -> str:
    first = "never" if r.first is None else f"{r.first:.2f} s"
    rate = "-" if r.rate is None else f"{r.rate:.1f}"
    others = "".join(f", {n} missed {m} of {m + k}" for n, (m, k) in r.receivers.items())
    holes = "" if not r.holes else (f", missing seq {' '.join(f'{a}-{b}' if b > a else str(a) for a, b in r.holes)}"
                                    f" ({r.strays} of them arrived outside the window)")
    errors = f", {r.errors} callback errors (first: {r.error})" if r.errors else ""
    return (f"{r.topic} {r.fault}: {r.got}/{r.sent} ({100 * r.deliv:.1f} %), sender {rate} Hz, first {first}, "
            f"longest gap {r.gap:.2f} s (joiner's clock {r.rx_gap:.2f} s){others}{holes}{errors}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_join", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5, help="systems started one after the other (default 5)")
    ap.add_argument("--joins", type=int, default=1, help="outside joins per system (default 1)")
    ap.add_argument("--stagger", type=float, default=0.0, help="[s] between the starts of two joins (default 0)")
    ap.add_argument("--priority", type=int, default=PRIORITY,
                    help=f"joiner's SCHED_FIFO priority, 0: none (default {PRIORITY})")
    ap.add_argument("--window", type=float, default=5.0, help="[s] counting window after the 2 s settle (default 5)")
    ap.add_argument("--join-after", type=float, default=2.0,
                    help="[s] after the launcher reports every node alive, before the first join (default 2)")
    ap.add_argument("--no-rt", dest="rt", action="store_false", help="run the system with --no-rt")
    prof = ap.add_mutually_exclusive_group()
    prof.add_argument("--two-host", action="store_true", help="the two-host profile (a router per host)")
    prof.add_argument("--secure", action="store_true", help="the secured profile (certificates in a temp dir)")
    ap.add_argument("--telemetry", action="store_true", help="also run the telemetry bridge (--record to a temp dir)")
    ap.add_argument("--joiner-default", action="store_true",
                    help="mesh: join with Zenoh's default transport instead of the mesh's (for comparison)")
    ap.add_argument("--client", action="store_true", help="mesh: the joiner in client mode instead of a peer")
    ap.add_argument("--lowlatency", action="store_true", help="run the system (and join) with --lowlatency")
    ap.add_argument("--process-per-join", action="store_true",
                    help="one joiner process per join instead of every join's session in one process")
    a = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # stop the system (with's exit) when terminated
    kind = "two-host" if a.two_host else "secure" if a.secure else "mesh"
    nominal = nominal_rates(telemetry=a.telemetry)
    print(f"late join, {kind}, {'--rt' if a.rt else '--no-rt'}, {a.trials} x {a.joins} joins, window {a.window:g} s"
          f"{', a process per join' if a.process_per_join else ''}"
          f"; uptime: {os.popen('uptime').read().strip()}", flush=True)
    rows: list[list[TopicResult]] = []
    not_started = 0
    for trial in range(1, a.trials + 1):
        workdir = Path(tempfile.mkdtemp(prefix="remanip-join-"))
        with Run(kind, a.rt, a.telemetry, workdir, a.lowlatency) as run:
            try:
                alive = run.wait_alive()
            except RuntimeError as e:
                not_started += 1
                print(f"trial {trial:2d}: skipped, the system did not come alive ({str(e).splitlines()[-1]}); "
                      f"log kept in {workdir}", flush=True)
                continue
            time.sleep(a.join_after)
            joins = run_joiners(kind, run.port, run.robot, run.secure_dir, a.joins, a.stagger, a.window, a.priority,
                                a.joiner_default, a.telemetry, a.client, a.lowlatency, a.process_per_join)
        for j, res in enumerate(joins, 1):
            rows.append(res)
            fails = [r for r in res if not r.ok]
            jsr = next(r for r in res if r.topic == "plant/joint_state")
            errs = sum(r.errors for r in res)
            shm = ", ".join(f"{r.topic} {r.shm}" for r in res if r.shm)
            print(f"trial {trial:2d} join {j}: {'OK  ' if not fails else 'FAIL'} (alive after {alive:.1f} s) "
                  f"joint_state {jsr.got}/{jsr.sent}, longest arrival gap {jsr.rx_gap:.3f} s"
                  f"{f', {errs} callback errors' if errs else ''}, in shared memory: {shm or 'none'}; "
                  + ("; ".join(_fmt(r) for r in fails) if fails else "every topic at full rate"), flush=True)
        if run.proc.returncode not in (0, -signal.SIGTERM):
            print(f"  remanip run exited {run.proc.returncode}; log kept in {workdir}")
        else:
            shutil.rmtree(workdir, ignore_errors=True)
    if not rows:
        print(f"no join measured: {not_started} trial(s) skipped (system not alive)")
        return 1
    print(f"\n{'topic':20s} {'nominal':>8s} {'min deliv':>10s} {'min sent/nominal':>17s} "
          f"{'stamp rate min..max [Hz]':>25s} {'max first':>10s}  the system's receivers: missed of all, every window")
    for k, topic in enumerate(nominal):
        col = [row[k] for row in rows]
        rates = [r.rate for r in col if r.rate is not None]
        firsts = [r.first for r in col if r.first is not None]
        span = f"{min(rates):.1f}..{max(rates):.1f}" if rates else "-"
        first = f"{max(firsts):.2f} s" if len(firsts) == len(col) else "never"
        sent = min(r.sent / (r.nominal * r.window) for r in col)
        recv: dict[str, list[int]] = {}
        for r in col:
            for n, (m, k) in r.receivers.items():
                recv.setdefault(n, [0, 0])
                recv[n] = [recv[n][0] + m, recv[n][1] + m + k]
        print(f"{topic:20s} {nominal[topic]:8g} {100 * min(r.deliv for r in col):9.1f}% {100 * sent:16.1f}% "
              f"{span:>25s} {first:>10s}  " + (", ".join(f"{n} {m}/{k}" for n, (m, k) in recv.items()) or "-"))
    ok = sum(all(r.ok for r in row) for row in rows)
    join_bad = sum(any(r.fault in JOIN_FAULTS for r in row) for row in rows)
    print(f"{kind} {'--rt' if a.rt else '--no-rt'}: {ok}/{len(rows)} joins saw every topic at full rate; "
          f"{join_bad} with a join fault ({'/'.join(JOIN_FAULTS)}), {len(rows) - ok - join_bad} with only a sender "
          f"off its rate; {not_started} trial(s) skipped (system not alive); "
          f"uptime: {os.popen('uptime').read().strip()}")
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
