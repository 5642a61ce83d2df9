"""An outside session that counts each topic of a running system: what ``deploy.bench.bench_join`` and
``tests/deploy/run/test_join.py`` join with (plain ``zenoh`` + ``msgpack``, nothing of remanip's bus).

``python -m deploy.bench.joiner --kind mesh|two-host|secure --port P --robot R [--secure-dir D] [--joins N]
[--stagger S] [--window W] [--priority PRIO] [--default-transport]`` runs ``--joins`` joins, one starting every
``--stagger`` seconds (they overlap when the stagger is shorter than a join), and prints one JSON line per join:
a list of :class:`TopicResult` fields. It runs as its own process, as any outside tool would, at SCHED_FIFO
``--priority`` when permitted (default 30, the fault probes' level: above ordinary processes, below every
node), so that what it measures is the system and not its own starvation on a loaded machine (measured
without it, at load 18 on the 2 cores: the joiner's callbacks lagged by up to 0.77 s, every stream alike).

What a join counts, per topic (every sender of it together):

- ``first``: [s] from the subscriber's declaration to the topic's first message (must be <= ``SETTLE_S``);
- then over a window of ``--window`` seconds *of each sender's own clock*, opening at the stamp of its first
  message to arrive ``SETTLE_S`` or more after the declaration (listening ``GRACE_S`` longer for the window's
  late arrivals): ``got`` messages, ``sent`` = seq span (last - first + 1) of them, per sender; ``deliv`` =
  got / sent: the fraction of what the sender published in the window that this joiner received (seq gaps
  are losses). The sender's clock, not the joiner's, because the joiner's lag behind the senders drifts on
  a loaded machine (measured, even at SCHED_FIFO 30 at load 29: 4491 joint states arrived in a 5 s wall
  window, every one in sequence, the plant's stamps at 1000.0 Hz);
- the sender's rate: ``sent`` against the nominal count ``rate_hz * window``; ``rate`` [Hz], the seq span
  over the stamps' span (sender clock), is printed, not judged.

A topic is at full rate when ``deliv >= 1 - TOL`` and ``sent >= (1 - TOL) * nominal * window - 1`` (the one
for where the window falls between two messages of a slow topic: a 1 Hz topic has 4 or 5 in 5 s).

Why seq counts rather than wall counts: the VM stalls 5-40 ms at random, and a 1 kHz stream delayed by a
stall arrives in a burst; counted by arrival over a wall window its rate moves by several % for no loss at
all (a 5 s window can hold 6071 joint states, every one in sequence). Seq gaps count losses exactly, and
the seq span counts what the sender published. Why not the stamps' rate: over 4 intervals of a 1 Hz topic,
one health message 70 ms late (a node at SCHED_FIFO 40 behind others' FIFO 50 loops) moves it by 2.3 %
though not one message was missing; the plant's step catches up after a stall, so its seq span keeps the
nominal count where its stamps' rate briefly exceeds it.

Join configurations (:func:`joiner_config`): mesh: a peer listening on nothing, connecting to the four mesh
ports (``--client``: a client of the first of them it reaches, which routes for it), with the mesh's
transport (:data:`common.zenoh_config.JOINER`; ``--default-transport``: Zenoh's default transport instead,
the example of docs/messages.md as it stood before, for the comparison in docs/reliability.md); two-host: a
client of the linux host's router (``deploy/run/zenoh/two_host/node.json5``);
secured: a client with the launcher's certificate (``DIR/launcher.json5``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import msgpack
import zenoh

from common.zenoh_config import JOINER, LOOPBACK, tcp

SETTLE_S = 2.0  #: [s] a joiner must get every topic within this long of its subscription
TOL = 0.02  #: [-] full rate: at least 98 % delivered, the sender within 2 % of nominal
SCENARIO = "loop"
ZENOH_DIR = Path(__file__).resolve().parent.parent / "run" / "zenoh"
GRACE_S = 2.0  #: [s] kept listening after the window, for messages of the window still on their way
JOIN_FAULTS = ("never", "late", "lost", "stalled")  #: TopicResult.fault values that are the join's, not a node's
PRIORITY = 30  #: SCHED_FIFO priority of the joiner process (deploy.faults.system.PROBE_PRIORITY's level)


def nominal_rates(scenario: str = SCENARIO, telemetry: bool = False) -> dict[str, float]:
    """[Hz] every topic a run publishes (:mod:`common.topics`' table), at the scenario's rates."""
    from common.topics import HEALTH, TABLE, TELEMETRY
    from deploy.scenarios import resolve

    params = resolve(scenario).params
    rates = params.rates
    rows = [*(t for t in TABLE if t.in_use(params)), *(h for h in HEALTH if telemetry or h.publisher != TELEMETRY)]
    return {t.key: getattr(rates, t.rate) for t in rows}


@dataclass
class Stream:
    """What one joiner saw of one (topic, sender) stream."""

    first_t: float | None = None  #: [s] after the declaration
    got: int = 0  #: messages received in the window
    seq: list[int] = field(default_factory=list)  #: [first, last] seq in the window
    stamp: list[float] = field(default_factory=list)  #: [first, last] sender stamp in the window
    gap: float = 0.0  #: [s] longest interval between two messages received in the window (sender clock)
    rx: list[float] = field(default_factory=list)  #: [s] arrival times (joiner's clock) of the window's messages
    seen: set[int] = field(default_factory=set)  #: every seq that arrived once the window opened, in it or not
    win: set[int] = field(default_factory=set)  #: the seqs counted in the window
    shm: int = 0  #: messages that arrived in Zenoh shared memory (its transport optimisation), once the window opened


@dataclass
class TopicResult:
    """One topic as one join saw it (module docstring)."""

    topic: str
    nominal: float
    first: float | None
    got: int
    sent: int
    rate: float | None
    window: float = 0.0  #: [s] the counting window
    #: the system's own receivers of this topic over about the same window, from their health (the counters
    #: ``<topic>:missed`` / ``:received``, first health after the window opened to the last one within a second
    #: of its end): node -> [missed, received]. Where the joiner lost messages that a receiver behind the same
    #: links did not, the loss was on the joiner's own link (docs/reliability.md, "A late joiner got nothing")
    receivers: dict[str, list[int]] = field(default_factory=dict)
    #: [s] the longest interval between two messages of the window received from one sender (sender clock): one
    #: period when nothing was lost; scattered losses keep it short, a hole in the stream shows as a long one
    gap: float = 0.0
    #: where the window's lost messages were (a joiner's scan losses): the missing seq ranges [first, last] of
    #: each sender (up to 20), ...
    holes: list[list[int]] = field(default_factory=list)
    #: ... how many of them arrived anyway, outside the window's stamps (a counting artefact, not a loss), ...
    strays: int = 0
    #: ... [s] the longest interval between two arrivals of the window's messages on the joiner's own clock (a
    #: stall of the joiner process shows here, in every topic alike), ...
    rx_gap: float = 0.0
    #: ... and the callback's exceptions on this topic (a sample that raised is not counted; zenoh only logs it)
    errors: int = 0
    error: str = ""  #: the first of them
    #: messages of the topic that reached the joiner in Zenoh shared memory (once the window opened): Zenoh puts a
    #: payload of 3072 bytes or more there on a link between two processes of one host, unless its config says not to
    shm: int = 0

    @property
    def deliv(self) -> float:
        return self.got / self.sent if self.sent else 0.0

    @property
    def span(self) -> float:
        """[s] sender-clock time from the first to the last message of the window (0 with fewer than two)."""
        return (self.sent - 1) / self.rate if self.rate else 0.0

    @property
    def fault(self) -> str:
        """"" at full rate; else what is wrong. The join's faults: ``never`` (nothing arrived), ``late`` (the
        first message after SETTLE_S), ``lost`` (under 98 % of the window's messages delivered, or none at all
        in it), ``stalled`` (the stream stopped arriving within the window: its messages' stamps end more than
        two periods (at the lower of the nominal rate and the one seen) and 0.2 s before the window does; the
        zenoh stall of docs/reliability.md looks like this, every message up to it delivered). The node's:
        ``sender`` (it published under 98 % of the nominal count in the window, less one, over the whole
        window: a starved node, not the join)."""
        if self.first is None:
            return "never"
        if self.first > SETTLE_S:
            return "late"
        if self.sent == 0 or self.deliv < 1 - TOL:
            return "lost"
        if self.span < self.window - max(2 / min(self.nominal, self.rate or self.nominal), 0.2):
            return "stalled"
        if self.sent < (1 - TOL) * self.nominal * self.window - 1:
            return "sender"
        return ""

    @property
    def ok(self) -> bool:
        return not self.fault


def joiner_config(kind: str, port: int, secure_dir: Path | None = None, default_transport: bool = False,
                  client: bool = False, lowlatency: bool = False) -> zenoh.Config:
    """The outside session's configuration for a run of ``kind`` (mesh, two-host, secure) at ``port``
    (``lowlatency``: the run was started with ``--lowlatency``; the mesh always is)."""
    if kind == "mesh":
        cfg = zenoh.Config()
        keys = {"mode": "client" if client else "peer", "scouting/multicast/enabled": False, "listen/endpoints": [],
                "connect/endpoints": [tcp(LOOPBACK, port + k) for k in range(4)],
                **({} if default_transport else JOINER)}
    elif kind == "two-host":
        cfg = zenoh.Config.from_file(str(ZENOH_DIR / "two_host" / "node.json5"))
        keys = {"connect/endpoints": [tcp(LOOPBACK, port + 2)], **(JOINER if lowlatency else {})}
    elif kind == "secure":
        assert secure_dir is not None
        cfg = zenoh.Config.from_file(str(secure_dir / "launcher.json5"))
        keys = dict(JOINER) if lowlatency else {}
    else:
        raise ValueError(f"kind must be mesh, two-host or secure, got {kind!r}")
    for k, v in keys.items():
        cfg.insert_json5(k, json.dumps(v))
    return cfg


def measure_join(cfg: zenoh.Config, robot: str, nominal: dict[str, float], window: float) -> list[TopicResult]:
    """Join with ``cfg``, subscribe to ``remanip/<robot>/**``, count each topic (module docstring)."""
    streams: dict[tuple[str, str], Stream] = {}
    health: dict[str, list[dict]] = {}  #: node -> [counters of its first health in the window, of its last]
    lock = threading.Lock()
    prefix = f"remanip/{robot}/"
    t_win = [float("inf")]
    errors: dict[str, list] = {}  #: topic -> [count, first exception]

    def on_sample(sample: zenoh.Sample) -> None:
        topic = str(sample.key_expr)[len(prefix):]
        try:
            count(sample, topic)
        except Exception as e:  # noqa: BLE001 - counted and reported, never lost silently
            with lock:
                errors.setdefault(topic, [0, repr(e)])[0] += 1

    def count(sample: zenoh.Sample, topic: str) -> None:
        t = time.monotonic()
        in_shm = sample.payload.as_shm() is not None
        msg = msgpack.unpackb(sample.payload.to_bytes())
        seq, stamp = msg["seq"], msg["stamp"]
        with lock:
            if topic.endswith("/health") and t_win[0] <= t <= t_win[0] + window + 1.0:
                h, c = health.setdefault(topic[: -len("/health")], []), msg.get("counters") or {}
                h[1:] = [c]  # [first, last]: the first one stays
            s = streams.setdefault((topic, str(msg.get("sender"))), Stream())
            if s.first_t is None:
                s.first_t = t - t0
            if not s.stamp:
                if t < t_win[0]:
                    return
                s.stamp, s.seq = [stamp, stamp], [seq, seq]  # the window opens on this sender's clock
            s.seen.add(seq)
            s.shm += in_shm
            if s.stamp[0] <= stamp < s.stamp[0] + window:
                s.gap = max(s.gap, stamp - s.stamp[1])
                s.got += 1
                s.rx.append(t)
                s.win.add(seq)
                s.seq[:] = [min(s.seq[0], seq), max(s.seq[1], seq)]
                s.stamp[1] = max(s.stamp[1], stamp)

    with zenoh.open(cfg) as session:
        t0 = time.monotonic()
        sub = session.declare_subscriber(f"{prefix}**", on_sample)
        t_win[0] = t0 + SETTLE_S
        time.sleep(SETTLE_S + window + GRACE_S)
        sub.undeclare()
    out = []
    for topic, hz in nominal.items():
        ss = [s for (tp, _), s in streams.items() if tp == topic]
        firsts = [s.first_t for s in ss if s.first_t is not None]
        got = sum(s.got for s in ss)
        sent = sum(s.seq[-1] - s.seq[0] + 1 for s in ss if s.seq)
        spans = [(s.seq[-1] - s.seq[0], s.stamp[-1] - s.stamp[0]) for s in ss if s.seq and s.stamp[-1] > s.stamp[0]]
        rate = sum(n for n, _ in spans) / sum(d for _, d in spans) if spans else None
        receivers = {node: [int(h[-1].get(f"{topic}:{k}", 0)) - int(h[0].get(f"{topic}:{k}", 0))
                            for k in ("missed", "received")]
                     for node, h in sorted(health.items()) if len(h) == 2 and f"{topic}:received" in h[-1]}
        missing = [(set(range(s.seq[0], s.seq[-1] + 1)) - s.win, s.seen) for s in ss if s.seq]
        rx_gap = max((b - a for s in ss for a, b in zip(s.rx, s.rx[1:])), default=0.0)
        n_err, first_err = errors.get(topic, [0, ""])
        out.append(TopicResult(topic=topic, nominal=hz, first=min(firsts) if firsts else None, got=got, sent=sent,
                               rate=rate, window=window, receivers=receivers,
                               gap=max((s.gap for s in ss), default=0.0),
                               holes=[r for m, _ in missing for r in _ranges(m)][:20],
                               strays=sum(len(m & seen) for m, seen in missing), rx_gap=rx_gap, errors=n_err,
                               error=first_err, shm=sum(s.shm for s in ss)))
    return out


def _ranges(seqs: set[int]) -> list[list[int]]:
    """``{3, 4, 5, 9}`` -> ``[[3, 5], [9, 9]]``."""
    out: list[list[int]] = []
    for q in sorted(seqs):
        if out and q == out[-1][1] + 1:
            out[-1][1] = q
        else:
            out.append([q, q])
    return out


def _child(a: argparse.Namespace) -> int:
    # zenoh's own errors to stderr (RUST_LOG overrides): a push the session cannot resolve ("Received Data for
    # unknown expr_id") is dropped with an error only, and the callback never runs; run_joiners passes it on
    zenoh.init_log_from_env_or("error")
    if a.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.priority))
        except (OSError, AttributeError) as e:
            print(f"joiner: SCHED_FIFO {a.priority} not permitted ({e}); running unprioritised", file=sys.stderr)
    nominal = nominal_rates(a.scenario, a.telemetry)
    out: list[str | None] = [None] * a.joins
    lock = threading.Lock()

    def one(k: int) -> None:
        cfg = joiner_config(a.kind, a.port, Path(a.secure_dir) if a.secure_dir else None, a.default_transport,
                            a.client, a.lowlatency)
        res = measure_join(cfg, a.robot, nominal, a.window)
        with lock:
            out[k] = json.dumps([asdict(r) for r in res])

    threads = []
    for k in range(a.joins):
        threads.append(threading.Thread(target=one, args=(k,)))
        threads[-1].start()
        time.sleep(a.stagger)
    for t in threads:
        t.join()
    for line in out:
        print(line, flush=True)
    return 0


def run_joiners(kind: str, port: int, robot: str, secure_dir: Path | None = None, joins: int = 1,
                stagger: float = 0.0, window: float = 5.0, priority: int = PRIORITY, default_transport: bool = False,
                telemetry: bool = False, client: bool = False, lowlatency: bool = False,
                processes: bool = False) -> list[list[TopicResult]]:
    """Run the joiner process against a running system; one list of :class:`TopicResult` per join
    (``processes``: one joiner process per join, started ``stagger`` apart, instead of every join's session in
    one process: to tell the joiner process's own share of a loss from the router's)."""
    def argv(n: int, st: float) -> list[str]:
        return [sys.executable, "-m", "deploy.bench.joiner", "--kind", kind, "--port", str(port), "--robot", robot,
                "--joins", str(n), "--stagger", str(st), "--window", str(window), "--priority", str(priority),
                *(["--secure-dir", str(secure_dir)] if secure_dir else []),
                *(["--default-transport"] if default_transport else []), *(["--telemetry"] if telemetry else []),
                *(["--client"] if client else []), *(["--lowlatency"] if lowlatency else [])]
    timeout = joins * stagger + SETTLE_S + window + 60
    if processes:
        procs = []
        for k in range(joins):
            if k:
                time.sleep(stagger)
            procs.append(subprocess.Popen(argv(1, 0.0), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        outs = [p.communicate(timeout=timeout) for p in procs]
        codes = [p.returncode for p in procs]
    else:
        r = subprocess.run(argv(joins, stagger), capture_output=True, text=True, timeout=timeout)
        outs, codes = [(r.stdout, r.stderr)], [r.returncode]
    for (_, err), code in zip(outs, codes):
        if code != 0:
            raise RuntimeError(f"joiner failed ({code}): {err.strip()[-1500:]}")
        for line in err.strip().splitlines()[:20]:  # zenoh's errors (_child), the scheduling notice
            print(f"joiner: {line}", file=sys.stderr, flush=True)
    return [[TopicResult(**d) for d in json.loads(line)] for out, _ in outs for line in out.splitlines()
            if line.strip()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.bench.joiner", description=__doc__.split("\n\n")[0])
    ap.add_argument("--kind", choices=("mesh", "two-host", "secure"), required=True, help="the run's profile")
    ap.add_argument("--port", type=int, required=True, help="the run's first port (remanip run --port)")
    ap.add_argument("--robot", required=True, help="the run's robot name")
    ap.add_argument("--secure-dir", help="the secured run's certificate directory (--kind secure)")
    ap.add_argument("--joins", type=int, default=1, help="joins (default 1)")
    ap.add_argument("--stagger", type=float, default=0.0, help="[s] between the starts of two joins (default 0)")
    ap.add_argument("--window", type=float, default=5.0, help="[s] counting window after the 2 s settle (default 5)")
    ap.add_argument("--priority", type=int, default=PRIORITY, help=f"SCHED_FIFO priority, 0: none (default {PRIORITY})")
    ap.add_argument("--default-transport", action="store_true", help="mesh: Zenoh's default transport (comparison)")
    ap.add_argument("--client", action="store_true", help="mesh: join in client mode (of the first node reached)")
    ap.add_argument("--lowlatency", action="store_true", help="two-host, secure: the run uses --lowlatency")
    ap.add_argument("--scenario", default=SCENARIO, help=f"the run's scenario, for the nominal rates ({SCENARIO})")
    ap.add_argument("--telemetry", action="store_true", help="the run has a telemetry bridge (telemetry/health)")
    return _child(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
