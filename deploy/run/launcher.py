"""``remanip run``: the distributed system, supervised (docs/design.md, "One node, two ways to run it").

The launcher starts the processes of :mod:`deploy.run.topology` (routers, the telemetry bridge, then
plant, arm and base, each ``remanip <kind>`` in its own session and process group, killed by the
kernel if the launcher dies), watches them over its own Zenoh session (liveliness tokens, the
gripper reference and the ground truth), and stops them when the path is done, when the duration
runs out, on Ctrl-C / SIGTERM, or when one of them dies (unless the restart policy restarts it).

Stop order, by the stages of :data:`deploy.run.topology.STAGE`: arm and base first (their final safe commands:
brakes, zero velocity), then the plant (brakes, base to rest), then the telemetry bridge (it flushes and closes the
.rrd) and the gateway, then the bus recorder alone (it closes ``bus.mcap``), then routers. Each stage gets SIGTERM,
then SIGKILL after ``stop_timeout``; leftovers in a child's process group are killed too. Then ``summary.json`` is
written from the recording (:func:`deploy.report.summary.finish_recording`).

While it runs, the launcher keeps a run file (:mod:`deploy.run.runfile`) from which the tools that join a
running system (``remanip telemetry``, ``topic``, ``top``, ``fault inject``) take its ports.

Exit codes (:data:`EXIT_CODES`): 0 the path was completed (a ``repeat`` scenario: ran its duration),
or the run was stopped by Ctrl-C / SIGTERM and shut down cleanly; 1 the path was not completed within
the duration; 2 a usage error (from the CLI); 3 a process died, did not come alive within
``startup_timeout``, or had to be killed; 130 a second Ctrl-C forced the launcher out (children killed).
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from common.clock import WallClock
from common.scenario import Scenario
from deploy.factory import SETTLE_S
from deploy.run import runfile
from deploy.run.child import describe_exit, group_alive, stop_stage
from deploy.run.options import RunOptions
from deploy.run.process import BusOptions
from deploy.run.topology import NODES, UNWATCHED, Child, Topology, accepts

EXIT_OK, EXIT_NOT_COMPLETED, EXIT_USAGE, EXIT_CHILD, EXIT_FORCED = 0, 1, 2, 3, 130
EXIT_CODES = {EXIT_OK: "completed, or stopped by the user and shut down cleanly",
              EXIT_NOT_COMPLETED: "the path was not completed within the duration",
              EXIT_USAGE: "usage error (bad scenario, option, no display for --viewer spawn)",
              EXIT_CHILD: "a process died, did not come alive in time, or had to be killed",
              EXIT_FORCED: "a second Ctrl-C: children killed without a clean stop"}
RESTART = ("never", "on-failure", "always")


@dataclass
class Outcome:
    code: int
    reason: str
    completed: bool = False
    t_plant: float | None = None
    wall_s: float = 0.0
    summary: dict = field(default_factory=dict)
    died: list[str] = field(default_factory=list)


class Launcher:
    """Start, watch and stop one distributed run; :meth:`run` returns the :class:`Outcome`."""

    def __init__(self, scenario: Scenario, opts: RunOptions, echo: Callable[[str], None] | None = None) -> None:
        self.sc, self.opts = scenario, opts
        self.echo = echo or (lambda s: print(s, flush=True))
        self.tty = sys.stdout.isatty()
        self.topo = Topology.make(opts)
        if opts.record is not None:
            opts.record.mkdir(parents=True, exist_ok=True)
            self.log_dir = opts.record / "logs"
            self.log_dir.mkdir(exist_ok=True)
            self._tmp = None
        else:
            self._tmp = tempfile.mkdtemp(prefix="remanip-run-")
            self.log_dir = Path(self._tmp)
        self.children = [Child(s, self.log_dir) for s in self.topo.specs]
        self.stop_event = threading.Event()
        self.stop_signal: str | None = None
        self.bus = None
        self._listening: set[str] = set()  #: gateways seen accepting on their public port (:meth:`_alive`)

    # ---------------------------------------------------------------- life cycle
    def run(self) -> Outcome:
        old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            runfile.write(self.opts.robot, self.topo.attach_args(), self.topo.ports, self.opts.scenario_arg,
                          self.topo.kind, public=self.topo.public_endpoint())
            out = self._run()
        finally:
            self._stop_all()
            runfile.remove(self.opts.robot)
            if self.bus is not None:
                self.bus.close()
            for sig, handler in old.items():
                signal.signal(sig, handler)
        if self.opts.record is not None and (self.opts.record / "telemetry.rrd").is_file():
            from deploy.report.summary import finish_recording

            out.summary = finish_recording(self.opts.record, self.sc, out.wall_s)
        if any(c.killed for c in self.children) and out.code == EXIT_OK:
            out.code, out.reason = EXIT_CHILD, out.reason + "; a process had to be killed"
        if self._tmp is not None and out.code == EXIT_OK:
            shutil.rmtree(self._tmp, ignore_errors=True)
        elif self._tmp is not None:
            self.echo(f"logs kept in {self._tmp}")
        return out

    def _on_signal(self, signum: int, _frame: object) -> None:
        if self.stop_event.is_set():
            self.echo(f"\nsecond {signal.Signals(signum).name}: killing every process now")
            for c in self.children:
                c.signal_group(signal.SIGKILL)
            os._exit(EXIT_FORCED)
        self.stop_signal = signal.Signals(signum).name
        self.stop_event.set()

    def _interrupted(self) -> bool:
        return self.stop_event.is_set()

    def _run(self) -> Outcome:
        o, topo = self.opts, self.topo
        # a temporary log directory is removed after a clean run: it is named only when it is kept (at the end)
        logs = f"; logs in {self.log_dir}" if self._tmp is None else ""
        self.echo(f"remanip run: scenario {self.sc.name}, robot {o.robot}, {topo.describe()}{logs}")
        routers = [c for c in self.children if c.spec.role == "router"]
        for c in routers:
            c.start()
        t0 = time.monotonic()
        for c in routers:  # clients fail at once without their router: wait until it accepts connections
            while not accepts(c.spec.ready_port):
                if self._interrupted():
                    return Outcome(EXIT_OK, f"stopped by {self.stop_signal} during start-up")
                if c.poll() is not None:
                    return self._died([c], during="start-up")
                if time.monotonic() - t0 > o.startup_timeout:
                    return Outcome(EXIT_CHILD, f"{c.name} not listening after {o.startup_timeout:g} s", died=[c.name])
                time.sleep(0.05)
        self.bus = topo.launcher_bus.open(WallClock(), "launcher")
        for c in self.children:
            if c.spec.role != "router":
                c.start()
        t0 = time.monotonic()
        want = [c.name for c in self.children if c.spec.role not in UNWATCHED]
        shown: set[str] = set()
        while not set(want) <= shown:
            if self._interrupted():
                return Outcome(EXIT_OK, f"stopped by {self.stop_signal} during start-up")
            dead = self._dead()
            if dead:
                return self._died(dead, during="start-up")
            alive = self._alive()
            for c in self.children:
                if c.name in alive and c.name not in shown:
                    shown.add(c.name)
                    log = f" log {c.log}" if self._tmp is None else ""
                    self.echo(f"  {c.name:9s} alive   pid {c.proc.pid:<7d}{log}".rstrip())
            if time.monotonic() - t0 > o.startup_timeout:
                missing = sorted(set(want) - shown)
                return Outcome(EXIT_CHILD, f"{', '.join(missing)} not alive after {o.startup_timeout:g} s",
                               died=missing)
            time.sleep(0.05)
        self.echo(f"all alive after {time.monotonic() - t0:.1f} s; attach a viewer: "
                  f"{topo.attach_hint(o.scenario_arg, o.rerun_port)}")
        if topo.public_endpoint():
            self.echo(f"any Zenoh client, default configuration: connect to {topo.public_endpoint()} "
                      f"(remanip/{o.robot}/**, read-only)")
        if o.viewer == "serve":
            self.echo(f"viewer: rerun --connect rerun+http://127.0.0.1:{o.rerun_port}/proxy")
        return self._supervise()

    def _supervise(self) -> Outcome:
        o, bus = self.opts, self.bus
        duration = o.duration if o.duration is not None else self.sc.duration
        ref, truth = bus.latest("arm/gripper_ref"), bus.latest("plant/truth")
        every = o.status_every if o.status_every is not None else (0.5 if self.tty else 5.0)
        wall0 = time.monotonic()
        next_status, t_done, down = wall0, None, set()
        while True:
            now = time.monotonic()
            if self._interrupted():
                out = Outcome(EXIT_OK, f"stopped by {self.stop_signal}")
                break
            dead = self._dead()
            if dead:
                dead = [c for c in dead if not self._restart(c)]
                if dead:
                    out = self._died(dead, during="the run")
                    break
            if ref.value is not None and ref.value.done and not self.sc.repeat and t_done is None:
                t_done = now
            if t_done is not None and now - t_done >= SETTLE_S:
                out = Outcome(EXIT_OK, "path completed", completed=True)
                break
            if now - wall0 >= duration:
                out = (Outcome(EXIT_OK, f"ran the duration, {duration:g} s (repeat scenario)") if self.sc.repeat
                       else Outcome(EXIT_NOT_COMPLETED, f"path not completed within {duration:g} s"))
                break
            alive = self._alive()
            for c in self.children:
                if c.spec.role not in UNWATCHED and (c.name in alive) == (c.name in down):
                    (down.discard if c.name in alive else down.add)(c.name)
                    self._line(f"{c.name}: liveliness {'back' if c.name in alive else 'LOST (frozen or cut off?)'}")
            if now >= next_status:
                next_status = now + every
                self._status(ref.value, truth.value, down)
            time.sleep(0.05)
        if self.tty:
            sys.stdout.write("\n")
        out.wall_s = time.monotonic() - wall0
        out.t_plant = truth.value.t if truth.value is not None else None
        return out

    # ---------------------------------------------------------------- status
    def _status(self, ref, truth, down: set[str]) -> None:
        if truth is None:
            parts = ["t --  (no ground truth yet)"]
        else:
            parts = [f"t {truth.t:7.2f} s"]
        if ref is not None:
            parts += [f"s {ref.s:5.3f}", f"C {ref.C:4.2f}"]
            if truth is not None:
                e = math.dist(ref.r_dg.tolist(), truth.r_g.tolist())
                parts.append(f"|e| {1e3 * e:5.1f} mm")
        else:
            parts.append("s --  C --  (no gripper reference yet)")
        if truth is not None:
            parts.append(f"|v_b| {math.hypot(*truth.v_b.tolist()):5.3f} m/s")
            if self.sc.obstacles:
                parts.append(f"clearance {truth.clearance:5.2f} m")
        if down:
            parts.append(f"DOWN: {', '.join(sorted(down))}")
        line = "  ".join(parts)
        if self.tty:
            sys.stdout.write("\r" + line.ljust(100))
            sys.stdout.flush()
        else:
            self.echo(line)

    def _line(self, text: str) -> None:
        self.echo(("\n" if self.tty else "") + text)

    # ---------------------------------------------------------------- failures
    def _alive(self) -> set[str]:
        """The children up now: a node or bridge by its liveliness token, the gateway by its public port accepting
        (its token may be refused by a secured router's access control)."""
        alive = set(self.bus.alive_nodes())
        for c in self.children:
            if c.spec.role != "gateway" or not c.running():
                self._listening.discard(c.name)
            elif c.name in self._listening or accepts(c.spec.ready_port):
                # probed until it first accepts, then by its process alone: a bare TCP connection every 50 ms
                # kept a TLS endpoint's accept path busy (a client's first link took 8.6 s)
                self._listening.add(c.name)
                alive.add(c.name)
        return alive

    def _dead(self) -> list[Child]:
        return [c for c in self.children if c.poll() is not None]

    def _restart(self, c: Child) -> bool:
        code = c.poll()
        policy = self.opts.restart
        if policy == "never" or (policy == "on-failure" and code == 0) or c.restarts >= self.opts.max_restarts:
            return False
        c.restarts += 1
        self._line(f"{c.name} {describe_exit(code)}: restarting ({c.restarts}/{self.opts.max_restarts}, "
                   f"policy {policy})")
        c.start()
        return True

    def _died(self, dead: list[Child], during: str) -> Outcome:
        for c in dead:
            self._line(f"{c.name} {describe_exit(c.poll())} during {during}; last lines of {c.log}:")
            for ln in c.tail():
                self.echo(f"    | {ln}")
        return Outcome(EXIT_CHILD, f"{', '.join(c.name for c in dead)} died during {during}",
                       died=[c.name for c in dead])

    # ---------------------------------------------------------------- stopping
    def _stop_all(self) -> None:
        for stage in sorted({c.spec.stage for c in self.children}):
            self._stop_stage([c for c in self.children if c.spec.stage == stage])
        for c in self.children:  # anything a child left in its process group
            if c.proc is not None and group_alive(c.proc.pid):
                c.signal_group(signal.SIGKILL)

    def _stop_stage(self, group: list[Child]) -> None:
        def on_kill(c: Child) -> None:
            self.echo(f"{c.name} did not stop within {self.opts.stop_timeout:g} s of SIGTERM: SIGKILL")
            c.killed = True

        stop_stage(group, self.opts.stop_timeout, on_kill)


def run(scenario: Scenario, opts: RunOptions, echo: Callable[[str], None] | None = None) -> Outcome:
    """Start, supervise and stop the distributed system of ``scenario``; see :class:`Launcher`."""
    if opts.restart not in RESTART:
        raise ValueError(f"restart policy must be one of {RESTART}, got {opts.restart!r}")
    return Launcher(scenario, opts, echo).run()


__all__ = ["BusOptions", "EXIT_CODES", "NODES", "Launcher", "Outcome", "RunOptions", "run"]
