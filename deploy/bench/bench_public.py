"""Late joins of a client with Zenoh's default configuration on the run's public endpoint (deploy/run/gateway.py).

``python -m deploy.bench.bench_public [--trials N] [--joins K] [--stagger S] [--no-rt] [--two-host | --secure]``

Each trial starts ``remanip run`` (:class:`deploy.bench.bench_join.Run`: scenario ``loop``, random ports and robot
name), reads the public endpoint from its run file, and starts the outside listener of docs/messages.md,
``docs/examples/outside_listener.py`` (plain ``zenoh.Config()`` + the endpoint, TLS settings in the secured
profile; nothing of remanip), ``--joins`` times, one every ``--stagger`` seconds, each its own process counting a
5 s window after a 2 s settle. A join is clean when every topic the run publishes (the topic table at the
scenario's rates, each process's health) arrived, its first message within 2 s of subscribing, and at least 98 %
of what its sender numbered in the window was received; a topic whose sender numbered less than 98 % of its
nominal count (less one) is counted ``sender`` (a node off its own rate: a starved machine), not the join's.
Prints a row per join and a summary with ``uptime`` before and after.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from deploy.bench.bench_join import Run
from deploy.bench.joiner import SCENARIO, nominal_rates
from deploy.run import runfile

LISTENER = Path(__file__).resolve().parents[2] / "docs" / "examples" / "outside_listener.py"
SHARE, FIRST_S = 0.98, 2.0


def judge(out: dict, nominal: dict[str, float]) -> dict[str, str]:
    """Each expected topic's verdict: ``ok``, ``never`` (nothing), ``late`` (first after 2 s), ``lost`` (under 98 %
    of what was numbered) or ``sender`` (its sender numbered under 98 % of the nominal count, less one)."""
    w, topics, verdict = out["window_s"], out["topics"], {}
    for key, hz in nominal.items():
        t = topics.get(key)
        if t is None or not t["received"]:
            verdict[key] = "never"
        elif t["first_s"] > FIRST_S:
            verdict[key] = "late"
        elif t["share"] < SHARE:
            verdict[key] = "lost"
        elif t["numbered"] < SHARE * hz * w - 1:
            verdict[key] = "sender"
        else:
            verdict[key] = "ok"
    return verdict


def _uptime() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.bench_public", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5, help="systems started one after the other (default 5)")
    ap.add_argument("--joins", type=int, default=4, help="outside joins per system (default 4)")
    ap.add_argument("--stagger", type=float, default=5.0, help="[s] between the starts of two joins (default 5)")
    ap.add_argument("--join-after", type=float, default=2.0, help="[s] after every node is alive (default 2)")
    ap.add_argument("--no-rt", dest="rt", action="store_false", help="run the system with --no-rt")
    prof = ap.add_mutually_exclusive_group()
    prof.add_argument("--two-host", action="store_true", help="the two-host profile (a router per host)")
    prof.add_argument("--secure", action="store_true", help="the secured profile (certificates in a temp dir)")
    a = ap.parse_args(argv)
    kind = "two-host" if a.two_host else "secure" if a.secure else "mesh"
    nominal = nominal_rates(SCENARIO)
    print(f"bench_public: {kind}, {'--rt' if a.rt else '--no-rt'}, {a.trials} x {a.joins} joins; load {_uptime()}",
          flush=True)
    clean = total = 0
    faults: dict[str, int] = {}
    for trial in range(a.trials):
        with tempfile.TemporaryDirectory(prefix="bench-public-") as tmp, Run(kind, a.rt, False, Path(tmp)) as run:
            run.wait_alive()
            time.sleep(a.join_after)
            endpoint = (runfile.read(run.robot) or {}).get("public")
            if not endpoint:
                raise RuntimeError(f"no public endpoint in the run file of {run.robot}")
            tls = []
            if run.secure_dir is not None:
                d = run.secure_dir
                tls = ["--tls-ca", str(d / "ca.pem"), "--tls-cert", str(d / "launcher.pem"),
                       "--tls-key", str(d / "launcher.key")]
            procs = []
            for j in range(a.joins):
                if j:
                    time.sleep(a.stagger)
                procs.append(subprocess.Popen([sys.executable, str(LISTENER), endpoint, "--robot", run.robot, *tls],
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
            for j, p in enumerate(procs):
                so, se = p.communicate(timeout=60)
                total += 1
                if p.returncode:
                    faults["listener died"] = faults.get("listener died", 0) + 1
                    print(f"trial {trial + 1} join {j + 1}: listener exit {p.returncode}: {se.strip()[-300:]}")
                    continue
                verdict = judge(json.loads(so), nominal)
                bad = {k: v for k, v in verdict.items() if v != "ok"}
                for v in bad.values():
                    faults[v] = faults.get(v, 0) + 1
                if not bad:
                    clean += 1
                out = json.loads(so)["topics"]
                print(f"trial {trial + 1} join {j + 1}: " + ("every topic at full rate" if not bad else ", ".join(
                    f"{k} {v} ({out.get(k, {}).get('received', 0)}/{out.get(k, {}).get('numbered', 0)})"
                    for k, v in bad.items())), flush=True)
    print(f"bench_public: {clean} of {total} joins clean ({kind}, {'--rt' if a.rt else '--no-rt'}); faults "
          f"{faults or 'none'}; load {_uptime()}")
    return 0 if clean == total else 1


if __name__ == "__main__":
    sys.exit(main())
