"""Floors of the distributed run (on their own: ``python -m deploy.bench.bench_loop [--seconds S] [--lowlatency]
[--json FILE]``).

What the platform itself gives, measured with the product's own parts, so the soak (:mod:`deploy.soak.runner`) can
report each figure of the system as a ratio to its floor (figures, never assertions: the VM is shared and noisy):

- **loop**: a bare 1 kHz periodic loop in its own process, with the timing code of
  :func:`common.node.run_wall`: absolute deadlines ``t_k = t_0 + k dt``, :meth:`WallClock.sleep_until`
  (sleep, then spin ``spin_s``), :class:`~common.stats.TaskStats` lateness and execution histograms, the
  cyclic garbage collector frozen and off. The body does nothing: its lateness is the floor of any 1 kHz
  task. Two views of one run: ``task``, deadlines missed after a stall skipped (run_wall without catch-up:
  a clock-triggered PID), and ``task_catch_up``, the missed deadlines counted too, each as late as it would
  have been run back to back at the end of the late tick (the plant's step runs with catch-up: one stall
  of L gives L / dt late ticks, not one; the body costs nothing, so this is what a catch-up loop would see).
- **pingpong**: two processes, each one zenoh-python session with the product's configuration
  (:func:`common.zenoh_config.zenoh_config`: the loopback-mesh peer profile, ``lowlatency`` as asked,
  express publishers). The pinger publishes a JointState-sized payload at 1 kHz on the same timing code;
  the ponger puts every sample straight back from its callback; the pinger records the round trip
  (publish -> echo received) in a :class:`~common.stats.Histogram`. That is the floor of the arm-plant
  loop latency (``plant/health`` ``loop_latency``: joint_state published -> the torque answering it
  received), which adds decoding, validation, the PID and encoding on both sides.

Each floor runs as child processes of this one (``python -m deploy.run.floors --role loop|ping|pong``), so the
parent never holds a zenoh session or competes for the GIL; results come back as one JSON line on the child's
stdout.
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np

from common.bus import new_incarnation
from common.clock import WallClock
from common.messages import JointState, encode
from common.stats import Histogram, TaskStats

RATE_HZ = 1000.0  #: [Hz] the rate of both floors (the arm-plant loop's)
WARMUP_S = 0.5  #: [s] first part of each floor not recorded (imports, first sends, links coming up)
PING_KEY, PONG_KEY = "remanip/bench/plant/joint_state", "remanip/bench/arm/joint_torque"
_HEAD = struct.Struct("<q")  #: ping number in front of the payload


def payload_size() -> int:
    """Bytes of one encoded JointState as the plant sends it (the ping-pong payload size)."""
    m = JointState(np.linspace(-1.0, 1.0, 6) + 0.123456789, np.linspace(-0.5, 0.5, 6) + 0.0123456789)
    m.seq, m.stamp, m.sender, m.inc = 123456, 12345.678901, "plant", new_incarnation()
    return len(encode(m))


def _hist_dict(h: Histogram) -> dict:
    d: dict = dict(h.summary())
    d["hist"] = list(h.counts)
    return d


def _periodic(seconds: float, body, clock: WallClock) -> tuple[TaskStats, TaskStats]:
    """run_wall's timing code around ``body()`` at RATE_HZ for ``seconds`` [s] after WARMUP_S; returns the stats
    (skipping missed deadlines) and the catch-up view of the same run (module docstring)."""
    period = 1.0 / RATE_HZ
    stats = TaskStats("loop", period)
    cu = TaskStats("loop_catch_up", period)
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        t = clock.now()
        t_rec, t_end = t + WARMUP_S, t + WARMUP_S + seconds
        while t <= t_end:
            if t - clock.now() > 0.002:
                gc.collect(0)
            clock.sleep_until(t)
            start = clock.now()
            body()
            end = clock.now()
            rec = t >= t_rec
            if rec:
                stats.record(start - t, end - start)
                cu.record(start - t, end - start)
            t += period
            if t < end:  # skip missed deadlines, as run_wall does for a task without catch_up
                missed = int((end - t) / period) + 1
                stats.skipped += missed
                if rec:
                    for j in range(missed):
                        cu.record(end - (t + j * period), 0.0)
                t += missed * period
    finally:
        gc.enable()
    return stats, cu


# ---------------------------------------------------------------- child roles

def role_loop(seconds: float, spin_s: float) -> dict:
    """The bare 1 kHz loop (in this process)."""
    st, cu = _periodic(seconds, lambda: None, WallClock(spin_s))
    return {"floor": "loop", "seconds": seconds, "spin_s": spin_s, "task": st.to_dict(), "task_catch_up": cu.to_dict()}


def _session(node: str, port: int, lowlatency: bool, overrides: dict | None = None):
    import zenoh

    from common.zenoh_config import mesh_endpoints, zenoh_config

    listen, connect = mesh_endpoints(node, nodes=("plant", "arm"), port=port)
    return zenoh.open(zenoh_config(None, listen, connect, overrides, lowlatency=lowlatency))


def role_ping(seconds: float, port: int, lowlatency: bool, spin_s: float, overrides: dict | None = None) -> dict:
    """The pinger: JointState-sized puts at 1 kHz, round trips of the echoes."""
    clock = WallClock(spin_s)
    ring = 1024
    sent_t = [0.0] * ring
    sent_k = [-1] * ring
    rtt = Histogram()
    got = [0]
    lock = threading.Lock()
    recording = [False]

    def on_pong(sample) -> None:
        now = clock.now()
        (k,) = _HEAD.unpack_from(sample.payload.to_bytes())
        i = k & (ring - 1)
        with lock:
            got[0] += 1
            if recording[0] and sent_k[i] == k:
                sent_k[i] = -1
                rtt.add(now - sent_t[i])

    session = _session("plant", port, lowlatency, overrides)
    try:
        pub = session.declare_publisher(PING_KEY, express=True)
        sub = session.declare_subscriber(PONG_KEY, on_pong)
        pad = bytes(max(0, payload_size() - _HEAD.size))
        deadline = time.monotonic() + 30.0
        k = 0
        while not got[0] and time.monotonic() < deadline:  # until the ponger answers
            k += 1
            pub.put(_HEAD.pack(k) + pad)
            time.sleep(0.01)
        if not got[0]:
            raise SystemExit("ping: no answer from the ponger within 30 s")
        recording[0] = True
        n = [k]

        def body() -> None:
            n[0] += 1
            j = n[0]
            i = j & (ring - 1)
            sent_t[i] = clock.now()
            sent_k[i] = j
            pub.put(_HEAD.pack(j) + pad)

        st, _ = _periodic(seconds, body, clock)
        time.sleep(0.05)  # the last echoes
        with lock:
            recording[0] = False
        sub.undeclare()
        pub.undeclare()
    finally:
        session.close()
    sent = n[0] - k
    return {"floor": "pingpong", "seconds": seconds, "lowlatency": lowlatency, "payload_bytes": payload_size(),
            "sent": sent, "answered": rtt.n, "rtt": _hist_dict(rtt), "task": st.to_dict()}


def role_pong(port: int, lowlatency: bool, max_s: float, overrides: dict | None = None) -> dict:
    """The ponger: every ping straight back from the callback, until SIGTERM (or ``max_s`` [s])."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = _session("arm", port, lowlatency, overrides)
    n = [0]
    try:
        pub = session.declare_publisher(PONG_KEY, express=True)

        def on_ping(sample) -> None:
            n[0] += 1
            pub.put(sample.payload.to_bytes())

        sub = session.declare_subscriber(PING_KEY, on_ping)
        stop.wait(max_s)
        sub.undeclare()
        pub.undeclare()
    finally:
        session.close()
    return {"floor": "pong", "echoed": n[0]}


# ---------------------------------------------------------------- parent side

def _child(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "deploy.run.floors", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)


def _result(p: subprocess.Popen, timeout: float) -> dict:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise RuntimeError(f"floor child {p.args[3:]} did not finish in {timeout:g} s: {err.strip()[-400:]}") from None
    if p.returncode != 0:
        raise RuntimeError(f"floor child {p.args[3:]} exited {p.returncode}: {err.strip()[-400:]}")
    return json.loads(out.strip().splitlines()[-1])


def run_loop(seconds: float, spin_s: float | None = None, rt: bool = False) -> dict:
    """The bare-loop floor in a child process; returns its result (``task``: TaskStats.to_dict()).

    ``rt``: the child asks for SCHED_FIFO and mlockall first, as ``remanip plant|arm --rt`` does."""
    spin = WallClock().spin_s if spin_s is None else spin_s
    extra = ["--rt"] if rt else []
    return _result(_child(["--role", "loop", "--seconds", str(seconds), "--spin-s", str(spin), *extra]), seconds + 60)


PINGPONG_TRIES = 2  #: the ping-pong floor is tried this many times, each on fresh ports, before it fails


def run_pingpong(seconds: float, lowlatency: bool = False, port: int | None = None,
                 spin_s: float | None = None, rt: bool = False, overrides: dict | None = None) -> dict:
    """The ping-pong floor in two child processes; returns the pinger's result (``rtt``: round trips [s]), with
    ``tries`` (1 when the first pair ran) and ``failed`` (why the earlier tries did not).

    ``overrides``: zenoh config path -> value on top of the mesh profile (as ``REMANIP_TUNING`` ``zenoh``). A pair
    whose ponger dies, or whose pinger hears nothing, is tried again on fresh ports (``port`` is for the first
    try: a port taken since :func:`common.zenoh_config.free_port` looked is one way to lose a pair); after
    :data:`PINGPONG_TRIES`, RuntimeError with each try's reason and both children's last words."""
    from common.zenoh_config import free_port

    failed: list[str] = []
    for k in range(PINGPONG_TRIES):
        try:
            res = _pingpong_once(seconds, lowlatency, (port if k == 0 and port else free_port(span=2)), spin_s, rt,
                                 overrides)
        except RuntimeError as e:
            failed.append(str(e))
            continue
        res["tries"], res["failed"] = k + 1, failed
        return res
    raise RuntimeError(f"the ping-pong floor failed {PINGPONG_TRIES} times: " + " | ".join(failed))


def _pingpong_once(seconds: float, lowlatency: bool, port: int, spin_s: float | None, rt: bool,
                   overrides: dict | None) -> dict:
    spin = WallClock().spin_s if spin_s is None else spin_s
    low = (["--lowlatency"] if lowlatency else []) + (["--rt"] if rt else [])
    if overrides:
        low += ["--zenoh-json", json.dumps(overrides)]
    pong = _child(["--role", "pong", "--port", str(port), "--seconds", str(seconds + 90), *low])
    ping = None
    try:
        ping = _child(["--role", "ping", "--port", str(port), "--seconds", str(seconds), "--spin-s", str(spin), *low])
        deadline = time.monotonic() + seconds + 60
        while ping.poll() is None and time.monotonic() < deadline:
            if pong.poll() is not None:  # the ponger is gone: the pinger would wait 30 s for nothing
                ping.kill()
                ping.wait()
                _, err = pong.communicate()
                raise RuntimeError(f"floor child pong (port {port}) exited {pong.returncode} during the ping: "
                                   f"{err.strip()[-400:]}")
            time.sleep(0.05)
        try:
            res = _result(ping, max(1.0, deadline - time.monotonic()))
        except RuntimeError as e:
            pong.send_signal(signal.SIGTERM)
            try:
                _, err = pong.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                pong.kill()
                _, err = pong.communicate()
            raise RuntimeError(f"{e}; the pong said: {err.strip()[-400:] or 'nothing'}") from None
    finally:
        if ping is not None and ping.poll() is None:
            ping.kill()
            ping.wait()
    if pong.poll() is None:
        pong.send_signal(signal.SIGTERM)
    try:
        res_pong = _result(pong, 30)
    except RuntimeError:
        res_pong = {}
    res["echoed"] = res_pong.get("echoed")
    return res


def merge(results: list[dict], key: str) -> dict:
    """One summary from several runs of a floor: bins of ``key`` (``rtt`` ``hist`` or ``task`` ``late_hist``)
    added up; p50 / p99 / p99.9 [s] from the merged bins, max the largest."""
    h = Histogram()
    for r in results:
        part = r[key]
        h.merge(part["hist"] if "hist" in part else part["late_hist"])
        h.max = max(h.max, part["max"] if "max" in part else part["late_max"])
    s = h.summary()
    s.pop("mean")
    return s


def main(argv: list[str] | None = None) -> None:
    """A child's role (``--role loop|ping|pong``): its result as one JSON line on stdout."""
    ap = argparse.ArgumentParser(prog="python -m deploy.run.floors", description="one floor child (see docstring)")
    ap.add_argument("--role", choices=("loop", "ping", "pong"), required=True)
    ap.add_argument("--seconds", type=float, default=10.0, help="recorded seconds [s]")
    ap.add_argument("--lowlatency", action="store_true", help="zenoh low-latency transport for the ping-pong")
    ap.add_argument("--spin-s", type=float, default=None, help="WallClock.spin_s [s] (default: the product's)")
    ap.add_argument("--rt", action="store_true", help="SCHED_FIFO and mlockall first (as --rt)")
    ap.add_argument("--port", type=int, default=0, help="first port of the ping-pong pair")
    ap.add_argument("--zenoh-json", default="", help="zenoh config overrides for the ping-pong, a JSON map")
    a = ap.parse_args(argv)
    spin = WallClock().spin_s if a.spin_s is None else a.spin_s
    if a.rt:
        from deploy.run.process import RtOptions
        from rt_arm.realtime import apply_realtime

        rto = RtOptions()
        apply_realtime(rto.priority, rto.cpus, rto.lock_memory, warn=False)
    overrides = json.loads(a.zenoh_json) if a.zenoh_json else None
    if a.role == "loop":
        print(json.dumps(role_loop(a.seconds, spin)))
    elif a.role == "ping":
        print(json.dumps(role_ping(a.seconds, a.port, a.lowlatency, spin, overrides)))
    else:
        print(json.dumps(role_pong(a.port, a.lowlatency, a.seconds, overrides)))


if __name__ == "__main__":
    main()
