"""``remanip topic list|echo|hz`` and ``remanip top``: look at a running system's bus (deploy/introspect.py).

The system is found as every joining tool finds it (deploy/run/runfile.py): ``--port`` / ``--zenoh`` /
``--connect`` when given, else the run file of ``--robot`` that ``remanip run`` keeps, else the default mesh port
(:data:`common.zenoh_config.DEFAULT_PORT`).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable

import typer

from common.errors import RemanipError
from common.zenoh_config import DEFAULT_PORT

_ROBOT = typer.Option("xr4000", "--robot", help="Robot name in the key expressions remanip/<robot>/...  "
                      "[default: xr4000]", show_default=False)
_PORT = typer.Option(None, "--port", help="First port of the system's loopback mesh.  [default: the running "
                     f"system's, from its run file; else {DEFAULT_PORT}]", show_default=False)
_ZENOH = typer.Option(None, "--zenoh", help="Zenoh JSON5 profile instead of the mesh (e.g. two_host/node).")
_CONNECT = typer.Option(None, "--connect", help="Zenoh endpoint to connect to (repeatable; with --zenoh).")


def _bus(fail, robot: str, port: int | None, zenoh: str | None, connect: list[str] | None):
    from deploy.run.runfile import join_bus

    if port is not None and not 0 < port < 65536:
        fail(f"--port must be in 1..65535, got {port}")
    bus, where = join_bus(robot, port, zenoh, connect)
    if where == "as given":
        where = " ".join([f"--zenoh {zenoh}"] * bool(zenoh) + [f"--connect {c}" for c in connect or []]) or \
            f"the mesh at --port {bus.port}"
    typer.echo(f"joining {where} (robot {robot})", err=True)
    return bus


def _topic(fail, topic: str) -> None:
    from common.messages import message_type

    try:
        message_type(topic)
    except KeyError as e:
        fail(str(e.args[0]))


def _run_start(robot: str) -> tuple[float | None, str]:
    """(t0, what it is) for the stamps ``topic echo`` shows: the start of the ``remanip run`` of ``robot`` on this
    host's monotonic clock, which the nodes stamp with (its run file keeps the wall time it started), else None:
    the first message's stamp."""
    from deploy.run.runfile import read

    rec = read(robot)
    if rec and isinstance(rec.get("started"), (int, float)):
        return time.monotonic() - (time.time() - float(rec["started"])), "since the run started"
    return None, "since the first message shown"


def register(app: typer.Typer, fail: Callable[..., None], load_scenario: Callable[[str], object]) -> None:
    """Add ``topic`` (list, echo, hz) and ``top`` to ``app``."""
    group = typer.Typer(help="What is on the bus of a running system: list, echo, hz.", no_args_is_help=True)
    app.add_typer(group, name="topic")

    @group.command("list")
    def list_(
        duration: float = typer.Option(2.0, "--duration", help="Seconds to listen [s].  [default: 2]",
                                       show_default=False),
        robot: str = _ROBOT, port: int | None = _PORT, zenoh: str | None = _ZENOH,
        connect: list[str] | None = _CONNECT,
    ) -> None:
        """The topics seen under remanip/<robot>/ while listening, with their rates, and the live nodes."""
        from deploy.introspect import topic_list

        if not duration > 0:
            fail("--duration must be > 0 s")
        try:
            counts, alive = topic_list(_bus(fail, robot, port, zenoh, connect), duration)
        except RemanipError as e:
            fail(str(e))
        typer.echo(f"nodes alive: {', '.join(sorted(alive)) or '(none)'}")
        if not counts:
            typer.echo(f"no messages in {duration:g} s: is the system running (remanip run) on this port?")
            raise typer.Exit(1)
        for topic, n in counts.items():
            typer.echo(f"{topic:24s} {n / duration:8.1f} Hz  ({n} in {duration:g} s)")

    @group.command("echo")
    def echo(
        topic: str = typer.Argument(..., help="Topic after remanip/<robot>/, e.g. base/cmd_vel or arm/health."),
        count: int | None = typer.Option(None, "--count", "-n", help="Stop after this many messages.  "
                                         "[default: no limit]", show_default=False),
        duration: float | None = typer.Option(None, "--duration", help="Stop after this many seconds [s].  "
                                              "[default: until Ctrl-C]", show_default=False),
        as_json: bool = typer.Option(False, "--json", help="One JSON line per message instead: its whole wire map "
                                     "(common.messages), the header (v, seq, stamp on the sender's monotonic clock, "
                                     "sender, incarnation inc) included, floats in full."),
        robot: str = _ROBOT, port: int | None = _PORT, zenoh: str | None = _ZENOH,
        connect: list[str] | None = _CONNECT,
    ) -> None:
        """Print each decoded message of TOPIC as a block: a head line (topic, sequence number, sender, its stamp as
        seconds since the run started), then one aligned line per field, rounded to its unit's precision, with the
        unit; long vectors (a scan's ranges) as their count, min, median and max. --json: the raw wire maps."""
        from deploy.introspect import echo_block, topic_echo

        _topic(fail, topic)
        if count is not None and count <= 0:
            fail("--count must be > 0")
        if duration is not None and not duration > 0:
            fail("--duration must be > 0 s")
        stop = threading.Event()
        t0, since = _run_start(robot)

        def show(d: dict) -> None:
            nonlocal t0
            if as_json:
                sys.stdout.write(json.dumps(d, separators=(", ", ": ")) + "\n")
            else:
                if t0 is None and isinstance(d.get("stamp"), float):
                    t0 = d["stamp"]
                sys.stdout.write(echo_block(topic, d, t0, since) + "\n\n")
            sys.stdout.flush()

        try:
            n = topic_echo(_bus(fail, robot, port, zenoh, connect), topic, show, duration, count, stop)
        except RemanipError as e:
            fail(str(e))
        except KeyboardInterrupt:
            raise typer.Exit(0) from None
        if n == 0:
            typer.echo(f"no message on {topic}", err=True)
            raise typer.Exit(1)

    @group.command("hz")
    def hz(
        topic: str = typer.Argument(..., help="Topic after remanip/<robot>/, e.g. plant/joint_state."),
        duration: float = typer.Option(5.0, "--duration", help="Seconds to measure over [s].  [default: 5]",
                                       show_default=False),
        robot: str = _ROBOT, port: int | None = _PORT, zenoh: str | None = _ZENOH,
        connect: list[str] | None = _CONNECT,
    ) -> None:
        """The arrival rate of TOPIC [Hz] (first to last message) and its gaps, decoded by the codec."""
        from deploy.introspect import topic_hz

        _topic(fail, topic)
        if not duration > 0:
            fail("--duration must be > 0 s")
        try:
            r = topic_hz(_bus(fail, robot, port, zenoh, connect), topic, duration)
        except RemanipError as e:
            fail(str(e))
        typer.echo(r.line())
        raise typer.Exit(0 if r.hz is not None else 1)

    from deploy.introspect import COLUMNS, MARK

    @app.command(help="A live table of every node from its health messages, one line per task, each figure beside "
                 f"its target or bound in brackets, out of bounds in red and marked {MARK!r}; under it, the intervals "
                 "the nodes measure (the plant's loop latency, the gaps between torques) and a legend. Ctrl-C to quit. "
                 "Columns: " + "; ".join(f"{k}: {v}" for k, v in COLUMNS.items()) + ".")
    def top(
        once: bool = typer.Option(False, "--once", help="Print one table and exit (for scripts)."),
        every: float = typer.Option(1.0, "--every", help="Seconds between refreshes [s].  [default: 1]",
                                    show_default=False),
        nodes: int = typer.Option(3, "--nodes", help="With --once: wait for this many nodes' health.  "
                                  "[default: 3, plant, arm, base]", show_default=False),
        timeout: float = typer.Option(10.0, "--timeout", help="With --once: longest wait for their health [s].  "
                                      "[default: 10]", show_default=False),
        robot: str = _ROBOT, port: int | None = _PORT, zenoh: str | None = _ZENOH,
        connect: list[str] | None = _CONNECT,
    ) -> None:
        from rich.console import Console
        from rich.live import Live

        from deploy.introspect import HealthTable, render

        if not every > 0 or not timeout > 0:
            fail("--every and --timeout must be > 0 s")
        try:
            table = HealthTable(_bus(fail, robot, port, zenoh, connect))
        except RemanipError as e:
            fail(str(e))
        title = f"remanip top: robot {robot}"
        try:
            if once:
                complete = table.wait(nodes, timeout)
                Console(width=140).print(render(table.rows(), title))
                if not complete:
                    typer.echo(f"(fewer than {nodes} nodes sent health within {timeout:g} s)", err=True)
                    raise typer.Exit(1)
                return
            with Live(render(table.rows(), title), refresh_per_second=4) as live:
                while True:
                    time.sleep(every)
                    live.update(render(table.rows(), title))
        except KeyboardInterrupt:
            pass
        finally:
            table.close()
