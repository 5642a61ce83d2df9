"""Late joiner: does a plain Zenoh session that joins a running ``remanip run`` get every topic at full rate?

``python -m deploy.bench.bench_join [--trials N] [--joins K] [--no-rt | --two-host | --secure DIR] ...``

Each trial starts the system the way ``remanip run`` does (the launcher, ``deploy/run/``; scenario ``loop``,
random ports and robot name), waits until every node is alive plus ``--join-after`` seconds, then ``--joins``
times in a row opens a fresh outside session with nothing of remanip in it (``zenoh`` + ``msgpack``, as
docs/messages.md "Joining from outside" shows), subscribes to ``remanip/<robot>/**``, and counts each topic:

- ``first``: [s] from the subscriber's declaration to the topic's first message (must be <= ``SETTLE_S``);
- then over a window of ``--window`` seconds starting ``SETTLE_S`` after the declaration: ``got`` messages,
  ``sent`` = seq span (last - first + 1) of what arrived, per sender; ``deliv`` = got / sent: the fraction
  of what the sender published in the window that this joiner received (seq gaps are losses);
- ``rate``: [Hz] the sender's own rate in the window, seq span over stamp span (sender clock);
  a topic is at full rate when ``deliv >= 1 - TOL`` and ``rate`` is within ``TOL`` of nominal.

Why seq and stamps rather than wall counts: the VM stalls 5-40 ms at random, and a 1 kHz stream delayed
by a stall arrives in a burst; counted over a wall window its rate moves by several % for no loss at all.
Seq gaps count losses exactly, and the sender's stamps give its rate without the receiver's jitter.

Joiner profiles: mesh: a peer listening on nothing, connecting to the four mesh ports (the docs' example,
with the mesh's transport settings, :data:`common.zenoh_config.JOINER`); ``--joiner-default`` uses Zenoh's
default transport instead (the example as it stood before, for the comparison in docs/reliability.md);
two-host: a client of the linux host's router (``deploy/run/zenoh/two_host/node.json5``); secured: a client
with the launcher's certificate (``DIR/launcher.json5``). Prints one table row per join and a summary line.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import zenoh

from common.zenoh_config import JOINER, LOOPBACK, free_port, tcp
from deploy.run.topology import CLI

SETTLE_S = 2.0  #: [s] a joiner must get every topic within this long of its subscription
TOL = 0.02  #: [-] full rate: at least 98 % delivered, the sender within 2 % of nominal
SCENARIO = "loop"
ZENOH_DIR = Path(__file__).resolve().parent.parent / "run" / "zenoh"


def nominal_rates(scenario: str = SCENARIO, telemetry: bool = False) -> dict[str, float]:
    """[Hz] every topic a run publishes, by topic (docs/messages.md's table, from the scenario's rates)."""
    from deploy.scenarios import resolve

    r = resolve(scenario).params.rates
    out = {"plant/joint_state": r.plant_hz, "arm/joint_torque": r.plant_hz, "plant/odom": r.odom_hz,
           "plant/scan": r.scan_hz, "arm/gripper_ref": r.cart_hz, "base/cmd_vel": r.base_hz,
           "plant/truth": r.truth_hz}
    for node in ("plant", "arm", "base", *(["telemetry"] if telemetry else [])):
        out[f"{node}/health"] = r.health_hz
    return out


@dataclass
class Stream:
    """What one joiner saw of one (topic, sender) stream."""

    first_t: float | None = None  #: [s] after the declaration
    got: int = 0  #: messages received in the window
    seq: list[int] = field(default_factory=list)  #: [first, last] seq in the window
    stamp: list[float] = field(default_factory=list)  #: [first, last] sender stamp in the window


@dataclass
class TopicResult:
    topic: str
    nominal: float
    first: float | None
    got: int
    sent: int
    rate: float | None

    @property
    def deliv(self) -> float:
        return self.got / self.sent if self.sent else 0.0

    @property
    def fault(self) -> str:
        """"" at full rate; else what is wrong: ``never`` (nothing arrived), ``late`` (first after SETTLE_S),
        ``lost`` (under 98 % delivered: the join's fault) or ``sender`` (the sender itself off its nominal
        rate in the window: a starved or stalled node, not the join)."""
        if self.first is None:
            return "never"
        if self.first > SETTLE_S:
            return "late"
        if self.sent == 0 or self.deliv < 1 - TOL:
            return "lost"
        if self.rate is None or abs(self.rate / self.nominal - 1) > TOL:
            return "sender"
        return ""

    @property
    def ok(self) -> bool:
        return not self.fault


def joiner_config(kind: str, port: int, secure_dir: Path | None = None, default_transport: bool = False,
                  ) -> zenoh.Config:
    """The outside session's configuration for a run of ``kind`` (mesh, two-host, secure) at ``port``."""
    if kind == "mesh":
        cfg = zenoh.Config()
        keys = {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": [],
                "connect/endpoints": [tcp(LOOPBACK, port + k) for k in range(4)],
                **({} if default_transport else JOINER)}
    elif kind == "two-host":
        cfg = zenoh.Config.from_file(str(ZENOH_DIR / "two_host" / "node.json5"))
        keys = {"connect/endpoints": [tcp(LOOPBACK, port + 2)]}
    elif kind == "secure":
        assert secure_dir is not None
        cfg = zenoh.Config.from_file(str(secure_dir / "launcher.json5"))
        keys = {}
    else:
        raise ValueError(f"kind must be mesh, two-host or secure, got {kind!r}")
    for k, v in keys.items():
        cfg.insert_json5(k, json.dumps(v))
    return cfg


def measure_join(cfg: zenoh.Config, robot: str, nominal: dict[str, float], window: float) -> list[TopicResult]:
    """Join with ``cfg``, subscribe to ``remanip/<robot>/**``, count each topic (module docstring)."""
    streams: dict[tuple[str, str], Stream] = {}
    lock = threading.Lock()
    prefix = f"remanip/{robot}/"
    t_win = [float("inf"), float("inf")]

    def on_sample(sample: zenoh.Sample) -> None:
        t = time.monotonic()
        msg = msgpack.unpackb(sample.payload.to_bytes())
        topic = str(sample.key_expr)[len(prefix):]
        with lock:
            s = streams.setdefault((topic, str(msg.get("sender"))), Stream())
            if s.first_t is None:
                s.first_t = t - t0
            if t_win[0] <= t < t_win[1]:
                s.got += 1
                if s.seq:
                    s.seq[1], s.stamp[1] = msg["seq"], msg["stamp"]
                else:
                    s.seq, s.stamp = [msg["seq"]] * 2, [msg["stamp"]] * 2

    with zenoh.open(cfg) as session:
        t0 = time.monotonic()
        sub = session.declare_subscriber(f"{prefix}**", on_sample)
        t_win[:] = [t0 + SETTLE_S, t0 + SETTLE_S + window]
        time.sleep(SETTLE_S + window + 0.05)
        sub.undeclare()
    out = []
    for topic, hz in nominal.items():
        ss = [s for (tp, _), s in streams.items() if tp == topic]
        firsts = [s.first_t for s in ss if s.first_t is not None]
        got = sum(s.got for s in ss)
        sent = sum(s.seq[-1] - s.seq[0] + 1 for s in ss if s.seq)
        spans = [(s.seq[-1] - s.seq[0], s.stamp[-1] - s.stamp[0]) for s in ss if s.seq and s.stamp[-1] > s.stamp[0]]
        rate = sum(n for n, _ in spans) / sum(d for _, d in spans) if spans else None
        out.append(TopicResult(topic, hz, min(firsts) if firsts else None, got, sent, rate))
    return out


class Run:
    """``remanip run`` as a child process (own process group), until :meth:`close`."""

    def __init__(self, kind: str, rt: bool, telemetry: bool, workdir: Path) -> None:
        self.kind, self.workdir = kind, workdir
        self.robot = f"join{os.getpid()}x{free_port() % 1000}"
        self.port = free_port(span=4)
        self.secure_dir = workdir / "certs" if kind == "secure" else None
        argv = [*CLI, "run", "--scenario", SCENARIO, "--port", str(self.port), "--robot", self.robot,
                "--duration", "3600", "--status-every", "30", *([] if rt else ["--no-rt"])]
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

    def wait_alive(self, timeout: float = 120.0) -> float:
        """Wait for the launcher's "all alive after" line; returns the seconds it reports."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = re.search(r"all alive after ([0-9.]+) s", self.log.read_text(errors="replace"))
            if m:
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
    return f"{r.topic} {r.fault}: {r.got}/{r.sent} ({100 * r.deliv:.1f} %), sender {rate} Hz, first {first}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_join", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5, help="systems started one after the other (default 5)")
    ap.add_argument("--joins", type=int, default=1, help="outside joins per system, one after the other (default 1)")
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
    a = ap.parse_args(argv)
    kind = "two-host" if a.two_host else "secure" if a.secure else "mesh"
    nominal = nominal_rates(telemetry=a.telemetry)
    print(f"late join, {kind}, {'--rt' if a.rt else '--no-rt'}, {a.trials} x {a.joins} joins, window {a.window:g} s"
          f"; uptime: {os.popen('uptime').read().strip()}", flush=True)
    rows: list[list[TopicResult]] = []
    for trial in range(1, a.trials + 1):
        workdir = Path(tempfile.mkdtemp(prefix="remanip-join-"))
        with Run(kind, a.rt, a.telemetry, workdir) as run:
            alive = run.wait_alive()
            time.sleep(a.join_after)
            for j in range(1, a.joins + 1):
                cfg = joiner_config(kind, run.port, run.secure_dir, a.joiner_default)
                res = measure_join(cfg, run.robot, nominal, a.window)
                rows.append(res)
                fails = [r for r in res if not r.ok]
                jsr = next(r for r in res if r.topic == "plant/joint_state")
                print(f"trial {trial:2d} join {j}: {'OK  ' if not fails else 'FAIL'} (alive after {alive:.1f} s) "
                      f"joint_state {jsr.got}/{jsr.sent}; "
                      + ("; ".join(_fmt(r) for r in fails) if fails else "every topic at full rate"), flush=True)
        if run.proc.returncode not in (0, -signal.SIGTERM):
            print(f"  remanip run exited {run.proc.returncode}; log kept in {workdir}")
        else:
            shutil.rmtree(workdir, ignore_errors=True)
    print(f"\n{'topic':20s} {'nominal':>8s} {'min deliv':>10s} {'sender min..max [Hz]':>22s} {'max first':>10s}")
    for k, topic in enumerate(nominal):
        col = [row[k] for row in rows]
        rates = [r.rate for r in col if r.rate is not None]
        firsts = [r.first for r in col if r.first is not None]
        span = f"{min(rates):.1f}..{max(rates):.1f}" if rates else "-"
        first = f"{max(firsts):.2f} s" if len(firsts) == len(col) else "never"
        print(f"{topic:20s} {nominal[topic]:8g} {100 * min(r.deliv for r in col):9.1f}% {span:>22s} {first:>10s}")
    ok = sum(all(r.ok for r in row) for row in rows)
    join_bad = sum(any(r.fault in ("never", "late", "lost") for r in row) for row in rows)
    print(f"{kind} {'--rt' if a.rt else '--no-rt'}: {ok}/{len(rows)} joins saw every topic at full rate; "
          f"{join_bad} with a join fault (never/late/lost), {len(rows) - ok - join_bad} with only a sender off its "
          f"rate; uptime: {os.popen('uptime').read().strip()}")
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
