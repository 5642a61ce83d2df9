"""One node as one OS process: ``remanip plant|arm|base|telemetry`` and ``remanip router``.

The process shell around a node (docs/design.md, "One node, two ways to run it"; "Safety behaviour"):

1. a :class:`~common.clock.WallClock` and a :class:`~common.zenoh_bus.ZenohBus` (which declares the
   liveliness token ``remanip/<robot>/alive/<node>`` as it opens);
2. the node, built by :func:`deploy.factory.make_node` (the code path ``simulate`` uses) or, for the
   telemetry bridge, by the caller;
3. optionally (``--rt``), affinity, SCHED_FIFO and mlockall via :mod:`rt_arm.realtime`;
4. the token ``remanip/<robot>/ready/<node>`` (:class:`ReadyBarrier`), and optionally a wait until named
   peers are ready too, so the loops of a run start together;
5. :func:`common.node.run_wall` until SIGINT / SIGTERM or the duration; ``run_wall`` calls
   ``node.stop()`` on the way out (the final safe command: brakes, zero velocity), then the bus
   lingers :data:`LINGER_S` so that command leaves, and closes; exit status 0.

A second SIGINT / SIGTERM while shutting down exits at once (status 130). Nothing here knows which
node it runs: the node's behaviour is the node's.

``die_with_parent``: the kernel sends this process SIGTERM when the process that started it dies
(``prctl(PR_SET_PDEATHSIG)``), so a launcher killed with SIGKILL leaves no orphan loops behind.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from common.clock import WallClock
from common.errors import BusError
from common.node import Node, run_wall
from common.zenoh_config import DEFAULT_PORT
from deploy.run.options import LOOP_PRIORITY

ZENOH_DIR = Path(__file__).parent / "zenoh"  #: the shipped JSON5 profiles
LINGER_S = 0.1  #: [s] between the final safe command and closing the session
PR_SET_PDEATHSIG = 1
EXIT_FORCED = 130
#: environment variable with tuning overrides for measurement runs (``remanip soak --tune``, docs/performance.md):
#: a JSON map with any of ``spin_s`` [s] (WallClock.spin_s), ``gc_in_slack`` (bool, run_wall), ``protect``
#: (bool, run_wall: the fast task's ticks kept clear of the slower tasks), ``protect_answer`` (bool, run_wall: the
#: slower tasks start after a periodic message's answer, not across it), ``zenoh`` (zenoh config path -> value,
#: applied to every session opened through BusOptions) and ``cpus`` (node name -> CPU list: affinity, with or
#: without --rt); the launcher's children inherit it
TUNING_ENV = "REMANIP_TUNING"
#: the keys :data:`TUNING_ENV` may hold
TUNING_KEYS = ("spin_s", "gc_in_slack", "protect", "protect_answer", "zenoh", "cpus")

log = logging.getLogger("remanip.process")


def tuning() -> dict:
    """The overrides of :data:`TUNING_ENV` (empty when unset); raises BusError when it is not a JSON map."""
    text = os.environ.get(TUNING_ENV, "")
    if not text:
        return {}
    try:
        t = json.loads(text)
    except ValueError as e:
        raise BusError(f"{TUNING_ENV} is not JSON: {e}") from None
    if not isinstance(t, dict) or set(t) - set(TUNING_KEYS):
        raise BusError(f"{TUNING_ENV} must be a JSON map of {', '.join(TUNING_KEYS)}; got {text!r}")
    return t


def say(name: str, text: str) -> None:
    """One status line on stderr, prefixed with the process's name."""
    print(f"{name}: {text}", file=sys.stderr, flush=True)


def resolve_profile(name_or_file: str | Path) -> Path:
    """A Zenoh JSON5 profile: a file path, or a shipped name under deploy/run/zenoh (``two_host/router_rt``...)."""
    p = Path(name_or_file)
    if p.is_file():
        return p
    shipped = ZENOH_DIR / (str(name_or_file) if str(name_or_file).endswith(".json5") else f"{name_or_file}.json5")
    if shipped.is_file():
        return shipped
    names = sorted(str(f.relative_to(ZENOH_DIR).with_suffix("")) for f in ZENOH_DIR.rglob("*.json5"))
    raise BusError(f"no zenoh profile {name_or_file!r}: not a file, not a shipped profile "
                   f"(shipped: {', '.join(names) or 'none'})")


@dataclass(frozen=True)
class BusOptions:
    """Where a process's Zenoh session goes (see :class:`~common.zenoh_bus.ZenohBus`).

    No ``profile``, ``listen`` or ``connect``: the default loopback mesh starting at ``port``.
    """

    robot: str = "xr4000"
    profile: str | None = None
    port: int = DEFAULT_PORT
    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] | None = None
    lowlatency: bool = False

    def open(self, clock: WallClock, node: str):
        """Open the :class:`~common.zenoh_bus.ZenohBus` of ``node``; raises BusError."""
        from common.zenoh_bus import ZenohBus

        profile = resolve_profile(self.profile) if self.profile else None
        return ZenohBus(clock, node, robot=self.robot, profile=profile, listen=self.listen, connect=self.connect,
                        port=self.port, lowlatency=self.lowlatency, overrides=tuning().get("zenoh"))

    def argv(self) -> list[str]:
        """The same options as command-line arguments of ``remanip plant|arm|base|telemetry``."""
        out = ["--robot", self.robot, "--port", str(self.port)]
        if self.profile:
            out += ["--zenoh", str(self.profile)]
        for ep in self.listen or ():
            out += ["--listen", ep]
        for ep in self.connect or ():
            out += ["--connect", ep]
        if self.lowlatency:
            out.append("--lowlatency")
        return out


@dataclass(frozen=True)
class RtOptions:
    """``--rt``: SCHED_FIFO at ``priority``, pinned to ``cpus`` (None: any), memory locked."""

    priority: int = LOOP_PRIORITY
    cpus: tuple[int, ...] | None = None
    lock_memory: bool = True


class Stopper:
    """SIGINT / SIGTERM handlers that set :attr:`event`; a second signal exits at once (status 130)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.event = threading.Event()
        self.signal: str | None = None
        self._old: dict[int, object] = {}

    def install(self) -> Stopper:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: object) -> None:
        if self.event.is_set():
            say(self.name, f"second {signal.Signals(signum).name} while stopping: exiting now")
            os._exit(EXIT_FORCED)
        self.signal = signal.Signals(signum).name
        self.event.set()

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)  # type: ignore[arg-type]
        self._old.clear()


def die_with_parent(parent_pid: int) -> None:
    """Ask the kernel for SIGTERM when the parent dies; exit now if it already has (Linux only)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except OSError:  # pragma: no cover - no libc: the launcher's process-group kill remains
            pass
    if os.getppid() != parent_pid:
        raise SystemExit(0)  # the launcher is gone already: nothing to run for


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")


def apply_rt(name: str, rt: RtOptions) -> None:
    """Affinity, SCHED_FIFO, mlockall (rt_arm.realtime); each refusal is one notice, never fatal.

    ``sched_setscheduler`` and ``sched_setaffinity`` act on the calling thread only, and the transport's
    threads (where a message-triggered task such as the arm's PID runs) exist already: the same policy
    and CPUs are then given to every other thread of the process (threads made later inherit them).
    """
    from rt_arm.realtime import apply_realtime, current_state

    notices = apply_realtime(rt.priority, rt.cpus, rt.lock_memory, warn=False)
    for n in notices:
        say(name, f"notice: {n}")
    if not any(n.startswith("SCHED_FIFO") for n in notices):
        n_threads = _all_threads(rt)
        say(name, f"real-time set-up: {current_state()}, {n_threads} transport threads too")
    else:
        say(name, f"real-time set-up: {current_state()}")


def _other_threads() -> list[int]:
    """Native ids of this process's threads but the calling one (empty where /proc is not there)."""
    me = threading.get_native_id()
    try:
        return [int(t) for t in os.listdir("/proc/self/task") if int(t) != me]
    except OSError:  # pragma: no cover - not Linux
        return []


def pin(name: str, cpus: Iterable[int]) -> None:
    """``--cpus`` without ``--rt`` (and ``REMANIP_TUNING`` ``cpus``): pin this process to ``cpus``, the calling thread
    and every other thread that exists (the transport's; threads made later inherit it); one line says how."""
    from rt_arm.realtime import set_affinity

    want = sorted(set(cpus))
    notice = set_affinity(want)
    if notice is None:
        for tid in _other_threads():
            try:
                os.sched_setaffinity(tid, want)
            except OSError:  # a thread that ended meanwhile
                continue
    say(name, f"affinity {want}: {notice or 'granted'}")


def _all_threads(rt: RtOptions) -> int:
    """Give every other thread of this process the main thread's SCHED_FIFO priority (and CPUs); returns how many."""
    n = 0
    for tid in _other_threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(rt.priority))
            if rt.cpus is not None:
                os.sched_setaffinity(tid, set(rt.cpus))
            n += 1
        except (OSError, ValueError):  # a thread that ended meanwhile
            continue
    return n


def serve_node(name: str, build: Callable[[WallClock, object], Node], bus_opts: BusOptions,
               duration: float | None = None, wait_for: Iterable[str] = (), rt: RtOptions | None = None,
               gc_in_slack: bool = True, parent_pid: int | None = None, alias: str | None = None,
               stopped_note: str = "final safe command sent", cpus: tuple[int, ...] | None = None) -> int:
    """Run the node ``build(clock, bus)`` as this process until a signal or ``duration`` [s]; returns 0.

    ``rt``: the real-time set-up (:func:`apply_rt`, with its CPUs); else ``cpus``: only pin to them (:func:`pin`).

    ``alias``: in the default mesh, when ``name``'s port is taken (that member runs already), join as
    ``alias``, a non-member that connects to every member (a second telemetry bridge attaching).
    Raises BusError when the bus cannot open (a port in use, a bad profile).
    """
    stopper = Stopper(name).install()
    if parent_pid is not None:
        die_with_parent(parent_pid)
    tune = tuning()
    clock = WallClock(tune["spin_s"]) if "spin_s" in tune else WallClock()
    gc_in_slack = bool(tune.get("gc_in_slack", gc_in_slack))
    protect = bool(tune.get("protect", True))
    protect_answer = bool(tune.get("protect_answer", True))
    try:
        bus = bus_opts.open(clock, name)
    except BusError as e:
        if alias is None or bus_opts.profile or bus_opts.listen is not None or bus_opts.connect is not None:
            raise
        say(name, f"cannot take the {name} place of the mesh ({e}); joining as {alias}")
        bus = bus_opts.open(clock, alias)
    barrier = None
    try:
        node = build(clock, bus)
        if rt is not None:
            apply_rt(name, rt)
        elif cpus is not None:
            pin(name, cpus)
        if name in tune.get("cpus", {}):
            pin(name, tune["cpus"][name])
        peers = sorted(set(wait_for) - {name})
        barrier = ReadyBarrier(bus, bus_opts.robot, bus.node)
        say(name, f"alive as remanip/{bus_opts.robot}/alive/{name} (pid {os.getpid()})"
            + (f", waiting for {', '.join(peers)} to be ready" if peers else ""))
        while peers and not stopper.event.is_set():
            if barrier.wait(peers, timeout=0.2):
                break
        if stopper.event.is_set():
            say(name, f"stopped by {stopper.signal} before starting")
            return 0
        say(name, "running" + (f" for {duration:g} s" if duration else " (Ctrl-C or SIGTERM stops)"))
        wall0 = time.monotonic()
        run_wall(node, clock, stopper.event, gc_in_slack=gc_in_slack, duration=duration,  # node.stop() inside
                 protect=protect, protect_answer=protect_answer)
        why = f"by {stopper.signal}" if stopper.signal else "at the end of its duration"
        say(name, f"stopped {why} after {time.monotonic() - wall0:.1f} s: {stopped_note}")
        time.sleep(LINGER_S)
    finally:
        if barrier is not None:
            barrier.close()
        _close(name, bus)
        stopper.restore()
    return 0


class ReadyBarrier:
    """The liveliness token ``remanip/<robot>/ready/<node>``, declared once the node is built and set up (after
    ``--rt``'s mlockall, which takes a while), and a watch on the others' ready tokens
    (:class:`common.zenoh_bus.Tokens`).

    ``--wait-for`` waits on these rather than on the ``alive`` tokens the bus declares as it opens, so every loop
    starts within a few milliseconds of the others: the plant does not integrate gravity on an arm whose
    controller is still locking its memory.
    """

    def __init__(self, bus, robot: str, node: str) -> None:
        from common.zenoh_bus import Tokens

        self._ready = Tokens(bus.session, robot, "ready")
        self._token = bus.session.liveliness().declare_token(f"remanip/{robot}/ready/{node}")

    def wait(self, names: Iterable[str], timeout: float) -> bool:
        """Whether all ``names`` are ready, waiting up to ``timeout`` [s]."""
        return self._ready.wait(names, timeout)

    def close(self) -> None:
        """Undeclare the watch and the token."""
        self._ready.close()
        try:
            self._token.undeclare()
        except Exception:  # noqa: BLE001 - already gone with the session: nothing to release
            pass


def _close(name: str, bus) -> None:
    """Close the bus; if that fails, exit at once rather than risk a hang at interpreter exit."""
    try:
        bus.close()
    except Exception as e:  # a transport error on the way out: nothing left to save, the safe command went
        say(name, f"closing the bus failed ({type(e).__name__}: {e}); exiting now")
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(1)


def serve_kind(kind: str, scenario, bus_opts: BusOptions, **kw) -> int:
    """:func:`serve_node` for a plant, arm or base node of ``scenario`` (built by deploy.factory.make_node)."""
    from deploy.factory import make_node

    return serve_node(kind, lambda clock, bus: make_node(kind, clock, bus, scenario), bus_opts, **kw)


def serve_router(profile: str, listen: tuple[str, ...] | None = None, connect: tuple[str, ...] | None = None,
                 parent_pid: int | None = None, name: str = "router", lowlatency: bool = False,
                 rt_priority: int | None = None) -> int:
    """A Zenoh router (zenoh-python in router mode, for hosts without a zenohd binary) until a signal; returns 0.

    ``rt_priority``: SCHED_FIFO at that priority before the session opens, so that every Zenoh thread (created
    by the open) inherits it (a notice where not permitted)."""
    import zenoh

    from common.zenoh_config import zenoh_config

    stopper = Stopper(name).install()
    if parent_pid is not None:
        die_with_parent(parent_pid)
    if rt_priority is not None:
        from rt_arm.realtime import set_fifo

        notice = set_fifo(rt_priority)
        if notice:
            say(name, notice)
    cfg = zenoh_config(resolve_profile(profile), listen, connect, lowlatency=lowlatency)
    mode = cfg.get_json("mode").strip('"')
    if mode != "router":
        raise BusError(f"{profile}: mode is {mode!r}, a router profile needs mode: \"router\"")
    try:
        session = zenoh.open(cfg)
    except Exception as e:
        raise BusError(f"{name}: cannot open the zenoh router: {e}") from None
    try:
        say(name, f"routing (zid {session.info.zid()}), listen {cfg.get_json('listen/endpoints')}, "
            f"connect {cfg.get_json('connect/endpoints')} (pid {os.getpid()})")
        while not stopper.event.is_set():  # polled: a signal handler must never wait on a lock the loop holds
            time.sleep(0.1)
        say(name, f"stopped by {stopper.signal}")
    finally:
        session.close()
        stopper.restore()
    return 0
