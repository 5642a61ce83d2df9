"""Reproduction for finding 20 (docs/reliability.md): after a peer is stopped for about the lease, is it heard again?

Four processes on remanip's own Zenoh mesh (common.zenoh_config: peers, each listening on its own loopback port and
connecting to every other one's, the low-latency transport, lease 3 s, keep-alive 0.75 s): a "plant" publishing
``js`` at 1 kHz, an "arm" answering every ``js`` with a ``tau``, a "base" and a "telemetry" that only listen to
``js``. This parent SIGSTOPs the plant for ``--stop-for`` seconds, lets it go on, and prints, per 0.5 s, what each
heard: the arm and the others of the plant, the plant of the arm. A run is DEAF when, from ``--settle`` (2 s) after
SIGCONT to the end of the plant's stream, some stream has an empty 0.5 s bin; a deaf run also prints every role's
transport and liveliness-token events, on one time line (seconds from the SIGSTOP):

    python docs/repro/zenoh_lease_stall.py --stop-for 3.0 --runs 10 --bus remanip --burst
    python docs/repro/zenoh_lease_stall.py --stop-for 2.5 2.9 3.0 3.1 3.5 5 --runs 3     # plain zenoh sessions
    RUST_LOG=zenoh_transport=debug python docs/repro/zenoh_lease_stall.py ...            # zenoh's own log, stderr

``--bus raw`` (default) opens plain zenoh sessions with :func:`common.zenoh_config.zenoh_config`; ``--bus remanip``
runs the roles over :class:`common.zenoh_bus.ZenohBus` (its liveliness tokens, its seq rules). ``--burst``: the plant
catches up its missed puts back to back, as the real plant's catch-up does. ``--dial both``: every member dials every
other one, the mesh as it was before finding 20's fix (``--dial mesh``, the default, is the system's: one dial per
pair). Each run also counts the dials zenoh refused ("in response to an OpenSyn": the pair was already linked).
Measured 2026-12-23 (eclipse-zenoh 1.10.2, 2 cores, load 2 to 3), before the fix (pairs dialled both ways):

- raw, three roles, no burst, stops 2.9 / 3.0 / 3.1 s: dead in 0 of 9;
- remanip, four roles, burst, 3.0 s: dead in 1 of 26 (the plant heard no ``tau`` again, for good; the arm heard
  ``js``; both tokens seen both ways; the arm re-dialled the plant every 1 s, each dial a transport opened and closed
  within 1 ms); every member logged a refused dial a second per pair it lost at the start.

After it: no refused dial, and the stop heard again (tests/common/test_zenoh_lease.py runs this rig).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

ROLES = ("plant", "arm", "base", "telemetry")  #: the mesh of common.zenoh_config.MESH_NODES, in its port order


def _endpoints(args, role: str) -> tuple[list[str], list[str]]:
    """``role``'s listen and connect endpoints: ``--dial mesh``, remanip's mesh (common.zenoh_config.mesh_endpoints:
    one dial per pair, the later member's); ``--dial both``, the mesh as it was before finding 20's fix, every
    member dialling every other one."""
    from common.zenoh_config import mesh_endpoints, tcp

    listen, connect = mesh_endpoints(role, nodes=ROLES, port=args.port)
    if args.dial == "both":
        connect = [tcp("127.0.0.1", args.port + k) for k, n in enumerate(ROLES) if n != role]
    return listen, connect


def _session(args, role: str):
    import zenoh

    from common.zenoh_config import zenoh_config

    listen, connect = _endpoints(args, role)
    overrides = {"transport/link/tx/lease": args.lease} if args.lease else None
    return zenoh.open(zenoh_config(None, listen, connect, overrides))


def _watch(session, tokens: str, events: list) -> list:
    """Log the session's transport events and the liveliness tokens under ``tokens`` into ``events``; returns
    the undeclare functions."""
    import zenoh

    def on_transport(ev) -> None:
        events.append((time.monotonic(), f"transport {ev.kind} {str(ev.transport.zid)[:6]}"))

    def on_token(sample: zenoh.Sample) -> None:
        events.append((time.monotonic(), f"token {sample.kind} {str(sample.key_expr).rsplit('/', 1)[-1]}"))

    tl = session.info.declare_transport_events_listener(on_transport)
    al = session.liveliness().declare_subscriber(tokens, on_token, history=True)
    return [tl.undeclare, al.undeclare]


def child(args) -> None:
    """One role: count what it hears per 0.5 s bin (from its own start), print the bins as JSON at the end."""
    import zenoh

    zenoh.init_log_from_env_or("error")  # RUST_LOG=zenoh_transport=debug shows each link opened, refused, closed
    role = args.role
    t0 = time.monotonic()
    n = int((args.seconds + 2.0) / 0.5)
    bins: dict[str, list[int]] = {}
    hears = {"plant": "tau", "arm": "js", "base": "js", "telemetry": "js"}[role]
    bins[hears] = [0] * n
    events: list[tuple[float, str]] = []

    def count(_topic: str) -> None:
        i = int((time.monotonic() - t0) / 0.5)
        if 0 <= i < n:
            bins[hears][i] += 1

    if args.bus == "raw":
        import zenoh

        s = _session(args, role)
        pubs = {}
        if role == "plant":
            pubs["js"] = s.declare_publisher("repro/js", express=True)
        if role == "arm":
            pubs["tau"] = s.declare_publisher("repro/tau", express=True)

        def on(sample: zenoh.Sample) -> None:
            count(hears)
            if role == "arm":
                pubs["tau"].put(b"t")

        sub = s.declare_subscriber(f"repro/{hears}", on)
        token = s.liveliness().declare_token(f"repro/alive/{role}")
        watch = _watch(s, "repro/alive/*", events)
        put = (lambda: pubs["js"].put(b"j" * 64)) if role == "plant" else None
        close = [sub.undeclare, token.undeclare, *watch, *(p.undeclare for p in pubs.values()),
                 s.close]
    else:
        import numpy as np

        from common.clock import WallClock
        from common.messages import JointState, JointTorque
        from common.zenoh_bus import ZenohBus

        listen, connect = _endpoints(args, role)
        bus = ZenohBus(WallClock(), role, robot="repro", listen=listen, connect=connect,
                       overrides={"transport/link/tx/lease": args.lease} if args.lease else None)
        topic = {"js": "plant/joint_state", "tau": "arm/joint_torque"}
        if role == "plant":
            pub_js = bus.publisher(topic["js"])
            q = np.zeros(6)
            put = lambda: pub_js.put(JointState(q=q, dq=q))  # noqa: E731
        else:
            put = None
        if role == "arm":
            pub_tau = bus.publisher(topic["tau"])

        def on_msg(msg) -> None:
            count(hears)
            if role == "arm":
                pub_tau.put(JointTorque(tau=np.zeros(6), js_seq=msg.seq))

        bus.subscribe(topic[hears], on_msg)
        close = [*_watch(bus.session, "remanip/repro/alive/*", events), bus.close]
    events.append((time.monotonic(), f"zid {str((s if args.bus == 'raw' else bus.session).info.zid())[:6]}"))
    print("ready", flush=True)
    if put is None:
        time.sleep(args.seconds + 3.0)  # outlasts the plant's stream (started after this one, stopped on the way)
    else:
        period, t = 1e-3, time.monotonic()
        end = t + args.seconds
        while t < end:
            put()
            t += period
            d = t - time.monotonic()
            if d > 0:
                time.sleep(d)
            elif d < -0.1 and not args.burst:  # back from a stop: no catch-up burst, carry on from now
                t = time.monotonic()
        events.append((time.monotonic(), "last put"))
        time.sleep(1.0)
    events.append((time.monotonic(), "end"))
    print(json.dumps({"t0": t0, "bins": bins, "events": events}), flush=True)
    for c in close:
        try:
            c()
        except Exception:
            pass


def one_run(args, stop_for: float) -> dict:
    from common.zenoh_config import free_port

    port = free_port(span=len(ROLES))
    base = [sys.executable, os.path.abspath(__file__), "--port", str(port), "--seconds", str(args.seconds),
            "--bus", args.bus, "--lease", str(args.lease), "--dial", args.dial, *(["--burst"] if args.burst else [])]
    procs = {}
    for role in ("arm", "base", "telemetry", "plant"):  # the plant last: its stream starts once the others listen
        procs[role] = subprocess.Popen([*base, "--role", role], stdout=subprocess.PIPE, text=True)
        assert procs[role].stdout.readline().strip() == "ready", f"{role} did not start"
    time.sleep(args.stop_at)
    t_stop = time.monotonic()
    os.kill(procs["plant"].pid, signal.SIGSTOP)
    time.sleep(stop_for)
    os.kill(procs["plant"].pid, signal.SIGCONT)
    t_cont = time.monotonic()
    out = {}
    logs: dict[str, list[str]] = {}
    for role, p in procs.items():
        text, _ = p.communicate(timeout=30)
        lines = text.splitlines()  # zenoh's own log (init_log_from_env_or) writes to stdout too: the last line is ours
        out[role] = json.loads(lines[-1])
        logs[role] = lines[:-1]
    verdict = {}
    for role, streams in (("arm", "js"), ("plant", "tau"), ("base", "js"), ("telemetry", "js")):
        t0, bins = out[role]["t0"], out[role]["bins"][streams]
        end = min(max(t for t, what in out[r]["events"] if what == w) for r, w in (("plant", "last put"),
                                                                                 (role, "end"))) - 0.25
        after = [bins[i] for i in range(len(bins))
                 if t_cont + args.settle <= t0 + i * 0.5 and t0 + (i + 1) * 0.5 <= end]
        before = [bins[i] for i in range(len(bins)) if t0 + i * 0.5 >= t_stop - 1.0 and t0 + (i + 1) * 0.5 <= t_stop]
        verdict[f"{role} hears {streams}"] = {"before": before, "after": after,
                                              "ok": bool(after) and min(after) > 0}
    refused = sum("in response to an OpenSyn" in x for r in ROLES for x in logs[r])
    verdict["refused dials"] = {"before": [], "after": [refused], "ok": True}
    lines = []
    if args.events or not all(x["ok"] for x in verdict.values()):
        lines = [f"    {role}: {t - t_stop:+7.3f} s {what}" for role in ROLES for t, what in out[role]["events"]]
    lines += [f"    {role} (zenoh log): {x}" for role in ROLES for x in logs[role]]
    return verdict, lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stop-for", type=float, nargs="+", default=[3.0], help="SIGSTOP the plant for [s] (default 3)")
    p.add_argument("--runs", type=int, default=3, help="runs per stop length (default 3)")
    p.add_argument("--bus", choices=("raw", "remanip"), default="raw", help="plain zenoh sessions or ZenohBus")
    p.add_argument("--dial", choices=("mesh", "both"), default="mesh", help="mesh: remanip's mesh (one dial per "
                   "pair); both: every pair dialled by both its members (the mesh before finding 20's fix)")
    p.add_argument("--lease", type=int, default=0, help="override transport/link/tx/lease [ms] (0: the profile's)")
    p.add_argument("--stop-at", type=float, default=1.5, help="SIGSTOP at [s] after all started (default 1.5)")
    p.add_argument("--settle", type=float, default=2.0, help="judge from [s] after SIGCONT (default 2)")
    p.add_argument("--seconds", type=float, default=0.0, help="the plant's publishing time [s] (0: stop + 5 s)")
    p.add_argument("--burst", action="store_true", help="the plant catches up the missed puts back to back (the "
                   "real plant's catch-up), instead of carrying on from now")
    p.add_argument("--events", action="store_true", help="print each role's transport and token events (always for "
                   "a deaf run)")
    p.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    os.environ.setdefault("RUST_LOG", "error")  # the children's zenoh log: a refused dial is an error line
    p.add_argument("--role", choices=ROLES, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.role:
        return child(args)
    tally: dict[float, list[bool]] = {}
    given = args.seconds
    for stop_for in args.stop_for:
        args.seconds = given or args.stop_at + stop_for + args.settle + 3.0
        for k in range(args.runs):
            v, lines = one_run(args, stop_for)
            ok = all(x["ok"] for x in v.values())
            tally.setdefault(stop_for, []).append(ok)
            print(f"stop {stop_for:.2f} s run {k + 1}: {'ok' if ok else 'DEAF'} "
                  + "; ".join(f"{name}: before {x['before']} after {x['after']}" for name, x in v.items()),
                  flush=True)
            if lines:
                print("\n".join(lines), flush=True)
    for stop_for, oks in tally.items():
        print(f"stop {stop_for:.2f} s: deaf in {oks.count(False)} of {len(oks)} runs")


if __name__ == "__main__":
    main()
