"""``remanip soak``: the distributed system on a repeating path, measured against the platform's floors.

One soak, in this order, all in one invocation on one machine:

1. the floors (:mod:`deploy.run.floors`): a bare 1 kHz loop with the product's timing code, and a bare
   zenoh-python ping-pong between two processes with the product's Zenoh configuration, ``floor_s`` each;
2. the system, started and stopped by the launcher of ``remanip run`` (:class:`deploy.run.launcher.Launcher`:
   the real ``remanip plant|arm|base`` processes over Zenoh) on a scenario that repeats (``loop``: a circle)
   for ``duration`` seconds. Meanwhile this process joins the bus as the non-member ``soak`` and keeps every
   node's health (1 Hz), and samples CPU and RSS of every process every ``sample_s`` (psutil);
3. the floors again. Both floor runs are merged: the machine's load drifts, so a floor on each side.

Figures (:func:`analyse`) come from the *steady window*, from ``warmup_s`` after every node is alive to the
end: health carries cumulative histogram bins, so the window's histogram is the last health's bins minus
those of the first health after warm-up. Percentiles are bin upper edges (bins 1.26x wide,
:mod:`common.stats`). Loss per topic: seq numbers each receiver never saw (``<topic>:missed``) over what the
sender published (``<topic>:sent``), both from health.

Checks (pass/fail, :data:`deploy.soak.checks.CHECKS`) are only what holds on a shared, noisy machine: every
process alive to the end with exit status 0, health and statistics from every node and task, loss below
``LOSS_MAX``, RSS growth after warm-up below ``RSS_GROWTH_MAX_MB``, and *progress* (:mod:`deploy.report.progress`): the
path parameter s keeps advancing and the true gripper error does not stay large, sampled from ``arm/gripper_ref``
and ``plant/truth`` with the CPU / RSS samples (laps of a repeating path counted). A check that could not be made
is reported "not checked", never as a pass. Targets (:data:`deploy.soak.checks.TARGETS`,
reported, never a failure) compare the system with its floors: absolute figures move from run to run, ratios
measured side by side hold.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from deploy.report import excursion as ex
from deploy.report.progress import Progress
from deploy.scenarios import toml_text
from deploy.soak.analysis import analyse

#: [s] a gripper reference or ground truth older than this at a progress sample: the sample counts as faulted
PROGRESS_STALE_S = 1.0
PAIR_AFTER_S = 0.5  #: [s] ground truth is paired with the references this long after it arrived


@dataclass
class SoakOptions:
    """What ``remanip soak`` was asked for."""

    scenario: str = "loop"  #: shipped name or TOML file; should repeat (``repeat = true``)
    duration: float = 60.0  #: [s] of the system, once every node is alive
    rt: bool = True  #: SCHED_FIFO, mlockall for plant and arm (and the floors); on, as ``remanip run``'s default
    lowlatency: bool = False  #: Zenoh low-latency transport (system and ping-pong)
    #: the two-host profile on loopback (a router per host: the arm-plant loop through router_rt); the floors stay
    #: the bare ones (a direct ping-pong), so the loop latency's ratio to its floor says what the routers add
    two_host: bool = False
    pid_trigger: str | None = None  #: override ArmParams.pid_trigger ("joint_state" | "clock")
    tune: dict | None = None  #: REMANIP_TUNING for the children (deploy.run.process.tuning)
    floors: bool = True
    floor_s: float | None = None  #: [s] per floor per side; None: duration / 6 within [3, 10]
    warmup_s: float = 5.0  #: [s] after every node is alive, left out of the window
    sample_s: float = 1.0  #: [s] between CPU / RSS samples
    port: int | None = None
    record: Path | None = None  #: also run the telemetry bridge and record there
    bus: bool = False  #: with ``record``: also the bus recorder (deploy.bag.record), ``record/bus.mcap``

    def floor_seconds(self) -> float:
        return self.floor_s if self.floor_s is not None else min(10.0, max(3.0, self.duration / 6.0))


# ---------------------------------------------------------------- scenario with overrides


def toml_dumps(d: dict) -> str:
    """The TOML text of a scenario-shaped map (top-level keys, tables, arrays of tables)."""
    lines = [f"{k} = {toml_text(v)}" for k, v in d.items() if not isinstance(v, (dict, list)) or
             (isinstance(v, list) and not (v and isinstance(v[0], dict)))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]", *(f"{kk} = {toml_text(vv)}" for kk, vv in v.items())]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]", *(f"{kk} = {toml_text(vv)}" for kk, vv in item.items())]
    return "\n".join(lines) + "\n"


def scenario_file(name_or_file: str, overrides: dict[str, dict], out_dir: Path) -> Path:
    """The scenario as a TOML file in ``out_dir`` with ``overrides`` ({table: {key: value}}) applied."""
    from deploy.scenarios import DIR

    src = Path(name_or_file) if Path(name_or_file).suffix == ".toml" else DIR / f"{name_or_file}.toml"
    d = tomllib.loads(src.read_text())
    for table, kv in overrides.items():
        d.setdefault(table, {}).update(kv)
    out = out_dir / src.name
    out.write_text(toml_dumps(d))
    return out


# ---------------------------------------------------------------- watching the run

class Watcher:
    """Health of every node (first after warm-up, last, a compact series) and CPU / RSS of every process."""

    def __init__(self, bus, nodes: list[str], warmup_s: float, sample_s: float, progress: Progress | None = None
                 ) -> None:
        self.bus, self.nodes, self.warmup_s, self.sample_s = bus, nodes, warmup_s, sample_s
        self.progress = progress  #: s and the true gripper error, sampled with CPU / RSS (None: not watched)
        self.progress_series: list = []  #: [t, s, e_true, C, faulted] per sample
        self._ref = bus.latest("arm/gripper_ref") if progress is not None else None
        self._truth = bus.latest("plant/truth") if progress is not None else None
        #: the gripper's excursion, every truth sample against its reference (None: not watched)
        self.excursion = ExcursionMeter() if progress is not None else None
        if self.excursion is not None:
            bus.subscribe("plant/truth", lambda m: self.excursion.truth(self.t(), m))
            bus.subscribe("arm/gripper_ref", self.excursion.ref)
        self.lock = threading.Lock()
        self.t_alive: float | None = None  #: [s, monotonic] every node's first health seen
        self.seen: dict[str, float] = {}
        self.first: dict[str, dict] = {}  #: node -> health (as a dict) first seen after warm-up
        self.last: dict[str, dict] = {}
        self.series: dict[str, list] = {n: [] for n in nodes}  #: node -> [t, {task: [n, late_p99, overruns]}]
        self.procs: dict[str, list] = {}  #: process -> [[t, cpu %, rss MB]]
        self.cpu_window: dict[str, tuple[float, float, float, float]] = {}  #: name -> t0, cpu0, t1, cpu1 [s]
        self.rss_warm: dict[str, float] = {}
        self._stop = threading.Event()
        for n in nodes:
            bus.subscribe(f"{n}/health", self._on_health)

    def t(self) -> float:
        return time.monotonic() - self.t_alive if self.t_alive is not None else -1.0

    def _on_health(self, m) -> None:
        now = time.monotonic()
        with self.lock:
            self.seen.setdefault(m.node, now)
            if self.t_alive is None and set(self.nodes) <= set(self.seen):
                self.t_alive = now
            h = {"node": m.node, "stamp": m.stamp, "t": self.t(), "tasks": m.tasks, "counters": m.counters}
            self.last[m.node] = h
            if self.t_alive is not None and now - self.t_alive >= self.warmup_s and m.node not in self.first:
                self.first[m.node] = h
            self.series[m.node].append([round(h["t"], 3), {k: [v.get("n", 0), v.get("late_p99", v.get("p99", 0.0)),
                                                                   v.get("overruns", 0)] for k, v in m.tasks.items()
                                                               if isinstance(v, dict)}])

    def sample_progress(self) -> None:
        """One progress sample: s, C of the latest gripper reference, true error against the latest ground truth."""
        if self.progress is None or self.t_alive is None:
            return
        ref, tr = self._ref.value, self._truth.value
        if ref is None:
            return
        now = self.bus.clock.now()
        faulted = self._ref.age(now) > PROGRESS_STALE_S or tr is None or self._truth.age(now) > PROGRESS_STALE_S
        e = None if tr is None else float(((ref.r_dg - tr.r_g) ** 2).sum()) ** 0.5
        t = self.t()
        self.progress.add(t, ref.s, e, faulted)
        self.progress_series.append([round(t, 2), round(ref.s, 5), None if e is None else round(e, 5), ref.C,
                                     faulted])

    def sample(self, procs: dict[str, int]) -> None:
        """One CPU / RSS sample of ``procs`` (name -> pid), one progress sample, the excursion of what came since."""
        import psutil

        self.sample_progress()
        if self.excursion is not None and self.t_alive is not None:
            self.excursion.pair(self.t() - PAIR_AFTER_S, self.warmup_s)
        now = time.monotonic()
        for name, pid in procs.items():
            try:
                p = psutil.Process(pid)
                if p.status() == psutil.STATUS_ZOMBIE:  # exited, not yet reaped: RSS 0, no sample of the process
                    continue
                ct, rss = p.cpu_times(), p.memory_info().rss / 1e6
            except psutil.Error:
                continue
            cpu = ct.user + ct.system
            rows = self.procs.setdefault(name, [])
            prev = rows[-1] if rows else None
            pct = 100.0 * (cpu - prev[3]) / (now - prev[4]) if prev and now > prev[4] else 0.0
            rows.append([round(self.t(), 3), round(pct, 1), round(rss, 2), cpu, now])
            if self.t_alive is not None and now - self.t_alive >= self.warmup_s:
                if name not in self.cpu_window:
                    self.rss_warm[name] = rss
                    self.cpu_window[name] = (now, cpu, now, cpu)
                t0, c0, _, _ = self.cpu_window[name]
                self.cpu_window[name] = (t0, c0, now, cpu)

    def run_sampler(self, procs: Callable[[], dict[str, int]]) -> threading.Thread:
        def loop() -> None:
            while not self._stop.wait(self.sample_s):
                self.sample(procs())

        th = threading.Thread(target=loop, name="soak-sampler", daemon=True)
        th.start()
        return th

    def stop(self) -> None:
        self._stop.set()
        if self.excursion is not None and self.t_alive is not None:
            self.excursion.pair(self.t(), self.warmup_s)


class ExcursionMeter:
    """The gripper's excursion over a soak (:mod:`deploy.report.excursion`): every ground-truth sample paired with
    the newest reference computed before it, kept per minute of the run (``t``: seconds since every node was
    alive) as the largest error, its largest z part and the base's largest true speed, and every error of the
    steady window for its median (the steady error of the bound). Fed from the bus's callbacks, paired from the
    sampler's thread: what arrived up to ``PAIR_AFTER_S`` ago, so a reference a little behind its truth is in."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self._truth: list[tuple[float, float, int, list[float], float]] = []  #: t, stamp, inc, r_g, |v_b|
        self._refs: list[tuple[float, list[float]]] = []  #: t_plant, r_dg
        self._first: dict[int, float] = {}
        self.minutes: dict[int, dict] = {}  #: minute -> {"e", "e_z", "v", "n"}
        self.errors: list[float] = []  #: every error of the steady window [m]
        self.errors_z: list[float] = []

    def truth(self, t: float, m) -> None:
        with self.lock:
            self._truth.append((t, m.stamp, m.inc, m.r_g.tolist(), float(np.hypot(*m.v_b))))

    def ref(self, m) -> None:
        with self.lock:
            self._refs.append((m.t_plant, m.r_dg.tolist()))

    def pair(self, until: float, warmup_s: float) -> None:
        """Pair the truth received up to ``until`` [s of the run]; keep the references a later truth may need."""
        with self.lock:
            k = next((i for i, r in enumerate(self._truth) if r[0] > until), len(self._truth))
            done, self._truth = self._truth[:k], self._truth[k:]
            refs = list(self._refs)
        if not done:
            return
        speed = {r[0]: r[4] for r in done}
        for smp in ex.pair([r[:4] for r in done], refs, self._first):
            if smp.t < warmup_s:
                continue
            mk = self.minutes.setdefault(int(smp.t // 60.0), {"e": 0.0, "e_z": 0.0, "v": 0.0, "n": 0})
            mk["e"], mk["e_z"] = max(mk["e"], smp.e), max(mk["e_z"], smp.e_z)
            mk["v"], mk["n"] = max(mk["v"], speed[smp.t]), mk["n"] + 1
            self.errors.append(smp.e)
            self.errors_z.append(smp.e_z)
        last = done[-1][1]
        with self.lock:  # the newest reference before the last truth paired stays: the next truth may pair with it
            keep = next((i for i in range(len(self._refs) - 1, -1, -1) if self._refs[i][0] <= last), 0)
            self._refs = self._refs[keep:]


# ---------------------------------------------------------------- the run

def soak(opts: SoakOptions, echo: Callable[[str], None] | None = None) -> dict:
    """Floors, the system, floors; returns the report (:func:`analyse`), with ``report["passed"]``."""
    from deploy.run import floors as fl
    from deploy.run.launcher import Launcher, RunOptions
    from deploy.run.process import TUNING_ENV
    from deploy.run.topology import UNWATCHED, accepts
    from deploy.scenarios import is_file_arg, resolve

    echo = echo or (lambda s: print(s, flush=True))
    tmp = None  # a scenario file of our own, only with --pid-trigger; removed when the soak ends
    arg = opts.scenario
    if opts.pid_trigger is not None:
        tmp = tempfile.TemporaryDirectory(prefix="remanip-soak-")
        arg = str(scenario_file(opts.scenario, {"arm": {"pid_trigger": opts.pid_trigger}}, Path(tmp.name)))
    elif is_file_arg(arg):
        arg = str(Path(arg).resolve())
    sc = resolve(arg)
    spin = (opts.tune or {}).get("spin_s")
    load0 = os.getloadavg()
    floors: dict[str, list] = {"loop": [], "pingpong": []}
    fs = opts.floor_seconds()

    def run_floors(side: str) -> None:
        if not opts.floors:
            return
        echo(f"soak: floors {side} the run ({fs:g} s bare 1 kHz loop, {fs:g} s zenoh ping-pong)")
        floors["loop"].append(fl.run_loop(fs, spin, opts.rt))
        floors["pingpong"].append(fl.run_pingpong(fs, opts.lowlatency, spin_s=spin, rt=opts.rt,
                                                  overrides=(opts.tune or {}).get("zenoh")))

    run_floors("before")
    old_env = os.environ.get(TUNING_ENV)
    if opts.tune:
        os.environ[TUNING_ENV] = json.dumps(opts.tune)
    ropts = RunOptions(scenario_arg=arg, duration=opts.duration, record=opts.record, rt=opts.rt, port=opts.port,
                       lowlatency=opts.lowlatency, two_host=opts.two_host, status_every=max(10.0, opts.duration / 6),
                       bus=opts.bus)
    try:
        launcher = Launcher(sc, ropts, echo)
        nodes = [c.name for c in launcher.children  # what publishes health: not the recorder, routers, gateway
                 if c.spec.role not in (*UNWATCHED, "gateway")]
        routers = [c for c in launcher.children if c.spec.role == "router"]
        held: dict = {}

        def procs() -> dict[str, int]:
            out = {c.name: c.proc.pid for c in launcher.children if c.proc is not None and c.proc.poll() is None}
            out["soak"] = os.getpid()
            return out

        def watch() -> None:
            # a router profile's clients fail at once without their router (two_host/node.json5): the soak's own
            # session opens once the launcher's routers accept connections, as the launcher's does
            t0 = time.monotonic()
            while not all(accepts(c.spec.ready_port) for c in routers):
                if time.monotonic() - t0 > ropts.startup_timeout:
                    return
                time.sleep(0.05)
            held["bus"] = launcher.topo.launcher_bus.open(_wall(), "soak")
            held["watcher"] = Watcher(held["bus"], nodes, opts.warmup_s, opts.sample_s,
                                      Progress(sc.path.arc_length, sc.repeat))
            held["watcher"].run_sampler(procs)

        opener = threading.Thread(target=watch, name="soak-open", daemon=True)
        if routers:
            opener.start()  # while launcher.run() (in this thread: it handles the signals) starts them
        else:
            watch()
        outcome = launcher.run()
        if routers:
            opener.join(timeout=ropts.startup_timeout)
        if "watcher" not in held:
            from common.errors import BusError

            raise BusError("soak: could not open its session on the run's bus (routers not accepting)")
        bus, watcher = held["bus"], held["watcher"]
        watcher.stop()
        # the end of the run: launcher.run() returns after the staged stop (and, recording, the summary: seconds)
        t_end = min(watcher.t(), outcome.wall_s) if outcome.wall_s > 0 else watcher.t()
        missed_health = bus.link_counts()
        bus.close()
    finally:
        if tmp is not None:
            tmp.cleanup()
        if opts.tune:
            if old_env is None:
                os.environ.pop(TUNING_ENV, None)
            else:
                os.environ[TUNING_ENV] = old_env
    children = {c.name: {"returncode": c.poll(), "restarts": c.restarts, "killed": c.killed}
                for c in launcher.children}
    run_floors("after")
    report = analyse(opts, sc, watcher, outcome, children, floors, t_end, missed_health)
    report["environment"] = {"load_before": load0, "load_after": os.getloadavg(), "cpus": os.cpu_count(),
                             "python": sys.version.split()[0], "platform": sys.platform}
    report["options"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()}
    report["options"]["floor_s"] = fs
    return report


def _wall():
    from common.clock import WallClock

    return WallClock()
