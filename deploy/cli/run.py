"""The distributed system's commands: ``remanip plant|arm|base|telemetry|router|run``.

Registered on the main typer app by :func:`register` (deploy/cli/__init__.py calls it). Each command is a thin
shell over :mod:`deploy.run.process` (one node as one process) or :mod:`deploy.run.launcher` (the whole run).
User errors print ``error: ...`` and exit 2 (``fail``); a process stopped by SIGINT / SIGTERM exits 0.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import typer

from common.errors import RemanipError
from common.zenoh_config import DEFAULT_PORT
from deploy.cli import switches
from deploy.run.options import LOOP_PRIORITY, RT_PRIORITY
from deploy.telemetry import RERUN_PORT

_SCENARIO = typer.Option("paper", "--scenario", "-s", help="Shipped scenario name or a TOML file.")
_ZENOH = typer.Option(None, "--zenoh", help="Zenoh JSON5 profile: a file or a shipped name (e.g. two_host/node). "
                      "Default: the loopback mesh from --port.")
_PORT = typer.Option(DEFAULT_PORT, "--port", help="First port of the loopback mesh (plant, arm, base, telemetry "
                     "listen on PORT..PORT+3).")
_JOIN_PORT = typer.Option(None, "--port", help="First port of the loopback mesh of the system to join.  [default: "
                          "the running system's, from the run file `remanip run` keeps (docs/messages.md, \"Joining "
                          f"from outside\"); else {DEFAULT_PORT}]", show_default=False)
_LISTEN = typer.Option(None, "--listen", help="Zenoh endpoint to listen on (repeatable; replaces the profile's).")
_CONNECT = typer.Option(None, "--connect", help="Zenoh endpoint to connect to (repeatable; replaces the profile's).")
_ROBOT = typer.Option("xr4000", "--robot", help="Robot name in the key expressions remanip/<robot>/...")
_DURATION = typer.Option(None, "--duration", help="Stop after this many seconds (default: until SIGINT/SIGTERM).")
_WAIT = typer.Option("", "--wait-for", help="Comma-separated nodes to wait for (liveliness) before starting.")
_LOWLAT = typer.Option(False, "--lowlatency", help="Zenoh low-latency transport (every process must agree).")
_SEED = typer.Option(None, "--seed", help="Noise seed (odometry, laser), >= 0.  [default: the scenario's]",
                     show_default=False)
_PARENT = typer.Option(None, "--parent-pid", hidden=True, help="Exit (SIGTERM) when this parent process dies.")
_VERBOSE = typer.Option(False, "--verbose", "-v", help="Log at INFO level.")


def _bus(robot: str, zenoh: str | None, port: int, listen, connect, lowlatency: bool):
    from deploy.run.process import BusOptions

    return BusOptions(robot=robot, profile=zenoh, port=port, listen=tuple(listen) if listen else None,
                      connect=tuple(connect) if connect else None, lowlatency=lowlatency)


def _seeded(sc, seed: int | None, fail):
    """The scenario with ``seed`` (None: as it is)."""
    import dataclasses

    if seed is None:
        return sc
    if seed < 0:
        fail("--seed must be >= 0")
    return dataclasses.replace(sc, seed=seed)


def _cpus(text: str) -> tuple[int, ...] | None:
    if not text:
        return None
    try:
        return tuple(int(c) for c in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"--cpus wants comma-separated CPU numbers, got {text!r}") from None


def register(app: typer.Typer, fail: Callable[..., None], load_scenario: Callable[[str], object]) -> None:
    """Add the distributed-system commands to ``app``."""

    def node_command(kind: str, what: str) -> None:
        def command(
            scenario: str = _SCENARIO, zenoh: str | None = _ZENOH, port: int = _PORT,
            listen: list[str] | None = _LISTEN, connect: list[str] | None = _CONNECT, robot: str = _ROBOT,
            duration: float | None = _DURATION, wait_for: str = _WAIT, lowlatency: bool = _LOWLAT,
            rt: bool = typer.Option(False, "--rt", help="SCHED_FIFO, CPU affinity, mlockall where permitted "
                                    "(a notice for each one that is not)."),
            rt_priority: int = typer.Option(LOOP_PRIORITY, "--rt-priority",
                                            help="SCHED_FIFO priority with --rt (1..99)."),
            cpus: str = typer.Option("", "--cpus", help="Pin the process (every thread) to these CPUs, e.g. 1 or "
                                     "0,1, with or without --rt (default: any CPU)."),
            seed: int | None = _SEED, parent_pid: int | None = _PARENT, verbose: bool = _VERBOSE,
        ) -> None:
            from deploy.run.process import RtOptions, serve_kind, setup_logging

            setup_logging(verbose)
            sc = _seeded(load_scenario(scenario), seed, fail)
            if duration is not None and not duration > 0:
                fail("--duration must be > 0 s")
            rto = RtOptions(priority=rt_priority, cpus=_cpus(cpus)) if rt else None
            try:
                code = serve_kind(kind, sc, _bus(robot, zenoh, port, listen, connect, lowlatency),
                                  duration=duration, wait_for=[w for w in wait_for.split(",") if w], rt=rto,
                                  cpus=_cpus(cpus), parent_pid=parent_pid)
            except RemanipError as e:
                fail(str(e))
            raise typer.Exit(code)

        command.__doc__ = (f"Run the {what} as its own process on the wall clock over Zenoh (liveliness token "
                           f"remanip/<robot>/alive/{kind}, health at 1 Hz). SIGINT/SIGTERM: final safe command, "
                           "exit 0.")
        app.command(name=kind)(command)

    node_command("plant", "simulated robot (sim_plant: arm dynamics, base, odometry, laser, ground truth)")
    node_command("arm", "real-time arm controller (rt_arm: 1 kHz joint PID, 65 Hz gripper control)")
    node_command("base", "base controller (base_host: behaviours and arbitration at 2 Hz)")

    @app.command()
    def telemetry(
        scenario: str = _SCENARIO,
        save: Path | None = typer.Option(None, "--save", help="Write the telemetry to this .rrd file."),
        serve: bool = typer.Option(False, "--serve", help="Serve gRPC for a remote viewer (rerun --connect ...)."),
        spawn: bool = typer.Option(False, "--spawn", help="Spawn a local Rerun viewer (needs a display)."),
        rerun_port: int = typer.Option(RERUN_PORT, "--rerun-port", help="Port of the Rerun gRPC server / viewer."),
        bind: str = typer.Option("127.0.0.1", "--bind", help="Address the --serve gRPC server binds to."),
        zenoh: str | None = _ZENOH, port: int | None = _JOIN_PORT, listen: list[str] | None = _LISTEN,
        connect: list[str] | None = _CONNECT, robot: str = _ROBOT, duration: float | None = _DURATION,
        lowlatency: bool = _LOWLAT,
        rt: bool = typer.Option(False, "--rt", help="SCHED_FIFO and mlockall where permitted, so a busy machine "
                                "cannot starve the bridge's receive threads."),
        rt_priority: int = typer.Option(RT_PRIORITY["telemetry"], "--rt-priority",
                                        help="SCHED_FIFO priority with --rt (1..99)."),
        parent_pid: int | None = _PARENT, verbose: bool = _VERBOSE,
    ) -> None:
        """The bridge from the bus to Rerun (the same TelemetryBridge, entity paths and blueprint as `simulate`).
        Attach it to a running system: `remanip telemetry --serve` finds a run of --robot started by `remanip run`
        (its run file); `--port PORT` joins another mesh."""
        from deploy.run.process import RtOptions, serve_node, setup_logging
        from deploy.telemetry.bridge import Sink, have_display

        setup_logging(verbose)
        if not (save or serve or spawn):
            fail("say where the telemetry goes: --save FILE.rrd, --serve (remote viewer) or --spawn (local viewer)")
        if spawn and not have_display():
            fail("--spawn: no display here (DISPLAY / WAYLAND_DISPLAY unset), so no viewer window can open; "
                 f"use --serve and `rerun --connect rerun+http://HOST:{rerun_port}/proxy` from a machine with a "
                 "display, or --save FILE.rrd and open it later")
        sc = load_scenario(scenario)
        sink = Sink(save=save, serve=serve, spawn=spawn, port=rerun_port, bind=bind)
        from deploy.run.runfile import join_bus

        bus_opts, where = join_bus(robot, port, zenoh, connect, listen, lowlatency)
        if where != "as given":
            typer.echo(f"telemetry: joining {where}", err=True)

        def build(clock, bus):
            from deploy.telemetry.bridge import TelemetryBridge

            return TelemetryBridge(clock, bus, sc, sink)

        try:
            code = serve_node("telemetry", build, bus_opts, duration=duration, gc_in_slack=False,
                              rt=RtOptions(priority=rt_priority) if rt else None, parent_pid=parent_pid,
                              alias=f"telemetry-{os.getpid()}",
                              stopped_note="telemetry flushed and closed")
        except RemanipError as e:
            fail(str(e))
        if save:
            typer.echo(f"telemetry: recording in {save}", err=True)
        if serve:
            typer.echo(f"telemetry: served on rerun+http://{bind}:{rerun_port}/proxy", err=True)
        raise typer.Exit(code)

    @app.command()
    def gateway(
        public: list[str] = typer.Option(..., "--public", help="Endpoint the public session listens on (repeatable), "
                                         "e.g. tcp/0.0.0.0:7451."),
        tls_dir: Path | None = typer.Option(None, "--tls-dir", help="Secured profiles: serve the public endpoint "
                                            "with mutual TLS, the router's certificate and the CA of this "
                                            "directory (a client presents a certificate of the same CA)."),
        tls_name: str = typer.Option("router", "--tls-name", help="With --tls-dir: the certificate (NAME.pem, "
                                     "NAME.key) the endpoint presents: its host's router's."),
        zenoh: str | None = _ZENOH, port: int | None = _JOIN_PORT, connect: list[str] | None = _CONNECT,
        robot: str = _ROBOT, lowlatency: bool = _LOWLAT, duration: float | None = _DURATION,
        rt_priority: int | None = typer.Option(None, "--rt-priority", help="SCHED_FIFO priority (1-99) for every "
                                               "thread, where permitted (default: none)."),
        parent_pid: int | None = _PARENT, verbose: bool = _VERBOSE,
    ) -> None:
        """Serve the running system to any Zenoh client with Zenoh's default configuration: every topic of
        remanip/<robot>/**, read-only, on the --public endpoint (`remanip run` starts one; docs/messages.md,
        "Joining from outside")."""
        from deploy.run.gateway import serve_gateway
        from deploy.run.process import setup_logging
        from deploy.run.runfile import join_bus

        setup_logging(verbose)
        tls = None
        if tls_dir is not None:
            from deploy.run.gateway import tls_settings

            try:
                tls = tls_settings(tls_dir, tls_name)
            except RemanipError as e:
                fail(f"--tls-dir {e}")
        bus_opts, _ = join_bus(robot, port, zenoh, connect, None, lowlatency)
        try:
            code = serve_gateway(bus_opts, list(public), tls, parent_pid=parent_pid, rt_priority=rt_priority,
                                 duration=duration)
        except RemanipError as e:
            fail(str(e))
        raise typer.Exit(code)

    @app.command()
    def router(
        profile: str = typer.Option(..., "--profile", help="Router profile: a file or a shipped name "
                                    "(two_host/router_rt, two_host/router_linux)."),
        listen: list[str] | None = _LISTEN, connect: list[str] | None = _CONNECT,
        lowlatency: bool = _LOWLAT, parent_pid: int | None = _PARENT,
        rt_priority: int | None = typer.Option(None, "--rt-priority", help="SCHED_FIFO priority (1-99) for every "
                                               "thread of the router, where permitted (default: none)."),
    ) -> None:
        """A Zenoh router (zenoh-python in router mode: no zenohd binary needed) until SIGINT/SIGTERM."""
        from deploy.run.process import serve_router

        try:
            code = serve_router(profile, tuple(listen) if listen else None, tuple(connect) if connect else None,
                                parent_pid=parent_pid, lowlatency=lowlatency, rt_priority=rt_priority)
        except RemanipError as e:
            fail(str(e))
        raise typer.Exit(code)

    @app.command()
    def run(
        scenario: str = _SCENARIO,
        duration: float | None = typer.Option(None, "--duration", help="Longest run (s) once every node is "
                                                 "alive (default: the scenario's)."),
        record: Path | None = typer.Option(None, "--record", help="Directory for telemetry.rrd, summary.json, "
                                              "bus.mcap, logs/."),
        bus: bool = typer.Option(True, "--bus/--no-bus", help="With --record: also every message of the bus in "
                                 "DIR/bus.mcap, by a recorder process of its own (not with --secure).  "
                                 "[default: --bus]", show_default=False),
        viewer: str = typer.Option("none", "--viewer", help="spawn (local viewer), serve (gRPC for a remote one) "
                                   "or none."),
        rerun_port: int = typer.Option(RERUN_PORT, "--rerun-port", help="Rerun gRPC port with --viewer spawn|serve."),
        rt: bool = typer.Option(True, "--rt/--no-rt", help="Real-time set-up (SCHED_FIFO, mlockall) for plant, arm "
                                f"(priority {RT_PRIORITY['arm']}) and base ({RT_PRIORITY['base']}) where permitted, "
                                "a notice where not."),
        port: int = typer.Option(0, "--port", help="First Zenoh port (0: a random free run of ports)."),
        robot: str = _ROBOT, seed: int | None = _SEED,
        two_host: bool = typer.Option(False, "--two-host", help="The two-host profile on loopback: a router per "
                                      "host (rt: plant, arm; linux: base, telemetry); with --secure, every link "
                                      "mutual TLS and both routers access-controlled."),
        secure: Path | None = typer.Option(None, "--secure", help="The secured profile: mutual TLS and access "
                                           "control through one router (docs/security.md), certificates in this "
                                           "directory; a test CA and certificates are made there if it has none. "
                                           "With --two-host, a secured router per host."),
        lowlatency: bool = _LOWLAT,
        restart: str = typer.Option("never", "--restart", help="never | on-failure | always: restart a process "
                                    "that dies."),
        max_restarts: int = typer.Option(3, "--max-restarts", help="Restarts per process with --restart."),
        startup_timeout: float = typer.Option(60.0, "--startup-timeout", help="Seconds for every node to be alive."),
        status_every: float | None = typer.Option(None, "--status-every", help="Seconds between status lines "
                                                     "(default 0.5 on a terminal, 5 otherwise)."),
        compensation: bool | None = switches.COMPENSATION,
        feedforward: bool | None = switches.FEEDFORWARD,
        joint_ff: bool | None = switches.JOINT_FF,
        odom_blend: float | None = switches.ODOM_BLEND,
        heading: bool | None = switches.HEADING,
        landmarks: bool | None = switches.LANDMARKS,
        as_json: bool = typer.Option(False, "--json", help="With --record: at the end, one JSON object instead of "
                                     "the text: the whole summary (as in summary.json, its wall time wall_s [s] "
                                     "included), the run's end on the plant's clock t_end [s] and the exit status."),
    ) -> None:
        """Run the distributed system: plant, arm and base as processes over Zenoh (and the telemetry bridge with
        --record or --viewer), until the path is done, the duration ends or Ctrl-C. Exit: 0 completed or stopped
        by the user, 1 not completed, 2 usage error, 3 a process died (docs/operations.md)."""
        from deploy.run.launcher import RESTART, RunOptions
        from deploy.run.launcher import run as launch
        from deploy.scenarios import is_file_arg
        from deploy.telemetry.bridge import have_display

        sc = _seeded(load_scenario(scenario), seed, fail)
        if viewer not in ("spawn", "serve", "none"):
            fail(f"--viewer must be spawn, serve or none, got {viewer!r}")
        if viewer == "spawn" and not have_display():
            fail("--viewer spawn: no display here (DISPLAY / WAYLAND_DISPLAY unset); use --viewer serve and "
                 f"`rerun --connect rerun+http://HOST:{rerun_port}/proxy`, or --record DIR and open DIR/telemetry.rrd")
        if restart not in RESTART:
            fail(f"--restart must be one of {', '.join(RESTART)}, got {restart!r}")
        if record is not None:
            from deploy.telemetry.recording import RecordingError, make_run_dir

            try:
                make_run_dir(record)
            except RecordingError as e:
                fail(f"--record {e}")
        if duration is not None and not duration > 0:
            fail("--duration must be > 0 s")
        if record is not None and bus and secure is not None:
            typer.echo("run: note: no bus.mcap with --secure (its access control has no recorder identity)", err=True)
        if secure is not None and secure.exists() and not secure.is_dir():
            fail(f"--secure {secure}: not a directory")
        from deploy.run.topology import SPAN

        profile = ("secure_two_host" if two_host else "secure") if secure is not None else (
            "two_host" if two_host else "mesh")
        span = SPAN[profile]  # the ports a run takes from --port on
        if port and not 0 < port <= 65536 - span:
            fail(f"--port {port}: this profile takes {span} port(s) from it, so it must be 1..{65536 - span}")
        arg = str(Path(scenario).resolve()) if is_file_arg(scenario) else scenario  # the children run elsewhere
        flags = dict(compensation=compensation, feedforward=feedforward, joint_ff=joint_ff, odom_blend=odom_blend,
                     heading=heading, landmarks=landmarks)
        try:
            sc = switches.apply(sc, **flags)
        except RemanipError as e:
            fail(str(e))
        tmp = None
        if switches.overrides(**flags):  # the children load the changed scenario from a file of their own
            import tempfile

            from deploy.soak.runner import scenario_file

            tmp = tempfile.TemporaryDirectory(prefix="remanip-scenario-")
            arg = str(scenario_file(arg, switches.overrides(**flags), Path(tmp.name)))
        opts = RunOptions(scenario_arg=arg, duration=duration, record=record, viewer=viewer, rerun_port=rerun_port,
                          rt=rt, port=port or None, robot=robot, two_host=two_host, secure=secure,
                          lowlatency=lowlatency, restart=restart, max_restarts=max_restarts,
                          startup_timeout=startup_timeout, status_every=status_every, seed=seed, bus=bus)
        try:
            out = launch(sc, opts)
        except RemanipError as e:
            fail(str(e))
        finally:
            if tmp is not None:
                tmp.cleanup()
        from deploy.report.table import outcome, run_table

        if record is not None and out.summary and as_json:
            typer.echo(json.dumps({**out.summary, "t_end": out.t_plant, "exit": out.code}, indent=2))
            raise typer.Exit(out.code)
        head = out.summary or {"scenario": sc.name, "seed": sc.seed, "completed": out.completed}
        said = out.reason == "path completed" or out.reason.startswith("path not completed")  # the head says it
        note = f"exit {out.code}" if said else f"{out.reason}; exit {out.code}"
        typer.echo(outcome(head, t_end=out.t_plant, wall_s=out.wall_s, note=note))
        if record is not None and out.summary:
            typer.echo(run_table(out.summary))
            typer.echo(f"recording: {record / 'telemetry.rrd'}   summary: {record / 'summary.json'}   "
                       f"logs: {record / 'logs'}   figures: remanip report {record}"
                       + (f"   bus: remanip replay {record}" if (record / "bus.mcap").is_file() else ""))
        raise typer.Exit(out.code)
