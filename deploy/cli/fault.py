"""``remanip fault ...``: fault injection against the real distributed system (deploy/faults/registry.py).

- ``remanip fault list``: the catalogue, each fault with its layout and the safe behaviour expected of it;
- ``remanip fault run [NAME ...]``: start the system (per layout: loopback mesh, or two hosts in network
  namespaces), inject each fault in turn, judge it from ground truth, print the matrix; exit 0 when every
  row holds, 1 when one does not;
- ``remanip fault inject``: bad, out-of-range, duplicated, reordered or re-stamped messages on one topic of a
  system that is already running (``remanip run --port P`` or the two-host profile), with the drops the
  receivers count for it;
- ``remanip fault relay``: the userspace link relay (delay, jitter, stalls, loss), in the foreground.

Registered on the main typer app by :func:`register` (deploy/cli/__init__.py).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import typer

from common.zenoh_config import DEFAULT_PORT
from deploy.cli.exits import FAILED, NOT_CHECKED

KINDS_HELP = ("bad payload (malformed, truncated, oversized, random, version, nonfinite, type, missing), range "
              "(valid but absurd values), duplicate, reorder, stamp-back, stamp-ahead, old-incarnation (a copy of "
              "the latest real message from its sender's previous process, numbered 1000 ahead)")


def register(app: typer.Typer, fail: Callable[..., None], load_scenario: Callable[[str], object]) -> None:
    """Add the ``fault`` command group to ``app``."""
    group = typer.Typer(help="Fault injection against the real distributed system (docs/reliability.md).",
                        no_args_is_help=True)
    app.add_typer(group, name="fault")

    @group.command("list")
    def list_faults(long: bool = typer.Option(False, "--long", help="Include the long variants.")) -> None:
        """The faults, their layout (mesh, tcp, udp, secure) and the safe behaviour expected of each."""
        from deploy.faults.runner import select

        for f in select(long=long):
            typer.echo(f"{f.name:32s} {f.layout:6s} {'(long) ' if f.long else ''}{f.expected}")

    @group.command("run")
    def run(
        names: list[str] | None = typer.Argument(None, help="Faults to run (default: all but the long ones); "
                                                 "see `remanip fault list`."),
        layout: str | None = typer.Option(
            None, "--layout", help="Only the faults of this layout: mesh (loopback mesh), tcp (two hosts in network "
            "namespaces), udp (the same, a UDP link), secure (the secured profile: TLS, access control)."),
        long: bool = typer.Option(False, "--long", help="Include the long variants."),
        scenario: Path | None = typer.Option(None, "--scenario", "-s", help="Scenario TOML (default: the fault "
                                             "suite's own, deploy/faults/registry.py)."),
        workdir: Path | None = typer.Option(None, "--workdir", help="Logs, recordings and the scenario go here "
                                            "(default: a temporary directory per layout)."),
        markdown: Path | None = typer.Option(None, "--markdown", help="Also write the matrix to this file."),
    ) -> None:
        """Start the system, inject the faults one after the other, judge each from ground truth, print the
        matrix (fault, expected, observed, time to safe state, recovered, the gripper's excursion and its bound).
        The excursion is the largest distance [m] of the true gripper from the arm's reference, from 1 s before the
        fault to 2 s after the recovery, and its z part; a row fails beyond its bound (the steady error + the
        base's travel while the arm holds + braking; z: the steady z error + 0.02 m; deploy/report/excursion.py).
        Two-host faults need root (network namespaces); where that is not available they are reported as skipped.
        Exit status 1 if a row fails; 3 if none fails but a row was skipped or a check of it could not be made
        (counted apart in the summary, "H hold, F fail, N not checked, S skipped": never a pass, as for the soak);
        0 when every row selected holds."""
        from deploy.faults.runner import LAYOUTS, matrix, run_faults, select, summary

        if layout is not None and layout not in LAYOUTS:
            fail(f"--layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
        if scenario is not None:
            load_scenario(str(scenario))  # a bad file is refused here, naming the field
        try:
            faults = select(names or None, long=long, layout=layout)
        except KeyError as e:
            fail(str(e.args[0]))
        if not faults:
            fail("no fault selected")
        t0 = time.monotonic()
        rows = run_faults(faults, workdir=workdir, scenario=scenario, echo=lambda s: typer.echo(s, err=True))
        table = matrix(rows)
        typer.echo(table)
        line = f"{summary(rows)} ({time.monotonic() - t0:.0f} s wall)"
        typer.echo(line)
        if markdown is not None:
            cmd = "remanip fault " + " ".join(sys.argv[sys.argv.index("run"):] if "run" in sys.argv else ["run"])
            markdown.write_text(f"<!-- generated by `{cmd}` on {time.strftime('%Y-%m-%d %H:%M')}, load average "
                                f"{os.getloadavg()[0]:.1f} -->\n\n{table}\n\n{line}\n", encoding="utf-8")
        statuses = {r.status for r in rows}
        raise typer.Exit(FAILED if "fails" in statuses else NOT_CHECKED if statuses & {"skipped", "not checked"}
                         else 0)

    @group.command("inject")
    def inject(
        topic: str = typer.Option(..., "--topic", help="Topic after remanip/<robot>/, e.g. plant/odom."),
        kind: str = typer.Option(..., "--kind", help=f"What to send: {KINDS_HELP}."),
        count: int = typer.Option(5, "--count", "-n", help="How many messages."),
        port: int | None = typer.Option(None, "--port", help="First port of the loopback mesh.  [default: the "
                                        f"running system's, from its run file; else {DEFAULT_PORT}]",
                                        show_default=False),
        zenoh: str | None = typer.Option(None, "--zenoh", help="Zenoh profile instead of the mesh (two_host/node)."),
        connect: list[str] | None = typer.Option(None, "--connect", help="Endpoint with --zenoh (repeatable)."),
        robot: str = typer.Option("xr4000", "--robot", help="Robot name in the key expressions."),
        wait: float = typer.Option(2.5, "--wait", help="Seconds to watch the receivers' health afterwards."),
    ) -> None:
        """Inject messages on one topic of a running system and show what its receivers counted."""
        from common.clock import WallClock
        from common.errors import RemanipError
        from common.messages import message_type
        from deploy.faults.inject import BAD_KINDS, OUT_OF_RANGE
        from deploy.faults.probe import ProbeProcess
        from deploy.run.runfile import join_bus

        try:
            message_type(topic)
        except KeyError as e:
            fail(str(e.args[0]))
        if not count > 0:
            fail("--count must be > 0")
        ops = {**{k: {"op": "bad", "kind": k} for k in BAD_KINDS}, "range": {"op": "range"},
               "duplicate": {"op": "replay", "back": 0, "fresh": True},
               "reorder": {"op": "replay", "back": 3, "fresh": True},
               "stamp-back": {"op": "forge", "seq": 1, "sender": "clockstep", "stamp_offset": -3600.0},
               "stamp-ahead": {"op": "forge", "seq": 1, "sender": "clockstep", "stamp_offset": 3600.0},
               "old-incarnation": {"op": "forge", "seq_offset": 1000, "inc_offset": -1}}
        if kind not in ops:
            fail(f"--kind must be one of {', '.join(ops)}, got {kind!r}")
        if kind == "range" and topic not in OUT_OF_RANGE:
            fail(f"--kind range is defined for {', '.join(OUT_OF_RANGE)}, not {topic}")
        health: list[dict] = []
        try:
            bus_opts, where = join_bus(robot, port, zenoh, connect)
            if where != "as given":
                typer.echo(f"joining {where}", err=True)
            bus = bus_opts.open(WallClock(), f"fault-{os.getpid()}")
        except RemanipError as e:
            fail(str(e))
        try:
            probe = ProbeProcess(bus, emit=lambda rec: health.append(rec) if rec["k"] == "health" else None)
            time.sleep(1.5)  # a health message from every node, and real messages to replay or forge
            try:
                reply = probe.run({**ops[kind], "topic": topic, "n": count, "gap": 0.01})
            except ValueError as e:
                fail(str(e))
            typer.echo(f"sent {reply['sent']} {kind} message(s) on remanip/{robot}/{topic}")
            time.sleep(wait)
        finally:
            bus.close()
        t_inj = reply["t0"]
        for node in sorted({r["node"] for r in health}):
            mine = [r for r in health if r["node"] == node]
            before = next((r["c"] for r in reversed(mine) if r["t"] < t_inj), {})
            after = mine[-1]["c"] if mine[-1]["t"] > t_inj else {}
            watched = {OUT_OF_RANGE[topic][1][1]} if kind == "range" else set()  # the node's own counter of it
            rose = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)
                    and (k in watched or k.startswith(f"{topic}:") and not k.endswith(":sent"))}
            if rose:
                typer.echo(f"  {node}: " + ", ".join(f"{k} +{v}" for k, v in sorted(rose.items())))
        if not any(r["t"] > t_inj for r in health):
            typer.echo("  (no health received after the injection: is the system running on this port?)")

    @group.command("relay", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def relay(ctx: typer.Context) -> None:
        """The link relay in the foreground (deploy/netsim/relay.py); control commands as JSON lines on stdin.

        \b
        Options (passed to the relay):
          --tcp LISTEN_HOST:PORT=UPSTREAM_HOST:PORT   relay a TCP port (repeatable)
          --udp LISTEN_HOST:PORT=UPSTREAM_HOST:PORT   relay a UDP port (repeatable)
          --delay MS          one-way delay [ms]  [default: 0]
          --jitter MS         uniform extra delay [ms]  [default: 0]
          --loss P            UDP datagram loss probability in [0, 1)  [default: 0]
          --seed N            seed of the jitter and loss draws  [default: 0]
          --rt-priority N     SCHED_FIFO priority where permitted, 0: none  [default: 0]
        At least one --tcp or --udp is needed."""
        from deploy.netsim.relay import main

        raise typer.Exit(main(list(ctx.args)))
